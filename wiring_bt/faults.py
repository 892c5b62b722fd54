"""Fault names (DESIGN §8), the typed plan handed to a backend, and the scope it acts in.

``--inject NAME[:k=v,...]`` is parsed here. The names and keys are part of the interface:
an unknown one is a user error with "did you mean", a value out of range or not finite is
refused. ``wire=W2`` limits a fault to one wire, ``terminal=X1.2`` to one terminal,
``attempt=1`` to one try of the innermost ``retry``. The engine, not a skill, knows where
the tree is: the runner hands the backend the active :class:`Scope` (the current
``for_each`` item's ``wire`` and ``terminal``, the innermost ``retry``'s attempt) and the
backend matches each fault against it. A fault that acts when the scene is built (the
wire's place, its shape, a hole's pose) has no ``attempt=``: the key is refused.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from .errors import UserError, did_you_mean


@dataclass(frozen=True)
class FaultKey:
    """One ``k=v`` a fault accepts."""

    name: str
    type: type
    doc: str
    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None


@dataclass(frozen=True)
class FaultDef:
    """A fault the world can produce.

    ``when``: ``scene`` for a fault that shapes the world as it is built (it cannot honour
    ``attempt=``), ``run`` for one that acts while the tree runs.
    """

    name: str
    doc: str
    keys: tuple[FaultKey, ...]
    when: str = "run"

    def key(self, name: str) -> FaultKey | None:
        return next((k for k in self.keys if k.name == name), None)


@dataclass(frozen=True)
class Scope:
    """Where the tree is: the current ``for_each`` item's wire and terminal, the innermost
    ``retry``'s attempt (1-based). ``None``: no such enclosing node."""

    wire: str | None = None
    terminal: str | None = None
    attempt: int | None = None

    def replace(self, **fields: Any) -> Scope:
        return Scope(**{**self.__dict__, **fields})


_WIRE = FaultKey("wire", str, "only this wire (e.g. W2)")
_TERMINAL = FaultKey("terminal", str, "only this terminal (e.g. X1.2)")
_ATTEMPT = FaultKey("attempt", int, "only this try of the innermost retry (1-based)", minimum=1, maximum=1000)

FAULTS: Mapping[str, FaultDef] = MappingProxyType(
    {
        f.name: f
        for f in (
            FaultDef(
                "bad_grasp",
                "the grasp closes off the admissible region (terminal too short/long or tilted)",
                (
                    _WIRE,
                    _ATTEMPT,
                    FaultKey("mode", str, "how it is off (default tilted)", ("tilted", "short", "long")),
                ),
            ),
            FaultDef(
                "grasp_slip",
                "the wire slides in the fingers during transport (or insertion)",
                (
                    _WIRE,
                    _ATTEMPT,
                    FaultKey("mm", float, "how far it slides (default 8)", minimum=0.5, maximum=30.0),
                    FaultKey(
                        "during",
                        str,
                        "transport (default: while the hand carries it) or insertion (while its ferrule is "
                        "within the contact zone of a terminal's mouth)",
                        ("transport", "insertion"),
                    ),
                ),
            ),
            FaultDef(
                "detection_miss",
                "the terminal is not visible in some views",
                (_WIRE, _ATTEMPT, FaultKey("views", int, "how many views miss it (default 1)", minimum=1, maximum=100)),
            ),
            FaultDef(
                "terminal_displaced",
                "the wire on the rack lies away from its nominal place",
                (_WIRE, FaultKey("mm", float, "how far, in the rack's plane (default 15)", minimum=0.5, maximum=30.0)),
                when="scene",
            ),
            FaultDef(
                "hole_misaligned",
                "the terminal hole is off its nominal pose: a collision on insertion",
                (
                    _TERMINAL,
                    FaultKey(
                        "mm", float, "position offset across the hole axis (default 2)", minimum=0.0, maximum=10.0
                    ),
                    FaultKey("deg", float, "angle offset about the vertical (default 0)", minimum=-30.0, maximum=30.0),
                ),
                when="scene",
            ),
            FaultDef(
                "wire_bent",
                "the wire's free end is bent",
                (
                    _WIRE,
                    FaultKey("shape", str, "c1 single curve, c2 s-shape (default c1)", ("c1", "c2")),
                    FaultKey("deg", float, "how far each curve turns the wire (default 35)", minimum=1.0, maximum=90.0),
                ),
                when="scene",
            ),
            FaultDef(
                "tactile_dropout",
                "the tactile sensor stops answering or answers NaN",
                (
                    _WIRE,
                    _ATTEMPT,
                    FaultKey("mode", str, "no new frames, or NaN values", ("silent", "nan")),
                    FaultKey("after_s", float, "robot time before it drops out", minimum=0.0, maximum=86400.0),
                    FaultKey(
                        "during",
                        str,
                        "any (default) or insertion (only while the held ferrule is within the contact "
                        "zone of a terminal's mouth)",
                        ("any", "insertion"),
                    ),
                ),
            ),
            FaultDef(
                "camera_blackout",
                "a camera returns black frames",
                (_WIRE, _ATTEMPT, FaultKey("camera", str, "which camera (default hand)", ("hand", "side", "top"))),
            ),
            FaultDef(
                "unreachable_target",
                "a target lies outside the arm's workspace",
                (
                    _WIRE,
                    _TERMINAL,
                    FaultKey("target", str, "which target (default wire)", ("wire", "terminal")),
                ),
                when="scene",
            ),
            FaultDef("rope_tangle", "the rope starts crossed over itself", (), when="scene"),
            FaultDef(
                "collision",
                "an obstacle appears in the arm's path and withdraws after the robot backs off",
                (
                    _WIRE,
                    _ATTEMPT,
                    FaultKey(
                        "during",
                        str,
                        "transport (default: the hand carrying a wire), approach (moving to a wire before "
                        "grasping it) or retreat (moving away after letting it go)",
                        ("transport", "approach", "retreat"),
                    ),
                    FaultKey(
                        "stay",
                        str,
                        "no (default: it withdraws once the arm has backed off) or yes (it stays for the rest "
                        "of the connection)",
                        ("no", "yes"),
                    ),
                ),
            ),
        )
    }
)


@dataclass(frozen=True)
class Fault:
    """One injected fault with its typed params."""

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def applies_to(self, scope: Scope) -> bool:
        """Whether this fault acts in ``scope``.

        A key the fault does not give matches everything. A ``wire=`` or ``terminal=`` limit
        matches only that wire or terminal (not an unknown one); ``attempt=`` matches that
        try of the innermost retry, and a tree with no retry makes one try: attempt 1.
        """
        for key in ("wire", "terminal"):
            if key in self.params and self.params[key] != getattr(scope, key):
                return False
        return not ("attempt" in self.params and self.params["attempt"] != (scope.attempt or 1))

    def get(self, key: str, default: Any = None) -> Any:
        return self.params.get(key, default)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, **dict(self.params)}

    def __str__(self) -> str:
        args = ",".join(f"{k}={v}" for k, v in self.params.items())
        return f"{self.name}:{args}" if args else self.name


@dataclass(frozen=True)
class FaultPlan:
    """All faults of a run, as injected, in order."""

    faults: tuple[Fault, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def names(self) -> set[str]:
        return {f.name for f in self.faults}

    def active(self, name: str, scope: Scope | None = None, **fields: Any) -> list[Fault]:
        """The faults called ``name`` that act in ``scope`` (its fields overridden by
        ``fields``, e.g. ``wire=`` for the wire a scene-time fault is building)."""
        where = (scope or Scope()).replace(**fields) if fields else (scope or Scope())
        return [f for f in self.faults if f.name == name and f.applies_to(where)]

    def named(self, name: str) -> list[Fault]:
        """Every fault called ``name``, whatever its limits."""
        return [f for f in self.faults if f.name == name]

    def as_list(self) -> list[dict[str, Any]]:
        return [f.as_dict() for f in self.faults]


def _convert(fault: FaultDef, key: FaultKey, text: str, spec: str) -> Any:
    where = f"--inject {spec}: {fault.name}.{key.name}"
    if key.type is str:
        value: Any = text
    else:
        try:
            value = key.type(text)
        except ValueError:
            word = "an integer" if key.type is int else "a number"
            raise UserError(f"{where}: expected {word}, got {text!r}") from None
        if not math.isfinite(value):
            raise UserError(f"{where}: expected a finite number, got {text!r}")
    if key.choices is not None and value not in key.choices:
        raise UserError(f"{where}: {text!r} is not one of {', '.join(key.choices)}{did_you_mean(text, key.choices)}")
    if key.minimum is not None and value < key.minimum:
        raise UserError(f"{where}: {value} is below the minimum {key.minimum:g}")
    if key.maximum is not None and value > key.maximum:
        raise UserError(f"{where}: {value} is above the maximum {key.maximum:g}")
    return value


def parse_fault(spec: str) -> Fault:
    """Parse ``NAME[:k=v,...]``.

    Raises:
        UserError: unknown name or key, or a value of the wrong type.
    """
    name, _, args = spec.strip().partition(":")
    if name not in FAULTS:
        known = ", ".join(FAULTS)
        hint = did_you_mean(name, FAULTS)
        raise UserError(f"--inject {spec}: unknown fault '{name}'{hint} (faults: {known})")
    fault = FAULTS[name]
    params: dict[str, Any] = {}
    for item in filter(None, (a.strip() for a in args.split(","))):
        key_name, eq, text = item.partition("=")
        if not eq or not key_name:
            raise UserError(f"--inject {spec}: expected k=v, got {item!r}")
        key = fault.key(key_name)
        if key is None and key_name == "attempt" and fault.when == "scene":
            accepted = ", ".join(k.name for k in fault.keys) or "no keys"
            raise UserError(
                f"--inject {spec}: fault '{name}' shapes the world as the scene is built, so it cannot be "
                f"limited to one try: no key 'attempt' (accepted: {accepted})"
            )
        if key is None:
            accepted = ", ".join(k.name for k in fault.keys) or "no keys"
            raise UserError(
                f"--inject {spec}: fault '{name}' has no key '{key_name}'"
                f"{did_you_mean(key_name, [k.name for k in fault.keys])} (accepted: {accepted})"
            )
        if key_name in params:
            raise UserError(f"--inject {spec}: key '{key_name}' given twice")
        params[key_name] = _convert(fault, key, text, spec)
    if name == "hole_misaligned" and params.get("mm", 2.0) == 0 and params.get("deg", 0.0) == 0:
        raise UserError(f"--inject {spec}: mm=0 and deg=0 would leave the hole where it is (a fault that does nothing)")
    return Fault(name, MappingProxyType(params))


def parse_plan(specs: Iterable[str]) -> FaultPlan:
    """Parse every ``--inject`` value into one plan."""
    return FaultPlan(tuple(parse_fault(s) for s in specs))
