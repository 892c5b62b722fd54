"""Motion layer: kinematics and IK, Ruckig trajectories within their limits, Cartesian lines,
and the executor streaming one setpoint per tick against a recording backend."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
import ruckig

from wiring_bt.backend import JointState
from wiring_bt.motion import (
    JointTrajectory,
    Kinematics,
    Limits,
    MotionExecutor,
    Unreachable,
    plan_joint,
    plan_linear,
    plan_stop,
)
from wiring_bt.motion.trajectory import PANDA_VELOCITY_LIMIT_RAD_S, _position_range
from wiring_bt.robot import PANDA_HOME_RAD

PERIOD_S = 0.01
# Relative slack on limit checks: Ruckig's profiles touch the limits to rounding error.
LIMIT_SLACK = 1e-6


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


@pytest.fixture(scope="module")
def limits() -> Limits:
    return Limits.panda()


def angle_between(r_a: np.ndarray, r_b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(r_a.T @ r_b)))


def pose_at(kin: Kinematics, position_m, q=PANDA_HOME_RAD) -> np.ndarray:
    """The home TCP orientation (pointing down) at another position."""
    target = kin.frame_pose(q)
    target[:3, 3] = position_m
    return target


def sample(trajectory: JointTrajectory, dt_s: float) -> tuple[np.ndarray, ...]:
    """(t, q, qd, qdd) sampled every dt_s from 0 to the end, both included (the last step
    between dt_s / 2 and 1.5 dt_s, so that finite differences stay meaningful)."""
    times = np.append(np.arange(0.0, trajectory.duration_s - dt_s / 2, dt_s), trajectory.duration_s)
    q, qd, qdd = (np.array(x) for x in zip(*(trajectory.at(t) for t in times), strict=True))
    return times, q, qd, qdd


def assert_within_limits(trajectory: JointTrajectory, limits: Limits, velocity_bound=None) -> None:
    dt_s = 1e-3
    times, q, qd, qdd = sample(trajectory, dt_s)
    velocity_bound = limits.velocity if velocity_bound is None else velocity_bound
    assert np.all(np.abs(qd) <= velocity_bound * (1 + LIMIT_SLACK))
    assert np.all(np.abs(qdd) <= limits.acceleration * (1 + LIMIT_SLACK))
    # qdd is piecewise linear with slopes ±j_max or 0, so by the mean-value theorem a finite
    # difference over any interval is at most j_max: only rounding needs slack.
    jerk = np.diff(qdd, axis=0) / np.diff(times)[:, None]
    assert np.all(np.abs(jerk) <= limits.jerk * (1 + LIMIT_SLACK) + 1e-6)
    # The three returned derivatives belong together (trapezoid rule; the last, shorter
    # interval is left out).
    mean_velocity = np.diff(q[:-1], axis=0) / np.diff(times[:-1])[:, None]
    np.testing.assert_allclose(mean_velocity, (qd[1:-1] + qd[:-2]) / 2, atol=2e-4)


# -- kinematics --------------------------------------------------------------------------


def test_home_tcp_is_over_the_work_area_pointing_down(kin):
    pose = kin.frame_pose(PANDA_HOME_RAD)
    np.testing.assert_allclose(pose[:3, 3], [0.463, 0.0, 0.403], atol=1e-3)
    np.testing.assert_allclose(pose[:3, 2], [0.0, 0.0, -1.0], atol=1e-6)
    assert kin.dof == 7
    assert kin.lower_rad.shape == kin.upper_rad.shape == kin.velocity_limit_rad_s.shape == (7,)
    assert {"tcp", "flange", "tactile_pad", "hand_camera", "panda_hand"} <= set(kin.frame_names)


def test_panda_limits_match_the_urdf(kin):
    np.testing.assert_allclose(PANDA_VELOCITY_LIMIT_RAD_S, kin.velocity_limit_rad_s)
    np.testing.assert_allclose(Limits.panda(1.0, 1.0, 1.0).velocity, kin.velocity_limit_rad_s)


def test_frame_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(3)
    q = rng.uniform(kin.lower_rad, kin.upper_rad)
    jacobian = kin.frame_jacobian(q, "tcp")
    step = 1e-6
    numeric = np.empty((6, 7))
    base = kin.frame_pose(q)
    for j in range(7):
        moved = kin.frame_pose(q + step * np.eye(7)[j])
        numeric[:3, j] = (moved[:3, 3] - base[:3, 3]) / step
        numeric[3:, j] = pin.log3(moved[:3, :3] @ base[:3, :3].T) / step
    np.testing.assert_allclose(jacobian, numeric, atol=1e-5)


def test_ik_round_trip_on_300_random_reachable_poses(kin):
    rng = np.random.default_rng(0)
    for q_true in rng.uniform(kin.lower_rad, kin.upper_rad, size=(300, 7)):
        target = kin.frame_pose(q_true)
        q = kin.ik(target, PANDA_HOME_RAD)
        reached = kin.frame_pose(q)
        assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-4
        assert math.degrees(angle_between(reached[:3, :3], target[:3, :3])) < 0.1
        assert np.all(q >= kin.lower_rad) and np.all(q <= kin.upper_rad)


def test_ik_of_other_frames(kin):
    q_true = PANDA_HOME_RAD + np.array([0.3, 0.2, -0.2, 0.3, 0.1, -0.2, 0.4])
    for frame in ("flange", "hand_camera", "tactile_pad"):
        target = kin.frame_pose(q_true, frame)
        q = kin.ik(target, PANDA_HOME_RAD, frame)
        assert np.linalg.norm(kin.frame_pose(q, frame)[:3, 3] - target[:3, 3]) < 1e-4


def test_ik_prefers_the_solution_near_the_seed(kin):
    rng = np.random.default_rng(1)
    for _ in range(20):
        q_true = np.clip(PANDA_HOME_RAD + rng.uniform(-0.5, 0.5, 7), kin.lower_rad, kin.upper_rad)
        seed = np.clip(q_true + rng.uniform(-0.05, 0.05, 7), kin.lower_rad, kin.upper_rad)
        q = kin.ik(kin.frame_pose(q_true), seed)
        assert np.max(np.abs(q - q_true)) < 0.15


def test_ik_with_restarts_is_deterministic(kin):
    rng = np.random.default_rng(0)
    for q_true in rng.uniform(kin.lower_rad, kin.upper_rad, size=(50, 7)):
        target = kin.frame_pose(q_true)
        try:
            kin.ik(target, PANDA_HOME_RAD, restarts=0)
        except Unreachable:
            break  # this one needs restarts
    else:
        pytest.fail("every pose converged from the seed: no restart was exercised")
    np.testing.assert_array_equal(kin.ik(target, PANDA_HOME_RAD), kin.ik(target, PANDA_HOME_RAD))


def test_target_far_away_is_unreachable_with_the_distance(kin):
    with pytest.raises(Unreachable) as caught:
        kin.ik(pose_at(kin, [1.5, 0.0, 0.3]), PANDA_HOME_RAD)
    assert caught.value.reason == (
        "target (1.50, 0.00, 0.30) m is 0.55 m beyond the arm's reach (frame 'tcp' reaches 0.95 m from the shoulder)"
    )
    assert str(caught.value) == caught.value.reason


def test_pose_inside_the_reach_but_impossible_is_unreachable(kin):
    # The TCP pointing up from 0.3 m below the base: within the reach sphere, but the hand
    # would have to be 0.1 m further down still, which no configuration allows.
    target = np.eye(4)
    target[:3, 3] = [0.3, 0.0, -0.3]
    assert np.linalg.norm(target[:3, 3] - kin.shoulder_m) < kin.max_reach_m()
    with pytest.raises(Unreachable) as caught:
        kin.ik(target, PANDA_HOME_RAD)
    assert caught.value.reason.startswith("no solution within joint limits after 16 restarts (best error ")
    assert caught.value.reason.endswith("°)")


def test_bad_inputs_are_value_errors_naming_the_problem(kin):
    with pytest.raises(ValueError, match=r"unknown frame 'gripper' \(known: .*tcp"):
        kin.frame_pose(PANDA_HOME_RAD, "gripper")
    with pytest.raises(ValueError, match=r"shape \(7,\), got \(9,\)"):
        kin.frame_pose(np.zeros(9))
    skewed = kin.frame_pose(PANDA_HOME_RAD)
    skewed[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="not a proper rotation"):
        kin.ik(skewed, PANDA_HOME_RAD)
    with pytest.raises(ValueError, match="unknown joint"):
        Kinematics(arm_joints=("panda_joint1", "elbow"))


# -- joint trajectories ------------------------------------------------------------------


def test_random_joint_moves_stay_within_their_limits(kin, limits):
    rng = np.random.default_rng(5)
    for problem in range(60):
        q0 = rng.uniform(kin.lower_rad + 0.5, kin.upper_rad - 0.5)
        q1 = rng.uniform(kin.lower_rad + 0.5, kin.upper_rad - 0.5)
        moving = problem % 2 == 1
        qd0 = rng.uniform(-0.8, 0.8, 7) * limits.velocity if moving else np.zeros(7)
        qdd0 = rng.uniform(-0.5, 0.5, 7) * limits.acceleration if moving else np.zeros(7)
        trajectory = plan_joint(q0, q1, limits, qd0, qdd0)
        assert_within_limits(trajectory, limits)
        if not moving:  # from rest to rest every joint moves monotonically: no overshoot
            q = sample(trajectory, 1e-3)[1]
            assert np.all(q >= np.minimum(q0, q1) - 1e-12) and np.all(q <= np.maximum(q0, q1) + 1e-12)
        start, end = trajectory.at(0.0), trajectory.at(trajectory.duration_s)
        for got, want in zip(start, (q0, qd0, qdd0), strict=True):
            np.testing.assert_array_equal(got, want)
        for got, want in zip(end, (q1, np.zeros(7), np.zeros(7)), strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(trajectory.at(-1.0)[0], q0)
        np.testing.assert_array_equal(trajectory.at(trajectory.duration_s + 1.0)[0], q1)


def test_speed_scales_time(limits):
    q0, q1 = PANDA_HOME_RAD, PANDA_HOME_RAD + np.linspace(-0.6, 0.6, 7)
    full = plan_joint(q0, q1, limits).duration_s
    assert plan_joint(q0, q1, limits.time_scaled(0.5)).duration_s == pytest.approx(2 * full, rel=1e-9)
    with pytest.raises(ValueError, match=r"speed must be in \(0, 1\]"):
        limits.time_scaled(1.5)


def test_joint_move_outside_the_position_limits_is_unreachable(kin, limits):
    bounds = (kin.lower_rad, kin.upper_rad)
    goal = PANDA_HOME_RAD.copy()
    goal[3] = 0.2
    with pytest.raises(Unreachable) as caught:
        plan_joint(PANDA_HOME_RAD, goal, limits, position_limits=bounds)
    assert caught.value.reason == "the goal takes joint 4 to 0.200 rad, outside its limits [-3.142, 0.000] rad"
    # Rushing at a limit 0.03 rad away: braking takes ≈ 0.05 rad, so it overshoots.
    start, goal = PANDA_HOME_RAD.copy(), PANDA_HOME_RAD.copy()
    start[3], goal[3] = -0.03, -0.05
    qd0 = np.zeros(7)
    qd0[3] = limits.velocity[3]
    with pytest.raises(Unreachable, match=r"^the move takes joint 4 to 0\.\d+ rad, outside its limits"):
        plan_joint(start, goal, limits, qd0=qd0, position_limits=bounds)


def test_position_range_holds_every_sample_even_inside_a_phase(limits):
    # Ruckig's own position_extrema misses extrema inside a phase (pantor/ruckig#215).
    rng = np.random.default_rng(11)
    for _ in range(30):
        q0 = rng.uniform(-1.0, 1.0, 7)
        qd0 = rng.uniform(-1.3, 1.3, 7) * limits.velocity  # beyond the limits too: a brake pre-phase
        trajectory = ruckig.Trajectory(7)
        inputs = ruckig.InputParameter(7)
        inputs.current_position, inputs.current_velocity = q0, qd0
        inputs.target_position = q0 + rng.uniform(-0.1, 0.1, 7)
        inputs.max_velocity, inputs.max_acceleration, inputs.max_jerk = (
            limits.velocity,
            limits.acceleration,
            limits.jerk,
        )
        ruckig.Ruckig(7).calculate(inputs, trajectory)
        lowest, highest = _position_range(trajectory)
        q = np.array([trajectory.at_time(t)[0] for t in np.linspace(0.0, trajectory.duration, 2000)])
        assert np.all(q.min(axis=0) >= lowest - 1e-12) and np.all(q.max(axis=0) <= highest + 1e-12)
        np.testing.assert_allclose(q.min(axis=0), lowest, atol=1e-5)
        np.testing.assert_allclose(q.max(axis=0), highest, atol=1e-5)


def test_stop_brakes_to_rest_within_the_limits(limits):
    rng = np.random.default_rng(7)
    for _ in range(30):
        q = PANDA_HOME_RAD + rng.uniform(-0.5, 0.5, 7)
        qd = rng.uniform(-1.0, 1.0, 7) * limits.velocity
        qdd = rng.uniform(-0.5, 0.5, 7) * limits.acceleration
        trajectory = plan_stop(q, qd, qdd, limits)
        # Braking never needs more speed than a start acceleration adds: a²/2j per joint.
        assert_within_limits(trajectory, limits, velocity_bound=np.abs(qd) + qdd**2 / (2 * limits.jerk))
        _, qd_end, qdd_end = trajectory.at(trajectory.duration_s)
        np.testing.assert_array_equal(qd_end, np.zeros(7))
        np.testing.assert_array_equal(qdd_end, np.zeros(7))
    at_rest = plan_stop(PANDA_HOME_RAD, np.zeros(7), np.zeros(7), limits)
    assert at_rest.duration_s == 0.0
    np.testing.assert_array_equal(at_rest.final_q, PANDA_HOME_RAD)


# -- Cartesian lines ---------------------------------------------------------------------


def tcp_path(kin: Kinematics, trajectory: JointTrajectory, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    times, q, _, _ = sample(trajectory, dt_s)
    poses = np.array([kin.frame_pose(qi) for qi in q])
    return times, poses


def test_linear_move_keeps_the_tcp_on_the_line(kin):
    start = kin.frame_pose(PANDA_HOME_RAD)
    target = start.copy()
    target[:3, 3] += [0.08, -0.05, -0.12]
    target[:3, :3] = target[:3, :3] @ pin.exp3(np.array([0.0, 0.2, 0.6]))
    trajectory = plan_linear(kin, PANDA_HOME_RAD, target, max_speed_m_s=0.05)
    dt_s = 0.002
    times, poses = tcp_path(kin, trajectory, dt_s)
    positions = poses[:, :3, 3]
    direction = (target[:3, 3] - start[:3, 3]) / np.linalg.norm(target[:3, 3] - start[:3, 3])
    offsets = positions - start[:3, 3]
    off_line_m = np.linalg.norm(offsets - np.outer(offsets @ direction, direction), axis=1)
    assert off_line_m.max() < 1e-4
    # The orientation is the slerp at the same path fraction as the position.
    fraction = offsets @ direction / np.linalg.norm(target[:3, 3] - start[:3, 3])
    rotation = pin.log3(start[:3, :3].T @ target[:3, :3])
    for s, pose in zip(fraction, poses, strict=True):
        assert math.degrees(angle_between(pose[:3, :3], start[:3, :3] @ pin.exp3(s * rotation))) < 0.1
    assert np.linalg.norm(positions[-1] - target[:3, 3]) < 1e-4
    assert math.degrees(angle_between(poses[-1][:3, :3], target[:3, :3])) < 0.1
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=1) / np.diff(times)
    assert speed.max() <= 0.05 * 1.001
    assert speed.max() > 0.05 * 0.99  # and it does go at the speed asked for
    assert trajectory.at(trajectory.duration_s)[1].tolist() == [0.0] * 7


def test_rotation_in_place_respects_the_angular_speed(kin):
    target = kin.frame_pose(PANDA_HOME_RAD)
    target[:3, :3] = target[:3, :3] @ pin.exp3(np.array([0.0, 0.0, 1.0]))
    trajectory = plan_linear(kin, PANDA_HOME_RAD, target, max_angular_speed_rad_s=0.5)
    times, poses = tcp_path(kin, trajectory, 0.002)
    angular_speed = [
        angle_between(a[:3, :3], b[:3, :3]) / dt for a, b, dt in zip(poses[:-1], poses[1:], np.diff(times), strict=True)
    ]
    assert max(angular_speed) <= 0.5 * 1.001
    assert np.max(np.linalg.norm(poses[:, :3, 3] - target[:3, 3], axis=1)) < 1e-4


def test_linear_move_through_the_base_axis_is_unreachable(kin):
    # From in front of the robot to behind it at the same height: the line crosses the
    # axis of joint 1, where the wrist would have to spin round.
    with pytest.raises(Unreachable) as caught:
        plan_linear(kin, PANDA_HOME_RAD, pose_at(kin, [-0.46, 0.0, 0.40]))
    assert caught.value.reason.startswith("the straight line ")
    assert "% of the path" in caught.value.reason
    with pytest.raises(Unreachable, match=r"^target \(1.20, 0.00, 0.40\) m is 0.25 m beyond the arm's reach"):
        plan_linear(kin, PANDA_HOME_RAD, pose_at(kin, [1.2, 0.0, 0.4]))


def test_linear_move_to_where_it_is_is_a_hold(kin):
    trajectory = plan_linear(kin, PANDA_HOME_RAD, kin.frame_pose(PANDA_HOME_RAD))
    assert trajectory.duration_s == 0.0
    np.testing.assert_array_equal(trajectory.final_q, PANDA_HOME_RAD)


# -- executor ----------------------------------------------------------------------------


class RecordingBackend:
    """Just enough of the Backend protocol: a fixed joint state, and every setpoint recorded."""

    def __init__(self, q: np.ndarray = PANDA_HOME_RAD):
        self.q = np.array(q, dtype=float)
        self.commands: list[np.ndarray] = []

    def joint_state(self) -> JointState:
        return JointState(self.q.copy(), np.zeros(len(self.q)), 0.0)

    def command_joints(self, positions_rad: np.ndarray) -> None:
        self.commands.append(np.array(positions_rad))


def run_until_idle(executor: MotionExecutor, max_ticks: int = 5000) -> int:
    ticks = 0
    while executor.busy:
        executor.update(ticks * executor.period_s)
        ticks += 1
        assert ticks < max_ticks, "the motion never ended"
    return ticks


def assert_smooth(commands: list[np.ndarray], limits: Limits) -> None:
    """No setpoint jump beyond v_max·period, no second difference beyond a_max·period²."""
    q = np.array(commands)
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= limits.velocity * PERIOD_S * (1 + LIMIT_SLACK))
    # A second difference of samples is a weighted mean of qdd over two periods.
    assert np.all(np.abs(np.diff(q, 2, axis=0)) <= limits.acceleration * PERIOD_S**2 * (1 + LIMIT_SLACK))


@pytest.fixture
def executor(kin, limits) -> MotionExecutor:
    return MotionExecutor(RecordingBackend(), kin, period_s=PERIOD_S, limits=limits)


def test_update_commands_exactly_once_per_tick(executor):
    backend = executor.backend
    executor.update(0.0)
    assert len(backend.commands) == 1
    np.testing.assert_array_equal(backend.commands[0], PANDA_HOME_RAD)  # idle: hold where it is
    executor.move_joints(PANDA_HOME_RAD + 0.1)
    for tick in range(1, 6):
        executor.update(tick * PERIOD_S)
        assert len(backend.commands) == tick + 1


def test_move_joints_reaches_the_goal_exactly_when_done(executor, limits):
    goal = PANDA_HOME_RAD + np.array([0.4, -0.3, 0.2, 0.5, -0.2, 0.3, -0.6])
    handle = executor.move_joints(goal)
    assert executor.busy and not handle.done and not handle.cancelled
    np.testing.assert_array_equal(handle.target_q, goal)
    ticks = run_until_idle(executor)
    assert handle.done and not handle.cancelled and not executor.busy
    assert ticks == math.ceil(handle.duration_s / PERIOD_S - 1e-9)
    commands = executor.backend.commands
    np.testing.assert_array_equal(commands[-1], goal)
    assert not np.array_equal(commands[-2], goal)  # done on the tick that got there
    np.testing.assert_array_equal(executor.commanded_q, goal)
    assert_smooth([PANDA_HOME_RAD, *commands], limits)
    executor.update(1e3)
    np.testing.assert_array_equal(commands[-1], goal)  # and holds it


def test_half_speed_takes_twice_as_long(executor):
    goal = PANDA_HOME_RAD + 0.3
    fast = executor.move_joints(goal).duration_s
    assert executor.move_joints(goal, speed=0.5).duration_s == pytest.approx(2 * fast)


def test_stop_mid_motion_brakes_smoothly_to_rest(executor, limits):
    move = executor.move_joints(PANDA_HOME_RAD + np.array([1.0, 0.5, -0.8, 0.6, 0.9, -0.5, 1.2]))
    for tick in range(40):
        executor.update(tick * PERIOD_S)
    assert np.max(np.abs(executor.commanded_qd)) > 0.5
    stop = executor.stop()
    assert move.cancelled and not move.done
    run_until_idle(executor)
    assert stop.done
    np.testing.assert_array_equal(executor.commanded_qd, np.zeros(7))
    np.testing.assert_array_equal(executor.backend.commands[-1], stop.target_q)
    assert_smooth([PANDA_HOME_RAD, *executor.backend.commands], limits)


def test_stop_when_idle_is_a_done_no_op(executor):
    handle = executor.stop()
    assert handle.done and handle.duration_s == 0.0 and not executor.busy
    assert executor.backend.commands == []
    np.testing.assert_array_equal(handle.target_q, PANDA_HOME_RAD)


def test_new_move_mid_motion_is_continuous(executor, limits):
    first = executor.move_joints(PANDA_HOME_RAD + 0.6)
    for tick in range(30):
        executor.update(tick * PERIOD_S)
    second_goal = PANDA_HOME_RAD - np.array([0.3, 0.2, 0.1, 0.4, 0.2, 0.1, 0.3])
    second = executor.move_joints(second_goal)
    assert first.cancelled and not second.cancelled
    run_until_idle(executor)
    assert second.done
    np.testing.assert_array_equal(executor.backend.commands[-1], second_goal)
    assert_smooth([PANDA_HOME_RAD, *executor.backend.commands], limits)


def test_slower_move_mid_motion_brakes_first_without_a_jump(executor, limits):
    executor.move_joints(PANDA_HOME_RAD + 0.8)
    for tick in range(50):
        executor.update(tick * PERIOD_S)
    goal = PANDA_HOME_RAD - 0.3
    handle = executor.move_joints(goal, speed=0.2)
    run_until_idle(executor)
    assert handle.done
    np.testing.assert_array_equal(executor.backend.commands[-1], goal)
    assert_smooth([PANDA_HOME_RAD, *executor.backend.commands], limits)


def test_move_to_pose_puts_the_tcp_on_the_target(executor, kin):
    target = pose_at(kin, [0.40, 0.15, 0.30])
    executor.move_to_pose(target)
    run_until_idle(executor)
    assert np.linalg.norm(kin.frame_pose(executor.backend.commands[-1])[:3, 3] - target[:3, 3]) < 1e-4


def test_unreachable_pose_raises_at_the_call_and_leaves_the_motion_alone(executor, kin):
    handle = executor.move_joints(PANDA_HOME_RAD + 0.2)
    executor.update(0.0)
    with pytest.raises(Unreachable, match="beyond the arm's reach"):
        executor.move_to_pose(pose_at(kin, [1.5, 0.0, 0.3]))
    with pytest.raises(Unreachable, match="beyond the arm's reach"):
        executor.move_linear(pose_at(kin, [1.5, 0.0, 0.3]))
    assert executor.busy and not handle.cancelled
    run_until_idle(executor)
    assert handle.done


def test_move_linear_while_moving_brakes_first_then_goes_straight(executor, kin, limits):
    executor.move_joints(PANDA_HOME_RAD + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    for tick in range(20):
        executor.update(tick * PERIOD_S)
    target = pose_at(kin, [0.40, 0.10, 0.35])
    handle = executor.move_linear(target, speed_m_s=0.05)
    run_until_idle(executor)
    assert handle.done
    final = kin.frame_pose(executor.backend.commands[-1])
    assert np.linalg.norm(final[:3, 3] - target[:3, 3]) < 1e-4
    assert math.degrees(angle_between(final[:3, :3], target[:3, :3])) < 0.1
    assert_smooth([PANDA_HOME_RAD, *executor.backend.commands], limits)
