"""Train and evaluate the terminal detector on self-labelled simulated views (thesis §2.5.1, ch. 3).

The default run (``wiring-bt train detector``) produces the shipped
``weights/detector.pt`` and its metrics ``weights/detector.json``: 3000 self-labelled images
of 150 randomised scenes, the last 15 % of the scenes (other scene seeds) held out, trained
deterministically on the CPU (fixed seeds and thread count, deterministic algorithms), and
scored on the held-out images with VOC mAP@0.5 (thesis Fig. 2.7b / Table 3.1) and the mean
angle error of the matched detections.

Training runs on random crops of the 320×240 images: the network is fully convolutional,
and a crop costs a fraction of the full image, so the same minutes buy several times more
optimiser steps; evaluation uses the full images.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from skills.learning.detector import (
    OFFSET_RANGE,
    STRIDE,
    WEIGHTS,
    TerminalDetector,
    detect_batch,
    save_detector,
    square_iou,
)
from skills.learning.loop import CLASS_NAMES, NUM_CLASSES, f_o2u

from .detector_data import VIEWS_PER_EPISODE, DetectorDataset, load_or_generate

__all__ = ["detection_loss", "evaluate_detector", "fit", "train_detector"]

HELD_OUT_SHARE = 0.15  # of the episodes (scenes), held out for evaluation
TRAIN_THREADS = 2  # fixed: CPU reductions, hence the weights, may differ with the thread count
CROP_WH = (192, 144)  # training crop, px (multiples of the stride-16 branch)
BATCH_SIZE = 32
LEARNING_RATE = 3e-3  # AdamW peak, one-cycle (cosine) schedule
WEIGHT_DECAY = 5e-4
# Over the training images, one crop each per epoch. Held out, 16 epochs give mAP@0.5 0.994 and
# a 2.5° angle error (weights/detector.json; 10 epochs gave 0.985). The whole default run takes
# 6.0 min on 2 free cores (≈ 0.17 s per step of 32 crops) and took 12.7 min when other jobs
# shared the cores: more epochs would not fit the 15 min budget then.
DEFAULT_EPOCHS = 16
# Loss weights: objectness, box (offset + log side), LOOP class; per positive cell.
BOX_WEIGHT = 2.0
CLASS_WEIGHT = 1.0
# Augmentation (thesis §3.4.1 relies on domain randomisation; this adds photometric jitter).
BRIGHTNESS = 25.0  # ± offset, 0-255 scale
CONTRAST = (0.75, 1.25)  # gain about the image mean
IOU_MATCH = 0.5  # a detection is a hit at IoU ≥ 0.5 with the same class (VOC, mAP@0.5)
EVAL_SCORE_FLOOR = 0.05  # detections below this do not enter the precision-recall curves
OPERATING_SCORE = 0.5  # detect()'s default threshold: recall, precision and angle error there


# -- targets and loss ---------------------------------------------------------------------


def _build_targets(labels: list[np.ndarray], grid_hw: tuple[int, int]) -> dict[str, torch.Tensor]:
    """Per-cell training targets for a batch.

    Each wire end is assigned to the cell holding its centre and to the neighbour nearest to
    the centre along u and along v (YOLOv5's assignment), so a cell's offset lies in
    :data:`~skills.learning.detector.OFFSET_RANGE`.

    Args:
        labels: per image, (n, 7) label rows (columns ``LABEL_COLUMNS``), crop coordinates.
        grid_hw: (h, w) cells.

    Returns:
        ``positive`` (B, h, w) bool, ``offset`` (B, 2, h, w) cells, ``log_side`` (B, h, w),
        ``expanded`` (B, h, w) int64 LOOP class ĉ (eq. 3.2).
    """
    height, width = grid_hw
    batch = len(labels)
    positive = torch.zeros(batch, height, width, dtype=torch.bool)
    offset = torch.zeros(batch, 2, height, width)
    log_side = torch.zeros(batch, height, width)
    expanded = torch.zeros(batch, height, width, dtype=torch.int64)
    for b, rows in enumerate(labels):
        for _, cx, cy, side, cls, angle, _ in rows:
            # Pixel-centre coordinates: cell (u, v) covers [8u - 0.5, 8u + 7.5) (detector.decode).
            gu, gv = (cx + 0.5) / STRIDE, (cy + 0.5) / STRIDE
            cu, cv = int(gu), int(gv)
            fu, fv = gu - cu, gv - cv
            cells = [(cu, cv), (cu - 1 if fu < 0.5 else cu + 1, cv), (cu, cv - 1 if fv < 0.5 else cv + 1)]
            for u, v in cells:
                if 0 <= u < width and 0 <= v < height:
                    positive[b, v, u] = True
                    offset[b, 0, v, u] = gu - u
                    offset[b, 1, v, u] = gv - v
                    log_side[b, v, u] = math.log(side / STRIDE)
                    expanded[b, v, u] = f_o2u(int(cls), float(angle))
    return {"positive": positive, "offset": offset, "log_side": log_side, "expanded": expanded}


def detection_loss(raw: torch.Tensor, targets: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """The detector's loss, normalised by the number of positive cells.

    Objectness: binary cross-entropy over every cell (plain, so the score stays a calibrated
    probability and :func:`detect`'s 0.5 threshold means what it says). Box: L1 of the
    centre offset (cells) and of log(side / stride). Class: cross-entropy over the 72 LOOP
    expanded classes at positive cells.

    Args:
        raw: (B, HEAD_CHANNELS, h, w) network output.
        targets: :func:`_build_targets`'s.

    Returns:
        (loss, parts): the scalar loss and its parts as floats.
    """
    positive = targets["positive"]
    count = max(int(positive.sum()), 1)
    objectness = F.binary_cross_entropy_with_logits(raw[:, 0], positive.float(), reduction="sum") / count
    low, high = OFFSET_RANGE
    offset = low + (high - low) * torch.sigmoid(raw[:, 1:3])
    mask = positive.unsqueeze(1).expand_as(offset)
    box = (offset[mask] - targets["offset"][mask]).abs().sum() / count
    box = box + (raw[:, 3][positive] - targets["log_side"][positive]).abs().sum() / count
    logits = raw[:, 4:].permute(0, 2, 3, 1)[positive]
    classes = F.cross_entropy(logits, targets["expanded"][positive], reduction="sum") / count
    loss = objectness + BOX_WEIGHT * box + CLASS_WEIGHT * classes
    parts = {"objectness": objectness.item(), "box": box.item(), "class": classes.item()}
    return loss, parts


# -- augmentation ---------------------------------------------------------------------------


def _flip_labels(rows: np.ndarray, width: int, height: int, horizontal: bool, vertical: bool) -> np.ndarray:
    """Labels of an image flipped left-right and/or up-down: centres mirror, and so do angles.

    With u right and v down, mirroring u maps θ to π - θ, mirroring v maps θ to -θ.
    """
    rows = rows.copy()
    if horizontal:
        rows[:, 1] = width - 1 - rows[:, 1]
        rows[:, 5] = np.pi - rows[:, 5]
    if vertical:
        rows[:, 2] = height - 1 - rows[:, 2]
        rows[:, 5] = -rows[:, 5]
    rows[:, 5] = np.mod(rows[:, 5], 2.0 * np.pi)
    return rows


def _augmented_batch(
    dataset: DetectorDataset, indices: np.ndarray, rng: np.random.Generator, crop_wh: tuple[int, int] | None
) -> tuple[torch.Tensor, list[np.ndarray]]:
    """A training batch: random crops, flips and brightness/contrast jitter.

    Returns:
        ((B, 3, h, w) uint8 tensor, per image the (n, 7) labels in crop coordinates).
    """
    full_h, full_w = dataset.images.shape[1:3]
    crop_w, crop_h = crop_wh or (full_w, full_h)
    images, labels = [], []
    for index in indices:
        u0 = int(rng.integers(0, full_w - crop_w + 1))
        v0 = int(rng.integers(0, full_h - crop_h + 1))
        image = dataset.images[index, v0 : v0 + crop_h, u0 : u0 + crop_w].astype(np.float32)
        rows = dataset.labels_of(int(index)).copy()
        rows[:, 1] -= u0
        rows[:, 2] -= v0
        inside = (rows[:, 1] >= -0.5) & (rows[:, 1] < crop_w - 0.5) & (rows[:, 2] >= -0.5) & (rows[:, 2] < crop_h - 0.5)
        rows = rows[inside]
        horizontal, vertical = bool(rng.random() < 0.5), bool(rng.random() < 0.5)
        if horizontal:
            image = image[:, ::-1]
        if vertical:
            image = image[::-1]
        rows = _flip_labels(rows, crop_w, crop_h, horizontal, vertical)
        gain = rng.uniform(*CONTRAST)
        mean = image.mean()
        image = (image - mean) * gain + mean + rng.uniform(-BRIGHTNESS, BRIGHTNESS)
        images.append(np.clip(image, 0, 255).astype(np.uint8).transpose(2, 0, 1))
        labels.append(rows)
    return torch.from_numpy(np.stack(images)), labels


# -- training -------------------------------------------------------------------------------


@contextlib.contextmanager
def _deterministic(seed: int) -> Iterator[None]:
    """Seeded, deterministic, fixed-thread torch for the block; the caller's settings come back after."""
    deterministic, threads = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
    torch.manual_seed(seed)
    np.random.seed(seed)
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(TRAIN_THREADS)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(deterministic)
        torch.set_num_threads(threads)


def _json_safe(value: Any) -> Any:
    """NaN (an AP of a class absent from the held-out set) as null: JSON has no NaN."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def fit(
    model: TerminalDetector,
    train: DetectorDataset,
    epochs: int,
    seed: int = 0,
    batch_size: int = BATCH_SIZE,
    learning_rate: float = LEARNING_RATE,
    crop_wh: tuple[int, int] | None = CROP_WH,
    progress: bool = True,
) -> list[float]:
    """Train ``model`` in place.

    AdamW with a one-cycle schedule (5 % warm-up, cosine decay); each epoch visits every
    training image once, as one random augmented crop.

    Args:
        model: the network (trained in place).
        train: the training images.
        epochs: passes over ``train``.
        seed: of the crop, flip, jitter and order draws.
        batch_size: images per step.
        learning_rate: peak learning rate.
        crop_wh: training crop (width, height), px; None trains on the full images.
        progress: a tqdm bar over the steps.

    Returns:
        The mean loss of every epoch, (epochs,).
    """
    from tqdm import tqdm

    rng = np.random.default_rng([seed, 0x7A1])
    steps_per_epoch = math.ceil(len(train) / batch_size)
    total_steps = epochs * steps_per_epoch
    optimiser = torch.optim.AdamW(model.parameters(), lr=learning_rate, weight_decay=WEIGHT_DECAY)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=learning_rate, total_steps=max(total_steps, 1), pct_start=0.05
    )
    model.train()
    history = []
    bar = tqdm(total=total_steps, desc="detector train", unit="step", disable=not progress)
    try:
        for _ in range(epochs):
            order = rng.permutation(len(train))
            losses = []
            for start in range(0, len(order), batch_size):
                images, labels = _augmented_batch(train, order[start : start + batch_size], rng, crop_wh)
                raw = model(images)
                loss, _ = detection_loss(raw, _build_targets(labels, tuple(raw.shape[-2:])))
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
                schedule.step()
                losses.append(loss.item())
                bar.update(1)
                bar.set_postfix(loss=f"{losses[-1]:.3f}")
            history.append(float(np.mean(losses)))
    finally:
        bar.close()
    model.eval()
    return history


# -- evaluation -----------------------------------------------------------------------------


def _average_precision(scores: np.ndarray, hits: np.ndarray, positives: int) -> float:
    """VOC all-point AP: area under the precision-recall curve with the precision envelope."""
    if positives == 0:
        return float("nan")
    order = np.argsort(-scores, kind="stable")
    true_positive = np.cumsum(hits[order])
    false_positive = np.cumsum(~hits[order])
    recall = np.concatenate([[0.0], true_positive / positives, [1.0]])
    precision = np.concatenate([[1.0], true_positive / np.maximum(true_positive + false_positive, 1), [0.0]])
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    return float(np.sum((recall[1:] - recall[:-1]) * precision[1:]))


def _circular_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    difference = np.mod(np.asarray(a) - np.asarray(b) + np.pi, 2.0 * np.pi) - np.pi
    return np.degrees(np.abs(difference))


def evaluate_detector(
    model: TerminalDetector, images: np.ndarray, labels: np.ndarray, batch_size: int = 16
) -> dict[str, Any]:
    """Score the detector against labelled images.

    Per class, detections (score ≥ 0.05) are matched greedily by score to the unmatched
    label of the same class with the highest IoU of the squares, a hit when IoU ≥ 0.5; AP is
    the VOC all-point area under the precision-recall curve, mAP@0.5 their mean (thesis
    Fig. 2.7b, Table 3.1). Angle errors are circular differences of the hits at the
    operating threshold 0.5 (detect()'s default), with the refined angle and with the bare
    bin centre of eq. 3.3.

    Args:
        model: the detector.
        images: (N, H, W, 3) uint8.
        labels: (L, 7) rows, columns ``LABEL_COLUMNS`` (column 0 indexes ``images``).
        batch_size: images per forward pass.

    Returns:
        ``map50``, ``ap50`` per class name, ``angle_error_deg`` (mean, refined),
        ``angle_error_bin_centre_deg``, ``angle_error_p95_deg``, ``recall`` and
        ``precision`` per class at the operating threshold, ``images``, ``labels``.
    """
    refined = detect_batch(model, images, EVAL_SCORE_FLOOR, batch_size)
    binned = detect_batch(model, images, EVAL_SCORE_FLOOR, batch_size, refine_angle=False)
    per_class: dict[int, dict[str, list]] = {c: {"scores": [], "hits": []} for c in range(NUM_CLASSES)}
    errors, errors_binned = [], []
    operating = {c: {"hits": 0, "detections": 0} for c in range(NUM_CLASSES)}
    for index, (detections, bin_detections) in enumerate(zip(refined, binned, strict=True)):
        rows = labels[labels[:, 0] == index]
        for c in range(NUM_CLASSES):
            truth = rows[rows[:, 4] == c]
            candidates = [i for i, d in enumerate(detections) if d.class_index == c]
            candidates.sort(key=lambda i: -detections[i].score)
            matched = np.zeros(len(truth), dtype=bool)
            for i in candidates:
                detection = detections[i]
                hit = False
                if len(truth):
                    iou = square_iou(np.array([[*detection.centre_px, detection.side_px]]), truth[:, 1:4])[0]
                    iou[matched] = -1.0
                    best = int(np.argmax(iou))
                    if iou[best] >= IOU_MATCH:
                        matched[best] = hit = True
                        if detection.score >= OPERATING_SCORE:
                            errors.append(_circular_error_deg(detection.angle_rad, truth[best, 5]))
                            errors_binned.append(_circular_error_deg(bin_detections[i].angle_rad, truth[best, 5]))
                per_class[c]["scores"].append(detection.score)
                per_class[c]["hits"].append(hit)
                if detection.score >= OPERATING_SCORE:
                    operating[c]["detections"] += 1
                    operating[c]["hits"] += int(hit)
    ap, recall, precision = {}, {}, {}
    for c, name in enumerate(CLASS_NAMES):
        positives = int(np.sum(labels[:, 4] == c))
        ap[name] = _average_precision(np.array(per_class[c]["scores"]), np.array(per_class[c]["hits"], bool), positives)
        recall[name] = operating[c]["hits"] / positives if positives else float("nan")
        precision[name] = (
            operating[c]["hits"] / operating[c]["detections"] if operating[c]["detections"] else float("nan")
        )
    errors_array = np.array(errors, dtype=float)
    return {
        "map50": float(np.nanmean(list(ap.values()))),
        "ap50": ap,
        "angle_error_deg": float(errors_array.mean()) if len(errors) else float("nan"),
        "angle_error_bin_centre_deg": float(np.mean(errors_binned)) if errors_binned else float("nan"),
        "angle_error_p95_deg": float(np.percentile(errors_array, 95)) if len(errors) else float("nan"),
        "recall": recall,
        "precision": precision,
        "images": len(images),
        "labels": len(labels),
    }


# -- the whole run ----------------------------------------------------------------------------


def train_detector(
    images: int = 3000,
    seed: int = 0,
    epochs: int | None = None,
    out: Path | None = None,
    progress: bool = True,
    *,
    cache_dir: Path | None = None,
    workers: int | None = None,
    fresh_data: bool = False,
) -> dict[str, Any]:
    """Generate (or load the cached) dataset, train, evaluate on held-out scenes, save.

    Args:
        images: self-labelled images in all (train + held-out).
        seed: dataset and training seed.
        epochs: passes over the training images (default :data:`DEFAULT_EPOCHS`).
        out: weights path (default the shipped :data:`~skills.learning.detector.WEIGHTS`);
            the metrics go next to it as ``.json``.
        progress: tqdm bars.
        cache_dir: dataset cache folder (see :func:`~sim.training.detector_data.dataset_cache_path`).
        workers: data-generation processes.
        fresh_data: regenerate the dataset even if cached (after a simulator change).

    Returns:
        The metrics written to the JSON: the run's settings, held-out ``map50``, ``ap50``,
        ``angle_error_deg`` and the rest of :func:`evaluate_detector`, ``loss_history``,
        ``data_seconds``, ``train_seconds``, ``total_seconds``.
    """
    if images <= VIEWS_PER_EPISODE:  # one scene: nothing to hold out (the split is by scene)
        raise ValueError(f"{images} images make one scene of {VIEWS_PER_EPISODE}: more, to hold one out")
    started = time.perf_counter()
    epochs = DEFAULT_EPOCHS if epochs is None else epochs
    out = Path(out) if out is not None else WEIGHTS
    dataset = load_or_generate(images, seed, cache_dir=cache_dir, workers=workers, progress=progress, fresh=fresh_data)
    data_seconds = time.perf_counter() - started
    train, held_out = dataset.split_by_episode(HELD_OUT_SHARE)
    with _deterministic(seed):
        model = TerminalDetector()
        fit_started = time.perf_counter()
        history = fit(model, train, epochs, seed=seed, progress=progress)
        train_seconds = time.perf_counter() - fit_started
        metrics = evaluate_detector(model, held_out.images, held_out.labels)
    metrics = {
        "images": images,
        "seed": seed,
        "epochs": epochs,
        "train_images": len(train),
        "held_out_images": len(held_out),
        "held_out_scene_seeds": [int(seed * 1000 + e) for e in np.unique(held_out.episodes)[[0, -1]]],
        "map50": metrics["map50"],
        "angle_error_deg": metrics["angle_error_deg"],
        **{k: v for k, v in metrics.items() if k not in ("map50", "angle_error_deg", "images")},
        "loss_history": [round(x, 5) for x in history],
        "parameters": sum(p.numel() for p in model.parameters()),
        "data_seconds": round(data_seconds, 1),
        "train_seconds": round(train_seconds, 1),
        "total_seconds": round(time.perf_counter() - started, 1),
        "threads": TRAIN_THREADS,
        "torch": torch.__version__,
    }
    save_detector(model, out, {"map50": metrics["map50"], "images": images, "seed": seed, "epochs": epochs})
    out.with_suffix(".json").write_text(json.dumps(_json_safe(metrics), indent=2) + "\n", encoding="utf-8")
    return metrics


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Train the wire-terminal detector on self-labelled sim images.")
    parser.add_argument("--images", type=int, default=3000, help="self-labelled images (train + held-out)")
    parser.add_argument("--seed", type=int, default=0, help="dataset and training seed")
    parser.add_argument("--epochs", type=int, default=None, help=f"passes over the training images ({DEFAULT_EPOCHS})")
    parser.add_argument("--out", type=Path, default=None, help=f"weights path ({WEIGHTS})")
    parser.add_argument("--cache-dir", type=Path, default=None, help="dataset cache folder")
    parser.add_argument("--fresh-data", action="store_true", help="regenerate the dataset even if cached")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    metrics = train_detector(
        args.images,
        args.seed,
        args.epochs,
        args.out,
        progress=not args.quiet,
        cache_dir=args.cache_dir,
        fresh_data=args.fresh_data,
    )
    print(json.dumps(_json_safe({k: v for k, v in metrics.items() if k != "loss_history"}), indent=2))


if __name__ == "__main__":
    main()
