"""Simulated cameras: pinhole geometry in OpenCV axes and rendering through PyBullet (DESIGN §7).

Every pose here is ``T_world_cam``, a (4, 4) homogeneous transform from the camera's optical
frame to the world, in OpenCV axes: z forward along the optical axis, x right and y down in
the image. Pixel coordinates ``(u, v)`` are OpenCV's too: u to the right, v down, and the
centre of pixel ``image[v, u]`` sits at the integer coordinates ``(u, v)``. The pinhole model
(thesis eq. 2.1) and its inverse rays live in :mod:`skills.perception.geometry` (``project``,
``pixel_ray``), where the skills use them; the tests check renders against them.

PyBullet renders with OpenGL conventions (the camera looks down its -z with y up, clip-space
matrices column-major). :func:`pybullet_matrices` converts, and builds the projection from K
itself so that the rendered image and the pinhole projection agree to a fraction of a pixel: the
TinyRenderer samples pixel ``(u, v)`` at a different sub-pixel point than OpenGL does
(measured, see ``_SAMPLE_OFFSET_PX``), so ``computeProjectionMatrixFOV`` alone would put the
principal point half a pixel off in each axis.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import pybullet as p

from wiring_bt.backend import CameraFrame

from .poses import matrix

# Where the rasteriser samples pixel (u, v), in continuous image coordinates measured from the
# top-left image corner (x right, y down, one unit per pixel). Measured in PyBullet 3.2.7 by
# sweeping a straight edge across the image in 0.02 px steps (tests/test_camera.py keeps it):
# TinyRenderer tests integer raster positions in a y-up buffer and PyBullet flips the rows,
# so it samples (u, v + 1); OpenGL (GUI, eglRenderer plugin) samples pixel centres.
_SAMPLE_OFFSET_PX: dict[int, tuple[float, float]] = {
    p.ER_TINY_RENDERER: (0.0, 1.0),
    p.ER_BULLET_HARDWARE_OPENGL: (0.5, 0.5),
}

# OpenCV optical axes (x right, y down, z forward) to OpenGL eye axes (x right, y up, z back).
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class CameraSpec:
    """A simulated pinhole camera: resolution, vertical field of view and clipping range.

    The defaults are a detector's camera: 320×240 renders in ≈ 15–70 ms with TinyRenderer on
    a 2-core CPU (shared/notes/pybullet-measurements.md, "Rendering"; 640×480 costs 2–4×),
    and 45° is the vertical field of view of the thesis' hand camera (Asus Xtion, 58°×45°,
    thesis §2.3). The 1 cm near plane lets a hand camera see a terminal between the fingers;
    2 m covers the work cell while keeping float32 depth resolution below 1 µm at 0.3 m.

    Attributes:
        name: the camera's name as skills ask for it (``hand``, ``side``, ``top``).
        width_px: image width W, pixels.
        height_px: image height H, pixels.
        fov_y_deg: vertical field of view, degrees (square pixels: the horizontal one follows).
        near_m: near clipping distance along the optical axis, m.
        far_m: far clipping distance along the optical axis, m; empty pixels read this depth.

    Raises:
        ValueError: a non-positive size, a field of view outside (0, 180) or near/far not
            satisfying 0 < near < far.
    """

    name: str
    width_px: int = 320
    height_px: int = 240
    fov_y_deg: float = 45.0
    near_m: float = 0.01
    far_m: float = 2.0

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"camera '{self.name}': size must be positive, got {self.width_px}×{self.height_px} px")
        if not 0.0 < self.fov_y_deg < 180.0:
            raise ValueError(f"camera '{self.name}': fov_y_deg must be in (0, 180), got {self.fov_y_deg}")
        if not 0.0 < self.near_m < self.far_m:
            raise ValueError(
                f"camera '{self.name}': need 0 < near_m < far_m, got near_m={self.near_m}, far_m={self.far_m}"
            )


def intrinsics(spec: CameraSpec) -> np.ndarray:
    """The intrinsic matrix K (thesis eq. 2.1's A) of a camera spec.

    Square pixels, ``f = H / (2 tan(fov_y / 2))``, principal point at the image centre in
    OpenCV pixel coordinates, ``((W - 1) / 2, (H - 1) / 2)``. :func:`render` renders exactly
    this K whatever the renderer.

    Args:
        spec: the camera.

    Returns:
        (3, 3) float K, pixels.
    """
    focal_px = spec.height_px / (2.0 * np.tan(np.radians(spec.fov_y_deg) / 2.0))
    return np.array(
        [
            [focal_px, 0.0, (spec.width_px - 1) / 2.0],
            [0.0, focal_px, (spec.height_px - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )


def look_at(eye: npt.ArrayLike, target: npt.ArrayLike, up: npt.ArrayLike = (0.0, 0.0, 1.0)) -> np.ndarray:
    """The pose of a camera at ``eye`` looking at ``target``, OpenCV axes.

    z points from the eye to the target, y points down in the image (the component of
    ``-up`` across the optical axis) and x = y × z, so the rotation is right-handed.

    Args:
        eye: (3,) camera position, world frame, m.
        target: (3,) a point on the optical axis, world frame, m.
        up: (3,) the world direction that appears up in the image (need not be unit or
            perpendicular to the optical axis).

    Returns:
        (4, 4) T_world_cam.

    Raises:
        ValueError: eye and target coincide, or ``up`` is parallel to the optical axis.
    """
    eye = np.asarray(eye, dtype=float)
    forward = np.asarray(target, dtype=float) - eye
    distance = np.linalg.norm(forward)
    if distance < 1e-12:
        raise ValueError(f"look_at: eye and target coincide at {eye.tolist()}")
    z_axis = forward / distance
    x_axis = np.cross(z_axis, np.asarray(up, dtype=float))
    x_norm = np.linalg.norm(x_axis)
    if x_norm < 1e-9:
        raise ValueError(f"look_at: up {np.asarray(up).tolist()} is parallel to the optical axis")
    x_axis /= x_norm
    y_axis = np.cross(z_axis, x_axis)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x_axis, y_axis, z_axis])
    pose[:3, 3] = eye
    return pose


def _projection_matrix(K: np.ndarray, spec: CameraSpec, renderer: int) -> np.ndarray:
    # OpenGL clip matrix whose raster reproduces u = fx X/Z + cx, v = fy Y/Z + cy (OpenCV
    # camera frame) at the renderer's sample points (ox, oy): from x_ndc = P00 X/Z - P02,
    # y_ndc = -P11 Y/Z - P12, x_img = (x_ndc + 1) W/2 = u + ox, y_img = (1 - y_ndc) H/2 = v + oy.
    # The depth rows are gluPerspective's, so the z-buffer keeps its usual meaning.
    try:
        offset_x, offset_y = _SAMPLE_OFFSET_PX[renderer]
    except KeyError:
        raise ValueError(
            f"unknown renderer {renderer}: use pybullet.ER_TINY_RENDERER or ER_BULLET_HARDWARE_OPENGL"
        ) from None
    width, height, near, far = spec.width_px, spec.height_px, spec.near_m, spec.far_m
    projection = np.zeros((4, 4))
    projection[0, 0] = 2.0 * K[0, 0] / width
    projection[0, 1] = -2.0 * K[0, 1] / width  # skew, zero for our cameras
    projection[0, 2] = 1.0 - 2.0 * (K[0, 2] + offset_x) / width
    projection[1, 1] = 2.0 * K[1, 1] / height
    projection[1, 2] = 2.0 * (K[1, 2] + offset_y) / height - 1.0
    projection[2, 2] = (far + near) / (near - far)
    projection[2, 3] = 2.0 * far * near / (near - far)
    projection[3, 2] = -1.0
    return projection


def pybullet_matrices(
    spec: CameraSpec, T_world_cam: np.ndarray, *, renderer: int = p.ER_TINY_RENDERER
) -> tuple[list[float], list[float]]:
    """The view and projection matrices ``p.getCameraImage`` needs for this camera and pose.

    The view matrix is the inverse of the OpenGL camera pose (OpenCV axes with y and z
    flipped); the projection renders :func:`intrinsics` exactly, compensating the
    renderer's pixel sampling point. Both are flattened column-major.

    Args:
        spec: the camera.
        T_world_cam: (4, 4) camera pose, world frame, OpenCV axes.
        renderer: ``p.ER_TINY_RENDERER`` or ``p.ER_BULLET_HARDWARE_OPENGL`` (the latter only
            means OpenGL in the GUI or with the eglRenderer plugin loaded; in plain DIRECT mode
            PyBullet falls back to TinyRenderer and the image would be half a pixel off).

    Returns:
        (view_matrix, projection_matrix), 16 floats each.

    Raises:
        ValueError: an unknown renderer.
    """
    view = _CV_TO_GL @ np.linalg.inv(np.asarray(T_world_cam, dtype=float))
    projection = _projection_matrix(intrinsics(spec), spec, renderer)
    return view.flatten(order="F").tolist(), projection.flatten(order="F").tolist()


def metric_depth(depth_buffer: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """Depth along the optical axis from PyBullet's OpenGL z-buffer.

    ``depth = far near / (far - (far - near) zbuf)``, the inverse of gluPerspective's depth
    mapping to [0, 1]. Pixels where nothing was drawn read ``far_m`` (to 1e-5: TinyRenderer
    clears its buffer to the float32 just below 1).

    Args:
        depth_buffer: (H, W) z-buffer values in [0, 1].
        near_m: the near plane the image was rendered with, m.
        far_m: the far plane, m.

    Returns:
        (H, W) float32 depth, m.
    """
    zbuf = np.asarray(depth_buffer, dtype=np.float64)
    return (far_m * near_m / (far_m - (far_m - near_m) * zbuf)).astype(np.float32)


def decode_segmentation(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a mask rendered with ``ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX``.

    PyBullet packs ``object + ((link + 1) << 24)``; background is -1 (shared/notes).

    Args:
        raw: (H, W) int raw segmentation values (any shape works).

    Returns:
        (object_ids, link_indices), each int32 with the shape of ``raw``: the body unique id
        and its link index (-1 for the base); both -1 where nothing was drawn.
    """
    raw = np.asarray(raw, dtype=np.int64)
    background = raw < 0
    object_ids = np.where(background, -1, raw & 0xFFFFFF).astype(np.int32)
    link_indices = np.where(background, -1, (raw >> 24) - 1).astype(np.int32)
    return object_ids, link_indices


@dataclass(frozen=True, eq=False)
class RenderBuffers:
    """What one ``p.getCameraImage`` call gives, converted.

    Attributes:
        image_rgb: (H, W, 3) uint8, alpha dropped.
        depth_m: (H, W) float32 metric depth along the optical axis, or None if not asked.
        segmentation_raw: (H, W) int32 PyBullet mask (object and link packed, see
            :func:`decode_segmentation`), or None if not asked.
    """

    image_rgb: np.ndarray
    depth_m: np.ndarray | None = None
    segmentation_raw: np.ndarray | None = None


def render_buffers(
    client_id: int,
    spec: CameraSpec,
    T_world_cam: np.ndarray,
    *,
    with_depth: bool = False,
    with_segmentation: bool = False,
    light_direction: npt.ArrayLike | None = None,
    renderer: int = p.ER_TINY_RENDERER,
) -> RenderBuffers:
    """Render one image and keep the raw segmentation (object and link index) when asked.

    Args:
        client_id: the PyBullet client.
        spec: the camera.
        T_world_cam: (4, 4) camera pose, world frame, OpenCV axes.
        with_depth: also return metric depth.
        with_segmentation: also return the packed object/link mask.
        light_direction: (3,) world direction towards the light, or None for PyBullet's default.
        renderer: ``p.ER_TINY_RENDERER`` (headless default) or ``p.ER_BULLET_HARDWARE_OPENGL``.

    Returns:
        The converted buffers.

    Raises:
        ValueError: an unknown renderer.
    """
    view, projection = pybullet_matrices(spec, T_world_cam, renderer=renderer)
    # The link-index mask costs nothing over the object mask (shared/notes), so ask for the
    # richer one whenever a mask is wanted, and for none otherwise.
    flags = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if with_segmentation else p.ER_NO_SEGMENTATION_MASK
    options: dict[str, Any] = {}
    if light_direction is not None:
        options["lightDirection"] = [float(x) for x in np.asarray(light_direction, dtype=float)]
    width, height = spec.width_px, spec.height_px
    _, _, rgba, zbuf, mask = p.getCameraImage(
        width,
        height,
        viewMatrix=view,
        projectionMatrix=projection,
        renderer=renderer,
        flags=flags,
        physicsClientId=client_id,
        **options,
    )
    # PyBullet returns numpy arrays when built with numpy, flat sequences otherwise.
    image_rgb = np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3])
    depth_m = None
    if with_depth:
        depth_m = metric_depth(np.asarray(zbuf).reshape(height, width), spec.near_m, spec.far_m)
    segmentation_raw = np.asarray(mask, dtype=np.int32).reshape(height, width) if with_segmentation else None
    return RenderBuffers(image_rgb, depth_m, segmentation_raw)


def render(
    client_id: int,
    spec: CameraSpec,
    T_world_cam: np.ndarray,
    time_s: float,
    *,
    with_depth: bool = False,
    with_segmentation: bool = False,
    light_direction: npt.ArrayLike | None = None,
    renderer: int = p.ER_TINY_RENDERER,
) -> CameraFrame:
    """Render what a camera at ``T_world_cam`` sees, with the intrinsics to project into it.

    Args:
        client_id: the PyBullet client.
        spec: the camera.
        T_world_cam: (4, 4) camera pose, world frame, OpenCV axes.
        time_s: robot time of capture, stored in the frame.
        with_depth: fill ``depth_m`` ((H, W) float32 metric depth along the optical axis, m).
        with_segmentation: fill ``segmentation`` ((H, W) int32 body unique ids, -1 background);
            link indices are in :func:`render_buffers` + :func:`decode_segmentation`.
        light_direction: (3,) world direction towards the light, or None for PyBullet's default.
        renderer: ``p.ER_TINY_RENDERER`` (headless default) or ``p.ER_BULLET_HARDWARE_OPENGL``.

    Returns:
        The frame: image (H, W, 3) uint8, K (3, 3), a copy of the pose, time, optional buffers.

    Raises:
        ValueError: an unknown renderer.
    """
    buffers = render_buffers(
        client_id,
        spec,
        T_world_cam,
        with_depth=with_depth,
        with_segmentation=with_segmentation,
        light_direction=light_direction,
        renderer=renderer,
    )
    segmentation = None
    if buffers.segmentation_raw is not None:
        segmentation, _ = decode_segmentation(buffers.segmentation_raw)
    return CameraFrame(
        camera=spec.name,
        image_rgb=buffers.image_rgb,
        K=intrinsics(spec),
        T_world_cam=np.array(T_world_cam, dtype=float),
        time_s=float(time_s),
        depth_m=buffers.depth_m,
        segmentation=segmentation,
    )


def black_frame(frame: CameraFrame) -> CameraFrame:
    """The frame a blacked-out camera returns (fault ``camera_blackout``, DESIGN §8).

    K, pose, name and time are kept, so a skill still knows which view it lost; the image
    is all zeros and the ground-truth depth and segmentation are dropped, so nothing can
    label or detect from a view the camera never delivered.

    Args:
        frame: the frame the camera would have returned.

    Returns:
        A new frame with a (H, W, 3) uint8 zero image and no depth or segmentation.
    """
    return replace(frame, image_rgb=np.zeros_like(frame.image_rgb), depth_m=None, segmentation=None)


def _frozen_pose(name: str, matrix: np.ndarray) -> np.ndarray:
    matrix = np.array(matrix, dtype=float)
    if matrix.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) transform, got shape {matrix.shape}")
    matrix.flags.writeable = False
    return matrix


@dataclass(frozen=True, eq=False)
class LinkMount:
    """A camera rigidly attached to a body's link.

    Attributes:
        body_id: the PyBullet body unique id.
        link_index: the link (-1 for the base).
        T_link_cam: (4, 4) camera optical frame (OpenCV axes) in the link's URDF frame.
    """

    body_id: int
    link_index: int
    T_link_cam: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_link_cam", _frozen_pose("T_link_cam", self.T_link_cam))

    def link_pose(self, client_id: int) -> np.ndarray:
        """The link's URDF frame in the world now, (4, 4).

        Links come from ``getLinkState`` (world link frame, indices 4 and 5, forward kinematics
        recomputed so a reset joint shows). PyBullet reports the base at its centre of mass,
        so the base's inertial offset is taken back out to get its URDF frame.
        """
        if self.link_index >= 0:
            state = p.getLinkState(
                self.body_id, self.link_index, computeForwardKinematics=True, physicsClientId=client_id
            )
            return matrix(state[4], state[5])
        position, orientation = p.getBasePositionAndOrientation(self.body_id, physicsClientId=client_id)
        T_world_com = matrix(position, orientation)
        dynamics = p.getDynamicsInfo(self.body_id, -1, physicsClientId=client_id)
        T_link_com = matrix(dynamics[3], dynamics[4])
        return T_world_com @ np.linalg.inv(T_link_com)


@dataclass(frozen=True, eq=False)
class MountedCamera:
    """A camera spec with how its pose is found: fixed in the world or carried by a link.

    Build it with :meth:`fixed` or :meth:`on_link`.

    Attributes:
        spec: the camera.
        T_world_cam: (4, 4) constant pose of a fixed camera, None if mounted on a link.
        mount: the link carrying the camera, None if fixed.

    Raises:
        ValueError: neither or both of ``T_world_cam`` and ``mount`` given, or a pose not (4, 4).
    """

    spec: CameraSpec
    T_world_cam: np.ndarray | None = None
    mount: LinkMount | None = None

    def __post_init__(self) -> None:
        if (self.T_world_cam is None) == (self.mount is None):
            raise ValueError(f"camera '{self.spec.name}': give exactly one of T_world_cam (fixed) or mount (link)")
        if self.T_world_cam is not None:
            object.__setattr__(self, "T_world_cam", _frozen_pose("T_world_cam", self.T_world_cam))

    @classmethod
    def fixed(cls, spec: CameraSpec, T_world_cam: np.ndarray) -> MountedCamera:
        """A camera standing still at ``T_world_cam`` ((4, 4), OpenCV axes), like the side camera."""
        return cls(spec, T_world_cam=T_world_cam)

    @classmethod
    def on_link(cls, spec: CameraSpec, body_id: int, link_index: int, T_link_cam: np.ndarray) -> MountedCamera:
        """A camera carried by a link (-1: the base), like the hand camera.

        Args:
            spec: the camera.
            body_id: the PyBullet body unique id.
            link_index: the link, -1 for the base.
            T_link_cam: (4, 4) camera optical frame (OpenCV axes) in the link's URDF frame.
        """
        return cls(spec, mount=LinkMount(body_id, link_index, T_link_cam))

    @property
    def name(self) -> str:
        """The camera's name (``spec.name``)."""
        return self.spec.name

    def pose(self, client_id: int) -> np.ndarray:
        """The camera pose now: (4, 4) T_world_cam, OpenCV axes."""
        if self.mount is None:
            return np.array(self.T_world_cam)
        return self.mount.link_pose(client_id) @ self.mount.T_link_cam

    def capture(self, client_id: int, time_s: float, **render_kwargs: Any) -> CameraFrame:
        """Render from the camera's current pose.

        Args:
            client_id: the PyBullet client.
            time_s: robot time of capture.
            **render_kwargs: keyword options of :func:`render` (``with_depth``,
                ``with_segmentation``, ``light_direction``, ``renderer``).

        Returns:
            The frame.
        """
        return render(client_id, self.spec, self.pose(client_id), time_s, **render_kwargs)
