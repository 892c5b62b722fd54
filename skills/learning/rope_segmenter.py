"""The rope segmenter (thesis ch. 6 in spirit, for the mask of §5.5.2): a small U-Net from
the top camera's RGB to a per-pixel rope probability.

Trained on self-labelled randomised renders (:mod:`sim.training.train_rope`: textured and
cluttered tables, random light, the rope's colour varied; the simulator's segmentation
buffer is the label, as a chroma key is in §6.3). Fully convolutional: trained on crops,
run on whole frames whose sides are multiples of 4.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .checkpoint import load_state

WEIGHTS = Path(__file__).resolve().parent / "weights" / "rope_segmenter.pt"


def _block(inputs: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(inputs, outputs, 3, padding=1),
        nn.BatchNorm2d(outputs),
        nn.ReLU(inplace=True),
        nn.Conv2d(outputs, outputs, 3, padding=1),
        nn.BatchNorm2d(outputs),
        nn.ReLU(inplace=True),
    )


class RopeSegmenter(nn.Module):
    """RGB (N, 3, H, W) uint8-scaled floats in [0, 1] -> rope logits (N, 1, H, W).

    Two down-steps (16, 32, 64 channels) and two up-steps with skip connections: a
    receptive field of ~70 px, enough to tell a 3-px rope from a flat strip of tape by its
    shading across the width and along its length."""

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        self.down1 = _block(3, width)
        self.down2 = _block(width, 2 * width)
        self.bottom = _block(2 * width, 4 * width)
        self.up2 = nn.ConvTranspose2d(4 * width, 2 * width, 2, stride=2)
        self.merge2 = _block(4 * width, 2 * width)
        self.up1 = nn.ConvTranspose2d(2 * width, width, 2, stride=2)
        self.merge1 = _block(2 * width, width)
        self.out = nn.Conv2d(width, 1, 1)
        self.pool = nn.MaxPool2d(2)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        a = self.down1(image)
        b = self.down2(self.pool(a))
        c = self.bottom(self.pool(b))
        b = self.merge2(torch.cat([self.up2(c), b], dim=1))
        a = self.merge1(torch.cat([self.up1(b), a], dim=1))
        return self.out(a)


def to_tensor(images_rgb: np.ndarray) -> torch.Tensor:
    """(H, W, 3) or (N, H, W, 3) uint8 -> (N, 3, H, W) float in [0, 1]."""
    batch = np.asarray(images_rgb)
    if batch.ndim == 3:
        batch = batch[None]
    return torch.from_numpy(np.ascontiguousarray(batch.transpose(0, 3, 1, 2))).float() / 255.0


def rope_probability(model: RopeSegmenter, image_rgb: np.ndarray) -> np.ndarray:
    """(H, W) P(rope) for one RGB frame (H and W multiples of 4)."""
    h, w = image_rgb.shape[:2]
    if h % 4 or w % 4:
        raise ValueError(f"rope segmenter: image {w}x{h}: width and height must be multiples of 4")
    with torch.no_grad():
        return torch.sigmoid(model(to_tensor(image_rgb)))[0, 0].numpy()


def rope_mask(model: RopeSegmenter, image_rgb: np.ndarray, threshold: float = 0.5) -> np.ndarray:
    """(H, W) bool rope mask."""
    return rope_probability(model, image_rgb) >= threshold


def iou(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    union = np.count_nonzero(predicted | truth)
    return float(np.count_nonzero(predicted & truth)) / union if union else 1.0


def save_segmenter(model: RopeSegmenter, path: Path, metrics: dict | None = None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), path)
    if metrics is not None:
        path.with_suffix(".json").write_text(json.dumps(metrics, indent=2) + "\n")


@functools.lru_cache(maxsize=2)
def load_segmenter(path: str | None = None) -> RopeSegmenter:
    """The segmenter from ``path`` (default: the shipped weights), on CPU, in eval mode."""
    return load_state(RopeSegmenter(), Path(path) if path else WEIGHTS, "rope-segmenter")
