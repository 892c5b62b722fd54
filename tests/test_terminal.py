"""Terminal blocks as geometry (issue 10, item 1): a ferrule pushed into the cavity meets its
walls; the push-in clamp holds it only once it lies inside past the clamp line, and then up
to its hold force; a ferrule short of the line is not held."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim.harness import World
from sim.terminal import ClampSpec, ferrule_in_hole
from tests.test_grasp import _before_the_hole, _held_in_pad, _stream


def _hole(depth_m: float = 0.0) -> np.ndarray:
    hole = np.eye(4)
    hole[:3, 3] = [0.1, 0.2, 0.3]
    return hole


def _ferrule(tip_depth_m: float, lateral_m: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
    """A ferrule 18 mm long whose tip is ``tip_depth_m`` into the hole of :func:`_hole`."""
    pose = np.eye(4)
    a = math.radians(tilt_deg)
    pose[:3, :3] = [[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]
    tip = np.array([0.1 + tip_depth_m, 0.2 + lateral_m, 0.3])
    pose[:3, 3] = tip - pose[:3, 0] * 0.018
    return pose


def test_ferrule_in_hole_measures_depth_and_clearance() -> None:
    centred = ferrule_in_hole(_hole(), _ferrule(0.010), 0.018, 0.0013, 0.005)
    assert centred.depth_m == pytest.approx(0.010) and centred.lateral_m == pytest.approx(0.0, abs=1e-12)
    assert centred.inside
    # 1.2 mm of clearance each side for a 2.6 mm ferrule in a 5 mm hole (+0.2 mm of give).
    assert ferrule_in_hole(_hole(), _ferrule(0.010, lateral_m=0.0013), 0.018, 0.0013, 0.005).inside
    assert not ferrule_in_hole(_hole(), _ferrule(0.010, lateral_m=0.0015), 0.018, 0.0013, 0.005).inside
    # Tilted 10°: the axis crosses the mouth 1.8 mm off centre when the tip is 10 mm in.
    tilted = ferrule_in_hole(_hole(), _ferrule(0.010, tilt_deg=10.0), 0.018, 0.0013, 0.005)
    assert tilted.lateral_m == pytest.approx(0.010 * math.tan(math.radians(10.0)), rel=1e-6)
    assert not tilted.inside
    before = ferrule_in_hole(_hole(), _ferrule(-0.002), 0.018, 0.0013, 0.005)
    assert before.depth_m == pytest.approx(-0.002) and not before.inside


def test_a_ferrule_cocked_in_the_bore_past_the_clamp_line_is_in_the_bore() -> None:
    # What the clamp asks: the axis within the hole from the clamp line (9 mm) to the tip.
    # Cocked 10° with its tip 10 mm in, the axis is 0.18 mm off centre at the line: in the
    # bore, although its surface would touch the walls nearer the mouth (not `inside`).
    tilted = ferrule_in_hole(_hole(), _ferrule(0.010, tilt_deg=10.0), 0.018, 0.0013, 0.005, line_m=0.009)
    assert tilted.in_bore and not tilted.inside
    # Its surface sunk 0.3 mm into a wall under load (the tip 1.5 mm off centre): still in the bore.
    assert ferrule_in_hole(_hole(), _ferrule(0.010, lateral_m=0.0015), 0.018, 0.0013, 0.005, line_m=0.009).in_bore
    # Short of the line, or beside the hole (the axis outside its cross-section): not.
    assert not ferrule_in_hole(_hole(), _ferrule(0.0085), 0.018, 0.0013, 0.005, line_m=0.009).in_bore
    assert not ferrule_in_hole(_hole(), _ferrule(0.010, lateral_m=0.003), 0.018, 0.0013, 0.005, line_m=0.009).in_bore
    assert not ferrule_in_hole(_hole(), _ferrule(0.010), 0.018, 0.0013, 0.005).in_bore  # no line asked


def _push(world: World, terminal: str, depth_m: float, speed_m_s: float = 0.01) -> np.ndarray:
    """Carry the held wire to 10 mm before the hole's true mouth, on its axis, then stream a
    push along the axis until the tip would be ``depth_m`` in; the last TCP target."""
    target = _before_the_hole(world, terminal, 30.0, np.zeros(3))
    world.move_to(target)
    world.wait(0.3)
    axis = world.backend.scene.terminals[terminal].true[:3, 0]
    ticks = round((0.010 + depth_m) / (speed_m_s * world.period_s))
    moves = []
    for k in range(1, ticks + 1):
        step = target.copy()
        step[:3, 3] += axis * speed_m_s * world.period_s * k
        moves.append(step)
    _stream(world, moves)
    world.wait(0.3)
    return moves[-1]


def _pull(world: World, terminal: str, start: np.ndarray, back_m: float, speed_m_s: float = 0.002) -> None:
    axis = world.backend.scene.terminals[terminal].true[:3, 0]
    moves = []
    for k in range(1, round(back_m / (speed_m_s * world.period_s)) + 1):
        step = start.copy()
        step[:3, 3] -= axis * speed_m_s * world.period_s * k
        moves.append(step)
    _stream(world, moves)


def _where(world: World, wire: str, terminal: str):
    spec = world.wire(wire).spec
    hole = world.backend.scene.terminals[terminal].true
    return ferrule_in_hole(
        hole, world.wire(wire).ferrule_pose(), spec.ferrule_length_m, spec.ferrule_diameter_m / 2, 0.005
    )


@pytest.mark.slow  # 40-55 s; every clean insertion also ends clamped past the line
def test_a_ferrule_pushed_to_the_bottom_is_stopped_by_the_wall_and_clamped() -> None:
    world = World(seed=0)
    try:
        backend = world.backend
        world.pick("W1", force_n=3.0)
        end = _push(world, "X1.1", depth_m=0.016)  # 4 mm past the 12 mm bottom
        where = _where(world, "W1", "X1.1")
        # The back wall stops it (the finer contact step: at 1/300 s it sank 3 mm in).
        assert 0.0115 <= where.depth_m <= 0.0125, where
        assert where.inside
        assert backend.clamps["X1.1"].wire == "W1"
        assert p.getPhysicsEngineParameters(physicsClientId=backend.client)["fixedTimeStep"] == pytest.approx(0.001)
        clamp = backend.clamps["X1.1"]
        assert p.getConstraintInfo(clamp._constraint, physicsClientId=backend.client)[10] == pytest.approx(30.0)
        # Pulled back 3 mm with the fingers (3 N: Coulomb holds ~4.8 N): the clamp keeps the
        # ferrule, the wire slides in the fingers, and the wrist feels the pull.
        held_before = _held_in_pad(world)
        _pull(world, "X1.1", end, back_m=0.003)
        assert abs(_where(world, "W1", "X1.1").depth_m - where.depth_m) < 0.0005
        assert np.linalg.norm(_held_in_pad(world)[:3, 3] - held_before[:3, 3]) > 0.0015
        axis = backend.scene.terminals["X1.1"].true[:3, 0]
        assert abs(float(backend.wrist_wrench().force_n @ axis)) > 2.5  # the pull, felt along the hole axis
        # A clamp weaker than the grip (1.5 N): the ferrule slides out with the fingers and
        # is let go once its tip is back above the clamp line.
        backend.take_events()
        clamp.spec = ClampSpec(depth_m=clamp.spec.depth_m, hold_n=1.5)
        p.changeConstraint(clamp._constraint, maxForce=1.5, physicsClientId=backend.client)
        _pull(world, "X1.1", world.motion.frame_pose(), back_m=0.005)
        assert _where(world, "W1", "X1.1").depth_m < clamp.spec.depth_m
        assert clamp.wire is None
        assert ("clamp.released", {"terminal": "X1.1", "wire": "W1"}) in backend.take_events()
    finally:
        world.close()


def _push_on(world: World, terminal: str, start: np.ndarray, deeper_m: float, speed_m_s: float = 0.005) -> np.ndarray:
    axis = world.backend.scene.terminals[terminal].true[:3, 0]
    moves = []
    for k in range(1, round(deeper_m / (speed_m_s * world.period_s)) + 1):
        step = start.copy()
        step[:3, 3] += axis * speed_m_s * world.period_s * k
        moves.append(step)
    _stream(world, moves)
    return moves[-1]


@pytest.mark.slow  # ~45 s
def test_a_closed_clamp_lets_a_push_deeper_through_and_holds_a_pull() -> None:
    world = World(seed=0)
    try:
        backend = world.backend
        world.pick("W1", force_n=3.0)
        end = _push(world, "X1.1", depth_m=0.0095)  # a pause just past the 9 mm line: clamped
        clamp = backend.clamps["X1.1"]
        assert clamp.wire == "W1"
        before = _where(world, "W1", "X1.1").depth_m
        held = _held_in_pad(world)
        # Pushed 2 mm deeper at 5 mm/s: the spring lets it by against push_n (0.5 N); a
        # two-way hold had stopped it at 4.6 N and the wire slid 1.9 mm in the fingers.
        end = _push_on(world, "X1.1", end, deeper_m=0.002)
        axis = backend.scene.terminals["X1.1"].true[:3, 0]
        assert abs(float(backend.wrist_wrench().force_n @ axis)) < 2.5
        world.wait(0.3)
        assert _where(world, "W1", "X1.1").depth_m - before > 0.0017
        assert np.linalg.norm(_held_in_pad(world)[:3, 3] - held[:3, 3]) < 0.0003
        # The tool stopped deeper than the ferrule went (the push passes only after
        # PUSH_TICKS): the wire still presses it at about push_n (0.48 N measured).
        assert clamp.wire == "W1"
        # Pulled back 3 mm at once: the push ends, the clamp holds at hold_n (not push_n:
        # switchgear seed 12's ferrule slid out at 1.2 N), the wire slides in the 3 N grasp.
        depth = _where(world, "W1", "X1.1").depth_m
        _pull(world, "X1.1", end, back_m=0.003)
        assert not clamp._pushed
        assert abs(_where(world, "W1", "X1.1").depth_m - depth) < 0.0005
        assert clamp.push_load_n(backend.client) < -2.5  # the pull, borne by the hold
        # Bullet keeps the cap as an impulse: a 1.5 N cap set at 1/300 s would hold 5 N at
        # 1/1000 s (more than the grasp pulls); the backend sets it again on a step change.
        clamp.spec = ClampSpec(depth_m=clamp.spec.depth_m, hold_n=1.5)
        p.setTimeStep(1 / 300, physicsClientId=backend.client)
        p.changeConstraint(clamp._constraint, maxForce=1.5, physicsClientId=backend.client)
        backend.set_time_step(0.001)
        _pull(world, "X1.1", world.motion.frame_pose(), back_m=0.005)
        assert clamp.wire is None and _where(world, "W1", "X1.1").depth_m < clamp.spec.depth_m
    finally:
        world.close()


@pytest.mark.slow
def test_a_ferrule_short_of_the_clamp_line_is_not_held() -> None:
    world = World(seed=0)
    try:
        backend = world.backend
        world.pick("W1", force_n=3.0)
        end = _push(world, "X1.1", depth_m=0.006)  # the clamp line is at 9 mm
        assert 0.005 < _where(world, "W1", "X1.1").depth_m < 0.007
        assert backend.clamps["X1.1"].wire is None
        _pull(world, "X1.1", end, back_m=0.003)
        assert _where(world, "W1", "X1.1").depth_m < 0.0045  # it came out with the fingers
        assert backend.clamps["X1.1"].wire is None
    finally:
        world.close()


def test_the_cavity_walls_lie_where_the_scene_says_with_a_funnel_at_the_mouth() -> None:
    # Probed with a 0.5 mm sphere in the hole frame (x into the block): the walls are convex
    # hulls inset by Bullet's 1 mm hull margin, so the surfaces are where the scene puts them
    # (without the inset they were 1 mm fat); the mouth's 1.5 mm, 45° chamfer is a funnel.
    world = World(seed=0)
    try:
        client = world.backend.client
        terminal = world.backend.scene.terminals["X1.1"]
        ball = p.createMultiBody(
            0, p.createCollisionShape(p.GEOM_SPHERE, radius=0.0005, physicsClientId=client), -1, physicsClientId=client
        )

        def gap_mm(x: float, y: float, z: float) -> float:
            point = terminal.true[:3, 3] + terminal.true[:3, :3] @ np.array([x, y, z])
            p.resetBasePositionAndOrientation(ball, point.tolist(), [0, 0, 0, 1], physicsClientId=client)
            points = p.getClosestPoints(terminal.body, ball, 0.01, physicsClientId=client)
            return 1000 * (min(c[8] for c in points) + 0.0005)

        assert gap_mm(0.006, 0.0, 0.0) == pytest.approx(2.5, abs=0.02)  # 5 mm square hole
        assert gap_mm(0.006, 0.002, 0.0) == pytest.approx(0.5, abs=0.02)
        assert gap_mm(0.006, 0.0, -0.002) == pytest.approx(0.5, abs=0.02)
        assert gap_mm(0.010, 0.0, 0.0) == pytest.approx(2.0, abs=0.02)  # the back, 12 mm in
        assert gap_mm(0.0005, 0.0035, 0.0) == pytest.approx(0.0, abs=0.02)  # on the chamfer's face
        assert gap_mm(0.0005, 0.0, 0.0035) == pytest.approx(0.0, abs=0.02)
    finally:
        world.close()
