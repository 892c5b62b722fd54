"""Camera geometry of the wire-terminal pipeline (thesis §2.5.1–2.5.4), pure numpy.

Conventions are those of ``sim/camera.py`` exactly (tests/test_perception.py checks it):
a camera pose is ``T_world_cam``, the (4, 4) transform from the camera's optical frame to
the world, in OpenCV axes (z forward along the optical axis, x right, y down in the image);
pixel ``(u, v)`` has u to the right and v down, and the centre of ``image[v, u]`` sits at the
integer coordinates ``(u, v)``. Lengths are metres, image coordinates pixels.

The pieces, in the order the pipeline uses them:

* :func:`project` — eq. 2.1, ``y = A [R | t] p`` (self-labelling draws boxes with it);
* :func:`pixel_ray` — eq. 2.2, the ray ``r = A⁻¹ y / ‖A⁻¹ y‖`` of a pixel, in the world;
* :func:`closest_point_to_rays` / :func:`triangulate_pixels` — eq. 2.3's τ, the point
  nearest to the rays of one feature seen from several hand-camera poses;
* :func:`terminal_pose` — eq. 2.5, ``⁰T_w`` from the triangulated tip and box centre;
* :func:`back_project_at_depth` / :func:`back_project_at_depth_world` — eq. 2.6, a side
  camera pixel lifted onto the grasp plane at a known depth.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "back_project_at_depth",
    "back_project_at_depth_world",
    "closest_point_to_rays",
    "pixel_ray",
    "project",
    "terminal_pose",
    "triangulate_pixels",
]

# Largest condition number of Σ (I - r rᵀ) accepted by eq. 2.3. Two rays at angle α give a
# condition number ≈ 2 / α² (the matrix is nearly singular along the common direction), so
# 1e8 rejects bundles spanning less than ≈ 0.008° — views without a baseline, where the
# point along the rays is set by rounding, not by the data.
MAX_RAY_CONDITION = 1e8

# sin of the smallest angle between the terminal axis and `up` for which eq. 2.5 still has a
# well-defined ceiling-facing z (below it z would be the normalised rounding noise).
_MIN_SIN_AXIS_UP = 1e-6


def _as_points(name: str, array: npt.ArrayLike, columns: int) -> np.ndarray:
    points = np.asarray(array, dtype=float)
    if points.ndim != 2 or points.shape[1] != columns:
        raise ValueError(f"{name} must have shape (N, {columns}), got {points.shape}")
    return points


def project(K: npt.ArrayLike, T_world_cam: npt.ArrayLike, points_world: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the image with the pinhole model (thesis eq. 2.1).

    ``[u, v, 1]ᵀ ∝ K R_camᵀ (p - t_cam)``, where ``(R_cam, t_cam)`` is ``T_world_cam``.

    Args:
        K: (3, 3) intrinsics A, pixels.
        T_world_cam: (4, 4) camera pose, world frame, OpenCV axes.
        points_world: (N, 3) points, world frame, m.

    Returns:
        (uv, depth): (N, 2) pixel coordinates (u right, v down; NaN for points with
        depth ≤ 0, which are behind the camera and have no image) and (N,) depth along the
        optical axis (camera z), m.

    Raises:
        ValueError: ``points_world`` is not (N, 3).
    """
    points_world = _as_points("points_world", points_world, 3)
    pose = np.asarray(T_world_cam, dtype=float)
    rotation, origin = pose[:3, :3], pose[:3, 3]
    # Rᵀ (p - t) is the inverse transform without inverting a 4×4 (R is orthonormal).
    points_cam = (points_world - origin) @ rotation
    depth = points_cam[:, 2].copy()
    homogeneous = points_cam @ np.asarray(K, dtype=float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = homogeneous[:, :2] / homogeneous[:, 2:3]
    uv[depth <= 0.0] = np.nan
    return uv, depth


def pixel_ray(K: npt.ArrayLike, T_world_cam: npt.ArrayLike, uv: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The world rays through pixels (thesis eq. 2.2), the input of triangulation.

    The ray of pixel (u, v) starts at the camera centre ``c = t_cam`` and goes along
    ``r = R_cam K⁻¹ [u, v, 1]ᵀ`` normalised; every point ``c + s r`` (s > 0) projects back
    to (u, v) with :func:`project`.

    Args:
        K: (3, 3) intrinsics A, pixels.
        T_world_cam: (4, 4) camera pose, world frame, OpenCV axes.
        uv: (N, 2) pixel coordinates (u right, v down).

    Returns:
        (origins, directions): (N, 3) the camera centre repeated, world frame, m, and (N, 3)
        unit directions, world frame, pointing in front of the camera.

    Raises:
        ValueError: ``uv`` is not (N, 2).
    """
    uv = _as_points("uv", uv, 2)
    pose = np.asarray(T_world_cam, dtype=float)
    homogeneous = np.column_stack([uv, np.ones(len(uv))])
    directions_cam = np.linalg.solve(np.asarray(K, dtype=float), homogeneous.T).T
    directions = directions_cam @ pose[:3, :3].T
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    origins = np.repeat(pose[None, :3, 3], len(uv), axis=0)
    return origins, directions


def closest_point_to_rays(origins: npt.ArrayLike, directions: npt.ArrayLike) -> tuple[np.ndarray, float]:
    """The point nearest, in least squares, to a bundle of 3D lines (thesis eq. 2.3, τ).

    ``p = (Σ_i P_i)⁻¹ Σ_i P_i c_i`` with ``P_i = I - r_i r_iᵀ``, the projector onto the
    plane perpendicular to the unit direction ``r_i``: ``‖P_i (p - c_i)‖`` is the distance
    of p to line i, and p minimises the sum of their squares. The thesis writes the same
    sum with "any perpendicular unit vector r̂_i"; the projector is its basis-free form.
    Rays are treated as full lines: a point behind a camera is not rejected.

    Args:
        origins: (N, 3) a point of each line (the camera centres c_i), m.
        directions: (N, 3) line directions r_i; normalised here, need not be unit.

    Returns:
        (point, residual_m): (3,) the closest point, and the RMS of its distances to the N
        lines, m (0 for rays through one point; with noisy rays, a consistency measure).

    Raises:
        ValueError: shapes are not (N, 3) alike, fewer than 2 rays, a zero direction, or
            the rays are (nearly) parallel (condition number of Σ P_i above
            :data:`MAX_RAY_CONDITION`), so the point along them is undetermined.
    """
    origins = _as_points("origins", origins, 3)
    directions = _as_points("directions", directions, 3)
    if origins.shape != directions.shape:
        raise ValueError(
            f"closest_point_to_rays: origins {origins.shape} and directions {directions.shape} differ in length"
        )
    count = len(origins)
    if count < 2:
        raise ValueError(f"closest_point_to_rays: need at least 2 rays, got {count}")
    norms = np.linalg.norm(directions, axis=1)
    if np.any(norms < 1e-12):
        raise ValueError(f"closest_point_to_rays: zero direction for ray(s) {np.flatnonzero(norms < 1e-12).tolist()}")
    unit = directions / norms[:, None]
    projectors = np.eye(3)[None] - unit[:, :, None] * unit[:, None, :]  # (N, 3, 3)
    normal_matrix = projectors.sum(axis=0)
    eigenvalues = np.linalg.eigvalsh(normal_matrix)  # symmetric PSD: ascending, ≥ 0 up to rounding
    condition = eigenvalues[-1] / eigenvalues[0] if eigenvalues[0] > 0.0 else np.inf
    if condition > MAX_RAY_CONDITION:
        raise ValueError(
            f"closest_point_to_rays: the {count} rays are (nearly) parallel (condition number "
            f"{condition:.3g} > {MAX_RAY_CONDITION:.0e}); the views need a baseline"
        )
    point = np.linalg.solve(normal_matrix, np.einsum("nij,nj->i", projectors, origins))
    distances = np.linalg.norm(np.einsum("nij,nj->ni", projectors, point - origins), axis=1)
    return point, float(np.sqrt(np.mean(distances**2)))


def triangulate_pixels(K: npt.ArrayLike, T_world_cams: npt.ArrayLike, uv: npt.ArrayLike) -> tuple[np.ndarray, float]:
    """τ(y_1..n, C_1..n) of thesis eq. 2.3: one image feature seen from n camera poses.

    The rays of :func:`pixel_ray` through ``uv[i]`` from pose ``T_world_cams[i]``, and their
    :func:`closest_point_to_rays`. This is how ``p_w`` (the tip y_w) and ``p_c`` (the box
    centre y_c) are found from the hand-camera views.

    Args:
        K: (3, 3) intrinsics A of the (one) camera, pixels.
        T_world_cams: (N, 4, 4) camera poses, world frame, OpenCV axes.
        uv: (N, 2) the feature's pixel in each view.

    Returns:
        (point, residual_m): (3,) world point, m, and the RMS ray distance, m.

    Raises:
        ValueError: mismatched shapes, or :func:`closest_point_to_rays`'s errors.
    """
    poses = np.asarray(T_world_cams, dtype=float)
    uv = _as_points("uv", uv, 2)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) != len(uv):
        raise ValueError(
            f"triangulate_pixels: T_world_cams must have shape ({len(uv)}, 4, 4) for {len(uv)} pixels, "
            f"got {poses.shape}"
        )
    rays = [pixel_ray(K, pose, pixel[None]) for pose, pixel in zip(poses, uv, strict=True)]
    origins = np.concatenate([origin for origin, _ in rays])
    directions = np.concatenate([direction for _, direction in rays])
    return closest_point_to_rays(origins, directions)


def back_project_at_depth(K: npt.ArrayLike, uv: npt.ArrayLike, depth_m: npt.ArrayLike) -> np.ndarray:
    """Lift pixels to 3D at a known depth, camera frame (thesis eq. 2.6).

    ``p = d_w K⁻¹ [u, v, 1]ᵀ = d_w [(u - c_x)/f_x, (v - c_y)/f_y, 1]ᵀ`` (with skew, the
    full K⁻¹). The side camera knows ``d_w``, the depth of the grasp plane: the z of the
    translation of ``cam T_ee``. Eq. 2.6 as printed pairs v with c_x/f_x and u with c_y/f_y;
    that swap is a typo (it contradicts eq. 2.1), and this follows eq. 2.1. The depth is along
    the optical axis (camera z), not along the ray, so :func:`project` inverts it exactly.

    Args:
        K: (3, 3) intrinsics A, pixels.
        uv: (N, 2) pixel coordinates (u right, v down).
        depth_m: scalar or (N,) depth of each pixel along the optical axis, m.

    Returns:
        (N, 3) points, camera frame (OpenCV axes), m.

    Raises:
        ValueError: ``uv`` is not (N, 2), or ``depth_m`` is neither scalar nor (N,).
    """
    uv = _as_points("uv", uv, 2)
    depth = np.asarray(depth_m, dtype=float)
    if depth.ndim > 1 or (depth.ndim == 1 and depth.shape != (len(uv),)):
        raise ValueError(f"depth_m must be a scalar or have shape ({len(uv)},), got {depth.shape}")
    homogeneous = np.column_stack([uv, np.ones(len(uv))])
    normalised = np.linalg.solve(np.asarray(K, dtype=float), homogeneous.T).T
    # K's last row is [0, 0, 1], so K⁻¹ keeps z = 1 and scaling by d puts the point at depth d.
    return normalised * np.broadcast_to(depth, (len(uv),))[:, None]


def back_project_at_depth_world(
    K: npt.ArrayLike, T_world_cam: npt.ArrayLike, uv: npt.ArrayLike, depth_m: npt.ArrayLike
) -> np.ndarray:
    """:func:`back_project_at_depth`, then to the world: ``p_world = R_cam p_cam + t_cam``.

    With a side camera on the gripper, ``T_world_cam = ⁰T_ee · ee T_cam`` (thesis §2.5.4).

    Args:
        K: (3, 3) intrinsics A, pixels.
        T_world_cam: (4, 4) camera pose, world frame, OpenCV axes.
        uv: (N, 2) pixel coordinates.
        depth_m: scalar or (N,) depth along the optical axis, m.

    Returns:
        (N, 3) points, world frame, m.

    Raises:
        ValueError: as :func:`back_project_at_depth`.
    """
    pose = np.asarray(T_world_cam, dtype=float)
    return back_project_at_depth(K, uv, depth_m) @ pose[:3, :3].T + pose[:3, 3]


def terminal_pose(p_tip: npt.ArrayLike, p_centre: npt.ArrayLike, up: npt.ArrayLike = (0.0, 0.0, 1.0)) -> np.ndarray:
    """The wire-terminal pose ``⁰T_w`` from two triangulated points (thesis eq. 2.5).

    ``x = (p_w - p_c) / ‖p_w - p_c‖`` runs along the terminal's symmetry axis towards the
    tip. The terminal is symmetric about x, so the thesis picks z "toward the ceiling" as
    ``x × ±u_x`` with the sign chosen case by case; here z is the component of ``up``
    orthogonal to x, normalised — the ceiling-most direction perpendicular to x, with no
    sign case and no failure when x happens to lie along u_x. Then ``y = z × x``, so
    ``R = [x y z]`` is a proper rotation (the thesis' printed middle column ``x × z`` is
    ``-y`` and would make det R = -1). The origin is ``p_c`` as in eq. 2.5 (the box centre,
    behind the tip on the terminal's axis), not the tip.

    Args:
        p_tip: (3,) the tip p_w (triangulated y_w), world frame, m.
        p_centre: (3,) the box centre p_c (triangulated y_c), world frame, m.
        up: (3,) the world's ceiling direction (need not be unit).

    Returns:
        (4, 4) ``⁰T_w``: rotation columns x, y, z; translation p_centre.

    Raises:
        ValueError: the two points coincide, or the axis is parallel to ``up`` (a vertical
            terminal has no ceiling-facing z).
    """
    tip = np.asarray(p_tip, dtype=float).reshape(3)
    centre = np.asarray(p_centre, dtype=float).reshape(3)
    up_vector = np.asarray(up, dtype=float).reshape(3)
    axis = tip - centre
    length = np.linalg.norm(axis)
    if length < 1e-12:
        raise ValueError(f"terminal_pose: tip and centre coincide at {centre.tolist()}")
    x_axis = axis / length
    up_norm = np.linalg.norm(up_vector)
    if up_norm < 1e-12:
        raise ValueError("terminal_pose: up must be non-zero")
    z_axis = up_vector / up_norm - np.dot(up_vector / up_norm, x_axis) * x_axis
    z_norm = np.linalg.norm(z_axis)
    if z_norm < _MIN_SIN_AXIS_UP:
        raise ValueError(
            f"terminal_pose: the terminal axis {x_axis.tolist()} is parallel to up {up_vector.tolist()}; "
            "z toward the ceiling is undefined"
        )
    z_axis /= z_norm
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x_axis, np.cross(z_axis, x_axis), z_axis])
    pose[:3, 3] = centre
    return pose
