"""Motion primitives for trees: move_home, move_to, move_linear, open_gripper, close_gripper.

Each plans through the motion layer (Pinocchio IK, Ruckig) and then yields while the
executor streams one setpoint per tick; when halted it asks the executor for a controlled,
jerk-limited stop. Poses are world-frame TCP targets: a name the scene knows (``W1``: over
the wire, fingers across it; see ``wiring-bt skills move_to``) or a
:class:`~wiring_bt.backend.Pose` on the blackboard.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from wiring_bt.backend import Pose
from wiring_bt.registry import Param

from .base import Skill, SkillFailure

GRIPPER_SETTLE_S = 0.05  # fingers count as stopped after this long ...
GRIPPER_STILL_M = 0.0001  # ... within this band of width
GRIPPER_TIMEOUT_S = 3.0  # Panda fingers move at 0.05 m/s: 4 cm in 0.8 s, with margin
CLOSED_ON_NOTHING_M = 0.0005  # fingers closer than this hold nothing (the thinnest wire is 2 mm)


def follow_handle(handle: Any, what: str) -> Iterator[None]:
    """Yield until the executor has finished ``handle``. A contact that stopped it fails
    (``collision during <what>: ...``) once the arm has backed off; so does a motion that
    another replaced."""
    while not handle.done:
        failure = getattr(handle, "failure", None)
        if failure and not handle.recovering:
            raise SkillFailure(f"collision during {what}: {failure}")
        if handle.cancelled:
            raise SkillFailure("motion was cancelled by another motion")
        yield


def fingers_stopped(backend: Any, now_s: Callable[[], float]) -> Iterator[None]:
    """Yield until the fingers have stopped: their width stays within GRIPPER_STILL_M for
    GRIPPER_SETTLE_S, as a gripper reports a grasp (a squeezed wire twitches them by
    hundredths of a millimetre); give up after a timeout."""
    start = now_s()
    still_since = None
    anchor = backend.gripper_state().width_m
    while now_s() - start < GRIPPER_TIMEOUT_S:
        yield
        width = backend.gripper_state().width_m
        if abs(width - anchor) > GRIPPER_STILL_M:
            anchor, still_since = width, None
        elif still_since is None:
            still_since = now_s()
        elif now_s() - still_since >= GRIPPER_SETTLE_S:
            return
    raise SkillFailure(f"gripper still moving after {GRIPPER_TIMEOUT_S:g} s")


class MotionSkill(Skill):
    """Shared helpers: wait for a motion handle, stop the arm when halted."""

    def follow(self, handle: Any) -> Iterator[None]:
        """Yield until the executor has finished ``handle``; a contact that stopped it fails
        the skill once the arm has backed off (the reason names the collision)."""
        yield from follow_handle(handle, self.NAME)

    def halt(self) -> None:
        if self.motion is not None:
            self.motion.stop()

    def measured_tcp(self) -> np.ndarray:
        """(4, 4) the TCP where the joint encoders say it is (not where it was told to go)."""
        return self.motion.frame_pose(self.backend.joint_state().positions_rad)

    def tcp_now(self) -> np.ndarray:
        """(4, 4) the TCP pose the executor last commanded."""
        return self.motion.frame_pose()

    def move_by(self, offset_m: Sequence[float], speed_m_s: float) -> Iterator[None]:
        """A straight line from here by a world offset (use with ``yield from``).

        Raises:
            Unreachable: the line cannot be followed.
        """
        yield from self.follow(self.motion.move_linear(_offset(self.tcp_now(), offset_m), speed_m_s=speed_m_s))

    def resolve_pose(self, pose: Any) -> np.ndarray:
        """A (4, 4) TCP target from a scene name, a Pose, or a 4×4 nested list."""
        if isinstance(pose, str):
            known = getattr(self.backend, "named_poses", dict)()
            if pose not in known:
                names = ", ".join(sorted(known)) or "none"
                raise SkillFailure(f"no pose named '{pose}' in this scene (named poses: {names})")
            return known[pose].matrix()
        if isinstance(pose, Pose):
            return pose.matrix()
        matrix = np.asarray(pose, dtype=float)
        if matrix.shape != (4, 4):
            raise SkillFailure(f"pose: expected a name, a Pose or a 4x4 matrix, got {pose!r}")
        return matrix


def _offset(target: np.ndarray, offset_m: Sequence[float]) -> np.ndarray:
    moved = target.copy()
    moved[:3, 3] += np.asarray(offset_m, dtype=float)
    return moved


_OFFSET = Param("offset_m", "list", [0.0, 0.0, 0.0], "world-frame [dx, dy, dz] added to the target, m")
_SPEED = Param("speed", "float", 1.0, "fraction of the default joint speed and acceleration", minimum=0.05, maximum=1.0)


class MoveHome(MotionSkill):
    """Move the arm to its home configuration (joint space)."""

    NAME = "move_home"
    PARAMS = (_SPEED,)

    def run(self, speed: float) -> Iterator[None]:
        yield from self.follow(self.motion.move_joints(self.backend.home_rad, speed=speed))


class MoveTo(MotionSkill):
    """Move the TCP to a pose (a scene name or a blackboard Pose), in joint space."""

    NAME = "move_to"
    PARAMS = (
        Param("pose", "any", "{target_pose}", "a named pose of the scene (W1, X1.1, ...) or a Pose"),
        _OFFSET,
        _SPEED,
    )

    def run(self, pose: Any, offset_m: list[float], speed: float) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        target = _offset(self.resolve_pose(pose), offset_m)
        try:
            handle = self.motion.move_to_pose(target, speed=speed)
        except Unreachable as exc:
            raise SkillFailure(f"cannot reach {pose if isinstance(pose, str) else 'the pose'}: {exc.reason}") from None
        yield from self.follow(handle)


class MoveLinear(MotionSkill):
    """Move the TCP in a straight line: by a world offset, or to a pose."""

    NAME = "move_linear"
    PARAMS = (
        _OFFSET,
        Param("pose", "any", None, "a target pose instead of an offset from here (name or Pose)"),
        Param("speed_m_s", "float", 0.05, "TCP speed along the line", minimum=0.001, maximum=0.5),
    )

    def run(self, offset_m: list[float], pose: Any, speed_m_s: float) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        start = self.resolve_pose(pose) if pose is not None else self.tcp_now()
        target = _offset(start, offset_m)
        try:
            handle = self.motion.move_linear(target, speed_m_s=speed_m_s)
        except Unreachable as exc:
            raise SkillFailure(f"straight line not feasible: {exc.reason}") from None
        yield from self.follow(handle)


class GripperSkill(Skill):
    def wait_for_fingers(self) -> Iterator[None]:
        """Yield until the fingers have stopped (:func:`fingers_stopped`)."""
        yield from fingers_stopped(self.backend, lambda: self.clock.now_s)

    def close_on_object(self, force_n: float) -> Iterator[None]:
        """Close the fingers with ``force_n`` and wait until they stop; fail if they closed
        on nothing (use with ``yield from``)."""
        self.backend.command_gripper(0.0, force_n)
        yield from self.wait_for_fingers()
        width = self.backend.gripper_state().width_m
        if width < CLOSED_ON_NOTHING_M:
            raise SkillFailure(f"the gripper closed on nothing (width {1000 * width:.1f} mm)")


class OpenGripper(GripperSkill):
    """Open the fingers to a width between the pads."""

    NAME = "open_gripper"
    PARAMS = (
        Param("width_m", "float", 0.03, "opening between the pads", minimum=0.0, maximum=0.075),
        Param("force_n", "float", 20.0, "finger force limit while opening", minimum=1.0, maximum=70.0),
    )

    def run(self, width_m: float, force_n: float) -> Iterator[None]:
        self.backend.command_gripper(width_m, force_n)
        if self.motion is not None:
            self.motion.release_wire()
        yield from self.wait_for_fingers()


class CloseGripper(GripperSkill):
    """Close the fingers with a force limit; fail if they closed on nothing."""

    NAME = "close_gripper"
    PARAMS = (
        Param("force_n", "float", 3.0, "grip force (a 2 mm wire holds at 1-3 N)", minimum=0.5, maximum=70.0),
        Param("expect_object", "bool", True, "fail when the fingers close completely"),
    )

    def run(self, force_n: float, expect_object: bool) -> Iterator[None]:
        if expect_object:
            yield from self.close_on_object(force_n)
            return
        self.backend.command_gripper(0.0, force_n)
        yield from self.wait_for_fingers()


MOTION_SKILLS = (MoveHome, MoveTo, MoveLinear, OpenGripper, CloseGripper)
