"""Target shapes for rope reshaping (thesis §5.5.6: 30 target shapes), on the table.

A shape is the rope's centreline as a curvature profile integrated along its length (the
rope's own length, so that every target can be reached without stretching it), turned to
a heading and centred on a point of the table. ``named_shape`` gives the library's shapes
by name; ``TARGET_SHAPES`` lists the 30 the DQN trains on and the benchmark draws from.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wiring_bt.errors import UserError

ROPE_LENGTH_M = 0.5  # sim/scenes/reshape.yaml: 20 segments of 25 mm

# name -> (curvature profile kind, total turn in degrees)
_PROFILES: dict[str, tuple[str, float]] = {
    "straight": ("arc", 0.0),
    "arc60": ("arc", 60.0),
    "arc120": ("arc", 120.0),
    "u": ("arc", 180.0),
    "s": ("s", 120.0),
    "s_wide": ("s", 80.0),
    "l": ("corner", 90.0),
    "hook": ("hook", 150.0),
    "wave": ("wave", 70.0),
    "zigzag": ("zigzag", 60.0),
}
DEFAULT_TARGET = "arc120"


def _curvature(kind: str, turn_rad: float, s: np.ndarray) -> np.ndarray:
    """Curvature (rad per unit length, s in [0, 1]) whose integral over the rope is the shape."""
    if kind == "arc":
        return np.full_like(s, turn_rad)
    if kind == "s":
        return np.where(s < 0.5, 2 * turn_rad, -2 * turn_rad) * 0.5
    if kind == "corner":  # straight, a bend in the middle fifth, straight
        return np.where(np.abs(s - 0.5) < 0.1, turn_rad / 0.2, 0.0)
    if kind == "hook":  # straight for 60 %, then the turn
        return np.where(s > 0.6, turn_rad / 0.4, 0.0)
    if kind == "wave":
        return turn_rad * math.pi * np.cos(2 * math.pi * s) / 1.0
    if kind == "zigzag":
        return turn_rad * 2.5 * np.sign(np.sin(3 * math.pi * s))
    raise ValueError(kind)


def shape_points(
    name: str, centre_m: tuple[float, float] = (0.45, 0.0), heading_deg: float = 90.0, count: int = 64
) -> np.ndarray:
    """(count, 2) table points (x, y), m, of shape ``name`` centred on ``centre_m``, its
    chord turned to ``heading_deg`` (about the vertical, from +x)."""
    if name not in _PROFILES:
        raise UserError(f"unknown target shape '{name}' (shapes: {', '.join(sorted(_PROFILES))})")
    kind, turn_deg = _PROFILES[name]
    s = np.linspace(0.0, 1.0, 400)
    kappa = _curvature(kind, math.radians(turn_deg), s)
    theta = np.concatenate([[0.0], np.cumsum((kappa[1:] + kappa[:-1]) / 2 * np.diff(s))])
    step = ROPE_LENGTH_M * np.diff(s)
    xy = np.zeros((len(s), 2))
    xy[1:, 0] = np.cumsum(np.cos(theta[:-1]) * step)
    xy[1:, 1] = np.cumsum(np.sin(theta[:-1]) * step)
    chord = xy[-1] - xy[0]
    turn = math.radians(heading_deg) - math.atan2(chord[1], chord[0])
    rotation = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    xy = xy @ rotation.T
    xy += np.asarray(centre_m) - (xy.min(axis=0) + xy.max(axis=0)) / 2
    index = np.linspace(0, len(s) - 1, count).round().astype(int)
    return xy[index]


# 30 targets: each shape at three headings (the rope lies along y at the start).
TARGET_SHAPES: tuple[tuple[str, float], ...] = tuple(
    (name, heading) for name in _PROFILES for heading in (90.0, 60.0, 120.0)
)


def load_key_points(path: Path) -> np.ndarray:
    """A key-points file: YAML or JSON ``points: [[x, y], ...]`` in metres on the table."""
    from wiring_bt.yamlloc import load_yaml, plain

    if not path.exists():
        raise UserError(f"target key-points file {path}: no such file")
    document, problems = load_yaml(path)
    if problems:
        raise UserError(str(problems[0]))
    data = plain(document)
    points = data.get("points") if isinstance(data, dict) else data
    try:
        array = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        array = np.zeros((0,))
    if array.ndim != 2 or array.shape[1] not in (2, 3) or len(array) < 2:
        raise UserError(f"{path}: expected points: [[x, y], ...] (metres on the table), at least two")
    return array[:, :2]
