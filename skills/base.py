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
            while not handle.done:
                yield
"""

from __future__ import annotations

from typing import ClassVar

from wiring_bt.backend import RobotBackend
from wiring_bt.errors import BackendError
from wiring_bt.leaf import Leaf, SkillFailure
from wiring_bt.motion import Motion

__all__ = ["Skill", "SkillFailure"]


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
