"""``correct_pose``: the grasped wire's pose from the side camera, and the TCP correction
that lines it up (thesis §2.5.4, §2.6).

The TCP presents the wire to the side camera; the measured ^{ee}T_w gives the terminal's
distance d from the fingers and its tilt m. Outside the admissible working region of
thesis §2.6 (m within ±20°, d ≤ 50 mm: 15 of 16 insertions succeeded there) the skill
fails; inside, it writes the rotation of the TCP about the pads' normal that turns the
terminal onto the TCP's −x axis, the axis the insertion will align with the hole.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from wiring_bt.backend import Pose
from wiring_bt.registry import Param

from .base import SkillFailure
from .motion import MotionSkill
from .perception.side_view import admissible, measure_in_gripper
from .perception.terminal_frame import NoTerminal


def correction_about_y(angle_rad: float) -> np.ndarray:
    """(4, 4) TCP-frame rotation about the pads' normal (TCP y) that undoes a tilt m."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    rotation = np.eye(4)
    rotation[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    return rotation


class CorrectPose(MotionSkill):
    """Measure the grasped wire with the side camera; write the TCP correction."""

    NAME = "correct_pose"
    PARAMS = (
        Param("view", "str", "inspection", "the named pose presenting the wire to the side camera"),
        Param("lift_m", "float", 0.05, "lift straight up before going to the view", minimum=0.0),
        Param("max_angle_deg", "float", 20.0, "admissible tilt (thesis §2.6: ±20°)", minimum=0.0, maximum=90.0),
        Param("max_distance_m", "float", 0.05, "admissible protrusion (thesis §2.6: d ≤ 50 mm)", minimum=0.0),
        Param("min_distance_m", "float", 0.02, "shortest protrusion (fingers ±8.7 mm + a terminal)", minimum=0.0),
        Param("out", "key", "tcp_correction", "key written with the TCP-frame correction (Pose)", writes=True),
        Param("out_wire", "key", "wire_in_gripper", "key written with the measured ^{ee}T_w", writes=True),
    )

    def run(
        self,
        view: str,
        lift_m: float,
        max_angle_deg: float,
        max_distance_m: float,
        min_distance_m: float,
        out: str,
        out_wire: str,
    ) -> Iterator[None]:
        from wiring_bt.motion.kinematics import Unreachable

        try:
            if lift_m > 0:
                yield from self.move_by([0.0, 0.0, lift_m], speed_m_s=0.08)
            yield from self.follow(self.motion.move_to_pose(self.resolve_pose(view)))
        except Unreachable as exc:
            raise SkillFailure(f"cannot reach the side camera's view: {exc.reason}") from None
        yield from self.sleep(0.1)
        frame = self.backend.capture("side")
        if frame.is_black:
            raise SkillFailure("the side camera returned a black frame")
        tcp = self.tcp_now()
        try:
            measured = measure_in_gripper(frame, tcp)
        except NoTerminal as exc:
            raise SkillFailure(f"the side camera sees no terminal beyond the fingers ({exc})") from None
        ok, why = admissible(measured, min_distance_m, max_distance_m, math.radians(max_angle_deg))
        self.context.events.emit(
            "correct.measured",
            node_path=self.node_path,
            distance_mm=round(1000 * measured.distance_m, 1),
            angle_deg=round(math.degrees(measured.angle_rad), 1),
            admissible=ok,
        )
        if not ok:
            raise SkillFailure(f"outside the admissible region: {why}")
        # The free end as measured, for path checks: a capsule from the TCP to the measured
        # tip (a bent end reaches off the fingers' line: a 43° C1 bend put W2's tip 23 mm
        # beside it, where a capsule along the line would not look).
        self.motion.hold_wire(measured.distance_m, tip_in_tcp=measured.matrix()[:3, 3])
        self.context.blackboard.set(out_wire, Pose.from_matrix(measured.matrix()))
        self.context.blackboard.set(out, Pose.from_matrix(correction_about_y(measured.angle_rad)))
