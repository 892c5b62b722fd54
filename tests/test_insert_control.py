"""The insertion controller's equations (thesis eq. 4.1–4.6) and the alignment geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skills.insert import aligned_tcp, tip_depth, track_within_speed
from skills.insert_control import Gains, InsertionController, SpiralSearch, _rotation, sat
from wiring_bt.motion import ServoRefused


def _hole() -> np.ndarray:
    """A hole whose axis points along world -x (as the switchgear rail's), mouth at (0.36, 0.2, 0.1)."""
    hole = np.eye(4)
    hole[:3, :3] = [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]
    hole[:3, 3] = [0.36, 0.2, 0.1]
    return hole


def _tool(hole: np.ndarray, before_m: float) -> np.ndarray:
    """A tool pose ``before_m`` back from the mouth along the axis, axes as the hole's."""
    tool = hole.copy()
    tool[:3, 3] = hole[:3, 3] - hole[:3, 0] * before_m
    return tool


def test_sat_clips() -> None:
    assert sat(-1.0, 0.0, 1.0) == 0.0 and sat(0.3, 0.0, 1.0) == 0.3 and sat(7.0, 0.0, 1.0) == 1.0


def test_errors_follow_eq_4_1() -> None:
    hole = _hole()
    gains = Gains(f_r=0.5, delta_p=0.02)
    controller = InsertionController(hole, gains)
    tool = _tool(hole, 0.05)
    # The force on the wire in the tool frame: -1.5 N along the hole axis (pushed back),
    # 0.4 N along z_h, -0.3 N along y_h (tool axes = hole axes here).
    e = controller.errors(np.array([-1.5, -0.3, 0.4]), tool)
    assert e == pytest.approx([1.5 - 0.5, 0.4, -0.3, 0.05 - 0.02])
    # A force into the hole is no resistance: e_ρr = |min(0, ·)| - f_r* = -f_r*.
    assert controller.errors(np.array([2.0, 0.0, 0.0]), tool)[0] == pytest.approx(-0.5)
    # The force is turned from the tool frame to the base by R_tl: a tool turned 90° about
    # its x has its y along the hole's z.
    turned = tool.copy()
    turned[:3, :3] = tool[:3, :3] @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    assert controller.errors(np.array([0.0, 0.4, 0.0]), turned)[1] == pytest.approx(0.4)


def test_free_space_moves_forward_by_delta_a_and_stops_at_the_distance() -> None:
    hole = _hole()
    gains = Gains(delta_p=0.02)
    controller = InsertionController(hole, gains)
    tool = _tool(hole, 0.05)
    step = controller.step(np.zeros(3), tool)
    assert step.rho == pytest.approx(gains.delta_a)
    assert step.target[:3, 3] - tool[:3, 3] == pytest.approx(hole[:3, 0] * gains.delta_a)
    assert np.allclose(step.target[:3, :3], tool[:3, :3]) and not step.done
    # At the desired distance sat(β e_d) is 0: no forward step, and every error is in its ball.
    at = _tool(hole, 0.02)
    step = InsertionController(hole, gains).step(np.zeros(3), at)
    assert step.rho_forward == pytest.approx(0.0, abs=1e-12) and step.done
    # Within 1/β of it the step shrinks linearly (eq. 4.2).
    near = _tool(hole, 0.02 + 0.5 / gains.beta)
    assert InsertionController(hole, gains).step(np.zeros(3), near).rho_forward == pytest.approx(gains.delta_a / 2)


def test_lateral_force_slows_the_forward_step() -> None:
    hole, gains = _hole(), Gains()
    step = InsertionController(hole, gains).step(np.array([0.0, 0.0, 1.0]), _tool(hole, 0.05))
    assert step.rho_forward == pytest.approx(gains.delta_a / (1 + gains.k_f * 1.0))


def test_spring_backward_is_a_saturated_pi_on_the_axial_force() -> None:
    hole, gains = _hole(), Gains(k_rp=0.0001, k_ri=0.001)
    controller = InsertionController(hole, gains)
    tool = _tool(hole, 0.05)
    first = controller.step(np.array([-0.2, 0.0, 0.0]), tool)
    # ρ_r-^u = k_rp e + k_ri Σ e T over the window (one sample so far).
    assert first.rho_backward == pytest.approx(0.0001 * 0.2 + 0.001 * 0.2 * 0.01)
    # A hard push-back saturates it at 2Δ_a: the tool backs off by Δ_a net.
    big = InsertionController(hole, gains).step(np.array([-50.0, 0.0, 0.0]), tool)
    assert big.rho_backward == pytest.approx(2 * gains.delta_a)
    assert big.rho == pytest.approx(-gains.delta_a)


def test_the_integral_is_over_the_window_only() -> None:
    hole = _hole()
    gains = Gains(k_rp=0.0, k_ri=0.001, window_s=0.05, delta_a=1.0)
    controller = InsertionController(hole, gains)
    tool = _tool(hole, 0.05)
    for _ in range(20):
        step = controller.step(np.array([-1.0, 0.0, 0.0]), tool)
    # ⌈Δ_t/T⌉ + 1 = 6 samples of 1 N, T = 10 ms each.
    assert step.rho_backward == pytest.approx(0.001 * 6 * 0.01)


def test_contact_force_compensation_is_feed_forward() -> None:
    hole, gains = _hole(), Gains(f_r=1.0, k_rp=0.0001, k_ri=0.001, window_s=0.1)
    step = InsertionController(hole, gains).step(np.array([-1.0, 0.0, 0.0]), _tool(hole, 0.05))
    # e_ρr = 0 at the equilibrium force: only Δ_a forward and ρ* back.
    assert step.rho == pytest.approx(gains.delta_a - (0.0001 + 0.001 * 0.1) * 1.0)


@pytest.mark.parametrize("axis", [1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rotations_move_a_tip_short_of_the_mouth_the_way_the_contact_pushes_it(axis: int, sign: float) -> None:
    # The tip 5 mm before the mouth, pushed by a lateral contact along ±y_h or ±z_h: the
    # rotation about the hole's origin (eq. 4.5) moves the tip that way (the tool complies).
    hole, gains = _hole(), Gains()
    tool = _tool(hole, 0.045)
    tip_in_tool = np.array([0.04, 0.0, 0.0, 1.0])  # 40 mm ahead of the tool: 5 mm before the mouth
    force = np.zeros(3)
    force[axis] = sign * 1.0  # tool axes = hole axes
    step = InsertionController(hole, gains).step(force, tool)
    moved = (step.target @ tip_in_tool)[:3] - (tool @ tip_in_tool)[:3]
    along = float(moved @ hole[:3, axis])
    assert sign * along > 0
    assert abs(step.theta_y if axis == 2 else step.theta_z) > 0


def test_rotation_is_bounded_per_period() -> None:
    hole, gains = _hole(), Gains()
    step = InsertionController(hole, gains).step(np.array([0.0, 40.0, -40.0]), _tool(hole, 0.05))
    assert abs(step.theta_y) == pytest.approx(gains.max_theta) and abs(step.theta_z) == pytest.approx(gains.max_theta)


def test_aligned_tcp_puts_the_measured_tip_on_the_axis_with_the_tcp_down() -> None:
    hole = _hole()
    # The terminal 43 mm along the TCP's -x, tilted 8° about the TCP's y (as correct_pose measures).
    m = math.radians(8.0)
    axis = np.array([-math.cos(m), 0.0, math.sin(m)])
    wire = np.eye(4)
    wire[:3, :3] = np.column_stack([axis, [0.0, 1.0, 0.0], np.cross(axis, [0.0, 1.0, 0.0])])
    wire[:3, 3] = axis * 0.043
    for depth in (-0.01, 0.011):
        tcp = aligned_tcp(hole, wire, depth)
        tip = tcp @ wire
        assert tip_depth(hole, tcp, wire) == pytest.approx(depth)
        assert tip[:3, 0] == pytest.approx(hole[:3, 0])  # the terminal along the hole axis
        assert np.linalg.norm(np.cross(tip[:3, 3] - hole[:3, 3], hole[:3, 0])) == pytest.approx(0.0, abs=1e-12)
        assert tcp[2, 2] < -0.98  # TCP z within the tilt of straight down


def test_past_the_mouth_the_rotations_turn_the_other_way() -> None:
    # The same contact on a tip 3 mm inside the hole: its moment about the hole's origin has
    # the other sense, and so has the complying turn.
    hole, gains = _hole(), Gains()
    tool = _tool(hole, 0.045)
    force = np.array([0.0, 0.0, 1.0])
    before = InsertionController(hole, gains).step(force, tool, tip_depth_m=-0.005)
    inside = InsertionController(hole, gains).step(force, tool, tip_depth_m=0.003)
    assert before.theta_y == pytest.approx(inside.theta_y)  # eq. 4.6 itself does not change
    turn_before = before.target[:3, :3] @ tool[:3, :3].T
    turn_inside = inside.target[:3, :3] @ tool[:3, :3].T
    np.testing.assert_allclose(turn_before, turn_inside.T, atol=1e-12)


def test_the_lateral_compliance_is_off_by_default_and_moves_along_the_force_beyond_the_ball() -> None:
    hole = _hole()
    tool = _tool(hole, 0.03)
    lateral = np.array([0.0, 0.8, 0.0])  # 0.8 N along ȳ_h (tool axes = hole axes)
    thesis = InsertionController(hole, Gains())
    assert thesis.step(lateral, tool) is not None and thesis.lateral_m == pytest.approx([0.0, 0.0])
    gains = Gains(k_lat=0.0001, max_lateral_m=0.00004, lateral_range_m=0.0001)
    controller = InsertionController(hole, gains)
    # Beyond the thesis' own step (its rotation also moves the tool): (0.8 - 0.3 N) x 0.1 mm/N
    # = 0.05 mm, bounded to 0.04 mm per period, along +ȳ_h only.
    moved = (
        controller.step(lateral, tool).target[:3, 3]
        - InsertionController(hole, Gains()).step(lateral, tool).target[:3, 3]
    )
    assert float(hole[:3, 1] @ moved) == pytest.approx(0.00004)
    assert float(hole[:3, 2] @ moved) == pytest.approx(0.0, abs=1e-12)
    # Within the ball nothing more; in all, never past the range.
    controller.step(np.array([0.0, 0.2, 0.0]), tool)
    assert controller.lateral_m == pytest.approx([0.00004, 0.0])
    for _ in range(10):
        controller.step(lateral, tool)
    assert controller.lateral_m == pytest.approx([0.0001, 0.0])


def test_the_turn_from_the_start_is_bounded_by_max_turn_and_can_come_back() -> None:
    hole = _hole()
    lasting = np.array([0.0, 0.8, 0.0])  # a wire wedged in the hole, pushed along ȳ_h on end
    unbounded, bounded = InsertionController(hole, Gains()), InsertionController(hole, Gains(max_turn=math.radians(5)))
    free = held = _tool(hole, 0.04)
    for _ in range(300):
        free = unbounded.step(lasting, free, tip_depth_m=0.004).target
        held = bounded.step(lasting, held, tip_depth_m=0.004).target
    assert math.degrees(unbounded.turn(free)) > 20.0  # 300 periods at ~1.4 mrad each
    assert math.degrees(bounded.turn(held)) == pytest.approx(5.0, abs=math.degrees(Gains().max_theta))
    back = bounded.step(-lasting, held, tip_depth_m=0.004)  # the other way: it turns back
    assert bounded.turn(back.target) < bounded.turn(held) and back.theta_z != 0.0


def test_the_spiral_search_sweeps_the_disc_at_its_speed_and_stops_at_its_radius() -> None:
    search = SpiralSearch(pitch_m=0.0006, radius_m=0.0015, speed_m_s=0.003, period_s=0.01)
    path, moves = [search.offset()], []
    while (move := search.step()) is not None:
        moves.append(move)
        path.append(search.offset())
        assert len(moves) < 10_000
    path = np.array(path)
    np.testing.assert_allclose(np.sum(moves, axis=0), path[-1], atol=1e-12)  # the moves add up
    assert np.linalg.norm(path[-1]) == pytest.approx(0.0015)  # it ends on its radius ...
    assert search.step() is None  # ... and stays spent
    lengths = np.linalg.norm(moves, axis=1)
    assert lengths.max() <= 0.003 * 0.01 * 1.001  # never faster than its speed
    assert np.median(lengths) == pytest.approx(0.003 * 0.01, rel=0.01)
    # Every point of the disc inside the last turn lies within half a pitch of the path
    # (a 4 mm ferrule in a 5 mm hole has 0.5 mm of clearance each way).
    grid = np.stack(np.meshgrid(*[np.linspace(-0.0009, 0.0009, 37)] * 2), axis=-1).reshape(-1, 2)
    grid = grid[np.linalg.norm(grid, axis=1) <= 0.0009]
    nearest = np.min(np.linalg.norm(grid[:, None, :] - path[None, :, :], axis=2), axis=1)
    assert nearest.max() <= 0.0003 + 1e-6


class _Servo:
    """Refuses, as too fast, any step longer than ``longest_m`` from its target."""

    def __init__(self, longest_m: float, too_fast: bool = True) -> None:
        self.target, self.longest_m, self.too_fast = np.eye(4), longest_m, too_fast
        self.tried: list[float] = []

    def track(self, pose: np.ndarray) -> None:
        step = float(np.linalg.norm(pose[:3, 3] - self.target[:3, 3]))
        self.tried.append(step)
        if step > self.longest_m:
            raise ServoRefused(f"a step of {1000 * step:.2f} mm", too_fast=self.too_fast)
        self.target = pose


def test_a_step_too_fast_for_a_joint_is_halved_along_the_way_and_other_refusals_stand() -> None:
    target = np.eye(4)
    target[:3, :3] = _rotation(np.array([0.0, 0.0, 1.0]), 0.004)
    target[:3, 3] = [0.0004, 0.0, 0.0]
    servo = _Servo(longest_m=0.00015)
    tracked = track_within_speed(servo, target)
    assert servo.tried == pytest.approx([0.0004, 0.0002, 0.0001])
    np.testing.assert_allclose(tracked[:3, 3], [0.0001, 0.0, 0.0])  # a quarter of the way ...
    np.testing.assert_allclose(tracked[:3, :3], _rotation(np.array([0.0, 0.0, 1.0]), 0.001), atol=1e-12)  # ... turned
    assert np.array_equal(servo.target, tracked)
    with pytest.raises(ServoRefused):  # still too fast at the shortest step (an eighth)
        track_within_speed(_Servo(longest_m=0.00001), target)
    other = _Servo(longest_m=0.0, too_fast=False)  # not a joint's speed: no shorter step
    with pytest.raises(ServoRefused):
        track_within_speed(other, target)
    assert len(other.tried) == 1
