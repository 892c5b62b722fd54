"""A requested motion as its requester follows it (done, cancelled)."""

from __future__ import annotations

import numpy as np

__all__ = ["MotionHandle"]


class MotionHandle:
    """One requested motion, as its requester follows it.

    Attributes:
        duration_s: planned length of the motion, s.
        target_q: (n,) joint positions where it ends, rad.
    """

    __slots__ = ("_cancelled", "_done", "duration_s", "target_q")

    def __init__(self, duration_s: float, target_q: np.ndarray, done: bool = False):
        self.duration_s = float(duration_s)
        self.target_q = np.array(target_q, dtype=float)
        self.target_q.setflags(write=False)
        self._done = done
        self._cancelled = False

    @property
    def done(self) -> bool:
        """The final setpoint of the motion has been commanded."""
        return self._done

    @property
    def cancelled(self) -> bool:
        """The motion was replaced (by stop() or another move) before it was done."""
        return self._cancelled

    def __repr__(self) -> str:
        state = "done" if self._done else "cancelled" if self._cancelled else "active"
        return f"MotionHandle({state}, duration_s={self.duration_s:.3f})"
