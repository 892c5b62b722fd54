"""Loading shipped weights: one place that says which command makes a missing file."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import torch
from torch import nn

Model = TypeVar("Model", bound=nn.Module)


def load_state(model: Model, source: Path, trainer: str) -> Model:
    """``model`` with the state dict saved at ``source``, on CPU, in eval mode.

    Raises:
        FileNotFoundError: no file there, naming ``wiring-bt train <trainer>``.
    """
    if not source.exists():
        raise FileNotFoundError(f"no {trainer} weights at {source}: run `wiring-bt train {trainer}`")
    model.load_state_dict(torch.load(source, map_location="cpu", weights_only=True))
    model.eval()
    return model
