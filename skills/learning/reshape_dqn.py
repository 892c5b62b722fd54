"""The reshaping agent's DQN (thesis §5.5.5, Fig. 5.6): five convolutional layers with
spatial batch normalisation and ReLU between them; input and output of the grid's size
(10 × 16). The input is the state s_t = 2·M_g + M_g* (eq. 5.1) scaled to [0, 1]; the output
φ_Q(s_t) holds the Q-value of grasping in each cell."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import load_state

WEIGHTS = Path(__file__).resolve().parent / "weights" / "reshape_dqn.pt"
CHANNELS = (32, 64, 64, 32)


class ReshapeDQN(nn.Module):
    """(N, 1, 10, 16) states -> (N, 10, 16) Q-values; 3×3 convolutions, padding 1."""

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        inputs = 1
        for outputs in CHANNELS:
            layers += [nn.Conv2d(inputs, outputs, 3, padding=1), nn.BatchNorm2d(outputs), nn.ReLU(inplace=True)]
            inputs = outputs
        layers.append(nn.Conv2d(inputs, 1, 3, padding=1))  # the fifth: one Q-value per cell
        self.layers = nn.Sequential(*layers)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.layers(states / 3.0)[:, 0]


def q_values(model: ReshapeDQN, s: np.ndarray) -> np.ndarray:
    """(10, 16) φ_Q(s) for one state."""
    with torch.no_grad():
        return model(torch.from_numpy(np.asarray(s, dtype=np.float32))[None, None])[0].numpy()


def valid_cells(s: np.ndarray) -> np.ndarray:
    """Cells worth grasping: the rope is there (s ∈ {2, 3}; §5.5.5, void grasps elsewhere)."""
    return np.asarray(s) >= 2


def best_cell(model: ReshapeDQN, s: np.ndarray) -> tuple[int, int]:
    """argmax over valid cells of φ_Q(s)."""
    q = np.where(valid_cells(s), q_values(model, s), -np.inf)
    i, j = np.unravel_index(int(np.argmax(q)), q.shape)
    return int(i), int(j)


def save_dqn(model: ReshapeDQN, path: Path, metrics: dict | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    if metrics is not None:
        path.with_suffix(".json").write_text(json.dumps(metrics, indent=2) + "\n")


@functools.lru_cache(maxsize=2)
def load_dqn(path: str | None = None) -> ReshapeDQN:
    """The DQN from ``path`` (default: the shipped weights), on CPU, in eval mode."""
    return load_state(ReshapeDQN(), Path(path) if path else WEIGHTS, "reshape-dqn")
