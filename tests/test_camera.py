"""Simulated cameras: pinhole geometry, and that PyBullet's renders agree with it (sim/camera.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest

from sim.camera import (
    CameraSpec,
    MountedCamera,
    black_frame,
    decode_segmentation,
    intrinsics,
    look_at,
    pybullet_matrices,
    render,
    render_buffers,
)
from skills.perception.geometry import pixel_ray, project
from wiring_bt.backend import Pose

REPO = Path(__file__).resolve().parents[1]

# Sub-pixel agreement asked of renders: the measured error of a sphere's mask centroid is
# ≤ 0.07 px; a half-pixel convention error would show as 0.5 px.
CENTROID_TOLERANCE_PX = 0.2


@pytest.fixture
def client() -> Iterator[int]:
    """A fresh headless PyBullet client, disconnected afterwards."""
    client_id = p.connect(p.DIRECT)
    yield client_id
    p.disconnect(physicsClientId=client_id)


def rot_z(angle_rad: float) -> np.ndarray:
    transform = np.eye(4)
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    transform[:2, :2] = [[c, -s], [s, c]]
    return transform


def translation(xyz: tuple[float, float, float]) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = xyz
    return transform


def tilted_camera() -> np.ndarray:
    """A camera looking down and sideways at the table, rolled about its optical axis."""
    return look_at([0.35, -0.3, 0.5], [0.02, 0.05, 0.0], [0, 0, 1]) @ rot_z(0.4)


def add_visual(client: int, shape: int, T_world: np.ndarray, **shape_kwargs) -> int:
    """A static body with only a visual shape (nothing to collide), posed at T_world."""
    visual = p.createVisualShape(shape, physicsClientId=client, **shape_kwargs)
    pose = Pose.from_matrix(T_world)
    return p.createMultiBody(
        0,
        -1,
        visual,
        basePosition=pose.position_m.tolist(),
        baseOrientation=pose.quaternion_xyzw.tolist(),
        physicsClientId=client,
    )


def points_at_pixels(K: np.ndarray, T_world_cam: np.ndarray, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """World points seen at pixels uv, at the given depths along the optical axis."""
    origins, directions = pixel_ray(K, T_world_cam, uv)
    axial = directions @ T_world_cam[:3, 2]
    return origins + directions * (depth_m / axial)[:, None]


def closest_point_between_rays(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Midpoint of the shortest segment between two lines (unit directions)."""
    w = o1 - o2
    b = d1 @ d2
    denominator = 1.0 - b * b
    s = (b * (d2 @ w) - (d1 @ w)) / denominator
    t = ((d2 @ w) - b * (d1 @ w)) / denominator
    return (o1 + s * d1 + o2 + t * d2) / 2.0


# --- pure geometry -------------------------------------------------------------------------


def test_spec_defaults_suit_a_detector_camera():
    spec = CameraSpec("hand")
    assert (spec.width_px, spec.height_px, spec.fov_y_deg) == (320, 240, 45.0)
    assert (spec.near_m, spec.far_m) == (0.01, 2.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"width_px": 0}, "camera 'c': size must be positive, got 0×240 px"),
        ({"fov_y_deg": 180.0}, "camera 'c': fov_y_deg must be in (0, 180), got 180.0"),
        ({"near_m": 2.0}, "camera 'c': need 0 < near_m < far_m, got near_m=2.0, far_m=2.0"),
    ],
)
def test_spec_rejects_impossible_cameras(kwargs, message):
    with pytest.raises(ValueError) as error:
        CameraSpec("c", **kwargs)
    assert str(error.value) == message


def test_intrinsics_have_square_pixels_and_the_principal_point_at_the_image_centre():
    K = intrinsics(CameraSpec("c", 160, 120, 60.0))
    focal_px = 60.0 / np.tan(np.radians(30.0))
    np.testing.assert_allclose(K, [[focal_px, 0, 79.5], [0, focal_px, 59.5], [0, 0, 1]])


def test_look_at_is_right_handed_with_z_to_the_target_and_y_down():
    eye, target = np.array([0.4, -0.2, 0.6]), np.array([0.0, 0.1, 0.05])
    pose = look_at(eye, target, up=[0, 0, 1])
    rotation = pose[:3, :3]
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(pose[:3, 2], (target - eye) / np.linalg.norm(target - eye))
    np.testing.assert_allclose(pose[:3, 3], eye)
    assert pose[:3, 1] @ [0, 0, 1] < 0  # image-down points away from world up
    K = intrinsics(CameraSpec("c", 160, 120))
    uv, depth = project(K, pose, np.array([target, target + np.array([0, 0, 0.05])]))
    np.testing.assert_allclose(uv[0], [79.5, 59.5], atol=1e-9)
    assert uv[1, 1] < 59.5  # above the target: upper half of the image
    assert depth[0] == pytest.approx(np.linalg.norm(target - eye))


def test_look_at_refuses_degenerate_views():
    with pytest.raises(ValueError, match="eye and target coincide"):
        look_at([0, 0, 1], [0, 0, 1])
    with pytest.raises(ValueError, match="parallel to the optical axis"):
        look_at([0, 0, 1], [0, 0, 0], up=[0, 0, 1])


def test_view_matrix_is_pybullets_own_for_the_same_look_at(client):
    eye, target, up = [0.4, -0.2, 0.6], [0.0, 0.1, 0.05], [0, 0, 1]
    spec = CameraSpec("c", 160, 120, 50.0, near_m=0.02, far_m=3.0)
    view, projection = pybullet_matrices(spec, look_at(eye, target, up))
    np.testing.assert_allclose(view, p.computeViewMatrix(eye, target, up, physicsClientId=client), atol=1e-6)
    # Same focal lengths and depth mapping as PyBullet's own; only the sub-pixel shift
    # (entries [8] and [9], column-major) differs, by 1/W and 1/H for TinyRenderer.
    reference = p.computeProjectionMatrixFOV(50.0, 160 / 120, 0.02, 3.0, physicsClientId=client)
    shift = np.subtract(projection, reference)
    np.testing.assert_allclose(np.delete(shift, [8, 9]), 0.0, atol=1e-6)
    np.testing.assert_allclose(shift[[8, 9]], [1 / 160, 1 / 120], atol=1e-6)


def test_pybullet_matrices_refuse_an_unknown_renderer():
    with pytest.raises(ValueError, match="unknown renderer 99"):
        pybullet_matrices(CameraSpec("c"), np.eye(4), renderer=99)


def test_pixel_ray_inverts_project():
    rng = np.random.default_rng(0)
    K = intrinsics(CameraSpec("c", 320, 240))
    pose = tilted_camera()
    uv = rng.uniform([0, 0], [319, 239], size=(50, 2))
    origins, directions = pixel_ray(K, pose, uv)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    ranges = rng.uniform(0.1, 1.5, size=50)
    uv_back, depth = project(K, pose, origins + directions * ranges[:, None])
    assert np.abs(uv_back - uv).max() < 1e-9
    assert (depth > 0).all()


def test_rays_from_two_cameras_meet_at_the_point():
    K = intrinsics(CameraSpec("c", 320, 240))
    points = np.array([[0.03, 0.05, 0.01], [-0.1, 0.12, 0.0], [0.08, -0.04, 0.06]])
    left = look_at([0.3, -0.3, 0.5], [0, 0, 0])
    right = look_at([-0.25, -0.35, 0.45], [0, 0.05, 0]) @ rot_z(-0.7)
    uv_left, _ = project(K, left, points)
    uv_right, _ = project(K, right, points)
    o1, d1 = pixel_ray(K, left, uv_left)
    o2, d2 = pixel_ray(K, right, uv_right)
    for i, point in enumerate(points):
        np.testing.assert_allclose(closest_point_between_rays(o1[i], d1[i], o2[i], d2[i]), point, atol=1e-9)


def test_points_behind_the_camera_have_no_pixel():
    uv, depth = project(intrinsics(CameraSpec("c")), np.eye(4), np.array([[0, 0, 1.0], [0, 0, -1.0]]))
    assert np.isfinite(uv[0]).all() and np.isnan(uv[1]).all()
    np.testing.assert_allclose(depth, [1.0, -1.0])


def test_project_and_pixel_ray_check_shapes():
    K = intrinsics(CameraSpec("c"))
    with pytest.raises(ValueError, match=r"points_world must have shape \(N, 3\), got \(3,\)"):
        project(K, np.eye(4), np.zeros(3))
    with pytest.raises(ValueError, match=r"uv must have shape \(N, 2\), got \(4, 3\)"):
        pixel_ray(K, np.eye(4), np.zeros((4, 3)))


def test_decode_segmentation_unpacks_object_and_link():
    raw = np.array([[-1, 3, 3 + (1 << 24)], [7 + (5 << 24), 0, 2 + (3 << 24)]], dtype=np.int32)
    object_ids, link_indices = decode_segmentation(raw)
    np.testing.assert_array_equal(object_ids, [[-1, 3, 3], [7, 0, 2]])
    np.testing.assert_array_equal(link_indices, [[-1, -1, 0], [4, -1, 2]])
    assert object_ids.dtype == link_indices.dtype == np.int32


# --- renders agree with the geometry ---------------------------------------------------------


@pytest.mark.parametrize(("width", "height"), [(160, 120), (96, 144)])
def test_rendered_spheres_sit_where_project_puts_their_centres(client, width, height):
    spec = CameraSpec("c", width, height, 50.0)
    K, pose = intrinsics(spec), tilted_camera()
    corners_and_centre = [
        [(width - 1) / 2, (height - 1) / 2],
        [12, 10],
        [width - 14, 15],
        [20, height - 12],
        [width - 10, height - 10],
        [0.3 * width, 0.6 * height],
    ]
    depths = np.array([0.5, 0.45, 0.6, 0.55, 0.5, 0.4])
    centres = points_at_pixels(K, pose, np.array(corners_and_centre), depths)
    # ≈ 4.5 px radius: big enough for a stable centroid, small enough for perspective
    # distortion of the sphere's outline (∝ (r/d)²) to stay ≪ 0.01 px.
    spheres = [
        add_visual(client, p.GEOM_SPHERE, translation(tuple(c)), radius=4.5 * d / K[0, 0])
        for c, d in zip(centres, depths, strict=True)
    ]
    frame = render(client, spec, pose, 0.0, with_segmentation=True)
    uv, _ = project(K, pose, centres)
    for body, expected in zip(spheres, uv, strict=True):
        rows, cols = np.nonzero(frame.segmentation == body)
        assert len(rows) > 40, f"sphere {body} barely visible"
        centroid = np.array([cols.mean(), rows.mean()])
        assert np.abs(centroid - expected).max() < CENTROID_TOLERANCE_PX, (centroid, expected)


@pytest.mark.parametrize(("width", "height"), [(160, 120), (161, 121)])
@pytest.mark.parametrize("axis", [0, 1])
def test_pixel_u_v_is_sampled_at_u_v(client, width, height, axis):
    """The half-pixel convention: pixel (u, v) shows what projects to (u, v), not (u ± ½, v ± ½).

    A straight edge a quarter pixel before or after pixel i's coordinate must leave that
    pixel on the covered or the empty side.
    """
    spec = CameraSpec("c", width, height, 45.0)
    K, pose = intrinsics(spec), tilted_camera()
    depth = 0.5
    i = (width if axis == 0 else height) // 2 + 3
    for offset, covered in ((-0.25, True), (0.25, False)):
        # A screen parallel to the image plane covering every pixel coordinate > i + offset.
        edge_cam = np.zeros(3)
        edge_cam[axis] = (i + offset - K[axis, 2]) / K[axis, axis] * depth
        half = 1.0
        screen_cam = edge_cam + np.array([half if a == axis else 0.0 for a in range(2)] + [depth])
        screen = add_visual(client, p.GEOM_BOX, pose @ translation(tuple(screen_cam)), halfExtents=[half, half, 1e-4])
        mask = render(client, spec, pose, 0.0, with_segmentation=True).segmentation
        p.removeBody(screen, physicsClientId=client)
        line = mask[height // 2, :] if axis == 0 else mask[:, width // 2]
        assert (line[i] == screen) == covered, f"edge at {i + offset} px"
        assert line[i - 1] != screen and line[i + 1] == screen


def test_opengl_renderer_renders_the_same_intrinsics():
    """The eglRenderer plugin (real OpenGL, software on CPU) samples pixel centres; the
    projection compensates it too. Run apart: a plugin that fails to load must not take the
    test session with it."""
    script = textwrap.dedent(
        """
        import pkgutil, sys
        import numpy as np, pybullet as p
        from sim.camera import CameraSpec, intrinsics, look_at, render
        from skills.perception.geometry import pixel_ray, project
        c = p.connect(p.DIRECT)
        if p.loadPlugin(pkgutil.get_loader("eglRenderer").get_filename(), "_eglRendererPlugin",
                        physicsClientId=c) < 0:
            sys.exit(3)
        spec = CameraSpec("c", 160, 120, 50.0)
        K, pose = intrinsics(spec), look_at([0.35, -0.3, 0.5], [0.02, 0.05, 0.0])
        uv = np.array([[79.5, 59.5], [20.0, 15.0], [140.0, 100.0]])
        o, d = pixel_ray(K, pose, uv)
        centres = o + 0.5 * d
        for centre in centres:
            vs = p.createVisualShape(p.GEOM_SPHERE, radius=4.5 * 0.5 / K[0, 0], physicsClientId=c)
            p.createMultiBody(0, -1, vs, basePosition=centre.tolist(), physicsClientId=c)
        mask = render(c, spec, pose, 0.0, with_segmentation=True,
                      renderer=p.ER_BULLET_HARDWARE_OPENGL).segmentation
        errors = []
        for body, expected in enumerate(project(K, pose, centres)[0]):
            rows, cols = np.nonzero(mask == body)
            errors.append(np.abs([cols.mean(), rows.mean()] - expected).max())
        print("max_error_px", max(errors))
        """
    )
    try:
        result = subprocess.run(
            [sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=60, check=False
        )
    except subprocess.TimeoutExpired:
        pytest.skip("eglRenderer plugin hung")
    if result.returncode == 3:
        pytest.skip("eglRenderer plugin unavailable on this machine")
    # Anything else (a crash of the plugin aside) is this code's failure, not the machine's.
    if result.returncode < 0:
        pytest.skip(f"eglRenderer plugin crashed (signal {-result.returncode})")
    assert result.returncode == 0, result.stderr[-600:]
    (line,) = [line for line in result.stdout.splitlines() if line.startswith("max_error_px")]
    assert float(line.split()[1]) < CENTROID_TOLERANCE_PX


@pytest.mark.parametrize("distance_m", [0.37, 1.2])
def test_depth_is_metric_along_the_optical_axis(client, distance_m):
    spec = CameraSpec("c", 160, 120, 45.0)
    pose = look_at([0.2, -0.3, 0.6], [0.0, 0.1, 0.0]) @ rot_z(-0.3)
    # A large thin screen facing the camera, its front face at distance_m along the axis:
    # every pixel, not only the centre, has that depth along the optical axis.
    add_visual(client, p.GEOM_BOX, pose @ translation((0, 0, distance_m + 1e-3)), halfExtents=[2, 2, 1e-3])
    frame = render(client, spec, pose, 0.0, with_depth=True)
    assert frame.depth_m.dtype == np.float32 and frame.depth_m.shape == (120, 160)
    assert frame.depth_m[60, 80] == pytest.approx(distance_m, abs=1e-3)
    assert np.abs(frame.depth_m - distance_m).max() < 2e-3


def test_empty_pixels_read_the_far_plane(client):
    # TinyRenderer clears its z-buffer to the float32 just below 1: far_m to 1e-5 relative.
    frame = render(client, CameraSpec("c", 160, 120, far_m=1.5), np.eye(4), 0.0, with_depth=True)
    np.testing.assert_allclose(frame.depth_m, 1.5, rtol=1e-4)


def test_segmentation_names_bodies_and_links(client):
    # A base box with a second box on a revolute link beside it, and a separate sphere.
    box = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.03, 0.03, 0.03], physicsClientId=client)
    arm = p.createMultiBody(
        baseMass=1.0,
        baseVisualShapeIndex=box,
        basePosition=[0, 0, 0],
        linkMasses=[0.1],
        linkCollisionShapeIndices=[-1],
        linkVisualShapeIndices=[box],
        linkPositions=[[0.12, 0, 0]],
        linkOrientations=[[0, 0, 0, 1]],
        linkInertialFramePositions=[[0, 0, 0]],
        linkInertialFrameOrientations=[[0, 0, 0, 1]],
        linkParentIndices=[0],
        linkJointTypes=[p.JOINT_REVOLUTE],
        linkJointAxis=[[0, 0, 1]],
        physicsClientId=client,
    )
    ball = add_visual(client, p.GEOM_SPHERE, translation((-0.12, 0, 0)), radius=0.03)
    spec = CameraSpec("c", 160, 120, 50.0)
    pose = look_at([0.0, -0.25, 0.35], [0.0, 0.0, 0.0])
    buffers = render_buffers(client, spec, pose, with_segmentation=True)
    object_ids, link_indices = decode_segmentation(buffers.segmentation_raw)
    uv, _ = project(intrinsics(spec), pose, np.array([[0, 0, 0], [0.12, 0, 0], [-0.12, 0, 0]]))
    (u0, v0), (u1, v1), (u2, v2) = np.rint(uv).astype(int)
    assert (object_ids[v0, u0], link_indices[v0, u0]) == (arm, -1)
    assert (object_ids[v1, u1], link_indices[v1, u1]) == (arm, 0)
    assert (object_ids[v2, u2], link_indices[v2, u2]) == (ball, -1)
    assert (object_ids[2, 2], link_indices[2, 2]) == (-1, -1)
    # The frame's own segmentation holds the object ids only.
    frame = render(client, spec, pose, 0.0, with_segmentation=True)
    np.testing.assert_array_equal(frame.segmentation, object_ids)
    assert set(np.unique(frame.segmentation)) == {-1, arm, ball}


def test_segmentation_of_a_urdf_robot_has_its_links(client):
    robot = p.loadURDF(str(Path(pybullet_data.getDataPath()) / "r2d2.urdf"), [0, 0, 0.5], physicsClientId=client)
    pose = look_at([1.2, -1.2, 1.2], [0, 0, 0.4])
    buffers = render_buffers(client, CameraSpec("c", 160, 120, 45.0), pose, with_segmentation=True)
    object_ids, link_indices = decode_segmentation(buffers.segmentation_raw)
    assert set(np.unique(object_ids)) == {-1, robot}
    seen = set(np.unique(link_indices[object_ids == robot]))
    assert len(seen) >= 5 and seen <= set(range(-1, p.getNumJoints(robot, physicsClientId=client)))


def test_render_returns_a_camera_frame(client):
    add_visual(client, p.GEOM_BOX, translation((0, 0, 0.5)), halfExtents=[1, 1, 1e-3], rgbaColor=[1, 0, 0, 1])
    spec = CameraSpec("side", 160, 120)
    pose = np.eye(4)
    frame = render(client, spec, pose, 1.25)
    assert frame.camera == "side" and frame.time_s == 1.25
    assert frame.image_rgb.shape == (120, 160, 3) and frame.image_rgb.dtype == np.uint8
    np.testing.assert_array_equal(frame.K, intrinsics(spec))
    np.testing.assert_array_equal(frame.T_world_cam, pose)
    assert frame.depth_m is None and frame.segmentation is None
    red, green, blue = frame.image_rgb[60, 80].astype(int)
    assert red > 100 and green < 20 and blue < 20
    # The light direction reaches the renderer (it points from the scene to the light): the
    # screen is brighter lit from the camera's side than from behind (measured 242 vs 165).
    lit_from_front = render(client, spec, pose, 1.25, light_direction=[0, 0, -1])
    lit_from_behind = render(client, spec, pose, 1.25, light_direction=[0, 0, 1])
    assert int(lit_from_front.image_rgb[60, 80, 0]) > int(lit_from_behind.image_rgb[60, 80, 0]) + 30


def test_black_frame_keeps_the_geometry_and_blanks_the_image(client):
    spec = CameraSpec("hand", 160, 120)
    frame = render(client, spec, tilted_camera(), 2.0, with_depth=True, with_segmentation=True)
    black = black_frame(frame)
    assert (black.camera, black.time_s) == ("hand", 2.0)
    np.testing.assert_array_equal(black.K, frame.K)
    np.testing.assert_array_equal(black.T_world_cam, frame.T_world_cam)
    assert black.image_rgb.shape == (120, 160, 3) and black.image_rgb.dtype == np.uint8
    assert not black.image_rgb.any()
    assert black.depth_m is None and black.segmentation is None


# --- mounted cameras --------------------------------------------------------------------------


def test_mounted_camera_follows_its_link(client):
    # Base, a revolute link 0 carrying the camera, and a marker (link 1) fixed to link 0
    # 0.3 m in front of the camera: wherever the body goes, the marker stays at one pixel.
    box = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.02, 0.02, 0.02], physicsClientId=client)
    marker = p.createVisualShape(p.GEOM_SPHERE, radius=0.01, physicsClientId=client)
    T_link_cam = translation((0.05, 0.0, 0.0)) @ look_at([0, 0, 0], [1, 0, 0.2], up=[0, 0, 1])
    marker_in_link = (T_link_cam @ [0.03, -0.02, 0.3, 1.0])[:3]
    body = p.createMultiBody(
        baseMass=1.0,
        baseVisualShapeIndex=box,
        basePosition=[0, 0, 0.1],
        linkMasses=[0.1, 0.01],
        linkCollisionShapeIndices=[-1, -1],
        linkVisualShapeIndices=[box, marker],
        linkPositions=[[0, 0, 0.1], marker_in_link.tolist()],
        linkOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
        linkInertialFramePositions=[[0, 0, 0], [0, 0, 0]],
        linkInertialFrameOrientations=[[0, 0, 0, 1], [0, 0, 0, 1]],
        linkParentIndices=[0, 1],
        linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_FIXED],
        linkJointAxis=[[0, 0, 1], [0, 0, 1]],
        physicsClientId=client,
    )
    camera = MountedCamera.on_link(CameraSpec("hand", 160, 120, 50.0), body, 0, T_link_cam)
    pixels = []
    for base_xyz, base_yaw, joint_rad in (((0, 0, 0.1), 0.0, 0.0), ((0.3, -0.2, 0.25), 0.8, -1.1)):
        quaternion = p.getQuaternionFromEuler([0, 0, base_yaw], physicsClientId=client)
        p.resetBasePositionAndOrientation(body, base_xyz, quaternion, physicsClientId=client)
        p.resetJointState(body, 0, joint_rad, physicsClientId=client)
        # The link frame, by hand: base pose, joint origin 0.1 m up, rotation about z.
        T_world_link = translation(base_xyz) @ rot_z(base_yaw) @ translation((0, 0, 0.1)) @ rot_z(joint_rad)
        np.testing.assert_allclose(camera.pose(client), T_world_link @ T_link_cam, atol=1e-6)
        frame = camera.capture(client, 0.5)
        np.testing.assert_allclose(frame.T_world_cam, T_world_link @ T_link_cam, atol=1e-6)
        raw = render_buffers(client, camera.spec, frame.T_world_cam, with_segmentation=True).segmentation_raw
        object_ids, link_indices = decode_segmentation(raw)
        rows, cols = np.nonzero((object_ids == body) & (link_indices == 1))
        pixels.append([cols.mean(), rows.mean()])
    expected, _ = project(intrinsics(camera.spec), T_link_cam, marker_in_link[None, :])
    np.testing.assert_allclose(pixels, [expected[0], expected[0]], atol=CENTROID_TOLERANCE_PX)


def test_camera_on_a_base_uses_the_urdf_frame_not_the_centre_of_mass(client, tmp_path):
    urdf = tmp_path / "offset_base.urdf"
    urdf.write_text(
        '<robot name="offset_base"><link name="base"><inertial><origin xyz="0.1 0.02 0" rpy="0 0 0.3"/>'
        '<mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'
        '<visual><geometry><box size="0.05 0.05 0.05"/></geometry></visual></link></robot>',
        encoding="utf-8",
    )
    body = p.loadURDF(str(urdf), [0.2, 0.1, 1.0], physicsClientId=client)
    camera = MountedCamera.on_link(CameraSpec("side"), body, -1, np.eye(4))
    np.testing.assert_allclose(camera.pose(client), translation((0.2, 0.1, 1.0)), atol=1e-9)


def test_fixed_camera_stays_put(client):
    pose = tilted_camera()
    camera = MountedCamera.fixed(CameraSpec("side", 160, 120), pose)
    np.testing.assert_array_equal(camera.pose(client), pose)
    frame = camera.capture(client, 3.0)
    assert frame.camera == camera.name == "side" and frame.time_s == 3.0
    np.testing.assert_array_equal(frame.T_world_cam, pose)


def test_mounted_camera_needs_exactly_one_way_to_find_its_pose():
    spec = CameraSpec("hand")
    message = "camera 'hand': give exactly one of T_world_cam (fixed) or mount (link)"
    with pytest.raises(ValueError) as error:
        MountedCamera(spec)
    assert str(error.value) == message
    with pytest.raises(ValueError, match=r"T_link_cam must be a \(4, 4\) transform, got shape \(3, 3\)"):
        MountedCamera.on_link(spec, 0, 0, np.eye(3))


# --- cost -------------------------------------------------------------------------------------


def test_report_render_time_at_detector_resolution(client):
    """Prints ms per 320×240 TinyRenderer frame (run with -s); timings are not asserted."""
    p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    p.loadURDF("plane.urdf", physicsClientId=client)
    p.loadURDF("r2d2.urdf", [0, 0, 0.5], physicsClientId=client)
    p.loadURDF("cube_small.urdf", [0.3, 0.2, 0.05], physicsClientId=client)
    camera = MountedCamera.fixed(CameraSpec("top"), look_at([1.0, -1.0, 1.0], [0, 0, 0.3]))
    camera.capture(client, 0.0)  # first frame loads textures
    for options in ({}, {"with_depth": True, "with_segmentation": True}):
        start = time.perf_counter()
        frames = 10
        for _ in range(frames):
            camera.capture(client, 0.0, **options)
        elapsed_ms = (time.perf_counter() - start) / frames * 1e3
        print(f"\ncamera.render 320x240 TinyRenderer {options or 'rgb only'}: {elapsed_ms:.1f} ms/frame")
