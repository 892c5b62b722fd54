"""Drive the PyBullet backend through the motion layer tick by tick, as the runner does,
from Python: for physics tests, benchmarks and experiments that look inside the world
between ticks (a tree run is the way to do a task; this is the way to study the world)."""

from __future__ import annotations

from collections.abc import Sequence

from wiring_bt.backend import BackendConfig
from wiring_bt.drive import Driver
from wiring_bt.faults import parse_plan

from .backend import PyBulletBackend


class World(Driver):
    """A started PyBullet backend with its motion executor and a robot-time clock."""

    def __init__(
        self,
        scene: str = "switchgear",
        seed: int = 0,
        inject: Sequence[str] = (),
        backend_class: type[PyBulletBackend] = PyBulletBackend,
        options: dict | None = None,
        guarded: bool = False,
    ):
        backend = backend_class(BackendConfig(kind="pybullet", scene=scene, seed=seed, options=options or {}))
        backend.start(parse_plan(inject))
        super().__init__(backend, guarded=guarded)

    def pick(
        self,
        wire: str = "W1",
        force_n: float = 3.0,
        lift_m: float = 0.10,
        toward_tip_m: float = 0.0,
        above_axis_m: float = 0.0,
    ) -> None:
        """Open, go over the wire's grasp pose (43 mm behind the tip) where it really lies
        (the truth: this is an experiment, not a tree), or ``toward_tip_m`` nearer the tip,
        descend to ``above_axis_m`` over the wire's axis (the wire then lies that much nearer
        the fingertips on the pads), close, lift (if lift_m > 0)."""
        self.gripper(0.02, 20.0, 0.5)
        above = self.backend.true_grasp_pose(wire)
        above[:3, 3] -= above[:3, 0] * toward_tip_m  # TCP x points to the wire's root
        above[2, 3] += 0.08 + above_axis_m
        self.follow(self.motion.move_to_pose(above))
        self.move_by([0, 0, -0.08])
        self.gripper(0.0, force_n)
        if lift_m > 0:
            self.move_by([0, 0, lift_m])

    def wire(self, name: str = "W1"):
        return self.backend.scene.wires[name].wire
