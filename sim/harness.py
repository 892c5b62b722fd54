"""Drive the PyBullet backend through the motion layer tick by tick, as the runner does,
from Python: for physics tests, benchmarks and experiments that look inside the world
between ticks (a tree run is the way to do a task; this is the way to study the world)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from wiring_bt.backend import BackendConfig
from wiring_bt.faults import parse_plan
from wiring_bt.runner import make_motion

from .backend import PyBulletBackend

PERIOD_S = 0.01


class World:
    """A started PyBullet backend with its motion executor and a robot-time clock."""

    def __init__(
        self,
        scene: str = "switchgear",
        seed: int = 0,
        inject: Sequence[str] = (),
        backend_class: type[PyBulletBackend] = PyBulletBackend,
    ):
        self.backend = backend_class(BackendConfig(kind="pybullet", scene=scene, seed=seed))
        self.backend.start(parse_plan(inject))
        self.motion = make_motion(self.backend, PERIOD_S)
        self.time_s = 0.0
        self.watchers: list[Callable[[World], None]] = []

    def close(self) -> None:
        self.backend.close()

    def tick(self, count: int = 1) -> None:
        for _ in range(count):
            self.motion.update(self.time_s)
            self.backend.step(PERIOD_S)
            self.time_s += PERIOD_S
            for watch in self.watchers:
                watch(self)

    def wait(self, seconds: float) -> None:
        self.tick(round(seconds / PERIOD_S))

    def follow(self, handle, limit_s: float = 30.0) -> None:
        for _ in range(int(limit_s / PERIOD_S)):
            if handle.done:
                return
            self.tick()
        raise AssertionError(f"motion not done after {limit_s} s")

    def tcp(self) -> np.ndarray:
        return self.motion.kinematics.frame_pose(self.motion.commanded_q)

    def move_by(self, offset_m: Sequence[float], speed_m_s: float = 0.05) -> None:
        target = self.tcp()
        target[:3, 3] += np.asarray(offset_m, dtype=float)
        self.follow(self.motion.move_linear(target, speed_m_s=speed_m_s))

    def gripper(self, width_m: float, force_n: float, settle_s: float = 0.8) -> None:
        self.backend.command_gripper(width_m, force_n)
        self.wait(settle_s)

    def pick(self, wire: str = "W1", force_n: float = 3.0, lift_m: float = 0.10) -> None:
        """Open, go over the wire's nominal grasp pose, descend, close, lift (if lift_m > 0)."""
        self.gripper(0.02, 20.0, 0.5)
        above = self.backend.named_poses()[wire].matrix()
        above[2, 3] += 0.08
        self.follow(self.motion.move_to_pose(above))
        self.move_by([0, 0, -0.08])
        self.gripper(0.0, force_n)
        if lift_m > 0:
            self.move_by([0, 0, lift_m])

    def wire(self, name: str = "W1"):
        return self.backend.scene.wires[name].wire
