"""Semantics of the composites, decorators and leaves, and halting of RUNNING nodes."""

from __future__ import annotations

import pytest
from py_trees.common import Status

from tests.conftest import Scripted, ScriptedBackend
from wiring_bt.backend import BackendConfig
from wiring_bt.build import WiringTree, build_tree
from wiring_bt.context import Clock, RunContext
from wiring_bt.errors import NodeError
from wiring_bt.spec import load_tree


class Recorder:
    def __init__(self) -> None:
        self.events: list[tuple[str, dict]] = []

    def emit(self, event: str, **fields) -> None:
        self.events.append((event, fields))

    def named(self, event: str) -> list[dict]:
        return [f for e, f in self.events if e == event]


def start(tree_file, registry, text: str, blackboard=None) -> tuple[WiringTree, RunContext]:
    spec = load_tree(tree_file(text), registry, backend_kind="scripted")
    tree = build_tree(spec, registry)
    context = RunContext(clock=Clock(0.01), events=Recorder(), backend=ScriptedBackend(BackendConfig(kind="scripted")))
    for key, value in {**spec.blackboard, **(blackboard or {})}.items():
        context.blackboard.set(key, value)
    tree.setup(context)
    return tree, context


def tick_to_end(tree: WiringTree, context: RunContext, limit: int = 10_000) -> Status:
    for _ in range(limit):
        status = tree.tick()
        if status != Status.RUNNING:
            return status
        context.clock.advance()
    raise AssertionError("tree still running")


def test_retry_writes_the_attempt_and_recovers(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        root:
          retry:
            attempts: 3
            as: attempt
            child: {check: {key: attempt, equals: 3}}
        """,
    )
    assert tick_to_end(tree, context) == Status.SUCCESS
    failed = context.events.named("retry.attempt_failed")
    assert [f["attempt"] for f in failed] == [1, 2]
    assert failed[0]["reason"] == "'attempt' is 1, expected 3"
    assert context.blackboard.get("attempt") == 3


def test_retry_exhausted_reports_the_last_reason(tree_file, registry) -> None:
    tree, context = start(
        tree_file, registry, "version: 1\nroot: {retry: {attempts: 2, child: {fail: {reason: no grip}}}}\n"
    )
    assert tick_to_end(tree, context) == Status.FAILURE
    assert tree.root.failure_reason == "all 2 attempts failed; last: no grip"
    assert [f["reason"] for f in context.events.named("node.failure")] == [
        "no grip",
        "no grip",
        "all 2 attempts failed; last: no grip",
    ]


def test_timeout_runs_on_robot_time_and_halts_the_child(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        "version: 1\nroot: {timeout: {seconds: 0.5, child: {scripted: {running: 1000}}}}\n",
    )
    assert tick_to_end(tree, context) == Status.FAILURE
    assert context.clock.now_s == pytest.approx(0.5)
    assert tree.root.failure_reason == "timed out after 0.5 s"
    leaf = tree.root.children[0]
    assert leaf.status == Status.INVALID
    assert Scripted.log == ["start timeout/scripted", "finally timeout/scripted", "halt timeout/scripted"]
    assert context.events.named("skill.halted") == [{"node_path": "timeout/scripted", "skill": "scripted"}]


def test_wait_ends_exactly_after_its_seconds(tree_file, registry) -> None:
    tree, context = start(tree_file, registry, "version: 1\nroot: {wait: {seconds: 0.37}}\n")
    assert tick_to_end(tree, context) == Status.SUCCESS
    assert context.clock.ticks == 37


def test_for_each_exposes_items_and_stops_at_the_first_failure(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        blackboard:
          netlist: [{wire: W1}, {wire: W2}, {wire: W3}]
        root:
          for_each:
            items: "{netlist}"
            as: connection
            child:
              sequence:
                children:
                  - log: {message: "{connection.wire}"}
                  - inverter: {child: {check: {key: connection.wire, equals: W2}}}
        """,
    )
    assert tick_to_end(tree, context) == Status.FAILURE
    assert [f["message"] for f in context.events.named("log.message")] == ["W1", "W2"]
    assert tree.root.failure_reason == "item 2 of 3 failed: 'check' succeeded, and it is inverted"


def test_for_each_over_nothing_succeeds_without_ticking_its_child(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        "version: 1\nblackboard: {empty: []}\nroot: {for_each: {items: '{empty}', as: x, child: {fail: {}}}}\n",
    )
    assert tick_to_end(tree, context) == Status.SUCCESS
    assert tree.root.children[0].status == Status.INVALID


def test_for_each_with_a_non_list_fails_with_a_reason(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        "version: 1\nblackboard: {n: 3}\nroot: {for_each: {items: '{n}', as: x, child: {succeed: {}}}}\n",
    )
    assert tick_to_end(tree, context) == Status.FAILURE
    assert tree.root.failure_reason == "items '{n}' is not a list (got int)"


def test_parallel_one_halts_the_others_when_one_succeeds(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        root:
          parallel:
            policy: one
            children:
              - scripted: {name: slow, running: 100}
              - scripted: {name: quick, running: 3}
        """,
    )
    assert tick_to_end(tree, context) == Status.SUCCESS
    assert context.clock.ticks == 3
    assert Scripted.log == [
        "start parallel/slow",
        "start parallel/quick",
        "finally parallel/quick",
        "finally parallel/slow",
        "halt parallel/slow",
    ]


def test_a_failing_sibling_in_a_parallel_halts_the_running_subtree(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        root:
          parallel:
            children:
              - sequence:
                  children:
                    - scripted: {name: deep, running: 100}
              - sequence:
                  children:
                    - wait: {seconds: 0.05}
                    - fail: {reason: guard tripped}
        """,
    )
    assert tick_to_end(tree, context) == Status.FAILURE
    deep = next(n for n in tree.nodes() if n.name == "deep")
    assert deep.status == Status.INVALID
    assert Scripted.log[-1] == "halt parallel/sequence/deep"


def test_halt_stops_every_running_descendant(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        root:
          sequence:
            children:
              - parallel:
                  children:
                    - scripted: {name: a, running: 100}
                    - retry: {attempts: 2, child: {scripted: {name: b, running: 100}}}
        """,
    )
    for _ in range(5):
        tree.tick()
        context.clock.advance()
    assert tree.root.status == Status.RUNNING
    tree.halt()
    assert all(node.status == Status.INVALID for node in tree.nodes())
    assert sorted(line for line in Scripted.log if line.startswith("halt")) == [
        "halt sequence/parallel/a",
        "halt sequence/parallel/retry/b",
    ]


def test_params_are_remapped_at_tick_time(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        blackboard: {ticks: 0}
        root:
          sequence:
            children:
              - set: {key: ticks, value: 4}
              - scripted: {running: "{ticks}"}
        """,
    )
    assert tick_to_end(tree, context) == Status.SUCCESS
    assert context.clock.ticks == 4
    assert context.blackboard.get("scripted_out") == pytest.approx(0.04)


def test_a_remapped_value_of_the_wrong_type_fails_with_the_reason(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        "version: 1\nblackboard: {ticks: many}\nroot: {scripted: {running: '{ticks}'}}\n",
    )
    assert tick_to_end(tree, context) == Status.FAILURE
    assert tree.root.failure_reason == "param 'running' = '{ticks}': expected an integer, got string 'many'"


def test_an_exception_in_a_skill_is_wrapped_with_its_node_path(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        "version: 1\nroot: {sequence: {name: outer, children: [{scripted: {running: 0, result: raise}}]}}\n",
    )
    with pytest.raises(NodeError, match=r"^outer/scripted: RuntimeError: scripted bug$"):
        tick_to_end(tree, context)


def test_repeat_and_force_decorators(tree_file, registry) -> None:
    tree, context = start(
        tree_file,
        registry,
        """
        version: 1
        blackboard: {n: 0}
        root:
          sequence:
            children:
              - repeat: {count: 3, child: {scripted: {running: 1}}}
              - force_success: {child: {fail: {}}}
              - inverter: {child: {force_failure: {child: {succeed: {}}}}}
        """,
    )
    assert tick_to_end(tree, context) == Status.SUCCESS
    assert Scripted.log.count("start sequence/repeat/scripted") == 3


def test_chance_draws_the_same_coins_for_a_seed_and_other_coins_for_another(tree_file, registry) -> None:
    text = """
        version: 1
        root:
          repeat:
            count: 40
            child: {force_success: {child: {chance: {p: 0.3, reason: tails}}}}
        """

    def tails(seed: int) -> list[str]:
        tree, context = start(tree_file, registry, text)
        context.seed = seed
        assert tick_to_end(tree, context) == Status.SUCCESS
        reasons = [f["reason"] for f in context.events.named("node.failure")]
        assert all(r.startswith("tails (drew ") and r.endswith(", p = 0.3)") for r in reasons)
        return reasons

    first, again, other = tails(1), tails(1), tails(2)
    assert first == again
    assert first != other
    assert 15 < len(first) < 40  # about 28 of 40 come up tails
