"""Detection, as in thesis Fig. 2.9 and §2.5.1-2.5.3:

1. terminal position error against the number of views (2...20), on a path parallel to the
   table and on one orthogonal to it (rising along the optical axis), over several wires and
   seeds of the drawn world (each wire where its seed put it) — detect_terminal run as a
   one-node tree on the simulator, compared with the truth; a detection that fails is
   counted as failed, not averaged in;
2. the detector's mAP@0.5 and angle error on held-out self-labelled images (new scenes);
3. the grasp classifier's precision and recall on bad grasps, on held-out grasps (new
   worlds), physical grasps only: a grasp whose wire had left the fingers by the time the
   side camera looked (or that the arm could not reach) is counted apart as lost.

    python benchmarks/detect.py [--quick] [--seeds 0,1,2] [--parts positions,detector,classifier]

Last line: {"position_error_mm_10_views": ..., "detector_map50": ..., "angle_error_deg": ...,
"bad_grasp_precision": ..., "bad_grasp_recall": ...}
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import numpy as np

from wiring_bt.builtins import default_registry
from wiring_bt.runner import Runner, RunOptions, prepare

TREE = """
version: 1
name: detect_bench
backend: {{kind: pybullet, scene: switchgear, seed: {seed}}}
root:
  detect_terminal: {{wire: {wire}, views: {views}, path: {path}, min_views: 2, out: found}}
"""


def position_errors(wires: list[str], views: list[int], paths: list[str], seeds: list[int]) -> dict:
    """{path: {views: [tip error m per wire and seed, NaN where detection failed]}} from
    detect_terminal runs against the truth."""
    factory = default_registry().backend("pybullet")
    truth: dict[str, np.ndarray] = {}

    def probe(config):
        backend = factory(config)
        original_start = backend.start

        def start(faults):
            original_start(faults)
            for entry in backend.labelling_truth():
                truth[entry["wire"]] = entry["tip"]

        backend.start = start
        return backend

    results: dict = {path: {n: [] for n in views} for path in paths}
    with tempfile.TemporaryDirectory() as tmp:
        for path in paths:
            for n in views:
                for seed, wire in [(seed, wire) for seed in seeds for wire in wires]:
                    tree = Path(tmp) / "t.yaml"
                    tree.write_text(TREE.format(seed=seed, wire=wire, views=n, path=path))
                    options = RunOptions(console=None, out_dir=Path(tmp) / f"{path}-{n}-{wire}-s{seed}")
                    result = Runner(prepare(tree, options), options).run(backend_factory=probe)
                    found = [
                        json.loads(line)
                        for line in (options.out_dir / "events.jsonl").read_text().splitlines()
                        if '"detect.terminal"' in line
                    ]
                    if result.status != "SUCCESS" or not found:
                        results[path][n].append(float("nan"))
                        continue
                    results[path][n].append(float(np.linalg.norm(np.array(found[-1]["tip_m"]) - truth[wire])))
    return results


def detector_figures(images: int, seed: int) -> dict:
    from sim.training.detector_data import generate_dataset
    from sim.training.train_detector import evaluate_detector
    from skills.learning.detector import load_detector

    held_out = generate_dataset(images, seed=seed, progress=False)
    return evaluate_detector(load_detector(), held_out.images, held_out.labels)


def classifier_figures(grasps: int, on_ferrule: int, seed: int) -> dict:
    """Precision and recall on ``grasps`` new grasps drawn as the training set's are, by kind;
    and, apart, the share of ``on_ferrule`` grasps (pads wholly on the ferrule) caught: the
    band a flat pad cannot tell from a good grasp, which the fingers' opening tells."""
    from sim.training.train_grasp import (
        collect_grasps,
        metrics_of_shipped,
        p_good,
        precision_recall_bad,
        recall_by_kind,
    )
    from skills.learning.grasp_classifier import load_classifier

    model, threshold = load_classifier(), metrics_of_shipped()["threshold"]
    collected = collect_grasps(grasps, seed, progress=False)
    samples = [s for s in collected if not s.lost]
    figures = precision_recall_bad(model, samples, threshold)
    figures["recall_by_kind"] = recall_by_kind(model, samples, threshold)
    figures["lost"] = len(collected) - len(samples)
    band = collect_grasps(on_ferrule, seed + 1, progress=False, kind="on_ferrule") if on_ferrule else []
    bad_band = [s for s in band if not s.good and not s.lost]
    caught = p_good(model, bad_band) < threshold
    figures["on_ferrule"] = {"grasps": len(band), "bad": len(bad_band), "caught": int(np.sum(caught))}
    return figures


def _median_mm(errors: list[float]) -> float | None:
    """The median of the detections that succeeded, mm (None if none did)."""
    found = [e for e in errors if not np.isnan(e)]
    return round(1000 * statistics.median(found), 2) if found else None


def _failed(errors: list[float]) -> int:
    return int(sum(np.isnan(e) for e in errors))


def _cell(errors: list[float]) -> str:
    median = _median_mm(errors)
    shown = "-" if median is None else f"{median:.2f}"
    return f"{shown} ({_failed(errors)})"


PARTS = ("positions", "detector", "classifier")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer wires, views and samples (a smoke run)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the held-out images and grasps (+1000)")
    parser.add_argument("--seeds", default="", help="world seeds of the position errors (default 0,1,2; quick: 0)")
    parser.add_argument(
        "--parts", default=",".join(PARTS), help=f"which to measure, comma-separated (default: {','.join(PARTS)})"
    )
    args = parser.parse_args()
    parts = [part.strip() for part in args.parts.split(",") if part.strip()]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown or not parts:
        parser.error(f"--parts: unknown {', '.join(unknown) or '(none given)'}; choose from {', '.join(PARTS)}")
    if args.quick:
        wires, views, paths, images, grasps, on_ferrule = ["W1"], [2, 10], ["parallel"], 60, 8, 2
    else:
        wires, views, paths, images, grasps, on_ferrule = (
            ["W1", "W2", "W3", "W4"],
            [2, 4, 6, 10, 15, 20],
            ["parallel", "orthogonal"],
            600,
            120,
            20,
        )
    seeds = [int(x) for x in args.seeds.split(",")] if args.seeds else ([0] if args.quick else [0, 1, 2])
    last: dict = {}
    if "positions" in parts:
        errors = position_errors(wires, views, paths, seeds)
        runs = len(wires) * len(seeds)
        print(
            f"terminal tip position error (mm), median over {runs} detections ({', '.join(wires)} at seeds "
            f"{', '.join(map(str, seeds))}, the drawn world); failed detections in brackets"
        )
        print(f"{'views':>6}" + "".join(f"{path:>18}" for path in paths))
        for n in views:
            row = "".join(f"{_cell(errors[path][n]):>18}" for path in paths)
            print(f"{n:>6}{row}")
        print("(thesis Fig. 2.9: about 10 mm after 10-15 views, the parallel path best)")
        ten = 10 if 10 in views else views[-1]
        last |= {
            "position_error_mm_10_views": _median_mm(errors["parallel"][ten]),
            "failed_detections_10_views": _failed(errors["parallel"][ten]),
            "position_error_mm": {path: {str(n): _median_mm(v) for n, v in errors[path].items()} for path in paths},
            "failed_detections": {path: {str(n): _failed(v) for n, v in errors[path].items()} for path in paths},
            "detections_per_cell": runs,
            "world_seeds": seeds,
            "wires": wires,
        }
    if "detector" in parts:
        detector = detector_figures(images, seed=1000 + args.seed)  # scenes never trained on
        print(f"\ndetector on {detector['images']} held-out images ({detector['labels']} terminals, new scenes)")
        print(f"  mAP@0.5 {detector['map50']:.3f}   (thesis: YOLO 0.854, LOOP_10 0.99; target >= 0.95)")
        print(f"  angle error {detector['angle_error_deg']:.2f}° mean")
        last |= {
            "detector_map50": round(detector["map50"], 4),
            "angle_error_deg": round(detector["angle_error_deg"], 2),
            "held_out_images": detector["images"],
        }
    if "classifier" in parts:
        classifier = classifier_figures(grasps, on_ferrule, seed=1000 + args.seed)
        print(
            f"\ngrasp classifier on {classifier['samples']} held-out grasps ({classifier['bad']} bad; "
            f"{classifier['lost']} lost apart: the wire left the fingers, or no approach)"
        )
        precision, recall = classifier["bad_grasp_precision"], classifier["bad_grasp_recall"]
        print(f"  bad-grasp precision {precision:.3f}, recall {recall:.3f}   (target: precision 1.0, recall >= 0.9)")
        print(f"  recall by kind of bad grasp: {classifier['recall_by_kind']}")
        print(f"  of the grasps let through, {classifier['accepted_good_share']:.3f} are good")
        band = classifier["on_ferrule"]
        print(
            f"  pads wholly on the ferrule (8-12 mm from the tip, not in the set above): {band['caught']} of "
            f"{band['bad']} bad ones caught"
        )
        last |= {
            "bad_grasp_precision": round(classifier["bad_grasp_precision"], 3),
            "bad_grasp_recall": round(classifier["bad_grasp_recall"], 3),
            "held_out_grasps": classifier["samples"],
            "lost_grasps": classifier["lost"],
            "bad_grasp_recall_by_kind": classifier["recall_by_kind"],
            "accepted_good_share": round(classifier["accepted_good_share"], 3),
            "on_ferrule_grasps": classifier["on_ferrule"],
        }
    print(json.dumps(last | {"parts": parts, "seed": args.seed}))


if __name__ == "__main__":
    main()
