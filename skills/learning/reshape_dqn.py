"""The reshaping agent's DQN (thesis §5.5.5, Fig. 5.6): five convolutional layers with
spatial batch normalisation and ReLU between them; input and output of the grid's size
(10 × 16). The input holds the state s_t = 2·M_g + M_g* (eq. 5.1) scaled to [0, 1] and, a
departure from §5.5.5, three channels of what a grasp in each rope cell would do
(:func:`skills.reshape.action_features`): how far the path projection would carry it (in
cell widths, scaled by CARRY_SCALE), whether the cell holds an end of the rope, and
whether its drop would fill a cell of the target only. The output φ_Q holds the Q-value of
grasping in each cell.

Why: the scripted expert's choice depends on which key point goes where, which follows from
the order along the path; s marks neither end, and five 3 × 3 convolutions see 11 × 11
cells of the 10 × 16. ``benchmarks/reshape_inputs.py`` (behaviour
cloning by a net of this shape on synthetic states of the expert as it chose by key points,
2000 trained, 1000 held out, seed 2): the expert's cell from s alone 0.461 (within one cell 0.681), from s and the carry
0.612 (0.835); with 6000 states s alone reached 0.504 (a precursor script). With the
ends and fills channels too, 0.674 (0.859; a precursor script on the same states). The
expert now judges cells by these same features; the DQN trained from it (ade2948) reached
q > 0.9 in < 12 steps in 0.800 of ``benchmarks/reshape.py``'s 30 scenarios, against 0.600
on s alone; retrained at 3fce374 on the arm as it moves now (the lift floor 1 cm), 0.767
(0.967 in < 18); the shipped one, retrained at 5b3c6c7 on the grasp's key-point rules
(never the last key point at an end, the one whose drop fills a missing cell), 0.867
(0.933); with a void step's cell refused (7e4856b; retrained on it, every weight came out
the same), 0.833 (0.933); retrained at c795bbb, the fingers closing at the fine physics step
(a close on the rope's end link no longer wedges and flings it) and refused cells left out
of the argmax (:func:`best_cell`), 0.900 (1.000)."""

from __future__ import annotations

import functools
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import load_state

WEIGHTS = Path(__file__).resolve().parent / "weights" / "reshape_dqn.pt"
CHANNELS = (32, 64, 64, 32)
INPUTS = 4  # s and skills.reshape.FEATURES: carry, ends, fills
CARRY_SCALE = 4.0  # cell widths to the input's unit (the view's width, 16 cells, reads 4)


class ReshapeDQN(nn.Module):
    """(N, 4, 10, 16) inputs (:func:`dqn_input`) -> (N, 10, 16) Q-values; 3×3 convolutions, padding 1."""

    def __init__(self) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        inputs = INPUTS
        for outputs in CHANNELS:
            layers += [nn.Conv2d(inputs, outputs, 3, padding=1), nn.BatchNorm2d(outputs), nn.ReLU(inplace=True)]
            inputs = outputs
        layers.append(nn.Conv2d(inputs, 1, 3, padding=1))  # the fifth: one Q-value per cell
        self.layers = nn.Sequential(*layers)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.layers(inputs)[:, 0]


def dqn_input(s: np.ndarray, features: np.ndarray) -> np.ndarray:
    """(4, 10, 16) float32: s / 3, carry / CARRY_SCALE, ends, fills (``features``: the
    (3, 10, 16) of :func:`skills.reshape.action_features`)."""
    scale = np.array([CARRY_SCALE, 1.0, 1.0], np.float32)[:, None, None]
    return np.concatenate([np.asarray(s, np.float32)[None] / 3.0, np.asarray(features, np.float32) / scale])


def q_values(model: ReshapeDQN, s: np.ndarray, features: np.ndarray) -> np.ndarray:
    """(10, 16) φ_Q for one state and its action features."""
    with torch.no_grad():
        return model(torch.from_numpy(dqn_input(s, features))[None])[0].numpy()


def valid_cells(s: np.ndarray) -> np.ndarray:
    """Cells worth grasping: the rope is there (s ∈ {2, 3}; §5.5.5, void grasps elsewhere)."""
    return np.asarray(s) >= 2


def best_cell(
    model: ReshapeDQN, s: np.ndarray, features: np.ndarray, refused: Iterable[tuple[int, int]] = ()
) -> tuple[int, int]:
    """argmax over valid cells of φ_Q(s, features), the ``refused`` ones left out
    (:func:`skills.reshape.refused_after`). The net reads the state as it is: a refused cell
    is excluded from the argmax, not marked empty in the input, which would show the net no
    rope where the rope lies and turn its choice among the other cells."""
    allowed = valid_cells(s)
    for cell in refused:
        allowed[cell] = False
    q = np.where(allowed, q_values(model, s, features), -np.inf)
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
