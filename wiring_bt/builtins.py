"""The built-in node table (DESIGN §3): composites, decorators and utility leaves, and the
default registry (those plus every installed plugin).

py_trees' own composites and decorators are used where their semantics are the ones of
DESIGN §3 (sequence, selector, parallel, repeat, force_success, force_failure); inverter,
retry, timeout and for_each are ours (:mod:`wiring_bt.decorators`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import py_trees
from py_trees.common import ParallelPolicy

from .backend import NullBackend
from .decorators import ExpectContact, ForEach, Inverter, Retry, Timeout
from .leaves import BUILTIN_LEAVES
from .registry import REQUIRED, UNSET, NodeType, Param, Registry, load_plugins

__all__ = ["default_registry", "register_builtins"]


_MEMORY = Param(
    "memory",
    "bool",
    True,
    "resume at the running child (true) or re-tick from the first (false)",
    remappable=False,
)


def _composite(name: str, doc: str, factory: Any, params: Sequence[Param]) -> NodeType:
    return NodeType(name=name, kind="composite", doc=doc, params=tuple(params), factory=factory)


def _decorator(name: str, doc: str, factory: Any, params: Sequence[Param] = ()) -> NodeType:
    return NodeType(
        name=name,
        kind="decorator",
        doc=doc,
        params=tuple(params),
        factory=lambda n, p, c: factory(n, p, c[0]),
    )


def _parallel(name: str, params: Mapping[str, Any], children: list[Any]) -> py_trees.behaviour.Behaviour:
    if params["policy"] == "all":
        policy: ParallelPolicy.Base = ParallelPolicy.SuccessOnAll(synchronise=params["memory"])
    else:
        policy = ParallelPolicy.SuccessOnOne()
    return py_trees.composites.Parallel(name=name, policy=policy, children=children)


def _expanded_by_build(name: str, params: Mapping[str, Any], children: list[Any]) -> Any:
    raise AssertionError("subtree nodes are expanded in place by wiring_bt.build")


def register_builtins(registry: Registry) -> None:
    """Register the composites, decorators and utility leaves of DESIGN §3."""
    registry.register(
        _composite(
            "sequence",
            "Tick children in order; fail at the first failure, succeed when all succeed.",
            lambda n, p, c: py_trees.composites.Sequence(name=n, memory=p["memory"], children=c),
            [_MEMORY],
        )
    )
    registry.register(
        _composite(
            "selector",
            "Tick children in order until one succeeds; fail when all fail.",
            lambda n, p, c: py_trees.composites.Selector(name=n, memory=p["memory"], children=c),
            [_MEMORY],
        ),
        aliases=("fallback",),
    )
    registry.register(
        _composite(
            "parallel",
            "Tick all children every tick; fail when one fails, succeed per the policy.",
            _parallel,
            [
                Param(
                    "policy",
                    "str",
                    "all",
                    "succeed when all children succeed, or one",
                    choices=("all", "one"),
                    remappable=False,
                ),
                Param(
                    "memory",
                    "bool",
                    True,
                    "with policy all: do not re-tick children that succeeded",
                    remappable=False,
                ),
            ],
        )
    )
    registry.register(
        _decorator(
            "retry",
            "Run the child again after a failure, up to `attempts` times in all.",
            lambda n, p, c: Retry(n, c, p["attempts"], p.get("as"), p.get("if_reason")),
            [
                Param("attempts", "int", REQUIRED, "tries in all", minimum=1, remappable=False),
                Param("as", "key", UNSET, "blackboard key holding the current attempt (1-based)", writes=True),
                Param(
                    "if_reason",
                    "str",
                    UNSET,
                    "retry only a failure whose reason contains this text (e.g. collision); any other fails at once",
                    remappable=False,
                ),
            ],
        )
    )
    registry.register(
        _decorator(
            "expect_contact",
            "While the child runs, the arm's contact monitor stops only beyond `force_n` at the tool.",
            lambda n, p, c: ExpectContact(n, c, p["force_n"]),
            [
                Param(
                    "force_n",
                    "float",
                    REQUIRED,
                    "the wrist force that counts as a collision (default 10 N; joint limits scale alike)",
                    minimum=1.0,
                    maximum=100.0,
                    remappable=False,
                )
            ],
        )
    )
    registry.register(
        _decorator(
            "timeout",
            "Fail, halting the child, if it runs longer than `seconds` of robot time.",
            lambda n, p, c: Timeout(n, c, p["seconds"]),
            [Param("seconds", "float", REQUIRED, "robot time allowed", minimum=0.0, remappable=False)],
        )
    )
    registry.register(
        _decorator(
            "repeat",
            "Run the child `count` times in a row; fail at its first failure.",
            lambda n, p, c: py_trees.decorators.Repeat(name=n, child=c, num_success=p["count"]),
            [Param("count", "int", REQUIRED, "successes needed", minimum=1, remappable=False)],
        )
    )
    registry.register(
        _decorator(
            "inverter",
            "Swap the child's success and failure.",
            lambda n, p, c: Inverter(n, c),
        )
    )
    registry.register(
        _decorator(
            "force_success",
            "Succeed when the child finishes, whatever its result.",
            lambda n, p, c: py_trees.decorators.FailureIsSuccess(name=n, child=c),
        )
    )
    registry.register(
        _decorator(
            "force_failure",
            "Fail when the child finishes, whatever its result.",
            lambda n, p, c: py_trees.decorators.SuccessIsFailure(name=n, child=c),
        )
    )
    registry.register(
        _decorator(
            "for_each",
            "Run the child once per item of a list, the item under `as`; stop at the first failure.",
            lambda n, p, c: ForEach(n, c, p["items"], p["as"], p.get("report")),
            [
                Param("items", "list", REQUIRED, "the list, usually '{key}'"),
                Param("as", "key", REQUIRED, "blackboard key holding the current item", writes=True),
                Param(
                    "report",
                    "key",
                    UNSET,
                    "summary.json table of per-item outcomes (item fields, status, attempts, failure_reason)",
                    remappable=False,
                ),
            ],
        )
    )
    registry.register(
        NodeType(
            name="subtree",
            kind="leaf",
            doc="Use a subtree of this file (or an included one): `subtree: NAME`.",
            params=(Param("tree", "key", REQUIRED, "the subtree's name", remappable=False),),
            factory=_expanded_by_build,
        )
    )
    for leaf in BUILTIN_LEAVES:
        registry.register(leaf.node_type())


_default: Registry | None = None


def default_registry() -> Registry:
    """The registry with the built-in node types and all installed plugins (cached)."""
    global _default
    if _default is None:
        registry = Registry()
        register_builtins(registry)
        registry.register_backend("none", NullBackend)
        load_plugins(registry)
        _default = registry
    return _default
