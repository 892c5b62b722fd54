"""The wire in the gripper, seen by the side camera (thesis §2.5.4, eq. 2.6, Fig. 2.12).

The side camera frames the fingers from the side; the wire lies in the grasp plane (the
pads' plane, through the TCP) whose depth d_w in the camera is known from the robot's
kinematics, so one image suffices: the terminal frame (Fig. 2.10) gives the tip and the
axis in pixels, back-projection at d_w (eq. 2.6) gives them in 3-D, and ^{ee}T_w follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wiring_bt.backend import CameraFrame

from .geometry import back_project_at_depth, project
from .terminal_frame import estimate_terminal_frame

FINGER_HALF_WIDTH_M = 0.0087  # robot_models/panda: the finger's inner face is ±8.7 mm along TCP x
MARGIN_M = 0.003  # start looking this far beyond the finger's edge
REACH_M = 0.09  # look this far out along the wire (a terminal protrudes 2-7 cm)
# The wire leaves the fingers from the grasp point: look only within this angle of the TCP's
# -x, seen from the grasp point in the grasp plane. Wide enough for any tilt worth measuring
# (the admissible ±20°, a bad grasp's 30-40°); it leaves out the hand's tapered sides, which
# start about 70° off (without it a terminal hidden by the fingers was "found" on the hand).
WEDGE_RAD = math.radians(55.0)


@dataclass(frozen=True)
class WireInGripper:
    """The terminal relative to the TCP, measured in the grasp plane.

    Attributes:
        tip_tcp_m: (3,) the terminal's tip in the TCP frame.
        axis_tcp: (3,) unit direction of the terminal (towards its tip), TCP frame.
        distance_m: d, the tip's distance from the fingers' centre (thesis Table 2.1).
        angle_rad: m, the terminal's tilt from the TCP's −x axis, about the TCP's y.
    """

    tip_tcp_m: np.ndarray
    axis_tcp: np.ndarray
    distance_m: float
    angle_rad: float

    def matrix(self) -> np.ndarray:
        """^{ee}T_w: origin at the tip, x along the terminal, y the pads' normal."""
        y = np.array([0.0, 1.0, 0.0])
        x = self.axis_tcp - y * float(self.axis_tcp @ y)
        x /= np.linalg.norm(x)
        pose = np.eye(4)
        pose[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
        pose[:3, 3] = self.tip_tcp_m
        return pose


def measure_in_gripper(frame: CameraFrame, T_world_tcp: np.ndarray) -> WireInGripper:
    """Where the grasped terminal is relative to the TCP, from one side-camera frame.

    Args:
        frame: the side camera's image (its pose and K included).
        T_world_tcp: (4, 4) the TCP's pose when the frame was taken.

    Returns:
        The measurement.

    Raises:
        NoTerminal: no wire beyond the fingers in the image.
        ValueError: the grasp plane is not in front of the camera.
    """
    cam_T_tcp = np.linalg.inv(frame.T_world_cam) @ T_world_tcp
    depth = float(cam_T_tcp[2, 3])  # d_w of eq. 2.6: the grasp plane's distance
    if depth <= 0:
        raise ValueError("the grasp plane is behind the side camera")
    outward = -T_world_tcp[:3, 0]  # the terminal leaves the fingers towards the TCP's −x
    start = T_world_tcp[:3, 3] + outward * (FINGER_HALF_WIDTH_M + MARGIN_M)
    centre = start + outward * REACH_M / 2
    uv, _ = project(frame.K, frame.T_world_cam, np.array([start, centre]))
    side_px = REACH_M * frame.K[0, 0] / depth
    entry = uv[0] - uv[1]
    entry_side = (
        ("right" if entry[0] > 0 else "left")
        if abs(entry[0]) >= abs(entry[1])
        else ("bottom" if entry[1] > 0 else "top")
    )
    terminal = estimate_terminal_frame(
        frame.image_rgb, uv[1], side_px, entry_side=entry_side, keep=_wedge(frame, cam_T_tcp, depth)
    )
    points_px = np.array([terminal.tip_px, terminal.tip_px - terminal.line_direction * 10.0])
    points_cam = back_project_at_depth(frame.K, points_px, depth)
    points_tcp = (np.linalg.inv(cam_T_tcp) @ np.column_stack([points_cam, np.ones(2)]).T).T[:, :3]
    tip = points_tcp[0]
    axis = points_tcp[0] - points_tcp[1]
    axis /= np.linalg.norm(axis)
    distance = float(np.hypot(tip[0], tip[2]))
    angle = math.atan2(float(axis[2]), float(-axis[0]))
    return WireInGripper(tip, axis, distance, angle)


def _wedge(frame: CameraFrame, cam_T_tcp: np.ndarray, depth: float) -> np.ndarray:
    """(H, W) bool: the pixels whose grasp-plane point lies beyond the finger's edge and
    within ``WEDGE_RAD`` of the TCP's -x, seen from the grasp point."""
    height, width = frame.image_rgb.shape[:2]
    v, u = np.mgrid[0:height, 0:width]
    pixels = np.column_stack([u.ravel(), v.ravel()]).astype(float)
    points_cam = back_project_at_depth(frame.K, pixels, depth)
    tcp_T_cam = np.linalg.inv(cam_T_tcp)
    points_tcp = points_cam @ tcp_T_cam[:3, :3].T + tcp_T_cam[:3, 3]
    out, across = -points_tcp[:, 0], points_tcp[:, 2]
    inside = (out >= FINGER_HALF_WIDTH_M + MARGIN_M) & (np.abs(np.arctan2(across, out)) <= WEDGE_RAD)
    return inside.reshape(height, width)


def admissible(
    measured: WireInGripper, min_distance_m: float, max_distance_m: float, max_angle_rad: float
) -> tuple[bool, str]:
    """ĥ of thesis §2.5.3 / the working region of §2.6: whether the grasp is usable, and why not."""
    d_mm, m_deg = 1000 * measured.distance_m, math.degrees(measured.angle_rad)
    if measured.distance_m < min_distance_m:
        return (
            False,
            f"the terminal protrudes only {d_mm:.0f} mm (at least {1000 * min_distance_m:.0f} mm needed)",
        )
    if measured.distance_m > max_distance_m:
        return False, f"the terminal protrudes {d_mm:.0f} mm (at most {1000 * max_distance_m:.0f} mm)"
    if abs(measured.angle_rad) > max_angle_rad:
        return False, f"the terminal is tilted {m_deg:+.0f}° (at most ±{math.degrees(max_angle_rad):.0f}°)"
    return True, f"d = {d_mm:.0f} mm, m = {m_deg:+.0f}°"
