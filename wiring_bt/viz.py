"""Pictures of a tree: Graphviz dot (and svg/png through the ``dot`` binary), ascii and
unicode text; static, or with each node's status."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import py_trees
from py_trees.common import Status

from .build import WiringTree
from .errors import UserError

FORMATS = ("unicode", "ascii", "dot", "svg", "png")
GRAPHVIZ_HINT = "Graphviz's `dot` is not installed: `apt-get install graphviz` (Debian/Ubuntu), or use --format dot"

_KIND_SYMBOL = {
    "unicode": {"sequence": "→", "selector": "?", "parallel": "⇉", "decorator": "◇", "leaf": "•"},
    "ascii": {"sequence": "[>]", "selector": "[?]", "parallel": "[=]", "decorator": "<>", "leaf": "--"},
}
_STATUS_SYMBOL = {
    "unicode": {Status.SUCCESS: "✓", Status.FAILURE: "✕", Status.RUNNING: "*", Status.INVALID: "-"},
    "ascii": {Status.SUCCESS: "o", Status.FAILURE: "x", Status.RUNNING: "*", Status.INVALID: "-"},
}
_STATUS_COLOUR = {
    Status.SUCCESS: "#b7e4b0",
    Status.FAILURE: "#f4a6a6",
    Status.RUNNING: "#ffe08a",
    Status.INVALID: "#ffffff",
}


def _role(tree: WiringTree, node: py_trees.behaviour.Behaviour) -> str:
    info = tree.info[node.id]
    if info.kind == "composite":
        return "selector" if info.type == "selector" else info.type
    return info.kind


def text_tree(tree: WiringTree, style: str = "unicode", statuses: bool = False) -> str:
    """The tree as indented text; with ``statuses``, each node's status and message."""
    kinds, marks = _KIND_SYMBOL[style], _STATUS_SYMBOL[style]
    lines: list[str] = []

    def visit(node: py_trees.behaviour.Behaviour, depth: int) -> None:
        info = tree.info[node.id]
        label = node.name if node.name == info.type else f"{node.name} ({info.type})"
        line = f"{'    ' * depth}{kinds[_role(tree, node)]} {label}"
        if statuses:
            line += f" [{marks[node.status]}]"
            reason = getattr(node, "failure_reason", None) if node.status == Status.FAILURE else None
            message = reason or node.feedback_message
            if message and node.status != Status.INVALID:
                line += f" -- {message}"
        lines.append(line)
        for child in node.children:
            visit(child, depth + 1)

    visit(tree.root, 0)
    return "\n".join(lines) + "\n"


def _quote(text: str) -> str:
    """A dot string; real newlines become dot's centred line breaks."""
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def dot_tree(tree: WiringTree, statuses: bool = False) -> str:
    """Graphviz source of the tree; with ``statuses``, nodes are coloured by status."""
    shapes = {
        "sequence": "box",
        "selector": "octagon",
        "parallel": "parallelogram",
        "decorator": "ellipse",
        "leaf": "box",
    }
    symbol = _KIND_SYMBOL["unicode"]
    out = [
        f"digraph {_quote(tree.spec.name)} {{",
        '  graph [rankdir=TB, fontname="Helvetica", ordering=out];',
        '  node [fontname="Helvetica", fontsize=11, style="filled,rounded", fillcolor="#ffffff"];',
        "  edge [arrowsize=0.6];",
    ]
    ids: dict[object, str] = {}
    for index, node in enumerate(tree.nodes()):
        ids[node.id] = f"n{index}"
        info = tree.info[node.id]
        role = _role(tree, node)
        label = f"{symbol[role]} {node.name}"
        if node.name != info.type:
            label += f"\n({info.type})"
        attrs = {
            "label": label,
            "shape": shapes[role],
            "tooltip": f"{info.path}\n{info.loc}",
        }
        if role == "leaf":
            attrs["style"] = "filled"
        if statuses:
            attrs["fillcolor"] = _STATUS_COLOUR[node.status]
            reason = getattr(node, "failure_reason", None)
            if node.status == Status.FAILURE and reason:
                attrs["xlabel"] = reason[:60]
        body = ", ".join(f"{k}={_quote(v)}" for k, v in attrs.items())
        out.append(f"  {ids[node.id]} [{body}];")
    for node in tree.nodes():
        for child in node.children:
            out.append(f"  {ids[node.id]} -> {ids[child.id]};")
    out.append("}")
    return "\n".join(out) + "\n"


def have_graphviz() -> bool:
    return shutil.which("dot") is not None


def render_graphviz(dot_source: str, fmt: str, target: Path) -> None:
    """Render dot source to ``target`` as svg or png.

    Raises:
        UserError: Graphviz is not installed, or it failed.
    """
    executable = shutil.which("dot")
    if executable is None:
        raise UserError(GRAPHVIZ_HINT)
    result = subprocess.run(
        [executable, f"-T{fmt}", "-o", str(target)],
        input=dot_source.encode(),
        capture_output=True,
        check=False,
    )
    if result.returncode != 0:
        raise UserError(f"Graphviz failed to render {target}: {result.stderr.decode(errors='replace').strip()}")
