"""Fault names (DESIGN §8) and the typed plan handed to a backend.

``--inject NAME[:k=v,...]`` is parsed here. The names and keys are part of the interface:
an unknown one is a user error with "did you mean". ``wire=W2`` limits a fault to one
wire, ``attempt=1`` to one try.
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class FaultDef:
    """A fault the world can produce."""

    name: str
    doc: str
    keys: tuple[FaultKey, ...]

    def key(self, name: str) -> FaultKey | None:
        return next((k for k in self.keys if k.name == name), None)


_WIRE = FaultKey("wire", str, "only this wire (e.g. W2)")
_ATTEMPT = FaultKey("attempt", int, "only this try of the enclosing retry (1-based)", minimum=1)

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
                "the wire slides in the fingers during transport",
                (_WIRE, _ATTEMPT, FaultKey("mm", float, "how far it slides", minimum=0.0)),
            ),
            FaultDef(
                "detection_miss",
                "the terminal is not visible in some views",
                (_WIRE, _ATTEMPT, FaultKey("views", int, "how many views miss it", minimum=1)),
            ),
            FaultDef(
                "terminal_displaced",
                "the wire on the rack lies away from its nominal place",
                (_WIRE, FaultKey("mm", float, "how far", minimum=0.0)),
            ),
            FaultDef(
                "hole_misaligned",
                "the terminal hole is off its nominal pose: a collision on insertion",
                (
                    _WIRE,
                    _ATTEMPT,
                    FaultKey("terminal", str, "only this terminal (e.g. X1.2)"),
                    FaultKey("mm", float, "position offset", minimum=0.0),
                    FaultKey("deg", float, "angle offset"),
                ),
            ),
            FaultDef(
                "wire_bent",
                "the wire's free end is bent",
                (_WIRE, FaultKey("shape", str, "c1 single curve, c2 s-shape", ("c1", "c2"))),
            ),
            FaultDef(
                "tactile_dropout",
                "the tactile sensor stops answering or answers NaN",
                (
                    _WIRE,
                    _ATTEMPT,
                    FaultKey("mode", str, "no new frames, or NaN values", ("silent", "nan")),
                    FaultKey("after_s", float, "robot time before it drops out", minimum=0.0),
                ),
            ),
            FaultDef(
                "camera_blackout",
                "a camera returns black frames",
                (_WIRE, _ATTEMPT, FaultKey("camera", str, "which camera", ("hand", "side", "top"))),
            ),
            FaultDef(
                "unreachable_target",
                "a target lies outside the arm's workspace",
                (_WIRE, _ATTEMPT, FaultKey("target", str, "which target", ("wire", "terminal"))),
            ),
            FaultDef("rope_tangle", "the rope starts crossed over itself", ()),
        )
    }
)


@dataclass(frozen=True)
class Fault:
    """One injected fault with its typed params."""

    name: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def applies_to(self, wire: str | None = None, attempt: int | None = None) -> bool:
        """Whether this fault acts on ``wire`` at ``attempt`` (unlimited keys match all)."""
        if "wire" in self.params and wire is not None and self.params["wire"] != wire:
            return False
        return not ("attempt" in self.params and attempt is not None and self.params["attempt"] != attempt)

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

    def active(self, name: str, wire: str | None = None, attempt: int | None = None) -> list[Fault]:
        """The faults called ``name`` that act on ``wire`` at ``attempt``."""
        return [f for f in self.faults if f.name == name and f.applies_to(wire, attempt)]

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
    if key.choices is not None and value not in key.choices:
        raise UserError(f"{where}: {text!r} is not one of {', '.join(key.choices)}{did_you_mean(text, key.choices)}")
    if key.minimum is not None and value < key.minimum:
        raise UserError(f"{where}: {value} is below the minimum {key.minimum:g}")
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
        if key is None:
            accepted = ", ".join(k.name for k in fault.keys) or "no keys"
            raise UserError(
                f"--inject {spec}: fault '{name}' has no key '{key_name}'"
                f"{did_you_mean(key_name, [k.name for k in fault.keys])} (accepted: {accepted})"
            )
        if key_name in params:
            raise UserError(f"--inject {spec}: key '{key_name}' given twice")
        params[key_name] = _convert(fault, key, text, spec)
    return Fault(name, MappingProxyType(params))


def parse_plan(specs: Iterable[str]) -> FaultPlan:
    """Parse every ``--inject`` value into one plan."""
    return FaultPlan(tuple(parse_fault(s) for s in specs))
