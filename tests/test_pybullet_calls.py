"""Every PyBullet call in the simulator names its client (shared/notes: with a second client
open, a call without physicsClientId silently goes to the wrong one)."""

from __future__ import annotations

import ast

import pytest

from tests.conftest import REPO

# Pure math on numbers: no client involved.
CLIENT_FREE = {
    "connect",
    "isConnected",
    "getQuaternionFromEuler",
    "getEulerFromQuaternion",
    "getMatrixFromQuaternion",
    "multiplyTransforms",
    "invertTransform",
    "getDifferenceQuaternion",
    "getAxisAngleFromQuaternion",
}


def _calls_without_client(path) -> list[str]:
    tree = ast.parse(path.read_text())
    missing = []
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Name)
            and node.func.value.id == "p"
            and node.func.attr[0].islower()
            and node.func.attr not in CLIENT_FREE
            and not any(k.arg == "physicsClientId" for k in node.keywords)
        ):
            missing.append(f"{path.name}:{node.lineno} p.{node.func.attr}")
    return missing


@pytest.mark.parametrize("path", sorted((REPO / "sim").glob("*.py")), ids=lambda p: p.name)
def test_every_pybullet_call_names_its_client(path) -> None:
    assert _calls_without_client(path) == []
