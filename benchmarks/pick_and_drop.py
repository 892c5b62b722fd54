"""How precisely one pick-and-drop of the reshape skill puts the rope, and how far it moves
the rest of it: the noise under every step a reshaping policy takes (thesis §5.3's
primitive as :func:`skills.reshape.pick_and_drop` does it, the real arm on the simulated
rope).

Each trial is a fresh reshape world (seed ``SEED_BASE + w``): the arm parks, the top camera
looks, the segmenter finds the rope; a grasp in the cell of key point ``k`` (as
:func:`skills.reshape.plan_action` plans it) is dropped ``offset`` pixels across the rope
(0: put back where it was taken), turned as the rope runs there. Then the arm parks again
and the rope is measured from the simulator's state (for judging only; the skill never
reads it): ``landing_mm``, how far the rope lies from the release point; ``far_mm``, the
median displacement of the rope's centreline more than ``FAR_M`` along the rope from the
grasp (where a local correction should leave it alone), and ``far_max_mm`` its largest.
Each lift floor (``--least-lift``, the first the baseline) runs on the same worlds, grasps
and offsets; the summary gives per offset the medians over trials and each variant's ratio
to the baseline.

    python benchmarks/pick_and_drop.py [--worlds 6] [--workers 2] [--least-lift 0.02,0.01]

Last line: {"baseline_least_lift_m": ..., "offsets_px": [...], "landing_mm": {lift: [...]},
"far_mm": {lift: [...]}, "far_max_mm": {lift: [...]}, "far_ratio": {lift: [...]},
"trials": ..., "failed": ...}
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
SEED_BASE = 7_200_000  # world w: seed SEED_BASE + w (neither a training nor a reshape-benchmark world)
KEY_POINTS = (8, 16)  # grasps in the rope's body, a quarter of the way and half way along
OFFSETS_PX = (0.0, 6.0, 15.0, 30.0)  # 0, ~1, ~2.4, ~4.8 cm on the table (1.6 mm per pixel)
# Rope farther than this along itself from the grasp is "the rest of the rope": a 5 cm lift
# raises ~11 cm of it on either side (shared/notes/rope-measurements.md), a 2 cm lift less.
FAR_M = 0.15


def _nearest_arc(points: np.ndarray, xy: np.ndarray) -> float:
    """Arc length along the polyline ``points`` of its point nearest ``xy``."""
    from skills.perception.rope import arc_lengths, resample

    dense = resample(points, 400)
    i = int(np.argmin(np.linalg.norm(dense - xy, axis=1)))
    return float(arc_lengths(dense)[i])


def trial(job: tuple[int, int, float, float]) -> dict:
    """One pick-and-drop in world ``w``: grasp at key point ``k``, drop ``offset`` px across."""
    sys.path.insert(0, str(REPO))
    import torch

    torch.set_num_threads(1)
    from sim.training.reshape_env import ReshapeEnv
    from skills.base import SkillFailure
    from skills.perception.rope import arc_lengths, cell_of, resample
    from skills.reshape import Action, pick_and_drop, plan_action, poses_for

    w, k, offset, least_lift = job
    env = ReshapeEnv(SEED_BASE + w, ("straight", 90.0))
    try:
        observation = env.observe()
        view = observation.view
        action = plan_action(cell_of(view.path.points_px[k], view.mask.shape), view, env.target)
        along = action.grasp_dir_px / np.linalg.norm(action.grasp_dir_px)
        side = 1.0 if w % 2 == 0 else -1.0  # half the worlds drop to either side
        release = action.grasp_px + side * offset * np.array([-along[1], along[0]])
        # Dropped beside the grasp, not on a target's key point: the release index is the grasp's own.
        action = Action(action.cell, action.k, action.k, action.grasp_px, action.grasp_dir_px, release, along)
        grasp, drop = poses_for(action, env.camera, env.hands.motion)
        before = env.driver.backend.scene.rope.centreline()[:, :2].copy()
        row = {"world": w, "k": int(action.k), "offset_px": offset, "least_lift_m": least_lift, "failure": None}
        try:
            env._run(pick_and_drop(env.hands, grasp, drop, least_lift_m=least_lift))
        except SkillFailure as exc:
            row["failure"] = str(exc)
            return row
        env.observe()  # parked and looked again, as the next step of an episode would
        after = env.driver.backend.scene.rope.centreline()[:, :2]
        distance = np.abs(arc_lengths(before) - _nearest_arc(before, grasp[:2, 3]))
        moved = np.linalg.norm(after - before, axis=1) * 1000
        far = moved[distance > FAR_M]
        row["landing_mm"] = round(float(np.min(np.linalg.norm(resample(after, 400) - drop[:2, 3], axis=1))) * 1000, 2)
        row["carry_mm"] = round(float(np.linalg.norm(drop[:2, 3] - grasp[:2, 3])) * 1000, 1)
        row["far_mm"] = round(float(np.median(far)), 2) if len(far) else None
        row["far_max_mm"] = round(float(far.max()), 2) if len(far) else None
        return row
    finally:
        env.close()


def _median(rows: list[dict], key: str) -> float | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    return round(statistics.median(values), 2) if values else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", type=int, default=6)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--least-lift",
        default="0.02,0.01",
        help="lift floors in metres, the baseline first (2 cm: the skill's floor before fcad55d)",
    )
    parser.add_argument("--rows", default="", help="write every trial's row here (JSON lines)")
    args = parser.parse_args()
    lifts = [float(x) for x in args.least_lift.split(",")]
    jobs = [(w, k, o, lift) for w in range(args.worlds) for k in KEY_POINTS for o in OFFSETS_PX for lift in lifts]
    rows = []
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for row in tqdm(pool.imap(trial, jobs), total=len(jobs), desc="pick-and-drops"):
            rows.append(row)
    if args.rows:
        Path(args.rows).write_text("".join(json.dumps(r) + "\n" for r in rows))
    figures: dict = {"baseline_least_lift_m": lifts[0], "offsets_px": list(OFFSETS_PX)}
    for key in ("landing_mm", "far_mm", "far_max_mm", "far_ratio"):
        figures[key] = {}
    print(
        f"{'lift floor':>10} {'offset px':>9} {'trials':>6} {'landing mm':>10} {'far mm':>7} "
        f"{'far max mm':>10} {'far / base':>10}"
    )
    for lift in lifts:
        for key in ("landing_mm", "far_mm", "far_max_mm", "far_ratio"):
            figures[key][str(lift)] = []
        for offset in OFFSETS_PX:
            mine = [r for r in rows if r["least_lift_m"] == lift and r["offset_px"] == offset and not r["failure"]]
            base = [r for r in rows if r["least_lift_m"] == lifts[0] and r["offset_px"] == offset and not r["failure"]]
            # The ratio pairs each trial with the baseline's on the same world and grasp.
            pairs = {(r["world"], r["k"]): r["far_mm"] for r in base if r["far_mm"]}
            ratios = [r["far_mm"] / pairs[(r["world"], r["k"])] for r in mine if (r["world"], r["k"]) in pairs]
            ratio = round(statistics.median(ratios), 3) if ratios else None
            landing, far, far_max = _median(mine, "landing_mm"), _median(mine, "far_mm"), _median(mine, "far_max_mm")
            print(
                f"{lift:>10.3f} {offset:>9.0f} {len(mine):>6} {landing!s:>10} {far!s:>7} {far_max!s:>10} {ratio!s:>10}"
            )
            figures["landing_mm"][str(lift)].append(landing)
            figures["far_mm"][str(lift)].append(far)
            figures["far_max_mm"][str(lift)].append(far_max)
            figures["far_ratio"][str(lift)].append(ratio)
    failed = [r for r in rows if r["failure"]]
    for r in failed:
        print(
            f"failed: world {r['world']} k {r['k']} offset {r['offset_px']:.0f} lift {r['least_lift_m']}: "
            f"{r['failure']}"
        )
    figures["trials"], figures["failed"] = len(rows), len(failed)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
