"""µs per tick of a 50-node tree built from YAML vs the same tree built directly with py_trees.

Both trees tick in the same process, interleaved round by round, so machine noise hits
both alike; the figure is the ratio of the medians. Also reports the full runner's cost
per tick (tick + status observation), for the same tree on the `none` backend.

    python benchmarks/engine.py [--quick]

Last line: {"yaml_vs_py_trees_tick_ratio": ..., "us_per_tick": ..., "nodes": 50, ...}
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import py_trees
import yaml
from py_trees.common import ParallelPolicy

from wiring_bt.build import build_tree
from wiring_bt.context import Clock, RunContext
from wiring_bt.runner import Runner, RunOptions, prepare
from wiring_bt.spec import load_tree

GROUPS = 7  # selector groups of 6 nodes; with the root and a 7-node parallel: 50 nodes


def tree_node() -> dict:
    """The 50-node tree as tree-file data."""
    group = {
        "selector": {
            "memory": False,
            "children": [
                {"inverter": {"child": {"succeed": {}}}},
                {"force_success": {"child": {"fail": {}}}},
                {"succeed": {}},
            ],
        }
    }
    parallel = {"parallel": {"policy": "all", "memory": False, "children": [{"succeed": {}}] * 6}}
    return {"sequence": {"memory": False, "children": [group] * GROUPS + [parallel]}}


def tree_yaml(root: dict) -> str:
    return yaml.safe_dump({"version": 1, "name": "bench50", "root": root}, sort_keys=False)


def py_trees_tree() -> py_trees.behaviour.Behaviour:
    b = py_trees.behaviours
    groups = [
        py_trees.composites.Selector(
            "selector",
            memory=False,
            children=[
                py_trees.decorators.Inverter("inverter", b.Success("succeed")),
                py_trees.decorators.FailureIsSuccess("force_success", b.Failure("fail")),
                b.Success("succeed"),
            ],
        )
        for _ in range(GROUPS)
    ]
    parallel = py_trees.composites.Parallel(
        "parallel",
        ParallelPolicy.SuccessOnAll(synchronise=False),
        children=[b.Success("succeed") for _ in range(6)],
    )
    return py_trees.composites.Sequence("sequence", memory=False, children=[*groups, parallel])


def count(root: py_trees.behaviour.Behaviour) -> int:
    return sum(1 for _ in root.iterate())


def time_ticks(tree: py_trees.trees.BehaviourTree, ticks: int) -> float:
    start = time.perf_counter()
    for _ in range(ticks):
        tree.tick()
    return (time.perf_counter() - start) / ticks * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds (a smoke run)")
    args = parser.parse_args()
    rounds, ticks = (5, 200) if args.quick else (21, 1000)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench50.yaml"
        path.write_text(tree_yaml(tree_node()))
        ours = build_tree(load_tree(path))
        ours.setup(RunContext(clock=Clock()))
        theirs = py_trees.trees.BehaviourTree(py_trees_tree())
        nodes = count(ours.root)
        assert nodes == count(theirs.root) == 50, (nodes, count(theirs.root))

        yaml_us, direct_us = [], []
        for _ in range(rounds):
            yaml_us.append(time_ticks(ours.tree, ticks))
            direct_us.append(time_ticks(theirs, ticks))
        assert ours.root.status == theirs.root.status == py_trees.common.Status.SUCCESS

        # The whole runner per tick: tick + status observation + backend step, same tree.
        runner_ticks = ticks * rounds // 4
        path.write_text(tree_yaml({"repeat": {"count": runner_ticks, "child": tree_node()}}))
        options = RunOptions(backend="none", console=None, out_dir=Path(tmp) / "run")
        result = Runner(prepare(path, options), options).run()
        runner_us = result.summary["wall_time_s"] / result.summary["ticks"] * 1e6

    yaml_median, direct_median = statistics.median(yaml_us), statistics.median(direct_us)
    ratio = yaml_median / direct_median
    print(f"50-node tree, {rounds} rounds x {ticks} ticks, interleaved (medians of the rounds)")
    print(f"{'built from':<28}{'us/tick':>10}")
    print(f"{'YAML (wiring-bt)':<28}{yaml_median:>10.1f}")
    print(f"{'py_trees directly':<28}{direct_median:>10.1f}")
    print(f"{'ratio YAML / py_trees':<28}{ratio:>10.3f}   (target <= 1.3)")
    print(
        f"{'full runner, per tick':<28}{runner_us:>10.1f}"
        f"   ({result.summary['ticks']} ticks; each records the 7 failing leaves in events.jsonl)"
    )
    print(
        json.dumps(
            {
                "yaml_vs_py_trees_tick_ratio": round(ratio, 3),
                "us_per_tick": round(yaml_median, 1),
                "py_trees_us_per_tick": round(direct_median, 1),
                "runner_us_per_tick": round(runner_us, 1),
                "nodes": nodes,
                "rounds": rounds,
                "ticks_per_round": ticks,
            }
        )
    )


if __name__ == "__main__":
    main()
