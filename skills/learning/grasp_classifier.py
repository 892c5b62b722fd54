"""The grasp classifier of thesis §2.5.3: an MLP from the 4×4 tactile frame to good/bad.

Hidden layers of 16, 8 and 2 neurons (thesis §2.5.3), then two logits (bad, good). Trained
on self-labelled simulated grasps: the label ĥ is whether the side camera sees the terminal
inside the admissible region (:mod:`sim.training.grasp_data`).

A departure from the thesis: besides the 16 taxels the MLP reads how much wider than the
wire's insulation the fingers stopped (the gripper's encoders against the wire's nominal
diameter). A flat 16 mm pad cannot tell a grasp on the 18 mm ferrule from one on the
insulation: both load a straight line across it (the 16-input classifier let short grasps
through, held-out bad-grasp recall 0.72 at precision 1.0). The ferrule is 0.5-0.6 mm
thicker than the insulation: over 460 simulated grasps the fingers stopped 0.35-0.62 mm
wider than the insulation with a pad on the ferrule, -0.19 to +0.03 mm on the insulation
alone (the pads and the wire overlap a little under the grip).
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
# The opening's excess over the insulation enters in mm: about 0 on the insulation, 0.35 and
# more with a pad on the ferrule.
EXCESS_SCALE_M = 0.001
INPUTS = 17  # 16 taxels, the opening's excess


def features(taxels_n: np.ndarray, excess_m: np.ndarray | float) -> np.ndarray:
    """(N, 17) classifier inputs from (16,) or (N, 16) taxel frames and the opening's
    excess(es) over the wire's insulation diameter, m."""
    taxels = np.atleast_2d(np.asarray(taxels_n, dtype=np.float32))
    excess = np.broadcast_to(np.asarray(excess_m, dtype=np.float32).reshape(-1), (len(taxels),))
    if taxels.shape[1] != 16 or not np.all(np.isfinite(excess)):
        raise ValueError(f"grasp classifier: need 16 taxels and a finite opening, got {taxels.shape}, {excess}")
    return np.column_stack([taxels, excess])


class GraspClassifier(nn.Module):
    """16 taxels and the opening's excess -> 16 -> 8 -> 2 -> (bad, good) logits; tanh units
    (a 2-unit ReLU layer dies easily on 200 samples)."""

    def __init__(self) -> None:
        super().__init__()
        self.layers = nn.Sequential(
            nn.Linear(INPUTS, 16),
            nn.Tanh(),
            nn.Linear(16, 8),
            nn.Tanh(),
            nn.Linear(8, 2),
            nn.Tanh(),
            nn.Linear(2, 2),
        )

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        """(N, 17) :func:`features` -> (N, 2) logits."""
        taxels = inputs[:, :16] / TAXEL_SCALE_N
        excess = inputs[:, 16:] / EXCESS_SCALE_M
        return self.layers(torch.cat([taxels, excess], dim=1))


def good_probability(model: GraspClassifier, taxels_n: np.ndarray, excess_m: np.ndarray | float) -> np.ndarray:
    """P(good grasp) for (16,) or (N, 16) taxel frames and how much wider than the wire's
    insulation the fingers stopped, m."""
    with torch.no_grad():
        logits = model(torch.from_numpy(features(taxels_n, excess_m)))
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
