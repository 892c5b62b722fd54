"""How much a grasp holds, against Coulomb friction of the pad/wire pair.

For W1 (2 mm) and W2 (3.5 mm) picked at 2, 3 and 5 N (seed 0, lifted 10 cm): a slowly
ramped load on the wire links under the pads, along the wire, across it in the pads'
plane, and a twist about the pad normal. Slip onset: the wire moves 0.5 mm in the pads or
turns 1° about their normal. The prediction is Coulomb at the normal force the pads really
measure, N (both pads): μ·N in translation, μ·N·a/2 in torsion (a line contact of half
length a = 8 mm under the pad, uniformly loaded: each pad's μ·F·a/2). Gravity's share
along the load is counted in the load, the load applied in its sense.

    python benchmarks/grasp_hold.py [--quick]

Last line: {"pull_ratio": ..., "twist_ratio": ..., "cases": ...}, the medians of onset ÷
prediction (pull: along and across). Target: both within 0.8–1.25.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path[:] = [e for e in sys.path if Path(e or ".").resolve() != Path(__file__).resolve().parent]

from sim.grasp import PAD_WIRE_FRICTION  # noqa: E402
from sim.holdrig import MAX_RATIO, SLIP_M, TURN_DEG, measure  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="W1 at 3 N only")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    wires, grips = (["W1"], [3.0]) if args.quick else (["W1", "W2"], [2.0, 3.0, 5.0])
    print(f"seed {args.seed}; onset at {1000 * SLIP_M:g} mm or {TURN_DEG:g}°; mu = {PAD_WIRE_FRICTION}")
    print(f"{'wire':4} {'grip':>4} {'load':6} {'N':>6} {'predicted':>9} {'onset':>9} {'ratio':>6}")
    cases = measure(wires, grips, args.seed, progress=lambda case: print(case.row(), flush=True))
    # A grasp that never slipped counts at the ramp's end (a lower bound on its ratio).
    pull = [c.ratio if c.ratio is not None else MAX_RATIO for c in cases if c.direction != "twist"]
    twist = [c.ratio if c.ratio is not None else MAX_RATIO for c in cases if c.direction == "twist"]
    figures = {
        "pull_ratio": round(statistics.median(pull), 3),
        "twist_ratio": round(statistics.median(twist), 3),
        "pull_range": [round(min(pull), 3), round(max(pull), 3)],
        "twist_range": [round(min(twist), 3), round(max(twist), 3)],
        "cases": len(cases),
        "wires": wires,
        "grips_n": grips,
        "seed": args.seed,
    }
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
