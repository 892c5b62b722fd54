"""The runner: robot time, exit statuses, the run directory after success, failure,
exception and Ctrl-C, faults reaching the backend, determinism."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO, ScriptedBackend, run_cli
from wiring_bt.errors import UserError
from wiring_bt.faults import Scope
from wiring_bt.runner import Runner, RunOptions, prepare

RUN_FILES = {"summary.json", "events.jsonl", "snapshots.txt", "tree.dot"}


def run_in_process(path: Path, registry, tmp_path: Path, **options):
    opts = RunOptions(out_dir=tmp_path / "run", console=None, **options)
    return Runner(prepare(path, opts, registry), opts).run()


def events_of(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def assert_complete(run_dir: Path) -> dict:
    assert {p.name for p in run_dir.iterdir()} >= RUN_FILES
    summary = json.loads((run_dir / "summary.json").read_text())
    for key in (
        "status",
        "tree",
        "seed",
        "backend",
        "sim_time_s",
        "wall_time_s",
        "ticks",
        "faults",
        "failures",
    ):
        assert key in summary, key
    events = events_of(run_dir)
    assert events[0]["event"] == "run.start" and events[-1]["event"] == "run.end"
    assert (run_dir / "snapshots.txt").read_text().startswith("--- t=0.000 s  tick 0 ---")
    return summary


def test_demo_tree_runs_on_the_none_backend(tmp_path) -> None:
    result = run_cli("run", "trees/demo.yaml", "--backend", "none", "--out", str(tmp_path / "demo"))
    assert result.returncode == 0, result.stderr
    summary = assert_complete(tmp_path / "demo")
    assert summary["status"] == "SUCCESS"
    assert summary["backend"] == "none"
    assert [f["reason"] for f in summary["failures"]] == ["'attempt' is 1, expected 2"] * 3
    assert "SUCCESS  demo" in result.stdout
    if (tmp_path / "demo" / "tree.svg").exists():
        assert (tmp_path / "demo" / "tree.svg").read_text().lstrip().startswith("<?xml")
    # What decides a simulated run's path besides the tree and the seed: the libraries' versions.
    from importlib.metadata import version

    assert summary["libraries"]["numpy"] == version("numpy")
    assert summary["libraries"]["pybullet"] == version("pybullet")


def test_robot_time_is_exact_and_independent_of_the_wall_clock(tree_file, tmp_path) -> None:
    path = tree_file(
        "version: 1\nbackend: {kind: none}\nroot: {timeout: {seconds: 0.5, child: {wait: {seconds: 3.0}}}}\n"
    )
    result = run_cli("run", str(path), "--out", str(tmp_path / "t"))
    assert result.returncode == 1
    summary = assert_complete(tmp_path / "t")
    assert summary["status"] == "FAILURE"
    assert abs(summary["sim_time_s"] - 0.5) <= summary["period_s"]
    assert summary["wall_time_s"] < 1.0
    assert summary["reason"] == "timed out after 0.5 s"
    assert summary["failed_node"] == "timeout"
    assert summary["failures"] == [{"node": "timeout", "reason": "timed out after 0.5 s", "sim_time_s": 0.5}]


def test_max_time_fails_the_run_safely(tree_file, registry, tmp_path) -> None:
    path = tree_file("version: 1\nroot: {scripted: {running: 100000}}\n")
    result = run_in_process(path, registry, tmp_path, backend="scripted", max_time_s=0.25)
    assert result.exit_code == 1
    assert result.summary["reason"] == "--max-time 0.25 s of robot time reached"
    assert result.summary["sim_time_s"] == pytest.approx(0.25)
    backend = ScriptedBackend.instances[-1]
    assert [c[0] for c in backend.calls[-2:]] == ["safe_stop", "close"]
    assert any(e["event"] == "skill.halted" for e in events_of(result.run_dir))


def test_an_exception_leaves_a_complete_record_and_a_safe_robot(tree_file, registry, tmp_path) -> None:
    path = tree_file(
        "version: 1\nroot: {sequence: {children: [{wait: {seconds: 0.1}}, {scripted: {result: raise}}]}}\n"
    )
    result = run_in_process(path, registry, tmp_path, backend="scripted")
    assert result.status == "ERROR" and result.exit_code == 1
    summary = assert_complete(result.run_dir)
    assert summary["reason"] == "sequence/scripted: RuntimeError: scripted bug"
    assert summary["failed_node"] == "sequence/scripted"
    error = next(e for e in events_of(result.run_dir) if e["event"] == "run.error")
    assert "RuntimeError: scripted bug" in error["traceback"]
    assert [c[0] for c in ScriptedBackend.instances[-1].calls[-2:]] == ["safe_stop", "close"]


def test_faults_reach_the_backend_and_the_summary(tree_file, registry, tmp_path) -> None:
    path = tree_file("version: 1\nroot: {scripted: {running: 1}}\n")
    result = run_in_process(path, registry, tmp_path, backend="scripted", inject=["bad_grasp:wire=W1,attempt=1"])
    assert result.summary["faults"] == [{"name": "bad_grasp", "wire": "W1", "attempt": 1, "acted": 0}]
    plan = ScriptedBackend.instances[-1].faults
    assert [f.name for f in plan.active("bad_grasp", Scope(wire="W1", attempt=1))] == ["bad_grasp"]
    assert plan.active("bad_grasp", Scope(wire="W2", attempt=1)) == []
    injected = [e for e in events_of(result.run_dir) if e["event"] == "fault.injected"]
    assert injected[0]["fault"] == "bad_grasp:wire=W1,attempt=1"


def test_an_item_skipped_after_a_failure_gets_no_figures_of_the_item_that_failed(tree_file, registry, tmp_path) -> None:
    path = tree_file(
        """
        version: 1
        name: skipped_rows
        backend: {kind: none}
        blackboard:
          netlist: [{wire: W1}, {wire: W2}, {wire: W3}]
        root:
          for_each:
            items: "{netlist}"
            as: connection
            report: connections
            child:
              retry:
                name: try twice
                attempts: 2
                child:
                  sequence:
                    children:
                      - wait: {seconds: 0.1}
                      - check: {key: connection.wire, equals: W1}
        """
    )
    run_in_process(path, registry, tmp_path)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    first, second, third = summary["connections"]
    assert first["status"] == "SUCCESS" and first["attempts"] == 1 and first["robot_s"] > 0
    assert second["status"] == "FAILURE" and second["attempts_by_stage"] == {"try twice": 2}
    assert third == {"wire": "W3", "status": "SKIPPED", "attempts": 0, "failure_reason": "an earlier item failed"}


def test_the_backend_is_told_each_for_each_item_and_retry_attempt(tree_file, registry, tmp_path) -> None:
    path = tree_file(
        """
        version: 1
        blackboard:
          netlist: [{wire: W1, terminal: X1.1}, {wire: W2, terminal: X1.2}]
        root:
          sequence:
            children:
              - for_each:
                  items: "{netlist}"
                  as: connection
                  child:
                    retry:
                      attempts: 3
                      as: attempt
                      child:
                        sequence:
                          children:
                            - scripted: {running: 1}
                            - check: {key: attempt, equals: 2}
              - scripted: {running: 1}
        """
    )
    result = run_in_process(path, registry, tmp_path, backend="scripted")
    assert result.status == "SUCCESS"
    scopes = [args for call, args in ScriptedBackend.instances[-1].calls if call == "on_scope"]
    # A try that succeeded stays in scope for the rest of its item; the next item starts clean.
    assert scopes == [
        Scope("W1", "X1.1", None),
        Scope("W1", "X1.1", 1),
        Scope("W1", "X1.1", 2),
        Scope("W2", "X1.2", None),
        Scope("W2", "X1.2", 1),
        Scope("W2", "X1.2", 2),
        Scope(),
    ]


def test_a_fault_the_backend_cannot_apply_is_an_error(tree_file, registry) -> None:
    path = tree_file("version: 1\nroot: {succeed: {}}\n")
    with pytest.raises(
        UserError, match=r"backend 'scripted' cannot apply fault 'rope_tangle' \(it applies: bad_grasp\)"
    ):
        prepare(path, RunOptions(backend="scripted", inject=["rope_tangle"]), registry)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--inject", "bad_grasp"],
            "--inject bad_grasp: backend 'none' cannot apply fault 'bad_grasp' (it applies: none)",
        ),
        (["--inject", "bad_grsp"], "unknown fault 'bad_grsp' (did you mean 'bad_grasp'?)"),
        (["--backend", "nonne"], "unknown backend 'nonne' (did you mean 'none'?)"),
        (["--scene", "switchgear"], "backend 'none' has no scenes (got scene 'switchgear')"),
        (["--max-time", "-1"], "--max-time must be a positive number of seconds, got -1"),
        (["--seed", "-3"], "--seed must be >= 0, got -3"),
    ],
)
def test_bad_flags_exit_2_without_a_traceback(args, message, tmp_path) -> None:
    extra = [] if "--backend" in args else ["--backend", "none"]
    result = run_cli("run", "trees/demo.yaml", *extra, *args, "--out", str(tmp_path / "r"))
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "r").exists()


def test_a_bundled_tree_is_found_by_name(tmp_path) -> None:
    result = run_cli("run", "demo", "--backend", "none", "--quiet", "--out", str(tmp_path / "r"), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("SUCCESS  demo")
    missing = run_cli("run", "nosuchtree", cwd=tmp_path)
    assert missing.returncode == 2
    assert "nosuchtree: no such tree file (bundled trees: demo" in missing.stderr


def test_runs_are_deterministic(tmp_path) -> None:
    def stripped(run_dir: Path) -> list[dict]:
        return [{k: v for k, v in e.items() if k not in ("wall_time_s", "run_dir")} for e in events_of(run_dir)]

    for name in ("a", "b"):
        assert run_cli("run", "trees/demo.yaml", "--backend", "none", "--out", str(tmp_path / name)).returncode == 0
    assert stripped(tmp_path / "a") == stripped(tmp_path / "b")
    assert (tmp_path / "a" / "snapshots.txt").read_text() == (tmp_path / "b" / "snapshots.txt").read_text()


def test_ctrl_c_halts_records_everything_and_exits_130(tree_file, tmp_path) -> None:
    path = tree_file(
        "version: 1\nbackend: {kind: none}\nroot: {sequence: {children: [{wait: {seconds: 30}}, {succeed: {}}]}}\n"
    )
    run_dir = tmp_path / "interrupted"
    process = subprocess.Popen(
        [sys.executable, "-m", "wiring_bt.cli", "run", str(path), "--realtime", "--out", str(run_dir)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30
    while not (run_dir / "snapshots.txt").exists() or not (run_dir / "snapshots.txt").read_text():
        assert time.monotonic() < deadline, "run did not start"
        time.sleep(0.05)
    time.sleep(0.3)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=30)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    summary = assert_complete(run_dir)
    assert summary["status"] == "INTERRUPTED"
    assert summary["reason"] == "interrupted (Ctrl-C, SIGINT)"
    assert 0.2 < summary["sim_time_s"] < 30
    names = [e["event"] for e in events_of(run_dir)]
    assert "run.halt" in names
    last_snapshot = (run_dir / "snapshots.txt").read_text().split("--- ")[-1]
    assert "[*]" not in last_snapshot  # nothing left RUNNING
    assert "INTERRUPTED" in out
