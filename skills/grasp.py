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

from .base import SkillFailure
from .motion import GripperSkill, MotionSkill

TACTILE_SETTLE_S = 0.1  # four 25 ms samples after the fingers stopped


def grasp_target(observation: Any, tip_to_grasp_m: float) -> np.ndarray:
    """The TCP pose that grasps a wire ``tip_to_grasp_m`` behind its terminal's tip: TCP z
    down, x along the wire towards its root (fingers across the wire)."""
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
        Param("approach_m", "float", 0.06, "approach height above the grasp", minimum=0.01, maximum=0.2),
        Param("force_n", "float", 3.0, "grip force (a 2 mm wire holds at 1-3 N)", minimum=0.5, maximum=20.0),
        Param("width_m", "float", 0.02, "opening before closing", minimum=0.005, maximum=0.075),
        Param("out", "key", "grasp_pose", "blackboard key written with the grasp's TCP Pose", writes=True),
    )

    def run(
        self, pose: Any, tip_to_grasp_m: float, approach_m: float, force_n: float, width_m: float, out: str
    ) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        target = grasp_target(pose, tip_to_grasp_m)
        above = target.copy()
        above[2, 3] += approach_m
        self.backend.command_gripper(width_m, 20.0)
        try:
            yield from self.follow(self.motion.move_to_pose(above))
            yield from self.follow(self.motion.move_linear(target, speed_m_s=0.05))
        except Unreachable as exc:
            raise SkillFailure(f"cannot reach the grasp: {exc.reason}") from None
        self.backend.command_gripper(0.0, force_n)
        yield from self.wait_for_fingers()
        width = self.backend.gripper_state().width_m
        if width < 0.0005:
            raise SkillFailure(f"the gripper closed on nothing (width {1000 * width:.1f} mm)")
        self.context.blackboard.set(out, Pose.from_matrix(target))


class VerifyGrasp(MotionSkill):
    """Classify the grasp from the tactile frame (MLP, thesis §2.5.3); undo a bad one."""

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
    )

    def run(self, threshold: float, retract_m: float, weights: str) -> Iterator[None]:
        from .learning.grasp_classifier import good_probability, load_classifier, trained_threshold

        yield from self.sleep(TACTILE_SETTLE_S)
        frame = self.backend.tactile()
        # Whatever the failure, the grasp is undone, so the wire stays on its rack and a
        # retry starts from open fingers; the reason names what failed.
        if not frame.valid or not np.all(np.isfinite(frame.taxels_n)):
            yield from self._undo(retract_m)
            raise SkillFailure("tactile sensor: no valid frame (NaN or marked invalid), cannot verify the grasp")
        silent_s = self.clock.now_s - frame.time_s
        if silent_s > 0.2:
            yield from self._undo(retract_m)
            raise SkillFailure(f"tactile sensor: nothing new for {silent_s:.2f} s, cannot verify the grasp")
        p_good = float(good_probability(load_classifier(weights or None), frame.taxels_n)[0])
        threshold = threshold or trained_threshold(weights or None)
        self.context.events.emit(
            "grasp.classified",
            node_path=self.node_path,
            p_good=round(p_good, 3),
            load_n=round(float(frame.taxels_n.sum()), 2),
        )
        if p_good >= threshold:
            return
        yield from self._undo(retract_m)
        raise SkillFailure(f"bad grasp: the tactile classifier gives P(good) = {p_good:.2f} < {threshold:g}")

    def _undo(self, retract_m: float) -> Iterator[None]:
        """Open first, then retract straight up, so the wire stays on its rack."""
        self.backend.command_gripper(0.02, 20.0)
        yield from self.sleep(0.4)
        yield from self.move_by([0.0, 0.0, retract_m], speed_m_s=0.1)
