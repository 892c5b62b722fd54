"""``wiring-bt train grasp-classifier``: collect self-labelled simulated grasps, train the
16-8-2 MLP of thesis §2.5.3 (on the 16 taxels and the fingers' opening), evaluate it on
held-out grasps, save the weights.

Deterministic for a seed: grasp k of a run is always the world of seed ``seed * 100000 + k``,
and training fixes torch's seed, threads and algorithms.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from sim.scene import load_scene_file, wire_diameters
from skills.learning.grasp_classifier import WEIGHTS, GraspClassifier, features, good_probability, save_classifier

from .cache import cache_dir, sources_digest
from .grasp_data import GraspSample, collect_grasp

HELD_OUT_SHARE = 0.25
EPOCHS = 600
FOLDS = 5
GRASPS = 480  # thesis §2.5.3: "over 200"; twice that, so that the held-out quarter is 120
# Adam's weight decay. Without it (1e-4) the MLP fits every training grasp with P(good) of
# 0.001 or 0.999, ambiguous ones too, so the out-of-fold threshold falls to ~0.001 and
# catches nothing; 3e-3 to 1e-2 give the same figures (5-fold on the training grasps), 2e-2
# flattens the model to a constant.
WEIGHT_DECAY = 5e-3


def _collect(job: tuple[int, str | None]) -> GraspSample:
    from wiring_bt.builtins import default_registry

    seed, kind = job
    return collect_grasp(default_registry().backend("pybullet"), seed, kind)


def collect_grasps(
    count: int, seed: int, workers: int = 2, progress: bool = True, kind: str | None = None
) -> list[GraspSample]:
    """``count`` grasps, worlds ``seed * 100000 + k``, in ``workers`` processes; of random
    kinds, or all of ``kind`` (see :func:`sim.training.grasp_data.collect_grasp`)."""
    jobs = [(seed * 100000 + k, kind) for k in range(count)]
    if workers <= 1:
        return [_collect(job) for job in tqdm(jobs, desc="grasps", disable=not progress)]
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        return list(tqdm(pool.imap(_collect, jobs), total=count, desc="grasps", disable=not progress))


@functools.cache
def _switchgear_diameters() -> dict[str, float]:
    """The grasps' wires' nominal diameters (the cell they are collected in), read once."""
    return wire_diameters(load_scene_file("switchgear"))


def opening_excess(samples: list[GraspSample]) -> np.ndarray:
    """How much wider than its wire's insulation (the scene's nominal diameter) the fingers
    stopped in each grasp, m."""
    diameters = _switchgear_diameters()
    return np.array([s.grip_width_m - diameters[s.wire] for s in samples])


def p_good(model: GraspClassifier, samples: list[GraspSample]) -> np.ndarray:
    """The model's P(good) of each grasp, from its taxels and opening."""
    if not samples:
        return np.zeros(0)
    return good_probability(model, np.array([s.taxels_n for s in samples]), opening_excess(samples))


def precision_recall_bad(model: GraspClassifier, samples: list[GraspSample], threshold: float) -> dict[str, float]:
    """Precision and recall of the *bad*-grasp class (the one that must be caught)."""
    predicted_bad = p_good(model, samples) < threshold
    actual_bad = np.array([not s.good for s in samples])
    tp = int(np.sum(predicted_bad & actual_bad))
    fp = int(np.sum(predicted_bad & ~actual_bad))
    fn = int(np.sum(~predicted_bad & actual_bad))
    accepted = int(np.sum(~predicted_bad))
    return {
        "bad_grasp_precision": tp / (tp + fp) if tp + fp else 1.0,
        "bad_grasp_recall": tp / (tp + fn) if tp + fn else 1.0,
        # Of the grasps let through, the share that really is good (what insertion gets).
        "accepted_good_share": (accepted - fn) / accepted if accepted else 1.0,
        "samples": len(samples),
        "bad": int(actual_bad.sum()),
    }


def recall_by_kind(model: GraspClassifier, samples: list[GraspSample], threshold: float) -> dict[str, float]:
    """Of the bad grasps of each intended kind (short, tilted, ...), the share caught."""
    out = {}
    for kind in sorted({s.intended for s in samples}):
        bad = [s for s in samples if s.intended == kind and not s.good]
        if bad:
            caught = p_good(model, bad) < threshold
            out[kind] = round(float(caught.mean()), 3)
    return out


def fit(samples: list[GraspSample], seed: int, epochs: int = EPOCHS) -> tuple[GraspClassifier, list[float]]:
    """Train the MLP (Adam, class-weighted cross-entropy); returns it and the loss curve."""
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    inputs = features(np.array([s.taxels_n for s in samples]), opening_excess(samples))
    x = torch.from_numpy(inputs)
    y = torch.tensor([int(s.good) for s in samples])
    counts = torch.bincount(y, minlength=2).clamp(min=1).float()
    model = GraspClassifier()
    optimiser = torch.optim.Adam(model.parameters(), lr=0.01, weight_decay=WEIGHT_DECAY)
    loss_fn = torch.nn.CrossEntropyLoss(weight=counts.sum() / (2 * counts))
    losses = []
    for _ in range(epochs):
        optimiser.zero_grad()
        loss = loss_fn(model(x), y)
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    model.eval()
    return model, losses


def out_of_fold_good_probability(
    samples: list[GraspSample], seed: int, epochs: int = EPOCHS, folds: int = FOLDS
) -> np.ndarray:
    """P(good) of each grasp from a model trained on the other folds (k-fold, grasp i in
    fold i mod k): how the classifier judges grasps it has not seen."""
    probability = np.zeros(len(samples))
    for fold in range(folds):
        rest = [s for i, s in enumerate(samples) if i % folds != fold]
        mine = [i for i in range(len(samples)) if i % folds == fold]
        model, _ = fit(rest, seed, epochs)
        probability[mine] = p_good(model, [samples[i] for i in mine])
    return probability


def train_grasp_classifier(
    grasps: int = GRASPS, seed: int = 0, epochs: int = EPOCHS, out: str = "", workers: int = 2
) -> dict[str, Any]:
    """Collect, train, evaluate, save. Returns the held-out figures.

    The decision threshold is set so that no good grasp is called bad (precision 1.0 on
    bad grasps, thesis §2.5.3: the classifiers "reach precision equal to 1"), judged on
    grasps the model has not seen: 0.9 × the lowest out-of-fold P(good) of a good training
    grasp (:func:`out_of_fold_good_probability`), at most 0.5. (The model itself, fitted on
    all of them, calls every training grasp right; its own scores would say nothing.)
    """
    torch.set_num_threads(1)
    started = time.perf_counter()
    cache = cache_dir() / f"grasps-{grasps}-s{seed}-{_sources_digest()}.npz"
    samples = _load(cache) if cache.exists() else None
    collected = samples is None
    if collected:
        samples = collect_grasps(grasps, seed, workers)
        _save(cache, samples)
    # A grasp whose wire had left the fingers before the side camera saw it is no grasp at
    # all: counted apart, kept out of both sets.
    lost = [s for s in samples if s.lost]
    kept = [s for s in samples if not s.lost]
    split = round(len(kept) * (1 - HELD_OUT_SHARE))
    train, held_out = kept[:split], kept[split:]
    unseen = out_of_fold_good_probability(train, seed, epochs)
    good_unseen = [p for p, s in zip(unseen, train, strict=True) if s.good]
    threshold = float(min(0.5, max(1e-4, min(good_unseen, default=0.5) * 0.9)))
    model, losses = fit(train, seed, epochs)
    oof_bad = np.array([not s.good for s in train])
    figures = {
        "grasps": grasps,
        "lost": len(lost),
        "unreached": sum(1 for s in lost if not s.reached),
        "lost_by_kind": {
            kind: sum(1 for s in lost if s.intended == kind) for kind in sorted({s.intended for s in lost})
        },
        "seed": seed,
        "threshold": round(threshold, 4),
        "threshold_from": f"{FOLDS}-fold out-of-fold P(good) of the good training grasps",
        "out_of_fold_bad_grasp_recall": round(float(np.mean(unseen[oof_bad] < threshold)), 3) if oof_bad.any() else 1.0,
        "loss_first": round(losses[0], 4),
        "loss_last": round(losses[-1], 4),
        **{f"train_{k}": v for k, v in precision_recall_bad(model, train, threshold).items()},
        **precision_recall_bad(model, held_out, threshold),
        "held_out_recall_by_kind": recall_by_kind(model, held_out, threshold),
        "seconds": round(time.perf_counter() - started, 1),
        "grasps_from": "collected" if collected else f"cache {cache.name}",
    }
    target = Path(out) if out else WEIGHTS
    save_classifier(model, target, figures)
    return figures


def _sources_digest() -> str:
    """The cache's key: the world, the arm's motion, the grasp and the side camera's labelling."""
    import skills.grasp
    import wiring_bt.motion
    from skills import perception

    perception_dir = Path(perception.__file__).parent
    motion_dir = Path(wiring_bt.motion.__file__).parent
    return sources_digest(
        [
            Path(__file__).parent / "grasp_data.py",
            Path(skills.grasp.__file__),
            perception_dir / "side_view.py",
            perception_dir / "terminal_frame.py",
            perception_dir / "geometry.py",
            motion_dir.parent / "drive.py",
            *sorted(motion_dir.glob("*.py")),
        ]
    )


def _save(path: Path, samples: list[GraspSample]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        taxels=np.array([s.taxels_n for s in samples]),
        good=np.array([s.good for s in samples]),
        distance=np.array([s.distance_m for s in samples]),
        angle=np.array([s.angle_rad for s in samples]),
        wire=np.array([s.wire for s in samples]),
        intended=np.array([s.intended for s in samples]),
        intended_distance=np.array([s.intended_distance_m for s in samples]),
        pad_load=np.array([s.pad_load_n for s in samples]),
        lost=np.array([s.lost for s in samples]),
        reached=np.array([s.reached for s in samples]),
        grip_width=np.array([s.grip_width_m for s in samples]),
    )


def _load(path: Path) -> list[GraspSample] | None:
    try:
        data = np.load(path)
        return [
            GraspSample(
                t, bool(g), float(d), float(a), str(w), str(i), float(di), float(load), bool(lost), bool(r), float(gw)
            )
            for t, g, d, a, w, i, di, load, lost, r, gw in zip(
                data["taxels"],
                data["good"],
                data["distance"],
                data["angle"],
                data["wire"],
                data["intended"],
                data["intended_distance"],
                data["pad_load"],
                data["lost"],
                data["reached"],
                data["grip_width"],
                strict=True,
            )
        ]
    except (OSError, KeyError, ValueError):
        return None


def metrics_of_shipped() -> dict[str, Any]:
    return json.loads(WEIGHTS.with_suffix(".json").read_text())
