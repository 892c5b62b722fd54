"""Jerk-limited joint trajectories (Ruckig) and straight Cartesian lines tracked by IK.

Every planner returns a :class:`JointTrajectory`: a duration and ``at(t) -> (q, qd, qdd)``,
whether it wraps a Ruckig offline trajectory (joint moves, stops) or joint samples taken
along a Cartesian line. Units: rad, rad/s, rad/s², rad/s³, s; Cartesian m, m/s, rad.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import ruckig

from .kinematics import Kinematics, Unreachable, format_point_m

__all__ = [
    "PANDA_ACCELERATION_LIMIT_RAD_S2",
    "PANDA_JERK_LIMIT_RAD_S3",
    "PANDA_VELOCITY_LIMIT_RAD_S",
    "JointTrajectory",
    "Limits",
    "plan_joint",
    "plan_linear",
    "plan_stop",
]

# Franka Emika Panda joint limits, "Robot and interface specifications" (Franka Control
# Interface documentation, limits for Panda). The velocities are the URDF's as well.
PANDA_VELOCITY_LIMIT_RAD_S = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
PANDA_ACCELERATION_LIMIT_RAD_S2 = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
PANDA_JERK_LIMIT_RAD_S3 = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)

# Position, velocity and acceleration a trajectory may end off its target by: Ruckig's
# own end-state precision is ~1e-12; beyond this something is wrong.
_END_TOLERANCE = 1e-8
# Below this every joint counts as at rest (rad/s, rad/s²): a stop is then a no-op.
_REST_TOLERANCE = 1e-9
# IK tolerances while tracking a line: tighter than the default so that the sampled TCP
# speed (finite differences of 0.5 mm steps at 5 cm/s) is not dominated by IK error.
_TRACK_POSITION_TOL_M = 1e-6
_TRACK_ANGLE_TOL_RAD = 1e-5
_TRACK_MAX_ITERATIONS = 30

# A line shorter than this (m) and a rotation smaller than this (rad) count as nothing to do.
_ZERO_PATH = 1e-9

State = tuple[np.ndarray, np.ndarray, np.ndarray]  # (q, qd, qdd), (n,) each


# eq=False: with array fields the generated __eq__ would raise ("truth value of an array
# is ambiguous"); compare the arrays themselves where needed.
@dataclass(frozen=True, eq=False)
class Limits:
    """Per-joint kinematic limits of a trajectory.

    Attributes:
        velocity: (n,) rad/s.
        acceleration: (n,) rad/s².
        jerk: (n,) rad/s³.
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    def __post_init__(self) -> None:
        shapes = set()
        for name in ("velocity", "acceleration", "jerk"):
            values = np.array(getattr(self, name), dtype=float)
            if values.ndim != 1 or not np.all(np.isfinite(values)) or np.any(values <= 0):
                raise ValueError(f"Limits.{name} must be a 1-D array of positive numbers, got {values}")
            values.setflags(write=False)
            object.__setattr__(self, name, values)
            shapes.add(values.shape)
        if len(shapes) != 1:
            raise ValueError(f"Limits arrays must have one length, got shapes {sorted(shapes)}")

    @classmethod
    def panda(cls, scale_velocity: float = 0.3, scale_acceleration: float = 0.3, scale_jerk: float = 0.1) -> Limits:
        """A fraction of the Panda datasheet limits.

        The defaults are conservative on purpose: 0.3 of velocity and acceleration and 0.1
        of jerk keep the simulated arm (position-controlled) tracking its setpoints closely
        and a real one far from its reflex thresholds, at 0.65–0.78 rad/s per joint.

        Args:
            scale_velocity: fraction of the datasheet velocity limits, (0, 1].
            scale_acceleration: fraction of the acceleration limits, (0, 1].
            scale_jerk: fraction of the jerk limits, (0, 1].

        Raises:
            ValueError: a scale outside (0, 1].
        """
        for name, scale in (
            ("velocity", scale_velocity),
            ("acceleration", scale_acceleration),
            ("jerk", scale_jerk),
        ):
            if not 0.0 < scale <= 1.0:
                raise ValueError(f"scale_{name} must be in (0, 1], got {scale}")
        return cls(
            velocity=scale_velocity * np.array(PANDA_VELOCITY_LIMIT_RAD_S),
            acceleration=scale_acceleration * np.array(PANDA_ACCELERATION_LIMIT_RAD_S2),
            jerk=scale_jerk * np.array(PANDA_JERK_LIMIT_RAD_S3),
        )

    @property
    def dof(self) -> int:
        return len(self.velocity)

    def time_scaled(self, speed: float) -> Limits:
        """Limits under which a rest-to-rest move takes 1/speed as long (v·s, a·s², j·s³).

        Raises:
            ValueError: speed outside (0, 1].
        """
        if not 0.0 < speed <= 1.0:
            raise ValueError(f"speed must be in (0, 1] (a fraction of the limits), got {speed}")
        return Limits(self.velocity * speed, self.acceleration * speed**2, self.jerk * speed**3)


class JointTrajectory:
    """A joint trajectory in time: ``duration_s`` and ``at(t) -> (q, qd, qdd)``.

    Build one with :func:`plan_joint`, :func:`plan_linear`, :func:`plan_stop`,
    :meth:`hold` or :meth:`then`. ``at`` clamps t to [0, duration] and returns the exact
    start and end states there (the end at rest for every planner here).
    """

    __slots__ = ("_duration_s", "_end", "_sample", "_start")

    def __init__(self, duration_s: float, sample: Callable[[float], State], start: State, end: State):
        """A trajectory from its sampler (planners build these; see the class doc).

        Args:
            duration_s: length, s (≥ 0).
            sample: the state at a time 0 < t < duration_s.
            start: the exact state at t = 0.
            end: the exact state at t = duration_s.
        """
        self._duration_s = float(duration_s)
        self._sample = sample
        self._start = tuple(_read_only(x) for x in start)
        self._end = tuple(_read_only(x) for x in end)

    @property
    def duration_s(self) -> float:
        return self._duration_s

    @property
    def start_q(self) -> np.ndarray:
        """(n,) rad at t = 0."""
        return self._start[0]

    @property
    def final_q(self) -> np.ndarray:
        """(n,) rad at t = duration_s."""
        return self._end[0]

    def at(self, t_s: float) -> State:
        """The state at time t.

        Args:
            t_s: time since the start, s; clamped to [0, duration_s].

        Returns:
            (q rad, qd rad/s, qdd rad/s²), (n,) each (read-only at the two ends).
        """
        if t_s <= 0.0:
            return self._start
        if t_s >= self._duration_s:
            return self._end
        return self._sample(t_s)

    @classmethod
    def hold(cls, q: np.ndarray) -> JointTrajectory:
        """Zero-length trajectory that stays at q (at rest)."""
        rest = (np.asarray(q, dtype=float), np.zeros(len(q)), np.zeros(len(q)))
        return cls(0.0, lambda t_s: rest, rest, rest)

    def then(self, other: JointTrajectory) -> JointTrajectory:
        """This trajectory followed by ``other`` (which should start where this one ends)."""
        first_s = self._duration_s

        def sample(t_s: float) -> State:
            return self.at(t_s) if t_s < first_s else other.at(t_s - first_s)

        return JointTrajectory(first_s + other.duration_s, sample, self._start, other._end)


def plan_joint(
    q0: np.ndarray,
    q1: np.ndarray,
    limits: Limits,
    qd0: np.ndarray | None = None,
    qdd0: np.ndarray | None = None,
    position_limits: tuple[np.ndarray, np.ndarray] | None = None,
) -> JointTrajectory:
    """Time-optimal jerk-limited move to q1, ending at rest, all joints synchronised.

    Args:
        q0: (n,) start positions, rad.
        q1: (n,) goal positions, rad.
        limits: velocity, acceleration and jerk limits. A start velocity above them is
            allowed: Ruckig brakes into them first.
        qd0: (n,) start velocities, rad/s (zero by default).
        qdd0: (n,) start accelerations, rad/s² (zero by default).
        position_limits: (lower, upper) (n,) rad; when given the goal and the whole
            trajectory must stay within them.

    Returns:
        The trajectory, exactly (q1, 0, 0) at its end.

    Raises:
        Unreachable: the goal, or the path to it (overshoot from the start velocity), leaves
            ``position_limits``.
        ValueError: inconsistent shapes, non-finite values, or Ruckig found no trajectory.
    """
    n = limits.dof
    q0, q1 = _vector(q0, n, "q0"), _vector(q1, n, "q1")
    qd0 = np.zeros(n) if qd0 is None else _vector(qd0, n, "qd0")
    qdd0 = np.zeros(n) if qdd0 is None else _vector(qdd0, n, "qdd0")
    if position_limits is not None:
        lower, upper = position_limits
        _check_within("goal", q1, q1, lower, upper)
    inputs = ruckig.InputParameter(n)
    # Ruckig's Python binding takes lists ~4x faster than numpy arrays (≈ 0.3 vs 1.2 µs each).
    inputs.current_position, inputs.current_velocity = q0.tolist(), qd0.tolist()
    inputs.current_acceleration, inputs.target_position = qdd0.tolist(), q1.tolist()
    inputs.target_velocity = inputs.target_acceleration = [0.0] * n
    trajectory = _calculate(inputs, limits)
    if position_limits is not None and (qd0.any() or qdd0.any()):
        # From rest to rest every joint moves monotonically (Ruckig never overshoots a
        # target at rest, pantor/ruckig#22), so the goal check above is enough; from a
        # moving start the path may swing past either end.
        _check_within("move", *_position_range(trajectory), lower, upper)
    rest = np.zeros(n)
    return _wrap(trajectory, (q0, qd0, qdd0), (q1, rest, rest))


def plan_stop(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, limits: Limits) -> JointTrajectory:
    """Jerk-limited braking to rest from the given state, as fast as the limits allow.

    Args:
        q: (n,) positions, rad.
        qd: (n,) velocities, rad/s.
        qdd: (n,) accelerations, rad/s².
        limits: acceleration and jerk limits of the braking (velocity is only decreased).

    Returns:
        The trajectory; at its end velocity and acceleration are exactly zero. Zero-length
        (a hold) if already at rest.

    Raises:
        ValueError: inconsistent shapes, non-finite values, or Ruckig found no trajectory.
    """
    n = limits.dof
    q, qd, qdd = _vector(q, n, "q"), _vector(qd, n, "qd"), _vector(qdd, n, "qdd")
    if np.all(np.abs(qd) <= _REST_TOLERANCE) and np.all(np.abs(qdd) <= _REST_TOLERANCE):
        return JointTrajectory.hold(q)
    inputs = ruckig.InputParameter(n)
    inputs.control_interface = ruckig.ControlInterface.Velocity
    inputs.current_position, inputs.current_velocity = q.tolist(), qd.tolist()
    inputs.current_acceleration = qdd.tolist()
    inputs.target_velocity = inputs.target_acceleration = [0.0] * n
    trajectory = _calculate(inputs, limits)
    final_q = np.array(trajectory.at_time(trajectory.duration)[0])
    rest = np.zeros(n)
    return _wrap(trajectory, (q, qd, qdd), (final_q, rest, rest))


def plan_linear(
    kin: Kinematics,
    q0: np.ndarray,
    target: np.ndarray,
    frame: str = "tcp",
    max_speed_m_s: float = 0.05,
    max_acceleration_m_s2: float = 0.25,
    max_jerk_m_s3: float = 2.5,
    max_angular_speed_rad_s: float = 0.5,
    period_s: float = 0.01,
    joint_velocity_limit_rad_s: np.ndarray | None = None,
) -> JointTrajectory:
    """A straight line of ``frame`` to ``target``, from rest to rest.

    The position moves along the segment and the orientation by slerp, both driven by one
    path parameter s ∈ [0, 1] whose 1-D Ruckig profile keeps the linear speed, acceleration
    and jerk, and the angular speed, within the given limits (the angular acceleration and
    jerk limits are the linear ones times max_angular_speed / max_speed). At every sample
    (spacing ≤ period_s) IK, seeded with the previous sample, finds the joints; between
    samples the joints are interpolated (cubic Hermite).

    Args:
        kin: the arm's kinematics.
        q0: (n,) start joint positions, rad (the arm at rest there).
        target: (4, 4) goal pose of the frame, world.
        frame: the frame that moves straight.
        max_speed_m_s: linear speed limit, m/s.
        max_acceleration_m_s2: linear acceleration limit, m/s².
        max_jerk_m_s3: linear jerk limit, m/s³.
        max_angular_speed_rad_s: angular speed limit, rad/s.
        period_s: largest spacing of the IK samples, s (the control period).
        joint_velocity_limit_rad_s: (n,) joint speeds the line may need; the URDF limits by default.

    Returns:
        The joint trajectory; the frame's pose at its end is the target (within IK tolerance).

    Raises:
        Unreachable: the target is out of reach, a sample has no IK solution near the
            previous one, or a joint would need more than its velocity limit (a singularity).
        ValueError: non-positive limits or period, bad shapes.
    """
    for name, value in (
        ("max_speed_m_s", max_speed_m_s),
        ("max_acceleration_m_s2", max_acceleration_m_s2),
        ("max_jerk_m_s3", max_jerk_m_s3),
        ("max_angular_speed_rad_s", max_angular_speed_rad_s),
        ("period_s", period_s),
    ):
        if not value > 0.0:
            raise ValueError(f"{name} must be positive, got {value}")
    q0 = _vector(q0, kin.dof, "q0")
    joint_speed_limit = kin.velocity_limit_rad_s if joint_velocity_limit_rad_s is None else joint_velocity_limit_rad_s
    kin.check_reach(target, frame)
    start = kin.frame_pose(q0, frame)
    start_p, start_r = start[:3, 3], start[:3, :3]
    goal_p, goal_r = np.asarray(target, dtype=float)[:3, 3], np.asarray(target, dtype=float)[:3, :3]
    length_m = float(np.linalg.norm(goal_p - start_p))
    rotation_vector = pin.log3(start_r.T @ goal_r)
    angle_rad = float(np.linalg.norm(rotation_vector))

    # Limits of the path parameter s (1/s, 1/s², 1/s³): the tighter of position and rotation.
    angular_ratio = max_angular_speed_rad_s / max_speed_m_s
    bounds = np.full(3, np.inf)
    for amount, scale in ((length_m, 1.0), (angle_rad, angular_ratio)):
        if amount > _ZERO_PATH:
            bounds = np.minimum(
                bounds, scale * np.array([max_speed_m_s, max_acceleration_m_s2, max_jerk_m_s3]) / amount
            )
    if not np.all(np.isfinite(bounds)):
        # Already there: a line of zero length.
        return JointTrajectory.hold(q0)
    inputs = ruckig.InputParameter(1)
    inputs.current_position, inputs.target_position = [0.0], [1.0]
    profile = _calculate(inputs, Limits(bounds[:1], bounds[1:2], bounds[2:]))
    steps = max(1, math.ceil(profile.duration / period_s))
    spacing_s = profile.duration / steps

    positions = np.empty((steps + 1, kin.dof))
    positions[0] = q0
    pose = np.eye(4)
    for k in range(1, steps + 1):
        s = 1.0 if k == steps else profile.at_time(k * spacing_s)[0][0]
        pose[:3, 3] = start_p + s * (goal_p - start_p)
        pose[:3, :3] = start_r @ pin.exp3(s * rotation_vector)
        try:
            positions[k] = kin.ik(
                pose,
                positions[k - 1],
                frame,
                position_tol_m=_TRACK_POSITION_TOL_M,
                angle_tol_rad=_TRACK_ANGLE_TOL_RAD,
                max_iterations=_TRACK_MAX_ITERATIONS,
                restarts=0,
            )
        except Unreachable as exc:
            # Both ends lie in the (convex) reach sphere, so the line does too: what stops
            # the tracking is a joint limit or a singularity, not the reach.
            raise Unreachable(
                f"the straight line cannot be followed at {100 * s:.0f} % of the path, at "
                f"{format_point_m(pose[:3, 3])}: no joint configuration near the previous one "
                "reaches it (a joint limit or a singularity is in the way)"
            ) from exc
        speed = np.abs(positions[k] - positions[k - 1]) / spacing_s
        fastest = int(np.argmax(speed / joint_speed_limit))
        if speed[fastest] > joint_speed_limit[fastest]:
            raise Unreachable(
                f"the straight line needs joint {fastest + 1} at {speed[fastest]:.2f} rad/s "
                f"(limit {joint_speed_limit[fastest]:.2f} rad/s) at {100 * s:.0f} % of the path: "
                "too close to a singularity"
            )
    return _sampled(positions, spacing_s)


# -- internals ---------------------------------------------------------------------------


def _calculate(inputs: ruckig.InputParameter, limits: Limits) -> ruckig.Trajectory:
    """Ruckig offline calculation; ValueError unless it succeeded."""
    n = inputs.degrees_of_freedom
    if limits.dof != n:
        raise ValueError(f"limits are for {limits.dof} joints, the problem has {n}")
    inputs.max_velocity, inputs.max_acceleration = limits.velocity.tolist(), limits.acceleration.tolist()
    inputs.max_jerk = limits.jerk.tolist()
    trajectory = ruckig.Trajectory(n)
    try:
        result = ruckig.Ruckig(n).calculate(inputs, trajectory)
    except ruckig.RuckigError as exc:  # invalid input: non-finite values and the like
        raise ValueError(f"Ruckig rejected the problem: {exc}") from exc
    # An offline calculation reports success as Working (Finished is for online updates).
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ValueError(f"Ruckig found no trajectory ({result.name})")
    return trajectory


def _position_range(trajectory: ruckig.Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) position of each DoF over the trajectory, (n,) each.

    Computed from the jerk profiles: ``Trajectory.position_extrema`` of Ruckig community
    editions misses extrema inside a phase (pantor/ruckig#215, fixed in Pro only), e.g. the
    overshoot when starting fast towards a nearby goal.
    """
    start = np.array(trajectory.at_time(0.0)[0])
    lowest, highest = start.copy(), start.copy()
    for section in trajectory.profiles:
        phases = [[(pr.t, pr.j, pr.p[:-1], pr.v[:-1], pr.a[:-1]) for pr in section]]
        brakes = [pr.brake for pr in section]
        if any(b.duration > 0.0 for b in brakes):  # a start state beyond the limits is braked first
            phases.append([(b.t, b.j, b.p, b.v, b.a) for b in brakes])
        for phase in phases:
            t, j, p, v, a = (np.array(x) for x in zip(*phase, strict=True))  # (dofs, phases) each
            candidates = [p, p + t * (v + t * (a / 2 + t * j / 6))]
            # Interior extrema: where v + a·τ + j·τ²/2 = 0 for 0 < τ < t.
            with np.errstate(divide="ignore", invalid="ignore"):
                root = np.sqrt(np.maximum(a * a - 2 * j * v, 0.0))
                for tau in ((-a + root) / j, (-a - root) / j, -v / a):
                    tau = np.where(np.isfinite(tau) & (tau > 0) & (tau < t), tau, 0.0)
                    candidates.append(p + tau * (v + tau * (a / 2 + tau * j / 6)))
            # Phases of zero length carry no state (a brake's unused one reads all zeros).
            used = t > 0.0
            values = np.stack(candidates)
            np.minimum(lowest, np.where(used, values, np.inf).min(axis=(0, 2)), out=lowest)
            np.maximum(highest, np.where(used, values, -np.inf).max(axis=(0, 2)), out=highest)
    return lowest, highest


def _wrap(trajectory: ruckig.Trajectory, start: State, end: State) -> JointTrajectory:
    """A Ruckig trajectory as a JointTrajectory whose end state is exactly ``end``."""
    reached = np.array(trajectory.at_time(trajectory.duration))
    if np.abs(reached - np.array(end)).max() > _END_TOLERANCE:
        raise ValueError(f"Ruckig trajectory ends at {reached.tolist()}, not at {np.array(end).tolist()}")

    def sample(t_s: float) -> State:
        q, qd, qdd = trajectory.at_time(t_s)
        return np.array(q), np.array(qd), np.array(qdd)

    return JointTrajectory(trajectory.duration, sample, start, end)


def _sampled(positions: np.ndarray, spacing_s: float) -> JointTrajectory:
    """Joint samples (N+1, n) at uniform spacing, at rest at both ends, as a trajectory.

    Velocities at the samples are central differences; between samples q is the cubic
    Hermite interpolant of (q, qd) (so qd is continuous) and qdd is linear.
    """
    velocities = np.zeros_like(positions)
    accelerations = np.zeros_like(positions)
    velocities[1:-1] = (positions[2:] - positions[:-2]) / (2.0 * spacing_s)
    accelerations[1:-1] = (positions[2:] - 2.0 * positions[1:-1] + positions[:-2]) / spacing_s**2
    steps = len(positions) - 1

    def sample(t_s: float) -> State:
        k = min(int(t_s / spacing_s), steps - 1)
        u = t_s / spacing_s - k
        q0, q1, v0, v1 = (
            positions[k],
            positions[k + 1],
            velocities[k] * spacing_s,
            velocities[k + 1] * spacing_s,
        )
        u2, u3 = u * u, u * u * u
        q = (2 * u3 - 3 * u2 + 1) * q0 + (u3 - 2 * u2 + u) * v0 + (-2 * u3 + 3 * u2) * q1 + (u3 - u2) * v1
        qd = (
            (6 * u2 - 6 * u) * q0 + (3 * u2 - 4 * u + 1) * v0 + (-6 * u2 + 6 * u) * q1 + (3 * u2 - 2 * u) * v1
        ) / spacing_s
        qdd = (1 - u) * accelerations[k] + u * accelerations[k + 1]
        return q, qd, qdd

    rest = np.zeros(positions.shape[1])
    return JointTrajectory(steps * spacing_s, sample, (positions[0], rest, rest), (positions[-1], rest, rest))


def _check_within(what: str, lowest: np.ndarray, highest: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
    for joint, (low, high, lo, hi) in enumerate(zip(lowest, highest, lower, upper, strict=True)):
        if low < lo - _END_TOLERANCE or high > hi + _END_TOLERANCE:
            value = low if low < lo - _END_TOLERANCE else high
            raise Unreachable(
                f"the {what} takes joint {joint + 1} to {value:.3f} rad, outside its limits [{lo:.3f}, {hi:.3f}] rad"
            )


def _vector(values: np.ndarray, n: int, name: str) -> np.ndarray:
    array = np.array(values, dtype=float)
    if array.shape != (n,) or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be {n} finite numbers, got {values!r}")
    return array


def _read_only(values: np.ndarray) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array
