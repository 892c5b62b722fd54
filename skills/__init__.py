"""The wiring know-how: one module per skill, each a :class:`skills.base.Skill`.

Installed through the entry point ``wiring_bt.skills`` -> :func:`register`. Skills reach
the robot only through the Backend protocol and the motion layer, never through ``sim``.
"""

from __future__ import annotations

from wiring_bt.registry import Registry

from .base import Skill, SkillFailure
from .correct_pose import CorrectPose
from .detect_terminal import DetectTerminal
from .grasp import GraspWire, PlaceWire, VerifyGrasp
from .insert import InsertWire, VerifyConnection
from .motion import MOTION_SKILLS
from .reshape import ReshapeRope

__all__ = ["SKILLS", "Skill", "SkillFailure", "register"]

# Skill classes in the order `wiring-bt skills` lists them.
SKILLS: tuple[type[Skill], ...] = (
    *MOTION_SKILLS,
    DetectTerminal,
    GraspWire,
    VerifyGrasp,
    CorrectPose,
    InsertWire,
    VerifyConnection,
    PlaceWire,
    ReshapeRope,
)


def register(registry: Registry) -> None:
    """Register every skill of this package (called through the entry point)."""
    for skill in SKILLS:
        registry.register(skill.node_type(origin="skills"))
