"""The whole job: ``trees/switchgear.yaml`` (detect -> grasp -> verify -> correct -> insert ->
pull test -> release, for W1..W3) on the simulator over many seeds, each seed its own drawn
cell. A connection counts when its row says SUCCESS (it passed the pull test) and the
simulator agrees (its ferrule lies past the clamp line, clamped). Robot and wall time per
connection are the rows' ``robot_s`` and the run's wall time shared over its connections.

    python benchmarks/switchgear.py [--seeds 0-19] [--workers 2] [--inject FAULT] [--out DIR]

The episodes run through the campaign layer (``wiring_bt.campaign``, embedded Ray), so the
campaign directory also holds episodes.jsonl, campaign.json and report.html.

Last line: {"connections_ok": ..., "connections": ..., "runs_ok": ..., "runs": ...,
"median_robot_s_per_connection": ..., "median_wall_s_per_connection": ..., "seeds": [a, b]}
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def episode(job):
    """One seed through the campaign layer, the simulator asked at the end which terminal
    holds which wire (a connection counts only if both agree)."""
    from sim.backend import PyBulletBackend
    from wiring_bt.campaign import run_episode

    clamped: dict[str, str | None] = {}

    class Inspected(PyBulletBackend):
        def close(self) -> None:
            clamped.update({name: clamp.wire for name, clamp in self.clamps.items()})
            super().close()

    result = run_episode(job, backend_factory=Inspected)
    for row in result.row["connections"]:
        row["clamped"] = clamped.get(row["terminal"]) == row["wire"]
    return result


def main() -> None:
    from wiring_bt.campaign import Campaign, CampaignOptions, parse_seeds
    from wiring_bt.campaign_figures import read_episodes, wilson

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-19", help="A-B (inclusive)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--inject", action="append", default=[], metavar="FAULT")
    parser.add_argument("--out", type=Path, help="keep the campaign here (default: a temporary folder)")
    parser.add_argument("--resume", action="store_true", help="go on with --out")
    args = parser.parse_args()
    seeds = parse_seeds(args.seeds)
    out = args.out or Path(tempfile.mkdtemp(prefix="wiring-bt-bench-switchgear-")) / "campaign"
    options = CampaignOptions(
        tree=REPO / "trees" / "switchgear.yaml",
        seeds=seeds,
        inject=args.inject,
        workers=args.workers,
        out_dir=out,
        resume=args.resume,
    )
    Campaign(options, episode).run()
    results = [r for r in read_episodes(out) if r["seed"] in set(seeds)]
    rows = [row for r in results for row in r["connections"]]
    for row in rows:
        row["ok"] = row["status"] == "SUCCESS" and row.get("clamped", False)
    robot = [row["robot_s"] for row in rows if row["ok"] and "robot_s" in row]
    wall = [r["wall_s"] / len(r["connections"]) for r in results if r["connections"]]
    reasons: dict[str, int] = {}
    for row in rows:
        if not row["ok"]:
            key = (row.get("failure_reason") or "not clamped (simulator)").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    ok = sum(row["ok"] for row in rows)
    interval = wilson(ok, len(rows))
    print(f"campaign: {out}", file=sys.stderr)
    print(
        json.dumps(
            {
                "connections_ok": ok,
                "connections": len(rows),
                "connections_wilson95": [round(x, 3) for x in interval] if interval else None,
                "runs_ok": sum(
                    r["status"] == "SUCCESS" and all(row["ok"] for row in r["connections"]) for r in results
                ),
                "runs": len(results),
                "errors": sum(r["status"] == "ERROR" for r in results),
                "median_robot_s_per_connection": round(statistics.median(robot), 2) if robot else None,
                "median_wall_s_per_connection": round(statistics.median(wall), 2) if wall else None,
                "failures": reasons,
                "seeds": [seeds[0], seeds[-1]],
            }
        )
    )


if __name__ == "__main__":
    main()
