"""LOOP: orientation as extra classes of a plain object detector (thesis ch. 3, eq. 3.1-3.3).

The angle range [0, 2π) is cut into ``k`` bins of ``θ̂`` each and every object class ``c`` is
expanded into ``k`` classes ``ĉ = c k + ⌊θ / θ̂⌋`` (eq. 3.2); a detector that predicts ``ĉ``
predicts the class and the quantised orientation at once, and eq. 3.3 splits ``ĉ`` back.
LOOP_10 (10° bins, 36 per class) had the best mAP in the thesis (Table 3.1: 0.99 overall),
so that is what the terminal detector uses.

Angles are image angles: measured from the image's u axis (right) towards its v axis
(down), i.e. clockwise on screen, as the thesis' "clockwise-rotated" oriented boxes.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = [
    "BIN_RAD",
    "CLASS_BAD",
    "CLASS_GOOD",
    "CLASS_NAMES",
    "K_BINS",
    "NUM_CLASSES",
    "NUM_EXPANDED",
    "angle_of",
    "bin_count",
    "f_o2u",
    "f_u2o",
]

BIN_DEG = 10.0  # θ̂ of LOOP_10, deg (thesis §3.4.3, Table 3.1: the best discretisation)
BIN_RAD = math.radians(BIN_DEG)  # θ̂, rad
CLASS_GOOD = 0  # a wire terminal, the thesis' C1 (§2.5.1, Fig. 2.7a)
CLASS_BAD = 1  # a bad-crimped ferrule, the thesis' C2
CLASS_NAMES = ("terminal", "bad_crimped")
NUM_CLASSES = len(CLASS_NAMES)  # C


def bin_count(bin_rad: float) -> int:
    """``k = ⌈2π / θ̂⌉`` (thesis §3.3.1): how many bins cover the full turn.

    Raises:
        ValueError: ``bin_rad`` is not in (0, 2π].
    """
    if not 0.0 < bin_rad <= 2.0 * math.pi:
        raise ValueError(f"bin_rad must be in (0, 2π], got {bin_rad}")
    # The rounding guard keeps 2π / θ̂ = 36.0000000001 (float error of radians(10)) at 36.
    return math.ceil(round(2.0 * math.pi / bin_rad, 9))


K_BINS = bin_count(BIN_RAD)  # k = 36 for LOOP_10
NUM_EXPANDED = NUM_CLASSES * K_BINS  # C' = k C = 72 expanded classes


def angle_of(vector: npt.ArrayLike) -> float | np.ndarray:
    """The angle of an image vector in [0, 2π) (thesis eq. 3.1).

    ``θ = atan2(v_y, v_x)`` when ``v_y ≥ 0``, else ``2π + atan2(v_y, v_x)``, with ``v_x``
    along u (right) and ``v_y`` along v (down).

    Args:
        vector: (2,) or (N, 2) image vectors (u, v components); need not be unit.

    Returns:
        A float for one vector, an (N,) array for several, rad in [0, 2π).
    """
    v = np.asarray(vector, dtype=float)
    theta = np.arctan2(v[..., 1], v[..., 0])
    theta = np.where(theta < 0.0, theta + 2.0 * np.pi, theta)
    # atan2 of (-0.0, x<0) is -π and 2π + (-tiny) rounds to 2π: both belong at the range's ends.
    theta = np.where(theta >= 2.0 * np.pi, 0.0, theta)
    return float(theta) if theta.ndim == 0 else theta


def f_o2u(class_index: int | np.ndarray, angle_rad: float | np.ndarray, bin_rad: float = BIN_RAD):
    """Oriented-to-unoriented (thesis eq. 3.2): ``ĉ = c k + ⌊θ / θ̂⌋``.

    Args:
        class_index: c, scalar or (N,) ints in [0, C).
        angle_rad: θ, scalar or (N,), rad; wrapped into [0, 2π) first, so any real angle works.
        bin_rad: θ̂, the quantisation step, rad.

    Returns:
        ĉ, an int for scalar inputs, else an (N,) int64 array.
    """
    k = bin_count(bin_rad)
    theta = np.mod(np.asarray(angle_rad, dtype=float), 2.0 * np.pi)
    # min(): an angle within rounding of 2π (np.mod can return exactly 2π) stays in the last bin.
    bins = np.minimum(np.floor(theta / bin_rad).astype(np.int64), k - 1)
    expanded = np.asarray(class_index, dtype=np.int64) * k + bins
    return int(expanded) if expanded.ndim == 0 else expanded


def f_u2o(expanded: int | np.ndarray, bin_rad: float = BIN_RAD):
    """Unoriented-to-oriented (thesis eq. 3.3): ``c = ⌊ĉ / k⌋``, ``θ`` from ``ĉ mod k``.

    Eq. 3.3 returns the bin's lower edge ``θ̂ (ĉ mod k)``; this returns the bin's centre
    ``θ̂ (ĉ mod k + ½)`` instead (of the clipped last bin when θ̂ does not divide 2π), which
    halves the worst-case quantisation error (θ̂/2 instead of θ̂) and makes the error of a
    correct bin unbiased. Hence ``f_u2o(f_o2u(c, θ))`` gives back c exactly and θ within θ̂/2.

    Args:
        expanded: ĉ, scalar or (N,) ints in [0, k C).
        bin_rad: θ̂, the quantisation step used to encode, rad.

    Returns:
        (c, θ): ints and a float in [0, 2π) for a scalar ĉ, else an (N,) int64 and an (N,) float array.
    """
    k = bin_count(bin_rad)
    e = np.asarray(expanded, dtype=np.int64)
    class_index = e // k
    lower = (e % k) * bin_rad
    # The centre of [lower, upper): when θ̂ does not divide 2π the last bin is narrower.
    angle = 0.5 * (lower + np.minimum(lower + bin_rad, 2.0 * np.pi))
    if e.ndim == 0:
        return int(class_index), float(angle)
    return class_index, angle
