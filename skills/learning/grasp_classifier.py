"""The grasp classifier of thesis §2.5.3: an MLP from the 4×4 tactile frame to good/bad.

Hidden layers of 16, 8 and 2 neurons (thesis §2.5.3), then two logits (bad, good). Trained
on self-labelled simulated grasps: the label ĥ is whether the side camera sees the terminal
inside the admissible region (:mod:`sim.training.grasp_data`).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import load_state

WEIGHTS = Path(__file__).resolve().parent / "weights" / "grasp_classifier.pt"
TAXEL_SCALE_N = 3.0  # inputs are taxel loads / 3 N: a 3 N grasp spreads to O(1) values


class GraspClassifier(nn.Module):
    """16 taxels -> 16 -> 8 -> 2 -> (bad, good) logits; tanh units (a 2-unit ReLU layer dies
    easily on 200 samples)."""

    def __init__(self) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            nn.Linear(16, 16),
            nn.Tanh(),
            nn.Linear(16, 8),
            nn.Tanh(),
            nn.Linear(8, 2),
            nn.Tanh(),
            nn.Linear(2, 2),
        )

    def forward(self, taxels_n: torch.Tensor) -> torch.Tensor:
        return self.layers(taxels_n / TAXEL_SCALE_N)


def good_probability(model: GraspClassifier, taxels_n: np.ndarray) -> np.ndarray:
    """P(good grasp) for (16,) or (N, 16) taxel frames."""
    batch = np.atleast_2d(np.asarray(taxels_n, dtype=np.float32))
    with torch.no_grad():
        logits = model(torch.from_numpy(batch))
        return torch.softmax(logits, dim=1)[:, 1].numpy()


def save_classifier(model: GraspClassifier, path: Path, metrics: dict | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    if metrics is not None:
        path.with_suffix(".json").write_text(json.dumps(metrics, indent=2) + "\n")


@functools.lru_cache(maxsize=4)
def load_classifier(path: str | None = None) -> GraspClassifier:
    """The classifier from ``path`` (default: the shipped weights), on CPU, in eval mode."""
    return load_state(GraspClassifier(), Path(path) if path else WEIGHTS, "grasp-classifier")


def trained_threshold(path: str | None = None) -> float:
    """The decision threshold chosen at training time (saved beside the weights), else 0.5."""
    source = (Path(path) if path else WEIGHTS).with_suffix(".json")
    try:
        return float(json.loads(source.read_text())["threshold"])
    except (OSError, KeyError, ValueError):
        return 0.5
