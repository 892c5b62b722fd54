"""A streaming Cartesian servo for closed-loop skills (insertion, tactile following).

A skill opens one with :meth:`MotionExecutor.servo` and, each tick, hands it a target pose
(:meth:`CartesianServo.track`) or a small correction of the current one
(:meth:`CartesianServo.nudge`). Once per tick the executor moves the commanded joints
towards the joint solution of the latest target with Ruckig's online generator, so the
setpoints never exceed the executor's joint velocity, acceleration and jerk limits, however
the target moves; a target that moves smoothly is followed with the solution's rate as
feed-forward. The servo refuses, with a reason and before anything moves, a step it cannot
keep: a jump larger than its per-tick step, a pose no IK solution near the current joints
reaches (it never jumps to another branch of the arm's solutions), a solution that would
swing a joint further than its limits allow in one tick. On halt (:meth:`stop`, the
runner's brake) the arm comes to a jerk-limited stop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import ruckig

from wiring_bt.errors import MotionRefused

from .handle import MotionHandle
from .kinematics import Kinematics, Unreachable
from .trajectory import Limits

__all__ = ["CartesianServo", "ServoRefused", "ServoStep"]

# IK per tick starts from the previous solution and must converge from there: a restart
# from a random configuration could land on another branch and swing the arm.
_IK_ITERATIONS = 30
_POSITION_TOL_M = 1e-6
_ANGLE_TOL_RAD = 1e-5
# The joint velocity asked of Ruckig: the target's rate plus this gain times the joint error.
GAIN_PER_S = 20.0  # 1/s: a 50 ms time constant (10 and 30 gave 0.07 and 0.02 mm on the test circle)


class ServoRefused(MotionRefused):
    """A servo target the servo will not take; ``reason`` says why. The previous target stays.
    ``too_fast``: only because a joint would have to move faster than its limit within the
    tick (a shorter step toward the same target may be taken)."""

    def __init__(self, reason: str, too_fast: bool = False):
        super().__init__(reason)
        self.too_fast = too_fast


@dataclass(frozen=True)
class ServoStep:
    """What one tick of the servo commanded (for logs and tests).

    Attributes:
        q, qd, qdd: (n,) commanded joint positions, rad, velocities, rad/s, accelerations, rad/s².
        error_m: distance from the commanded frame to the target, m.
        error_rad: angle from the commanded frame's orientation to the target's, rad.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    error_m: float
    error_rad: float


class CartesianServo:
    """Made by :meth:`MotionExecutor.servo`; see the module docstring.

    Args:
        kinematics: the arm's kinematics.
        limits: the joint limits every setpoint keeps.
        period_s: the control period (one :meth:`step` per period).
        start_q: (n,) the commanded joints it starts from, rad.
        stop: brings the arm to a controlled stop (the executor's).
        frame: the frame that tracks the target (``tcp`` by default).
        max_step_m: the largest move of the target between two calls, m.
        max_step_rad: the largest turn of the target between two calls, rad.
    """

    def __init__(
        self,
        kinematics: Kinematics,
        limits: Limits,
        period_s: float,
        start_q: np.ndarray,
        stop: Callable[[], MotionHandle],
        frame: str = "tcp",
        max_step_m: float = 0.002,
        max_step_rad: float = 0.02,
    ):
        if not (max_step_m > 0 and max_step_rad > 0):
            raise ValueError(f"servo steps must be positive, got {max_step_m} m, {max_step_rad} rad")
        self.kinematics, self.limits, self.period_s = kinematics, limits, float(period_s)
        self._stop = stop
        self.frame = frame
        self.max_step_m = float(max_step_m)
        self.max_step_rad = float(max_step_rad)
        q = np.array(start_q, dtype=float)
        self._target = kinematics.frame_pose(q, frame)
        self._goal_q = q
        self._tick_goal_q = q  # the goal when the last tick was commanded
        self._goal_rate = np.zeros(len(q))
        self._fresh = False  # a new target since the last tick
        self.active = True
        self.failure: str | None = None  # set by the executor when a contact stopped it
        self.recovering = False  # ... and True while it backs off
        self.gain_per_s = GAIN_PER_S
        self.last: ServoStep | None = None
        self._otg = ruckig.Ruckig(limits.dof, self.period_s)
        self._input = ruckig.InputParameter(limits.dof)
        self._input.max_velocity = limits.velocity.tolist()
        self._input.max_acceleration = limits.acceleration.tolist()
        self._input.max_jerk = limits.jerk.tolist()
        # Each joint time-optimal on its own: synchronised to one duration, a joint whose
        # shortest time jumps (Ruckig's blocked intervals) made every other joint brake at
        # full deceleration for a tick (3 mm of tracking error on a 63 mm/s circle, measured).
        self._input.synchronization = ruckig.Synchronization.No
        self._input.control_interface = ruckig.ControlInterface.Velocity
        self._input.target_acceleration = [0.0] * limits.dof
        self._output = ruckig.OutputParameter(limits.dof)

    @property
    def target(self) -> np.ndarray:
        """(4, 4) the pose being tracked, world."""
        return self._target.copy()

    def track(self, target: np.ndarray) -> None:
        """Track ``target`` (a (4, 4) world pose of the frame) from the next tick on.

        Raises:
            ServoRefused: the servo is stopped; the target jumps more than a step from the
                previous one; no IK solution near the current joints; a joint would have to
                move faster than its velocity limit allows in one tick.
        """
        if not self.active:
            raise ServoRefused(f"collision: {self.failure}" if self.failure else "the servo is stopped: open a new one")
        target = np.asarray(target, dtype=float)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            raise ServoRefused("a servo target is a finite (4, 4) pose")
        moved_m = float(np.linalg.norm(target[:3, 3] - self._target[:3, 3]))
        turned_rad = float(np.linalg.norm(pin.log3(self._target[:3, :3].T @ target[:3, :3])))
        if moved_m > self.max_step_m * (1 + 1e-9) or turned_rad > self.max_step_rad * (1 + 1e-9):
            raise ServoRefused(
                f"a step of {1000 * moved_m:.1f} mm, {np.degrees(turned_rad):.1f}° is more than the servo's "
                f"{1000 * self.max_step_m:.1f} mm, {np.degrees(self.max_step_rad):.1f}° per call"
            )
        kinematics = self.kinematics
        try:
            goal_q = kinematics.ik(
                target,
                self._goal_q,
                self.frame,
                position_tol_m=_POSITION_TOL_M,
                angle_tol_rad=_ANGLE_TOL_RAD,
                max_iterations=_IK_ITERATIONS,
                restarts=0,
            )
        except Unreachable as exc:
            raise ServoRefused(f"no joint solution near the current one: {exc.reason}") from exc
        except ValueError as exc:
            raise ServoRefused(str(exc)) from exc
        period, limits = self.period_s, self.limits
        rate = (goal_q - self._tick_goal_q) / period
        worst = int(np.argmax(np.abs(rate) / limits.velocity))
        if abs(rate[worst]) > limits.velocity[worst]:
            raise ServoRefused(
                f"joint {worst + 1} would have to move {abs(rate[worst]):.2f} rad/s for this step "
                f"(limit {limits.velocity[worst]:.2f}): near a singularity or a joint limit",
                too_fast=True,
            )
        self._target = target.copy()
        self._goal_rate = rate
        self._goal_q = goal_q
        self._fresh = True

    def nudge(
        self,
        translation_m: np.ndarray | tuple[float, float, float],
        rotation_rad: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
        frame: str = "target",
    ) -> None:
        """Move the target by a small correction: a translation and a rotation vector,
        expressed in the target's own axes (``frame="target"``) or the world's (``"world"``).

        Raises:
            ServoRefused: as :meth:`track`.
            ValueError: ``frame`` is neither.
        """
        delta = np.eye(4)
        delta[:3, :3] = pin.exp3(np.asarray(rotation_rad, dtype=float))
        delta[:3, 3] = np.asarray(translation_m, dtype=float)
        if frame == "target":
            self.track(self._target @ delta)
        elif frame == "world":
            moved = self._target.copy()
            moved[:3, :3] = delta[:3, :3] @ moved[:3, :3]
            moved[:3, 3] += delta[:3, 3]
            self.track(moved)
        else:
            raise ValueError(f"nudge frame is 'target' or 'world', got {frame!r}")

    def settled(self, position_tol_m: float = 1e-4, velocity_tol_rad_s: float = 1e-3) -> bool:
        """The commanded frame is on the target and the joints (almost) at rest."""
        last = self.last
        return (
            last is not None and last.error_m <= position_tol_m and float(np.max(np.abs(last.qd))) <= velocity_tol_rad_s
        )

    def stop(self) -> MotionHandle:
        """Bring the arm to a jerk-limited stop and close the servo."""
        self.active = False
        return self._stop()

    # -- the executor's side ---------------------------------------------------------------
    def step(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> ServoStep:
        """One tick from the commanded state: the next setpoint (called by the executor)."""
        inputs = self._input
        inputs.current_position, inputs.current_velocity = q.tolist(), qd.tolist()
        inputs.current_acceleration = qdd.tolist()
        limit = self.limits.velocity
        feed_forward = self._goal_rate if self._fresh else np.zeros(len(q))
        # The setpoint after this tick should be the goal: the feed-forward covers this
        # tick's move of the goal, the gain closes what was left from before it.
        behind = self._goal_q - feed_forward * self.period_s - q
        wanted = np.clip(feed_forward + self.gain_per_s * behind, -limit, limit)
        inputs.target_velocity = wanted.tolist()
        result = self._otg.update(inputs, self._output)  # RuckigError: invalid input, a bug
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):  # pragma: no cover
            # Any velocity within the limits is reachable: this would be a bug.
            raise RuntimeError(f"Ruckig found no servo step ({result.name})")
        out = self._output
        new = (np.array(out.new_position), np.array(out.new_velocity), np.array(out.new_acceleration))
        self._fresh = False
        self._tick_goal_q = self._goal_q
        pose = self.kinematics.frame_pose(new[0], self.frame)
        error_m = float(np.linalg.norm(pose[:3, 3] - self._target[:3, 3]))
        error_rad = float(np.linalg.norm(pin.log3(pose[:3, :3].T @ self._target[:3, :3])))
        self.last = ServoStep(new[0], new[1], new[2], error_m, error_rad)
        return self.last
