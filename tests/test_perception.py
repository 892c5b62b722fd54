"""Perception: camera geometry (thesis eqs. 2.1–2.3, 2.5, 2.6) and the terminal's image frame (Fig. 2.10, eq. 2.4).

The terminal-frame tests draw wires with a known end point and axis: a thick polyline (the
insulation) with a wider rectangle at its end (the ferrule), rendered at 8× and area-averaged
down, so every edge is anti-aliased exactly where the geometry puts it (OpenCV's own
anti-aliased fill spreads a shape by ≈ 0.7 px).
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim import camera as sim_camera
from skills.perception import (
    MAX_RAY_CONDITION,
    NoTerminal,
    back_project_at_depth,
    back_project_at_depth_world,
    closest_point_to_rays,
    estimate_terminal_frame,
    pixel_ray,
    project,
    terminal_pose,
    triangulate_pixels,
    wire_mask,
)

REPO = Path(__file__).resolve().parents[1]

K = np.array([[520.0, 0.0, 319.5], [0.0, 515.0, 239.5], [0.0, 0.0, 1.0]])


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def random_pose(rng: np.random.Generator) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = random_rotation(rng)
    pose[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    return pose


def camera_looking_at(rng: np.random.Generator, target: np.ndarray, distance_m: float = 0.4) -> np.ndarray:
    # A hand-camera view of the target from a random direction of the upper hemisphere.
    direction = rng.normal(size=3)
    direction[2] = abs(direction[2]) + 0.3
    eye = target + distance_m * direction / np.linalg.norm(direction)
    return sim_camera.look_at(eye, target, up=rng.normal(size=3))


def points_in_front(rng: np.random.Generator, pose: np.ndarray, count: int) -> np.ndarray:
    camera_points = np.column_stack([rng.uniform(-0.3, 0.3, (count, 2)), rng.uniform(0.1, 2.0, count)])
    return camera_points @ pose[:3, :3].T + pose[:3, 3]


# --- geometry: eq. 2.1, 2.2 --------------------------------------------------------------


def test_project_is_the_pinhole_model() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = random_pose(rng)
        points = points_in_front(rng, pose, 50)
        uv, depth = project(K, pose, points)
        camera_points = (np.linalg.inv(pose) @ np.column_stack([points, np.ones(50)]).T).T[:, :3]
        x, y, z = camera_points.T
        expected = np.column_stack([K[0, 0] * x / z + K[0, 2], K[1, 1] * y / z + K[1, 2]])
        np.testing.assert_allclose(uv, expected, rtol=0, atol=1e-9)
        np.testing.assert_allclose(depth, z, rtol=0, atol=1e-12)


def test_points_behind_the_camera_have_no_pixel() -> None:
    uv, depth = project(K, np.eye(4), np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.1, 0.0, 1.0]]))
    assert np.isnan(uv[:2]).all() and not np.isnan(uv[2]).any()
    np.testing.assert_array_equal(depth, [-1.0, 0.0, 1.0])


def test_pixel_ray_inverts_project() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        pose = random_pose(rng)
        points = points_in_front(rng, pose, 30)
        uv, _ = project(K, pose, points)
        origins, directions = pixel_ray(K, pose, uv)
        np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(origins, np.repeat(pose[None, :3, 3], 30, axis=0), atol=1e-12)
        along = np.einsum("ij,ij->i", points - origins, directions)
        assert (along > 0).all(), "rays point in front of the camera"
        off_ray = points - origins - along[:, None] * directions
        assert np.abs(off_ray).max() < 1e-9
        uv_again, _ = project(K, pose, origins + 0.7 * directions)
        assert np.abs(uv_again - uv).max() < 1e-9


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"^points_world must have shape \(N, 3\), got \(3,\)$"):
        project(K, np.eye(4), np.zeros(3))
    with pytest.raises(ValueError, match=r"^uv must have shape \(N, 2\), got \(4, 3\)$"):
        pixel_ray(K, np.eye(4), np.zeros((4, 3)))


# --- geometry: eq. 2.3 (τ) ----------------------------------------------------------------


@pytest.mark.parametrize("views", [2, 3, 5, 10, 20])
def test_closest_point_recovers_a_point_from_noiseless_rays(views: int) -> None:
    rng = np.random.default_rng(views)
    for _ in range(10):
        target = rng.uniform(-0.5, 0.5, 3)
        poses = np.array([camera_looking_at(rng, target) for _ in range(views)])
        uv = np.array([project(K, pose, target[None])[0][0] for pose in poses])
        rays = [pixel_ray(K, pose, pixel[None]) for pose, pixel in zip(poses, uv, strict=True)]
        point, residual = closest_point_to_rays(
            np.concatenate([o for o, _ in rays]), np.concatenate([d for _, d in rays])
        )
        assert np.linalg.norm(point - target) < 1e-9
        assert residual < 1e-9
        triangulated, _ = triangulate_pixels(K, poses, uv)
        np.testing.assert_allclose(triangulated, point, atol=1e-12)


def test_closest_point_error_shrinks_as_views_grow() -> None:
    # 1 px detection noise (the CNN box centre is coarse, thesis §2.5.2): the mean error over
    # 200 bundles should fall steadily with the number of views (≈ 1/√n).
    rng = np.random.default_rng(7)
    mean_error_m = {}
    for views in (2, 5, 20):
        errors = []
        for _ in range(200):
            target = rng.uniform(-0.5, 0.5, 3)
            poses = np.array([camera_looking_at(rng, target) for _ in range(views)])
            uv = np.array([project(K, pose, target[None])[0][0] for pose in poses])
            point, residual = triangulate_pixels(K, poses, uv + rng.normal(0.0, 1.0, uv.shape))
            errors.append(np.linalg.norm(point - target))
            assert residual > 0.0
        mean_error_m[views] = float(np.mean(errors))
    assert mean_error_m[2] > 1.5 * mean_error_m[5] > 1.5 * 1.5 * mean_error_m[20], mean_error_m
    # 1 px at 0.4 m with f ≈ 520 px is ≈ 0.8 mm across each ray.
    assert mean_error_m[20] < 0.5e-3, mean_error_m


def test_closest_point_rejects_parallel_rays_and_single_rays() -> None:
    origins = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    along_z = np.array([[0.0, 0.0, 1.0]] * 3)
    with pytest.raises(ValueError) as parallel:
        closest_point_to_rays(origins, along_z)
    assert str(parallel.value) == (
        "closest_point_to_rays: the 3 rays are (nearly) parallel (condition number inf > 1e+08); "
        "the views need a baseline"
    )
    # Rays 1e-5 rad apart: condition number ≈ 2e10.
    nearly = np.array([[0.0, 0.0, 1.0], [1e-5, 0.0, 1.0]])
    with pytest.raises(ValueError, match=r"^closest_point_to_rays: the 2 rays are \(nearly\) parallel"):
        closest_point_to_rays(origins[:2], nearly)
    assert MAX_RAY_CONDITION == 1e8
    with pytest.raises(ValueError) as single:
        closest_point_to_rays(origins[:1], along_z[:1])
    assert str(single.value) == "closest_point_to_rays: need at least 2 rays, got 1"
    with pytest.raises(ValueError) as zero:
        closest_point_to_rays(origins[:2], np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]))
    assert str(zero.value) == "closest_point_to_rays: zero direction for ray(s) [1]"
    with pytest.raises(ValueError) as mismatched:
        closest_point_to_rays(origins, along_z[:2])
    assert str(mismatched.value) == "closest_point_to_rays: origins (3, 3) and directions (2, 3) differ in length"


def test_two_skew_lines_meet_at_their_common_perpendicular() -> None:
    # x axis, and a line along y through (0, 0, 1): closest point (0, 0, 0.5), 0.5 m from both.
    point, residual = closest_point_to_rays([[5.0, 0.0, 0.0], [0.0, -3.0, 1.0]], [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(point, [0.0, 0.0, 0.5], atol=1e-12)
    assert residual == pytest.approx(0.5, abs=1e-12)


# --- geometry: eq. 2.6 and 2.5 ------------------------------------------------------------


def test_back_project_at_depth_inverts_project() -> None:
    rng = np.random.default_rng(3)
    pose = random_pose(rng)
    uv = rng.uniform(0.0, 640.0, (25, 2))
    camera_points = back_project_at_depth(K, uv, 0.15)
    np.testing.assert_allclose(camera_points[:, 2], 0.15, atol=1e-15)
    np.testing.assert_allclose(camera_points[:, 0], 0.15 * (uv[:, 0] - K[0, 2]) / K[0, 0], atol=1e-15)
    np.testing.assert_allclose(camera_points[:, 1], 0.15 * (uv[:, 1] - K[1, 2]) / K[1, 1], atol=1e-15)
    depths = rng.uniform(0.05, 1.0, 25)
    world = back_project_at_depth_world(K, pose, uv, depths)
    uv_again, depth_again = project(K, pose, world)
    assert np.abs(uv_again - uv).max() < 1e-9
    np.testing.assert_allclose(depth_again, depths, atol=1e-12)
    with pytest.raises(ValueError) as wrong:
        back_project_at_depth(K, uv, np.ones(3))
    assert str(wrong.value) == "depth_m must be a scalar or have shape (25,), got (3,)"


def test_terminal_pose_is_a_proper_rotation_with_x_to_the_tip_and_z_up() -> None:
    rng = np.random.default_rng(4)
    for _ in range(50):
        centre = rng.uniform(-0.5, 0.5, 3)
        tip = centre + rng.normal(size=3) * 0.02
        pose = terminal_pose(tip, centre)
        rotation = pose[:3, :3]
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(rotation[:, 0], (tip - centre) / np.linalg.norm(tip - centre), atol=1e-12)
        assert rotation[2, 2] > 0.0, "z points to the ceiling"
        np.testing.assert_allclose(pose[:3, 3], centre)
        np.testing.assert_array_equal(pose[3], [0.0, 0.0, 0.0, 1.0])
    # A terminal lying on the table: z is the world's up, y = z × x.
    flat = terminal_pose([0.3, 0.1, 0.02], [0.28, 0.1, 0.02])
    np.testing.assert_allclose(flat[:3, :3], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-12)
    with pytest.raises(ValueError) as vertical:
        terminal_pose([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    assert str(vertical.value) == (
        "terminal_pose: the terminal axis [0.0, 0.0, 1.0] is parallel to up [0.0, 0.0, 1.0]; "
        "z toward the ceiling is undefined"
    )
    with pytest.raises(ValueError) as same:
        terminal_pose([0.1, 0.2, 0.3], [0.1, 0.2, 0.3])
    assert str(same.value) == "terminal_pose: tip and centre coincide at [0.1, 0.2, 0.3]"


# --- terminal frame: synthetic images -----------------------------------------------------

IMAGE_PX = 128
CENTRE_PX = np.array([64.0, 64.0])
SIDE_PX = 96.0
TINNED = (190, 190, 184)  # sim/wire.py's tinned ferrule
SUPERSAMPLING = 8


@dataclass(frozen=True)
class Look:
    """How big a terminal appears in the detector's region, pixels."""

    side_px: float = SIDE_PX
    wire_width_px: float = 8.0  # insulation, 1/12 of the side
    ferrule_width_px: float = 12.0  # 1/8 of the side
    ferrule_length_px: float = 18.0
    tip_ahead_px: float = 18.0  # the tip lies past the box centre (the box frames the terminal)
    lateral_px: float = 5.0  # off the centre line, so the wire never enters through a corner

    def scaled(self, factor: float) -> Look:
        return Look(*(factor * value for value in astuple(self)))


DEFAULT_LOOK = Look()


def _hi_res(points: np.ndarray) -> np.ndarray:
    # Pixel (u, v) covers [u - ½, u + ½); its 8×8 sub-pixels have centres (u + ½) 8 - ½ + k.
    return np.round((np.asarray(points, float) + 0.5) * SUPERSAMPLING - 0.5).astype(np.int32)


def render_wire(
    background: np.ndarray, polyline, wire_rgb, ferrule_rgb=TINNED, look: Look = DEFAULT_LOOK
) -> np.ndarray:
    """Draw a wire whose last polyline point is the tip; the ferrule lies along the last segment."""
    height, width = background.shape[:2]
    canvas = cv2.resize(background, (width * SUPERSAMPLING, height * SUPERSAMPLING), interpolation=cv2.INTER_NEAREST)
    polyline = np.asarray(polyline, float)
    tip = polyline[-1]
    axis = (tip - polyline[-2]) / np.linalg.norm(tip - polyline[-2])
    normal = np.array([-axis[1], axis[0]]) * look.ferrule_width_px / 2
    ferrule_start = tip - axis * look.ferrule_length_px
    body = np.vstack([polyline[:-1], ferrule_start])
    thickness = round(look.wire_width_px * SUPERSAMPLING)
    cv2.polylines(canvas, [_hi_res(body)], False, wire_rgb, thickness, cv2.LINE_8)
    corners = [ferrule_start + normal, tip + normal, tip - normal, ferrule_start - normal]
    cv2.fillPoly(canvas, [_hi_res(corners)], ferrule_rgb, cv2.LINE_8)
    return cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA)


def uniform(rgb) -> np.ndarray:
    return np.full((IMAGE_PX, IMAGE_PX, 3), rgb, np.uint8)


def textured(rgb, seed: int) -> np.ndarray:
    """Shading across the image (±20 levels) and a fine grain (σ ≈ 6 levels)."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:IMAGE_PX, 0:IMAGE_PX] - IMAGE_PX / 2
    heading = rng.uniform(0.0, 2.0 * np.pi)
    shading = 20.0 * (cols * np.cos(heading) + rows * np.sin(heading)) / (IMAGE_PX / 2)
    grain = cv2.GaussianBlur(rng.normal(0.0, 1.0, (IMAGE_PX, IMAGE_PX, 3)).astype(np.float32), (0, 0), 1.5)
    grain *= 6.0 / grain.std()
    return np.clip(np.asarray(rgb, np.float32) + shading[..., None] + grain, 0, 255).astype(np.uint8)


def with_noise(image: np.ndarray, sigma: float, seed: int) -> np.ndarray:
    noise = np.random.default_rng(seed).normal(0.0, sigma, image.shape)
    return np.clip(image + noise, 0, 255).astype(np.uint8)


def straight_tip(angle_rad: float, look: Look = DEFAULT_LOOK) -> np.ndarray:
    axis = np.array([np.cos(angle_rad), np.sin(angle_rad)])
    return CENTRE_PX + look.tip_ahead_px * axis + look.lateral_px * np.array([-axis[1], axis[0]])


def entry_side_of(tip: np.ndarray, axis: np.ndarray, side_px: float = SIDE_PX) -> str:
    # Walk back from the tip along -axis to the box border: which side is hit first.
    exits = {}
    for index, (low, high) in enumerate([("left", "right"), ("top", "bottom")]):
        step = -axis[index]
        if abs(step) > 1e-12:
            border = CENTRE_PX[index] + (side_px / 2 if step > 0 else -side_px / 2)
            exits[high if step > 0 else low] = (border - tip[index]) / step
    return min(exits, key=exits.get)


def angle_error_deg(measured_rad: float, true_rad: float) -> float:
    return abs(float(np.degrees(np.angle(np.exp(1j * (measured_rad - true_rad))))))


SCENES = {
    # background, wire colour, sensor noise σ (levels): darker and brighter wires.
    "red on grey": (uniform((128, 128, 128)), (200, 30, 30), 0.0),
    "black on grey": (uniform((128, 128, 128)), (20, 20, 20), 0.0),
    "white on grey": (uniform((128, 128, 128)), (240, 240, 240), 0.0),
    # sim/scene.py's table and sim/switchgear.yaml's W1: the tinned ferrule is 4 grey levels
    # off the table (test_a_ferrule_with_the_table_s_grey_level_is_found).
    "red on sim table": (uniform((199, 184, 158)), (204, 26, 26), 0.0),
    "blue on sim table, noisy": (uniform((199, 184, 158)), (26, 64, 204), 6.0),
    "yellow on textured": (textured((150, 140, 130), seed=1), (240, 190, 30), 5.0),
    "black on textured": (textured((150, 140, 130), seed=2), (20, 20, 20), 5.0),
    "green on dark, noisy": (uniform((45, 40, 40)), (26, 153, 51), 6.0),
    "white on dark, noisy": (uniform((45, 40, 40)), (235, 235, 235), 6.0),
}


def sweep_full_circle(background: np.ndarray, wire_rgb, noise: float, look: Look = DEFAULT_LOOK):
    """Max angle error (°) and tip error (px) over a wire turned every 15°; checks H⊥'s side."""
    angle_errors, tip_errors = [], []
    for step in range(24):
        angle = np.radians(15.0 * step)
        axis = np.array([np.cos(angle), np.sin(angle)])
        tip = straight_tip(angle, look)
        image = render_wire(background, [tip - 300 * axis, tip], wire_rgb, look=look)
        frame = estimate_terminal_frame(with_noise(image, noise, seed=step), CENTRE_PX, look.side_px)
        angle_errors.append(angle_error_deg(frame.angle_rad, angle))
        tip_errors.append(float(np.linalg.norm(frame.tip_px - tip)))
        assert frame.entry_side == entry_side_of(tip, axis, look.side_px), 15 * step
        direction = [np.cos(frame.angle_rad), np.sin(frame.angle_rad)]
        np.testing.assert_allclose(frame.line_direction, direction, atol=1e-12)
    return max(angle_errors), max(tip_errors)


@pytest.mark.parametrize("scene", list(SCENES))
def test_straight_terminal_over_the_full_circle(scene: str) -> None:
    angle_error, tip_error = sweep_full_circle(*SCENES[scene])
    print(f"{scene}: max angle error {angle_error:.2f}°, max tip error {tip_error:.2f} px")
    assert angle_error < 3.0
    assert tip_error < 2.0


LOOKS = {
    # The detector's box is 2.5 ferrule lengths (sim/training/detector_data.py): from 12 to
    # 80 px; a third of the default is a 32 px box with a 2.7 px wire.
    "half size": DEFAULT_LOOK.scaled(0.5),
    "a third": DEFAULT_LOOK.scaled(1 / 3),
    "twice as wide": replace(DEFAULT_LOOK, wire_width_px=16.0, ferrule_width_px=22.0),
}


@pytest.mark.parametrize("look", list(LOOKS))
@pytest.mark.parametrize("scene", ["red on sim table", "black on textured"])
def test_region_size_and_wire_width(look: str, scene: str) -> None:
    angle_error, tip_error = sweep_full_circle(*SCENES[scene], look=LOOKS[look])
    print(f"{scene}, {look}: max angle error {angle_error:.2f}°, max tip error {tip_error:.2f} px")
    assert angle_error < 3.0
    assert tip_error < 2.0


def test_a_ferrule_with_the_table_s_grey_level_is_found() -> None:
    # What a grey-level threshold could not see: the colour distance does.
    grey = cv2.cvtColor(np.array([[(199, 184, 158), TINNED]], np.uint8), cv2.COLOR_RGB2GRAY)[0]
    assert abs(int(grey[0]) - int(grey[1])) <= 5
    tip = straight_tip(0.0)
    image = render_wire(uniform((199, 184, 158)), [tip - (300.0, 0.0), tip], (204, 26, 26))
    frame = estimate_terminal_frame(image, CENTRE_PX, SIDE_PX)
    assert np.linalg.norm(frame.tip_px - tip) < 0.5


def test_darker_and_brighter_wires_give_the_same_mask() -> None:
    # No polarity to choose: black and white insulation with black and white ferrules on grey.
    tip = straight_tip(np.radians(30.0))
    body = tip - 300.0 * np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    dark = wire_mask(render_wire(uniform((128, 128, 128)), [body, tip], (20, 20, 20), (0, 0, 0)), CENTRE_PX, SIDE_PX)
    bright = wire_mask(
        render_wire(uniform((128, 128, 128)), [body, tip], (235, 235, 235), (255, 255, 255)),
        CENTRE_PX,
        SIDE_PX,
    )
    overlap = (dark.mask & bright.mask).sum() / (dark.mask | bright.mask).sum()
    assert overlap > 0.98, overlap
    assert dark.mask.shape == (96, 96)
    np.testing.assert_array_equal(dark.origin_px, [16, 16])


def render_bent(base_deg: float, kink_deg: float, terminal_px: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A wire entering along base_deg and turning by kink_deg terminal_px before its tip."""
    body_axis = np.array([np.cos(np.radians(base_deg)), np.sin(np.radians(base_deg))])
    terminal_rad = np.radians(base_deg + kink_deg)
    terminal_axis = np.array([np.cos(terminal_rad), np.sin(terminal_rad)])
    tip = CENTRE_PX + DEFAULT_LOOK.tip_ahead_px * terminal_axis
    knee = tip - terminal_px * terminal_axis
    image = render_wire(uniform((128, 128, 128)), [knee - 300.0 * body_axis, knee, tip], (200, 30, 30))
    return image, tip, terminal_rad


def test_the_second_pass_follows_a_bent_wire_s_terminal() -> None:
    # Fig. 2.10 row 2: a 40° kink 36 px (0.38 side) behind the tip, inside the box. The first
    # fit averages both legs; the carved circle keeps the terminal's.
    single, refined, tips = [], [], []
    for base_deg in range(0, 360, 45):
        for kink_deg in (40.0, -40.0):
            image, tip, terminal_rad = render_bent(base_deg, kink_deg, terminal_px=36.0)
            first = estimate_terminal_frame(image, CENTRE_PX, SIDE_PX, refine=False)
            second = estimate_terminal_frame(image, CENTRE_PX, SIDE_PX)
            single.append(angle_error_deg(first.angle_rad, terminal_rad))
            refined.append(angle_error_deg(second.angle_rad, terminal_rad))
            tips.append(float(np.linalg.norm(second.tip_px - tip)))
            assert second.inliers < first.inliers
    print(
        f"bent wire: single pass angle error {min(single):.1f}–{max(single):.1f}°, "
        f"second pass ≤ {max(refined):.2f}°, tip ≤ {max(tips):.2f} px"
    )
    assert min(single) > 5.0, single
    assert max(refined) < 5.0, refined
    assert max(tips) < 2.0, tips


def test_an_empty_or_black_region_has_no_terminal() -> None:
    for image in (uniform((128, 128, 128)), np.zeros((IMAGE_PX, IMAGE_PX, 3), np.uint8)):
        with pytest.raises(NoTerminal) as empty:
            estimate_terminal_frame(image, CENTRE_PX, SIDE_PX)
        assert str(empty.value) == "0 wire pixels in the region, need 48 (colour-distance threshold 8.0)"
    with pytest.raises(NoTerminal) as outside:
        estimate_terminal_frame(uniform((128, 128, 128)), (500.0, 500.0), SIDE_PX)
    assert str(outside.value) == "region centre [500.0, 500.0] side 96 px lies outside the 128×128 image"


def test_a_wire_inside_the_region_needs_the_entry_side() -> None:
    # The side camera's region holds the whole wire end; H⊥ is then the side by the fingers.
    tip = straight_tip(0.0)
    image = render_wire(uniform((128, 128, 128)), [tip - (48.0, 0.0), tip], (26, 64, 204))
    with pytest.raises(NoTerminal) as no_crossing:
        estimate_terminal_frame(image, CENTRE_PX, SIDE_PX)
    assert str(no_crossing.value) == "the wire crosses no side of the region; pass entry_side"
    frame = estimate_terminal_frame(image, CENTRE_PX, SIDE_PX, entry_side="left")
    assert angle_error_deg(frame.angle_rad, 0.0) < 1.0
    assert np.linalg.norm(frame.tip_px - tip) < 1.0
    np.testing.assert_allclose(frame.entry_px, [16.0, 63.5])
    with pytest.raises(ValueError) as wrong:
        estimate_terminal_frame(image, CENTRE_PX, SIDE_PX, entry_side="front")  # type: ignore[arg-type]
    assert str(wrong.value) == "entry_side must be one of left, right, top, bottom, got 'front'"


def test_a_region_past_the_image_edge_is_clipped() -> None:
    centre = np.array([100.0, 64.0])  # reaches u = 148 of a 128 px image
    tip = centre + np.array([18.0, 5.0])
    image = render_wire(uniform((128, 128, 128)), [tip - (300.0, 0.0), tip], (200, 30, 30))
    frame = estimate_terminal_frame(image, centre, SIDE_PX)
    assert frame.entry_side == "left"
    np.testing.assert_allclose(frame.entry_px, [52.0, 63.5])
    assert angle_error_deg(frame.angle_rad, 0.0) < 1.0
    assert np.linalg.norm(frame.tip_px - tip) < 1.0


def test_perception_does_not_import_the_simulator() -> None:
    for path in (REPO / "skills" / "perception").rglob("*.py"):
        text = path.read_text()
        assert "import sim" not in text and "from sim" not in text, path
