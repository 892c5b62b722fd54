"""Tree files (DESIGN §3) -> a validated :class:`TreeSpec`; every node keeps its location.

Nothing moves before this passes: all problems of a file and its includes are gathered
and raised together as one :class:`~wiring_bt.errors.TreeError`, each as
``file:line:col: message``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .blackboard import KEY_RE, references
from .builtins import default_registry
from .errors import Location, Problem, TreeError, did_you_mean
from .registry import UNSET, NodeType, Registry
from .yamlloc import LocDict, LocList, load_yaml, plain

FORMAT_VERSION = 1
TOP_LEVEL_KEYS = ("version", "name", "description", "backend", "blackboard", "root", "subtrees", "include")
BACKEND_KEYS = ("kind", "scene", "seed", "period_s", "randomize")
# Keys every node accepts besides its declared params (DESIGN §3).
STRUCTURAL_KEYS = {"composite": ("name", "children"), "decorator": ("name", "child"), "leaf": ("name",)}


@dataclass
class NodeSpec:
    """One node of a tree file.

    Attributes:
        type: the canonical node-type name (aliases resolved).
        loc: where the node's type key stands.
        name: the ``name:`` given, if any.
        params: declared params, defaults filled in (literal or ``"{ref}"``).
        param_locs: where each given param's value stands.
        children: child nodes (one for a decorator).
    """

    type: str
    loc: Location
    name: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    param_locs: dict[str, Location] = field(default_factory=dict)
    children: list[NodeSpec] = field(default_factory=list)

    def param_loc(self, name: str) -> Location:
        return self.param_locs.get(name, self.loc)

    def walk(self) -> Iterator[NodeSpec]:
        yield self
        for child in self.children:
            yield from child.walk()


@dataclass
class TreeSpec:
    """A validated tree file with its included subtrees."""

    path: Path
    name: str
    description: str
    root: NodeSpec
    subtrees: dict[str, NodeSpec]
    backend: dict[str, Any]
    blackboard: dict[str, Any]
    version: int = FORMAT_VERSION
    files: tuple[Path, ...] = ()  # the tree file and every file it includes (resolved)

    def reachable(self) -> Iterator[NodeSpec]:
        """Every node the root can reach, subtrees expanded (each subtree body once)."""
        yield from _reachable(self.root, self.subtrees, set())


def _reachable(node: NodeSpec, subtrees: Mapping[str, NodeSpec], seen: set[str]) -> Iterator[NodeSpec]:
    for spec in node.walk():
        yield spec
        if spec.type == "subtree":
            target = spec.params.get("tree")
            if target in subtrees and target not in seen:
                seen.add(target)
                yield from _reachable(subtrees[target], subtrees, seen)


def display_path(path: Path) -> str:
    """A path as messages show it: relative to the working directory when below it."""
    try:
        relative = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(Path(path).absolute()) if relative.startswith("..") else relative


@dataclass
class _FileSpec:
    path: Path
    doc: LocDict
    root: NodeSpec | None
    subtrees: dict[str, NodeSpec]
    subtree_locs: dict[str, Location]


class _Parser:
    def __init__(self, registry: Registry):
        self.registry = registry
        self.problems: list[Problem] = []

    def problem(self, loc: Location, message: str) -> None:
        self.problems.append(Problem(loc, message))

    # files -------------------------------------------------------------------------------
    def parse_file(self, path: Path, include: tuple[str, Location] | None = None) -> _FileSpec | None:
        name = display_path(path)
        doc, problems = load_yaml(path, name)
        if include is not None and problems and problems[0].loc == Location(name, 1, 1) and doc is None:
            # Unreadable as a whole (missing, a directory, a device...): the include line is at fault.
            why = problems[0].message
            if why == "file not found":
                self.problem(include[1], f"included file '{include[0]}' not found (looked for {name})")
            else:
                self.problem(include[1], f"included file '{include[0]}' ({name}): {why}")
            return None
        self.problems.extend(problems)
        if doc is None:
            if not problems:
                self.problem(Location(name, 1, 1), "the file is empty: a tree file starts with 'version: 1'")
            return None
        if not isinstance(doc, LocDict):
            self.problem(Location(name, 1, 1), "a tree file is a mapping with 'version:' and 'root:'")
            return None
        for key in doc:
            if key not in TOP_LEVEL_KEYS:
                self.problem(
                    doc.key_locs[key],
                    f"unknown top-level key '{key}'{did_you_mean(str(key), TOP_LEVEL_KEYS)}"
                    f" (allowed: {', '.join(TOP_LEVEL_KEYS)})",
                )
        if "version" not in doc:
            self.problem(doc.loc, "missing 'version: 1'")
        elif type(doc["version"]) is not int or doc["version"] != FORMAT_VERSION:  # not 1.0, not true
            self.problem(
                doc.value_locs["version"],
                f"unsupported format version {doc['version']!r} (this wiring-bt reads version 1)",
            )
        root = None
        if "root" in doc:
            root = self.parse_node(doc["root"], doc.value_locs["root"])
        subtrees: dict[str, NodeSpec] = {}
        subtree_locs: dict[str, Location] = {}
        if "subtrees" in doc:
            raw = doc["subtrees"]
            if not isinstance(raw, LocDict):
                self.problem(doc.value_locs["subtrees"], "'subtrees' is a mapping of name: node")
            else:
                for sub_name, body in raw.items():
                    if not isinstance(sub_name, str) or not KEY_RE.match(sub_name):
                        self.problem(raw.key_locs[sub_name], f"bad subtree name {sub_name!r}")
                        continue
                    node = self.parse_node(body, raw.value_locs[sub_name])
                    subtree_locs[sub_name] = raw.key_locs[sub_name]
                    if node is not None:
                        subtrees[sub_name] = node
        return _FileSpec(path, doc, root, subtrees, subtree_locs)

    # nodes -------------------------------------------------------------------------------
    def parse_node(self, value: Any, loc: Location) -> NodeSpec | None:
        if value is None and any(p.loc == loc for p in self.problems):
            return None  # already reported (a rejected YAML tag loads as null)
        if not isinstance(value, LocDict) or len(value) != 1:
            if isinstance(value, LocDict) and len(value) > 1:
                keys = ", ".join(f"'{k}'" for k in value)
                hint = " (put 'name:' inside the node's params)" if "name" in value else ""
                self.problem(value.loc, f"a node is a one-key mapping {{type: params}}, found keys {keys}{hint}")
            elif isinstance(value, str) and value in self.registry:
                self.problem(loc, f"a node is a one-key mapping: write '{value}: {{}}'")
            else:
                self.problem(loc, "expected a node: a one-key mapping {type: params}")
            return None
        (written,) = value.keys()
        type_loc = value.key_locs[written]
        body = value[written]
        body_loc = value.value_locs[written]
        if not isinstance(written, str) or written not in self.registry:
            self.problem(
                type_loc,
                f"unknown node type '{written}'{did_you_mean(str(written), self.registry.names())}",
            )
            self._parse_orphans(body)
            return None
        node_type = self.registry.get(written)
        if node_type.name == "subtree" and isinstance(body, str):
            body = LocDict(tree=body)
            body.loc, body.key_locs, body.value_locs = body_loc, {"tree": body_loc}, {"tree": body_loc}
        if body is None:
            body = LocDict()
            body.loc, body.key_locs, body.value_locs = body_loc, {}, {}
        if not isinstance(body, LocDict):
            self.problem(body_loc, f"{written}: expected a mapping of params, got {_short(body)}")
            return None
        node = NodeSpec(type=node_type.name, loc=type_loc)
        self._parse_body(node, node_type, written, body)
        return node

    def _parse_orphans(self, body: Any) -> None:
        """Check the children of a node of unknown type too, so that all problems show at once."""
        if not isinstance(body, LocDict):
            return
        if isinstance(body.get("children"), LocList):
            for item, item_loc in zip(body["children"], body["children"].item_locs, strict=True):
                self.parse_node(item, item_loc)
        if "child" in body:
            self.parse_node(body["child"], body.value_locs["child"])

    def _parse_body(self, node: NodeSpec, node_type: NodeType, written: str, body: LocDict) -> None:
        allowed = [p.name for p in node_type.params] + list(STRUCTURAL_KEYS[node_type.kind])
        misspelt: set[str] = set()  # params whose misspelling was reported: not also "missing"
        for key, value in body.items():
            key_loc, value_loc = body.key_locs[key], body.value_locs[key]
            if key == "name":
                if isinstance(value, str) and value.strip():
                    node.name = value
                else:
                    self.problem(value_loc, f"{written}.name: expected a non-empty string")
            elif key == "children" and node_type.kind == "composite":
                if not isinstance(value, LocList) or not value:
                    self.problem(value_loc, f"{written}.children: expected a list of at least one node")
                    continue
                for item, item_loc in zip(value, value.item_locs, strict=True):
                    child = self.parse_node(item, item_loc)
                    if child is not None:
                        node.children.append(child)
            elif key == "child" and node_type.kind == "decorator":
                child = self.parse_node(value, value_loc)
                if child is not None:
                    node.children.append(child)
            elif key in node_type.param_index:
                param = node_type.param_index[key]
                problem = param.check(value)
                if problem:
                    self.problem(value_loc, f"{written}.{key}: {problem}")
                node.params[key] = _plain(value)
                node.param_locs[key] = value_loc
            else:
                hint = did_you_mean(str(key), allowed)
                if hint:
                    misspelt.add(hint.split("'")[1])
                shown = ", ".join(allowed)
                self.problem(key_loc, f"{written}: unknown param '{key}'{hint} (accepted: {shown})")
        if node_type.kind == "composite" and "children" not in body and "children" not in misspelt:
            self.problem(node.loc, f"{written}: missing 'children' (a list of nodes)")
        if node_type.kind == "decorator" and "child" not in body and "child" not in misspelt:
            self.problem(node.loc, f"{written}: missing 'child' (a decorator wraps one node)")
        for param in node_type.params:
            if param.name in node.params:
                continue
            if param.required:
                if param.name not in misspelt:
                    self.problem(node.loc, f"{written}: missing required param '{param.name}'")
            elif param.default is not UNSET:
                node.params[param.name] = param.default
        if node_type.check is not None:
            given = {k: v for k, v in body.items() if k in node_type.param_index}
            for message in node_type.check(given):
                self.problem(node.loc, f"{written}: {message}")


def _short(value: Any) -> str:
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str):
        return f"string {value!r}"
    return f"{type(value).__name__} {value!r}"


def load_tree(path: str | Path, registry: Registry | None = None, backend_kind: str | None = None) -> TreeSpec:
    """Read and validate a tree file and everything it includes.

    Args:
        path: the tree file.
        registry: node types and backends (default: built-ins and installed plugins).
        backend_kind: the backend it will run on, overriding the file's ``backend.kind``;
            a tree with robot skills is refused on a backend without a robot.

    Returns:
        The validated spec.

    Raises:
        TreeError: with every problem found, each ``file:line:col: message``.
    """
    registry = registry or default_registry()
    path = Path(path)
    parser = _Parser(registry)
    main = parser.parse_file(path)
    if main is None:
        raise TreeError(parser.problems)
    doc = main.doc
    subtrees, subtree_locs = dict(main.subtrees), dict(main.subtree_locs)
    loaded = {path.resolve()}
    _load_includes(parser, main, subtrees, subtree_locs, [path.resolve()], loaded)

    if main.root is None and "root" not in doc:
        parser.problem(doc.loc, "missing 'root:' (the node the tree starts from)")

    backend = _check_backend(parser, doc, registry, backend_kind)
    blackboard: dict[str, Any] = {}
    if "blackboard" in doc:
        if isinstance(doc["blackboard"], LocDict):
            for key, value in doc["blackboard"].items():
                if not isinstance(key, str) or not KEY_RE.match(key):
                    parser.problem(doc["blackboard"].key_locs[key], f"bad blackboard key {key!r}")
                blackboard[key] = _plain(value)
        else:
            parser.problem(doc.value_locs["blackboard"], "'blackboard' is a mapping of key: value")
    for key in ("name", "description"):
        if key in doc and not isinstance(doc[key], str):
            parser.problem(doc.value_locs[key], f"'{key}' is a string")

    roots = [main.root] if main.root else []
    _check_subtree_refs(parser, roots, subtrees)
    if main.root is not None:
        spec = TreeSpec(
            path=path,
            name=doc.get("name") if isinstance(doc.get("name"), str) else path.stem,
            description=doc.get("description") if isinstance(doc.get("description"), str) else "",
            root=main.root,
            subtrees=subtrees,
            backend=backend,
            blackboard=blackboard,
            files=(path.resolve(), *sorted(loaded - {path.resolve()})),
        )
        if _check_size(parser, spec):
            _check_blackboard(parser, spec)
            _check_robot(parser, spec, registry)
    if parser.problems:
        raise TreeError(parser.problems)
    return spec


def _load_includes(
    parser: _Parser,
    file: _FileSpec,
    subtrees: dict[str, NodeSpec],
    subtree_locs: dict[str, Location],
    stack: list[Path],
    loaded: set[Path],
) -> None:
    """Read ``file``'s includes, depth first. A file already read (included twice, or by two
    libraries: a diamond) is the same library, read once; two *different* files defining
    one subtree name are a clash."""
    doc = file.doc
    if "include" not in doc:
        return
    raw = doc["include"]
    items: list[tuple[Any, Location]]
    if isinstance(raw, str):
        items = [(raw, doc.value_locs["include"])]
    elif isinstance(raw, LocList):
        items = list(zip(raw, raw.item_locs, strict=True))
    else:
        parser.problem(doc.value_locs["include"], "'include' is a path or a list of paths")
        return
    for value, loc in items:
        if not isinstance(value, str) or not value.strip():
            parser.problem(loc, "an include is a path to a tree file (relative to this file)")
            continue
        target = (file.path.parent / value).resolve()
        if target in stack:
            cycle = " -> ".join(display_path(p) for p in [*stack[stack.index(target) :], target])
            parser.problem(loc, f"include cycle: {cycle}")
            continue
        if target in loaded:
            continue
        loaded.add(target)
        included = parser.parse_file(file.path.parent / value, include=(value, loc))
        if included is None:
            continue
        for name, node in included.subtrees.items():
            if name in subtree_locs:
                parser.problem(
                    included.subtree_locs[name],
                    f"subtree '{name}' is defined twice (also at {subtree_locs[name]})",
                )
                continue
            subtrees[name] = node
            subtree_locs[name] = included.subtree_locs[name]
        _load_includes(parser, included, subtrees, subtree_locs, [*stack, target], loaded)


def _check_backend(parser: _Parser, doc: LocDict, registry: Registry, override: str | None) -> dict[str, Any]:
    backend: dict[str, Any] = {}
    raw = doc.get("backend")
    if raw is not None:
        if not isinstance(raw, LocDict):
            parser.problem(doc.value_locs["backend"], "'backend' is a mapping: {kind: ..., scene: ..., seed: ...}")
        else:
            for key, value in raw.items():
                loc = raw.value_locs[key]
                if key not in BACKEND_KEYS:
                    parser.problem(
                        raw.key_locs[key],
                        f"backend: unknown key '{key}'{did_you_mean(str(key), BACKEND_KEYS)}"
                        f" (accepted: {', '.join(BACKEND_KEYS)})",
                    )
                elif key in ("kind", "scene") and not isinstance(value, str):
                    parser.problem(loc, f"backend.{key}: expected a string, got {_short(value)}")
                elif key == "randomize" and not isinstance(value, bool):
                    parser.problem(loc, f"backend.randomize: expected true or false, got {_short(value)}")
                elif key == "seed" and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
                    parser.problem(loc, f"backend.seed: expected a whole number >= 0, got {_short(value)}")
                elif key == "period_s" and (
                    not isinstance(value, int | float) or isinstance(value, bool) or not 1e-4 <= value <= 1.0
                ):
                    parser.problem(loc, f"backend.period_s: expected seconds in [0.0001, 1], got {_short(value)}")
                else:
                    backend[key] = value
            kind = backend.get("kind")
            if override is None and isinstance(kind, str) and kind not in registry.backend_names():
                known = ", ".join(registry.backend_names())
                parser.problem(
                    raw.value_locs["kind"],
                    f"backend.kind: unknown backend '{kind}'{did_you_mean(kind, registry.backend_names())}"
                    f" (known: {known})",
                )
    if override is not None:
        backend["kind"] = override
    return backend


def _check_subtree_refs(parser: _Parser, roots: list[NodeSpec], subtrees: dict[str, NodeSpec]) -> None:
    def refs(node: NodeSpec) -> Iterator[NodeSpec]:
        return (n for n in node.walk() if n.type == "subtree")

    for body in [*roots, *subtrees.values()]:
        for ref in refs(body):
            target = ref.params.get("tree")
            if isinstance(target, str) and target not in subtrees:
                known = ", ".join(sorted(subtrees)) or "none defined"
                parser.problem(
                    ref.param_loc("tree"),
                    f"unknown subtree '{target}'{did_you_mean(target, subtrees)} (subtrees: {known})",
                )

    # Recursion: depth-first over subtree references, reporting each cycle once.
    done: set[str] = set()
    reported: set[frozenset[str]] = set()

    def visit(name: str, chain: list[str]) -> None:
        if name in chain:
            cycle = [*chain[chain.index(name) :], name]
            if frozenset(cycle) not in reported:
                reported.add(frozenset(cycle))
                ref = next(r for r in refs(subtrees[chain[-1]]) if r.params.get("tree") == name)
                parser.problem(ref.loc, f"subtree recursion: {' -> '.join(cycle)}")
            return
        if name in done or name not in subtrees:
            return
        for ref in refs(subtrees[name]):
            visit(ref.params.get("tree"), [*chain, name])
        done.add(name)

    for name in sorted(subtrees):
        visit(name, [])


MAX_TREE_NODES = 10_000  # nodes the tree builds, each subtree once per reference


def _check_size(parser: _Parser, spec: TreeSpec) -> bool:
    """Refuse a tree that would build more than MAX_TREE_NODES nodes (subtree references
    nest: ten levels of two references each build a thousand copies). False if refused."""
    sizes: dict[str, int] = {}

    def size(node: NodeSpec) -> int:
        total = 0
        for spec_node in node.walk():
            total += 1
            target = spec_node.params.get("tree") if spec_node.type == "subtree" else None
            if isinstance(target, str) and target in spec.subtrees:
                if target not in sizes:
                    sizes[target] = -1  # recursion is reported elsewhere: count it once
                    sizes[target] = size(spec.subtrees[target])
                total += max(sizes[target], 0)
            if total > MAX_TREE_NODES:
                return total
        return total

    built = size(spec.root)
    if built > MAX_TREE_NODES:
        parser.problem(
            spec.root.loc, f"the tree builds more than {MAX_TREE_NODES} nodes, subtrees expanded (the limit)"
        )
        return False
    return True


def _check_blackboard(parser: _Parser, spec: TreeSpec) -> None:
    registry = parser.registry
    nodes = list(spec.reachable())
    written = set(spec.blackboard)
    for node in nodes:
        node_type = registry.get(node.type)
        for param in node_type.params:
            value = node.params.get(param.name)
            if param.writes and isinstance(value, str):
                written.add(value)
    for node in nodes:
        node_type = registry.get(node.type)
        for param in node_type.params:
            value = node.params.get(param.name)
            read = [path.split(".")[0] for path in references(value)]
            # `check: {exists: ...}` may name a key that nobody writes (DESIGN §3).
            if param.reads and isinstance(value, str) and not (node.type == "check" and "exists" in node.params):
                read.append(value.split(".")[0])
            for key in dict.fromkeys(read):
                if key not in written:
                    parser.problem(
                        node.param_loc(param.name),
                        f"blackboard key '{key}' is read here but never written"
                        f"{did_you_mean(key, written)} (writers: 'blackboard:', set, 'as:' of"
                        " for_each/retry, skill outputs)",
                    )


def _check_robot(parser: _Parser, spec: TreeSpec, registry: Registry) -> None:
    kind = spec.backend.get("kind")
    if kind not in registry.backend_names():
        return
    needing = [n for n in spec.reachable() if registry.get(n.type).needs_robot]
    if not needing or getattr(registry.backend(kind), "provides_robot", True):
        return
    for node in needing:
        parser.problem(node.loc, f"skill '{node.type}' needs a robot; backend '{kind}' has none")


_plain = plain
