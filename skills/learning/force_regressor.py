"""Tactile-force regression (thesis §4.3.2): 16 taxels -> the force on the grasped wire.

The RNN: a window of 5 tactile frames (25 ms apart) through 2 LSTM layers of 100 cells, then
dense layers of 16, 8 and 4 tanh units, then the 3 force components in the tool frame. The
ANN baseline: one frame through one hidden layer of 16 tanh units. The force the controller
reads is the RNN's, cut per axis by a threshold (:func:`thresholded`: zero below it).
Trained on simulated presses (:mod:`sim.training.train_force`).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import load_state

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
RNN_WEIGHTS = WEIGHTS_DIR / "force_rnn.pt"
ANN_WEIGHTS = WEIGHTS_DIR / "force_ann.pt"
COLLISION_WEIGHTS = WEIGHTS_DIR / "collision_mlp.pt"
WINDOW = 5  # frames per prediction (thesis §4.3.2)
TAXEL_SCALE_N = 0.3  # inputs are taxel loads / 0.3 N: a press of a few newtons spreads to O(1)


class ForceRNN(nn.Module):
    """(batch, 5, 16) taxel windows -> (batch, 3) force, N."""

    def __init__(self) -> None:
        super().__init__()
        self.lstm = nn.LSTM(16, 100, num_layers=2, batch_first=True)
        self.head = nn.Sequential(
            nn.Linear(100, 16), nn.Tanh(), nn.Linear(16, 8), nn.Tanh(), nn.Linear(8, 4), nn.Tanh(), nn.Linear(4, 3)
        )

    def forward(self, windows_n: torch.Tensor) -> torch.Tensor:
        out, _ = self.lstm(windows_n / TAXEL_SCALE_N)
        return self.head(out[:, -1])


class ForceANN(nn.Module):
    """(batch, 16) one taxel frame -> (batch, 3) force, N."""

    def __init__(self) -> None:
        super().__init__()
        self.layers = nn.Sequential(nn.Linear(16, 16), nn.Tanh(), nn.Linear(16, 3))

    def forward(self, taxels_n: torch.Tensor) -> torch.Tensor:
        return self.layers(taxels_n / TAXEL_SCALE_N)


class CollisionMLP(nn.Module):
    """(batch, 16) one taxel frame -> (batch, 1) the magnitude of the force on the wire, N:
    the open-loop insertion's collision monitor (thesis §2.5.5)."""

    def __init__(self) -> None:
        super().__init__()
        self.layers = nn.Sequential(nn.Linear(16, 32), nn.Tanh(), nn.Linear(32, 16), nn.Tanh(), nn.Linear(16, 1))

    def forward(self, taxels_n: torch.Tensor) -> torch.Tensor:
        return self.layers(taxels_n / TAXEL_SCALE_N)


def predict(model: nn.Module, inputs_n: np.ndarray) -> np.ndarray:
    """Forces for (N, 5, 16) windows (RNN) or (N, 16) frames (ANN), (N, 3) N."""
    with torch.no_grad():
        return model(torch.as_tensor(np.asarray(inputs_n, dtype=np.float32))).numpy()


def thresholded(force_n: np.ndarray, thresholds_n: np.ndarray) -> np.ndarray:
    """Thesis §4.3.2: each axis is the estimate where it exceeds its threshold, else zero."""
    force_n = np.asarray(force_n, dtype=float)
    return np.where(np.abs(force_n) > thresholds_n, force_n, 0.0)


@functools.lru_cache(maxsize=2)
def load_collision(path: str | None = None) -> CollisionMLP:
    """The shipped collision regressor (or ``path``), trained with the force RNN."""
    return load_state(CollisionMLP(), Path(path) if path else COLLISION_WEIGHTS, "force-regressor")


@functools.lru_cache(maxsize=2)
def load_rnn(path: str | None = None) -> tuple[ForceRNN, np.ndarray]:
    """The shipped RNN (or ``path``) and its per-axis thresholds, N."""
    source = Path(path) if path else RNN_WEIGHTS
    model = load_state(ForceRNN(), source, "force-regressor")
    figures = json.loads(source.with_suffix(".json").read_text())
    return model, np.array(figures["thresholds_n"], dtype=float)


class ForceEstimator:
    """f(t) of thesis §4.3.2 from a stream of tactile frames: the RNN over the last WINDOW
    frames (each new 25 ms frame enters once), thresholded per axis; zero until the first
    window is full (f(t) = 0 for t < 0)."""

    def __init__(self, model: ForceRNN, thresholds_n: np.ndarray):
        self.model, self.thresholds_n = model, np.asarray(thresholds_n, dtype=float)
        self.baseline_n = np.zeros(16)
        self._frames: list[np.ndarray] = []
        self._last_time_s: float | None = None
        self.force_n = np.zeros(3)
        self.raw_n = np.zeros(3)

    @property
    def latest(self) -> np.ndarray:
        """The latest tared frame, (16,) N (zeros before the first)."""
        return self._frames[-1] if self._frames else np.zeros(16, dtype=np.float32)

    def tare(self, frames_n: np.ndarray, time_s: float) -> None:
        """Read from now on only what is added to the load of these frames (their mean: the
        sensor's noise averaged out), as the sensor's own tare does (thesis §4.3.1: reset
        per grasp; ``RobotBackend.reset_tactile_offsets``, which the training presses used):
        what falls below it reads zero. Done here so that the sensor itself is left as the
        next grasp's classifier expects it. ``time_s``: the last tare frame's, which is not
        taken again as a new frame."""
        self.baseline_n = np.mean(np.atleast_2d(np.asarray(frames_n, dtype=float)), axis=0)
        self._last_time_s = time_s

    def feed(self, taxels_n: np.ndarray, time_s: float) -> bool:
        """Take a frame; returns whether it was new (and the estimate updated)."""
        if self._last_time_s is not None and time_s <= self._last_time_s:
            return False
        self._last_time_s = time_s
        tared = np.maximum(np.asarray(taxels_n, dtype=float) - self.baseline_n, 0.0)
        self._frames = [*self._frames[-(WINDOW - 1) :], tared.astype(np.float32)]
        if len(self._frames) == WINDOW:
            self.raw_n = predict(self.model, np.stack(self._frames)[None])[0].astype(float)
            self.force_n = thresholded(self.raw_n, self.thresholds_n)
        return True
