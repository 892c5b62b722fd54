"""The run's blackboard and ``{key}`` / ``{key.field}`` port remapping.

A param value that is exactly ``"{key}"`` or ``"{key.field}"`` reads that blackboard entry
at tick time (BehaviorTree.CPP style) and keeps its type; a string that merely contains such
references (``"wire {connection.wire} done"``) is formatted. Each run has its own
blackboard, handed to every node through ``setup(context=...)``: two runs in one process
never share state (py_trees' blackboard is process-global).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Iterator, Mapping
from typing import Any

_KEY = r"[A-Za-z_][A-Za-z0-9_]*"
KEY_RE = re.compile(rf"^{_KEY}$")
PATH_RE = re.compile(rf"^{_KEY}(?:\.{_KEY})*$")
_REF = re.compile(rf"\{{({_KEY}(?:\.{_KEY})*)\}}")
_WHOLE_REF = re.compile(rf"^\{{({_KEY}(?:\.{_KEY})*)\}}$")


class MissingKey(LookupError):
    """A reference names a blackboard key (or field) that holds nothing."""


def whole_reference(value: Any) -> str | None:
    """The dotted path of a value that is exactly one ``{reference}``, else ``None``."""
    if isinstance(value, str):
        match = _WHOLE_REF.match(value)
        if match:
            return match.group(1)
    return None


def references(value: Any) -> Iterator[str]:
    """Every dotted reference path inside a param value (strings, lists and mappings)."""
    if isinstance(value, str):
        for match in _REF.finditer(value):
            yield match.group(1)
    elif isinstance(value, Mapping):
        for item in value.values():
            yield from references(item)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from references(item)


class Blackboard:
    """Key-value memory of one run, with a hook that sees every write."""

    def __init__(self, initial: Mapping[str, Any] | None = None):
        self._data: dict[str, Any] = dict(initial or {})
        self.on_write: Callable[[str, Any], None] | None = None

    def __contains__(self, key: str) -> bool:
        return key in self._data

    def get(self, key: str, default: Any = None) -> Any:
        return self._data.get(key, default)

    def set(self, key: str, value: Any) -> None:
        self._data[key] = value
        if self.on_write is not None:
            self.on_write(key, value)

    def snapshot(self) -> dict[str, Any]:
        return dict(self._data)

    def lookup(self, path: str) -> Any:
        """The value at a dotted path; fields are mapping keys or attributes.

        Raises:
            MissingKey: the key or one of the fields is absent.
        """
        key, *fields = path.split(".")
        if key not in self._data:
            raise MissingKey(f"blackboard key '{key}' is not set")
        value = self._data[key]
        walked = key
        for field in fields:
            if isinstance(value, Mapping) and field in value:
                value = value[field]
            elif not isinstance(value, Mapping) and hasattr(value, field):
                value = getattr(value, field)
            else:
                raise MissingKey(f"'{walked}' has no field '{field}'")
            walked = f"{walked}.{field}"
        return value

    def resolve(self, value: Any) -> Any:
        """A param value with its references replaced by blackboard contents."""
        path = whole_reference(value)
        if path is not None:
            return self.lookup(path)
        if isinstance(value, str) and "{" in value:
            return _REF.sub(lambda m: _text(self.lookup(m.group(1))), value)
        if isinstance(value, Mapping):
            return {k: self.resolve(v) for k, v in value.items()}
        if isinstance(value, list):
            return [self.resolve(v) for v in value]
        return value


def _text(value: Any) -> str:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return repr(value)
    return str(value)
