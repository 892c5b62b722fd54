"""The utility leaves of DESIGN §3: succeed, fail, wait (robot time), set, check, log, and
chance (a seeded coin, to rehearse recovery and campaigns on the clock alone)."""

from __future__ import annotations

import zlib
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from py_trees.common import Status

from .blackboard import MissingKey
from .leaf import Leaf, SkillFailure, report_failure
from .registry import REQUIRED, UNSET, Param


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


class Chance(Leaf):
    """Succeed with probability p, else fail: a seeded coin to rehearse recovery on the clock."""

    NAME = "chance"
    PARAMS = (
        Param("p", "float", REQUIRED, "probability of success", minimum=0.0, maximum=1.0),
        Param("reason", "str", "the coin came up tails", "the failure reason recorded"),
    )
    _rng: np.random.Generator | None = None

    def run(self, p: float, reason: str) -> None:
        # One stream per node and run seed: the same seed draws the same coins whatever
        # else runs beside it (a campaign's worker count, another tree's nodes).
        if self._rng is None:
            self._rng = np.random.default_rng([self.context.seed, zlib.crc32(self.node_path.encode())])
        draw = float(self._rng.random())
        if draw >= p:
            raise SkillFailure(f"{reason} (drew {draw:.2f}, p = {p:g})")


BUILTIN_LEAVES: tuple[type[Leaf], ...] = (Succeed, Fail, Wait, SetValue, Check, Log, Chance)
