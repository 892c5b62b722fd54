"""The streaming Cartesian servo (issue 9): a scripted controller follows a moving target;
the tracking error stays bounded and the joint limits are never exceeded, sampled each
tick; steps it cannot keep are refused with a reason; a halt brings the arm to rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wiring_bt.backend import BackendConfig, JointState, NullBackend
from wiring_bt.motion import Kinematics, MotionExecutor, ServoRefused
from wiring_bt.robot import PANDA_HOME_RAD

PERIOD_S = 0.01


class PerfectArm(NullBackend):
    """An arm that is where it was last commanded (the servo's own limits are under test)."""

    provides_robot = True

    def __init__(self) -> None:
        super().__init__(BackendConfig(kind="none"))
        self.q = PANDA_HOME_RAD.copy()
        self.commands: list[np.ndarray] = []

    def joint_state(self) -> JointState:
        return JointState(self.q.copy(), np.zeros(7), 0.0)

    def command_joints(self, positions_rad: np.ndarray) -> None:
        self.q = np.array(positions_rad, dtype=float)
        self.commands.append(self.q.copy())


@pytest.fixture(scope="module")
def kinematics() -> Kinematics:
    return Kinematics()


def _executor(kinematics: Kinematics) -> tuple[MotionExecutor, PerfectArm]:
    arm = PerfectArm()
    return MotionExecutor(arm, kinematics, PERIOD_S), arm


def _derivatives(commands: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|velocity|, |acceleration|, |jerk| per tick and joint, by finite differences."""
    q = np.array(commands)
    qd = np.diff(q, axis=0) / PERIOD_S
    qdd = np.diff(qd, axis=0) / PERIOD_S
    jerk = np.diff(qdd, axis=0) / PERIOD_S
    return np.abs(qd), np.abs(qdd), np.abs(jerk)


def _assert_within_limits(executor: MotionExecutor, arm: PerfectArm) -> None:
    """Every commanded tick within the executor's velocity, acceleration and jerk limits."""
    limits = executor.limits
    for measured, limit in zip(
        _derivatives(arm.commands), (limits.velocity, limits.acceleration, limits.jerk), strict=True
    ):
        assert np.all(measured <= limit * (1 + 1e-6)), (measured / limit).max()


def test_servo_follows_a_moving_target_within_the_joint_limits(kinematics) -> None:
    # A scripted controller: the target circles 20 mm about the start pose at 0.5 Hz
    # (63 mm/s) in the plane across the TCP's z, and turns ±5° about z, for 4 s.
    executor, arm = _executor(kinematics)
    servo = executor.servo()
    start = servo.target
    errors = []
    for k in range(1, 401):
        t = k * PERIOD_S
        phase = 2 * math.pi * 0.5 * t
        offset = 0.02 * np.array([math.cos(phase) - 1.0, math.sin(phase), 0.0])
        target = start.copy()
        target[:3, 3] += start[:3, :3] @ offset
        angle = math.radians(5.0) * math.sin(phase)
        turn = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]])
        target[:3, :3] = start[:3, :3] @ turn
        servo.track(target)
        executor.update(t)
        errors.append(servo.last.error_m)
    _assert_within_limits(executor, arm)
    # After the first 0.2 s (the arm starts at rest, the target already moving at 63 mm/s):
    assert max(errors[20:]) < 0.0002, max(errors[20:])
    assert max(errors) < 0.005


def test_servo_nudges_move_the_target_in_its_own_axes(kinematics) -> None:
    executor, _ = _executor(kinematics)
    servo = executor.servo()
    start = servo.target
    for k in range(100):  # 1 mm per tick along the TCP's z: 10 cm/s
        servo.nudge([0.0, 0.0, 0.001])
        executor.update(k * PERIOD_S)
    for k in range(100, 200):
        executor.update(k * PERIOD_S)  # no new target: it settles on the last one
    moved = np.linalg.inv(start) @ kinematics.frame_pose(executor.commanded_q)
    assert moved[:3, 3] == pytest.approx([0.0, 0.0, 0.1], abs=1e-5)
    assert servo.last.error_m < 1e-5


def test_servo_refuses_a_jump_and_keeps_its_target(kinematics) -> None:
    executor, _ = _executor(kinematics)
    servo = executor.servo(max_step_m=0.002)
    before = servo.target
    jump = before.copy()
    jump[:3, 3] += [0.05, 0.0, 0.0]
    with pytest.raises(ServoRefused, match=r"a step of 50\.0 mm, 0\.0° is more than the servo's 2\.0 mm"):
        servo.track(jump)
    assert np.array_equal(servo.target, before)
    with pytest.raises(ServoRefused, match="finite"):
        servo.track(np.full((4, 4), np.nan))


def test_servo_refuses_a_target_out_of_reach_with_the_reason(kinematics) -> None:
    # Pushed straight out along the world x by 2 mm a tick, the arm runs out of reach:
    # the servo refuses the first step it cannot keep, naming why, and holds before it.
    executor, arm = _executor(kinematics)
    servo = executor.servo()
    refused = None
    for k in range(1000):
        try:
            servo.nudge([0.002, 0.0, 0.0], frame="world")
        except ServoRefused as exc:
            refused = exc.reason
            break
        executor.update(k * PERIOD_S)
    assert refused is not None
    assert refused.startswith(("no joint solution near the current one", "joint ")), refused
    _assert_within_limits(executor, arm)


def test_stopping_the_servo_brings_the_arm_to_a_controlled_rest(kinematics) -> None:
    executor, arm = _executor(kinematics)
    servo = executor.servo()
    for k in range(50):  # 2 mm per tick: 0.2 m/s
        servo.nudge([0.0, 0.002, 0.0], frame="world")
        executor.update(k * PERIOD_S)
    assert np.max(np.abs(executor.commanded_qd)) > 0.1
    handle = servo.stop()
    assert executor.busy and not servo.active
    with pytest.raises(ServoRefused, match="stopped"):
        servo.nudge([0.0, 0.001, 0.0])
    k = 50
    while not handle.done:
        executor.update(k * PERIOD_S)
        k += 1
        assert k < 500
    assert not executor.busy
    assert np.allclose(executor.commanded_qd, 0.0)
    _assert_within_limits(executor, arm)


def test_a_planned_motion_replaces_the_servo(kinematics) -> None:
    executor, _ = _executor(kinematics)
    servo = executor.servo()
    executor.update(0.0)
    handle = executor.move_joints(PANDA_HOME_RAD)
    assert not servo.active
    with pytest.raises(ServoRefused):
        servo.nudge([0.0, 0.0, 0.001])
    assert handle.duration_s == 0.0 or executor.busy
