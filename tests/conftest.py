"""Shared helpers: scripted test nodes, a scripted robot backend, tree files written inline."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from skills.base import Skill, SkillFailure
from wiring_bt.backend import NullBackend
from wiring_bt.builtins import register_builtins
from wiring_bt.registry import Param, Registry, load_plugins
from wiring_bt.testing import ScriptedBackend

REPO = Path(__file__).resolve().parents[1]
BAD_TREES = Path(__file__).parent / "trees" / "bad"


class Scripted(Skill):
    """Return the scripted outcomes one tick at a time: RUNNING for `running` ticks, then `result`."""

    NAME = "scripted"
    PARAMS = (
        Param("running", "int", 2, "ticks of RUNNING first", minimum=0),
        Param("result", "str", "success", "how it ends", choices=("success", "failure", "raise")),
        Param("out", "key", "scripted_out", "key written on success", writes=True),
    )
    log: ClassVar[list[str]] = []

    def run(self, running: int, result: str, out: str) -> Iterator[None]:
        Scripted.log.append(f"start {self.node_path}")
        try:
            for _ in range(running):
                self.backend.command_joints(np.zeros(7))
                yield
            if result == "failure":
                raise SkillFailure("scripted failure")
            if result == "raise":
                raise RuntimeError("scripted bug")
            self.context.blackboard.set(out, self.clock.now_s)
        finally:
            Scripted.log.append(f"finally {self.node_path}")

    def halt(self) -> None:
        Scripted.log.append(f"halt {self.node_path}")


@pytest.fixture
def registry() -> Registry:
    """Built-ins, installed plugins, the scripted skill and the scripted backend."""
    reg = Registry()
    register_builtins(reg)
    reg.register_backend("none", NullBackend)
    load_plugins(reg)
    reg.register(Scripted.node_type(origin="tests"))
    reg.register_backend("scripted", ScriptedBackend)
    Scripted.log.clear()
    ScriptedBackend.instances.clear()
    return reg


@pytest.fixture
def tree_file(tmp_path: Path):
    """Write a tree file from an indented string; returns its path."""

    def write(text: str, name: str = "tree.yaml") -> Path:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip(), encoding="utf-8")
        return path

    return write


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """Run `wiring-bt ARGS` in a fresh interpreter, as a user would."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(
        [sys.executable, "-m", "wiring_bt", *args],
        cwd=cwd or REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )
