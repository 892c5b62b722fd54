"""Tactile insertion, as in thesis §2.5.5-2.6 (Table 2.1, Fig. 2.16), §4.3.2 and §4.6:

1. closed-loop insertion (ch. 4) of straight wires and of wires bent C1 and C2 (Fig. 4.1,
   bend angles drawn up to ``--max-bend``), success also by bend-angle bin;
2. open-loop insertion (§2.5.5) with the collision regressor as monitor, inside the
   admissible region (the grasps correct_pose admits) and outside it (bad grasps: tilted
   or too long, admitted anyway);
3. the tactile-force RNN's and the ANN baseline's MAE per axis on presses from new worlds
   (held out: seeds no training run used).

Each episode is one connection of the switchgear cell run as a tree on the simulator
(detect -> grasp -> verify, retried up to 3 times -> correct -> one insertion -> pull
test), on its own seed (the seed draws the cell: wire placement, the holes within their
tolerance); the wire and terminal cycle over W1..W3 -> X1.1..X1.3. Closed-loop rows grasp and
admit as trees/switchgear.yaml does (a later grasp 15 mm further back; tilt up to 45°,
protrusion up to 65 mm), open-loop rows in the thesis' region (±20°, 50 mm). Success: the pull
test passed and, checked from the simulator's side, the ferrule is clamped: the clamp closed
on it at rest in its cavity past the clamp line and holds it until its tip is back 0.5 mm
above the line (sim/terminal.py). (Asking for the tip past the line at the end as well had
counted C2 seed 3001 a failure: clamped at 9.00 mm, held through the pull test, its tip
under 9.000 mm, 9.00 to two places, at the end.) A row's rate is over the episodes that
reached insert_wire (``<row>_inserted_of``: tried / run; what stopped the others, detection
or an inadmissible grasp, is listed; ``<row>_of_all`` counts them as failures). Robot time per insertion is
insert_wire's.

    python benchmarks/insert.py [--episodes 50] [--workers 2] [--rows closed_loop_straight,...] [--k-lat K]

Last line: {"closed_loop_straight": ..., "closed_loop_c1": ..., "closed_loop_c2": ...,
"open_loop_in_region": ..., "open_loop_out_region": ..., "rnn_mae": [x, y, z],
"ann_mae": [x, y, z], "episodes": ..., ...}
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
CONNECTIONS = [("W1", "X1.1"), ("W2", "X1.2"), ("W3", "X1.3")]
SEED_BASE = {  # each row its own seeds, named in the output
    "closed_loop_straight": 1000,
    "closed_loop_c1": 2000,
    "closed_loop_c2": 3000,
    "open_loop_in_region": 4000,
    "open_loop_out_region": 5000,
}
BAD_GRASPS = ("tilted", "long")

TREE = """
version: 1
name: insert_bench
backend: {{kind: pybullet, scene: switchgear, seed: {seed}}}
root:
  sequence:
    children:
      - retry:
          name: grasp until good
          attempts: 3
          as: attempt
          child:
            sequence:
              children:
                - detect_terminal: {{wire: {wire}, views: 12, attempt: "{{attempt}}", out: terminal_pose}}
                - grasp_wire:
                    {{pose: "{{terminal_pose}}", out: grasp_pose, attempt: "{{attempt}}", retry_back_m: {retry_back}}}
                - {verify}
      - correct_pose: {{max_angle_deg: {max_angle}, max_distance_m: {max_distance}}}
      - insert_wire: {{terminal: {terminal}, mode: {mode}, k_lat: {k_lat}, search_radius_m: {search}}}
      - verify_connection: {{}}
"""


def episode(job: tuple[str, int, float, float, float]) -> dict:
    """One insertion episode: the row, its seed, the bend angle (deg, 0: straight), k_lat and
    the closed loop's spiral search radius (m)."""
    from sim.backend import PyBulletBackend
    from sim.terminal import ferrule_in_hole
    from wiring_bt.runner import Runner, RunOptions, prepare

    row, seed, bend_deg, k_lat, search = job
    wire, terminal = CONNECTIONS[seed % len(CONNECTIONS)]
    inject = []
    mode = "open_loop" if row.startswith("open_loop") else "closed_loop"
    if row in ("closed_loop_c1", "closed_loop_c2"):
        inject.append(f"wire_bent:wire={wire},shape={row[-2:]},deg={bend_deg:.1f}")
    out_region = row == "open_loop_out_region"
    if out_region:
        # Not wire=: this one-connection tree has no for_each to put a wire in scope, and a
        # wire-limited run-time fault acts only in its wire's scope.
        inject.append(f"bad_grasp:mode={BAD_GRASPS[seed % len(BAD_GRASPS)]}")
    truth: dict = {}

    class Inspected(PyBulletBackend):
        def close(self) -> None:
            slot, hole = self.scene.wires[wire], self.scene.terminals[terminal]
            where = ferrule_in_hole(
                hole.true,
                slot.wire.ferrule_pose(),
                slot.wire.spec.ferrule_length_m,
                slot.wire.spec.ferrule_diameter_m / 2,
                0.005,
            )
            truth.update(depth_m=where.depth_m, clamped=self.clamps[terminal].wire == wire)
            super().close()

    text = TREE.format(
        seed=seed,
        wire=wire,
        terminal=terminal,
        mode=mode,
        k_lat=k_lat,
        search=search if mode == "closed_loop" else 0.0,
        # Outside the admissible region: the bad grasp is kept and inserted as it is.
        verify="succeed: {}" if out_region else "verify_grasp: {}",
        # Closed loop as trees/switchgear.yaml has it (a bent terminal tilted up to 45°, a
        # retry grasping 15 mm further back, behind a bend); open loop in the thesis'
        # admissible region (§2.6: ±20°, d <= 50 mm).
        max_angle=90.0 if out_region else 20.0 if mode == "open_loop" else 45.0,
        max_distance=0.08 if out_region else 0.05 if mode == "open_loop" else 0.065,
        retry_back=0.015 if mode == "closed_loop" else 0.0,
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "tree.yaml"
        path.write_text(text)
        options = RunOptions(out_dir=Path(tmp) / "run", console=None, inject=inject)
        result = Runner(prepare(path, options), options).run(backend_factory=Inspected)
        summary = json.loads((Path(tmp) / "run" / "summary.json").read_text())
        events = [json.loads(line) for line in (Path(tmp) / "run" / "events.jsonl").read_text().splitlines()]
    clamped = truth.get("clamped", False)
    inserted = [e for e in events if e["event"] == "insert.result"]
    grasps = [e for e in events if e["event"] == "grasp.classified"]
    measured = [e for e in events if e["event"] == "correct.measured"]
    return {
        "row": row,
        "seed": seed,
        "wire": wire,
        "bend_deg": bend_deg,
        "status": result.status,
        "ok": result.status == "SUCCESS" and clamped,
        "reason": summary.get("reason"),
        "reached": bool(inserted),
        "insert_s": inserted[-1]["row"]["insert_s"] if inserted else None,
        "turn_deg": inserted[-1]["row"].get("turn_deg") if inserted else None,
        "depth_mm": round(1000 * truth.get("depth_m", float("nan")), 2),
        "clamped": clamped,
        "d_mm": measured[-1]["distance_mm"] if measured else None,
        "grasps": len(grasps),
        "m_deg": measured[-1]["angle_deg"] if measured else None,
    }


def force_mae(grasps: int, seed: int) -> dict:
    """The shipped RNN and ANN on presses from worlds no training run used."""
    from sim.training.force_data import collect_presses
    from sim.training.train_force import windows
    from skills.learning.checkpoint import load_state
    from skills.learning.force_regressor import ANN_WEIGHTS, ForceANN, load_rnn, predict

    presses = [press for k in range(grasps) for press in collect_presses(seed * 100000 + k)]
    x, y = windows(presses)
    rnn, _ = load_rnn()
    ann = load_state(ForceANN(), ANN_WEIGHTS, "force-regressor")
    rnn_mae = np.abs(predict(rnn, x) - y).mean(axis=0)
    ann_mae = np.abs(predict(ann, x[:, -1]) - y).mean(axis=0)
    return {
        "rnn_mae": [round(float(v), 4) for v in rnn_mae],
        "ann_mae": [round(float(v), 4) for v in ann_mae],
        "ann_over_rnn": [round(float(a / r), 2) for a, r in zip(ann_mae, rnn_mae, strict=True)],
        "force_presses": len(presses),
        "force_seeds": [seed * 100000 + k for k in range(grasps)],
    }


def main() -> None:
    from wiring_bt.campaign_figures import wilson

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="episodes per row (default 50)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rows", default=",".join(SEED_BASE), help="comma-separated rows to run")
    parser.add_argument("--max-bend", type=float, default=60.0, help="largest bend angle drawn, deg")
    parser.add_argument("--force-grasps", type=int, default=6, help="grasps of held-out presses for the MAE (0: skip)")
    parser.add_argument(
        "--k-lat",
        type=float,
        default=0.0001,
        help="insert_wire's lateral compliance, m/N per period (default: trees/switchgear.yaml's; 0: the thesis')",
    )
    parser.add_argument(
        "--search-radius-m",
        type=float,
        default=0.0015,
        help="closed loop: insert_wire's spiral search after a stall at the mouth, m "
        "(default: trees/switchgear.yaml's; 0: off, the thesis')",
    )
    args = parser.parse_args()
    rows = [r for r in args.rows.split(",") if r]
    unknown = set(rows) - set(SEED_BASE)
    if unknown:
        parser.error(f"unknown rows {sorted(unknown)} (rows: {', '.join(SEED_BASE)})")
    jobs = []
    for row in rows:
        rng = np.random.default_rng(SEED_BASE[row])
        for k in range(args.episodes):
            bend = float(rng.uniform(5.0, args.max_bend)) if row in ("closed_loop_c1", "closed_loop_c2") else 0.0
            jobs.append((row, SEED_BASE[row] + k, bend, args.k_lat, args.search_radius_m))
    results: list[dict] = []
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for result in tqdm(pool.imap_unordered(episode, jobs), total=len(jobs), desc="episodes", file=sys.stderr):
            results.append(result)
    figures: dict = {}
    for row in rows:
        every = sorted((r for r in results if r["row"] == row), key=lambda r: r["seed"])
        done = [r for r in every if r["reached"]]  # the rate is of insertions tried
        ok = sum(r["ok"] for r in done)
        figures[row] = round(ok / len(done), 3) if done else None
        interval = wilson(ok, len(done)) or (0.0, 1.0)
        figures[f"{row}_ci95"] = [round(x, 3) for x in interval]
        figures[f"{row}_inserted_of"] = [len(done), len(every)]
        figures[f"{row}_of_all"] = round(ok / len(every), 3) if every else None  # stops before insertion count
        stopped: dict[str, int] = {}
        for r in every:
            if not r["reached"]:
                key = (r["reason"] or "?").split(":")[0]
                stopped[key] = stopped.get(key, 0) + 1
        figures[f"{row}_stopped_before_insertion"] = stopped
        times = [r["insert_s"] for r in done if r["ok"] and r["insert_s"] is not None]
        figures[f"{row}_median_insert_s"] = round(statistics.median(times), 2) if times else None
        figures[f"{row}_seeds"] = [every[0]["seed"], every[-1]["seed"]] if every else []
        reasons: dict[str, int] = {}
        for r in done:
            if not r["ok"]:
                key = (r["reason"] or "passed, but not clamped (simulator)").split(":")[0]
                reasons[key] = reasons.get(key, 0) + 1
        figures[f"{row}_failures"] = reasons
        if row in ("closed_loop_c1", "closed_loop_c2"):
            bins = {}
            for low in range(0, int(args.max_bend), 15):
                in_bin = [r for r in done if low <= r["bend_deg"] < low + 15]
                if in_bin:
                    bins[f"{low}-{low + 15}"] = [sum(r["ok"] for r in in_bin), len(in_bin)]
            figures[f"{row}_by_bend_deg"] = bins
        for r in every:
            print(json.dumps(r), file=sys.stderr)
    if args.force_grasps > 0:
        figures.update(force_mae(args.force_grasps, seed=7))
    figures["k_lat"] = args.k_lat
    figures["search_radius_m"] = args.search_radius_m
    figures["episodes"] = len(results)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
