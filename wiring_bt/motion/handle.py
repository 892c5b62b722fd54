"""A requested motion as its requester follows it (done, cancelled)."""

from __future__ import annotations

import numpy as np

__all__ = ["MotionHandle"]


class MotionHandle:
    """One requested motion, as its requester follows it.

    Attributes:
        duration_s: planned length of the motion, s.
        target_q: (n,) joint positions where it ends, rad.
        failure: why a contact stopped it (``None``: it was not); ``recovering`` is true
            while the arm still brakes and backs off.
    """

    __slots__ = ("_cancelled", "_done", "duration_s", "failure", "recovering", "target_q")

    def __init__(self, duration_s: float, target_q: np.ndarray, done: bool = False):
        self.duration_s = float(duration_s)
        self.target_q = np.array(target_q, dtype=float)
        self.target_q.setflags(write=False)
        self._done = done
        self._cancelled = False
        self.failure: str | None = None  # a contact stopped it: what, where, how it backed off
        self.recovering = False  # ... and it is still backing off

    @property
    def done(self) -> bool:
        """The final setpoint of the motion has been commanded."""
        return self._done

    @property
    def cancelled(self) -> bool:
        """The motion was replaced (by stop() or another move) before it was done."""
        return self._cancelled

    def __repr__(self) -> str:
        state = "done" if self._done else "failed" if self.failure else "cancelled" if self._cancelled else "active"
        return f"MotionHandle({state}, duration_s={self.duration_s:.3f})"
