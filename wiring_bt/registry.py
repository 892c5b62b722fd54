"""Node types by name, each with its params declared once.

The declaration (:class:`Param`) is the single source for validation of tree files,
``wiring-bt skills`` and ``wiring-bt schema``. Skills and backends come from plugins
(entry-point groups ``wiring_bt.skills`` and ``wiring_bt.backends``); a plugin that fails
to load is an error naming it, never a silent omission, and so is a name registered twice.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import TYPE_CHECKING, Any, Literal

from .blackboard import KEY_RE, PATH_RE, whole_reference
from .errors import PluginError, UserError, did_you_mean

if TYPE_CHECKING:
    from .backend import BackendFactory

ParamType = Literal["float", "int", "bool", "str", "list", "mapping", "any", "key", "path"]
NodeKind = Literal["composite", "decorator", "leaf"]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


class _Unset:
    def __repr__(self) -> str:
        return "UNSET"


REQUIRED: Any = _Required()
# An optional param with no default: absent from the node's params unless given.
UNSET: Any = _Unset()


@dataclass(frozen=True)
class Param:
    """One declared param of a node type.

    Attributes:
        name: the key in the tree file.
        type: the value's type; ``key`` is a blackboard key name.
        default: the value when absent; ``REQUIRED`` makes it mandatory.
        doc: one line for docs and the schema.
        minimum, maximum: inclusive range for numbers.
        choices: the allowed values, if restricted.
        writes: the value names a blackboard key this node writes (an output port).
        reads: the value names a blackboard key this node reads.
        remappable: a ``"{key}"`` value is read from the blackboard at tick time.
    """

    name: str
    type: ParamType
    default: Any = REQUIRED
    doc: str = ""
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[Any, ...] | None = None
    writes: bool = False
    reads: bool = False
    remappable: bool = True

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def check(self, value: Any) -> str | None:
        """Why ``value`` is not acceptable for this param, or ``None`` when it is.

        A remappable param accepts a ``"{key}"`` reference; its value is checked at tick
        time with :meth:`check_resolved`.
        """
        if self.remappable and self.type not in ("key", "path") and whole_reference(value) is not None:
            return None
        return self.check_resolved(value)

    def check_resolved(self, value: Any) -> str | None:
        """Why a literal or resolved value is not acceptable, or ``None``."""
        problem = _type_problem(self.type, value)
        if problem:
            return problem
        if self.choices is not None and value not in self.choices:
            options = ", ".join(repr(c) for c in self.choices)
            return f"{value!r} is not one of {options}{did_you_mean(str(value), map(str, self.choices))}"
        if self.type in ("float", "int"):
            if self.minimum is not None and value < self.minimum:
                return f"{value!r} is below the minimum {self.minimum:g}"
            if self.maximum is not None and value > self.maximum:
                return f"{value!r} is above the maximum {self.maximum:g}"
        return None


_TYPE_WORDS = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "list": "a list",
    "mapping": "a mapping",
    "key": "a blackboard key name",
    "path": "a blackboard key or key.field path",
}


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, int | float):
        return f"number {value!r}"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return type(value).__name__


def _type_problem(kind: ParamType, value: Any) -> str | None:
    ok = {
        "float": isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value),
        "int": isinstance(value, int) and not isinstance(value, bool),
        "bool": isinstance(value, bool),
        "str": isinstance(value, str),
        "list": isinstance(value, list | tuple),
        "mapping": isinstance(value, Mapping),
        "key": isinstance(value, str) and KEY_RE.match(value) is not None,
        "path": isinstance(value, str) and PATH_RE.match(value) is not None,
        "any": True,
    }[kind]
    if ok:
        return None
    return f"expected {_TYPE_WORDS[kind]}, got {_describe(value)}"


@dataclass(frozen=True)
class NodeType:
    """A node type: how a tree file names it and what it accepts.

    Attributes:
        name: the type key in tree files.
        kind: composite (``children:``), decorator (``child:``) or leaf.
        doc: one line.
        params: the declared params (``name``, ``children`` and ``child`` are implicit).
        factory: builds the py_trees behaviour (see :mod:`wiring_bt.build`).
        needs_robot: refused on a backend without a robot.
        check: extra validation of the literal params, returning messages.
        origin: the plugin that registered it.
    """

    name: str
    kind: NodeKind
    doc: str
    params: tuple[Param, ...]
    factory: Callable[..., Any]
    needs_robot: bool = False
    check: Callable[[Mapping[str, Any]], list[str]] | None = None
    origin: str = "wiring_bt"
    param_index: dict[str, Param] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "param_index", {p.name: p for p in self.params})

    def param(self, name: str) -> Param | None:
        return self.param_index.get(name)


@dataclass(frozen=True)
class Trainer:
    """A learned model's training command (``wiring-bt train NAME``).

    Attributes:
        name: the model's name on the command line (``detector``, ``grasp-classifier``).
        doc: one line.
        run: called with the options as keyword arguments; returns the measured figures.
        options: the command-line options, declared like node params (``--images N``).
        origin: the plugin that registered it.
    """

    name: str
    doc: str
    run: Callable[..., Mapping[str, Any]]
    options: tuple[Param, ...] = ()
    origin: str = "wiring_bt"


class Registry:
    """Node types, backend factories and model trainers by name."""

    def __init__(self) -> None:
        self._nodes: dict[str, NodeType] = {}
        self._aliases: dict[str, str] = {}
        self._backends: dict[str, BackendFactory] = {}
        self._backend_plugins: dict[str, metadata.EntryPoint] = {}
        self._trainers: dict[str, Trainer] = {}

    # node types -------------------------------------------------------------------------
    def register(self, node_type: NodeType, aliases: Iterable[str] = ()) -> None:
        """Add a node type.

        Raises:
            PluginError: the name (or an alias) is taken.
        """
        for name in (node_type.name, *aliases):
            if name in self._nodes or name in self._aliases:
                taken = self.get(name)
                raise PluginError(f"node type '{name}' registered twice (by {taken.origin} and {node_type.origin})")
        self._nodes[node_type.name] = node_type
        for alias in aliases:
            self._aliases[alias] = node_type.name

    def get(self, name: str) -> NodeType:
        """The node type called ``name`` (aliases resolved).

        Raises:
            KeyError: unknown name.
        """
        return self._nodes[self._aliases.get(name, name)]

    def __contains__(self, name: str) -> bool:
        return name in self._nodes or name in self._aliases

    def names(self) -> list[str]:
        """All type names and aliases, sorted."""
        return sorted([*self._nodes, *self._aliases])

    def node_types(self) -> list[NodeType]:
        return sorted(self._nodes.values(), key=lambda t: t.name)

    def aliases_of(self, name: str) -> list[str]:
        return sorted(a for a, target in self._aliases.items() if target == name)

    # trainers ---------------------------------------------------------------------------
    def register_trainer(self, trainer: Trainer) -> None:
        if trainer.name in self._trainers:
            raise PluginError(f"trainer '{trainer.name}' registered twice")
        self._trainers[trainer.name] = trainer

    def trainer(self, name: str) -> Trainer:
        """The trainer called ``name``.

        Raises:
            UserError: unknown name (the message lists the known ones).
        """
        if name not in self._trainers:
            known = ", ".join(sorted(self._trainers)) or "none installed"
            raise UserError(f"unknown model '{name}'{did_you_mean(name, self._trainers)} (models: {known})")
        return self._trainers[name]

    def trainers(self) -> list[Trainer]:
        return [self._trainers[name] for name in sorted(self._trainers)]

    # backends ---------------------------------------------------------------------------
    def register_backend(self, name: str, factory: BackendFactory) -> None:
        if name in self._backends:
            raise PluginError(f"backend '{name}' registered twice")
        self._backends[name] = factory

    def register_backend_plugin(self, entry_point: metadata.EntryPoint) -> None:
        """Know a backend by name now, import it only when it is used (simulators are heavy)."""
        if entry_point.name in self._backends or entry_point.name in self._backend_plugins:
            raise PluginError(f"backend '{entry_point.name}' registered twice")
        self._backend_plugins[entry_point.name] = entry_point

    def backend(self, name: str) -> BackendFactory:
        """The factory of backend ``name``.

        Raises:
            UserError: unknown name (the message lists the known ones).
            PluginError: its plugin failed to load.
        """
        if name not in self._backends and name in self._backend_plugins:
            ep = self._backend_plugins[name]
            try:
                self._backends[name] = ep.load()
            except Exception as exc:
                raise PluginError(
                    f"backend plugin '{ep.name}' ({ep.value}) failed to load: {type(exc).__name__}: {exc}"
                ) from exc
        try:
            return self._backends[name]
        except KeyError:
            known = ", ".join(self.backend_names()) or "none registered"
            raise UserError(
                f"unknown backend '{name}'{did_you_mean(name, self.backend_names())} (known: {known})"
            ) from None

    def backend_names(self) -> list[str]:
        return sorted({*self._backends, *self._backend_plugins})


def _entry_points(group: str) -> list[metadata.EntryPoint]:
    return sorted(metadata.entry_points(group=group), key=lambda ep: ep.name)


def load_plugins(registry: Registry) -> None:
    """Register every installed skill and backend plugin.

    Backends are imported when first used (:meth:`Registry.backend`).

    Raises:
        PluginError: a skill plugin could not be imported or failed while registering.
    """
    for ep in _entry_points("wiring_bt.skills"):
        try:
            register = ep.load()
            register(registry)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(
                f"skill plugin '{ep.name}' ({ep.value}) failed to load: {type(exc).__name__}: {exc}"
            ) from exc
    for ep in _entry_points("wiring_bt.backends"):
        if ep.name not in registry.backend_names():
            registry.register_backend_plugin(ep)
