"""The generator-based :class:`Leaf` that skills and the utility leaves build on (DESIGN §5),
and how a node reports a failure (its reason in the feedback, the events and the summary)."""

from __future__ import annotations

import inspect
import itertools
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

import py_trees
from py_trees.common import Status

from .blackboard import MissingKey, references
from .context import TIME_EPS_S, Clock, RunContext
from .errors import MotionRefused, NodeError
from .registry import NodeType, Param

__all__ = ["InRun", "Leaf", "SkillFailure", "failure_reason_of", "node_context", "report_failure"]


class SkillFailure(Exception):
    """Raised inside a leaf's work to end it with FAILURE and this reason."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


def node_context(kwargs: Mapping[str, Any], node: py_trees.behaviour.Behaviour) -> RunContext:
    context = kwargs.get("context")
    if not isinstance(context, RunContext):
        raise TypeError(f"{node.name}: setup() needs context=RunContext(...)")
    return context


_FAILURES = itertools.count()  # the order failures were reported in (latest: largest)


def report_failure(node: Any, reason: str) -> None:
    """Record a node's own failure reason: its feedback message and a ``node.failure`` event."""
    node.failure_reason = reason
    node.failure_order = next(_FAILURES)
    node.feedback_message = reason
    skill = node.NAME if getattr(node, "REPORTS", False) else None
    node.context.events.emit("node.failure", node_path=node.node_path, reason=reason, skill=skill)


def _check_run_signature(cls: type[Leaf]) -> None:
    """A leaf's ``run()`` takes exactly its declared params (TypeError when it is defined):
    a param declared but not taken, or taken but never declared, is a bug found at import."""
    declared = [p.name for p in cls.PARAMS]
    taken, required, extra = [], [], False
    for name, parameter in list(inspect.signature(cls.run).parameters.items())[1:]:  # after self
        if parameter.kind is inspect.Parameter.VAR_KEYWORD:
            extra = True
        elif parameter.kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.POSITIONAL_ONLY):
            raise TypeError(f"{cls.__qualname__}.run: params are passed by name; '{name}' cannot take one")
        else:
            taken.append(name)
            if parameter.default is inspect.Parameter.empty:
                required.append(name)
    undeclared = [n for n in required if n not in declared]
    untaken = [n for n in declared if n not in taken] if not extra else []
    if undeclared or untaken:
        problems = []
        if untaken:
            problems.append(f"PARAMS declares {', '.join(untaken)} but run() does not take it")
        if undeclared:
            problems.append(f"run() needs {', '.join(undeclared)} but PARAMS does not declare it")
        raise TypeError(f"{cls.__qualname__} ({cls.NAME or 'no NAME'}): {'; '.join(problems)}")


def failure_reason_of(node: py_trees.behaviour.Behaviour) -> tuple[py_trees.behaviour.Behaviour, str] | None:
    """The deepest failed node below (or at) ``node`` that gave a reason, with the reason.

    Failing that, the node that failed last with a reason and was then reset (the deepest
    of those that failed together): a selector with memory resets its failed children while
    it runs the next one (py_trees), so when a fallback such as a put-back ran after a
    failure and the selector failed too, the reason is the one the first branch ended with
    (a node's reason lasts until it runs again).
    """
    stale, stale_order = None, -1
    for candidate in node.iterate():  # children before parents
        reason = getattr(candidate, "failure_reason", None)
        if reason and candidate.status == Status.FAILURE:
            return candidate, reason
        order = getattr(candidate, "failure_order", -1)
        if reason and candidate.status == Status.INVALID and order > stale_order:
            stale, stale_order = (candidate, reason), order
    return stale


class InRun:
    """What each of our nodes keeps (leaves and our decorators): the run's context (given in
    ``setup``), its path in the tree and its failure reason (what :func:`report_failure`
    records)."""

    failure_reason: str | None
    context: RunContext
    node_path: str

    def _in_run(self, name: str) -> None:
        self.failure_reason = None
        self.context = RunContext()
        self.node_path = name

    def setup(self, **kwargs: Any) -> None:
        self.context = node_context(kwargs, self)  # type: ignore[arg-type]  # a Behaviour, by its subclasses


class Leaf(InRun, py_trees.behaviour.Behaviour):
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
        if "run" in cls.__dict__ or "PARAMS" in cls.__dict__:
            _check_run_signature(cls)

    def __init__(self, name: str, params: Mapping[str, Any] | None = None):
        super().__init__(name=name)
        self.params: dict[str, Any] = dict(params or {})
        self._dynamic = [k for k, v in self.params.items() if next(references(v), None) is not None]
        self._index = {p.name: p for p in self.PARAMS}
        self._in_run(name)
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
    def load(self) -> None:
        """Load heavy resources (a model's weights, ...) once, before the first tick
        (override; called by ``setup``, so a missing file fails the run before anything moves)."""

    def setup(self, **kwargs: Any) -> None:
        super().setup(**kwargs)
        self.load()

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
        except (SkillFailure, MotionRefused) as failure:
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
