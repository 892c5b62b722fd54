"""Built-in node types: composites, decorators and utility leaves (DESIGN §3), and the
generator-based :class:`Leaf` that skills build on (DESIGN §5).

py_trees' own composites and decorators are used where their semantics are the ones of
DESIGN §3 (sequence, selector, parallel, repeat, inverter, force_success, force_failure;
retry extends py_trees' Retry). ``timeout`` and ``wait`` run on robot time (py_trees'
Timeout reads the wall clock) and ``for_each`` stops at the first failure and exposes the
current item, so those three are ours.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, ClassVar

import py_trees
from py_trees.common import ParallelPolicy, Status

from .blackboard import MissingKey, references
from .context import TIME_EPS_S, Clock, RunContext
from .errors import NodeError
from .registry import REQUIRED, UNSET, NodeType, Param, Registry


class SkillFailure(Exception):
    """Raised inside a leaf's work to end it with FAILURE and this reason."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def _context(kwargs: Mapping[str, Any], node: py_trees.behaviour.Behaviour) -> RunContext:
    context = kwargs.get("context")
    if not isinstance(context, RunContext):
        raise TypeError(f"{node.name}: setup() needs context=RunContext(...)")
    return context


def report_failure(node: Any, reason: str) -> None:
    """Record a node's own failure reason: its feedback message and a ``node.failure`` event."""
    node.failure_reason = reason
    node.feedback_message = reason
    skill = node.NAME if getattr(node, "REPORTS", False) else None
    node.context.events.emit("node.failure", node_path=node.node_path, reason=reason, skill=skill)


def failure_reason_of(node: py_trees.behaviour.Behaviour) -> tuple[py_trees.behaviour.Behaviour, str] | None:
    """The deepest failed node below (or at) ``node`` that gave a reason, with the reason."""
    for candidate in node.iterate():  # children before parents
        reason = getattr(candidate, "failure_reason", None)
        if candidate.status == Status.FAILURE and reason:
            return candidate, reason
    return None


class Leaf(py_trees.behaviour.Behaviour):
    """A leaf whose work is ``run(**params)``: a generator, or a plain method for instant work.

    Each ``yield`` ends the tick with RUNNING, ``return`` ends it with SUCCESS, and
    ``raise SkillFailure(reason)`` with FAILURE and the reason. Params are resolved from
    the blackboard at the first tick of each activation. When pre-empted
    (``terminate(INVALID)``) the generator is closed, so its ``finally:`` blocks run, and
    then :meth:`halt` brings whatever it commanded to a controlled stop.

    Subclasses declare ``NAME``, ``PARAMS`` and a docstring whose first line is the doc.
    """

    NAME: ClassVar[str] = ""
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    NEEDS_ROBOT: ClassVar[bool] = False
    # Emit skill.start / skill.success / skill.halted events (failures are always reported).
    REPORTS: ClassVar[bool] = False
    _generator: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls._generator = inspect.isgeneratorfunction(cls.run)

    def __init__(self, name: str, params: Mapping[str, Any] | None = None):
        super().__init__(name=name)
        self.params: dict[str, Any] = dict(params or {})
        self._dynamic = [k for k, v in self.params.items() if next(references(v), None) is not None]
        self._index = {p.name: p for p in self.PARAMS}
        self.node_path = name
        self.failure_reason: str | None = None
        self.context: RunContext = RunContext()
        self._work: Iterator[None] | None = None

    @classmethod
    def node_type(cls, origin: str = "wiring_bt") -> NodeType:
        doc = (inspect.getdoc(cls) or "").strip().splitlines()
        return NodeType(
            name=cls.NAME,
            kind="leaf",
            doc=doc[0] if doc else "",
            params=cls.PARAMS,
            factory=lambda name, params, children: cls(name, params),
            needs_robot=cls.NEEDS_ROBOT,
            check=cls.check_params,
            origin=origin,
        )

    @classmethod
    def check_params(cls, params: Mapping[str, Any]) -> list[str]:
        """Extra checks of the literal params given in the tree file; messages."""
        return []

    @property
    def clock(self) -> Clock:
        return self.context.clock

    def run(self, **params: Any) -> Iterator[None] | None:
        """The work of one activation (override)."""
        return None

    def halt(self) -> None:
        """Bring commanded motion to a controlled stop after pre-emption (override)."""

    # py_trees lifecycle ----------------------------------------------------------------
    def setup(self, **kwargs: Any) -> None:
        self.context = _context(kwargs, self)

    def initialise(self) -> None:
        self.failure_reason = None
        self.feedback_message = ""
        self._work = None
        if self.REPORTS:
            self.context.events.emit("skill.start", node_path=self.node_path, skill=self.NAME)

    def update(self) -> Status:
        try:
            if self._work is None:
                params = self._resolve() if self._dynamic else self.params
                if not self._generator:
                    self.run(**params)
                    return self._finish(Status.SUCCESS)
                self._work = self.run(**params)
            next(self._work)
        except StopIteration:
            return self._finish(Status.SUCCESS)
        except SkillFailure as failure:
            report_failure(self, failure.reason)
            return self._finish(Status.FAILURE)
        except NodeError:
            raise
        except Exception as exc:
            raise NodeError(self.node_path, exc) from exc
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        was_running = self.status == Status.RUNNING
        work, self._work = self._work, None
        if new_status == Status.INVALID and was_running:
            if work is not None:
                work.close()
            self.halt()
            if self.REPORTS:
                self.context.events.emit("skill.halted", node_path=self.node_path, skill=self.NAME)

    # helpers ----------------------------------------------------------------------------
    def _finish(self, status: Status) -> Status:
        self._work = None
        if self.REPORTS and status == Status.SUCCESS:
            self.context.events.emit("skill.success", node_path=self.node_path, skill=self.NAME)
        return status

    def _resolve(self) -> dict[str, Any]:
        params = dict(self.params)
        for name in self._dynamic:
            try:
                value = self.context.blackboard.resolve(params[name])
            except MissingKey as exc:
                raise SkillFailure(f"param '{name}': {exc}") from None
            declared = self._index.get(name)
            problem = declared.check_resolved(value) if declared else None
            if problem:
                raise SkillFailure(f"param '{name}' = {params[name]!r}: {problem}")
            params[name] = value
        return params

    def sleep(self, seconds: float) -> Iterator[None]:
        """Yield until ``seconds`` of robot time have passed (use with ``yield from``)."""
        end = self.clock.now_s + seconds
        while self.clock.now_s < end - TIME_EPS_S:
            yield


# utility leaves -----------------------------------------------------------------------------


class Succeed(Leaf):
    """Succeed at once."""

    NAME = "succeed"

    def update(self) -> Status:  # the shortest path: no params to resolve, nothing to run
        return Status.SUCCESS


class Fail(Leaf):
    """Fail at once, with a reason."""

    NAME = "fail"
    PARAMS = (Param("reason", "str", "fail node reached", "the failure reason recorded"),)

    def run(self, reason: str) -> None:
        raise SkillFailure(reason)

    def update(self) -> Status:
        if self._dynamic:  # "{key}" in the reason: resolved (and its problems reported) by run()
            return super().update()
        report_failure(self, self.params["reason"])
        return Status.FAILURE


class Wait(Leaf):
    """Stay RUNNING for a span of robot time, then succeed."""

    NAME = "wait"
    PARAMS = (Param("seconds", "float", REQUIRED, "robot time to wait", minimum=0.0),)

    def run(self, seconds: float) -> Iterator[None]:
        yield from self.sleep(seconds)


class SetValue(Leaf):
    """Write a value (literal or {ref}) to a blackboard key."""

    NAME = "set"
    PARAMS = (
        Param("key", "key", REQUIRED, "the blackboard key written", writes=True),
        Param("value", "any", REQUIRED, "the value, or '{key}' to copy another entry"),
    )

    def run(self, key: str, value: Any) -> None:
        self.context.blackboard.set(key, value)


class Check(Leaf):
    """Succeed when a blackboard entry equals a value, or exists (or not)."""

    NAME = "check"
    PARAMS = (
        Param("key", "path", REQUIRED, "the blackboard key (or key.field) checked", reads=True),
        Param("equals", "any", UNSET, "succeed when the entry equals this"),
        Param("exists", "bool", UNSET, "succeed when the entry exists (true) or not (false)"),
    )

    @classmethod
    def check_params(cls, params: Mapping[str, Any]) -> list[str]:
        if ("equals" in params) == ("exists" in params):
            return ["give exactly one of 'equals' and 'exists'"]
        return []

    def run(self, key: str, equals: Any = UNSET, exists: Any = UNSET) -> None:
        blackboard = self.context.blackboard
        try:
            value = blackboard.lookup(key)
            present = True
        except MissingKey as exc:
            value, present, missing = None, False, str(exc)
        if exists is not UNSET:
            if present != exists:
                raise SkillFailure(
                    f"'{key}' is {'set' if present else 'not set'}, expected it {'' if exists else 'un'}set"
                )
            return
        if not present:
            raise SkillFailure(missing)
        if value != equals:
            raise SkillFailure(f"'{key}' is {value!r}, expected {equals!r}")


class Log(Leaf):
    """Record a message ({ref} placeholders filled in) and succeed."""

    NAME = "log"
    PARAMS = (
        Param("message", "str", REQUIRED, "the text; '{key.field}' is replaced by its value"),
        Param("level", "str", "info", "severity", choices=("info", "warning", "error")),
    )

    def run(self, message: str, level: str) -> None:
        self.context.events.emit("log.message", node_path=self.node_path, message=message, level=level)


# decorators ---------------------------------------------------------------------------------


class Inverter(py_trees.decorators.Inverter):
    """py_trees' Inverter that keeps the run's failures true: a failure below it that it
    turns into success is withdrawn from the summary's ``failures`` (``node.absorbed``), and
    a success it turns into failure is reported, with a reason."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour):
        super().__init__(name=name, child=child)
        self.failure_reason: str | None = None
        self.context = RunContext()
        self.node_path = name

    def setup(self, **kwargs: Any) -> None:
        self.context = _context(kwargs, self)

    def initialise(self) -> None:
        self.failure_reason = None

    def update(self) -> Status:
        status = super().update()
        if status == Status.FAILURE:
            report_failure(self, f"'{self.decorated.name}' succeeded, and it is inverted")
        elif status == Status.SUCCESS and self.decorated.status == Status.FAILURE:
            self.context.events.emit("node.absorbed", node_path=self.node_path, level="debug")
        return status


class Retry(py_trees.decorators.Retry):
    """py_trees' Retry that also writes the attempt number (1-based) and reports attempts."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, attempts: int, as_key: str | None):
        super().__init__(name=name, child=child, num_failures=attempts)
        self.as_key = as_key
        self.attempt = 0
        self.failure_reason: str | None = None
        self.context = RunContext()
        self.node_path = name

    def setup(self, **kwargs: Any) -> None:
        self.context = _context(kwargs, self)

    def initialise(self) -> None:
        super().initialise()
        self.failure_reason = None
        self._begin(1)

    def _begin(self, attempt: int) -> None:
        self.attempt = attempt
        if self.as_key:
            self.context.blackboard.set(self.as_key, attempt)
        self.context.scope.set(self, attempt=attempt)

    def terminate(self, new_status: Status) -> None:
        if new_status != Status.SUCCESS:  # a try that succeeded stays in scope for the rest of its item
            self.context.scope.clear(self)

    def update(self) -> Status:
        status = super().update()
        if self.decorated.status == Status.FAILURE:
            found = failure_reason_of(self.decorated)
            reason = found[1] if found else f"{self.decorated.name} failed"
            if status == Status.RUNNING:
                self.context.events.emit(
                    "retry.attempt_failed",
                    node_path=self.node_path,
                    attempt=self.attempt,
                    attempts=self.num_failures,
                    reason=reason,
                )
                self._begin(self.attempt + 1)
            else:
                report_failure(self, f"all {self.num_failures} attempts failed; last: {reason}")
        return status


class Timeout(py_trees.decorators.Decorator):
    """Fail, halting the child, when it is still RUNNING after ``seconds`` of robot time."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, seconds: float):
        super().__init__(name=name, child=child)
        self.seconds = seconds
        self.started_s = 0.0
        self.failure_reason: str | None = None
        self.context = RunContext()
        self.node_path = name

    def setup(self, **kwargs: Any) -> None:
        self.context = _context(kwargs, self)

    def initialise(self) -> None:
        self.started_s = self.context.clock.now_s
        self.failure_reason = None
        self.feedback_message = ""

    def update(self) -> Status:
        status = self.decorated.status
        if status != Status.RUNNING:
            return status
        if self.context.clock.now_s - self.started_s >= self.seconds - TIME_EPS_S:
            report_failure(self, f"timed out after {self.seconds:g} s")
            return Status.FAILURE
        return Status.RUNNING


class ForEach(py_trees.decorators.Decorator):
    """Run the child once per item, the item under ``as_key``; stop at the first failure."""

    def __init__(
        self,
        name: str,
        child: py_trees.behaviour.Behaviour,
        items: Any,
        as_key: str,
        report: str | None = None,
    ):
        super().__init__(name=name, child=child)
        self.items_param = items
        self.as_key = as_key
        self.report = report
        self.items: list[Any] = []
        self.index = 0
        self.failure_reason: str | None = None
        self.context = RunContext()
        self.node_path = name

    def setup(self, **kwargs: Any) -> None:
        self.context = _context(kwargs, self)

    def initialise(self) -> None:
        self.failure_reason = None
        self.index = 0
        self.items = []
        try:
            items = self.context.blackboard.resolve(self.items_param)
        except MissingKey as exc:
            report_failure(self, f"items: {exc}")
            return
        if not isinstance(items, list | tuple):
            report_failure(self, f"items {self.items_param!r} is not a list (got {type(items).__name__})")
            return
        self.items = list(items)
        if self.items:
            self._select(0)

    def _select(self, index: int) -> None:
        self.index = index
        item = self.items[index]
        self.context.blackboard.set(self.as_key, item)
        fields: dict[str, str] = {}
        if isinstance(item, Mapping):  # a netlist row names the wire and terminal faults may be limited to
            fields = {k: str(item[k]) for k in ("wire", "terminal") if item.get(k) is not None}
        # fresh: the last item's tries are over
        self.context.scope.set(self, fresh=True, wire=fields.get("wire"), terminal=fields.get("terminal"))
        self.context.events.emit(
            "for_each.item",
            node_path=self.node_path,
            index=index + 1,
            count=len(self.items),
            item=self.items[index],
        )

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        # py_trees' Decorator.tick always ticks its child; with no items (or bad items)
        # the child must not run at all, so this one decorator decides first.
        if self.status != Status.RUNNING:
            self.initialise()
            if not self.items:
                status = Status.FAILURE if self.failure_reason else Status.SUCCESS
                self.feedback_message = self.failure_reason or "no items"
                self.stop(status)
                yield self
                return
            self.status = Status.RUNNING  # initialised: the parent tick must not re-initialise
        yield from super().tick()

    def update(self) -> Status:
        status = self.decorated.status
        if status == Status.RUNNING:
            return Status.RUNNING
        if status == Status.FAILURE:
            found = failure_reason_of(self.decorated)
            why = f": {found[1]}" if found else ""
            self._record("FAILURE", found[1] if found else f"{self.decorated.name} failed")
            for index in range(self.index + 1, len(self.items)):
                self._record("SKIPPED", "an earlier item failed", index)
            report_failure(self, f"item {self.index + 1} of {len(self.items)} failed{why}")
            return Status.FAILURE
        self._record("SUCCESS", None)
        if self.index + 1 < len(self.items):
            self._select(self.index + 1)
            return Status.RUNNING
        return Status.SUCCESS

    def terminate(self, new_status: Status) -> None:
        self.context.scope.clear_inside(self)
        if new_status == Status.INVALID and self.status == Status.RUNNING and self.items:
            self._record("HALTED", "halted before it finished")
            for index in range(self.index + 1, len(self.items)):
                self._record("SKIPPED", "halted before it started", index)

    def _record(self, status: str, reason: str | None, index: int | None = None) -> None:
        """One row of the summary table named ``report`` (e.g. ``connections``, DESIGN §9)."""
        if not self.report:
            return
        index = self.index if index is None else index
        item = self.items[index]
        row = dict(item) if isinstance(item, Mapping) else {"item": item}
        attempts = [getattr(n, "attempt", 0) for n in self.decorated.iterate() if isinstance(n, Retry)]
        tried = index == self.index and status != "SKIPPED"
        row.update(status=status, attempts=(max(attempts, default=0) or 1) if tried else 0, failure_reason=reason)
        table = self.context.resources.setdefault("summary", {}).setdefault(self.report, [])
        table.append(row)


# registration -------------------------------------------------------------------------------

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


BUILTIN_LEAVES: tuple[type[Leaf], ...] = (Succeed, Fail, Wait, SetValue, Check, Log)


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
            lambda n, p, c: Retry(n, c, p["attempts"], p.get("as")),
            [
                Param("attempts", "int", REQUIRED, "tries in all", minimum=1, remappable=False),
                Param("as", "key", UNSET, "blackboard key holding the current attempt (1-based)", writes=True),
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
