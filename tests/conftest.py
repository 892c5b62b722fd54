"""Shared helpers: scripted test nodes, a scripted robot backend, tree files written inline."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from skills.base import Skill, SkillFailure
from wiring_bt import nodes
from wiring_bt.backend import BackendConfig, GripperState, JointState, NullBackend, TactileFrame, Wrench
from wiring_bt.faults import FaultPlan, Scope
from wiring_bt.registry import Param, Registry, load_plugins

REPO = Path(__file__).resolve().parents[1]
BAD_TREES = Path(__file__).parent / "trees" / "bad"


class ScriptedBackend(NullBackend):
    """A robot backend that only records what it was told: for skills tests."""

    name: ClassVar[str] = "scripted"
    provides_robot: ClassVar[bool] = True
    supported_faults: ClassVar[frozenset[str]] = frozenset({"bad_grasp"})
    instances: ClassVar[list[ScriptedBackend]] = []

    def __init__(self, config: BackendConfig):
        super().__init__(BackendConfig(kind="none"))
        self.config = config
        self.calls: list[tuple[str, Any]] = []
        self.faults = FaultPlan()
        ScriptedBackend.instances.append(self)

    def start(self, faults: FaultPlan) -> None:
        self.faults = faults
        self.calls.append(("start", faults))

    def on_scope(self, scope: Scope) -> None:
        self.calls.append(("on_scope", scope))

    def command_joints(self, positions_rad: np.ndarray) -> None:
        self.calls.append(("command_joints", positions_rad))

    def command_gripper(self, width_m: float, force_n: float) -> None:
        self.calls.append(("command_gripper", (width_m, force_n)))

    def joint_state(self) -> JointState:
        return JointState(np.zeros(7), np.zeros(7), self.time_s())

    def gripper_state(self) -> GripperState:
        return GripperState(0.08, 0.0, self.time_s())

    def tactile(self) -> TactileFrame:
        return TactileFrame(np.zeros(16), self.time_s())

    def wrist_wrench(self) -> Wrench:
        return Wrench(np.zeros(3), np.zeros(3), self.time_s())

    def safe_stop(self) -> None:
        self.calls.append(("safe_stop", None))

    def close(self) -> None:
        self.calls.append(("close", None))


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
    nodes.register_builtins(reg)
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
        [sys.executable, "-m", "wiring_bt.cli", *args],
        cwd=cwd or REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )
