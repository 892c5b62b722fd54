"""Stop requests by signal (DESIGN §6): Ctrl-C (SIGINT), SIGTERM and SIGHUP (a closed
terminal, a dropped ssh session) all ask the run to halt the tree, stop the robot safely and
write its record; the reason names the signal. A second Ctrl-C raises KeyboardInterrupt at
once (the runner still stops the robot and writes the record).

The command line installs the handlers before it imports anything heavy
(:mod:`wiring_bt.entry`), so a signal in the first moments is remembered, not a traceback:
the run then ends as soon as its directory exists. (The interpreter's own start-up, before
any of our code runs, is the one window left: tens of milliseconds.)
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)
_NAMES = {signal.SIGINT: "Ctrl-C, SIGINT", signal.SIGTERM: "SIGTERM"}
if hasattr(signal, "SIGHUP"):
    _NAMES[signal.SIGHUP] = "SIGHUP, the terminal went away"


class StopRequest:
    """Set by the first stop signal; remembers which one."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signum: int | None = None

    def set(self, signum: int) -> None:
        if self.signum is None:
            self.signum = signum
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    @property
    def reason(self) -> str:
        """``interrupted (SIGTERM)``, ``interrupted (Ctrl-C, SIGINT)``, ..."""
        name = _NAMES.get(self.signum, f"signal {self.signum}") if self.signum is not None else "stop requested"
        return f"interrupted ({name})"


_active: StopRequest | None = None


@contextlib.contextmanager
def catch() -> Iterator[StopRequest]:
    """Handle the stop signals while inside; nested uses share the outer request. Outside
    the main thread (signals cannot be caught there) the request is never set."""
    global _active
    if _active is not None:
        yield _active
        return
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return

    def handler(signum: int, frame: Any) -> None:
        again = request.is_set()
        request.set(signum)
        if again and signum == signal.SIGINT:
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    _active = request
    try:
        yield request
    finally:
        _active = None
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def default_handling() -> Iterator[None]:
    """Python's own handling while inside (Ctrl-C raises KeyboardInterrupt at once): for
    commands with no robot to stop (validate, train, ...)."""
    global _active
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    outer = _active
    previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
    for sig in SIGNALS:
        signal.signal(sig, signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL)
    _active = None
    try:
        yield
    finally:
        _active = outer
        for sig, old in previous.items():
            signal.signal(sig, old)


def requested() -> StopRequest | None:
    """The stop request of the enclosing :func:`catch`, if a signal has come."""
    return _active if _active is not None and _active.is_set() else None
