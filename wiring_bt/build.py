"""A validated :class:`~wiring_bt.spec.TreeSpec` -> a py_trees tree.

Subtrees are expanded in place (a fresh copy per use). Every behaviour built gets
``node_path`` (names from the root, ``/``-joined; a name repeated among siblings gets
``#2``, ``#3``...), and the tree keeps a :class:`NodeInfo` per behaviour: its type and the
``file:line:col`` it came from.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import py_trees

from .builtins import default_registry
from .context import RunContext
from .errors import Location
from .registry import Registry
from .spec import NodeSpec, TreeSpec


@dataclass(frozen=True)
class NodeInfo:
    """What the tree file said about a built behaviour."""

    path: str
    type: str
    kind: str
    loc: Location
    subtree: str | None = None


class WiringTree:
    """A built tree: the py_trees root plus where each node came from.

    Attributes:
        spec: the validated tree file.
        root: the py_trees root behaviour.
        info: NodeInfo by behaviour id.
    """

    def __init__(self, spec: TreeSpec, root: py_trees.behaviour.Behaviour, info: dict[Any, NodeInfo]):
        self.spec = spec
        self.root = root
        self.info = info
        self.tree = py_trees.trees.BehaviourTree(root)

    def nodes(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """Every behaviour, parents before children."""
        stack = [self.root]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(node.children))

    def path(self, node: py_trees.behaviour.Behaviour) -> str:
        return self.info[node.id].path

    def setup(self, context: RunContext) -> None:
        """Hand the run context to every node (``setup(context=...)``), children first.

        py_trees' ``BehaviourTree.setup`` arms a signal-based timeout that fails off the
        main thread, so the nodes are visited directly.
        """
        for node in self.root.iterate():
            node.setup(context=context)

    def tick(self) -> py_trees.common.Status:
        self.tree.tick()
        return self.root.status

    def halt(self) -> None:
        """Stop every RUNNING node with INVALID (their ``terminate`` brings motion to rest).

        py_trees' ``tree.shutdown()`` does not halt running behaviours; ``stop(INVALID)``
        on the root does, depth first.
        """
        if self.root.status == py_trees.common.Status.RUNNING:
            self.root.stop(py_trees.common.Status.INVALID)


def build_tree(spec: TreeSpec, registry: Registry | None = None) -> WiringTree:
    """Build the py_trees tree of a validated spec."""
    registry = registry or default_registry()
    info: dict[Any, NodeInfo] = {}
    root = _build(spec.root, spec, registry, info, parent_path="", used_names={}, subtree=None)
    return WiringTree(spec, root, info)


def _build(
    node: NodeSpec,
    spec: TreeSpec,
    registry: Registry,
    info: dict[Any, NodeInfo],
    parent_path: str,
    used_names: dict[str, int],
    subtree: str | None,
    name_override: str | None = None,
) -> py_trees.behaviour.Behaviour:
    if node.type == "subtree":
        target = node.params["tree"]
        body = spec.subtrees[target]
        # The subtree's root is named by the reference, else by its own name, else by the subtree.
        return _build(
            body,
            spec,
            registry,
            info,
            parent_path,
            used_names,
            subtree=target,
            name_override=name_override or node.name or body.name or target,
        )
    node_type = registry.get(node.type)
    base = name_override or node.name or node.type
    used_names[base] = used_names.get(base, 0) + 1
    name = base if used_names[base] == 1 else f"{base}#{used_names[base]}"
    path = f"{parent_path}/{name}" if parent_path else name
    child_names: dict[str, int] = {}
    children = [_build(child, spec, registry, info, path, child_names, subtree) for child in node.children]
    behaviour = node_type.factory(name, node.params, children)
    behaviour.node_path = path
    info[behaviour.id] = NodeInfo(path=path, type=node_type.name, kind=node_type.kind, loc=node.loc, subtree=subtree)
    return behaviour
