"""The wire-terminal detector: a small single-stage CNN with LOOP orientation classes.

Thesis §2.5.1 detects square regions around wire ends with YOLO and tells good terminals
from bad-crimped ferrules (mAP 0.854); ch. 3 (LOOP) adds the orientation by expanding every
class into 36 10° bins (LOOP_10, mAP 0.99). This is the same idea sized for a CPU: a
YOLO-style grid head at stride 8 over the 320×240 hand-camera image that predicts, per
cell, an objectness, the square's centre within the cell, its side, and the 2 × 36
expanded LOOP classes (:mod:`skills.learning.loop`).

Full resolution, not 160×120: a ferrule seen from 0.35 m is 1-2 px wide, and what tells a
bad crimp from a good one (bare copper colour, short, flared) would be averaged away.

Typical use::

    model = load_detector()  # the shipped weights, CPU, cached
    for detection in detect(model, frame.image_rgb):
        detection.centre_px, detection.side_px, detection.good, detection.angle_rad
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .checkpoint import fix_inference_threads
from .loop import BIN_RAD, CLASS_BAD, CLASS_GOOD, K_BINS, NUM_CLASSES, NUM_EXPANDED, f_u2o

__all__ = [
    "STRIDE",
    "WEIGHTS",
    "Detection",
    "TerminalDetector",
    "decode",
    "detect",
    "detect_batch",
    "load_detector",
    "nms",
    "save_detector",
    "square_iou",
]

WEIGHTS = Path(__file__).resolve().parent / "weights" / "detector.pt"
STRIDE = 8  # px per grid cell: wire ends are ≥ ~30 px apart in the views (5 cm pitch at ≤ 0.35 m)
# Head channels: objectness, centre offset (u, v), log side, then the C' = k C LOOP classes.
HEAD_CHANNELS = 4 + NUM_EXPANDED
# A cell's predicted centre lies in (-0.5, 1.5) cells of its corner (as YOLOv5): each object is
# assigned to the cell holding its centre and the two nearest neighbours, so that one of
# three cells can always reach it.
OFFSET_RANGE = (-0.5, 1.5)
MIN_SIDE_PX, MAX_SIDE_PX = 4.0, 160.0  # clamp of the decoded side, px (labels span 12-80)
NMS_IOU = 0.4  # wire ends are ≥ ~30 px apart, so their squares overlap less than this
PRIOR_PROBABILITY = 0.01  # initial objectness: most cells hold nothing (RetinaNet's prior)
DEFAULT_WIDTHS = (16, 24, 48, 64)


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected wire end.

    Attributes:
        centre_px: (2,) square centre (u right, v down), px.
        side_px: square side, px.
        good: a terminal (True) or a bad-crimped ferrule (False).
        angle_rad: image angle of the ferrule, root → tip, [0, 2π) (LOOP, thesis eq. 3.1).
        score: objectness × class probability, in [0, 1].
    """

    centre_px: np.ndarray
    side_px: float
    good: bool
    angle_rad: float
    score: float

    @property
    def class_index(self) -> int:
        """LOOP's object class c (0 terminal, 1 bad-crimped)."""
        return CLASS_GOOD if self.good else CLASS_BAD


def _conv(inputs: int, outputs: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(inputs, outputs, 3, stride, 1, bias=False), nn.BatchNorm2d(outputs), nn.ReLU(inplace=True)
    )


class TerminalDetector(nn.Module):
    """Stride-8 grid detector with a stride-16 context branch (≈ 0.2 M parameters).

    Args:
        widths: channels at strides 2, 4, 8 and 16.

    Input: (B, 3, H, W) uint8 or float 0-255 RGB, H and W multiples of 8 (320×240 here).
    Output: (B, :data:`HEAD_CHANNELS`, H/8, W/8) raw logits, see :func:`decode`.
    """

    def __init__(self, widths: tuple[int, int, int, int] = DEFAULT_WIDTHS):
        super().__init__()
        w2, w4, w8, w16 = widths
        self.widths = tuple(widths)
        self.features = nn.Sequential(
            _conv(3, w2, 2), _conv(w2, w4, 2), _conv(w4, w4), _conv(w4, w8, 2), _conv(w8, w8), _conv(w8, w8)
        )
        # Stride 16 sees ~120 px around a cell: the rack edge and the wire behind the ferrule.
        self.context = nn.Sequential(_conv(w8, w16, 2), _conv(w16, w16), _conv(w16, w16))
        self.head = nn.Sequential(_conv(w8 + w16, w8), nn.Conv2d(w8, HEAD_CHANNELS, 1))
        with torch.no_grad():
            self.head[-1].bias.zero_()
            self.head[-1].bias[0] = -math.log((1 - PRIOR_PROBABILITY) / PRIOR_PROBABILITY)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.float() / 255.0 - 0.5
        fine = self.features(x)
        coarse = F.interpolate(self.context(fine), size=fine.shape[-2:], mode="nearest")
        return self.head(torch.cat([fine, coarse], dim=1))


def square_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of axis-aligned squares.

    Args:
        a: (N, 3) squares (centre u, centre v, side), px.
        b: (M, 3) squares.

    Returns:
        (N, M) intersection over union.
    """
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    b = np.asarray(b, dtype=float).reshape(-1, 3)
    half_a, half_b = a[:, None, 2] / 2, b[None, :, 2] / 2
    overlap = [
        np.clip(
            np.minimum(a[:, None, k] + half_a, b[None, :, k] + half_b)
            - np.maximum(a[:, None, k] - half_a, b[None, :, k] - half_b),
            0.0,
            None,
        )
        for k in (0, 1)
    ]
    intersection = overlap[0] * overlap[1]
    union = a[:, None, 2] ** 2 + b[None, :, 2] ** 2 - intersection
    return intersection / np.maximum(union, 1e-9)


def nms(squares: np.ndarray, scores: np.ndarray, iou_threshold: float = NMS_IOU) -> np.ndarray:
    """Greedy non-maximum suppression, class-agnostic (a wire end has one class).

    Args:
        squares: (N, 3) (centre u, centre v, side), px.
        scores: (N,).
        iou_threshold: a square overlapping a kept, higher-scored one more than this is dropped.

    Returns:
        Indices of the kept squares, by descending score.
    """
    order = np.argsort(-np.asarray(scores), kind="stable")
    iou = square_iou(squares, squares)
    keep: list[int] = []
    suppressed = np.zeros(len(order), dtype=bool)
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        suppressed |= iou[i] > iou_threshold
    return np.array(keep, dtype=np.int64)


def _refined_angle(bin_probabilities: np.ndarray, best_bin: int) -> float:
    """The circular mean of the best bin's centre and its two neighbours, weighted by their
    probabilities: sub-bin resolution from the spread of a 10° classification (an
    object near a bin edge splits its probability between the two bins)."""
    bins = (best_bin + np.arange(-1, 2)) % K_BINS
    weights = bin_probabilities[bins]
    _, centres = f_u2o(bins, BIN_RAD)
    angle = math.atan2(float(weights @ np.sin(centres)), float(weights @ np.cos(centres)))
    return angle % (2.0 * math.pi)


def decode(
    raw: torch.Tensor,
    score_threshold: float = 0.5,
    nms_iou: float = NMS_IOU,
    max_detections: int = 50,
    refine_angle: bool = True,
) -> list[list[Detection]]:
    """Detections from the head's output.

    Per cell: score = σ(objectness) × P(class), with P(class) the LOOP softmax summed over
    the class's 36 bins, so that an angle split between two bins does not weaken the class;
    the angle is that class's most probable bin (eq. 3.3, bin centre), refined between its
    neighbours when ``refine_angle``.

    Args:
        raw: (B, HEAD_CHANNELS, h, w) output of :class:`TerminalDetector`.
        score_threshold: keep detections scoring at least this.
        nms_iou: see :func:`nms`.
        max_detections: per image, best first.
        refine_angle: sub-bin angle (else the bin centre of eq. 3.3).

    Returns:
        Per image, detections by descending score.
    """
    raw = raw.detach().float()
    batch, _, height, width = raw.shape
    objectness = torch.sigmoid(raw[:, 0])
    low, high = OFFSET_RANGE
    offset = low + (high - low) * torch.sigmoid(raw[:, 1:3])
    side = (STRIDE * torch.exp(raw[:, 3])).clamp(MIN_SIDE_PX, MAX_SIDE_PX)
    probabilities = torch.softmax(raw[:, 4:], dim=1).reshape(batch, NUM_CLASSES, K_BINS, height, width)
    class_probability = probabilities.sum(dim=2)  # (B, C, h, w)
    best_class_probability, best_class = class_probability.max(dim=1)
    scores = objectness * best_class_probability
    grid_v, grid_u = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    results = []
    for b in range(batch):
        cells = torch.nonzero(scores[b] >= score_threshold)
        if len(cells) == 0:
            results.append([])
            continue
        v, u = cells[:, 0], cells[:, 1]
        # Cell (u, v) covers pixel-centre coordinates [8u - 0.5, 8u + 7.5): see the labels.
        centre_u = STRIDE * (grid_u[v, u] + offset[b, 0, v, u]) - 0.5
        centre_v = STRIDE * (grid_v[v, u] + offset[b, 1, v, u]) - 0.5
        squares = torch.stack([centre_u, centre_v, side[b, v, u]], dim=1).numpy().astype(float)
        cell_scores = scores[b, v, u].numpy().astype(float)
        keep = nms(squares, cell_scores, nms_iou)[:max_detections]
        detections = []
        for i in keep:
            cls = int(best_class[b, v[i], u[i]])
            bin_probabilities = probabilities[b, cls, :, v[i], u[i]].numpy().astype(float)
            best_bin = int(np.argmax(bin_probabilities))
            if refine_angle:
                angle = _refined_angle(bin_probabilities, best_bin)
            else:
                _, angle = f_u2o(cls * K_BINS + best_bin, BIN_RAD)  # ĉ = c k + bin (eq. 3.2)
            detections.append(
                Detection(
                    centre_px=squares[i, :2].copy(),
                    side_px=float(squares[i, 2]),
                    good=cls == CLASS_GOOD,
                    angle_rad=float(angle),
                    score=float(cell_scores[i]),
                )
            )
        results.append(detections)
    return results


def _as_batch(images_rgb: np.ndarray) -> torch.Tensor:
    images = np.asarray(images_rgb)
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"expected (N, H, W, 3) uint8 images, got {images.shape} {images.dtype}")
    if images.shape[1] % STRIDE or images.shape[2] % STRIDE:
        raise ValueError(f"image size {images.shape[2]}×{images.shape[1]} is not a multiple of {STRIDE} px")
    return torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2)))


def detect_batch(
    model: TerminalDetector,
    images_rgb: np.ndarray,
    score_threshold: float = 0.5,
    batch_size: int = 16,
    refine_angle: bool = True,
) -> list[list[Detection]]:
    """:func:`detect` for (N, H, W, 3) uint8 images, in batches (evaluation, benchmarks)."""
    was_training = model.training
    model.eval()
    results: list[list[Detection]] = []
    try:
        with torch.inference_mode():
            for start in range(0, len(images_rgb), batch_size):
                raw = model(_as_batch(images_rgb[start : start + batch_size]))
                results.extend(decode(raw, score_threshold, refine_angle=refine_angle))
    finally:
        model.train(was_training)
    return results


def detect(model: TerminalDetector, image_rgb: np.ndarray, score_threshold: float = 0.5) -> list[Detection]:
    """The wire ends in one hand-camera image.

    Args:
        model: e.g. :func:`load_detector`'s.
        image_rgb: (H, W, 3) uint8, H and W multiples of 8 (the hand camera's 240×320).
        score_threshold: minimum score.

    Returns:
        Detections after non-maximum suppression, by descending score.

    Raises:
        ValueError: not an (H, W, 3) uint8 image of a size the grid divides.
    """
    image = np.asarray(image_rgb)
    if image.ndim != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got shape {image.shape}")
    return detect_batch(model, image[None], score_threshold)[0]


def save_detector(model: TerminalDetector, path: Path, metadata: dict[str, Any] | None = None) -> None:
    """Write the weights (float32 state dict) with what rebuilds the network."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "widths": list(model.widths),
            "stride": STRIDE,
            "bin_rad": BIN_RAD,
            "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
            "metadata": dict(metadata or {}),
        },
        path,
    )


@functools.lru_cache(maxsize=4)
def _load_cached(path: str) -> TerminalDetector:
    fix_inference_threads()
    checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    if checkpoint.get("stride") != STRIDE or not math.isclose(checkpoint.get("bin_rad", 0.0), BIN_RAD):
        raise ValueError(
            f"{path}: weights for stride {checkpoint.get('stride')} and bins of "
            f"{checkpoint.get('bin_rad')} rad; this code has stride {STRIDE} and {BIN_RAD} rad"
        )
    model = TerminalDetector(tuple(checkpoint["widths"]))
    model.load_state_dict(checkpoint["state_dict"])
    model.eval()
    return model


def load_detector(path: Path | None = None) -> TerminalDetector:
    """The detector from ``path`` (default: the shipped :data:`WEIGHTS`), on the CPU, in eval mode.

    Cached per path: every caller shares one model, so do not train the returned one.

    Raises:
        FileNotFoundError: no such weights file.
        ValueError: the weights were trained for another stride or LOOP bin width.
    """
    resolved = Path(path or WEIGHTS).resolve()
    if not resolved.exists():
        raise FileNotFoundError(f"no detector weights at {resolved} (train: wiring-bt train detector)")
    return _load_cached(str(resolved))
