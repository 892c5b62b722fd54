"""The skill base (DESIGN §5): a py_trees Behaviour whose work is a generator.

Each ``yield`` ends the tick with RUNNING; ``return`` ends it with SUCCESS; raising
``SkillFailure("reason")`` ends it with FAILURE and records the reason (feedback message,
event log, summary). On pre-emption py_trees calls ``terminate(INVALID)``: the generator is
closed and :meth:`Skill.halt` brings the motion to a controlled stop.

Example::

    class MoveHome(Skill):
        \"\"\"Move the arm to its home configuration.\"\"\"

        NAME = "move_home"
        PARAMS = (Param("speed", "float", 0.5, "fraction of the joint limits", minimum=0.05, maximum=1.0),)

        def run(self, speed: float):
            handle = self.motion.move_joints(self.backend.home_rad, speed=speed)
            while not handle.done:  # MotionSkill.follow(handle) also fails on a collision
                yield
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from wiring_bt.backend import RobotBackend
from wiring_bt.errors import BackendError
from wiring_bt.leaf import Leaf, SkillFailure
from wiring_bt.motion import Motion

__all__ = ["STALE_TACTILE_S", "Skill", "SkillFailure", "tactile_problem"]

STALE_TACTILE_S = 0.2  # no new tactile frame for this long: the sensor is silent


def tactile_problem(frame: Any, now_s: float) -> str | None:
    """What is wrong with a tactile frame at robot time ``now_s``, or None: not valid (NaN or
    marked so), or nothing new for more than STALE_TACTILE_S."""
    if not frame.valid or not np.all(np.isfinite(frame.taxels_n)):
        return "no valid frame (NaN or marked invalid)"
    silent_s = now_s - frame.time_s
    if silent_s > STALE_TACTILE_S:
        return f"nothing new for {silent_s:.2f} s"
    return None


class Skill(Leaf):
    """A robot skill: a generator leaf with the backend and the motion layer at hand."""

    NEEDS_ROBOT: ClassVar[bool] = True
    REPORTS: ClassVar[bool] = True

    @property
    def backend(self) -> RobotBackend:
        """The robot (the backend protocol with an arm: :class:`~wiring_bt.backend.RobotBackend`)."""
        backend = self.context.backend
        if backend is None:
            raise BackendError(f"{self.NAME}: no backend was given in setup(context=...)")
        return backend  # type: ignore[return-value]  # NEEDS_ROBOT: the tree was checked for an arm

    @property
    def motion(self) -> Motion:
        """The motion layer of the run, as skills may use it (:class:`~wiring_bt.motion.Motion`)."""
        motion = self.context.motion
        if motion is None:
            raise BackendError(f"{self.NAME}: this run has no motion layer (the backend has no arm)")
        return motion
