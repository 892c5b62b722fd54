"""The run directory (DESIGN §9): events, snapshots, pictures and the summary.

Every event is a structlog JSON line written and flushed at once, so the directory is
complete whenever the run ends (success, failure, exception or Ctrl-C). The console gets
one readable line for each event that matters.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
import time
from collections.abc import Mapping
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import structlog

from .context import Clock

# Events worth a console line; everything goes to events.jsonl.
CONSOLE_EVENTS = frozenset(
    {
        "run.start",
        "run.end",
        "run.halt",
        "run.error",
        "fault.injected",
        "node.failure",
        "retry.attempt_failed",
        "for_each.item",
        "log.message",
        # What each skill measured, one line per result (DESIGN §9).
        "detect.terminal",
        "grasp.classified",
        "correct.measured",
        "insert.result",
        "pull.tested",
        "place.released",
        "reshape.step",
    }
)


# summary.json keeps the most recent failures (events.jsonl keeps every one): a tree that
# polls a condition every tick must not grow its summary without bound.
MAX_SUMMARY_FAILURES = 500


_PLAIN = frozenset({str, int, float, bool})


def jsonable(value: Any) -> Any:
    """Plain JSON data for numpy arrays, dataclasses, paths and mappings."""
    if value is None or type(value) in _PLAIN:  # the common case first: most fields are plain
        return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, str | int | float | bool):
        return value
    return repr(value)


def _dumps(event: Mapping[str, Any], **kwargs: Any) -> str:
    return json.dumps(jsonable(event), **kwargs)


def safe_name(text: str, limit: int = 64) -> str:
    """``text`` as one path component: letters, digits, ``.``, ``_`` and ``-`` kept, any
    other run of characters (``/``, ``..``, spaces, control characters) one ``_``; at most
    ``limit`` characters; never empty, never starting with a dot."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._")[:limit]
    return name or "tree"


def default_run_dir(tree_name: str, seed: int, base: Path = Path("logs")) -> Path:
    """``logs/<UTC time>-<tree>-s<seed>/``, made unique with a suffix if it exists; the
    tree's name is made safe (:func:`safe_name`), so the directory is always inside ``base``."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    tree_name = safe_name(tree_name)
    candidate = base / f"{stamp}-{tree_name}-s{seed}"
    suffix = 1
    while candidate.exists():
        suffix += 1
        candidate = base / f"{stamp}-{tree_name}-s{seed}-{suffix}"
    return candidate


class EventLog:
    """Structured events of one run: JSON lines to a file, readable lines to a console.

    Also keeps the ``node.failure`` events as the summary's ``failures`` and tabulates
    ``for_each`` outcomes for the summary (``connections``).
    """

    def __init__(self, path: Path, clock: Clock, console: TextIO | None = None):
        self.clock = clock
        self.console = console
        self.failures: list[dict[str, Any]] = []
        self.failures_total = 0
        self.tables: dict[str, list[dict[str, Any]]] = {}  # summary tables (connections, ...)
        self.sections: dict[str, Any] = {}  # summary sections a skill reports (``reshape``)
        self._tries: dict[str, dict[str, int]] = {}  # for_each path -> retry path -> its tries
        self._rows: dict[str, dict[str, Any]] = {}  # for_each path -> skills' figures for its row
        self._item_started: dict[str, float] = {}  # for_each path -> robot time its item began
        self._wall0 = time.perf_counter()
        self._file = path.open("w", encoding="utf-8", buffering=1)  # a reused --out starts afresh
        self._log = structlog.wrap_logger(
            structlog.WriteLogger(self._file),
            processors=[
                self._add_times,
                structlog.processors.add_log_level,
                self._to_console,
                structlog.processors.JSONRenderer(serializer=_dumps),
            ],
            wrapper_class=structlog.make_filtering_bound_logger(logging.DEBUG),
        )

    def _add_times(self, logger: Any, method: str, event: dict[str, Any]) -> dict[str, Any]:
        event["sim_time_s"] = round(self.clock.now_s, 6)
        event["wall_time_s"] = round(time.perf_counter() - self._wall0, 4)
        return event

    def _to_console(self, logger: Any, method: str, event: dict[str, Any]) -> dict[str, Any]:
        if self.console is not None and (event["event"] in CONSOLE_EVENTS or method in ("warning", "error")):
            try:
                self.console.write(console_line(event) + "\n")
                self.console.flush()
            except (OSError, ValueError):  # the terminal went away (SIGHUP): the file still gets it
                self.console = None
        return event

    def emit(self, event: str, **fields: Any) -> None:
        level = fields.pop("level", "info") if event != "log.message" else fields.get("level", "info")
        if event == "node.failure":
            self.failures_total += 1
            if len(self.failures) >= MAX_SUMMARY_FAILURES:
                del self.failures[0]
            self.failures.append(
                {
                    "node": fields.get("node_path"),
                    "reason": fields.get("reason"),
                    "sim_time_s": round(self.clock.now_s, 6),
                }
            )
        elif event in ("for_each.item", "retry.attempt", "retry.attempt_failed", "for_each.outcome"):
            self._tabulate(event, fields)
        elif event == "node.absorbed":  # an inverter made these failures a success: none of the run's
            self._withdraw(f"{fields.get('node_path')}/", round(self.clock.now_s, 6))
        if isinstance(fields.get("summary"), Mapping):  # a skill's section of summary.json
            self.sections.update(fields["summary"])
        if isinstance(fields.get("row"), Mapping):  # a skill's figures for its item's row
            self._add_to_row(str(fields.get("node_path") or ""), fields["row"])
        getattr(self._log, level if level in ("debug", "info", "warning", "error") else "info")(event, **fields)

    def _tabulate(self, event: str, fields: Mapping[str, Any]) -> None:
        """Per-item tables of ``for_each`` nodes with a ``report`` (``connections``): one
        row per item, its fields, status, failure reason and the tries it took (1 + the
        failed tries of the retries below it, the most of any)."""
        path = fields.get("node_path") or ""
        if event == "for_each.item":
            self._tries[path] = {}
            self._rows[path] = {}
            self._item_started[path] = self.clock.now_s
        elif event in ("retry.attempt", "retry.attempt_failed"):
            tried = int(fields.get("attempt", 0)) + (event == "retry.attempt_failed")
            for loop, tries in self._tries.items():
                if path.startswith(f"{loop}/"):
                    tries[path] = max(tries.get(path, 0), tried)
        elif fields.get("report"):
            item = fields.get("item")
            row = dict(item) if isinstance(item, Mapping) else {"item": item}
            tried = bool(fields.get("tried"))
            tries = max(self._tries.get(path, {}).values(), default=1) if tried else 0
            row.update(status=fields.get("status"), attempts=tries, failure_reason=fields.get("reason"))
            # What the item's skills measured, its tries per stage and its robot time belong
            # to the item that ran; an item skipped after it has none of them.
            if tried:
                stages = self._tries.get(path, {})
                if stages:  # tries per retry below the loop, by the retry's name
                    row["attempts_by_stage"] = {stage.rsplit("/", 1)[-1]: n for stage, n in stages.items()}
                row.update(self._rows.get(path, {}))
                if path in self._item_started:
                    row["robot_s"] = round(self.clock.now_s - self._item_started[path], 3)
            self.tables.setdefault(str(fields["report"]), []).append(row)

    def _add_to_row(self, path: str, figures: Mapping[str, Any]) -> None:
        """Merge a skill's figures into the row of every loop item it runs under (the latest
        value of a figure wins: a retried insertion reports the try that ended it)."""
        for loop, row in self._rows.items():
            if path.startswith(f"{loop}/"):
                row.update(figures)

    def _withdraw(self, below: str, now_s: float) -> None:
        """Drop this tick's failures of nodes under ``below`` (they sit at the list's end)."""
        index = len(self.failures)
        while index > 0 and self.failures[index - 1]["sim_time_s"] == now_s:
            index -= 1
        recent = self.failures[index:]
        kept = [f for f in recent if not f["node"].startswith(below)]
        self.failures_total -= len(recent) - len(kept)
        self.failures[index:] = kept

    def close(self) -> None:
        self._file.close()


_SKIP = {"event", "sim_time_s", "wall_time_s", "level", "node_path", "message", "reason"}


def console_line(event: Mapping[str, Any]) -> str:
    """One readable line for an event: robot time, name, node, the rest as k=v."""
    name = event["event"]
    text = f"{event.get('sim_time_s', 0.0):8.2f}s  {name:<22}"
    if event.get("node_path"):
        text += f" {event['node_path']}"
    if event.get("message"):
        text += f"  {event['message']}"
    if event.get("reason"):
        text += f"  -- {event['reason']}"
    extras = [f"{k}={_short(v)}" for k, v in event.items() if k not in _SKIP and v is not None]
    if extras:
        text += "  " + " ".join(extras)
    return text.rstrip()


def _short(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(jsonable(value))
    return text if len(text) <= 80 else text[:77] + "..."


class RunRecord:
    """One run directory: ``events.jsonl``, ``snapshots.txt``, ``tree.dot`` (+ ``tree.svg``),
    ``summary.json``."""

    def __init__(self, run_dir: Path, clock: Clock, console: TextIO | None = None):
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.clock = clock
        self.events = EventLog(run_dir / "events.jsonl", clock, console)
        self._snapshots = (run_dir / "snapshots.txt").open("w", encoding="utf-8", buffering=1)

    def snapshot(self, text: str) -> None:
        """Append the tree with its statuses, headed by robot time and tick."""
        self._snapshots.write(f"--- t={self.clock.now_s:.3f} s  tick {self.clock.ticks} ---\n{text}\n")

    def write_text(self, name: str, text: str) -> Path:
        path = self.run_dir / name
        path.write_text(text, encoding="utf-8")
        return path

    def write_summary(self, summary: Mapping[str, Any]) -> Path:
        """Write ``summary.json`` atomically (a reader never sees half a file)."""
        path = self.run_dir / "summary.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(jsonable(summary), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
        return path

    def close(self) -> None:
        self._snapshots.close()
        self.events.close()
