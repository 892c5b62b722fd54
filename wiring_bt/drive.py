"""Drive a robot backend through the motion layer tick by tick, as the runner does, from
Python: data collection for the learned models, benchmarks and experiments. (A tree run is
the way to do a task; this is the way to script the robot around one.)"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .runner import DEFAULT_PERIOD_S, make_motion


class Driver:
    """A started backend with its motion executor and a robot-time clock.

    Args:
        backend: a started backend with an arm.
        period_s: the control period.
        guarded: check planned paths against the cell model and watch for contact, as a
            run does (off by default: experiments push and press on purpose).
    """

    def __init__(self, backend: Any, period_s: float = DEFAULT_PERIOD_S, guarded: bool = False):
        self.backend = backend
        self.period_s = period_s
        self.guarded = guarded
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.motion = self._make_motion()
        if self.motion is None:
            raise ValueError(f"backend '{getattr(backend, 'name', backend)}' has no arm to drive")
        self.time_s = 0.0
        self.watchers: list[Callable[[Driver], None]] = []

    def _make_motion(self) -> Any:
        return make_motion(self.backend, self.period_s, lambda name, **f: self.events.append((name, f)), self.guarded)

    def close(self) -> None:
        self.backend.close()

    def tick(self, count: int = 1) -> None:
        for _ in range(count):
            self.motion.update(self.time_s)
            self.backend.step(self.period_s)
            self.time_s += self.period_s
            for watch in self.watchers:
                watch(self)

    def wait(self, seconds: float) -> None:
        self.tick(round(seconds / self.period_s))

    def follow(self, handle: Any, limit_s: float = 30.0) -> None:
        for _ in range(int(limit_s / self.period_s)):
            if handle.done:
                return
            self.tick()
        raise TimeoutError(f"motion not done after {limit_s} s")

    def tcp(self) -> np.ndarray:
        return self.motion.kinematics.frame_pose(self.motion.commanded_q)

    def move_to(self, target: np.ndarray, frame: str = "tcp") -> None:
        self.follow(self.motion.move_to_pose(target, frame=frame))

    def move_by(self, offset_m: Sequence[float], speed_m_s: float = 0.05) -> None:
        target = self.tcp()
        target[:3, 3] += np.asarray(offset_m, dtype=float)
        self.follow(self.motion.move_linear(target, speed_m_s=speed_m_s))

    def gripper(self, width_m: float, force_n: float, settle_s: float = 0.8) -> None:
        self.backend.command_gripper(width_m, force_n)
        self.wait(settle_s)

    def resync(self) -> None:
        """Start the motion layer again from where the arm is (after setpoints were sent
        around it, straight to the backend)."""
        self.motion = self._make_motion()

    def teleport(self, q: np.ndarray) -> None:
        """Put the arm at ``q`` at once (simulators only: ``reset_arm``), motion state included."""
        self.backend.reset_arm(q)
        self.motion = self._make_motion()
