"""Decorators of DESIGN §3 that are ours: inverter (keeps the run's failures true), retry
(writes and reports the attempt), timeout (robot time: py_trees' reads the wall clock) and
for_each (stops at the first failure, exposes the item, reports each item's outcome)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import py_trees
from py_trees.common import Status

from .blackboard import MissingKey
from .context import TIME_EPS_S
from .leaf import InRun, failure_reason_of, report_failure

__all__ = ["ExpectContact", "ForEach", "Inverter", "Retry", "Timeout"]


class Inverter(InRun, py_trees.decorators.Inverter):
    """py_trees' Inverter that keeps the run's failures true: a failure below it that it
    turns into success is withdrawn from the summary's ``failures`` (``node.absorbed``), and
    a success it turns into failure is reported, with a reason."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour):
        super().__init__(name=name, child=child)
        self._in_run(name)

    def initialise(self) -> None:
        self.failure_reason = None

    def update(self) -> Status:
        status = super().update()
        if status == Status.FAILURE:
            report_failure(self, f"'{self.decorated.name}' succeeded, and it is inverted")
        elif status == Status.SUCCESS and self.decorated.status == Status.FAILURE:
            self.context.events.emit("node.absorbed", node_path=self.node_path, level="debug")
        return status


class Retry(InRun, py_trees.decorators.Retry):
    """py_trees' Retry that also writes the attempt number (1-based) and reports attempts."""

    def __init__(
        self,
        name: str,
        child: py_trees.behaviour.Behaviour,
        attempts: int,
        as_key: str | None,
        if_reason: str | None = None,
    ):
        super().__init__(name=name, child=child, num_failures=attempts)
        self.as_key = as_key
        self.if_reason = if_reason
        self.attempt = 0
        self._in_run(name)

    def initialise(self) -> None:
        super().initialise()
        self.failure_reason = None
        self._begin(1)

    def _begin(self, attempt: int) -> None:
        self.attempt = attempt
        if self.as_key:
            self.context.blackboard.set(self.as_key, attempt)
        self.context.scope.set(self, attempt=attempt)
        self.context.events.emit("retry.attempt", node_path=self.node_path, attempt=attempt, level="debug")

    def terminate(self, new_status: Status) -> None:
        if new_status != Status.SUCCESS:  # a try that succeeded stays in scope for the rest of its item
            self.context.scope.clear(self)

    def update(self) -> Status:
        found = failure_reason_of(self.decorated) if self.decorated.status == Status.FAILURE else None
        if found is not None and self.if_reason and self.if_reason not in found[1]:
            # Not the kind of failure this retry is for: fail at once, with the child's reason.
            report_failure(self, found[1])
            return Status.FAILURE
        status = super().update()
        if self.decorated.status == Status.FAILURE:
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


class Timeout(InRun, py_trees.decorators.Decorator):
    """Fail, halting the child, when it is still RUNNING after ``seconds`` of robot time."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, seconds: float):
        super().__init__(name=name, child=child)
        self.seconds = seconds
        self.started_s = 0.0
        self._in_run(name)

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


class ExpectContact(InRun, py_trees.decorators.Decorator):
    """While the child runs, the arm's contact monitor stops a motion only beyond ``force_n``
    at the tool (the joint-torque limits scaled alike): for a child that touches on purpose,
    or, below the default 10 N, one that must be gentler. No arm (backend ``none``): no-op."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, force_n: float):
        super().__init__(name=name, child=child)
        self.force_n = force_n
        self._limits: Any = None
        self._in_run(name)

    def initialise(self) -> None:
        self.failure_reason = None
        motion = getattr(self.context, "motion", None)
        if motion is not None and self._limits is None:
            self._limits = motion.expect_contact(self.force_n)
            self._limits.__enter__()

    def update(self) -> Status:
        return self.decorated.status

    def terminate(self, new_status: Status) -> None:
        if self._limits is not None:
            self._limits.__exit__(None, None, None)
            self._limits = None


class ForEach(InRun, py_trees.decorators.Decorator):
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
        self._in_run(name)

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
        """Report one item's outcome (``for_each.outcome``); the run record tabulates them
        under ``report`` (e.g. ``connections``, DESIGN §9), with the tries each took."""
        index = self.index if index is None else index
        self.context.events.emit(
            "for_each.outcome",
            node_path=self.node_path,
            report=self.report,
            index=index + 1,
            item=self.items[index],
            status=status,
            reason=reason,
            tried=index == self.index and status != "SKIPPED",
            level="debug",
        )
