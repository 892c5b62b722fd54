"""What every node receives in ``setup(context=...)``: the run's clock, blackboard, events
and, for skills, the backend and the motion layer."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from .blackboard import Blackboard
from .faults import Scope

if TYPE_CHECKING:
    from .backend import Backend
    from .faults import FaultPlan

# Tolerance for comparing robot times that are sums of periods.
TIME_EPS_S = 1e-9


class Clock:
    """Robot time, owned by the runner: ``ticks × period``, exact and wall-clock free.

    Args:
        period_s: the control period (DESIGN §6: 10 ms, as in thesis ch. 4).
    """

    def __init__(self, period_s: float = 0.01):
        if period_s <= 0:
            raise ValueError(f"period must be positive, got {period_s}")
        self.period_s = period_s
        self.ticks = 0

    @property
    def now_s(self) -> float:
        return self.ticks * self.period_s

    def advance(self) -> None:
        self.ticks += 1


class Events(Protocol):
    """Where nodes report what happened (``area.event`` names, key-value fields)."""

    def emit(self, event: str, **fields: Any) -> None: ...


class NullEvents:
    """Events that go nowhere (benchmarks, tests that do not look)."""

    def emit(self, event: str, **fields: Any) -> None:
        return None


class ScopeStack:
    """The scope the tree is in, kept by the nodes that open one (``for_each`` sets the
    item's wire and terminal, ``retry`` its attempt) and handed to listeners (the runner
    passes it to the backend, DESIGN §6) each time it changes. The innermost opener wins.

    A retry that succeeded leaves its attempt in scope for the rest of its item (what
    follows works with what that try made); a failed or halted one clears it, and so does
    the enclosing for_each when it moves on.
    """

    def __init__(self) -> None:
        self._layers: dict[int, dict[str, Any]] = {}
        self._current = Scope()
        self.listeners: list[Callable[[Scope], None]] = []

    @property
    def current(self) -> Scope:
        return self._current

    def set(self, owner: object, fresh: bool = False, **fields: Any) -> None:
        """Open or update ``owner``'s layer (it stays where it was opened); ``fresh``: drop
        every layer opened inside it first (a for_each's next item), in one change."""
        if fresh and id(owner) in self._layers:
            keys = list(self._layers)
            for key in keys[keys.index(id(owner)) + 1 :]:
                del self._layers[key]
        self._layers.setdefault(id(owner), {}).update(fields)
        self._changed()

    def clear(self, owner: object) -> None:
        if self._layers.pop(id(owner), None) is not None:
            self._changed()

    def clear_inside(self, owner: object) -> None:
        """Drop ``owner``'s layer and every layer opened after it."""
        keys = list(self._layers)
        if id(owner) in keys:
            for key in keys[keys.index(id(owner)) :]:
                del self._layers[key]
            self._changed()

    def _changed(self) -> None:
        merged: dict[str, Any] = {}
        for layer in self._layers.values():
            merged.update(layer)
        scope = Scope(**merged)
        if scope != self._current:
            self._current = scope
            for listener in self.listeners:
                listener(scope)


@dataclass
class RunContext:
    """Shared state of one run, handed to every node through ``setup(context=...)``.

    Attributes:
        clock: robot time.
        blackboard: the run's memory.
        events: the event log.
        backend: the robot or simulator (``None`` only in engine-level tests).
        faults: the injected fault plan.
        motion: the motion layer (kinematics, trajectories), where the backend has a robot.
        resources: anything else skills share (loaded models, ...), by name.
        scope: where the tree is (the current for_each item, the innermost retry attempt).
        seed: the run's seed (the world's draw; leaves that draw chances derive theirs from it).
    """

    clock: Clock = field(default_factory=Clock)
    blackboard: Blackboard = field(default_factory=Blackboard)
    events: Events = field(default_factory=NullEvents)
    backend: Backend | None = None
    faults: FaultPlan | None = None
    motion: Any = None
    resources: dict[str, Any] = field(default_factory=dict)
    scope: ScopeStack = field(default_factory=ScopeStack)
    seed: int = 0
