"""The campaign layer's cost and gain: N switchgear episodes (seeds 0..N-1) run three ways in
the same run, on the same machine:

1. plain sequential ``wiring-bt run --seed S`` calls, one process each (the baseline);
2. ``wiring-bt campaign --workers 1`` (the same work through Ray: its overhead);
3. ``wiring-bt campaign --workers 2`` (the speed-up on two cores).

    python benchmarks/campaign.py [--episodes 8] [--quick]

Reports the wall time of each, ``overhead_ratio`` = (2) / (1) and ``speedup_2_workers`` =
(2) / (3), and checks that the campaign's rows say what the plain runs said (status and
reason per seed; ``rows_unlike_plain_runs`` lists the seeds that did not, by worker
count). Last line: {"speedup_2_workers": ..., "overhead_ratio": ..., "episodes": ...}.
Targets (issue 12): speed-up >= 1.7 on 2 cores, overhead <= 1.10.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TREE = REPO / "trees" / "switchgear.yaml"


def wiring_bt(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "wiring_bt", *args], cwd=cwd, capture_output=True, text=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--quick", action="store_true", help="4 episodes")
    args = parser.parse_args()
    episodes = 4 if args.quick else args.episodes
    seeds = list(range(episodes))
    work = Path(tempfile.mkdtemp(prefix="wiring-bt-bench-campaign-"))
    mismatched: dict[int, list[int]] = {}
    try:
        t0 = time.perf_counter()
        plain = {}
        for seed in seeds:
            wiring_bt("run", str(TREE), "--seed", str(seed), "--out", f"plain/s{seed}", "--quiet", cwd=work)
            summary = json.loads((work / "plain" / f"s{seed}" / "summary.json").read_text())
            plain[seed] = (summary["status"], summary["reason"])
            print(f"plain s{seed}: {summary['status']}  {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        sequential_s = time.perf_counter() - t0

        timings: dict[int, float] = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            done = wiring_bt(
                "campaign", str(TREE), "--seeds", f"0-{episodes - 1}", "--workers", str(workers),
                "--out", f"w{workers}", cwd=work,
            )  # fmt: skip
            timings[workers] = time.perf_counter() - t0
            if done.returncode not in (0, 1):
                sys.exit(f"campaign --workers {workers} failed ({done.returncode}): {done.stderr[-2000:]}")
            rows = [json.loads(line) for line in (work / f"w{workers}" / "episodes.jsonl").read_text().splitlines()]
            differ = sorted(r["seed"] for r in rows if plain[r["seed"]] != (r["status"], r["reason"]))
            mismatched[workers] = differ + sorted(set(seeds) - {r["seed"] for r in rows})
            print(
                f"campaign --workers {workers}: {timings[workers]:.1f} s, seeds unlike the plain runs: "
                f"{mismatched[workers]}",
                file=sys.stderr,
            )
    finally:
        if any(mismatched.values()):
            print(f"kept for a look: {work}", file=sys.stderr)
        else:
            shutil.rmtree(work, ignore_errors=True)

    print(f"{'way':<28}{'wall s':>10}{'per episode s':>16}")
    for name, wall in (
        ("sequential wiring-bt run", sequential_s),
        ("campaign --workers 1", timings[1]),
        ("campaign --workers 2", timings[2]),
    ):
        print(f"{name:<28}{wall:>10.1f}{wall / episodes:>16.1f}")
    ok = sum(status == "SUCCESS" for status, _ in plain.values())
    print(
        json.dumps(
            {
                "speedup_2_workers": round(timings[1] / timings[2], 3),
                "overhead_ratio": round(timings[1] / sequential_s, 3),
                "episodes": episodes,
                "seeds": [seeds[0], seeds[-1]],
                "sequential_s": round(sequential_s, 1),
                "workers_1_s": round(timings[1], 1),
                "workers_2_s": round(timings[2], 1),
                "runs_ok": ok,
                "rows_unlike_plain_runs": mismatched,
            }
        )
    )


if __name__ == "__main__":
    main()
