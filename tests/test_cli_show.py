"""`wiring-bt show`, `skills` and `validate` as a user calls them."""

from __future__ import annotations

import shutil

import pytest

from tests.conftest import REPO, run_cli
from wiring_bt import viz
from wiring_bt.cli import main


@pytest.fixture(autouse=True)
def _in_repo(monkeypatch) -> None:
    monkeypatch.chdir(REPO)


def test_show_text_formats(capsys) -> None:
    assert main(["show", "trees/demo.yaml", "--format", "ascii"]) == 0
    ascii_lines = capsys.readouterr().out.splitlines()
    assert ascii_lines[0] == "[>] rehearse netlist (sequence)"
    assert "    <> each connection (for_each)" in ascii_lines
    assert main(["show", "trees/demo.yaml"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "→ rehearse netlist (sequence)"


def test_show_dot_always_works(capsys) -> None:
    assert main(["show", "trees/demo.yaml", "--format", "dot"]) == 0
    dot = capsys.readouterr().out
    assert dot.startswith('digraph "demo" {')
    assert "trees/demo.yaml:" in dot  # each node's tooltip names its file:line:col
    assert dot.count("->") == 13  # 14 nodes


def test_svg_and_png_without_graphviz_say_how_to_get_it(monkeypatch, capsys, tmp_path) -> None:
    monkeypatch.setattr(viz.shutil, "which", lambda name: None)
    for fmt in ("svg", "png"):
        assert main(["show", "trees/demo.yaml", "--format", fmt, "-o", str(tmp_path / f"t.{fmt}")]) == 2
        assert "apt-get install graphviz" in capsys.readouterr().err
        assert not (tmp_path / f"t.{fmt}").exists()


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz not installed")
@pytest.mark.parametrize(("fmt", "magic"), [("svg", b"<?xml"), ("png", b"\x89PNG")])
def test_svg_and_png_with_graphviz(fmt, magic, tmp_path) -> None:
    target = tmp_path / f"tree.{fmt}"
    result = run_cli("show", "trees/demo.yaml", "--format", fmt, "-o", str(target))
    assert result.returncode == 0, result.stderr
    assert target.read_bytes().startswith(magic)


def test_skills_lists_node_types_and_details(capsys) -> None:
    assert main(["skills"]) == 0
    listing = capsys.readouterr().out
    for name in ("sequence", "selector (fallback)", "retry", "timeout", "for_each", "wait", "check"):
        assert f"  {name} " in listing
    assert main(["skills", "wait"]) == 0
    assert "seconds  float, required, >= 0" in capsys.readouterr().out
    assert main(["skills", "wiat"]) == 2
    assert "unknown node type 'wiat' (did you mean 'wait'?)" in capsys.readouterr().err


def test_validate_reports_ok_per_file() -> None:
    result = run_cli("validate", "trees/demo.yaml")
    assert result.returncode == 0
    assert result.stdout.startswith("ok  trees/demo.yaml  (")


def test_train_lists_models_and_rejects_bad_options(capsys) -> None:
    assert main(["train"]) == 2
    listing = capsys.readouterr().out
    assert "  detector " in listing and "  grasp-classifier " in listing
    assert main(["train", "-h"]) == 0 and "  force-regressor " in capsys.readouterr().out
    assert main(["train", "detectr"]) == 2
    assert "unknown model 'detectr' (did you mean 'detector'?)" in capsys.readouterr().err
    assert main(["train", "grasp-classifier", "--grasps", "3"]) == 2
    assert "--grasps: 3 is below the minimum 8" in capsys.readouterr().err
