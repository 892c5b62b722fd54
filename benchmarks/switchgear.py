"""The whole job: ``trees/switchgear.yaml`` (detect -> grasp -> verify -> correct -> insert ->
pull test -> release, for W1..W3) on the simulator over many seeds, each seed its own drawn
cell. A connection counts when its row says SUCCESS (it passed the pull test) and the
simulator agrees (its ferrule lies past the clamp line, clamped). Robot and wall time per
connection are the rows' ``robot_s`` and the run's wall time shared over its connections.

    python benchmarks/switchgear.py [--seeds 0-19] [--workers 2]

Last line: {"connections_ok": ..., "connections": ..., "runs_ok": ..., "runs": ...,
"median_robot_s_per_connection": ..., "median_wall_s_per_connection": ..., "seeds": [a, b]}
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
import tempfile
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]


def run(seed: int) -> dict:
    from sim.backend import PyBulletBackend
    from wiring_bt.runner import Runner, RunOptions, prepare

    clamped: dict[str, str | None] = {}

    class Inspected(PyBulletBackend):
        def close(self) -> None:
            clamped.update({name: clamp.wire for name, clamp in self.clamps.items()})
            super().close()

    with tempfile.TemporaryDirectory() as tmp:
        options = RunOptions(out_dir=Path(tmp) / "run", console=None, seed=seed)
        result = Runner(prepare(REPO / "trees" / "switchgear.yaml", options), options).run(backend_factory=Inspected)
        summary = json.loads((Path(tmp) / "run" / "summary.json").read_text())
    rows = summary.get("connections", [])
    for row in rows:
        row["ok"] = row["status"] == "SUCCESS" and clamped.get(row["terminal"]) == row["wire"]
    return {
        "seed": seed,
        "status": result.status,
        "reason": summary.get("reason"),
        "rows": rows,
        "wall_s": summary["wall_time_s"],
        "robot_s": summary["sim_time_s"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-19", help="A-B (inclusive)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    first, _, last = args.seeds.partition("-")
    seeds = list(range(int(first), int(last or first) + 1))
    results = []
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        for result in tqdm(pool.imap_unordered(run, seeds), total=len(seeds), desc="runs", file=sys.stderr):
            results.append(result)
            print(json.dumps(result), file=sys.stderr)
    rows = [row for r in results for row in r["rows"]]
    robot = [row["robot_s"] for row in rows if row["ok"] and "robot_s" in row]
    wall = [r["wall_s"] / len(r["rows"]) for r in results if r["rows"]]
    reasons: dict[str, int] = {}
    for row in rows:
        if not row["ok"]:
            key = (row.get("failure_reason") or "not clamped (simulator)").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    print(
        json.dumps(
            {
                "connections_ok": sum(row["ok"] for row in rows),
                "connections": len(rows),
                "runs_ok": sum(r["status"] == "SUCCESS" and all(row["ok"] for row in r["rows"]) for r in results),
                "runs": len(results),
                "median_robot_s_per_connection": round(statistics.median(robot), 2) if robot else None,
                "median_wall_s_per_connection": round(statistics.median(wall), 2) if wall else None,
                "failures": reasons,
                "seeds": [seeds[0], seeds[-1]],
            }
        )
    )


if __name__ == "__main__":
    main()
