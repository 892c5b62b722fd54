"""``wiring-bt train force-regressor``: collect simulated presses (thesis §4.3.1), train the
RNN of §4.3.2 and the ANN baseline, report per-axis MAE on held-out grasps, ship the weights.

Deterministic for a seed: grasp k is the world of seed ``seed * 100000 + k``; training fixes
torch's seed, threads and algorithms. The last fifth of the grasps is held out.
"""

from __future__ import annotations

import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from skills.learning.force_regressor import (
    ANN_WEIGHTS,
    COLLISION_WEIGHTS,
    RNN_WEIGHTS,
    WINDOW,
    CollisionMLP,
    ForceANN,
    ForceRNN,
    predict,
)

from .cache import cache_dir, sources_digest
from .force_data import Press, collect_presses

GRASPS = 30  # thesis §4.3.1: 30 grasps
HELD_OUT_SHARE = 0.2
EPOCHS = 60
BATCH = 256
QUIET_N = 0.05  # samples whose true force is below this on an axis count as no force there


def grasp_world(seed: int, k: int) -> int:
    """The world seed of grasp ``k`` of a run seeded ``seed``."""
    return seed * 100000 + k


def _collect(seed: int) -> list[Press]:
    return collect_presses(seed)


def collect(grasps: int, seed: int, workers: int, progress: bool = True) -> list[Press]:
    seeds = [grasp_world(seed, k) for k in range(grasps)]
    if workers <= 1:
        runs = [_collect(s) for s in tqdm(seeds, desc="grasps", disable=not progress)]
    else:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            runs = list(tqdm(pool.imap(_collect, seeds), total=grasps, desc="grasps", disable=not progress))
    return [press for run in runs for press in run]


def windows(presses: list[Press]) -> tuple[np.ndarray, np.ndarray]:
    """Sliding windows of WINDOW frames (step 1) within each press, and the force on the
    wire at each window's last frame: the opposite of what the ferrule pressed on the board
    with, as the thesis' wrist F/T read it (the environment's force on the tool)."""
    xs, ys = [], []
    for press in presses:
        for t in range(WINDOW - 1, len(press.taxels_n)):
            xs.append(press.taxels_n[t - WINDOW + 1 : t + 1])
            ys.append(-press.force_n[t])
    return np.array(xs, dtype=np.float32), np.array(ys, dtype=np.float32)


def _fit(model: torch.nn.Module, x: np.ndarray, y: np.ndarray, seed: int, epochs: int, lr: float) -> list[float]:
    torch.manual_seed(seed)
    inputs, targets = torch.from_numpy(x), torch.from_numpy(y)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    for _ in tqdm(range(epochs), desc=type(model).__name__, leave=False):
        order = torch.randperm(len(inputs), generator=generator)
        total = 0.0
        for start in range(0, len(inputs), BATCH):
            batch = order[start : start + BATCH]
            optimiser.zero_grad()
            loss = torch.nn.functional.l1_loss(model(inputs[batch]), targets[batch])
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch)
        losses.append(total / len(inputs))
    model.eval()
    return losses


def train_force_regressor(
    grasps: int = GRASPS, seed: int = 0, epochs: int = EPOCHS, out: str = "", workers: int = 2
) -> dict[str, Any]:
    """Collect (or load the cached) presses, train both networks, evaluate, save."""
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    started = time.perf_counter()
    cache = cache_dir() / f"presses-{grasps}-s{seed}-{_digest()}.npz"
    presses = _load(cache) if cache.exists() else None
    collected = presses is None
    if presses is None:
        presses = collect(grasps, seed, workers)
        _save(cache, presses)
    split = grasp_world(seed, round(grasps * (1 - HELD_OUT_SHARE)))
    train = [p for p in presses if p.grasp < split]
    held = [p for p in presses if p.grasp >= split]
    x_train, y_train = windows(train)
    x_held, y_held = windows(held)
    rnn, ann = ForceRNN(), ForceANN()
    rnn_losses = _fit(rnn, x_train, y_train, seed, epochs, lr=1e-3)
    ann_losses = _fit(ann, x_train[:, -1], y_train, seed, epochs, lr=1e-2)
    # The collision regressor (thesis §2.5.5): one frame -> how hard the wire is pushed.
    collision = CollisionMLP()
    magnitude_train = np.linalg.norm(y_train, axis=1, keepdims=True)
    collision_losses = _fit(collision, x_train[:, -1], magnitude_train, seed, epochs, lr=1e-2)
    collision_held = predict(collision, x_held[:, -1])[:, 0]
    collision_mae = float(np.abs(collision_held - np.linalg.norm(y_held, axis=1)).mean())
    rnn_held, ann_held = predict(rnn, x_held), predict(ann, x_held[:, -1])
    rnn_mae = np.abs(rnn_held - y_held).mean(axis=0)
    ann_mae = np.abs(ann_held - y_held).mean(axis=0)
    # The thresholds of f(t): what the RNN reads, per axis, where there is no force on it
    # (99th percentile on held-out samples): below it, an estimate is noise.
    quiet = np.abs(y_held) < QUIET_N
    thresholds = [
        float(np.quantile(np.abs(rnn_held[quiet[:, i], i]), 0.99)) if quiet[:, i].any() else 0.0 for i in range(3)
    ]
    figures = {
        "grasps": grasps,
        "seed": seed,
        "presses": len(presses),
        "presses_by_direction": {
            d: sum(1 for p in presses if p.direction == d) for d in sorted({p.direction for p in presses})
        },
        "train_samples": len(x_train),
        "held_out_samples": len(x_held),
        "held_out_grasps": len({p.grasp for p in held}),
        "rnn_mae_n": [round(float(v), 4) for v in rnn_mae],
        "ann_mae_n": [round(float(v), 4) for v in ann_mae],
        "ann_over_rnn": [round(float(a / r), 2) if r > 0 else None for a, r in zip(ann_mae, rnn_mae, strict=True)],
        "held_out_force_range_n": [round(float(v), 2) for v in np.abs(y_held).max(axis=0)],
        "thresholds_n": [round(t, 4) for t in thresholds],
        "collision_mae_n": round(collision_mae, 4),
        "collision_loss_first_last": [round(collision_losses[0], 4), round(collision_losses[-1], 4)],
        "rnn_loss_first_last": [round(rnn_losses[0], 4), round(rnn_losses[-1], 4)],
        "ann_loss_first_last": [round(ann_losses[0], 4), round(ann_losses[-1], 4)],
        "epochs": epochs,
        "seconds": round(time.perf_counter() - started, 1),
        "presses_from": "collected" if collected else f"cache {cache.name}",
        "first_grasp": fingerprint([p for p in presses if p.grasp == grasp_world(seed, 0)]),
    }
    rnn_path = Path(out) if out else RNN_WEIGHTS
    ann_path = rnn_path.with_name(rnn_path.stem.replace("rnn", "ann") + rnn_path.suffix) if out else ANN_WEIGHTS
    import json

    rnn_path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(rnn.state_dict(), rnn_path)
    torch.save(ann.state_dict(), ann_path)
    collision_path = rnn_path.with_name("collision_mlp.pt") if out else COLLISION_WEIGHTS
    torch.save(collision.state_dict(), collision_path)
    rnn_path.with_suffix(".json").write_text(json.dumps(figures, indent=2) + "\n")
    return figures


def fingerprint(presses: list[Press]) -> list[dict[str, Any]]:
    """What the presses of one grasp were, compactly: per press its direction, its frames,
    its peak force and its taxels' total. Shipped with the weights, so that a test can tell
    whether the simulator still makes the data they were trained on (a change to the world
    that alters the presses calls for retraining, or the command no longer reproduces them)."""
    return [
        {
            "direction": press.direction,
            "frames": len(press.taxels_n),
            "peak_force_n": round(float(np.abs(press.force_n).max()), 4),
            "taxel_total_n": round(float(press.taxels_n.sum()), 3),
        }
        for press in presses
    ]


def _digest() -> str:
    import wiring_bt.motion

    motion_dir = Path(wiring_bt.motion.__file__).parent
    return sources_digest([Path(__file__).parent / "force_data.py", *sorted(motion_dir.glob("*.py"))])


def _save(path: Path, presses: list[Press]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {
        "grasp": np.array([p.grasp for p in presses]),
        "wire": np.array([p.wire for p in presses]),
        "direction": np.array([p.direction for p in presses]),
        "lengths": np.array([len(p.taxels_n) for p in presses]),
    }
    if presses:
        arrays["taxels"] = np.concatenate([p.taxels_n for p in presses])
        arrays["force"] = np.concatenate([p.force_n for p in presses])
    np.savez(path, **arrays)


def _load(path: Path) -> list[Press] | None:
    try:
        data = np.load(path)
        out, start = [], 0
        for grasp, wire, direction, length in zip(
            data["grasp"], data["wire"], data["direction"], data["lengths"], strict=True
        ):
            end = start + int(length)
            out.append(
                Press(int(grasp), str(wire), str(direction), data["taxels"][start:end], data["force"][start:end])
            )
            start = end
        return out
    except (OSError, KeyError, ValueError):
        return None
