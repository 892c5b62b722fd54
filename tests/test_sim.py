"""The simulated world: wires, grasps, the tactile pad, the wrist F/T, cameras and faults,
checked from inside the simulator."""

from __future__ import annotations

import json

import numpy as np
import pybullet as p
import pytest

from sim.backend import PyBulletBackend
from sim.camera import decode_segmentation
from sim.grasp import friction_n
from sim.harness import World
from sim.scene import load_scene_file
from sim.tactile import PadContact, TactileSpec, layer_loads, line_contacts, taxel_pattern
from sim.wire import Wire, WireSpec, shape_rest_angles
from tests.conftest import REPO, run_cli
from wiring_bt.backend import BackendConfig
from wiring_bt.errors import UserError
from wiring_bt.faults import parse_plan
from wiring_bt.runner import Runner, RunOptions, prepare

RACK_TOP_Z = 0.08  # sim/scenes/switchgear.yaml: rack centre z 0.04, height 0.08


@pytest.fixture
def world():
    made: list[World] = []

    def make(**kwargs) -> World:
        made.append(World(**kwargs))
        return made[-1]

    yield make
    for w in made:
        w.close()


# the wire ------------------------------------------------------------------------------------


PHYSICS_DT_S = 1 / 300  # sim/scenes/*.yaml


def _free_wire(shape: str = "straight", dt: float = PHYSICS_DT_S):
    client = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=client)
    p.setTimeStep(dt, physicsClientId=client)
    p.setPhysicsEngineParameter(numSolverIterations=50, physicsClientId=client)  # as the scenes
    spec = WireSpec("W")
    root = np.eye(4)
    root[:3, 3] = [0, 0, 0.5]
    wire = Wire(client, spec, root, shape_rest_angles(spec, shape))
    # Clamp the root: a cantilever, as the notes' beam-theory check.
    p.createConstraint(
        wire.body,
        -1,
        -1,
        -1,
        p.JOINT_FIXED,
        [0, 0, 0],
        [-spec.segment_length_m / 2, 0, 0],
        [0, 0, 0.5],
        physicsClientId=client,
    )
    return client, spec, wire


def _run(client: int, seconds: float, wire: Wire, dt: float = PHYSICS_DT_S, push=None) -> None:
    for i in range(int(seconds / dt)):
        if push is not None:
            p.applyExternalForce(
                wire.body,
                wire.ferrule_link,
                push,
                wire.tip_position().tolist(),
                p.WORLD_FRAME,
                physicsClientId=client,
            )
        p.stepSimulation(physicsClientId=client)
        if i % 4 == 3:
            wire.update_plasticity()


def test_cantilever_sag_matches_beam_theory_and_springs_back() -> None:
    client, _, wire = _free_wire()
    try:
        _run(client, 2.0, wire)
        sag_mm = 1000 * (0.5 - wire.tip_position()[2])
        # Beam theory, EI ≈ 0.02 N·m² (shared/notes), 0.228 m wire of 0.157 g/cm: ≈ 1.5 mm.
        assert 0.5 < sag_mm < 4.0
        _run(client, 1.0, wire, push=[0, 0.02, 0])
        pushed_mm = 1000 * wire.tip_position()[1]
        assert pushed_mm > 1.0  # elastic deflection under 0.02 N
        _run(client, 2.0, wire)
        assert abs(1000 * wire.tip_position()[1]) < 0.2  # springs back
        _run(client, 1.0, wire, push=[0, 0.3, 0])
        _run(client, 2.0, wire)
        assert 1000 * wire.tip_position()[1] > 50  # a large push leaves a plastic set
    finally:
        p.disconnect(client)


def test_the_wire_is_as_stiff_at_the_contact_step_as_at_the_scene_step() -> None:
    # A position motor's stiffness goes as kp / step²: unscaled, the cantilever sagged
    # 0.17 mm at 1/1000 s against 1.86 mm at 1/300 s (11x stiffer while inserting, kinder
    # than the calibrated wire); Wire.drive scales kp, and the two agree within 25 %.
    sags, pushes = [], []
    for dt in (PHYSICS_DT_S, 1 / 1000):
        client, _, wire = _free_wire(dt=dt)
        try:
            _run(client, 2.0, wire, dt=dt)
            sags.append(0.5 - wire.tip_position()[2])
            _run(client, 1.0, wire, dt=dt, push=[0, 0.02, 0])
            pushes.append(wire.tip_position()[1])
        finally:
            p.disconnect(client)
    assert sags[1] == pytest.approx(sags[0], rel=0.25), sags
    assert pushes[1] == pytest.approx(pushes[0], rel=0.25), pushes


@pytest.mark.parametrize("shape", ["c1", "c2"])
def test_a_bent_wire_keeps_its_shape_at_rest(shape: str) -> None:
    client, _, wire = _free_wire(shape)
    try:
        _run(client, 0.05, wire)
        bent = wire.centreline()
        _run(client, 3.0, wire)
        after = wire.centreline()
        assert np.max(np.linalg.norm(after - bent, axis=1)) < 0.003
        tip_off_axis = np.linalg.norm(after[-1, 1:] - [0, 0.5])
        # Really bent (the fault is visible): c1 turns the last 33 mm by 34°, c2 sets the
        # terminal 15 mm x sin 34° = 8.5 mm off the wire's line.
        assert tip_off_axis > (0.015 if shape == "c1" else 0.007)
        heading_deg = np.degrees(np.arccos(np.clip(wire.ferrule_pose()[0, 0], -1, 1)))
        if shape == "c1":
            assert heading_deg > 20  # a single curve turns the ferrule
        else:
            assert heading_deg < 5  # an s-shape: offset sideways, the ferrule parallel again
    finally:
        p.disconnect(client)


def test_a_bent_wire_on_the_rack_hangs_at_rest_when_the_job_starts() -> None:
    # A wire still swinging after its first 0.3 s is damped to rest before the run: a bend
    # laid in the table's plane (the fault's first form) rolled over to hang and swung
    # ±18 mm across the rack for seconds, and the hand camera's views each saw the ferrule
    # elsewhere (13 mm of triangulation residual at 36.6°, 8 of 12 views). The bend now
    # droops as laid; either way the terminal hangs still when the job starts.
    straight = World(seed=2000)
    try:
        straight_tip = straight.wire("W3").tip_position()
    finally:
        straight.close()
    world = World(seed=2000, inject=["wire_bent:wire=W3,shape=c1,deg=20"])
    try:
        wire = world.wire("W3")
        assert wire.max_speed_m_s() < 0.002
        start = wire.tip_position()
        assert straight_tip[2] - start[2] > 0.008  # the bent end hangs down (33 mm x sin 20° = 11 mm)
        world.wait(1.0)
        assert np.linalg.norm(wire.tip_position() - start) < 0.001
    finally:
        world.close()


def test_wires_neither_explode_nor_tunnel_at_rest_for_10_s(world) -> None:
    w = world()
    backend = w.backend
    for name in backend.scene.wires:
        backend._set_asleep(name, False)  # simulate them all, not asleep
    w.wait(10.0)
    for name, slot in backend.scene.wires.items():
        line = slot.wire.centreline()
        assert slot.wire.max_speed_m_s() < 0.01, name
        on_rack = line[:, 0] > 0.50 + 0.005  # the part lying on the rack (front edge at x = 0.50)
        assert np.all(line[on_rack, 2] > RACK_TOP_Z), f"{name} sank into the rack"
        assert np.all(np.abs(line[:, 2] - (RACK_TOP_Z + slot.spec.radius_m)) < 0.01), name


def test_pick_lift_hold_keeps_the_wire_in_the_fingers(world) -> None:
    w = world()
    samples: list[tuple[float, float]] = []
    w.watchers.append(lambda w: samples.append((w.wire().max_speed_m_s(), w.wire().centreline()[:, 2].min())))
    tip0 = w.wire().tip_position()
    w.pick("W1")
    w.wait(2.0)
    assert w.backend.grasped_wire == "W1"
    assert w.wire().tip_position()[2] - tip0[2] > 0.08
    assert max(s for s, _ in samples) < 0.5  # no explosion during the lift
    # The wire did not slip through the pads: its grasp point stayed at the TCP.
    line = w.wire().centreline()
    assert np.min(np.linalg.norm(line - w.backend.tcp_pose()[:3, 3], axis=1)) < 0.01
    frame = w.backend.tactile()
    assert frame.taxels_n.sum() > 0.5 and np.all(np.isfinite(frame.taxels_n))


@pytest.mark.parametrize("wire", ["W1", "W2"])
def test_a_grasp_straddling_the_ferrules_root_feels_different_from_a_good_one(world, wire) -> None:
    def halves(back_m: float) -> tuple[float, float]:
        # Close on the wire ``back_m`` from its tip (the named pose is 43 mm back); the load
        # on the ferrule's half of the pad (its -x) and on the other, over the two rows the
        # wire lies across (the outer rows hold only the layer's spread, near the floor).
        # The nominal cell: a straight wire, so the ratio is the pad model's alone (a drawn
        # cell's natural set lifts part of a stiff wire off the pad: 0.71 for W2 at seed 0).
        w = world(options={"randomize": False})
        w.pick(wire, lift_m=0.0, toward_tip_m=0.043 - back_m)
        rows = w.backend.tactile().taxels_n.reshape(4, 4)[1:3]
        return float(rows[:, :2].sum()), float(rows[:, 2:].sum())

    (good_tip, good_root), (short_tip, short_root) = halves(0.040), halves(0.015)
    # The whole line bears in a good grasp; straddling, the ferrule's half bears most.
    assert 0.8 < good_root / good_tip < 1.25
    assert short_root / short_tip < 0.7, (good_root / good_tip, short_root / short_tip)
    assert short_tip + short_root == pytest.approx(good_tip + good_root, rel=0.25)  # the same grip


def test_pick_wire_demo_tree_lifts_the_ferrule_and_feels_it(tmp_path) -> None:
    log: list[dict] = []

    class Probe(PyBulletBackend):
        def step(self, period_s: float) -> None:
            super().step(period_s)
            wire = self.scene.wires["W1"].wire
            log.append(
                {
                    "t": self.time_s(),
                    "tip_z": wire.tip_position()[2],
                    "taxels": self.tactile().taxels_n.sum(),
                    "held": self.grasped_wire == "W1",
                }
            )

    options = RunOptions(out_dir=tmp_path / "run", console=None)
    result = Runner(prepare("trees/pick_wire_demo.yaml", options), options).run(backend_factory=Probe)
    assert result.status == "SUCCESS", result.summary["reason"]
    rise = log[-1]["tip_z"] - log[0]["tip_z"]
    assert rise >= 0.08
    hold = [entry for entry in log if entry["t"] > log[-1]["t"] - 2.0]
    assert all(entry["held"] for entry in hold)
    assert all(entry["taxels"] > 0 for entry in hold)  # the tactile frame is non-zero while held


def test_cli_runs_the_pick_demo(tmp_path) -> None:
    result = run_cli("run", "trees/pick_wire_demo.yaml", "--out", str(tmp_path / "r"), "--quiet", timeout=300)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "SUCCESS" and summary["backend"] == "pybullet" and summary["scene"] == "switchgear"
    assert "pybullet build time" not in result.stderr


def test_a_pressed_tip_pushes_back_on_the_wrist(world) -> None:
    w = world()
    w.pick("W1", lift_m=0.03)
    w.wait(0.5)
    rest = w.backend.wrist_wrench().force_n.copy()
    # Over the rack top, the ferrule hangs 1-2 cm above it: go down until the tip presses.
    w.move_by([0.03, 0, 0])
    forces = []
    w.watchers.append(lambda w: forces.append(np.linalg.norm(w.backend.wrist_wrench().force_n - rest)))
    w.move_by([0, 0, -0.045], speed_m_s=0.01)
    w.wait(0.3)
    assert max(forces) > 0.1  # N: measurable, from the wire pressing on the rack


# the tactile pad -----------------------------------------------------------------------------


def _asymmetry(taxels: np.ndarray) -> float:
    grid = taxels.reshape(4, 4)
    return float((grid[:, 2:].sum() - grid[:, :2].sum()) / max(grid.sum(), 1e-9))


def test_taxel_pattern_is_symmetric_under_normal_load_and_not_under_shear() -> None:
    spec = TactileSpec()
    centre = np.zeros(2)
    press = taxel_pattern(spec, [PadContact(centre, 3.0, np.zeros(2))]).reshape(4, 4)
    assert press.sum() == pytest.approx(3.0)
    np.testing.assert_allclose(press, press[:, ::-1], atol=1e-12)
    np.testing.assert_allclose(press, press[::-1, :], atol=1e-12)
    sheared = taxel_pattern(spec, [PadContact(centre, 3.0, np.array([1.0, 0.0]))])
    assert _asymmetry(sheared) > 0.1
    assert _asymmetry(taxel_pattern(spec, [PadContact(centre, 3.0, np.array([-1.0, 0.0]))])) < -0.1


def test_the_layer_shares_a_load_by_how_deep_each_bit_sinks() -> None:
    k = 1.2e6
    lengths = np.full(4, 0.001)
    even = layer_loads(np.zeros(4), lengths, 2.0, k)
    np.testing.assert_allclose(even, 0.5)
    # Two bits 0.3 mm further away: 2 N on the near 2 mm alone would sink them 0.83 mm, past
    # the far bits, so all four bear, the far ones 0.3 mm less deep.
    stepped = layer_loads(np.array([0.0, 0.0, 3e-4, 3e-4]), lengths, 2.0, k)
    assert stepped.sum() == pytest.approx(2.0)
    sink = (2.0 / k + 2 * 0.001 * 3e-4) / 0.004
    np.testing.assert_allclose(stepped, k * 0.001 * np.maximum(0.0, sink - np.array([0, 0, 3e-4, 3e-4])))
    # A light load stays on the near bits alone.
    light = layer_loads(np.array([0.0, 0.0, 3e-4, 3e-4]), lengths, 0.2, k)
    np.testing.assert_allclose(light, [0.1, 0.1, 0.0, 0.0])
    assert not layer_loads(np.zeros(3), np.full(3, 0.001), 0.0, k).any()


def test_a_wire_straddling_its_ferrules_root_loads_only_the_ferrules_side_of_the_pad() -> None:
    spec = TactileSpec()
    x = np.arange(-0.012, 0.012, spec.line_step_m) + spec.line_step_m / 2
    # The wire across the pad along x at z = 0, touching the face (y = -radius); the
    # ferrule (radius 1.3 mm) for x < 0.003, the insulation (1.0 mm) beyond.
    radii = np.where(x < 0.003, 0.0013, 0.001)
    line = np.column_stack([x, -np.full_like(x, 0.0013), np.zeros_like(x)])
    contacts = line_contacts(spec, line, radii, 3.0, np.zeros(2))
    assert sum(c.normal_n for c in contacts) == pytest.approx(3.0)
    assert all(abs(c.position_m[0]) <= spec.half_size_m for c in contacts)  # only over the pad
    # The ferrule sinks 0.3 mm deeper: per mm it bears several times what the insulation does.
    on_ferrule = np.mean([c.normal_n for c in contacts if c.position_m[0] < 0.003])
    on_insulation = np.mean([c.normal_n for c in contacts if c.position_m[0] > 0.003])
    assert on_ferrule > 3 * on_insulation > 0
    straddling = taxel_pattern(spec, contacts).reshape(4, 4)
    whole = taxel_pattern(spec, line_contacts(spec, line, np.full_like(x, 0.0013), 3.0, np.zeros(2))).reshape(4, 4)
    assert straddling[:, 3].sum() < 0.5 * whole[:, 3].sum()
    assert straddling[:, 0].sum() > 1.2 * whole[:, 0].sum()
    np.testing.assert_allclose(whole, whole[:, ::-1], atol=1e-9)
    assert line_contacts(spec, line + np.array([0.0, 0.0, 0.02]), radii, 3.0, np.zeros(2)) == []  # not over the pad


def test_the_simulated_pad_sees_a_press_symmetric_and_a_shear_asymmetric(world) -> None:
    w = world()
    backend = w.backend
    client = backend.client
    p.setGravity(0, 0, 0, physicsClientId=client)
    pad = backend.link_pose("tactile_pad")
    # A 10 mm block on the pad's face (the wire side is the pad's -y).
    half = 0.005
    block = p.createMultiBody(
        0.01,
        p.createCollisionShape(p.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=client),
        basePosition=(pad[:3, 3] - pad[:3, 1] * (half + 0.0002)).tolist(),
        physicsClientId=client,
    )
    p.changeDynamics(block, -1, lateralFriction=1.0, physicsClientId=client)

    def press(force_pad: np.ndarray, seconds: float = 0.3) -> np.ndarray:
        for _ in range(int(seconds / backend.time_step_s)):
            world_force = pad[:3, :3] @ force_pad
            centre = p.getBasePositionAndOrientation(block, physicsClientId=client)[0]
            p.applyExternalForce(block, -1, world_force.tolist(), centre, p.WORLD_FRAME, physicsClientId=client)
            p.stepSimulation(physicsClientId=client)
        backend._time_s += seconds
        return backend.tactile_sensor.measure(backend.pad_contacts()) - backend.tactile_sensor.offsets

    # Hold the fingers still, then press along +y (into the pad).
    normal = press(np.array([0.0, 2.0, 0.0]))
    assert normal.sum() > 1.0
    assert abs(_asymmetry(normal)) < 0.1
    shear = press(np.array([0.6, 2.0, 0.0]))
    assert _asymmetry(shear) > abs(_asymmetry(normal)) + 0.1


def _along_wire(backend, link: int, wire) -> float:
    """The solver's friction on one pad from the wire, along the wire's axis, N."""
    axis = wire.ferrule_pose()[:3, 0]
    return sum(float(friction_n(c) @ axis) for c in backend._pad_contacts(link) if c[2] == wire.body)


def test_a_held_wire_in_free_air_shears_the_pad_by_the_net_force_not_the_solvers_split(world) -> None:
    # Corner cut (PyBulletBackend._shared_shear): the two pads' friction on a held wire is
    # indeterminate and the solver's split drifts, equal and opposite; the pad reads half
    # the pads' total. Carried through free air after a squeeze (as correct_pose does), the
    # pad must read nearly no shear along the wire; pulled on its ferrule, half the pull.
    w = world(seed=1006)
    w.pick("W2", force_n=3.0)
    backend, wire = w.backend, w.wire("W2")
    w.gripper(0.0, 8.0, 0.3)
    w.gripper(0.0, 3.0, 0.3)
    read, split = [], []
    for offset in ([0.03, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, -0.03], [-0.03, -0.03, 0.03]):
        w.move_by(offset, speed_m_s=0.02)
        w.wait(0.2)
        axis_in_pad = backend.link_pose("tactile_pad")[:3, :3].T @ wire.ferrule_pose()[:3, 0]
        shear = sum((c.shear_n for c in backend.pad_contacts()), np.zeros(2))
        read.append(abs(float(shear @ axis_in_pad[[0, 2]])))
        split.append(abs(_along_wire(backend, backend.pad_link, wire)))
    assert max(read) < 0.05, read  # measured 0.0015 N
    # The fight is there to be cut: 0.15 N here, 0.2-0.75 N on the benchmark's approach.
    assert max(split) > 0.1, split
    # A 2 N pull on the ferrule along its axis: the pad reads about 1 N (the sum, not the fight).
    pulls = []
    for _ in range(int(0.3 / backend.time_step_s)):
        tip = wire.ferrule_pose()
        force = (2.0 * tip[:3, 0]).tolist()
        p.applyExternalForce(
            wire.body, wire.ferrule_link, force, tip[:3, 3].tolist(), p.WORLD_FRAME, physicsClientId=backend.client
        )
        p.stepSimulation(physicsClientId=backend.client)
        axis_in_pad = backend.link_pose("tactile_pad")[:3, :3].T @ tip[:3, 0]
        shear = sum((c.shear_n for c in backend.pad_contacts()), np.zeros(2))
        pulls.append(float(shear @ axis_in_pad[[0, 2]]))
    assert abs(np.median(pulls[len(pulls) // 2 :])) == pytest.approx(1.0, abs=0.25), pulls


def test_tactile_frames_come_at_40_hz(world) -> None:
    w = world()
    times = set()
    for _ in range(50):
        w.tick()
        times.add(round(w.backend.tactile().time_s, 4))
    assert len(times) in (20, 21)  # 0.5 s at 25 ms


# the wrist F/T -------------------------------------------------------------------------------


@pytest.mark.parametrize("load", [[0.0, 0.0, -5.0], [3.0, 0.0, 0.0], [0.0, 4.0, 1.0]])
def test_the_wrist_reads_a_known_load_within_10_percent(world, load) -> None:
    w = world()
    backend = w.backend
    w.wait(0.3)
    at_rest = backend.wrist_wrench()
    assert np.linalg.norm(at_rest.force_n) < 0.05  # the hand's weight is compensated
    load = np.array(load)
    substep = backend._apply_slip  # called before every physics sub-step of a tick

    def push() -> None:
        substep()
        pad = backend.link_pose("tactile_pad")
        p.applyExternalForce(
            backend.robot.body,
            backend.pad_link,
            load.tolist(),
            pad[:3, 3].tolist(),
            p.WORLD_FRAME,
            physicsClientId=backend.client,
        )

    backend._apply_slip = push
    w.wait(0.6)
    hand = backend.link_pose("panda_hand")
    measured_world = hand[:3, :3] @ backend.wrist_wrench().force_n
    assert np.linalg.norm(measured_world - load) <= 0.1 * np.linalg.norm(load)


# cameras and faults --------------------------------------------------------------------------


def test_cameras_return_frames_and_a_blackout_blacks_one_out(world) -> None:
    w = world(inject=["camera_blackout:camera=hand"])
    hand, side = w.backend.capture("hand"), w.backend.capture("side")
    assert hand.image_rgb.shape == (240, 320, 3) and not hand.image_rgb.any()
    assert side.image_rgb.any()
    with pytest.raises(Exception, match="has no camera 'top'"):
        w.backend.capture("top")


def test_tactile_dropout_answers_nan(world) -> None:
    w = world(inject=["tactile_dropout:mode=nan,after_s=0.1"])
    w.wait(0.2)
    frame = w.backend.tactile()
    assert not frame.valid and np.isnan(frame.taxels_n).all()


def test_terminal_displaced_and_hole_misaligned_move_the_truth_not_the_nominal(world) -> None:
    plain = world(seed=3)
    moved = world(seed=3, inject=["terminal_displaced:wire=W2,mm=20", "hole_misaligned:terminal=X1.3,mm=3"])
    for name in ("W1", "W2"):
        assert np.allclose(plain.backend.named_poses()[name].position_m, moved.backend.named_poses()[name].position_m)
    shift = np.linalg.norm(moved.wire("W2").root_pose()[:3, 3] - plain.wire("W2").root_pose()[:3, 3])
    assert 0.005 < shift < 0.025
    assert np.linalg.norm(moved.wire("W1").root_pose()[:3, 3] - plain.wire("W1").root_pose()[:3, 3]) < 1e-3
    terminals_plain, terminals_moved = plain.backend.scene.terminals, moved.backend.scene.terminals
    offset = np.linalg.norm(terminals_moved["X1.3"].true[:3, 3] - terminals_plain["X1.3"].true[:3, 3])
    assert offset == pytest.approx(0.003, abs=1e-6)
    assert np.allclose(terminals_moved["X1.2"].true, terminals_plain["X1.2"].true)


def test_unreachable_target_puts_the_wire_out_of_reach(world) -> None:
    w = world(inject=["unreachable_target:wire=W3"])
    true_tip = w.wire("W3").tip_position()
    assert np.linalg.norm(true_tip[:2]) > 1.0


def test_grasp_slip_slides_the_wire_in_the_fingers(world) -> None:
    def slide(inject) -> float:
        w = world(inject=inject)
        w.pick("W1", lift_m=0.0)
        before = w.wire().ferrule_pose()[:3, 3] - w.backend.tcp_pose()[:3, 3]
        w.move_by([0.0, 0.06, 0.08])
        w.wait(0.3)
        after = w.wire().ferrule_pose()[:3, 3] - w.backend.tcp_pose()[:3, 3]
        return float(np.linalg.norm(after - before))

    assert slide([]) < 0.002
    assert slide(["grasp_slip:wire=W1,mm=8"]) > 0.005


def test_the_squeeze_the_snag_pulls_against_is_the_solved_one_across_a_change_of_step(world) -> None:
    # The step turns finer as the ferrule nears a mouth (sim/backend.py), where a
    # grasp_slip:during=insertion snag starts: its pull is friction's limit at this squeeze.
    w = world()
    w.pick("W1", lift_m=0.0)
    body = w.wire("W1").body
    squeeze = w.backend.squeeze_n(body)
    assert squeeze == pytest.approx(6.0, rel=0.1)  # 3 N on each pad
    w.backend.set_time_step(0.001)  # from 1/300 s: Bullet's report is 3.3x over until a step is solved
    raw = sum(
        c[9] for c in p.getContactPoints(bodyA=w.backend.robot.body, bodyB=body, physicsClientId=w.backend.client)
    )
    assert raw > 2.5 * squeeze
    assert w.backend.squeeze_n(body) == pytest.approx(squeeze, rel=1e-6)
    w.tick()
    assert w.backend.squeeze_n(body) == pytest.approx(6.0, rel=0.1)


def test_rope_tangle_crosses_the_rope(world) -> None:
    w = world(scene="reshape", inject=["rope_tangle"])
    w.wait(0.5)
    line = w.backend.scene.rope.centreline()[:, :2]
    # Some pair of non-neighbouring points lies closer than the rope's diameter: it crosses.
    gaps = np.linalg.norm(line[:, None, :] - line[None, :, :], axis=2)
    far_apart = np.abs(np.arange(len(line))[:, None] - np.arange(len(line))[None, :]) > 3
    assert gaps[far_apart].min() < 0.01


def test_unknown_scene_and_misplaced_faults_are_user_errors() -> None:
    with pytest.raises(UserError, match=r"unknown scene 'swichgear' \(did you mean 'switchgear'\?\)"):
        PyBulletBackend(BackendConfig(kind="pybullet", scene="swichgear"))
    backend = PyBulletBackend(BackendConfig(kind="pybullet", scene="switchgear"))
    try:
        with pytest.raises(UserError, match="rope_tangle needs --scene reshape"):
            backend.start(parse_plan(["rope_tangle"]))
    finally:
        backend.close()
    assert load_scene_file("reshape")["rope"]["segments"] == 20


# the seed draws the world ---------------------------------------------------------------


def test_the_seed_draws_where_each_wire_lies_and_the_tree_knows_only_the_nominal(world) -> None:
    a, b = world(seed=0), world(seed=23)
    for name in ("W1", "W2", "W3"):
        assert np.allclose(a.backend.named_poses()[name].position_m, b.backend.named_poses()[name].position_m)
        nominal = a.backend.named_poses()[f"{name}.ferrule"].position_m
        offsets = [w.wire(name).ferrule_pose()[:3, 3] - nominal for w in (a, b)]
        assert np.linalg.norm(offsets[0] - offsets[1]) > 0.001  # a different place for each seed
        for offset in offsets:  # within the rack's uncertainty (±10 mm along, ±8 across, ±3°)
            assert abs(offset[0]) < 0.016 and abs(offset[1]) < 0.014
    holes = [w.backend.scene.terminals["X1.1"].true[:3, 3] for w in (a, b)]
    assert np.linalg.norm(holes[0] - holes[1]) > 1e-4
    assert world(seed=0).wire("W1").ferrule_pose()[:3, 3] == pytest.approx(a.wire("W1").ferrule_pose()[:3, 3])


def test_randomize_false_gives_the_nominal_cell(world) -> None:
    w = world(seed=23, options={"randomize": False})
    for name in ("W1", "W2"):
        nominal = w.backend.named_poses()[f"{name}.ferrule"].matrix()
        assert np.linalg.norm(w.wire(name).ferrule_pose()[:3, 3] - nominal[:3, 3]) < 0.001
    terminal = w.backend.scene.terminals["X1.2"]
    assert np.allclose(terminal.true, terminal.nominal)


def test_terminal_displaced_moves_the_wire_by_the_millimetres_it_says(world) -> None:
    plain = world(seed=3)
    moved = world(seed=3, inject=["terminal_displaced:wire=W2,mm=15"])
    shift = moved.wire("W2").root_pose()[:3, 3] - plain.wire("W2").root_pose()[:3, 3]
    assert 1000 * np.linalg.norm(shift[:2]) == pytest.approx(15.0, abs=1.0)


def test_a_scene_file_is_validated_like_a_tree_file(tmp_path) -> None:
    text = (REPO / "sim" / "scenes" / "switchgear.yaml").read_text()
    bad = tmp_path / "cell.yaml"
    bad.write_text(text.replace("  pitch: 0.05 ", "  pich: 0.05 ").replace("  blocks: 4", "  blocks: four"))
    result = run_cli("run", "trees/switchgear.yaml", "--scene", str(bad), "--out", str(tmp_path / "r"))
    assert result.returncode == 2
    assert "cell.yaml:15:3: rack: unknown key 'pich' (did you mean 'pitch'?)" in result.stderr
    assert "din_rail.blocks: expected a positive integer, got 'four'" in result.stderr
    assert "rack: needs 'pitch:'" in result.stderr
    assert not (tmp_path / "r").exists()
    good = tmp_path / "mine.yaml"
    good.write_text(text)
    assert load_scene_file(good)["name"] == "switchgear"


def test_shear_along_a_wire_across_the_whole_pad_shows_on_the_taxels() -> None:
    # A wire lying across the pad along x, pulled along its axis (as an insertion's push
    # loads a held wire): the pattern tilts towards the pull, as much for a line as for a
    # point; pushed the other way, the other way. Without shear, symmetric.
    spec = TactileSpec()
    x = np.arange(-0.012, 0.012, spec.line_step_m) + spec.line_step_m / 2
    line = np.column_stack([x, -np.full_like(x, 0.0013), np.zeros_like(x)])
    radii = np.full_like(x, 0.0013)
    for pull, sign in ((np.array([2.0, 0.0]), 1.0), (np.array([-2.0, 0.0]), -1.0)):
        contacts = line_contacts(spec, line, radii, 3.0, pull)
        assert sign * _asymmetry(taxel_pattern(spec, contacts)) > 0.3
    assert abs(_asymmetry(taxel_pattern(spec, line_contacts(spec, line, radii, 3.0, np.zeros(2))))) < 1e-9
    # The shear moves load but adds none: the pad still reads the normal force.
    assert taxel_pattern(spec, line_contacts(spec, line, radii, 3.0, np.array([2.0, 0.0]))).sum() == pytest.approx(3.0)


def _rendered_ferrule_mm(exact: bool) -> tuple[float, float]:
    """Length and width of a W1 ferrule as the TinyRenderer draws it, seen square-on from
    1 m away through a narrow lens (0.02 mm per pixel on the wire's plane)."""
    import math
    from dataclasses import replace

    from sim.wire import wire_2mm

    client = p.connect(p.DIRECT)
    try:
        spec = replace(wire_2mm("W1", (0.8, 0.1, 0.1, 1.0)), exact_visual=exact)
        root = np.eye(4)
        root[:3, 3] = [-spec.length_m + spec.ferrule_length_m / 2, 0.0, 0.0]  # ferrule centred
        wire = Wire(client, spec, root)
        size, span_m = 1600, 0.032
        fov = 2 * math.degrees(math.atan(span_m / 2 / 1.0))
        view = p.computeViewMatrix([0, 0, 1.0], [0, 0, 0], [0, 1, 0], physicsClientId=client)
        projection = p.computeProjectionMatrixFOV(fov, 1.0, 0.5, 1.5, physicsClientId=client)
        image = p.getCameraImage(
            size, size, view, projection, renderer=p.ER_TINY_RENDERER,
            flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX, physicsClientId=client,
        )  # fmt: skip
        bodies, links = decode_segmentation(np.reshape(image[4], (size, size)))
        rows, cols = np.nonzero((bodies == wire.body) & (links == wire.ferrule_link))
        mm_per_px = 1000 * span_m / size
        return (np.ptp(cols) + 1) * mm_per_px, (np.ptp(rows) + 1) * mm_per_px
    finally:
        p.disconnect(client)


def test_a_wire_drawn_as_a_mesh_renders_the_solid_it_is_and_bullet_s_primitive_does_not() -> None:
    # The corner the README names: Bullet's primitive cylinder is drawn 1 mm larger all
    # round (its hull's collision margin); the mesh (WireSpec.exact_visual) is the solid.
    length, width = _rendered_ferrule_mm(exact=True)
    assert length == pytest.approx(18.0, abs=0.15)
    assert width == pytest.approx(2.6, abs=0.15)
    length, width = _rendered_ferrule_mm(exact=False)  # measured: 19.82 × 4.62 mm
    assert length == pytest.approx(19.8, abs=0.15)
    assert width == pytest.approx(4.6, abs=0.15)
