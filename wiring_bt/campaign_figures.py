"""A campaign's figures (DESIGN §9): counts, success rates with Wilson intervals, failure
reasons ranked, attempts per stage, times; computed from ``episodes.jsonl`` alone, so
``wiring-bt report DIR`` rebuilds them whenever it likes."""

from __future__ import annotations

import json
import math
import os
import re
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .errors import UserError
from .spec import display_path

EPISODES_FILE = "episodes.jsonl"
FIGURES_FILE = "campaign.json"
REPORT_FILE = "report.html"
Z_95 = 1.959963984540054

# A number standing alone (not part of a name such as W1, X1.2 or e2e): replaced by '#', so
# "P(good) = 0.31" and "P(good) = 0.27" are one reason.
_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][-+]?\d+)?(?![\d.])")


def wilson(successes: int, trials: int, z: float = Z_95) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion (95 % by default); None for 0 trials."""
    if trials <= 0:
        return None
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


def normalise_reason(reason: str | None) -> str:
    """A failure reason with its measured numbers replaced by '#'."""
    if not reason:
        return "(no reason given)"
    return _NUMBER.sub("#", reason.strip())


def quantile(values: Sequence[float], q: float) -> float | None:
    """The q-quantile by linear interpolation between order statistics (numpy's default)."""
    data = sorted(v for v in values if v is not None)
    if not data:
        return None
    position = (len(data) - 1) * q
    low = math.floor(position)
    high = min(low + 1, len(data) - 1)
    return data[low] + (data[high] - data[low]) * (position - low)


def _spread(values: Iterable[float | None]) -> dict[str, Any]:
    data = [float(v) for v in values if v is not None]
    median, p90 = quantile(data, 0.5), quantile(data, 0.9)
    return {
        "n": len(data),
        "median": None if median is None else round(median, 3),
        "p90": None if p90 is None else round(p90, 3),
    }


def _fault_text(fault: dict[str, Any]) -> str:
    """A summary's fault entry (``Fault.as_dict`` plus ``acted``) as it was injected."""
    from .faults import Fault

    return str(Fault(fault["name"], {k: v for k, v in fault.items() if k not in ("name", "acted")}))


def read_settings(out_dir: Path) -> dict[str, Any] | None:
    """The settings recorded in a campaign's ``campaign.json``, if it has a readable one."""
    try:
        return json.loads((out_dir / FIGURES_FILE).read_text(encoding="utf-8")).get("settings")
    except (OSError, json.JSONDecodeError):
        return None


def _rate(ok: int, total: int) -> dict[str, Any]:
    interval = wilson(ok, total)
    return {
        "ok": ok,
        "total": total,
        "rate": round(ok / total, 4) if total else None,
        "wilson95": None if interval is None else [round(interval[0], 4), round(interval[1], 4)],
    }


def _ranked(reasons: Iterable[tuple[str | None, int]]) -> list[dict[str, Any]]:
    """Failure reasons grouped once normalised, most frequent first; each with its seeds and
    one reason as it was written."""
    groups: dict[str, dict[str, Any]] = {}
    for reason, seed in reasons:
        key = normalise_reason(reason)
        group = groups.setdefault(key, {"reason": key, "count": 0, "example": reason, "seeds": []})
        group["count"] += 1
        if seed not in group["seeds"]:
            group["seeds"].append(seed)
    return sorted(groups.values(), key=lambda g: (-g["count"], g["reason"]))


def campaign_figures(rows: Sequence[dict[str, Any]], settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every figure of ``campaign.json`` from the episode rows (any order)."""
    rows = sorted(rows, key=lambda r: r["seed"])
    statuses = Counter(r["status"] for r in rows)
    connections = [(r["seed"], c) for r in rows for c in (r.get("connections") or [])]
    conn_ok = sum(c.get("status") == "SUCCESS" for _, c in connections)

    stages: dict[str, Counter] = defaultdict(Counter)
    for _, c in connections:
        for stage, count in (c.get("attempts_by_stage") or {}).items():
            stages[stage][int(count)] += 1
    attempts = {
        stage: {
            "mean": round(sum(k * n for k, n in hist.items()) / sum(hist.values()), 3),
            "max": max(hist),
            "histogram": {str(k): hist[k] for k in sorted(hist)},
        }
        for stage, hist in sorted(stages.items())
    }

    def by(key: str) -> dict[str, dict[str, Any]]:
        groups: dict[str, list[bool]] = defaultdict(list)
        for _, c in connections:
            if c.get(key) is not None:
                groups[str(c[key])].append(c.get("status") == "SUCCESS")
        return {name: _rate(sum(v), len(v)) for name, v in sorted(groups.items())}

    wall_per_connection = [
        r["wall_s"] / len(r["connections"]) for r in rows if r.get("connections") and r.get("wall_s") is not None
    ]
    faults: dict[str, dict[str, int]] = {}
    for r in rows:
        for f in r.get("faults") or []:
            entry = faults.setdefault(_fault_text(f), {"episodes": 0})
            entry["episodes"] += 1
            entry["acted_in"] = entry.get("acted_in", 0) + (int(f.get("acted", 0)) > 0)
    reshape = [r["reshape"] for r in rows if r.get("reshape")]
    figures: dict[str, Any] = {
        "settings": settings or {},
        "episodes": len(rows),
        "seeds": [rows[0]["seed"], rows[-1]["seed"]] if rows else None,
        "status_counts": dict(sorted(statuses.items())),
        "success": _rate(statuses.get("SUCCESS", 0), len(rows)),
        "connections": _rate(conn_ok, len(connections)),
        "failure_reasons": _ranked((r.get("reason"), r["seed"]) for r in rows if r["status"] != "SUCCESS"),
        "connection_failure_reasons": _ranked(
            (c.get("failure_reason"), seed) for seed, c in connections if c.get("status") != "SUCCESS"
        ),
        "attempts_by_stage": attempts,
        "per_wire": by("wire"),
        "per_terminal": by("terminal"),
        "robot_s_per_episode": _spread(r.get("robot_s") for r in rows),
        "wall_s_per_episode": _spread(r.get("wall_s") for r in rows),
        "robot_s_per_connection": _spread(c.get("robot_s") for _, c in connections),
        "wall_s_per_connection": _spread(wall_per_connection),
        # As injected, with how many episodes it acted in (a fault that never acts is visible).
        "faults": faults or {name: {"episodes": 0, "acted_in": 0} for name in (settings or {}).get("faults", [])},
    }
    if reshape:
        figures["reshape"] = {
            "overlap": _spread(x.get("overlap") for x in reshape),
            "steps": _spread(x.get("steps") for x in reshape),
        }
    return figures


def read_episodes(out_dir: Path, repair: bool = False) -> list[dict[str, Any]]:
    """The rows of ``episodes.jsonl``. A last line cut short (the campaign was killed while
    writing it) is dropped; with ``repair`` it is also cut from the file."""
    path = out_dir / EPISODES_FILE
    if not path.exists():
        return []
    data = path.read_bytes()
    rows, good = [], 0
    for line in data.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise UserError(f"{display_path(path)}: line {len(rows) + 1} is not JSON ({exc.msg})") from None
        good += len(line)
    if repair and good < len(data):
        with path.open("r+b") as f:
            f.truncate(good)
    return rows


def write_figures(out_dir: Path, settings: dict[str, Any] | None = None, with_report: bool = True) -> dict[str, Any]:
    """Write ``campaign.json`` (and ``report.html``) from ``episodes.jsonl``; the figures.

    ``settings`` (tree, faults, ...) default to those of the ``campaign.json`` already there.
    """
    rows = read_episodes(out_dir)
    path = out_dir / FIGURES_FILE
    if settings is None:
        settings = read_settings(out_dir)
    if not settings and rows:  # campaign.json gone: what the rows themselves say
        first = rows[0]
        settings = {key: first.get(key) for key in ("tree", "backend", "scene")}
        settings["faults"] = sorted({_fault_text(f) for f in first.get("faults") or []})
    figures = campaign_figures(rows, settings)
    _write_atomic(path, json.dumps(figures, indent=2) + "\n")
    if with_report:
        from .report import render_report

        _write_atomic(out_dir / REPORT_FILE, render_report(rows, figures))
    return figures


def _write_atomic(path: Path, text: str) -> None:
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text, encoding="utf-8")
    os.replace(partial, path)
