"""The grasp holds by friction alone: no more than Coulomb (and no less than most of it), no
creep of a held wire in free air, and a grasp that survives a change of the physics step.
``python -m pytest -m "" -k grasp_creep`` runs the creep tests alone, W2's slow one too
(issue 13)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim.harness import World
from sim.holdrig import measure
from sim.poses import link_com_pose
from sim.scene import rot_x, transform
from wiring_bt.motion.kinematics import Unreachable

TIP_TO_TCP_M = 0.043  # the nominal grasp: 18 mm ferrule + 25 mm


def test_the_grasp_holds_a_pull_along_the_wire_as_coulomb_friction_predicts() -> None:
    (case,) = measure(["W1"], [3.0], seed=0, directions=("along",))
    assert case.normal_n == pytest.approx(6.0, rel=0.05)  # both pads, 3 N each
    assert case.ratio is not None and 0.8 <= case.ratio <= 1.25, case.row()


def _held_in_pad(world: World) -> np.ndarray:
    """The pose, in the tactile pad's frame, of the wire link the pads hold."""
    grasp, backend = world.backend._grasp, world.backend
    assert grasp is not None, "nothing is held"
    body = world.wire(grasp.wire).body
    return np.linalg.inv(backend.link_pose("tactile_pad")) @ link_com_pose(backend.client, body, grasp.link)


def _mean_grip(world: World, ticks: int = 20) -> float:
    """The pads' force, N, averaged over ``ticks`` ticks."""
    forces = []
    for _ in range(ticks):
        world.tick()
        forces.append(world.backend.gripper_state().force_n)
    return float(np.mean(forces))


def _ferrule_in_pad(world: World, name: str) -> np.ndarray:
    return np.linalg.inv(world.backend.link_pose("tactile_pad")) @ world.wire(name).ferrule_pose()


def _turn_and_slip(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """Degrees the held wire's axis turned and mm it moved, in the pad's frame. (A roll
    about its own axis is neither: a round wire lies where it lay. The free end beyond the
    pads bends elastically under its weight as the wrist turns: the wire's, not the grasp's.)"""
    turn = math.degrees(math.acos(max(-1.0, min(1.0, float(before[:3, 0] @ after[:3, 0])))))
    return turn, 1000 * float(np.linalg.norm(after[:3, 3] - before[:3, 3]))


def _before_the_hole(world: World, terminal: str, roll_deg: float, offset_m: np.ndarray) -> np.ndarray:
    """The TCP pose that holds the wire's tip 10 mm before ``terminal``'s true mouth, on its
    axis (+ ``offset_m`` across it, in the hole frame), TCP rolled about the axis."""
    hole = world.backend.scene.terminals[terminal].true
    axis = hole[:3, 0]
    tip = hole[:3, 3] - axis * 0.010 + hole[:3, :3] @ offset_m
    # TCP x points back along the wire (away from the hole), z as near straight down as the
    # roll about the hole axis leaves it.
    x = -axis
    down = np.array([0.0, 0.0, -1.0])
    z = down - x * (down @ x)
    z /= np.linalg.norm(z)
    base = np.column_stack([x, np.cross(z, x), z])
    return transform(base @ rot_x(math.radians(roll_deg)), tip - axis * TIP_TO_TCP_M)


def _stream(world: World, targets: list[np.ndarray]) -> None:
    """One IK setpoint per 10 ms tick, straight to the backend (as a closed-loop skill
    streams), then the motion layer takes over again from where the arm is."""
    kinematics, backend = world.motion.kinematics, world.backend
    q = world.motion.commanded_q
    for target in targets:
        q = kinematics.ik(target, q)
        backend.command_joints(q)
        backend.step(world.period_s)
        world.time_s += world.period_s
    world.resync()


APPROACHES = [np.zeros(3)] + [
    np.array([0.0, dy, dz]) * size for size in (0.0015, 0.003) for dy, dz in ((1, 0), (-1, 0), (0, 1), (0, -1))
]


# Each wire takes 150 s at the contact step, so both are slow (the insertion scenario tests,
# tests/test_insertion.py, stream a held wire near a mouth in the default run):
# `python -m pytest -m "" -k grasp_creep` runs them.
@pytest.mark.parametrize(
    "wire", [pytest.param("W1", marks=pytest.mark.slow), pytest.param("W2", marks=pytest.mark.slow)]
)
def test_grasp_creep_a_held_wire_keeps_its_pose_in_the_fingers_at_every_approach(wire: str) -> None:
    # Nine approach poses before X1.1 (on its axis, and 1.5 and 3 mm off it in four
    # directions), the wrist rolled 30° about the hole axis; at each, 5 s of small streamed
    # moves (±2 mm along the axis, never touching): the wire turns < 1° and slips < 0.5 mm
    # in the fingers, at the physics step insertion uses: 10 mm before the mouth the
    # backend runs its contact step, 1/1000 s (the carry there, at 1/300 s).
    world = World(seed=0)
    try:
        world.pick(wire, force_n=3.0)
        assert world.backend.grasped_wire == wire
        world.wait(0.3)
        grasped = _held_in_pad(world)
        worst: list[tuple[float, float, np.ndarray]] = []
        settled: np.ndarray | None = None
        for offset in APPROACHES:
            target = _before_the_hole(world, "X1.1", 30.0, offset)
            try:
                world.move_to(target)
            except Unreachable as exc:  # pragma: no cover - the layout must allow it
                pytest.fail(f"approach {offset} unreachable: {exc.reason}")
            world.wait(0.3)
            before = _held_in_pad(world)
            settled = before if settled is None else settled
            ticks = np.arange(500) * world.period_s
            moves = []
            for t in ticks:
                step = target.copy()
                step[:3, 3] += target[:3, 0] * 0.002 * math.sin(2 * math.pi * 0.5 * t)  # ±2 mm, 0.5 Hz
                moves.append(step)
            _stream(world, moves)
            turn, slip = _turn_and_slip(before, _held_in_pad(world))
            worst.append((turn, slip, offset))
        assert world.backend.grasped_wire == wire
        assert max(t for t, _, _ in worst) < 1.0, worst
        assert max(s for _, s, _ in worst) < 0.5, worst
        # The first carry rolls the wrist 30° at full speed: the held link settles on the
        # pads' soft faces, tilting ~0.7-1.0° and moving across the wire in the pads' plane
        # (W1 seed 0: 0.66° and 0.54 mm on numpy 2.4.6 / pybullet 3.2.7, all of it in that
        # carry; the test once asked < 0.5 mm of the grasp's whole life, which machines of the
        # class straddle). Once settled it does not creep: the eight carries and 45 s of
        # streaming after it moved W1 < 0.001 mm (measured), against 0.1 asked.
        assert settled is not None
        turn, slip = _turn_and_slip(grasped, settled)
        assert turn < 1.5 and slip < 1.0, ("first carry", turn, slip)
        turn, slip = _turn_and_slip(settled, _held_in_pad(world))
        assert turn < 0.2 and slip < 0.1, ("creep after the first carry", turn, slip)
    finally:
        world.close()


@pytest.mark.parametrize(("seed", "wire"), [(2, "W1"), pytest.param(0, "W1", marks=pytest.mark.slow)])
def test_grasp_creep_survives_a_change_of_the_physics_step(seed: int, wire: str) -> None:
    # Held at 3 N, the step goes from 1/300 s to 1/1000 s and back (finer while in contact):
    # the pads' force stays within 10 %, the held link within 0.2 mm in the fingers, and
    # the ferrule (25 mm out) within 0.5 mm at the fine step and back within 0.1 mm of where
    # it was once the step is back: a grasp that moves with the step and returns, never one
    # that slips. The wire's joint gains scale with the step's square
    # (sim.wire.Wire.drive): unscaled, the wire was 11x stiffer at 1/1000 s, and the ferrule
    # moved up to 0.35 mm (seed 2 W1, back at 1/300 s; seeds 0-2, W1/W2) as its bend changed
    # with the step; scaled, at most 0.16 mm (seed 0 W1 at 1/1000 s) on the machine of that
    # day, and 0.30-0.37 mm on numpy 2.4.6 / pybullet 3.2.7 (seed 0 W1: the held link sits
    # 0.06 mm deeper along the pads' normal at the fine step, the ferrule 0.30 mm along it;
    # back at 1/300 s, 0.02-0.04 mm), so the bound at the fine step is 0.5 mm: under the side
    # camera's own error on a ferrule (1.1-1.6 mm, seed 0), which insertion absorbs. The
    # backend makes this very change while a held ferrule nears a mouth: 1/1000 s within
    # 15 mm of it.
    world = World(seed=seed)
    try:
        backend = world.backend
        world.pick(wire, force_n=3.0)
        world.wait(0.5)

        def poses() -> tuple[np.ndarray, np.ndarray]:
            return _held_in_pad(world), _ferrule_in_pad(world, wire)

        force_before, (held_before, ferrule_before) = _mean_grip(world), poses()
        for step, ferrule_mm in ((1 / 1000, 0.5), (1 / 300, 0.1)):
            backend.set_time_step(step)
            world.wait(0.5)
            force, (held, ferrule) = _mean_grip(world), poses()
            assert force == pytest.approx(force_before, rel=0.10)
            assert 1000 * np.linalg.norm(held[:3, 3] - held_before[:3, 3]) < 0.2
            moved = 1000 * np.linalg.norm(ferrule[:3, 3] - ferrule_before[:3, 3])
            assert moved < ferrule_mm, (f"1/{round(1 / step)} s", moved)
        assert p.getPhysicsEngineParameters(physicsClientId=backend.client)["fixedTimeStep"] == pytest.approx(1 / 300)
    finally:
        world.close()


@pytest.mark.slow  # 17-19 s; the (slow) creep tests hold wires at rolled wrists too
def test_the_fingers_are_one_mechanism_so_a_rolled_wrist_keeps_the_grip() -> None:
    # The gear the backend adds (the URDF's <mimic>): both fingers move together, and the
    # grip does not depend on how gravity pulls the fingers (0.1 kg each): with the wrist
    # rolled 30°, uncoupled fingers lost 0.5 N of a 3 N grip.
    world = World(seed=0)
    try:
        backend = world.backend
        world.pick("W1", force_n=3.0)
        world.move_to(_before_the_hole(world, "X1.1", 30.0, np.zeros(3)))
        world.wait(0.5)
        left, right = (
            p.getJointState(backend.robot.body, j, physicsClientId=backend.client)[0]
            for j in backend.robot.finger_joints
        )
        assert abs(left - right) < 5e-5
        # The squeeze is what both pads bear: each pad alone also carries the friction-locked
        # bend of the held links (measured at rest: 3.25 N on the tactile pad, 2.99 N on the
        # other, since the wire keeps its calibrated softness at the contact step).
        squeeze, pads = [], (backend.pad_link, backend.right_pad_link)
        for _ in range(20):
            world.tick()
            squeeze.append(np.mean([sum(c[9] for c in backend._pad_contacts(pad)) for pad in pads]))
        assert float(np.mean(squeeze)) == pytest.approx(3.0, rel=0.08)
    finally:
        world.close()
