"""What every node receives in ``setup(context=...)``: the run's clock, blackboard, events
and, for skills, the backend and the motion layer."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from .blackboard import Blackboard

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
    """

    clock: Clock = field(default_factory=Clock)
    blackboard: Blackboard = field(default_factory=Blackboard)
    events: Events = field(default_factory=NullEvents)
    backend: Backend | None = None
    faults: FaultPlan | None = None
    motion: Any = None
    resources: dict[str, Any] = field(default_factory=dict)
