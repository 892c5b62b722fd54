"""The hostile-input corpus (issue 9): every case is refused with exit 2 and a message at
the right ``file:line:col`` (or has its documented outcome), with no traceback, in bounded
time and memory. Cases that blew up memory or hung run in a child process with a memory
cap and a timeout, so that a regression fails here instead of taking the machine down."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO
from wiring_bt.cli import main
from wiring_bt.record import default_run_dir, safe_name
from wiring_bt.yamlloc import MAX_DEPTH, MAX_FILE_BYTES, MAX_YAML_NODES

MEMORY_CAP = 2 << 30  # bytes of address space for a child (torch and pinocchio need ~1 GiB)
OK_TREE = "version: 1\nbackend: {kind: none}\nroot: {succeed: {}}\n"


def _capped() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def cli(*args: str, cwd: Path, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    """``wiring-bt ARGS`` in a child with a memory cap; fails the test if it outlasts ``timeout``."""
    started = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "wiring_bt.entry", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=_capped,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        check=False,
    )
    result.seconds = time.perf_counter() - started  # type: ignore[attr-defined]
    return result


def refused(result: subprocess.CompletedProcess[str], *expected: str) -> None:
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    for text in expected:
        assert text in result.stderr, result.stderr


def write(path: Path, text: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


# 1. control characters -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("char", "code"), [("\x00", "U+0000"), ("\x07", "U+0007"), ("\x1b[31m", "U+001B")], ids=["nul", "bel", "ansi"]
)
def test_a_control_character_is_refused_where_it_stands(tmp_path, capsys, monkeypatch, char, code) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", f"version: 1\nroot:\n  wait: {{seconds: 1{char}}}\n")
    assert main(["validate", "t.yaml"]) == 2
    err = capsys.readouterr().err
    assert f"t.yaml:3:20: control character {code} is not allowed in a tree file" in err


# 2. nesting ------------------------------------------------------------------------------
@pytest.mark.parametrize("style", ["block", "flow"])
def test_nesting_past_the_limit_is_refused(tmp_path, style) -> None:
    depth = 300
    if style == "flow":
        body = "root: " + "[" * depth + "]" * depth + "\n"
    else:
        body = "root:\n" + "".join("  " * (i + 1) + "- \n" for i in range(depth))
    write(tmp_path / "t.yaml", "version: 1\n" + body)
    result = cli("validate", "t.yaml", cwd=tmp_path)
    refused(result, f"nested more than {MAX_DEPTH} levels deep (the limit)")


# 3. aliases ------------------------------------------------------------------------------
def test_billion_laughs_in_the_blackboard_is_refused_in_bounded_memory(tmp_path) -> None:
    lines = [
        "version: 1",
        "backend: {kind: none}",
        "blackboard:",
        "  a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]",
    ]
    lines += [f"  a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    lines.append("root: {succeed: {}}")
    write(tmp_path / "t.yaml", "\n".join(lines) + "\n")
    result = cli("validate", "t.yaml", cwd=tmp_path)
    refused(result, f"more than {MAX_YAML_NODES} YAML values once aliases are expanded (the limit)")


def test_a_tree_built_from_node_aliases_is_refused_in_bounded_time(tmp_path) -> None:
    lines = ["version: 1", "backend: {kind: none}", "subtrees:", "  s0: &n0 {succeed: {}}"]
    lines += [f"  s{i}: &n{i} {{sequence: {{children: [" + ", ".join([f"*n{i - 1}"] * 8) + "]}}" for i in range(1, 9)]
    lines.append("root: *n8")
    write(tmp_path / "t.yaml", "\n".join(lines) + "\n")
    result = cli("validate", "t.yaml", cwd=tmp_path)
    refused(result, "once aliases are expanded (the limit)")
    assert result.seconds < 10  # type: ignore[attr-defined]


def test_subtree_references_that_multiply_past_the_node_limit_are_refused(tmp_path, capsys, monkeypatch) -> None:
    lines = ["version: 1", "backend: {kind: none}", "subtrees:", "  s0: {succeed: {}}"]
    lines += [
        f"  s{i}: {{sequence: {{children: [" + ", ".join([f"{{subtree: s{i - 1}}}"] * 4) + "]}}" for i in range(1, 12)
    ]
    lines.append("root: {subtree: s11}")
    write(tmp_path / "t.yaml", "\n".join(lines) + "\n")
    monkeypatch.chdir(tmp_path)
    assert main(["validate", "t.yaml"]) == 2
    assert (
        "t.yaml:16:8: the tree builds more than 10000 nodes, subtrees expanded (the limit)" in capsys.readouterr().err
    )


def test_a_yaml_alias_that_is_small_is_still_fine(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(
        tmp_path / "t.yaml",
        "version: 1\nbackend: {kind: none}\nsubtrees:\n  pause: &p {wait: {seconds: 5e-1}}\n"
        "root: {sequence: {children: [*p, *p, {subtree: pause}]}}\n",
    )
    assert main(["validate", "t.yaml"]) == 0


# 4. includes of things that are not files ------------------------------------------------
@pytest.mark.parametrize("target", ["/dev/zero", "/dev/urandom", "link-to-zero", "fifo", "somedir", ""])
def test_an_include_that_is_not_a_regular_file_is_refused_at_the_include_line(tmp_path, target) -> None:
    if target == "link-to-zero":
        (tmp_path / target).symlink_to("/dev/zero")
    elif target == "fifo":
        os.mkfifo(tmp_path / target)
    elif target == "somedir":
        (tmp_path / target).mkdir()
    write(tmp_path / "t.yaml", f"version: 1\nbackend: {{kind: none}}\ninclude: ['{target}']\nroot: {{succeed: {{}}}}\n")
    result = cli("validate", "t.yaml", cwd=tmp_path, timeout=20)
    if target == "":
        refused(result, "t.yaml:3:11: an include is a path to a tree file (relative to this file)")
    elif target == "somedir":
        refused(result, "t.yaml:3:11: included file 'somedir' (somedir): is a directory, not a file")
    else:
        refused(result, f"t.yaml:3:11: included file '{target}'", "not a regular file (a device, FIFO or socket)")


def test_a_file_larger_than_the_limit_is_refused_before_it_is_parsed(tmp_path) -> None:
    children = ", ".join(["{succeed: {}}"] * 300_000)  # ~4 MB, 300 000 nodes
    write(tmp_path / "t.yaml", f"version: 1\nbackend: {{kind: none}}\nroot: {{sequence: {{children: [{children}]}}}}\n")
    result = cli("validate", "t.yaml", cwd=tmp_path)
    refused(result, f"larger than the limit of {MAX_FILE_BYTES} bytes")
    assert result.seconds < 10  # type: ignore[attr-defined]


# 5. output paths -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("out", "message"),
    [
        ("/proc/x", "cannot write the run directory /proc/x"),
        ("/dev/null", "--out /dev/null: exists and is not a directory"),
        ("afile", "--out afile: exists and is not a directory"),
        ("afile/sub", "--out afile/sub: afile is not a directory"),
        ("", "--out: an empty path"),
    ],
)
def test_run_refuses_an_output_path_that_cannot_hold_a_run_directory(
    tmp_path, capsys, monkeypatch, out, message
) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", OK_TREE)
    write(tmp_path / "afile", "x")
    with pytest.raises(SystemExit) if out == "" else _nothing() as raised:
        code = main(["run", "t.yaml", "--out", out])
    if out == "":
        code = raised.value.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "t.yaml"]  # nothing written anywhere


class _nothing:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return False


def test_show_refuses_an_output_it_cannot_write(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", OK_TREE)
    assert main(["show", "t.yaml", "-o", "/proc/x/y"]) == 2
    assert "wiring-bt: error: -o /proc/x/y: cannot write it" in capsys.readouterr().err


# 6. the same library along two paths -----------------------------------------------------
def test_a_library_included_twice_or_through_a_diamond_is_one_library(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "lib/common.yaml", "version: 1\nsubtrees:\n  pause: {wait: {seconds: 0.1}}\n")
    write(tmp_path / "lib/a.yaml", "version: 1\ninclude: common.yaml\nsubtrees:\n  a: {subtree: pause}\n")
    write(tmp_path / "lib/b.yaml", "version: 1\ninclude: ./common.yaml\nsubtrees:\n  b: {subtree: pause}\n")
    write(
        tmp_path / "t.yaml",
        "version: 1\nbackend: {kind: none}\ninclude: [lib/a.yaml, lib/b.yaml, lib/common.yaml, lib/../lib/common.yaml]\n"
        "root: {sequence: {children: [{subtree: a}, {subtree: b}, {subtree: pause}]}}\n",
    )
    assert main(["validate", "t.yaml"]) == 0, capsys.readouterr().err
    # Two different files defining one name still clash.
    write(tmp_path / "lib/other.yaml", "version: 1\nsubtrees:\n  pause: {wait: {seconds: 0.2}}\n")
    write(
        tmp_path / "u.yaml",
        "version: 1\nbackend: {kind: none}\ninclude: [lib/common.yaml, lib/other.yaml]\nroot: {subtree: pause}\n",
    )
    assert main(["validate", "u.yaml"]) == 2
    assert (
        "lib/other.yaml:3:3: subtree 'pause' is defined twice (also at lib/common.yaml:3:3)" in capsys.readouterr().err
    )


# 7. run directory names ------------------------------------------------------------------
def test_a_tree_name_cannot_move_the_run_directory_out_of_logs(tmp_path, monkeypatch) -> None:
    assert safe_name("a/../../../../tmp/x") == "a_.._.._.._.._tmp_x"
    assert safe_name("..") == "tree" and safe_name("\x1b[31mred") == "31mred"
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", "version: 1\nname: a/../../../../tmp/x\nbackend: {kind: none}\nroot: {succeed: {}}\n")
    assert main(["run", "t.yaml", "--quiet"]) == 0
    (run_dir,) = (tmp_path / "logs").iterdir()
    assert (run_dir / "summary.json").exists()
    assert default_run_dir("../../x", 0).parent == Path("logs")


# 8-10. signals ---------------------------------------------------------------------------
LONG_TREE = "version: 1\nname: long\nbackend: {kind: none}\nroot: {wait: {seconds: 600}}\n"


def _signalled(tmp_path: Path, signum: int, after_s: float) -> tuple[int, dict, str]:
    write(tmp_path / "t.yaml", LONG_TREE)
    child = subprocess.Popen(
        [sys.executable, "-m", "wiring_bt.entry", "run", "t.yaml", "--realtime", "--out", "run"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    if after_s < 0:  # once the run has started
        deadline = time.monotonic() + 30
        while not (tmp_path / "run" / "events.jsonl").exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)
    elif after_s == 0:  # the moment the run directory appears (a fixed delay races the interpreter's start)
        deadline = time.monotonic() + 30
        while not (tmp_path / "run").exists() and time.monotonic() < deadline:
            time.sleep(0.001)
    else:
        time.sleep(after_s)
    child.send_signal(signum)
    _, err = child.communicate(timeout=30)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    return child.returncode, summary, err


@pytest.mark.parametrize(
    ("signum", "name"),
    [(signal.SIGHUP, "SIGHUP, the terminal went away"), (signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "Ctrl-C, SIGINT")],
    ids=["hup", "term", "int"],
)
def test_a_signal_during_a_run_halts_it_and_writes_the_record_naming_the_signal(tmp_path, signum, name) -> None:
    code, summary, err = _signalled(tmp_path, signum, after_s=-1)
    assert code == 130, err
    assert summary["status"] == "INTERRUPTED"
    assert summary["reason"] == f"interrupted ({name})"
    events = [json.loads(line)["event"] for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert "run.halt" in events and events[-1] == "run.end"
    assert "Traceback" not in err


def test_ctrl_c_in_the_first_moments_still_leaves_a_complete_record(tmp_path) -> None:
    code, summary, err = _signalled(tmp_path, signal.SIGINT, after_s=0.0)
    assert code == 130, err
    assert "Traceback" not in err
    assert summary["status"] == "INTERRUPTED" and summary["reason"] == "interrupted (Ctrl-C, SIGINT)"
    assert summary["ticks"] == 0


# 11. numbers, versions, flags ------------------------------------------------------------
@pytest.mark.parametrize("version", ["1.0", "true"])
def test_the_format_version_is_the_whole_number_1(tmp_path, capsys, monkeypatch, version) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", f"version: {version}\nbackend: {{kind: none}}\nroot: {{succeed: {{}}}}\n")
    assert main(["validate", "t.yaml"]) == 2
    shown = {"1.0": "1.0", "true": "True"}[version]
    assert (
        f"t.yaml:1:10: unsupported format version {shown} (this wiring-bt reads version 1)" in capsys.readouterr().err
    )


def test_yaml_1_2_numbers_are_numbers(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", "version: 1\nbackend: {kind: none}\nroot: {wait: {seconds: 5e-1}}\n")
    assert main(["run", "t.yaml", "--out", "r", "--quiet"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["sim_time_s"] == pytest.approx(0.5)


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_max_time_must_be_a_positive_number(tmp_path, capsys, monkeypatch, value) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", OK_TREE)
    assert main(["run", "t.yaml", f"--max-time={value}", "--out", "r"]) == 2
    assert "--max-time must be a positive number of seconds" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


# 12-13. validate reports everything, at the include line ---------------------------------
def test_validate_reports_every_file_a_missing_one_included(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "a.yaml", "version: 1\nbackend: {kind: none}\nroot: {wiat: {}}\n")
    assert main(["validate", "a.yaml", "missing.yaml"]) == 2
    err = capsys.readouterr().err
    assert "a.yaml:3:8: unknown node type 'wiat'" in err
    assert "missing.yaml" in err


# 14. failures under an inverter ----------------------------------------------------------
def test_failures_name_the_item_that_failed_not_a_check_an_inverter_turned_into_success(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(
        tmp_path / "t.yaml",
        "version: 1\nbackend: {kind: none}\nblackboard: {items: [a, b, c]}\nroot:\n  for_each:\n"
        "    items: '{items}'\n    as: item\n    child: {inverter: {child: {check: {key: item, equals: b}}}}\n",
    )
    assert main(["run", "t.yaml", "--out", "r", "--quiet"]) == 1
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["failed_node"] == "for_each/inverter"
    assert [f["node"] for f in summary["failures"]] == ["for_each/inverter", "for_each"]
    assert summary["failures"][1]["reason"] == "item 2 of 3 failed: 'check' succeeded, and it is inverted"
    assert summary["failures_total"] == 2


# 15. robot time --------------------------------------------------------------------------
def test_sim_time_is_the_time_of_the_last_tick_and_excludes_braking(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    write(tmp_path / "t.yaml", "version: 1\nbackend: {kind: none}\nroot: {wait: {seconds: 0.25}}\n")
    assert main(["run", "t.yaml", "--out", "r", "--quiet"]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["ticks"] == 26  # at 0, 0.01, ..., 0.25 s
    assert summary["sim_time_s"] == pytest.approx((summary["ticks"] - 1) * summary["period_s"])
    assert summary["brake_s"] == 0.0
