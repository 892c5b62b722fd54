"""The motion executor: what skills use to move the arm, one joint setpoint per tick.

A skill asks for a motion (``move_joints``, ``move_to_pose``, ``move_linear``, ``stop``)
and gets a :class:`MotionHandle`; it then yields ticks until ``handle.done``. The runner
calls :meth:`MotionExecutor.update` once per control period, which advances the active
trajectory by one period and streams its setpoint to the backend. Planning happens in the
call (on this machine class: a joint move ≈ 0.03–0.1 ms; an IK solve ≈ 0.25 ms typically,
tens of ms when no restart finds the target; a Cartesian line ≈ 20 ms per 10 cm at 5 cm/s,
see benchmarks/motion.py), and a plan that fails raises there, before anything moves,
leaving the active motion untouched.

The executor keeps its own commanded state (q, qd, qdd), starting from the measured joint
state on first use; every new motion is planned from it, velocity and acceleration
included, so replacing a motion mid-way never makes the setpoints jump.

With a :class:`~wiring_bt.motion.collision.CollisionModel`, every planned motion is checked
against the cell model before it starts (:class:`PathCollides`, nothing moves). With a
:class:`~wiring_bt.motion.monitor.ContactMonitor`, every tick of a motion or servo is
watched; on a contact the arm brakes (jerk-limited), backs off along the path it came
(:data:`RETREAT_M`), stands still (:data:`RECOVERY_HOLD_S`), and the motion fails with the
reason (``handle.failure``).
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from wiring_bt.backend import Backend

from .collision import CollisionModel, PathCollides
from .handle import MotionHandle
from .kinematics import Kinematics
from .monitor import Contact, ContactLimits, ContactMonitor
from .servo import CartesianServo
from .trajectory import JointTrajectory, Limits, plan_joint, plan_linear, plan_stop

__all__ = ["MotionExecutor", "MotionHandle"]

_END_GRACE_S = 1e-9
RETREAT_M = 0.02  # after a collision: back along the path this far (the TCP), once stopped
RECOVERY_HOLD_S = 0.8  # ... then still for this long before the motion fails
_HISTORY_TICKS = 1000  # commanded joints kept for the retreat (the last 10 s, across motions)


class MotionExecutor:
    """Plans motions from the commanded state and streams them, one setpoint per tick.

    Args:
        backend: the robot (the Backend protocol: ``joint_state()``, ``command_joints(q)``).
        kinematics: the arm's kinematics (IK for pose targets, lines).
        period_s: the control period, s: each :meth:`update` advances time by this much.
        limits: joint limits of joint moves and stops; ``Limits.panda()`` (0.3 of velocity
            and acceleration, 0.1 of jerk) by default.

        collision: the cell model that planned paths are checked against (none: unchecked).
        monitor: the contact monitor (none: contacts are not watched).
        on_event: ``on_event(name, **fields)`` for what the run log should hold (collisions).

    Raises:
        ValueError: non-positive period, or limits for another number of joints.
    """

    def __init__(
        self,
        backend: Backend,
        kinematics: Kinematics,
        period_s: float = 0.01,
        limits: Limits | None = None,
        collision: CollisionModel | None = None,
        monitor: ContactMonitor | None = None,
        on_event: Callable[..., None] | None = None,
    ):
        if not period_s > 0.0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        limits = Limits.panda() if limits is None else limits
        if limits.dof != kinematics.dof:
            raise ValueError(f"limits are for {limits.dof} joints, the arm has {kinematics.dof}")
        self.backend = backend
        self.kinematics = kinematics
        self.period_s = float(period_s)
        self.limits = limits
        self.last_update_s: float | None = None
        self._state: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._trajectory: JointTrajectory | None = None
        self._handle: MotionHandle | None = None
        self._ticks = 0  # updates since the active motion started
        self._servo: CartesianServo | None = None
        self.collision = collision
        self.monitor = monitor
        self.on_event = on_event
        self._contact_limits: ContactLimits | None = None  # a skill's own, while it expects contact
        self._history: deque[np.ndarray] = deque(maxlen=_HISTORY_TICKS)
        self._recovering: Any = None  # the handle or servo whose collision is being backed off

    @property
    def busy(self) -> bool:
        """A motion (or a servo) is being streamed."""
        return self._trajectory is not None or self._servo is not None

    def servo(self, frame: str = "tcp", max_step_m: float = 0.002, max_step_rad: float = 0.02) -> CartesianServo:
        """Open a streaming Cartesian servo (:mod:`wiring_bt.motion.servo`), replacing any
        active motion; it tracks the commanded pose until given a target.

        Args:
            frame: the frame that tracks the targets.
            max_step_m: the largest move of the target between two calls, m (2 mm: 0.2 m/s
                at one call per 10 ms tick).
            max_step_rad: the largest turn between two calls, rad.
        """
        self._cancel()
        self._trajectory = None
        if self.monitor is not None:
            self.monitor.reset()
        self._servo = CartesianServo(
            self.kinematics, self.limits, self.period_s, self.commanded_q, self.stop, frame, max_step_m, max_step_rad
        )
        return self._servo

    @property
    def commanded_q(self) -> np.ndarray:
        """(n,) the latest commanded joint positions, rad (the measured ones before any command)."""
        return self._commanded()[0].copy()

    @property
    def commanded_qd(self) -> np.ndarray:
        """(n,) the latest commanded joint velocities, rad/s."""
        return self._commanded()[1].copy()

    def hold_wire(self, length_m: float, tip_in_tcp: np.ndarray | None = None, radius_m: float = 0.002) -> None:
        """A wire is in the fingers: its free end (``length_m`` from the TCP along -x, or to
        ``tip_in_tcp`` where it was measured) counts as part of the robot in path checks."""
        if self.collision is not None:
            self.collision.hold(length_m, radius_m, tip_in_tcp)

    def release_wire(self) -> None:
        """The fingers let go: nothing held any more."""
        if self.collision is not None:
            self.collision.release()

    @contextlib.contextmanager
    def close_to(self, body: str, margin_m: float) -> Iterator[None]:
        """Within this block, planned paths may come within ``margin_m`` of cell body
        ``body`` (:meth:`CollisionModel.close_to`): fingers reaching down to the table."""
        if self.collision is None:
            yield
            return
        with self.collision.close_to(body, margin_m):
            yield

    @contextlib.contextmanager
    def expect_contact(self, force_n: float) -> Iterator[None]:
        """Within this block the contact monitor trips beyond ``force_n`` at the tool (and the
        joint limits scaled alike, :meth:`ContactLimits.scaled`): a skill that touches on
        purpose raises it; the ``expect_contact`` tree decorator sets it for any child."""
        previous = self._contact_limits
        base = self.monitor.limits if self.monitor is not None else ContactLimits()
        self._contact_limits = base.scaled(force_n)
        try:
            yield
        finally:
            self._contact_limits = previous

    def frame_pose(self, q: np.ndarray | None = None, frame: str = "tcp") -> np.ndarray:
        """(4, 4) the world pose of ``frame`` at joints ``q`` (default: the commanded ones).

        Raises:
            ValueError: unknown frame, wrong shape of ``q``.
        """
        return self.kinematics.frame_pose(self._commanded()[0] if q is None else np.asarray(q, dtype=float), frame)

    def move_joints(self, q_goal: np.ndarray, speed: float = 1.0) -> MotionHandle:
        """Jerk-limited joint move to q_goal, ending at rest.

        Args:
            q_goal: (n,) goal joint positions, rad.
            speed: fraction in (0, 1] of the executor's limits, as a time scaling (a move
                from rest at 0.5 takes twice as long).

        Returns:
            The handle of the new motion (it replaces any active one).

        Raises:
            Unreachable: q_goal (or an overshoot on the way) is outside the joint limits.
            ValueError: wrong shape, non-finite values, speed outside (0, 1].
        """
        q, qd, qdd = self._commanded()
        limits = self.limits.time_scaled(speed)
        bounds = (self.kinematics.lower_rad, self.kinematics.upper_rad)
        if np.any(np.abs(qd) > limits.velocity) or np.any(np.abs(qdd) > limits.acceleration):
            # Slowing down mid-motion: Ruckig would brake within the new, lower limits and
            # run far past (a 0.65 rad/s joint at speed 0.2 overshoots by > 1 rad). Brake
            # within the executor's limits first, then move at the new speed from rest.
            brake = plan_stop(q, qd, qdd, self.limits)
            return self._start(brake.then(plan_joint(brake.final_q, q_goal, limits, position_limits=bounds)), True)
        return self._start(plan_joint(q, q_goal, limits, qd, qdd, position_limits=bounds), True)

    def move_to_pose(self, target: np.ndarray, frame: str = "tcp", speed: float = 1.0) -> MotionHandle:
        """Joint move to a configuration that puts ``frame`` at ``target``.

        IK is seeded with the commanded joint positions, so the arm keeps its posture
        where it can.

        Args:
            target: (4, 4) goal pose of the frame, world.
            frame: the frame to place.
            speed: as in :meth:`move_joints`.

        Returns:
            The handle of the new motion.

        Raises:
            Unreachable: no IK solution, with the reason (:class:`PathCollides`: the path
                collides with the cell model).
            ValueError: unknown frame, target not a rigid transform, speed outside (0, 1].
        """
        return self.move_joints(self.joints_for(target, frame), speed)

    @property
    def joint_limits_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(n,) lower and (n,) upper joint position limits, rad (the kinematics', read-only)."""
        return self.kinematics.lower_rad, self.kinematics.upper_rad

    def joints_for(self, target: np.ndarray, frame: str = "tcp", q_seed: np.ndarray | None = None) -> np.ndarray:
        """The joints :meth:`move_to_pose` would move to, IK seeded with ``q_seed``
        (default: the commanded joint positions); nothing moves.

        Raises:
            Unreachable: no IK solution, with the reason.
        """
        seed = self._commanded()[0] if q_seed is None else np.asarray(q_seed, dtype=float)
        return self.kinematics.ik(target, seed, frame)

    def move_linear(self, target: np.ndarray, frame: str = "tcp", speed_m_s: float = 0.05) -> MotionHandle:
        """Straight-line move of ``frame`` to ``target`` (orientation by slerp).

        A line is planned from rest: if the arm is moving, it first brakes (jerk-limited)
        and the line starts where it comes to rest.

        Args:
            target: (4, 4) goal pose of the frame, world.
            frame: the frame that moves straight.
            speed_m_s: linear speed limit, m/s (acceleration and jerk limits are the
                :func:`plan_linear` defaults).

        Returns:
            The handle of the new motion.

        Raises:
            Unreachable: the line leaves the workspace or passes too close to a singularity.
            ValueError: unknown frame, target not a rigid transform, non-positive speed.
        """
        brake = plan_stop(*self._commanded(), self.limits)
        line = plan_linear(
            self.kinematics,
            brake.final_q,
            target,
            frame,
            max_speed_m_s=speed_m_s,
            period_s=self.period_s,
            joint_velocity_limit_rad_s=self.limits.velocity,
        )
        return self._start(brake.then(line) if brake.duration_s > 0.0 else line, True)

    def stop(self) -> MotionHandle:
        """Brake to rest as fast as the limits allow, replacing the active motion.

        Returns:
            The handle of the stop; already done if the arm was idle.
        """
        trajectory = plan_stop(*self._commanded(), self.limits)
        if trajectory.duration_s == 0.0:
            self._cancel()
            self._trajectory = None
            return MotionHandle(0.0, trajectory.final_q, done=True)
        return self._start(trajectory)

    def update(self, now_s: float) -> None:
        """Advance the active motion by one period and command its setpoint (or hold).

        Called once per control tick by the runner, never by skills. Exactly one
        ``backend.command_joints`` per call.

        Args:
            now_s: robot time of this tick, s (kept as ``last_update_s``; the motion
                advances by ``period_s`` per call, the runner's tick).
        """
        self.last_update_s = float(now_s)
        if self.monitor is not None and self._recovering is None and (self._servo or self._handle):
            contact = self._watch()
            if contact is not None:
                self._collide(contact)
        if self._servo is not None:
            step = self._servo.step(*self._commanded())
            self._state = (step.q, step.qd, step.qdd)
        elif self._trajectory is None or self._handle is None:
            # Holding: a constant setpoint, so the commanded state is at rest.
            q = self._commanded()[0]
            rest = np.zeros(len(q))
            self._state = (q, rest, rest)
        else:
            self._ticks += 1
            # Ticks times the period (not a running sum, which drifts), and a nanosecond of
            # grace so that a motion k periods long ends on tick k, exactly at its end state.
            elapsed_s = self._ticks * self.period_s
            if elapsed_s >= self._trajectory.duration_s - _END_GRACE_S:
                self._state = self._trajectory.at(self._trajectory.duration_s)
                self._handle._done = True
                self._trajectory, self._handle = None, None
            else:
                self._state = self._trajectory.at(elapsed_s)
        if self._recovering is not None and self._handle is None:
            self._recovering.recovering = False  # at rest where it backed off to
            self._recovering = None
        self._history.append(np.array(self._state[0]))
        self.backend.command_joints(np.array(self._state[0]))

    # -- internals -----------------------------------------------------------------------

    def _commanded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._state is None:
            measured = self.backend.joint_state()
            n = self.kinematics.dof
            q = np.array(measured.positions_rad, dtype=float)
            qd = np.array(measured.velocities_rad_s, dtype=float)
            if q.shape != (n,) or qd.shape != (n,):
                raise ValueError(f"backend joint state has shape {q.shape}, the arm has {n} joints")
            self._state = (q, qd, np.zeros(n))
        return self._state

    def _cancel(self) -> None:
        """End the active motion or servo (a new one replaces it); a back-off after a
        collision ends where the arm is (its stop is the new motion's to make)."""
        if self._recovering is not None:
            self._recovering.recovering = False
            self._recovering = None
        if self._handle is not None:
            self._handle._cancelled = True
            self._handle = None
        if self._servo is not None:
            self._servo.active = False
            self._servo = None

    def _start(self, trajectory: JointTrajectory, check: bool = False) -> MotionHandle:
        if check and self.collision is not None:
            collision = self.collision.check(trajectory, self._finger_m(), self.period_s)
            if collision is not None:
                raise PathCollides(collision)
        self._cancel()
        self._trajectory = trajectory
        self._handle = MotionHandle(trajectory.duration_s, trajectory.final_q)
        self._ticks = 0
        if self.monitor is not None:
            self.monitor.reset()
        return self._handle

    def _finger_m(self) -> float:
        """Each finger's joint position from the gripper's opening."""
        try:
            return max(0.0, float(self.backend.gripper_state().width_m) / 2)
        except Exception:  # a backend without a gripper: fingers closed
            return 0.0

    def _watch(self) -> Contact | None:
        assert self.monitor is not None
        state = self.backend.joint_state()
        try:
            wrench = self.backend.wrist_wrench()
        except Exception:  # no wrist sensor: the joint torques alone
            wrench = None
        return self.monitor.update(state, wrench, self._contact_limits or self.monitor.limits)

    def _collide(self, contact: Contact) -> None:
        """Brake, back off along the path it came, fail the motion (or servo) with the reason."""
        assert self.monitor is not None  # only the monitor reports contacts
        owner: Any = self._servo if self._servo is not None else self._handle
        brake = plan_stop(*self._commanded(), self.limits)
        back = self._retreat_target(brake.final_q)
        path = brake
        if back is not None:
            retreat = plan_joint(brake.final_q, back, self.limits.time_scaled(0.5))
            path = brake.then(retreat)
        # Then stand still a moment before the motion fails: whatever was hit (a person's
        # hand) may withdraw before the skill or its retry moves again.
        rest = (path.final_q, np.zeros(len(path.final_q)), np.zeros(len(path.final_q)))
        path = path.then(JointTrajectory(RECOVERY_HOLD_S, lambda t_s: rest, rest, rest))
        moved_mm = (
            0.0
            if back is None
            else 1000 * float(np.linalg.norm(self.frame_pose(back)[:3, 3] - self.frame_pose(brake.final_q)[:3, 3]))
        )
        rising = contact.detected_s - contact.began_s
        reason = (
            f"{contact.describe()}{f' (rising for {rising:.2f} s)' if rising >= 0.015 else ''}; "
            f"stopped in {brake.duration_s:.2f} s and backed off {moved_mm:.0f} mm"
        )
        if self.on_event is not None:
            self.on_event(
                "motion.collision",
                force_n=round(self.monitor.peak_force_n, 2),
                torques_nm=[round(float(t), 2) for t in contact.torques_nm],
                joint=contact.joint,
                began_s=round(contact.began_s, 3),
                detected_s=round(contact.detected_s, 3),
                stop_s=round(brake.duration_s, 3),
                retreat_mm=round(moved_mm, 1),
                level="warning",
            )
        if self._servo is not None:
            self._servo.active = False
            self._servo = None
        self._trajectory = path
        recovery = MotionHandle(path.duration_s, path.final_q)
        self._handle, self._ticks = recovery, 0
        owner.failure, owner.recovering = reason, True
        if isinstance(owner, MotionHandle):
            owner._cancelled = False
        self._recovering = owner

    def _retreat_target(self, from_q: np.ndarray) -> np.ndarray | None:
        """The latest commanded configuration at least RETREAT_M (TCP) back along the path."""
        here = self.frame_pose(from_q)[:3, 3]
        for q in reversed(self._history):
            if np.linalg.norm(self.frame_pose(q)[:3, 3] - here) >= RETREAT_M:
                return q
        return self._history[0] if self._history else None
