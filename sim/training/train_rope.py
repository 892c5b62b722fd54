"""``wiring-bt train rope-segmenter``: render self-labelled reshape scenes, train the rope
U-Net (:mod:`skills.learning.rope_segmenter`), evaluate its IoU on held-out renders against
a colour key tuned on the training renders, save the weights.

Deterministic for a seed: render k is the world of seed ``seed * 100000 + k``; training
fixes torch's seed, threads and algorithms and draws its crops from its own generator.
"""

from __future__ import annotations

import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from skills.learning.rope_segmenter import WEIGHTS, RopeSegmenter, iou, rope_mask, save_segmenter, to_tensor

from .cache import cache_dir, sources_digest
from .rope_data import RopeRender, render_rope

RENDERS = 400
HELD_OUT_SHARE = 0.25
STEPS = 1500
BATCH = 16
CROP_PX = 96
ROPE_CROP_SHARE = 0.7  # crops centred on a rope pixel; the rest anywhere (clutter, tape)
NOMINAL_ROPE_RGB = np.array([0.90, 0.45, 0.10]) * 255  # sim/scenes/reshape.yaml's colour


def _render(seed: int) -> RopeRender:
    return render_rope(seed)


def collect_renders(count: int, seed: int, workers: int = 2, progress: bool = True) -> list[RopeRender]:
    seeds = [seed * 100000 + k for k in range(count)]
    if workers <= 1:
        return [_render(s) for s in tqdm(seeds, desc="renders", disable=not progress)]
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        return list(tqdm(pool.imap(_render, seeds), total=count, desc="renders", disable=not progress))


def _crops(renders: list[RopeRender], rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    images, masks = [], []
    for _ in range(BATCH):
        sample = renders[int(rng.integers(len(renders)))]
        h, w = sample.mask.shape
        rope = np.argwhere(sample.mask)
        if len(rope) and rng.random() < ROPE_CROP_SHARE:
            cy, cx = rope[int(rng.integers(len(rope)))]
        else:
            cy, cx = rng.integers(h), rng.integers(w)
        y0 = int(np.clip(cy - CROP_PX // 2, 0, h - CROP_PX))
        x0 = int(np.clip(cx - CROP_PX // 2, 0, w - CROP_PX))
        image = sample.image_rgb[y0 : y0 + CROP_PX, x0 : x0 + CROP_PX]
        mask = sample.mask[y0 : y0 + CROP_PX, x0 : x0 + CROP_PX]
        if rng.random() < 0.5:
            image, mask = image[:, ::-1], mask[:, ::-1]
        if rng.random() < 0.5:
            image, mask = image[::-1], mask[::-1]
        # Brightness and contrast jitter beyond the renderer's light (a real camera's gain).
        gain, bias = rng.uniform(0.7, 1.3), rng.uniform(-25, 25)
        images.append(np.clip(image.astype(float) * gain + bias, 0, 255).astype(np.uint8))
        masks.append(mask.copy())
    return to_tensor(np.array(images)), torch.from_numpy(np.array(masks, dtype=np.float32))[:, None]


def fit(
    renders: list[RopeRender], seed: int, steps: int = STEPS, progress: bool = True
) -> tuple[RopeSegmenter, list[float]]:
    """Adam 1e-3 on crops, binary cross-entropy (rope pixels weighted up, ~1 % of a frame)
    plus a soft Dice term."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng([seed, 0xC209])
    model = RopeSegmenter()
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps)
    bce = torch.nn.BCEWithLogitsLoss(pos_weight=torch.tensor(5.0))
    losses = []
    model.train()
    for _ in tqdm(range(steps), desc="rope segmenter", disable=not progress):
        images, masks = _crops(renders, rng)
        logits = model(images)
        probability = torch.sigmoid(logits)
        dice = 1 - (2 * (probability * masks).sum() + 1) / (probability.sum() + masks.sum() + 1)
        loss = bce(logits, masks) + dice
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        losses.append(loss.item())
    model.eval()
    return model, losses


def colour_key(renders: list[RopeRender]) -> float:
    """The baseline: pixels within a distance of the rope's nominal colour; the distance
    that gives the best mean IoU on ``renders`` (the training ones)."""
    best, best_iou = 0.0, -1.0
    for radius in np.arange(10.0, 160.0, 10.0):
        score = np.mean([iou(_keyed(r.image_rgb, radius), r.mask) for r in renders])
        if score > best_iou:
            best, best_iou = float(radius), float(score)
    return best


def _keyed(image_rgb: np.ndarray, radius: float) -> np.ndarray:
    return np.linalg.norm(image_rgb.astype(float) - NOMINAL_ROPE_RGB, axis=2) < radius


def train_rope_segmenter(
    renders: int = RENDERS, seed: int = 0, steps: int = STEPS, out: str = "", workers: int = 2
) -> dict[str, Any]:
    """Render (or load the cached renders), train, evaluate on the held-out quarter, save."""
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        started = time.perf_counter()
        cache = cache_dir() / f"rope-{renders}-s{seed}-{_digest()}.npz"
        samples = _load(cache)
        collected = samples is None
        if samples is None:
            samples = collect_renders(renders, seed, workers)
            _save(cache, samples)
        split = round(len(samples) * (1 - HELD_OUT_SHARE))
        train, held_out = samples[:split], samples[split:]
        model, losses = fit(train, seed, steps)
        held = [iou(rope_mask(model, r.image_rgb), r.mask) for r in held_out]
        radius = colour_key(train)
        keyed = [iou(_keyed(r.image_rgb, radius), r.mask) for r in held_out]
        figures = {
            "renders": renders,
            "seed": seed,
            "steps": steps,
            "held_out": len(held_out),
            "mask_iou": round(float(np.mean(held)), 4),
            "mask_iou_median": round(float(np.median(held)), 4),
            "mask_iou_worst": round(float(np.min(held)), 4),
            "colour_key_iou": round(float(np.mean(keyed)), 4),
            "colour_key_radius": radius,
            "loss_first": round(losses[0], 4),
            "loss_last": round(float(np.mean(losses[-50:])), 4),
            "seconds": round(time.perf_counter() - started, 1),
            "renders_from": "collected" if collected else f"cache {cache.name}",
        }
        save_segmenter(model, Path(out) if out else WEIGHTS, figures)
        return figures
    finally:
        torch.set_num_threads(threads)


def _digest() -> str:
    return sources_digest([Path(__file__).parent / "rope_data.py"])


def _save(path: Path, samples: list[RopeRender]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, images=np.array([s.image_rgb for s in samples]), masks=np.array([s.mask for s in samples])
    )


def _load(path: Path) -> list[RopeRender] | None:
    if not path.exists():
        return None
    try:
        data = np.load(path)
        return [RopeRender(i, m) for i, m in zip(data["images"], data["masks"], strict=True)]
    except (OSError, KeyError, ValueError):
        return None
