"""The wiring know-how: one module per skill, each a :class:`skills.base.Skill`.

Installed through the entry point ``wiring_bt.skills`` -> :func:`register`. Skills reach
the robot only through the Backend protocol and the motion layer, never through ``sim``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

from wiring_bt.registry import Param, Registry, Trainer

from .base import Skill, SkillFailure
from .correct_pose import CorrectPose
from .detect_terminal import DetectTerminal
from .grasp import GraspWire, VerifyGrasp
from .motion import MOTION_SKILLS

__all__ = ["SKILLS", "Skill", "SkillFailure", "register"]

# Skill classes in the order `wiring-bt skills` lists them.
SKILLS: tuple[type[Skill], ...] = (*MOTION_SKILLS, DetectTerminal, GraspWire, VerifyGrasp, CorrectPose)


def _lazy(target: str) -> Callable[..., Mapping[str, Any]]:
    """A trainer imported when it runs: torch and the simulator stay out of every start-up."""

    def run(**options: Any) -> Mapping[str, Any]:
        module, name = target.split(":")
        return getattr(importlib.import_module(module), name)(**options)

    return run


def _train_detector(images: int, seed: int, epochs: int, out: str) -> Mapping[str, Any]:
    from pathlib import Path

    from .learning.train_detector import train_detector

    return train_detector(images=images, seed=seed, epochs=epochs or None, out=Path(out) if out else None)


TRAINERS = (
    Trainer(
        "detector",
        "self-labelled hand-camera images -> the LOOP terminal detector (thesis §2.5.1, ch. 3)",
        _train_detector,
        (
            Param("images", "int", 3000, "self-labelled images to generate", minimum=20),
            Param("seed", "int", 0, "seed of the scenes and of training", minimum=0),
            Param("epochs", "int", 0, "training epochs (0: the default schedule)", minimum=0),
            Param("out", "str", "", "weights file (default: the shipped skills/learning/weights/detector.pt)"),
        ),
        origin="skills",
    ),
    Trainer(
        "grasp-classifier",
        "self-labelled simulated grasps -> the 16-8-2 tactile MLP (thesis §2.5.3)",
        _lazy("skills.learning.train_grasp:train_grasp_classifier"),
        (
            Param("grasps", "int", 480, "grasps to collect (a quarter held out)", minimum=8),
            Param("seed", "int", 0, "seed of the worlds and of training", minimum=0),
            Param("epochs", "int", 600, "training epochs", minimum=1),
            Param("out", "str", "", "weights file (default: the shipped grasp_classifier.pt)"),
            Param("workers", "int", 2, "processes collecting grasps", minimum=1),
        ),
        origin="skills",
    ),
)


def register(registry: Registry) -> None:
    """Register every skill and trainer of this package (called through the entry point)."""
    for skill in SKILLS:
        registry.register(skill.node_type(origin="skills"))
    for trainer in TRAINERS:
        registry.register_trainer(trainer)
