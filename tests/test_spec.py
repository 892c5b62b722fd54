"""Tree-file parsing: locations, includes, aliases, defaults, remapping and key checks."""

from __future__ import annotations

import pytest

from wiring_bt.blackboard import Blackboard, MissingKey, references, whole_reference
from wiring_bt.build import build_tree
from wiring_bt.errors import TreeError
from wiring_bt.spec import load_tree


def _messages(exc: TreeError) -> list[str]:
    return [p.message for p in exc.problems]


def test_every_node_keeps_file_line_col(tree_file, registry) -> None:
    path = tree_file(
        """
        version: 1
        root:
          sequence:
            children:
              - succeed: {}
              - wait: {seconds: 0.5}
        """
    )
    spec = load_tree(path, registry)
    root = spec.root
    assert (root.loc.line, root.loc.col) == (3, 3)
    assert [(c.type, c.loc.line, c.loc.col) for c in root.children] == [("succeed", 5, 9), ("wait", 6, 9)]
    assert root.children[1].param_loc("seconds").line == 6
    assert root.params == {"memory": True}  # defaults filled in


def test_includes_bring_subtrees_relative_to_the_including_file(tree_file, registry) -> None:
    tree_file(
        """
        version: 1
        include: deeper/more.yaml
        subtrees:
          grasp: {subtree: approach}
        """,
        "lib/common.yaml",
    )
    tree_file(
        """
        version: 1
        subtrees:
          approach: {wait: {seconds: 0.1}}
        """,
        "lib/deeper/more.yaml",
    )
    path = tree_file(
        """
        version: 1
        include: [lib/common.yaml]
        root: {subtree: grasp}
        """
    )
    spec = load_tree(path, registry)
    assert sorted(spec.subtrees) == ["approach", "grasp"]
    tree = build_tree(spec, registry)
    assert [tree.info[n.id].type for n in tree.nodes()] == ["wait"]
    assert tree.root.name == "grasp"  # a subtree's root is named after the subtree


def test_include_cycle_and_name_clash_are_errors(tree_file, registry) -> None:
    tree_file("version: 1\ninclude: b.yaml\nsubtrees:\n  x: {succeed: {}}\n", "a.yaml")
    tree_file("version: 1\ninclude: a.yaml\n", "b.yaml")
    path = tree_file("version: 1\ninclude: a.yaml\nroot: {subtree: x}\nsubtrees:\n  x: {fail: {}}\n")
    with pytest.raises(TreeError) as info:
        load_tree(path, registry)
    messages = _messages(info.value)
    assert any(m.startswith("include cycle: ") and m.endswith("a.yaml") for m in messages)
    assert any(m.startswith("subtree 'x' is defined twice (also at ") for m in messages)


def test_fallback_alias_and_names(tree_file, registry) -> None:
    path = tree_file(
        """
        version: 1
        root:
          fallback:
            name: try both
            children:
              - fail: {}
              - fail: {}
              - subtree: {tree: ok, name: the ok one}
        subtrees:
          ok: {succeed: {}}
        """
    )
    tree = build_tree(load_tree(path, registry), registry)
    assert [tree.path(n) for n in tree.nodes()] == [
        "try both",
        "try both/fail",
        "try both/fail#2",
        "try both/the ok one",
    ]
    assert type(tree.root).__name__ == "Selector"


def test_duplicate_keys_and_non_node_values(tree_file, registry) -> None:
    path = tree_file(
        """
        version: 1
        root:
          sequence:
            children:
              - wait: {seconds: 1, seconds: 2}
              - succeed
              - {succeed: {}, name: x}
        """
    )
    with pytest.raises(TreeError) as info:
        load_tree(path, registry)
    assert _messages(info.value) == [
        "duplicate key 'seconds' (first given at line 5)",
        "a node is a one-key mapping: write 'succeed: {}'",
        "a node is a one-key mapping {type: params}, found keys 'succeed', 'name' (put 'name:' inside the node's params)",
    ]


def test_check_needs_exactly_one_of_equals_and_exists(tree_file, registry) -> None:
    path = tree_file("version: 1\nroot: {check: {key: a}}\nblackboard: {a: 1}\n")
    with pytest.raises(TreeError) as info:
        load_tree(path, registry)
    assert _messages(info.value) == ["check: give exactly one of 'equals' and 'exists'"]


def test_check_exists_may_name_a_key_nobody_writes(tree_file, registry) -> None:
    load_tree(tree_file("version: 1\nroot: {check: {key: maybe, exists: false}}\n"), registry)


def test_writers_make_keys_readable(tree_file, registry) -> None:
    path = tree_file(
        """
        version: 1
        blackboard: {items: [1, 2]}
        root:
          sequence:
            children:
              - for_each: {items: "{items}", as: item, child: {log: {message: "{item}"}}}
              - retry: {attempts: 2, as: n, child: {check: {key: n, equals: 2}}}
              - set: {key: copy, value: "{n}"}
              - scripted: {out: pose}
              - scripted: {}
              - log: {message: "{copy} {pose} {scripted_out}"}
        """
    )
    spec = load_tree(path, registry, backend_kind="scripted")
    assert spec.backend == {"kind": "scripted"}


def test_robot_skills_are_refused_on_the_none_backend(tree_file, registry) -> None:
    path = tree_file("version: 1\nbackend: {kind: none}\nroot: {scripted: {}}\n")
    with pytest.raises(TreeError) as info:
        load_tree(path, registry)
    assert str(info.value).endswith("3:8: skill 'scripted' needs a robot; backend 'none' has none")


def test_unknown_backend_in_file_has_did_you_mean(tree_file, registry) -> None:
    path = tree_file("version: 1\nbackend: {kind: scriptd}\nroot: {succeed: {}}\n")
    with pytest.raises(TreeError) as info:
        load_tree(path, registry)
    assert _messages(info.value) == [
        "backend.kind: unknown backend 'scriptd' (did you mean 'scripted'?) (known: none, pybullet, scripted)"
    ]


def test_version_is_required_and_checked(tree_file, registry) -> None:
    with pytest.raises(TreeError) as info:
        load_tree(tree_file("version: 2\nroot: {succeed: {}}\n"), registry)
    assert _messages(info.value) == ["unsupported format version 2 (this wiring-bt reads version 1)"]
    with pytest.raises(TreeError) as info:
        load_tree(tree_file("root: {succeed: {}}\n"), registry)
    assert _messages(info.value) == ["missing 'version: 1'"]


def test_references() -> None:
    assert whole_reference("{connection.wire}") == "connection.wire"
    assert whole_reference("wire {w}") is None
    assert list(references({"a": ["{x.y}", "text {z} and {w.v}"]})) == ["x.y", "z", "w.v"]
    board = Blackboard({"connection": {"wire": "W1", "terminal": "X1.1"}, "n": 3})
    assert board.resolve("{n}") == 3  # keeps its type
    assert board.resolve("{connection.wire} -> {connection.terminal}") == "W1 -> X1.1"
    with pytest.raises(MissingKey, match="'connection' has no field 'colour'"):
        board.resolve("{connection.colour}")
    with pytest.raises(MissingKey, match="blackboard key 'absent' is not set"):
        board.lookup("absent")
