"""``detect_terminal``: the wire terminal's pose from several hand-camera views (thesis
§2.5.2, Fig. 2.8-2.10, eq. 2.2-2.5).

The hand camera looks down from n vantage points on a path parallel to the table (Fig. 2.9:
the parallel path gives the better triangulation). In each view the self-trained CNN finds
the square region around the terminal; inside it the terminal frame (adaptive threshold +
orthogonal regression, a second cropped pass) gives the tip. Rays through the region
centres and through the tips (eq. 2.2) meet, in the least-squares sense, at p_c and p_w
(eq. 2.3), and p_w − p_c is the terminal's axis: the pose ^0T_w of eq. 2.5.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from wiring_bt.backend import Pose
from wiring_bt.registry import REQUIRED, Param

from .base import SkillFailure
from .motion import MotionSkill
from .perception.geometry import closest_point_to_rays, pixel_ray, project, terminal_pose

DOWN = np.diag([1.0, -1.0, -1.0])  # a camera (or TCP) looking straight down, x along world x
GATE_M = 0.025  # a detection counts for this wire within this of its nominal place (half the rack pitch)
SETTLE_TICKS = 2  # let the arm settle before each picture


@dataclass(frozen=True)
class TerminalObservation:
    """What detect_terminal found.

    Attributes:
        pose: ^0T_w (eq. 2.5): origin at the region centre p_c, x along the terminal towards
            its tip, z up.
        tip_m: (3,) p_w, the terminal's tip, world frame.
        residual_m: RMS distance of the region-centre rays to p_c.
        views: views taken; seen: views in which the terminal was detected.
    """

    wire: str
    pose: Pose
    tip_m: np.ndarray
    residual_m: float
    views: int
    seen: int

    def matrix(self) -> np.ndarray:
        return self.pose.matrix()


def view_path(centre: np.ndarray, views: int, height_m: float, length_m: float, path: str) -> list[np.ndarray]:
    """Hand-camera poses looking down: ``parallel`` to the table (along y) or ``orthogonal``
    (rising along the optical axis), centred over ``centre``."""
    poses = []
    for k in range(views):
        s = (k / (views - 1) - 0.5) if views > 1 else 0.0
        pose = np.eye(4)
        pose[:3, :3] = DOWN
        if path == "parallel":
            pose[:3, 3] = centre + np.array([0.0, s * length_m, height_m])
        else:
            pose[:3, 3] = centre + np.array([0.0, 0.0, height_m + s * length_m])
        poses.append(pose)
    return poses


class DetectTerminal(MotionSkill):
    """Find a wire's terminal from several hand-camera views; write its pose (eq. 2.5)."""

    NAME = "detect_terminal"
    PARAMS = (
        Param("wire", "str", REQUIRED, "the wire (W1, ...): where to look comes from its nominal pose"),
        Param(
            "views",
            "int",
            12,
            "vantage points on the path (thesis: < 1 cm after 10-15)",
            minimum=2,
            maximum=40,
        ),
        Param("attempt", "int", 1, "the retry's attempt; later attempts take more views", minimum=1),
        Param("extra_views_per_attempt", "int", 6, "views added per later attempt", minimum=0),
        Param("min_views", "int", 3, "fewest views that must see the terminal", minimum=2),
        Param("height_m", "float", 0.18, "camera height over the terminal", minimum=0.08, maximum=0.5),
        Param("path_m", "float", 0.12, "length of the camera path", minimum=0.01, maximum=0.4),
        Param(
            "path",
            "str",
            "parallel",
            "camera path: parallel to the table, or orthogonal (rising)",
            choices=("parallel", "orthogonal"),
        ),
        Param("out", "key", "terminal_pose", "blackboard key written with the TerminalObservation", writes=True),
    )

    def load(self) -> None:
        from .learning.detector import load_detector

        self._model = load_detector()

    def run(
        self,
        wire: str,
        views: int,
        attempt: int,
        extra_views_per_attempt: int,
        min_views: int,
        height_m: float,
        path_m: float,
        path: str,
        out: str,
    ) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        from .learning.detector import detect
        from .perception.terminal_frame import NoTerminal, estimate_terminal_frame

        backend = self.backend
        named = backend.named_poses()
        if f"{wire}.ferrule" not in named:
            raise SkillFailure(f"no wire '{wire}' in this scene")
        ferrule = named[f"{wire}.ferrule"].matrix()
        expected = ferrule[:3, 3] + ferrule[:3, 0] * 0.009  # the nominal ferrule's middle
        count = views + (attempt - 1) * extra_views_per_attempt
        model = self._model
        centres_o, centres_d, tips_o, tips_d = [], [], [], []
        black = bad = 0
        for camera_pose in view_path(expected, count, height_m, path_m, path):
            try:
                handle = self.motion.move_to_pose(camera_pose, frame="hand_camera")
            except Unreachable as exc:
                raise SkillFailure(f"cannot place the hand camera over {wire}: {exc.reason}") from None
            yield from self.follow(handle)
            for _ in range(SETTLE_TICKS):
                yield
            frame = backend.capture("hand")
            if frame.is_black:
                black += 1
                continue
            uv_expected, depth = project(frame.K, frame.T_world_cam, expected[None, :])
            gate_px = GATE_M * frame.K[0, 0] / max(float(depth[0]), 1e-3)
            detections = detect(model, frame.image_rgb)
            near = [d for d in detections if np.linalg.norm(d.centre_px - uv_expected[0]) < gate_px]
            if not near:
                continue
            best = max(near, key=lambda d: d.score)
            if not best.good:
                bad += 1
                continue
            origin, direction = pixel_ray(frame.K, frame.T_world_cam, best.centre_px[None, :])
            centres_o.append(origin[0])
            centres_d.append(direction[0])
            try:
                terminal = estimate_terminal_frame(frame.image_rgb, best.centre_px, best.side_px)
            except NoTerminal:
                continue  # the region centre still counts; this view gives no tip
            origin, direction = pixel_ray(frame.K, frame.T_world_cam, terminal.tip_px[None, :])
            tips_o.append(origin[0])
            tips_d.append(direction[0])
        if black == count:
            raise SkillFailure(f"the hand camera returned black frames ({black} of {count} views)")
        # Bad-crimped only when most views say so; a few such calls on a wire end whose
        # ferrule is hidden or out of view are a detector's doubt, and are told as such.
        if bad > len(centres_o) and 2 * bad >= count:
            raise SkillFailure(f"{wire}'s ferrule looks bad-crimped ({bad} of {count} views)")
        if len(centres_o) < min_views:
            doubt = f"; {bad} looked bad-crimped" if bad else ""
            seen = f"the terminal of {wire} was seen in {len(centres_o)} of {count} views"
            raise SkillFailure(f"{seen} (at least {min_views} needed{doubt})")
        if len(tips_o) < 2:
            raise SkillFailure(f"the tip of {wire} was found in {len(tips_o)} of {count} views (at least 2 needed)")
        try:
            centre, residual = closest_point_to_rays(np.array(centres_o), np.array(centres_d))
            tip, _ = closest_point_to_rays(np.array(tips_o), np.array(tips_d))
            pose = terminal_pose(tip, centre)
        except ValueError as exc:
            raise SkillFailure(f"triangulation failed: {exc}") from None
        observation = TerminalObservation(wire, Pose.from_matrix(pose), tip, residual, count, len(centres_o))
        self.context.blackboard.set(out, observation)
        self.context.events.emit(
            "detect.terminal",
            node_path=self.node_path,
            wire=wire,
            tip_m=np.round(tip, 4),
            residual_mm=round(1000 * residual, 2),
            views=count,
            seen=len(centres_o),
        )
