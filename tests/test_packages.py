"""The three top-level packages import from this repository (DESIGN §2)."""

import ast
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


def _imports(path: Path) -> set[str]:
    """The top-level names of every module ``path`` imports (absolute imports only)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_skills_never_import_the_simulator() -> None:
    # A skill talks to the robot only through the Backend protocol (DESIGN §2): the same
    # tree runs on hardware, where there is no sim package.
    offenders = [str(path.relative_to(REPO)) for path in (REPO / "skills").rglob("*.py") if "sim" in _imports(path)]
    assert offenders == []


def test_training_lives_beside_the_simulator() -> None:
    learning = {path.name for path in (REPO / "skills" / "learning").glob("*.py")}
    assert not learning & {"cache.py", "detector_data.py", "grasp_data.py", "train_detector.py", "train_grasp.py"}
    assert (REPO / "sim" / "training" / "train_grasp.py").exists()
