"""Perception for wiring: camera geometry and the wire terminal's image frame (thesis §2.5.2–2.5.4).

:mod:`.geometry` is pure numpy: projection (eq. 2.1), pixel rays (eq. 2.2), the closest point
to rays τ (eq. 2.3), the terminal pose ⁰T_w (eq. 2.5) and back-projection at a known depth
(eq. 2.6). :mod:`.terminal_frame` (OpenCV) finds a terminal's end and axis in an image region
(Fig. 2.10, eq. 2.4). Conventions are sim/camera.py's: OpenCV optical axes, ``T_world_cam``
poses, pixel centres at integer (u, v). Nothing here imports the simulator.
"""

from __future__ import annotations

from .geometry import (
    MAX_RAY_CONDITION,
    back_project_at_depth,
    back_project_at_depth_world,
    closest_point_to_rays,
    pixel_ray,
    project,
    terminal_pose,
    triangulate_pixels,
)
from .terminal_frame import (
    EntrySide,
    NoTerminal,
    TerminalFrame2D,
    WireMask,
    estimate_terminal_frame,
    wire_mask,
)

__all__ = [
    "MAX_RAY_CONDITION",
    "EntrySide",
    "NoTerminal",
    "TerminalFrame2D",
    "WireMask",
    "back_project_at_depth",
    "back_project_at_depth_world",
    "closest_point_to_rays",
    "estimate_terminal_frame",
    "pixel_ray",
    "project",
    "terminal_pose",
    "triangulate_pixels",
    "wire_mask",
]
