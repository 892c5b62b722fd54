"""``grasp_wire`` and ``verify_grasp`` (thesis §2.5.3).

The wire is grasped behind its terminal, the fingers across it. The tactile frame right
after closing goes to the grasp classifier; a bad grasp is undone at once (open, then
retract, so the wire stays on its rack) and the skill fails, so that the tree's ``retry``
detects the terminal again, with more views.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from wiring_bt.backend import Pose
from wiring_bt.registry import Param

from .base import SkillFailure, tactile_problem
from .motion import GripperSkill, MotionSkill

TACTILE_SETTLE_S = 0.1  # four 25 ms samples after the fingers stopped


def grasp_target(observation: Any, tip_to_grasp_m: float, plane_z_m: float | None = None) -> np.ndarray:
    """The TCP pose that grasps a wire ``tip_to_grasp_m`` behind its terminal's tip: TCP z
    down, x along the wire towards its root (fingers across the wire).

    Its height: ``plane_z_m``, the plane the wire lies on (its rack's, from the cell model,
    thesis §2.5.2), or without one the tip's. The tip's height is what the views from above
    triangulate worst (6.6 mm low with the first 4 of 12 views hidden, seed 0 W1) and it is
    not where the fingers close: a straight wire's tip sags up to 1.9 mm under its plane
    (W1-W3, seeds 0-23, median 0.3 mm), a bent free end hangs from the rack (10 mm under it
    at C1 10°), and at the tip's height the fingers closed on nothing or on the curve."""
    if hasattr(observation, "tip_m"):
        tip, pose = np.asarray(observation.tip_m), observation.matrix()
    else:
        pose = observation.matrix() if isinstance(observation, Pose) else np.asarray(observation, dtype=float)
        tip = pose[:3, 3]
    axis = pose[:3, 0].copy()
    axis[2] = 0.0  # grasp level: the wire lies on a plane (thesis §2.5.2)
    if np.linalg.norm(axis) < 1e-6:
        raise SkillFailure("the terminal points straight up or down: no grasp across it")
    axis /= np.linalg.norm(axis)
    x_tcp = -axis
    z_tcp = np.array([0.0, 0.0, -1.0])
    target = np.eye(4)
    target[:3, :3] = np.column_stack([x_tcp, np.cross(z_tcp, x_tcp), z_tcp])
    target[:3, 3] = tip - axis * tip_to_grasp_m
    if plane_z_m is not None:
        target[2, 3] = plane_z_m
    return target


class GraspWire(MotionSkill, GripperSkill):
    """Grasp a wire behind its detected terminal: approach from above, descend, close."""

    NAME = "grasp_wire"
    PARAMS = (
        Param("pose", "any", "{terminal_pose}", "the terminal (detect_terminal's output) or a Pose"),
        Param(
            "tip_to_grasp_m",
            "float",
            0.043,
            "grasp this far behind the tip (18 mm ferrule + 25 mm)",
            minimum=0.01,
            maximum=0.1,
        ),
        Param("attempt", "int", 1, "the retry's attempt; a later one grasps retry_back_m further back", minimum=1),
        Param(
            "retry_back_m",
            "float",
            0.0,
            "how much further behind the tip a later attempt grasps: fingers closed on a bend of the"
            " free end (thesis Fig. 4.1) hold it inclined and touch calls the grasp bad; further back"
            " they hold the straight wire behind the bend",
            minimum=0.0,
            maximum=0.03,
        ),
        Param("approach_m", "float", 0.06, "approach height above the grasp", minimum=0.01, maximum=0.2),
        Param("force_n", "float", 3.0, "grip force (a 2 mm wire holds at 1-3 N)", minimum=0.5, maximum=20.0),
        Param("width_m", "float", 0.02, "opening before closing", minimum=0.005, maximum=0.075),
        Param("out", "key", "grasp_pose", "blackboard key written with the grasp's TCP Pose", writes=True),
    )

    def run(
        self,
        pose: Any,
        tip_to_grasp_m: float,
        attempt: int,
        retry_back_m: float,
        approach_m: float,
        force_n: float,
        width_m: float,
        out: str,
    ) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        if attempt > 1:
            tip_to_grasp_m += retry_back_m
        wire = getattr(pose, "wire", None)  # a TerminalObservation names its wire
        nominal = self.backend.named_poses().get(f"{wire}.ferrule") if wire else None
        plane_z = float(nominal.matrix()[2, 3]) if nominal is not None else None
        target = grasp_target(pose, tip_to_grasp_m, plane_z)
        above = target.copy()
        above[2, 3] += approach_m
        self.backend.command_gripper(width_m, 20.0)
        try:
            yield from self.follow(self.motion.move_to_pose(above))
            yield from self.follow(self.motion.move_linear(target, speed_m_s=0.05))
        except Unreachable as exc:
            raise SkillFailure(f"cannot reach the grasp: {exc.reason}") from None
        yield from self.close_on_object(force_n)
        self.motion.hold_wire(tip_to_grasp_m)
        self.context.blackboard.set(out, Pose.from_matrix(target))


class VerifyGrasp(MotionSkill):
    """Classify the grasp by touch and the fingers' opening (MLP, §2.5.3); undo a bad one."""

    NAME = "verify_grasp"
    PARAMS = (
        Param(
            "threshold",
            "float",
            0.0,
            "P(good) below this is a bad grasp; 0: the threshold the classifier was trained to (its weights' .json)",
            minimum=0.0,
            maximum=1.0,
        ),
        Param("retract_m", "float", 0.05, "how far to retract after opening on a bad grasp", minimum=0.0),
        Param("weights", "str", "", "classifier weights (default: the shipped ones)"),
        Param(
            "wire",
            "str",
            "{terminal_pose.wire}",
            "the grasped wire: the fingers' opening is judged against its insulation diameter",
        ),
    )

    def load(self) -> None:
        from .learning.grasp_classifier import load_classifier

        if "weights" not in self._dynamic:  # a "{key}" path is known only at the tick
            load_classifier(self.params.get("weights") or None)

    def run(self, threshold: float, retract_m: float, weights: str, wire: str) -> Iterator[None]:
        from .learning.grasp_classifier import good_probability, load_classifier, trained_threshold

        diameters = self.backend.wire_diameters()
        if wire not in diameters:
            yield from self._undo(retract_m)
            raise SkillFailure(f"no wire '{wire}' in the cell's wire list ({', '.join(sorted(diameters)) or 'empty'})")
        yield from self.sleep(TACTILE_SETTLE_S)
        frame = self.backend.tactile()
        # Whatever the failure, the grasp is undone, so the wire stays on its rack and a
        # retry starts from open fingers; the reason names what failed.
        problem = tactile_problem(frame, self.clock.now_s)
        if problem:
            yield from self._undo(retract_m)
            raise SkillFailure(f"tactile sensor: {problem}, cannot verify the grasp")
        width_m = float(self.backend.gripper_state().width_m)
        excess_m = width_m - diameters[wire]
        p_good = float(good_probability(load_classifier(weights or None), frame.taxels_n, excess_m)[0])
        threshold = threshold or trained_threshold(weights or None)
        self.context.events.emit(
            "grasp.classified",
            node_path=self.node_path,
            p_good=round(p_good, 3),
            load_n=round(float(frame.taxels_n.sum()), 2),
            width_mm=round(1000 * width_m, 2),
            excess_mm=round(1000 * excess_m, 2),
        )
        if p_good >= threshold:
            return
        yield from self._undo(retract_m)
        raise SkillFailure(
            f"bad grasp: the classifier gives P(good) = {p_good:.2f} < {threshold:g}"
            f" (pad load {frame.taxels_n.sum():.1f} N; the fingers {1000 * width_m:.2f} mm apart,"
            f" {1000 * excess_m:+.2f} mm on {wire}'s insulation)"
        )

    def _undo(self, retract_m: float) -> Iterator[None]:
        """Open first, then retract straight up, so the wire stays on its rack."""
        self.backend.command_gripper(0.02, 20.0)
        self.motion.release_wire()
        yield from self.sleep(0.4)
        yield from self.move_by([0.0, 0.0, retract_m], speed_m_s=0.1)


# Let go: the pad reads less than this share of what it read holding the wire, and below
# the unloaded floor (a grasp leaves offsets in the silicone: an empty pad reads up to ~0.5 N
# until the next tare, sim/tactile.py).
RELEASED_SHARE, RELEASED_FLOOR_N = 0.2, 0.6
HELD_ABOVE_N = 1.0  # holding a wire: the pad reads at least this
ARRIVED_WITHIN_M, ARRIVED_WITHIN_DEG = 0.002, 2.0
OVER_THE_PLACE_M = 0.01  # the TCP this close above the place: it goes straight down


class PlaceWire(MotionSkill, GripperSkill):
    """Put the held wire down at a pose, and check by touch and encoders that it let go there.

    The arm really reached the pose (joint encoders, not the commanded setpoints), the pad
    unloaded when the fingers opened, and stayed unloaded as they rose (the wire did not
    come along)."""

    NAME = "place_wire"
    PARAMS = (
        Param("pose", "any", "{grasp_pose}", "the TCP pose to let go at (a Pose or a scene name)"),
        Param("offset_m", "list", [0.0, 0.0, 0.003], "added to the pose (world), e.g. a little above the rack"),
        Param("approach_m", "float", 0.05, "come down from this far above", minimum=0.0, maximum=0.2),
        Param("width_m", "float", 0.02, "opening to let go", minimum=0.005, maximum=0.075),
        Param("retract_m", "float", 0.06, "rise this far after letting go", minimum=0.0, maximum=0.2),
    )

    def run(
        self, pose: Any, offset_m: list[float], approach_m: float, width_m: float, retract_m: float
    ) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        held = self._pad_load()
        if held < HELD_ABOVE_N:
            raise SkillFailure(f"nothing in the fingers to put down (the pad reads {held:.2f} N)")
        released_below = max(RELEASED_FLOOR_N, RELEASED_SHARE * held)
        target = self.resolve_pose(pose)
        target[:3, 3] += np.asarray(offset_m, dtype=float)
        above = target.copy()
        above[2, 3] += approach_m
        here = self.tcp_now()
        # Already over the place, below the approach height (a lift that was stopped): straight
        # down, rather than up first into whatever stopped it.
        over = float(np.linalg.norm(here[:2, 3] - target[:2, 3])) < OVER_THE_PLACE_M
        straight_down = over and target[2, 3] <= here[2, 3] <= above[2, 3] + OVER_THE_PLACE_M
        try:
            if not straight_down:
                yield from self.follow(self.motion.move_to_pose(above))
            yield from self.follow(self.motion.move_linear(target, speed_m_s=0.05))
        except Unreachable as exc:
            raise SkillFailure(f"cannot reach the place to put the wire down: {exc.reason}") from None
        # Where the arm really is (encoders), not where it was told to go.
        reached = self.measured_tcp()
        off_m = float(np.linalg.norm(reached[:3, 3] - target[:3, 3]))
        cos = (np.trace(reached[:3, :3].T @ target[:3, :3]) - 1) / 2
        off_deg = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        if off_m > ARRIVED_WITHIN_M or off_deg > ARRIVED_WITHIN_DEG:
            raise SkillFailure(
                f"the arm stopped {1000 * off_m:.1f} mm, {off_deg:.1f}° from where the wire goes (blocked?): not let go"
            )
        self.backend.command_gripper(width_m, 20.0)
        self.motion.release_wire()
        yield from self.wait_for_fingers()
        yield from self.sleep(TACTILE_SETTLE_S)
        opened = self._pad_load()
        if opened >= released_below:
            raise SkillFailure(f"the wire did not leave the fingers: the pad still reads {opened:.2f} N after opening")
        yield from self.move_by([0.0, 0.0, retract_m], speed_m_s=0.1)
        yield from self.sleep(TACTILE_SETTLE_S)
        risen = self._pad_load()
        self.context.events.emit(
            "place.released",
            node_path=self.node_path,
            tcp_m=[round(float(v), 4) for v in reached[:3, 3]],
            off_mm=round(1000 * off_m, 2),
            pad_n_held=round(held, 2),
            pad_n_open=round(opened, 2),
            pad_n_risen=round(risen, 2),
        )
        if risen >= released_below:
            raise SkillFailure(f"the wire came up with the fingers: the pad reads {risen:.2f} N after rising")

    def _pad_load(self) -> float:
        frame = self.backend.tactile()
        if not frame.valid or not np.all(np.isfinite(frame.taxels_n)):
            raise SkillFailure("tactile sensor: no valid frame, cannot tell whether the wire was let go")
        return float(frame.taxels_n.sum())
