"""The reshape rope (thesis ch. 5): its physics, the drawn start, and the shape
representations of §5.5.2 (key-points path, 16×10 grid, state, overlap)."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pybullet as p
import pytest

from sim.backend import PyBulletBackend
from skills.perception.rope import (
    NoRope,
    cell_centre,
    cell_of,
    key_points,
    overlap,
    release_index,
    rope_only,
    spatial_grid,
    state,
)
from wiring_bt.backend import BackendConfig
from wiring_bt.faults import FaultPlan, parse_fault

PARK = np.array([0.0, -1.2, 0.0, -2.9, 0.0, 1.9, 0.785])


def _reshape(seed: int = 0, faults: tuple[str, ...] = (), **options: object) -> PyBulletBackend:
    backend = PyBulletBackend(BackendConfig(kind="pybullet", scene="reshape", seed=seed, options=dict(options)))
    backend.start(FaultPlan([parse_fault(f) for f in faults]))
    backend.reset_arm(PARK)
    return backend


def _run(backend: PyBulletBackend, seconds: float) -> None:
    for _ in range(round(seconds / 0.01)):
        backend.step(0.01)


def _keep_awake(backend: PyBulletBackend) -> None:
    """The rope sleeps while the arm is far and it is still (the backend's economy, tested
    below): a test of its physics keeps it awake, so that friction, not sleep, holds it."""
    backend._set_asleep("rope", False)
    backend._next_wake_check = math.inf


def test_a_rope_keeps_a_dropped_shape_and_drags_its_neighbours_when_lifted() -> None:
    backend = _reshape(seed=3)
    try:
        _keep_awake(backend)
        rope = backend.scene.rope
        _run(backend, 0.5)
        rest = rope.centreline()
        _run(backend, 3.0)
        assert np.linalg.norm(rope.centreline() - rest, axis=1).max() < 0.001  # its start shape stays put
        # Lift node 10 by 5 cm (a point-to-point constraint, 5 N at most), carry it 10 cm, lower, let go.
        link = rope.capsule_links[10]
        start = np.array(p.getLinkState(rope.body, link, physicsClientId=backend.client)[0])
        grip = p.createConstraint(
            rope.body, link, -1, -1, p.JOINT_POINT2POINT, [0, 0, 0], [0, 0, 0], start.tolist(),
            physicsClientId=backend.client,
        )  # fmt: skip
        path = [start + np.array([0, 0, 0.05 * t]) for t in np.linspace(0, 1, 100)]
        path += [start + np.array([0.1 * t, 0, 0.05]) for t in np.linspace(0, 1, 100)]
        path += [start + np.array([0.1, 0, 0.05 * (1 - t)]) for t in np.linspace(0, 1, 100)]
        lifted = None
        for k, target in enumerate(path):
            p.changeConstraint(grip, target.tolist(), maxForce=5, physicsClientId=backend.client)
            backend.step(0.01)
            if k == 99:
                lifted = rope.centreline()
        assert lifted is not None
        z = lifted[:, 2]
        node = 11  # centreline: the root, then each capsule's start
        assert z[node] > 0.045
        assert z[node - 1] > 0.02 and z[node + 1] > 0.02  # the neighbours come up with it ...
        assert z[0] < 0.004 and z[-1] < 0.004  # ... the ends stay on the table (a rope, not a rod)
        dragged = np.linalg.norm(lifted[[0, -1], :2] - rest[[0, -1], :2], axis=1)
        assert dragged.max() > 0.005  # and are pulled in along it
        p.removeConstraint(grip, physicsClientId=backend.client)
        _run(backend, 0.5)
        dropped = rope.centreline()
        assert rope.max_speed_m_s() < 0.05  # no explosion
        assert dropped[:, 2].min() > rope.spec.radius_m - 0.0005  # no tunnelling into the table
        assert np.linalg.norm(dropped[node, :2] - (start[:2] + np.array([0.1, 0.0]))) < 0.02
        _run(backend, 3.0)
        assert np.linalg.norm(rope.centreline() - dropped, axis=1).max() < 0.001  # the dropped shape stays
    finally:
        backend.close()


@pytest.mark.parametrize("faults", [(), ("rope_tangle",)])
def test_a_built_rope_starts_inside_no_solid(faults: tuple[str, ...]) -> None:
    # The start shape is laid out by resetting the rope's joints (Wire.set_shape): nothing
    # of it may start inside the table or inside itself.
    backend = PyBulletBackend(BackendConfig(kind="pybullet", scene="reshape", seed=1))
    backend.start(FaultPlan([parse_fault(f) for f in faults]))
    try:
        rope = backend.scene.rope
        contacts = p.getContactPoints(bodyA=rope.body, physicsClientId=backend.client)
        assert all(c[8] > -0.0005 for c in contacts), min(c[8] for c in contacts)
    finally:
        backend.close()


def test_a_tangled_rope_lies_on_itself_and_stays_so() -> None:
    backend = _reshape(seed=1, faults=("rope_tangle",))
    try:
        _keep_awake(backend)
        rope = backend.scene.rope
        _run(backend, 1.0)
        before = rope.centreline()
        assert before[:, 2].max() > 1.5 * rope.spec.diameter_m  # one part lies across another
        _run(backend, 2.0)
        assert np.linalg.norm(rope.centreline() - before, axis=1).max() < 0.002
    finally:
        backend.close()


def test_the_rope_sleeps_while_the_arm_is_away_and_wakes_as_it_comes() -> None:
    from sim.harness import World

    world = World(seed=3, scene="reshape")
    try:
        world.teleport(PARK)
        world.wait(1.5)
        assert "rope" not in world.backend._awake
        rope = world.backend.scene.rope
        point = rope.centreline()[10]
        target = world.tcp()
        target[:3, 3] = [point[0], point[1], 0.06]
        world.move_to(target)
        world.wait(0.1)
        assert "rope" in world.backend._awake
    finally:
        world.close()


def test_the_seed_draws_the_rope_s_start_inside_the_top_camera_s_view() -> None:
    shapes = []
    for seed in (0, 1):
        backend = _reshape(seed=seed)
        try:
            frame = backend.capture("top", with_segmentation=True)
            from sim.camera import decode_segmentation

            objects, _ = decode_segmentation(frame.segmentation)
            rope = backend.scene.rope
            shapes.append(rope.centreline())
            border = np.concatenate(
                [objects[:2].ravel(), objects[-2:].ravel(), objects[:, :2].ravel(), objects[:, -2:].ravel()]
            )
            assert np.count_nonzero(objects == rope.body) > 500
            assert not np.any(border == rope.body)  # all of it in the view
        finally:
            backend.close()
    assert np.linalg.norm(shapes[0] - shapes[1], axis=1).max() > 0.02
    nominal = _reshape(seed=0, randomize=False)
    try:
        points = nominal.scene.rope.centreline()
        assert np.ptp(points[:, 0]) < 0.002  # the tutorial cell: a straight rope along y
    finally:
        nominal.close()


# the shape representations ---------------------------------------------------------------
def _drawn(points: list[tuple[int, int]], shape: tuple[int, int] = (360, 480), width: int = 3) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    cv2.polylines(mask, [np.array(points, np.int32)], False, 1, width)
    return mask.astype(bool)


def test_the_grid_marks_the_cells_a_rope_crosses() -> None:
    mask = _drawn([(10, 100), (470, 100)])  # a horizontal rope through row 100 of 360
    grid = spatial_grid(mask)
    assert grid.shape == (10, 16)
    assert grid[2].all() and grid.sum() == 16  # row 100 // 36 = 2, every column
    assert spatial_grid(np.zeros((360, 480), bool)).sum() == 0


def test_stray_detections_away_from_the_rope_leave_the_mask_and_its_grid() -> None:
    rope = _drawn([(40, 100), (200, 110), (300, 200)])
    split = rope.copy()
    split[100:120, 118:122] = False  # a missed stretch 4 px long splits the rope in two
    noisy = split.copy()
    noisy[300:308, 400:410] = True  # stray blobs of a textured table, each enough to mark a cell
    noisy[20:26, 420:430] = True
    noisy[330:334, 20:60] = True
    assert (spatial_grid(noisy) != spatial_grid(rope)).sum() == 3
    cleaned = rope_only(noisy)
    assert (cleaned == split).all()  # both pieces of the rope kept, every stray blob dropped
    assert (spatial_grid(cleaned) == spatial_grid(rope)).all()
    assert (rope_only(rope) == rope).all()


def test_state_and_overlap_follow_eq_5_1_and_5_2() -> None:
    current = np.zeros((10, 16), np.uint8)
    target = np.zeros((10, 16), np.uint8)
    current[2, :8] = 1
    target[2, 4:12] = 1
    s = state(current, target)
    assert set(np.unique(s)) == {0, 1, 2, 3}
    assert (s[2, :4] == 2).all() and (s[2, 4:8] == 3).all() and (s[2, 8:12] == 1).all()
    assert overlap(s) == pytest.approx(4 / 12)
    assert overlap(state(target, target)) == 1.0
    assert overlap(state(current, np.zeros_like(current))) == 0.0


def test_key_points_walk_from_one_end_to_the_other_in_order() -> None:
    points = [(40, 300), (120, 200), (240, 180), (360, 60), (440, 80)]
    path = key_points(_drawn(points), count=30)
    ends = path.points_px[[0, -1]]
    truth = np.array([points[0], points[-1]], float)
    if np.linalg.norm(ends[0] - truth[0]) > np.linalg.norm(ends[0] - truth[1]):
        ends = ends[::-1]
    assert np.linalg.norm(ends - truth, axis=1).max() < 8  # the walk ends at the rope's ends
    steps = np.linalg.norm(np.diff(path.points_px, axis=0), axis=1)
    assert steps.max() < 1.5 * steps.mean()  # equally spaced, never jumping across
    polyline = sum(np.linalg.norm(np.subtract(b, a)) for a, b in itertools.pairwise(points))
    assert path.length_px == pytest.approx(polyline, rel=0.1)
    # A stray blob elsewhere is not the rope.
    noisy = _drawn(points)
    noisy[10:20, 10:20] = True
    assert np.linalg.norm(key_points(noisy, count=30).points_px - path.points_px, axis=1).max() < 3
    with pytest.raises(NoRope):
        key_points(np.zeros((360, 480), bool))


def test_the_release_point_projects_along_the_path_with_matched_ends() -> None:
    assert release_index(0, 32, 32) == 0
    assert release_index(31, 32, 32) == 31
    assert release_index(10, 20, 40) == 20
    assert release_index(19, 20, 40) == 38  # ⌊19·40/20 + ½⌋
    current = key_points(_drawn([(40, 300), (440, 300)]), count=20)
    target = key_points(_drawn([(40, 100), (440, 100)]), count=20)
    matched = target.matched_to(current)
    assert np.linalg.norm(matched.points_px[0] - current.points_px[0]) < np.linalg.norm(
        matched.points_px[-1] - current.points_px[0]
    )
    assert cell_of(cell_centre((3, 7), (360, 480)), (360, 480)) == (3, 7)


# the segmenter ---------------------------------------------------------------------------
def test_the_shipped_segmenter_finds_the_rope_on_a_table_it_never_saw() -> None:
    # A world no training render came from (training: seeds 0-399), randomised as a run's
    # is (texture, clutter, light): the mask from RGB alone against the simulator's, and
    # the key-points walk ends at the rope's true ends.
    from sim.camera import decode_segmentation
    from skills.learning.rope_segmenter import iou, load_segmenter, rope_mask
    from skills.perception.geometry import project

    model = load_segmenter()
    for seed in (90001, 90002):
        backend = _reshape(seed=seed)
        try:
            _run(backend, 0.3)
            frame = backend.capture("top", with_segmentation=True)
            objects, _ = decode_segmentation(frame.segmentation)
            truth = objects == backend.scene.rope.body
            predicted = rope_mask(model, frame.image_rgb)
            assert iou(predicted, truth) > 0.6, seed
            ends, _ = project(frame.K, frame.T_world_cam, backend.scene.rope.centreline()[[0, -1]])
            walk = key_points(predicted).points_px[[0, -1]]
            if np.linalg.norm(walk[0] - ends[0]) > np.linalg.norm(walk[0] - ends[1]):
                walk = walk[::-1]
            assert np.linalg.norm(walk - ends, axis=1).max() < 15, (walk, ends)  # px, 1.6 mm each
        finally:
            backend.close()


def test_the_training_command_reproduces_its_weights(tmp_path, monkeypatch) -> None:
    import torch

    from sim.training.train_rope import train_rope_segmenter

    monkeypatch.setenv("WIRING_BT_CACHE", str(tmp_path / "cache"))
    first = train_rope_segmenter(renders=4, steps=3, out=str(tmp_path / "a.pt"), workers=1)
    second = train_rope_segmenter(renders=4, steps=3, out=str(tmp_path / "b.pt"), workers=1)
    assert first["renders_from"] == "collected" and second["renders_from"].startswith("cache")
    a, b = torch.load(tmp_path / "a.pt"), torch.load(tmp_path / "b.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)


# reshaping: targets, planning, errors ------------------------------------------------------
def _camera():
    from sim.camera import CameraSpec, intrinsics, look_at
    from skills.reshape import TableCamera

    spec = CameraSpec("top", 480, 360, 55.0)
    return TableCamera(intrinsics(spec), look_at([0.45, 0.0, 0.55], [0.45, 0.0, 0.0], [1.0, 0.0, 0.0]), (360, 480))


def _parked_arm():
    """What poses_for asks of the motion layer: the executor's IK, from the parked arm."""
    from skills.reshape import PARK_RAD
    from wiring_bt.motion.kinematics import Kinematics

    kinematics = Kinematics()

    class Arm:
        joint_limits_rad = (kinematics.lower_rad, kinematics.upper_rad)
        commanded_q = np.array(PARK_RAD)

        def joints_for(self, target: np.ndarray, frame: str = "tcp", q_seed: np.ndarray | None = None) -> np.ndarray:
            return kinematics.ik(target, np.array(PARK_RAD) if q_seed is None else q_seed, frame)

    return Arm()


def test_pixels_and_table_points_map_both_ways() -> None:
    camera = _camera()
    xy = np.array([[0.45, 0.0], [0.3, -0.2], [0.6, 0.25]])
    assert np.allclose(camera.to_table(camera.to_pixels(xy)), xy, atol=1e-9)
    assert camera.width_px(0.005) == pytest.approx(3.1, abs=0.3)  # the rope is ~3 px wide


def test_every_target_shape_is_the_rope_s_length_and_lies_in_the_view() -> None:
    from skills.reshape import target_from_points
    from skills.reshape_shapes import ROPE_LENGTH_M, TARGET_SHAPES, shape_points

    camera = _camera()
    assert len(TARGET_SHAPES) == 30
    for name, heading in TARGET_SHAPES:
        points = shape_points(name, heading_deg=heading)
        assert np.linalg.norm(np.diff(points, axis=0), axis=1).sum() == pytest.approx(ROPE_LENGTH_M, rel=0.01)
        target = target_from_points(name, points, camera)
        assert 6 <= target.grid.sum() <= 40, (name, heading)
        pixels = target.path.points_px
        assert (pixels >= 0).all() and (pixels[:, 0] < 480).all() and (pixels[:, 1] < 360).all()


def test_a_named_target_lies_on_the_grid_where_a_rope_a_few_pixels_off_it_still_meets_it() -> None:
    from skills.reshape import named_target, placement_tolerance, resolve_target, target_from_points
    from skills.reshape_shapes import shape_points

    camera = _camera()
    centre_px = np.array([240.0, 180.0])  # a corner of four cells: rows 4-5, columns 7-8
    # Centred on the view, straight@90 runs along the edge between rows 4 and 5: its 3 px
    # line marks both rows (1.5 px of each 36 px cell is 4 %, g_Th), and a rope a few
    # pixels to either side meets one row of them.
    centred = target_from_points(
        "straight", shape_points("straight", tuple(camera.to_table(centre_px[None])[0]), 90.0), camera
    )
    assert centred.grid.sum(axis=1).tolist().count(0) == 8  # two rows marked
    placed = named_target("straight", 90.0, camera)
    assert placed.grid.sum(axis=1).tolist().count(0) == 9  # one row
    assert placement_tolerance(centred, camera) < 0.75 < 0.9 < placement_tolerance(placed, camera)
    # Near the view's centre still (within half a cell), and the skill's target is the same.
    offset = placed.path.points_px.mean(axis=0) - centred.path.points_px.mean(axis=0)
    assert (np.abs(offset) <= [15.0, 18.0]).all()
    assert np.array_equal(resolve_target("straight@90", camera, segment=None).grid, placed.grid)


def test_a_key_points_file_or_a_bad_target_is_checked_before_anything_moves(tmp_path) -> None:
    from skills.reshape import check_target, resolve_target
    from wiring_bt.errors import UserError

    good = tmp_path / "line.yaml"
    good.write_text("points: [[0.35, -0.2], [0.45, 0.0], [0.55, 0.2]]\n")
    check_target(str(good))
    target = resolve_target(str(good), _camera(), segment=None)
    assert target.grid.sum() >= 6
    bad = tmp_path / "bad.yaml"
    bad.write_text("points: [1, 2]\n")
    for wrong, message in [
        ("spiral", "unknown target shape 'spiral'"),
        ("u@east", "expected NAME or NAME@HEADING_DEG"),
        (str(bad), "expected points"),
        (str(tmp_path / "none.yaml"), "no such file"),
        (str(tmp_path / "none.png"), "cannot be read"),
    ]:
        with pytest.raises(UserError, match=message):
            check_target(wrong)


def test_the_action_grasps_on_the_path_and_drops_on_its_projection() -> None:
    from skills.reshape import observe, plan_action, poses_for, target_from_points

    camera = _camera()
    current = observe(_drawn([(60, 300), (420, 300)]))  # a straight rope across the bottom
    target = target_from_points("line", camera.to_table(np.array([[60.0, 100.0], [420.0, 100.0]])), camera)
    cell = cell_of(current.path.points_px[8], (360, 480))
    action = plan_action(cell, current, target)
    assert cell_of(action.grasp_px, (360, 480)) == cell
    assert action.release == release_index(action.k, 32, 32)
    assert abs(action.release_px[0] - action.grasp_px[0]) < 20  # same place along the rope ...
    assert action.release_px[1] == pytest.approx(100, abs=3)  # ... on the target's line
    grasp, release = poses_for(action, camera, _parked_arm())
    assert np.allclose(grasp[:3, 2], [0, 0, -1]) and np.allclose(release[:3, 2], [0, 0, -1])
    along = camera.to_table(np.array([[420.0, 300.0]]))[0] - camera.to_table(np.array([[60.0, 300.0]]))[0]
    assert abs(grasp[:2, 0] @ along / np.linalg.norm(along)) > 0.99  # the fingers close across the rope


def test_the_fingers_face_the_way_that_keeps_the_arm_off_its_joint_limits() -> None:
    from skills.reshape import Action, limit_margin, poses_for

    camera, arm = _camera(), _parked_arm()

    def along(xy: list[float], deg: float) -> tuple[np.ndarray, np.ndarray]:  # a point and a direction, in pixels
        ends = camera.to_pixels(
            np.array([xy, np.add(xy, 0.01 * np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg))]))])
        )
        return ends[0], (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])

    # One of 200 random actions over the workspace: grasped along 43°, dropped along 178°.
    # Faced so that the two yaws lie nearest +x (the rule before), joint 7 ends at its limit.
    (g, g_dir), (r, r_dir) = along([0.441, 0.273], 43.0), along([0.46, -0.045], 178.0)
    grasp, release = poses_for(Action((0, 0), 0, 0, g, g_dir, r, r_dir), camera, arm)
    turned = [pose.copy() for pose in (grasp, release)]
    for pose in turned:  # the other way the fingers can face: turned 180° about z
        pose[:3, :2] *= -1
    assert turned[0][0, 0] + turned[1][0, 0] > 0  # the pair the rule before took
    assert limit_margin(grasp, release, arm) > 0.5
    assert limit_margin(*turned, arm) < 0.05
    assert abs(grasp[:2, 0] @ [np.cos(np.radians(43.0)), np.sin(np.radians(43.0))]) > 0.999  # across the rope


def test_the_carry_grid_says_how_far_each_rope_cell_s_grasp_would_be_carried() -> None:
    from skills.reshape import CARRY_CLIP_CELLS, carry_grid, observe, plan_action

    current = observe(_drawn([(60, 300), (420, 300)]))  # along the bottom ...
    target = _line_target([(60, 240), (420, 240)])  # ... and its target 60 px (2 cells) above
    carry = carry_grid(current, target)
    cells = np.argwhere(current.grid > 0)
    assert (carry[current.grid == 0] == 0).all() and len(cells) > 5
    width_px = 480 / 16
    for i, j in cells:  # each rope cell: the distance its own grasp would travel
        action = plan_action((int(i), int(j)), current, target)
        expected = np.linalg.norm(action.grasp_px - target.path.matched_to(current.path).points_px[action.release])
        assert carry[i, j] == pytest.approx(min(expected / width_px, CARRY_CLIP_CELLS), rel=1e-5)
    assert np.median(carry[current.grid > 0]) == pytest.approx(60 / width_px, abs=0.3)
    far = _line_target([(60, -400), (420, -400)])  # 700 px off (above the view): beyond the clip
    assert carry_grid(current, far).max() == CARRY_CLIP_CELLS


def test_the_action_features_mark_the_rope_s_ends_and_the_grasps_whose_drop_fills_a_missing_cell() -> None:
    from skills.reshape import END_POINTS, action_features, carry_grid, grasp_key_point, observe, plan_action

    current = observe(_drawn([(60, 300), (420, 300)]))  # along the bottom ...
    target = _line_target([(60, 300), (240, 300), (420, 200)])  # ... its target on it, then rising
    s = state(current.grid, target.grid)
    carry, ends, fills = action_features(current, target, s)
    assert (carry == carry_grid(current, target)).all()
    points = current.path.points_px
    end_cells = set()
    for i, j in np.argwhere(current.grid > 0):  # the cells whose grasp takes an end's key point
        k = grasp_key_point((int(i), int(j)), points, (360, 480))
        if k < END_POINTS or k >= len(points) - END_POINTS:
            end_cells.add((int(i), int(j)))
    assert {tuple(int(v) for v in c) for c in np.argwhere(ends == 1)} == end_cells
    columns = [j for _, j in end_cells]
    assert all(j <= 2 or j >= 13 for j in columns) and min(columns) <= 2 and max(columns) >= 13  # x 60, 420 px
    rope = [(int(i), int(j)) for i, j in np.argwhere(current.grid > 0)]
    for cell in rope:  # 1 where the grasp's drop lies in a cell of the target only
        assert fills[cell] == float(s[cell_of(plan_action(cell, current, target).release_px, (360, 480))] == 1)
    assert fills[current.grid == 0].sum() == 0
    assert not fills[8, 3] and fills[8, 13]  # dropped on the shared row on the left; above it on the right


def test_the_expert_s_choice_is_a_function_of_what_the_dqn_reads() -> None:
    # The expert judges each cell by what its grasp would do, so its choice follows from s and
    # the action features alone (the DQN's input): ranked by the expert's rule written on
    # them, the same cell, on ropes drawn at random against a bent target.
    from skills.reshape import END_FIRST_PX, END_OVER_BODY, action_features, expert_cell, observe

    def by_features(s: np.ndarray, features: np.ndarray) -> tuple[int, int]:
        carry, ends, fills = features
        valid, end, astray = s >= 2, ends > 0, (s == 2) | (fills > 0)
        far = end & valid & (carry > END_FIRST_PX / 30.0)  # 30 px a cell
        if far.any():
            best = np.where(far, carry, -1.0)
        else:
            pool = next(p for p in (astray & ~end & valid, astray & valid, valid) if p.any())
            best = np.where(pool, carry, -1.0)
            ends_astray = np.where(astray & end & valid, carry, -1.0)
            if ends_astray.max() > END_OVER_BODY * best.max():
                best = ends_astray
        i, j = np.unravel_index(int(np.argmax(best)), best.shape)
        return int(i), int(j)

    target = _line_target([(60, 150), (200, 150), (330, 90), (420, 150)])
    rng = np.random.default_rng(4)
    compared = 0
    for _ in range(20):
        xs = np.sort(rng.uniform(40, 440, 5))
        ys = rng.uniform(60, 300, 5)
        view = observe(_drawn([(int(x), int(y)) for x, y in zip(xs, ys, strict=True)], width=4))
        s = state(view.grid, target.grid)
        if view.loops or not (s >= 2).any():
            continue
        assert expert_cell(s, view, target, (360, 480)) == by_features(s, action_features(view, target, s))
        compared += 1
    assert compared >= 15


def test_a_crossed_rope_shows_a_loop_and_the_untangling_pulls_an_end_out_of_it() -> None:
    from skills.reshape import observe, untangle_action

    loop = [(100, 300), (250, 280), (330, 200), (300, 120), (220, 110), (180, 180), (240, 260), (400, 320)]
    view = observe(_drawn(loop, width=4))
    assert view.loops == 1
    assert observe(_drawn([(100, 300), (400, 300)])).loops == 0
    action = untangle_action(view, _camera(), end=0)
    hole = view.holes[0]
    # Pulled out, away from the loop (as far as the reachable workspace lets it go).
    assert np.linalg.norm(action.release_px - hole) > np.linalg.norm(action.grasp_px - hole) + 30


def _line_target(points_px: list[tuple[float, float]]):
    from skills.reshape import target_from_points

    camera = _camera()
    return target_from_points("drawn", camera.to_table(np.array(points_px, float)), camera)


def test_the_expert_puts_a_far_end_first_then_chases_the_grid_s_mismatches() -> None:
    from skills.reshape import END_FIRST_PX, expert_cell, observe

    target = _line_target([(60, 100), (420, 100)])
    # On the target but for a bump in the middle: the bump is what costs q.
    bump = observe(_drawn([(60, 100), (180, 100), (240, 170), (300, 100), (420, 100)]))
    s = state(bump.grid, target.grid)
    cell = expert_cell(s, bump, target, (360, 480))
    assert s[cell] == 2 and np.linalg.norm(cell_centre(cell, (360, 480)) - [240, 170]) < 40
    # An end far from its place goes first (§5.6: stretch the rope by its ends).
    bent = observe(_drawn([(60, 100), (330, 100), (400, 190)]))
    far = min(bent.path.points_px[[1, -2]], key=lambda point: float(np.linalg.norm(point - [400, 190])))
    assert np.linalg.norm(far - [420, 100]) > END_FIRST_PX
    s = state(bent.grid, target.grid)
    cell = expert_cell(s, bent, target, (360, 480))
    assert s[cell] >= 2 and np.linalg.norm(cell_centre(cell, (360, 480)) - far) < 40


def test_a_cell_whose_step_changed_nothing_waits_until_the_state_changes() -> None:
    from skills.reshape import refused_after

    before = np.zeros((10, 16), np.uint8)
    before[2, 3:9] = 2
    refused = refused_after(set(), (2, 4), before, before.copy())
    assert refused == {(2, 4)}
    assert refused_after(refused, (2, 5), before, before.copy()) == {(2, 4), (2, 5)}
    after = before.copy()
    after[3, 8] = 3
    assert refused_after(refused, (2, 5), before, after) == set()
    # A void step (it failed and let go of the rope where the arm stopped) changes the state
    # without its grasp having done anything: its cell joins the refused, which stay.
    assert refused_after(refused, (2, 5), before, after, void=True) == {(2, 4), (2, 5)}


def test_the_drop_aims_inside_the_target_s_cells_and_a_short_carry_lifts_less() -> None:
    from skills.reshape import LIFT_M, LOW_LIFT_M, NUDGE_PX, into_target_cells, lift_for

    grid = np.zeros((10, 16), np.uint8)
    grid[2, 3:9] = 1  # the target's cells: row 2 spans v = 72..108 px
    along = np.array([1.0, 0.0])
    edge = into_target_cells(np.array([150.0, 71.0]), along, grid, (360, 480))
    assert edge[0] == 150.0 and 73.0 <= edge[1] <= 71.0 + NUDGE_PX  # off the edge, into row 2
    assert (into_target_cells(np.array([150.0, 90.0]), along, grid, (360, 480)) == [150.0, 90.0]).all()
    low = into_target_cells(np.array([150.0, 107.0]), along, grid, (360, 480))
    assert 107.0 - NUDGE_PX <= low[1] < 105.0
    assert lift_for(0.005) == LOW_LIFT_M and lift_for(0.03) == 0.03 and lift_for(0.2) == LIFT_M
    assert lift_for(0.005, least_m=0.02) == 0.02 and lift_for(0.2, least_m=0.02) == LIFT_M


def test_a_drop_beside_a_missing_cell_of_the_target_aims_into_it() -> None:
    from skills.reshape import FILL_DEPTH_PX, NUDGE_PX, into_target_cells

    grid = np.zeros((10, 16), np.uint8)
    grid[2, 3:9] = grid[3, 8] = 1  # row 2 (v 72..108 px), and below its right end (3, 8): v 108..144
    missing = np.zeros_like(grid, dtype=bool)
    missing[3, 8] = True  # the rope covers all but (3, 8)
    along = np.array([1.0, 0.0])
    point = np.array([255.0, 106.0])  # u 240..270 is column 8: 2 px above (3, 8), deep in (2, 8)
    assert (into_target_cells(point, along, grid, (360, 480)) == point).all()  # deep enough in the target's cells
    filled = into_target_cells(point, along, grid, (360, 480), missing=missing)
    assert filled[0] == 255.0 and 108.0 + FILL_DEPTH_PX <= filled[1] <= 106.0 + NUDGE_PX  # into (3, 8)
    far = np.array([200.0, 90.0])  # column 6: no missing cell within reach, the rule as before
    assert (into_target_cells(far, along, grid, (360, 480), missing=missing) == far).all()


def test_a_grasp_never_takes_the_rope_s_last_key_point_and_takes_one_that_fills_a_missing_cell() -> None:
    from skills.reshape import filling_key_points, grasp_key_point, observe, plan_action

    current = observe(_drawn([(60, 300), (420, 300)]))
    points = current.path.points_px
    n = len(points)
    assert grasp_key_point(cell_of(points[0], (360, 480)), points, (360, 480)) >= 1
    assert grasp_key_point(cell_of(points[-1], (360, 480)), points, (360, 480)) <= n - 2
    assert {grasp_key_point(cell_of(p, (360, 480)), points, (360, 480)) for p in points} <= set(range(1, n - 1))
    cell = cell_of(points[10], (360, 480))
    inside = [k for k, p in enumerate(points) if cell_of(p, (360, 480)) == cell]
    nearest = grasp_key_point(cell, points, (360, 480))
    other = next(k for k in inside if k != nearest)
    assert grasp_key_point(cell, points, (360, 480), filling={other}) == other  # the one that fills, in the cell
    assert grasp_key_point(cell, points, (360, 480), filling={0, n - 1}) == nearest  # none of them in it
    # A target on the rope but bulging 16 px above its middle: the rope misses the bulge's
    # cells, and the key points that fill them are those the bulge's drops take.
    target = _line_target([(60, 300), (200, 300), (240, 284), (280, 300), (420, 300)])
    s = state(current.grid, target.grid)
    filling = filling_key_points(current, target)
    assert (s == 1).sum() == 2 and filling == {15, 16}  # (7, 7), (7, 8); the key points at u 234, 246 px
    assert all(200 <= points[k][0] <= 280 for k in filling)  # under the bulge
    for k in filling:  # a grasp in their cell takes one of them and drops it into a missing cell
        action = plan_action(cell_of(points[k], (360, 480)), current, target)
        assert action.k in filling and s[cell_of(action.release_px, (360, 480))] == 1


def test_the_masks_after_a_drop_tell_a_move_from_a_void_grasp_and_a_slip() -> None:
    from skills.reshape import Action, drop_failure

    before = _drawn([(60, 300), (420, 300)])
    action = Action((8, 8), 16, 16, np.array([240.0, 300.0]), np.array([1.0, 0.0]), np.array([240.0, 200.0]), np.array([1.0, 0.0]))  # fmt: skip
    assert drop_failure(before, _drawn([(60, 300), (240, 200), (420, 300)]), action) is None  # carried there
    unmoved = drop_failure(before, before.copy(), action)
    assert unmoved is not None and unmoved.startswith("nothing grasped: the mask did not change where it should")
    slipped = drop_failure(before, _drawn([(60, 300), (240, 255), (420, 300)]), action)
    assert slipped is not None and "slipped from the fingers" in slipped
    short = Action((8, 8), 16, 16, np.array([240.0, 300.0]), np.array([1.0, 0.0]), np.array([240.0, 290.0]), np.array([1.0, 0.0]))  # fmt: skip
    assert drop_failure(before, before.copy(), short) is None  # too short a move to tell


def test_parking_from_low_over_the_table_goes_out_and_up_first_when_the_joint_path_would_dip() -> None:
    from skills.base import SkillFailure
    from skills.reshape import PARK_VIA_M, Hands, park
    from wiring_bt.motion.collision import Collision, PathCollides

    class Done:
        done, failure, recovering, cancelled = True, None, False, False

    class Motion:  # refuses the joint path to the park ``refusals`` times
        def __init__(self, refusals: int) -> None:
            self.refusals, self.lines = refusals, []

        def move_joints(self, q: np.ndarray) -> Done:
            if self.refusals:
                self.refusals -= 1
                raise PathCollides(Collision("panda_leftfinger", "table", np.array([0.2, 0.0, -0.004]), 0.18))
            return Done()

        def frame_pose(self) -> np.ndarray:
            pose = np.eye(4)
            pose[:3, 3] = [0.3, 0.1, 0.06]
            return pose

        def move_to_pose(self, target: np.ndarray, speed: float) -> Done:
            self.lines.append(target)
            return Done()

    motion = Motion(refusals=1)
    list(park(Hands(None, motion, lambda: 0.0), PARK, "reshape_rope"))
    assert len(motion.lines) == 1  # out over the table and up, then parked
    assert motion.lines[0][:3, 3] == pytest.approx([PARK_VIA_M[0], 0.1, PARK_VIA_M[1]])
    with pytest.raises(SkillFailure, match="cannot park the arm out of the camera's view: the planned path collides"):
        list(park(Hands(None, Motion(refusals=2), lambda: 0.0), PARK, "reshape_rope"))


def test_a_straight_line_too_fast_for_a_joint_goes_slower_before_it_becomes_a_joint_move() -> None:
    from skills.reshape import _straight
    from wiring_bt.motion.collision import Collision, PathCollides
    from wiring_bt.motion.kinematics import Unreachable

    class Motion:  # a line needs a joint past its limit above ``fastest`` m/s
        def __init__(self, fastest: float, collides: bool = False) -> None:
            self.fastest, self.collides, self.asked = fastest, collides, []

        def move_linear(self, target: np.ndarray, speed_m_s: float) -> str:
            self.asked.append(speed_m_s)
            if self.collides:
                raise PathCollides(Collision("panda_leftfinger", "table", np.zeros(3), 0.4))
            if speed_m_s > self.fastest:
                raise Unreachable("the straight line needs joint 1 at 0.67 rad/s (limit 0.65 rad/s)")
            return "line"

        def move_to_pose(self, target: np.ndarray, speed: float) -> str:
            return "joint move"

    target = np.eye(4)
    slow = Motion(fastest=0.06)
    assert _straight(slow, target, 0.1) == "line" and slow.asked == [0.1, 0.05]
    never = Motion(fastest=0.0)
    assert _straight(never, target, 0.1) == "joint move" and never.asked == [0.1, 0.05, 0.025]
    with pytest.raises(PathCollides):
        _straight(Motion(fastest=1.0, collides=True), target, 0.1)


@pytest.mark.slow  # ~25 s: one world, one pick-and-drop
def test_a_stretch_hanging_below_the_fingers_folds_onto_the_table_as_the_drop_descends() -> None:
    """The simulator corner of skills.reshape.DROP_SPEED_M_S: the rope held by its end (key
    point 2 of 32; world 7000022, hook@60, cell (3, 11)); at 5 cm/s the stretch below the
    fingers went end-on through the table and the rope flew off. At the drop speed it stays
    on the table and at rest."""
    from sim.training.reshape_env import ReshapeEnv

    env = ReshapeEnv(7000022, ("hook", 60.0))
    try:
        observation = env.observe()
        after, _, void = env.step(observation, (3, 11))
        last = len(observation.view.path.points_px) - 1
        assert env.last_action is not None and min(env.last_action.k, last - env.last_action.k) <= 2  # by an end
        assert after is not None and not void, env.last_failure
        rope = env.driver.backend.scene.rope
        points = rope.centreline()
        assert points[:, 2].min() > 0.0 and points[:, 2].max() < 0.01  # on the table, none under it
        assert rope.max_speed_m_s() < 0.05
        assert np.logical_xor(after.view.mask, observation.view.mask).sum() > 200  # it was carried
    finally:
        env.close()


@pytest.mark.slow  # ~40 s: one world, one pick-and-drop
def test_a_carry_that_turns_the_wrist_far_keeps_the_arm_off_its_joint_limits() -> None:
    """World 7000013, s@60, the DQN's and the expert's first cell (7, 6): the rope's end
    carried 6.3 cells with the wrist turned 144°. Faced as the rule before faced it, the joint
    move over the drop was refused three steps in a row (its path sagged a finger to 5 mm
    over the table) and, by a line, joint 7 ran into its limit."""
    from sim.training.reshape_env import ReshapeEnv

    env = ReshapeEnv(7000013, ("s", 60.0))
    try:
        observation = env.observe()
        after, _, void = env.step(observation, (7, 6))
        assert env.last_failure is None and not void and after is not None
        assert np.logical_xor(after.view.mask, observation.view.mask).sum() > 200  # it was carried
    finally:
        env.close()


@pytest.mark.slow  # ~30 s: one world, one pick-and-drop
def test_a_lift_too_fast_for_a_joint_goes_straight_up_slower_and_leaves_the_table_untouched() -> None:
    """World 7000018, l@90, the expert's first cell (7, 9): the 5 cm lift at 0.1 m/s needs
    joint 1 past its limit; as a joint move from the grasp height it pressed a finger 15 N
    into the table (a collision, the rope stuck to the hand). Slower, it goes straight up."""
    from sim.training.reshape_env import ReshapeEnv

    env = ReshapeEnv(7000018, ("l", 90.0))
    try:
        observation = env.observe()
        after, _, void = env.step(observation, (7, 9))
        assert env.last_failure is None and not void and after is not None
        assert env.driver.backend.scene.rope.centreline()[:, 2].max() < 0.01  # on the table, not on the hand
        assert after.q > observation.q
    finally:
        env.close()


@pytest.mark.slow  # ~30 s: one world, one pick-and-drop
def test_a_contact_stop_with_the_rope_in_the_fingers_lets_go_before_the_arm_moves_on() -> None:
    """Stopped with the rope held, the arm used to park with it and haul it off the table
    (benchmark worlds 7000011 and 7000013: the rope lost 27 m above the table and 3.5 m
    under it). A hand reaching into the arm's path while the fingers hold the rope
    (``--inject collision``) stops the pick-and-drop: the fingers open where the arm
    stopped, and the rope lies on the table, in view and at rest, when the arm has parked."""
    from sim.training.reshape_env import ReshapeEnv
    from skills.reshape import expert_cell

    env = ReshapeEnv(3, ("arc120", 0.0), faults=("collision",))
    try:
        observation = env.observe()
        cell = expert_cell(observation.s, observation.view, env.target, observation.view.mask.shape)
        after, _, void = env.step(observation, cell)
        assert void and env.last_failure is not None
        assert env.last_failure.startswith("collision during pick_and_drop"), env.last_failure
        assert env.last_failure.endswith("let go of the rope where the arm stopped")
        backend = env.driver.backend
        acts = [fields["what"] for _, fields in backend.effects.take_events()]
        assert any(what.startswith("the arm hit the obstacle") for what in acts), acts  # the fault acted
        assert backend.grasped_wire is None
        points = backend.scene.rope.centreline()
        assert points[:, 2].min() > 0.0 and points[:, 2].max() < 0.01  # on the table, none above or under it
        assert backend.scene.rope.max_speed_m_s() < 0.05
        assert after is not None and after.view.mask.sum() > 100  # in view
    finally:
        env.close()


@pytest.mark.slow  # ~20 s: one world, one descent
def test_a_finger_landing_on_the_rope_leaves_it_on_the_table_where_it_lay() -> None:
    """Simulator corner (sim.scene.rope_spec): a finger that comes down on the rope presses
    it into the table instead of being stopped by it. Bullet's solver does not resolve a
    0.5 g segment squeezed between a finger the arm drives and the static table: it sank
    its whole 5 mm at 4 N at the wrist, under the contact monitor's 10 N, where a real rope
    would stop the finger or roll aside. What holds: the step fails (nothing grasped, or a
    contact), and the rope is back on the table, at rest, within 2.5 cm of where it lay."""
    from sim.training.reshape_env import ReshapeEnv
    from skills.reshape import GRASP_Z_M, pick_and_drop, tcp_over
    from skills.reshape_shapes import TARGET_SHAPES
    from wiring_bt.leaf import SkillFailure

    env = ReshapeEnv(7000001, TARGET_SHAPES[1])
    try:
        env.observe()
        rope = env.driver.backend.scene.rope
        before = rope.centreline()
        along = before[17, :2] - before[15, :2]
        along /= np.linalg.norm(along)
        across = np.array([-along[1], along[0]])
        finger_on_rope = before[16, :2] + 0.015 * across  # the fingers 30 mm apart: one lands on it
        grasp = tcp_over(finger_on_rope, along, GRASP_Z_M)
        release = tcp_over(finger_on_rope + np.array([0.0, 0.08]), along, GRASP_Z_M)
        with pytest.raises(SkillFailure, match=r"nothing grasped|collision"):
            env._run(pick_and_drop(env.hands, grasp, release))
        env.driver.motion.stop()
        env.driver.wait(1.0)
        after = rope.centreline()
        assert after[:, 2].min() > 0.0 and after[:, 2].max() < 0.01  # on the table
        # Near where it lay: 14 mm at an end when the fingers closed at 1/300 s, 18.1 mm (at
        # an end) since they close at 1/1000 s, as the closing finger drags the rope it pressed.
        assert np.linalg.norm(after - before, axis=1).max() < 0.025
        assert rope.max_speed_m_s() < 0.05
    finally:
        env.close()


@pytest.mark.slow  # ~20 s: one world, one pick-and-drop
def test_fingers_closing_on_the_rope_s_end_hold_it_and_neither_sink_nor_fling_it() -> None:
    """At the scene's 1/300 s step, fingers closing on the rope's 5 mm end link pushed into
    it at first touch, squeezed it out and wedged it between a finger and the table: here
    (world 7000001, the fingers 4 mm in from the end, 3 mm off its axis) its centre sank
    7.4 mm under the table's top, the fingers closed on nothing and the rope moved 82 mm; in
    benchmark world 7000007 the same wedge flung it at 10 m/s as the fingers opened. The
    backend steps at 1/1000 s while a rope scene's fingers close (sim/backend.py): the close
    holds the end, the rope is carried and dropped, and it never goes under the table."""
    from sim.training.reshape_env import ReshapeEnv
    from skills.reshape import GRASP_Z_M, pick_and_drop, tcp_over
    from skills.reshape_shapes import TARGET_SHAPES

    env = ReshapeEnv(7000001, TARGET_SHAPES[1])
    try:
        env.observe()
        backend = env.driver.backend
        rope = backend.scene.rope
        before = rope.centreline()
        along = before[1, :2] - before[0, :2]
        along /= np.linalg.norm(along)
        across = np.array([-along[1], along[0]])
        point = before[0, :2] + 0.004 * along - 0.003 * across
        grasp = tcp_over(point, along, GRASP_Z_M)
        release = tcp_over(point + 0.03 * across, along, GRASP_Z_M)
        lowest, fastest, steps = np.inf, 0.0, set()
        for _ in pick_and_drop(env.hands, grasp, release):  # a void grasp would raise
            env.driver.tick()
            lowest = min(lowest, float(rope.centreline()[:, 2].min()))
            fastest = max(fastest, rope.max_speed_m_s())
            steps.add(backend.time_step_s)
        env.driver.wait(1.0)
        assert steps == {backend.contact_time_step_s, backend.free_time_step_s}  # fine only while the fingers closed
        assert lowest > 0.001  # its centre 2.5 mm up at rest: never pressed more than 1.5 mm into the table
        assert fastest < 0.5  # measured 0.21 m/s
        after = rope.centreline()
        assert after[:, 2].max() < 0.01 and rope.max_speed_m_s() < 0.05  # dropped, at rest
        assert np.linalg.norm(after[0, :2] - (before[0, :2] + 0.03 * across)) < 0.015  # its end carried 30 mm
    finally:
        env.close()


def test_an_episode_can_be_judged_by_the_rope_s_true_pixels_in_the_same_frame() -> None:
    # benchmarks/reshape.py's *_true figures: the same render's segmentation buffer gives
    # the grid of the rope's true pixels beside the segmenter's; never the policy's input.
    from sim.training.reshape_env import ReshapeEnv

    env = ReshapeEnv(3, ("arc120", 0.0), truth=True)
    try:
        observation = env.observe()
        assert observation.truth_grid is not None and observation.truth_grid.sum() >= 5
        agree = (observation.truth_grid == observation.view.grid).mean()
        assert agree > 0.95  # the segmenter sees the rope where it is (world 3)
        assert env.true_overlap(observation) == pytest.approx(observation.q, abs=0.1)
        assert env.rescore(observation).truth_grid is observation.truth_grid
        observation.truth_grid = None
        assert env.true_overlap(observation) is None
    finally:
        env.close()
