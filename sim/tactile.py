"""The 4×4 tactile pad (thesis §2.4): contacts on the pad -> 16 taxel values.

The real sensor is a silicone layer over 16 photo-reflectors; a load deforms the layer
under and around it. PyBullet returns only a few contact points per rigid contact (bullet3
#1434), one to three per capsule or cylinder on the pad, at places that say little about
where a wire really bears. So for a wire the physics gives only *how much* it presses
(the contacts' total normal and shear force) and the wire's geometry gives *where*: the
silicone is a Winkler layer, each bit of the wire's centreline under the pad loads it in
proportion to how far it sinks into the layer (:func:`layer_loads`). A grasp straddling the
ferrule's root thus loads mostly the ferrule's part of the pad (the ferrule is thicker than
the insulation), and a wire pitched in the pad's plane loads a slanted line. Each load is spread
over the taxels with a Gaussian kernel whose width stands for the layer's spread,
normalised so the pad reads the whole load.
A tangential (shear) force drags the layer: it adds load on the side the force points to
and removes it on the other, so a normal press gives a symmetric pattern and shear an
asymmetric one (the distinction thesis §2.5.5 and ch. 4 rely on). Then the sensor's own
imperfections: per-taxel offsets (removed by a tare, as the thesis resets the sensor per
grasp), noise, a sensitivity floor and saturation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wiring_bt.backend import TactileFrame


@dataclass(frozen=True)
class TactileSpec:
    """Sensor constants.

    Attributes:
        pitch_m: taxel spacing (a 16 mm pad with 4 × 4 taxels).
        spread_m: standard deviation of the layer's load spread (about half a taxel).
        shear_gain: asymmetric load per unit shear force, at one spread from the contact.
        noise_n: per-taxel Gaussian noise.
        sensitivity_n: the smallest load the sensor detects (thesis §2.4: about 0.3 N); a
            pad load below it reads zero. Per taxel, a quarter of it (a load shared by the
            four taxels around it is just detected).
        saturation_n: the largest load (thesis §2.4: up to 30 N); per taxel, a quarter.
        offset_n: scale of the per-taxel offsets a grasp leaves (removed by a tare).
        period_s: sampling period (thesis §4.3: 25 ms, 40 Hz).
        layer_stiffness_n_m2: the silicone layer's line stiffness, N per metre of wire per
            metre of sinking: a 3 N grip on 16 mm of wire sinks it ~0.3 mm. A ferrule stands
            0.25–0.3 mm proud of its insulation, so a grasp straddling its root loads the
            ferrule's side about three times as much. (A wire pressed on this pad alone can
            lie ~0.1 mm off parallel to it, which shifts its load by a third at most.)
        half_size_m: half the pad's side (the taxel grid's footprint).
        line_step_m: spacing of the centreline samples a wire contact is cut into.
    """

    rows: int = 4
    cols: int = 4
    pitch_m: float = 0.004
    spread_m: float = 0.0025
    shear_gain: float = 0.6
    noise_n: float = 0.02
    sensitivity_n: float = 0.3
    saturation_n: float = 30.0
    offset_n: float = 0.05
    period_s: float = 0.025
    layer_stiffness_n_m2: float = 6e5
    half_size_m: float = 0.008
    line_step_m: float = 0.0005

    def taxel_centres(self) -> np.ndarray:
        """(16, 2) taxel centres in the pad frame's (x, z), row-major, row 0 at the fingertip."""
        cols = (np.arange(self.cols) - (self.cols - 1) / 2) * self.pitch_m
        rows = ((self.rows - 1) / 2 - np.arange(self.rows)) * self.pitch_m
        return np.array([(x, z) for z in rows for x in cols])


@dataclass(frozen=True)
class PadContact:
    """One contact point on the pad, in the pad frame.

    Attributes:
        position_m: (2,) where on the pad (x, z).
        normal_n: compressive force on the pad.
        shear_n: (2,) tangential force the object exerts on the pad, along (x, z).
    """

    position_m: np.ndarray
    normal_n: float
    shear_n: np.ndarray


def layer_loads(gaps_m: np.ndarray, lengths_m: np.ndarray, total_n: float, stiffness_n_m2: float) -> np.ndarray:
    """How a Winkler layer shares a load among the bits of a body pressed into it.

    Bit i lies ``gaps_m[i]`` from the undeformed surface and is ``lengths_m[i]`` long. Pressed
    in rigidly by ``e``, it carries ``k · ℓ_i · max(0, e − g_i)``; ``e`` is the one for which
    the loads add up to ``total_n``.

    Returns:
        (n,) loads, N, summing to ``total_n`` (zeros if there is no load or no length).
    """
    gaps = np.asarray(gaps_m, dtype=float)
    lengths = np.asarray(lengths_m, dtype=float)
    loads = np.zeros(len(gaps))
    if total_n <= 0.0 or len(gaps) == 0 or lengths.sum() <= 0.0:
        return loads
    order = np.argsort(gaps)
    g, ell = gaps[order], lengths[order]
    # With the m nearest bits in contact, e = (F/k + Σ ℓ g) / Σ ℓ; the right m is the first
    # whose e does not reach the next bit.
    cum_l, cum_lg = np.cumsum(ell), np.cumsum(ell * g)
    sink = 0.0
    for m in range(len(g)):
        if cum_l[m] <= 0.0:
            continue
        sink = (total_n / stiffness_n_m2 + cum_lg[m]) / cum_l[m]
        if m + 1 == len(g) or sink <= g[m + 1]:
            break
    loads[order] = stiffness_n_m2 * ell * np.maximum(0.0, sink - g)
    return loads * (total_n / loads.sum())


def line_contacts(
    spec: TactileSpec,
    centreline_m: np.ndarray,
    radii_m: np.ndarray,
    normal_n: float,
    shear_n: np.ndarray,
) -> list[PadContact]:
    """A body's contact on the pad as loads along its centreline (see the module's notes).

    Args:
        spec: sensor constants.
        centreline_m: (n, 3) points along the body's axis, ``spec.line_step_m`` apart, in the
            pad frame (x, z on the pad; the body on the -y side, y = 0 the contact face).
        radii_m: (n,) the body's radius at each point.
        normal_n: the total normal force the body exerts on the pad (from the physics).
        shear_n: (2,) the total tangential force along the pad's (x, z).

    Returns:
        One :class:`PadContact` per loaded point over the pad; empty if none lies over it.
    """
    points = np.asarray(centreline_m, dtype=float).reshape(-1, 3)
    over = (np.abs(points[:, 0]) <= spec.half_size_m) & (np.abs(points[:, 2]) <= spec.half_size_m)
    if not over.any():
        return []
    points, radii = points[over], np.asarray(radii_m, dtype=float)[over]
    gaps = -points[:, 1] - radii
    loads = layer_loads(gaps, np.full(len(gaps), spec.line_step_m), normal_n, spec.layer_stiffness_n_m2)
    shares = loads / max(loads.sum(), 1e-12)
    return [
        PadContact(np.array([point[0], point[2]]), float(load), np.asarray(shear_n) * share)
        for point, load, share in zip(points, loads, shares, strict=True)
        if load > 0.0
    ]


def taxel_pattern(spec: TactileSpec, contacts: list[PadContact]) -> np.ndarray:
    """The ideal (noise-free, offset-free) 16 taxel loads, N, for the given contacts.

    Each contact's normal load is spread by the layer's kernel. The contacts' total shear
    drags the layer under the whole footprint: load moves towards where the shear points,
    in proportion to each taxel's distance ahead of the footprint's load centroid. (Taken
    contact by contact, the drag of a wire lying across the whole pad would cancel between
    its neighbouring bits, and an axial pull on a held wire, which the real sensor reads,
    thesis §4.3, would leave no trace.)
    """
    centres = spec.taxel_centres()
    normal = np.zeros(len(centres))
    total_n, moment, shear = 0.0, np.zeros(2), np.zeros(2)
    for contact in contacts:
        if contact.normal_n <= 0.0:
            continue
        delta = centres - contact.position_m  # (16, 2)
        weights = np.exp(-np.sum(delta**2, axis=1) / (2 * spec.spread_m**2))
        total = weights.sum()
        if total < 1e-12:
            continue  # the contact is far outside the pad
        normal += contact.normal_n * weights / total
        total_n += contact.normal_n
        moment += contact.normal_n * np.asarray(contact.position_m, dtype=float)
        shear += np.asarray(contact.shear_n, dtype=float)
    if total_n <= 0.0:
        return normal
    # Shear drags the layer: more load ahead of the footprint (delta · shear > 0), less behind.
    drag = ((centres - moment / total_n) @ shear) / spec.spread_m
    return normal + spec.shear_gain * drag * normal / total_n


class TactileSensor:
    """The simulated pad: sampled at 40 Hz, with offsets, noise, floor and saturation.

    Args:
        spec: sensor constants.
        rng: the world's random generator (runs are deterministic for a seed).
    """

    def __init__(self, spec: TactileSpec, rng: np.random.Generator):
        self.spec = spec
        self.rng = rng
        self.offsets = np.zeros(spec.rows * spec.cols)
        self.tare_values = np.zeros(spec.rows * spec.cols)
        self.latest = TactileFrame(np.zeros(spec.rows * spec.cols), 0.0)
        self.next_sample_s = 0.0

    def new_grasp(self) -> None:
        """A grasp leaves its own offsets in the silicone (a tare removes them)."""
        self.offsets = np.abs(self.rng.normal(0.0, self.spec.offset_n, self.offsets.shape))

    def measure(self, contacts: list[PadContact]) -> np.ndarray:
        """One reading with the sensor's imperfections, before tare."""
        spec = self.spec
        loads = taxel_pattern(spec, contacts) + self.offsets
        loads = loads + self.rng.normal(0.0, spec.noise_n, loads.shape)
        loads[loads < spec.sensitivity_n / 4] = 0.0
        return np.minimum(loads, spec.saturation_n / 4)

    def tare(self, contacts: list[PadContact]) -> None:
        """Zero the sensor on the current load (thesis §4.3: reset per grasp)."""
        self.tare_values = taxel_pattern(self.spec, contacts) + self.offsets

    def sample(self, contacts: list[PadContact], time_s: float) -> TactileFrame:
        """A new frame if a sampling instant has come, else the latest one."""
        if time_s + 1e-9 >= self.next_sample_s:
            values = np.maximum(self.measure(contacts) - self.tare_values, 0.0)
            self.latest = TactileFrame(values, time_s)
            # Keep the 25 ms schedule (not 25 ms after this tick): 40 frames per second.
            while self.next_sample_s <= time_s + 1e-9:
                self.next_sample_s += self.spec.period_s
        return self.latest
