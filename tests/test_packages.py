"""The three top-level packages import from this repository (DESIGN §2)."""

import importlib
from pathlib import Path

import pytest

from tests.conftest import REPO


@pytest.mark.parametrize("name", ["wiring_bt", "skills", "sim"])
def test_package_imports_from_this_repository(name: str) -> None:
    module = importlib.import_module(name)
    assert Path(module.__file__).resolve().parent == REPO / name


def test_engine_does_not_import_skills_or_sim() -> None:
    for path in (REPO / "wiring_bt").rglob("*.py"):
        text = path.read_text()
        assert "import skills" not in text and "from skills" not in text, path
        assert "import sim" not in text and "from sim" not in text, path
