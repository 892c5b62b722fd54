"""Loading shipped weights: one place that says which command makes a missing file, and
one thread count for inference."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import torch
from torch import nn

Model = TypeVar("Model", bound=nn.Module)

# torch's CPU kernels split their reductions by the intra-op thread count, so the numbers a
# model gives (and from there a run's path) would depend on the machine's cores, or on a
# Ray worker's OMP_NUM_THREADS=1: measured, switchgear seed 5 failed at the side camera with
# torch's default 2 threads and went on to insertion with 1. One thread everywhere keeps a
# seed's run the same on any machine, and suits campaigns (one episode per core).
INFERENCE_THREADS = 1


def fix_inference_threads() -> None:
    """Run torch on :data:`INFERENCE_THREADS` intra-op threads from now on (the training
    commands set their own and put it back)."""
    if torch.get_num_threads() != INFERENCE_THREADS:
        torch.set_num_threads(INFERENCE_THREADS)


def load_state(model: Model, source: Path, trainer: str) -> Model:
    """``model`` with the state dict saved at ``source``, on CPU, in eval mode (torch on
    :data:`INFERENCE_THREADS` threads).

    Raises:
        FileNotFoundError: no file there, naming ``wiring-bt train <trainer>``.
    """
    if not source.exists():
        raise FileNotFoundError(f"no {trainer} weights at {source}: run `wiring-bt train {trainer}`")
    fix_inference_threads()
    model.load_state_dict(torch.load(source, map_location="cpu", weights_only=True))
    model.eval()
    return model
