"""The malformed-tree corpus: every file exits 2 from `run` and `validate`, every error is
`file:line:col: message`, no traceback; the messages are asserted word for word."""

from __future__ import annotations

import pytest

from tests.conftest import BAD_TREES, run_cli
from wiring_bt.cli import main

WRITERS = "(writers: 'blackboard:', set, 'as:' of for_each/retry, skill outputs)"

EXPECTED = {
    "unknown_node_typo.yaml": ["5:9: unknown node type 'wiat' (did you mean 'wait'?)"],
    "wrong_type.yaml": ["3:19: wait.seconds: expected a number, got string 'soon'"],
    "out_of_range.yaml": ["4:15: retry.attempts: 0 is below the minimum 1"],
    "unknown_param.yaml": [
        "4:5: timeout: unknown param 'secnds' (did you mean 'seconds'?) (accepted: seconds, name, child)"
    ],
    "missing_child.yaml": ["5:9: retry: missing 'child' (a decorator wraps one node)"],
    "unknown_subtree.yaml": [
        "3:12: unknown subtree 'conect_wire' (did you mean 'connect_wire'?) (subtrees: connect_wire)"
    ],
    "recursion.yaml": ["12:15: subtree recursion: grasp -> regrasp -> grasp"],
    "yaml_syntax.yaml": ["6:16: YAML syntax error: while parsing a flow mapping expected ',' or '}', but got ':'"],
    "python_tag.yaml": ["5:9: YAML tag '!!python/object/apply:os.system' is not allowed: tree files are plain data"],
    "missing_include.yaml": [
        "2:10: included file 'common/grasping.yaml' not found (looked for tests/trees/bad/common/grasping.yaml)",
        "4:12: unknown subtree 'grasp' (subtrees: none defined)",
    ],
    "key_never_written.yaml": [f"5:24: blackboard key 'terminal_pose' is read here but never written {WRITERS}"],
    "several_errors.yaml": [
        "3:1: unknown top-level key 'bakend' (did you mean 'backend'?) "
        "(allowed: version, name, description, backend, blackboard, root, subtrees, include)",
        "7:25: wait.seconds: -1 is below the minimum 0",
        "9:19: selector.memory: expected true or false, got string 'maybe'",
        "12:15: unknown node type 'sucseed' (did you mean 'succeed'?)",
        "13:9: for_each: missing required param 'as'",
        f"13:27: blackboard key 'netlist' is read here but never written {WRITERS}",
    ],
}


def test_corpus_is_complete() -> None:
    assert sorted(p.name for p in BAD_TREES.glob("*.yaml")) == sorted(EXPECTED)


def _expected_lines(name: str) -> list[str]:
    return [f"{BAD_TREES.relative_to(BAD_TREES.parents[2]) / name}:{line}" for line in EXPECTED[name]]


@pytest.mark.parametrize("name", sorted(EXPECTED))
@pytest.mark.parametrize("command", ["validate", "run"])
def test_bad_tree_exits_2_with_every_error(name, command, capsys, monkeypatch) -> None:
    monkeypatch.chdir(BAD_TREES.parents[2])  # messages name files relative to the working directory
    path = str(BAD_TREES.relative_to(BAD_TREES.parents[2]) / name)
    args = [command, path] + (["--backend", "none", "--out", "never-created"] if command == "run" else [])
    assert main(args) == 2
    out, err = capsys.readouterr()
    expected = _expected_lines(name)
    count = len(expected)
    assert err.splitlines() == [*expected, f"{count} problem{'s' if count > 1 else ''} found"]
    assert out == ""
    assert not (BAD_TREES.parents[2] / "never-created").exists()


def test_bad_trees_from_a_real_shell_have_no_traceback() -> None:
    paths = [str(p.relative_to(BAD_TREES.parents[2])) for p in sorted(BAD_TREES.glob("*.yaml"))]
    result = run_cli("validate", *paths, cwd=BAD_TREES.parents[2])
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    total = sum(len(v) for v in EXPECTED.values())
    assert result.stderr.splitlines()[-1] == f"{total} problems found"
    for name in EXPECTED:
        for line in _expected_lines(name):
            assert line in result.stderr.splitlines()
    run = run_cli("run", paths[0], "--backend", "none", cwd=BAD_TREES.parents[2])
    assert run.returncode == 2 and "Traceback" not in run.stderr
