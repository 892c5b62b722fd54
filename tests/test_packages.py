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


def _engine_imports(path: Path) -> set[str]:
    """The wiring_bt modules ``path`` imports anywhere (function-level and type-only
    imports included: a cycle through them is a cycle all the same)."""
    package = ".".join(path.relative_to(REPO).with_suffix("").parts[:-1])
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                module = f"{base}.{node.module}" if node.module else base
                targets = [module] if node.module else [f"{base}.{a.name}" for a in node.names]
            else:
                targets = [node.module or ""]
            names |= {t for t in targets if t.startswith("wiring_bt")}
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names if a.name.startswith("wiring_bt")}
    return names


def test_the_engine_has_no_import_cycle() -> None:
    modules = {}
    for path in (REPO / "wiring_bt").rglob("*.py"):
        name = ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
        modules[name] = path
    graph = {name: {m for m in _engine_imports(path) if m in modules and m != name} for name, path in modules.items()}
    for name in graph:  # a package's __init__ re-exports its modules: not an edge back into them
        if (REPO / Path(*name.split(".")) / "__init__.py").exists():
            graph[name] = set()
    cycles = []

    def visit(node: str, chain: list[str]) -> None:
        if node in chain:
            cycles.append(" -> ".join([*chain[chain.index(node) :], node]))
            return
        for target in sorted(graph[node]):
            visit(target, [*chain, node])

    for name in sorted(graph):
        visit(name, [])
    assert cycles == [], "\n".join(cycles)
