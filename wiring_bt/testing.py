"""Testing skills without a simulator: a scripted robot backend and a one-call run.

A skill plugin's tests (see README, "Adding a skill") build a registry with the built-ins
and their own skills, then run a tree on :class:`ScriptedBackend`::

    from wiring_bt.testing import run_on_scripted

    result = run_on_scripted(TREE, [MySkill], tmp_path)
    assert result.status == "SUCCESS"
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .backend import BackendConfig, GripperState, JointState, NullBackend, Pose, TactileFrame, Wrench
from .builtins import register_builtins
from .faults import FaultPlan, Scope
from .leaf import Leaf
from .motion import Kinematics
from .registry import Registry
from .robot import PANDA_HOME_RAD, panda_urdf
from .runner import Runner, RunOptions, RunResult, prepare

__all__ = ["ScriptedBackend", "run_on_scripted", "scripted_registry"]


class ScriptedBackend(NullBackend):
    """A robot backend that records what it was told and is a perfect arm: the joints are
    where they were last commanded, the fingers close on an object ``object_width_m`` wide
    (0: on nothing). The motion layer runs on it as on the simulator, so a skill is tested
    without PyBullet. Register it under ``scripted`` (:func:`scripted_registry` does)."""

    name: ClassVar[str] = "scripted"
    provides_robot: ClassVar[bool] = True
    supported_faults: ClassVar[frozenset[str]] = frozenset({"bad_grasp"})
    instances: ClassVar[list[ScriptedBackend]] = []

    object_width_m: ClassVar[float] = 0.002  # what the fingers close on (a 2 mm wire); 0: nothing

    def __init__(self, config: BackendConfig):
        super().__init__(BackendConfig(kind="none"))
        self.config = config
        self.calls: list[tuple[str, Any]] = []
        self.faults = FaultPlan()
        self.q = PANDA_HOME_RAD.copy()  # a perfect arm: it is where it was last commanded
        self.width_m = 0.08
        ScriptedBackend.instances.append(self)

    # what a motion skill needs (the motion layer is built on it, as on the simulator)
    robot_urdf = panda_urdf()
    home_rad = PANDA_HOME_RAD

    def named_poses(self) -> dict[str, Pose]:
        return {"home": Pose.from_matrix(Kinematics().frame_pose(PANDA_HOME_RAD))}

    def wire_diameters(self) -> dict[str, float]:
        return {"W1": 0.002}

    def reset_tactile_offsets(self) -> None:
        self.calls.append(("reset_tactile_offsets", None))

    def start(self, faults: FaultPlan) -> None:
        self.faults = faults
        self.calls.append(("start", faults))

    def on_scope(self, scope: Scope) -> None:
        self.calls.append(("on_scope", scope))

    def command_joints(self, positions_rad: np.ndarray) -> None:
        self.calls.append(("command_joints", positions_rad))
        self.q = np.array(positions_rad, dtype=float)

    def command_gripper(self, width_m: float, force_n: float) -> None:
        self.calls.append(("command_gripper", (width_m, force_n)))
        self.width_m = max(width_m, self.object_width_m)

    def joint_state(self) -> JointState:
        return JointState(self.q.copy(), np.zeros(7), self.time_s())

    def gripper_state(self) -> GripperState:
        return GripperState(self.width_m, 0.0, self.time_s())

    def tactile(self) -> TactileFrame:
        return TactileFrame(np.zeros(16), self.time_s())

    def wrist_wrench(self) -> Wrench:
        return Wrench(np.zeros(3), np.zeros(3), self.time_s())

    def safe_stop(self) -> None:
        self.calls.append(("safe_stop", None))

    def close(self) -> None:
        self.calls.append(("close", None))


def scripted_registry(skills: Iterable[type[Leaf]] = ()) -> Registry:
    """The built-in node types, ``skills``, and the backends ``none`` and ``scripted``."""
    registry = Registry()
    register_builtins(registry)
    registry.register_backend("none", NullBackend)
    registry.register_backend("scripted", ScriptedBackend)
    for skill in skills:
        registry.register(skill.node_type(origin="tests"))
    return registry


def run_on_scripted(tree_text: str, skills: Iterable[type[Leaf]], out_dir: Path, **options: Any) -> RunResult:
    """Write ``tree_text`` to ``out_dir/tree.yaml`` and run it on the scripted backend with
    the built-ins and ``skills``; the run record goes to ``out_dir/run``. ``options``: any
    :class:`~wiring_bt.runner.RunOptions` field (``inject``, ``max_time_s``, ...)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "tree.yaml"
    path.write_text(tree_text, encoding="utf-8")
    run_options = RunOptions(backend="scripted", out_dir=out_dir / "run", console=None, **options)
    return Runner(prepare(path, run_options, scripted_registry(skills)), run_options).run()
