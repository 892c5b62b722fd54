"""What skills may use of the motion layer (DESIGN §5): :class:`Motion`.

Skills see the motion layer through this protocol and nothing else (the executor's
kinematics and trajectories are its own): plan a motion and follow its handle, open a
streaming servo, read the commanded state and poses, say what the fingers hold and where
contact is meant. :class:`MotionExecutor` implements it;
a test may hand a skill any object that does.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Protocol, runtime_checkable

import numpy as np

from .handle import MotionHandle
from .servo import CartesianServo

__all__ = ["Motion"]


@runtime_checkable
class Motion(Protocol):
    """The motion layer as a skill sees it. Poses are (4, 4) world transforms; joints rad."""

    period_s: float

    @property
    def busy(self) -> bool:
        """A motion or a servo is being streamed."""

    @property
    def commanded_q(self) -> np.ndarray:
        """(n,) the latest commanded joint positions."""

    @property
    def commanded_qd(self) -> np.ndarray:
        """(n,) the latest commanded joint velocities, rad/s."""

    def frame_pose(self, q: np.ndarray | None = None, frame: str = "tcp") -> np.ndarray:
        """The pose of ``frame`` at joints ``q`` (default: the commanded joints)."""

    @property
    def joint_limits_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(n,) lower and (n,) upper joint position limits."""

    def joints_for(self, target: np.ndarray, frame: str = "tcp", q_seed: np.ndarray | None = None) -> np.ndarray:
        """The joints a move to ``target`` would end at, from ``q_seed`` (default: the
        commanded joints); nothing moves (raises Unreachable)."""

    def move_joints(self, q_goal: np.ndarray, speed: float = 1.0) -> MotionHandle:
        """Jerk-limited joint move (raises Unreachable before anything moves)."""

    def move_to_pose(self, target: np.ndarray, frame: str = "tcp", speed: float = 1.0) -> MotionHandle:
        """Joint move that puts ``frame`` at ``target``."""

    def move_linear(self, target: np.ndarray, frame: str = "tcp", speed_m_s: float = 0.05) -> MotionHandle:
        """Straight-line move of ``frame`` to ``target``."""

    def servo(self, frame: str = "tcp", max_step_m: float = 0.002, max_step_rad: float = 0.02) -> CartesianServo:
        """A streaming Cartesian servo, replacing any active motion."""

    def stop(self) -> MotionHandle:
        """Brake to rest, jerk-limited."""

    def hold_wire(self, length_m: float, tip_in_tcp: np.ndarray | None = None, radius_m: float = 0.002) -> None:
        """A wire is in the fingers: its free end counts as part of the robot in path checks."""

    def release_wire(self) -> None:
        """The fingers let go of it."""

    def close_to(self, body: str, margin_m: float) -> AbstractContextManager[None]:
        """``with motion.close_to("table", 0.0005):`` paths may pass that near the body."""

    def expect_contact(self, force_n: float) -> AbstractContextManager[None]:
        """``with motion.expect_contact(f):`` the skill touches on purpose, up to ``f`` N."""
