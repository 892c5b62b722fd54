"""A campaign's ``report.html`` (DESIGN §9): one self-contained page, plots as inline SVG
drawn by matplotlib, nothing fetched from anywhere; links to each episode's record."""

from __future__ import annotations

import html
import io
from collections.abc import Sequence
from typing import Any

STATUS_COLOURS = {"SUCCESS": "#2e7d32", "FAILURE": "#c62828", "ERROR": "#6a1b9a", "INTERRUPTED": "#9e9e9e"}
_STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 24px auto; max-width: 1100px; color: #222; }
h1 { font-size: 22px; } h2 { font-size: 17px; margin-top: 28px; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 8px 0; } td, th { padding: 3px 10px; border-bottom: 1px solid #eee;
text-align: left; vertical-align: top; } th { background: #f5f5f5; } td.num { text-align: right; }
.SUCCESS { color: #2e7d32; } .FAILURE { color: #c62828; } .ERROR { color: #6a1b9a; }
figure { margin: 8px 0; } figure svg { max-width: 100%; height: auto; } .muted { color: #777; }
"""


def _svg(fig: Any) -> str:
    """A matplotlib figure as inline SVG markup (text as paths: no fonts needed by the reader)."""
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "path", "svg.hashsalt": "wiring-bt"}):
        fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None})
    text = buf.getvalue()
    return text[text.index("<svg") :]


def _figure(width: float = 7.5, height: float = 3.0) -> Any:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    return fig, fig.add_subplot(1, 1, 1)


def _reasons_chart(reasons: Sequence[dict[str, Any]], title: str) -> str:
    top = list(reasons[:12])[::-1]
    fig, ax = _figure(8.5, 0.45 * len(top) + 1.0)
    labels = [r["reason"] if len(r["reason"]) <= 70 else r["reason"][:67] + "..." for r in top]
    ax.barh(range(len(top)), [r["count"] for r in top], color="#c62828")
    ax.set_yticks(range(len(top)), labels, fontsize=8)
    ax.set_xlabel("count")
    ax.set_title(title, fontsize=10)
    ax.xaxis.get_major_locator().set_params(integer=True)
    return _svg(fig)


def _robot_time_chart(rows: Sequence[dict[str, Any]]) -> str:
    fig, ax = _figure()
    groups = {}
    for row in rows:
        if row.get("robot_s") is not None:
            groups.setdefault(row["status"], []).append(row["robot_s"])
    values = [v for vs in groups.values() for v in vs]
    bins = min(30, max(5, len(values) // 2)) if values else 5
    names = sorted(groups)
    ax.hist(
        [groups[n] for n in names],
        bins=bins,
        stacked=True,
        label=names,
        color=[STATUS_COLOURS.get(n, "#555") for n in names],
    )
    ax.set_xlabel("robot time per episode (s)")
    ax.set_ylabel("episodes")
    if names:
        ax.legend(fontsize=8)
    return _svg(fig)


def _seed_chart(rows: Sequence[dict[str, Any]]) -> str:
    fig, ax = _figure(8.5, 2.4)
    order = ["SUCCESS", "FAILURE", "ERROR", "INTERRUPTED"]
    present = [s for s in order if any(r["status"] == s for r in rows)] + sorted(
        {r["status"] for r in rows} - set(order)
    )
    for status in present:
        seeds = [r["seed"] for r in rows if r["status"] == status]
        ax.scatter(seeds, [present.index(status)] * len(seeds), s=18, marker="s", color=STATUS_COLOURS.get(status))
    ax.set_yticks(range(len(present)), present, fontsize=8)
    ax.set_ylim(-0.7, len(present) - 0.3)
    ax.set_xlabel("seed")
    ax.set_title("outcome by seed", fontsize=10)
    return _svg(fig)


def _rate_chart(groups: dict[str, dict[str, Any]], title: str) -> str:
    names = list(groups)
    fig, ax = _figure(max(3.0, 0.6 * len(names) + 1.5), 2.8)
    rates = [groups[n]["rate"] or 0.0 for n in names]
    low = [r - groups[n]["wilson95"][0] for n, r in zip(names, rates, strict=True)]
    high = [groups[n]["wilson95"][1] - r for n, r in zip(names, rates, strict=True)]
    ax.bar(range(len(names)), rates, yerr=[low, high], capsize=3, color="#1565c0")
    ax.set_xticks(range(len(names)), names, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success (Wilson 95 %)")
    ax.set_title(title, fontsize=10)
    return _svg(fig)


def _head(*titles: str) -> str:
    return "<table><tr>" + "".join(f"<th>{html.escape(t)}</th>" for t in titles) + "</tr>"


def _num(value: Any) -> tuple[str, str]:
    return (str(value), "num")


def _tr(*cells: str | tuple[str, str], row_id: str | None = None) -> str:
    """A table row of markup cells; a (markup, css class) pair for a classed cell."""
    out = [f"<tr id='{row_id}'>" if row_id else "<tr>"]
    for cell in cells:
        text, cls = cell if isinstance(cell, tuple) else (cell, None)
        out.append(f"<td class='{cls}'>{text}</td>" if cls else f"<td>{text}</td>")
    return "".join(out) + "</tr>"


def rate_text(rate: dict[str, Any], digits: int = 1) -> str:
    """``ok/total = r % (95 % CI lo–hi %)`` of a rate entry; '-' for no trials."""
    if not rate["total"]:
        return "-"
    low, high = rate["wilson95"]
    form = f"{{:.{digits}f}}"
    return (
        f"{rate['ok']}/{rate['total']} = {form.format(100 * rate['rate'])} % "
        f"(95 % CI {form.format(100 * low)}–{form.format(100 * high)} %)"
    )


def _fmt(value: Any, form: str | None = None) -> str:
    if value is None:
        return "-"
    return (form or ("{:.1f}" if abs(value) >= 10 else "{:.2f}")).format(value)


def render_report(rows: Sequence[dict[str, Any]], figures: dict[str, Any]) -> str:
    """The whole page as a string."""
    import matplotlib

    matplotlib.use("Agg", force=False)  # never a window, whatever the user's default backend
    esc = html.escape
    rows = sorted(rows, key=lambda r: r["seed"])
    settings = figures.get("settings") or {}
    tree = settings.get("tree") or (rows[0].get("tree") if rows else "?")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>wiring-bt campaign: {esc(str(tree))}</title>",
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>Campaign: {esc(str(tree))}</h1>",
        "<p class='muted'>"
        + esc(
            f"tree file {settings.get('tree_file', '?')} (digest {settings.get('tree_digest', '?')}), "
            f"backend {settings.get('backend', '?')}, scene {settings.get('scene') or 'default'}, "
            f"faults: {', '.join(settings.get('faults') or []) or 'none'}"
        )
        + "</p>",
    ]
    if not rows:
        parts.append("<p>No episode has finished yet.</p></body></html>")
        return "\n".join(parts)

    counts = ", ".join(f"{k} {v}" for k, v in figures["status_counts"].items())
    table = [
        ("episodes", f"{figures['episodes']} (seeds {figures['seeds'][0]}–{figures['seeds'][1]}): {counts}"),
        ("episode success", rate_text(figures["success"])),
        ("connections", rate_text(figures["connections"])),
    ]
    for key, title in (
        ("robot_s_per_episode", "robot time per episode"),
        ("wall_s_per_episode", "wall time per episode"),
        ("robot_s_per_connection", "robot time per connection"),
        ("wall_s_per_connection", "wall time per connection"),
    ):
        spread = figures[key]
        if spread["n"]:
            table.append((title, f"median {_fmt(spread['median'])} s, p90 {_fmt(spread['p90'])} s (n = {spread['n']})"))
    if "reshape" in figures:
        overlap = figures["reshape"]["overlap"]
        table.append(
            ("reshape overlap", f"median {_fmt(overlap['median'], '{:.3f}')}, p90 {_fmt(overlap['p90'], '{:.3f}')}")
        )
    parts.append("<h2>Success</h2><table>")
    parts.extend(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in table)
    parts.append("</table>")

    for key, title in (
        ("failure_reasons", "Episode failure reasons"),
        ("connection_failure_reasons", "Connection failure reasons"),
    ):
        reasons = figures.get(key) or []
        if not reasons:
            continue
        parts.append(f"<h2>{esc(title)}</h2><figure>{_reasons_chart(reasons, title.lower())}</figure>")
        parts.append(_head("count", "reason (numbers as #)", "seeds"))
        for r in reasons:
            seeds = " ".join(f'<a href="#s{s}">s{s}</a>' for s in r["seeds"][:20]) + (
                " ..." if len(r["seeds"]) > 20 else ""
            )
            parts.append(_tr(_num(r["count"]), esc(r["reason"]), seeds))
        parts.append("</table>")

    parts.append(f"<h2>Robot time</h2><figure>{_robot_time_chart(rows)}</figure>")
    parts.append(f"<h2>Success against seed</h2><figure>{_seed_chart(rows)}</figure>")
    if figures.get("per_wire"):
        parts.append("<h2>Per wire and per terminal</h2>")
        parts.append(f"<figure>{_rate_chart(figures['per_wire'], 'per wire')}</figure>")
        parts.append(f"<figure>{_rate_chart(figures['per_terminal'], 'per terminal')}</figure>")
    if figures.get("attempts_by_stage"):
        parts.append("<h2>Attempts per stage</h2>" + _head("stage", "mean", "max", "tries: connections"))
        for stage, a in figures["attempts_by_stage"].items():
            hist = ", ".join(f"{k}: {v}" for k, v in a["histogram"].items())
            parts.append(_tr(esc(stage), _num(f"{a['mean']:.2f}"), _num(a["max"]), esc(hist)))
        parts.append("</table>")
    if figures.get("faults"):
        parts.append("<h2>Faults</h2>" + _head("fault", "episodes", "acted in"))
        for name, f in figures["faults"].items():
            parts.append(_tr(esc(name), _num(f["episodes"]), _num(f.get("acted_in", 0))))
        parts.append("</table>")

    parts.append("<h2>Episodes</h2>" + _head("seed", "status", "robot s", "wall s", "connections", "reason", "record"))
    for row in rows:
        conns = row.get("connections") or []
        conn_text = f"{sum(c.get('status') == 'SUCCESS' for c in conns)}/{len(conns)}" if conns else "-"
        run = row.get("run")
        links = (
            f'<a href="{esc(run)}/summary.json">summary</a> <a href="{esc(run)}/events.jsonl">events</a>'
            if run
            else "<span class='muted'>none</span>"
        )
        status = esc(row["status"])
        cells = (
            _num(row["seed"]),
            (status, status),
            _num(_fmt(row.get("robot_s"))),
            _num(_fmt(row.get("wall_s"))),
            conn_text,
            esc(row.get("reason") or ""),
            links,
        )
        parts.append(_tr(*cells, row_id=f"s{row['seed']}"))
    parts.append("</table></body></html>")
    return "\n".join(parts)
