"""An example skill plugin: ``nudge`` moves the TCP by a small offset through the streaming
servo, one step per tick, and stops the arm if it is halted. See README, "Adding a skill"."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from skills.base import Skill, SkillFailure
from wiring_bt.motion import ServoRefused
from wiring_bt.registry import Param, Registry


class Nudge(Skill):
    """Move the TCP by a world offset in a straight line, streamed through the servo."""

    NAME = "nudge"
    PARAMS = (
        Param("offset_m", "list", [0.0, 0.0, 0.01], "world [dx, dy, dz] to move by, m"),
        Param("speed_m_s", "float", 0.02, "how fast, m/s", minimum=0.001, maximum=0.1),
    )

    def run(self, offset_m: list[float], speed_m_s: float) -> Iterator[None]:
        offset = np.asarray(offset_m, dtype=float)
        if offset.shape != (3,):
            raise SkillFailure(f"offset_m: expected [dx, dy, dz], got {offset_m!r}")
        self.servo = self.motion.servo()
        start = self.servo.target
        steps = max(1, int(np.ceil(np.linalg.norm(offset) / (speed_m_s * self.clock.period_s))))
        for k in range(1, steps + 1):
            target = start.copy()
            target[:3, 3] += offset * k / steps
            try:
                self.servo.track(target)
            except ServoRefused as exc:
                raise SkillFailure(f"servo refused the step: {exc.reason}") from None
            yield
        while not self.servo.settled():  # on the target and at rest
            yield
        handle = self.servo.stop()
        while not handle.done:
            yield

    def halt(self) -> None:  # pre-empted: a controlled stop
        self.motion.stop()


def register(registry: Registry) -> None:
    """The entry point (``[project.entry-points."wiring_bt.skills"]``)."""
    registry.register(Nudge.node_type(origin="nudge_skill"))
