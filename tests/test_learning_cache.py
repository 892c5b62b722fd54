"""Training-set caches are named by the code their samples came from."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim.training import cache
from sim.training.detector_data import DATASET_VERSION, dataset_cache_path


def test_the_digest_follows_the_labelling_code(tmp_path) -> None:
    labelling = tmp_path / "labels.py"
    labelling.write_text("THRESHOLD = 1\n")
    before = cache.sources_digest([labelling])
    assert cache.sources_digest([labelling]) == before
    labelling.write_text("THRESHOLD = 2\n")
    assert cache.sources_digest([labelling]) != before


def test_the_world_sources_are_the_simulator_and_the_robot() -> None:
    names = {Path(p).name for p in cache.world_sources()}
    assert {"backend.py", "tactile.py", "wire.py", "switchgear.yaml", "panda_wiring.urdf"} <= names


def test_one_cache_folder_for_every_set(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("WIRING_BT_CACHE", str(tmp_path))
    assert cache.cache_dir() == tmp_path
    assert dataset_cache_path(3000, 0).parent == tmp_path
    monkeypatch.delenv("WIRING_BT_CACHE")
    assert cache.cache_dir() == Path.home() / ".cache" / "wiring-bt"


@pytest.mark.parametrize("images", [10, 3000])
def test_the_detector_cache_names_its_size_seed_and_digest(images) -> None:
    name = dataset_cache_path(images, 7).name
    assert name.startswith(f"detector_data_v{DATASET_VERSION}_n{images}_s7_") and name.endswith(".npz")
