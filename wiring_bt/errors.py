"""Error kinds: the user's data is wrong (exit 2) versus the code is wrong.

Every user-facing error names where it comes from: ``file:line:col`` for tree files,
the flag or the plugin otherwise.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True, order=True)
class Location:
    """A place in a tree file, 1-based line and column."""

    file: str
    line: int
    col: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


@dataclass(frozen=True, order=True)
class Problem:
    """One thing wrong with a tree file."""

    loc: Location
    message: str

    def __str__(self) -> str:
        return f"{self.loc}: {self.message}"


class WiringError(Exception):
    """Base of the errors this package raises on purpose."""


class UserError(WiringError):
    """The user's input (tree, flags, scene) is wrong: exit status 2, no traceback."""


class TreeError(UserError):
    """A tree file (or its includes) has one or more problems; all are reported at once."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = sorted(set(problems))
        super().__init__("\n".join(str(p) for p in self.problems))


class PluginError(UserError):
    """A skill or backend plugin failed to load or registered something twice."""


class BackendError(WiringError):
    """The backend could not do what it was asked (no robot, no such camera, ...)."""


class MotionRefused(WiringError):
    """The motion layer refused a motion before anything moved (no IK solution, a path that
    collides with the cell model, ...). A skill that does not say more about it fails with
    ``reason``."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class NodeError(WiringError):
    """Code raised during a tick; wrapped with the path of the node that raised it."""

    def __init__(self, node_path: str, cause: BaseException):
        self.node_path = node_path
        self.cause = cause
        super().__init__(f"{node_path}: {type(cause).__name__}: {cause}")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """A ``" (did you mean 'x'?)"`` suffix for the closest choice, or an empty string."""
    import difflib

    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""
