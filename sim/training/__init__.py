"""Self-labelled training data from the simulator, and the ``wiring-bt train`` loops.

This package knows scenes and uses the skills' model classes (``skills.learning``: the
networks and their inference, which a robot needs without any simulator); ``skills`` never
imports it. Its trainers register through the ``wiring_bt.skills`` entry point ``sim``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

from wiring_bt.registry import Param, Registry, Trainer


def _lazy(target: str) -> Callable[..., Mapping[str, Any]]:
    """A trainer imported when it runs: torch and the simulator stay out of every start-up."""

    def run(**options: Any) -> Mapping[str, Any]:
        module, name = target.split(":")
        return getattr(importlib.import_module(module), name)(**options)

    return run


def _train_detector(images: int, seed: int, epochs: int, out: str) -> Mapping[str, Any]:
    from pathlib import Path

    from .train_detector import train_detector

    return train_detector(images=images, seed=seed, epochs=epochs or None, out=Path(out) if out else None)


TRAINERS = (
    Trainer(
        "detector",
        "self-labelled hand-camera images -> the LOOP terminal detector (thesis §2.5.1, ch. 3)",
        _train_detector,
        (
            Param(
                "images",
                "int",
                3000,
                "self-labelled images to generate (20 a scene; one scene held out at least)",
                minimum=21,
            ),
            Param("seed", "int", 0, "seed of the scenes and of training", minimum=0),
            Param("epochs", "int", 0, "training epochs (0: the default schedule)", minimum=0),
            Param("out", "str", "", "weights file (default: the shipped skills/learning/weights/detector.pt)"),
        ),
        origin="sim",
    ),
    Trainer(
        "grasp-classifier",
        "self-labelled simulated grasps -> the 16-8-2 MLP on the taxels and the fingers' opening (thesis §2.5.3)",
        _lazy("sim.training.train_grasp:train_grasp_classifier"),
        (
            Param("grasps", "int", 480, "grasps to collect (a quarter held out)", minimum=8),
            Param("seed", "int", 0, "seed of the worlds and of training", minimum=0),
            Param("epochs", "int", 600, "training epochs", minimum=1),
            Param("out", "str", "", "weights file (default: the shipped grasp_classifier.pt)"),
            Param("workers", "int", 2, "processes collecting grasps", minimum=1),
        ),
        origin="sim",
    ),
    Trainer(
        "force-regressor",
        "simulated presses on a board -> the tactile-force RNN (2 LSTM x 100, 16-8-4) and an ANN baseline (§4.3), "
        "and the collision regressor open-loop insertion watches (§2.5.5)",
        _lazy("sim.training.train_force:train_force_regressor"),
        (
            Param("grasps", "int", 30, "grasps to press with (thesis §4.3.1: 30; a fifth held out)", minimum=5),
            Param("seed", "int", 0, "seed of the worlds and of training", minimum=0),
            Param("epochs", "int", 60, "training epochs of each network", minimum=1),
            Param(
                "out",
                "str",
                "",
                "RNN weights file (default: the shipped force_rnn.pt; the ANN and the collision MLP beside it)",
            ),
            Param("workers", "int", 2, "processes collecting presses", minimum=1),
        ),
        origin="sim",
    ),
    Trainer(
        "rope-segmenter",
        "self-labelled randomised top-camera renders -> the rope U-Net whose mask reshaping reads (ch. 5-6)",
        _lazy("sim.training.train_rope:train_rope_segmenter"),
        (
            Param("renders", "int", 400, "renders to make (a quarter held out)", minimum=8),
            Param("seed", "int", 0, "seed of the scenes and of training", minimum=0),
            Param("steps", "int", 1500, "training steps (batches of 16 crops)", minimum=1),
            Param("out", "str", "", "weights file (default: the shipped rope_segmenter.pt)"),
            Param("workers", "int", 2, "processes rendering", minimum=1),
        ),
        origin="sim",
    ),
    Trainer(
        "reshape-dqn",
        "pick-and-drops in the simulated reshape cell -> the DQN that picks the grasp cell (thesis §5.5.6)",
        _lazy("sim.training.train_reshape:train_reshape_dqn"),
        (
            Param("demonstrations", "int", 400, "transitions the scripted expert demonstrates first", minimum=0),
            Param("autonomous", "int", 100, "transitions of autonomous (epsilon-greedy) exploration", minimum=0),
            Param("seed", "int", 0, "seed of the worlds and of training", minimum=0),
            Param("out", "str", "", "weights file (default: the shipped reshape_dqn.pt)"),
            Param("workers", "int", 2, "worlds run side by side, one process each", minimum=1),
            Param("pretrain_updates", "int", 0, "updates on the demonstrations alone before the agent acts", minimum=0),
        ),
        origin="sim",
    ),
)


def register(registry: Registry) -> None:
    """Register the trainers (called through the entry point)."""
    for trainer in TRAINERS:
        registry.register_trainer(trainer)
