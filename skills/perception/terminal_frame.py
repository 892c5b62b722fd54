"""The 2D reference frame of a wire terminal in an image (thesis Fig. 2.10, eq. 2.4).

Given the square region a detector put around a wire end, find the terminal's end point
y_w and the orientation θ_w of its axis:

1. crop the region and threshold it adaptively into a mask of wire pixels;
2. H⊥: the mid point of the region side the wire crosses;
3. orthogonal regression → the line L; y_w = the wire pixel farthest along L from the
   crossing, projected onto L;
4. once more (Fig. 2.10, row 2) on the mask pixels within a circle around that y_w, so that
   a bent wire's far part does not tilt the terminal's line;
5. y_w slid along L onto the terminal's end edge, where the contrast falls to half
   (sub-pixel; the mask's extent grows with the contrast, the half-level does not).

The hand camera feeds y_w and the box centre y_c of several views to eq. 2.3 (τ) and eq. 2.5
(:mod:`skills.perception.geometry`); the side camera lifts y_w and θ_w onto the grasp plane
with eq. 2.6 (there H⊥ is the side nearest the fingers: pass ``entry_side``).

The threshold departs from the thesis' grey-level ``cv2.adaptiveThreshold`` in two ways,
both for the terminal's end, which is what y_w is:

* It thresholds each pixel's colour distance to its local background colour, not its grey
  level. Wires darker and brighter than the background then both come out bright, so no
  polarity has to be guessed, and a part whose luminance matches the background but whose
  hue does not is still seen: the simulator's tinned ferrule (RGB 0.75, 0.75, 0.72) on its
  table (0.78, 0.72, 0.62) differs from it by 5 grey levels but by 28 in colour distance
  (sim/wire.py, sim/scene.py).
* The local background is the per-channel median of the pixel's block, not the Gaussian
  mean. The mean is pulled by the wire itself: next to red insulation (≈ 200 levels of
  colour distance) the tinned ferrule (≈ 28) sits below its local mean, and a ferrule wider
  than ≈ σ of the window keeps only its outline. The median ignores any structure that
  covers less than half of the block.

Measured on tests/test_perception.py's "red on sim table" scene (96 px region): the largest
component of ``cv2.adaptiveThreshold``'s mask (Gaussian, block 25 or 49, C 5 or 10) ends at
the insulation, 18 px — the whole ferrule — short of the tip, on grey levels and on the
colour distance alike; this module's y_w is 0.15 px off.

Image coordinates are OpenCV's (u right, v down, the centre of ``image[v, u]`` at integer
``(u, v)``), in pixels of the full image, as in :mod:`skills.perception.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, get_args

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["EntrySide", "NoTerminal", "TerminalFrame2D", "WireMask", "estimate_terminal_frame", "wire_mask"]

EntrySide = Literal["left", "right", "top", "bottom"]

# Block of the local background median, fraction of the region side (Fig. 2.10 step 2). The
# median keeps the background while the wire covers under half the block; a long straight
# wire of width w at 45° covers ≈ 1.4 w / block of it, so 0.5 admits w up to ≈ 0.17 side
# (tests/test_perception.py: 16 px insulation with a 22 px ferrule in a 96 px box). The
# detector's box is 2.5 ferrule lengths (sim/training/detector_data.py), so a ferrule is
# 0.06–0.09 side wide, and TinyRenderer draws the sim's fatter, up to ≈ 0.14 side. Smaller
# blocks follow shading and texture more closely; the wire's width bounds them from below.
BLOCK_FRACTION = 0.5

# Threshold on the colour distance, levels of the 0–255 scale: the larger of this floor
# and the background's own spread, median + K_MAD · 1.4826 · MAD of the region's distances
# (noise and texture; the wire is a minority of the pixels, so these robust statistics are
# the background's). The floor keeps a noise-free render's anti-aliasing out of the mask.
MIN_CONTRAST = 8.0
K_MAD = 5.0

# Radius of the second pass's circle around the first y_w (Fig. 2.10 row 2), fraction of the
# region side. The detector centres its box on the terminal, so the straight ferrule and
# end part reaches ≈ 0.3–0.5 side behind y_w: 0.35 keeps the fit on it, with a bend farther
# back, and still leaves several wire widths of pixels for the regression.
CROP_RADIUS_FRACTION = 0.35

# Fewest wire pixels for a fit: absolute, and per pixel of region side (a wire crossing half
# the box with a width of 1/12 of the side has ≈ side²/24 pixels; this allows a thin one).
MIN_PIXELS = 20
MIN_PIXELS_PER_SIDE_PX = 0.5

# Width of the region's border ring searched for the wire's crossing, pixels.
BORDER_RING_PX = 2

# Largest gap bridged between the largest mask component and another piece, pixels (the
# insulation-to-ferrule junction, see wire_mask).
JUNCTION_GAP_PX = 2

# Sub-pixel end edge (step 5): the colour-distance profile along L is sampled every
# PROFILE_STEP_PX, averaged over ±PROFILE_HALF_WIDTH_PX across L (narrower than any wire),
# from PROFILE_INSIDE_PX behind the extreme mask pixel to PROFILE_OUTSIDE_PX beyond it; the
# edge is where it falls to half the plateau inside the terminal (the half-level crossing of
# a symmetric blur is unbiased; the mask's extent is not, it grows with the contrast).
PROFILE_STEP_PX = 0.25
PROFILE_HALF_WIDTH_PX = 1.0
PROFILE_INSIDE_PX = 6.0
PROFILE_OUTSIDE_PX = 3.0
PLATEAU_FROM_PX = 2.5


class NoTerminal(Exception):
    """No wire terminal can be measured in the region; the message says why.

    Raised for a region outside the image, too few wire pixels (an empty box, a blacked-out
    camera, no contrast), or no crossing of the region border when ``entry_side`` is not
    given. A skill should treat it as a failed view (try another viewpoint), not a bug.
    """


@dataclass(frozen=True)
class TerminalFrame2D:
    """H_w = (y_w, θ_w) of thesis eq. 2.4, full-image pixel coordinates.

    Attributes:
        tip_px: (2,) y_w (u, v), the terminal's end on L: where the wire's contrast falls to
            half along L, at the end away from where the wire enters the region.
        angle_rad: θ_w, the direction of L from the wire body towards the tip,
            ``atan2(dv, du)`` in image axes (u right, v down: positive turns clockwise on
            screen), in (-π, π].
        line_point_px: (2,) a point of the fitted line L (the centroid of the fitted pixels).
        line_direction: (2,) unit direction of L, ``(cos θ_w, sin θ_w)``.
        entry_px: (2,) H⊥'s origin: the mid point of the region side the wire crosses.
        entry_side: which side that is.
        inliers: number of mask pixels of the final fit.
        residual_px: contrast-weighted RMS orthogonal distance of those pixels to L — for a
            straight solid wire of width w about w/√12, so it measures bending beyond that.
    """

    tip_px: np.ndarray
    angle_rad: float
    line_point_px: np.ndarray
    line_direction: np.ndarray
    entry_px: np.ndarray
    entry_side: EntrySide
    inliers: int
    residual_px: float

    @property
    def line(self) -> tuple[np.ndarray, np.ndarray]:
        """L as (point (2,), unit direction (2,)), pixels."""
        return self.line_point_px, self.line_direction


@dataclass(frozen=True)
class WireMask:
    """The wire pixels of a region (Fig. 2.10 step 2) and where the region sits in the image.

    Attributes:
        mask: (h, w) bool, True on wire pixels; h × w is the region clipped to the image.
        contrast: (h, w) float32 colour distance of each pixel to its local background,
            levels (0–255 scale per channel, Euclidean over R, G, B).
        origin_px: (2,) int (u, v) of the region's pixel [0, 0] in the image.
        threshold: the colour distance above which a pixel was taken as wire, levels.
    """

    mask: np.ndarray
    contrast: np.ndarray
    origin_px: np.ndarray
    threshold: float


def _odd(value: float, minimum: int = 3) -> int:
    size = max(minimum, round(value))
    return size if size % 2 == 1 else size + 1


def _crop_bounds(shape: tuple[int, ...], centre_px: np.ndarray, side_px: float) -> tuple[int, int, int, int]:
    height, width = shape[:2]
    half = side_px / 2.0
    # The pixels whose centres lie in the square [c - s/2, c + s/2), clipped to the image.
    u0 = max(0, int(np.ceil(centre_px[0] - half)))
    v0 = max(0, int(np.ceil(centre_px[1] - half)))
    u1 = min(width, int(np.ceil(centre_px[0] + half)))
    v1 = min(height, int(np.ceil(centre_px[1] + half)))
    if u1 - u0 < 3 or v1 - v0 < 3:
        raise NoTerminal(
            f"region centre {centre_px.tolist()} side {side_px:g} px lies outside the {width}×{height} image"
        )
    return u0, v0, u1, v1


def wire_mask(
    image_rgb: np.ndarray,
    centre_px: npt.ArrayLike,
    side_px: float,
    *,
    block_size_px: int | None = None,
    threshold: float | None = None,
) -> WireMask:
    """Fig. 2.10 steps 1–2: the wire pixels of a square region.

    Each pixel's colour (after a 3×3 Gaussian blur against per-pixel noise) is compared with
    its local background, the per-channel median of the ``block_size_px`` square around it
    (taken from the image beyond the region where there is one, so the region's border is
    judged like its centre); pixels farther than the threshold are wire (module docstring:
    why colour and median). A 3×3 opening removes isolated noise pixels, the largest
    8-connected component is kept (the thesis assumes one wire per box) and its holes are
    filled.

    Args:
        image_rgb: (H, W, 3) uint8 image.
        centre_px: (2,) region centre (u, v), pixels.
        side_px: region side, pixels.
        block_size_px: background median block (made odd); default ``BLOCK_FRACTION · side``.
            It must exceed twice the wire's width in pixels.
        threshold: colour distance for a wire pixel, levels; default from the region's own
            spread (``max(MIN_CONTRAST, median + K_MAD · 1.4826 · MAD)``).

    Returns:
        The mask, the contrast image, the region's origin and the threshold used.

    Raises:
        ValueError: ``image_rgb`` is not (H, W, 3) or ``side_px`` is not positive.
        NoTerminal: the region lies outside the image.
    """
    image = np.asarray(image_rgb)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image_rgb must have shape (H, W, 3), got {image.shape}")
    if not side_px > 0:
        raise ValueError(f"side_px must be positive, got {side_px}")
    centre = np.asarray(centre_px, dtype=float).reshape(2)
    u0, v0, u1, v1 = _crop_bounds(image.shape, centre, side_px)
    block = _odd(block_size_px if block_size_px is not None else BLOCK_FRACTION * side_px)
    height, width = image.shape[:2]
    margin = block // 2
    pu0, pv0 = max(0, u0 - margin), max(0, v0 - margin)
    pu1, pv1 = min(width, u1 + margin), min(height, v1 + margin)
    padded = np.ascontiguousarray(image[pv0:pv1, pu0:pu1], dtype=np.uint8)
    region = (slice(v0 - pv0, v1 - pv0), slice(u0 - pu0, u1 - pu0))
    background = cv2.medianBlur(padded, block)[region].astype(np.float32)
    smooth = cv2.GaussianBlur(padded.astype(np.float32), (3, 3), 0)[region]
    contrast = np.linalg.norm(smooth - background, axis=2)
    if threshold is None:
        median = float(np.median(contrast))
        spread = 1.4826 * float(np.median(np.abs(contrast - median)))
        threshold = max(MIN_CONTRAST, median + K_MAD * spread)
    binary = (contrast > threshold).astype(np.uint8)
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3)))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    mask = np.zeros(binary.shape, np.uint8)
    if count > 1:
        largest = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
        # Where dark insulation meets a light ferrule the blend can pass through the
        # background's colour: a dip across the wire that the opening may cut. Pieces within
        # JUNCTION_GAP_PX of the largest component belong to it.
        reach = cv2.dilate(largest, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * JUNCTION_GAP_PX + 1,) * 2))
        pieces = np.isin(labels, np.unique(labels[(reach > 0) & (labels > 0)])).astype(np.uint8)
        contours, _ = cv2.findContours(pieces, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(mask, contours, -1, 1, thickness=cv2.FILLED)
    return WireMask(
        mask=mask.astype(bool),
        contrast=contrast.astype(np.float32),
        origin_px=np.array([u0, v0]),
        threshold=float(threshold),
    )


def _side_midpoints(shape: tuple[int, ...]) -> dict[EntrySide, np.ndarray]:
    height, width = shape[:2]
    # Mid points of the region's outer pixel rows and columns, region coordinates (u, v).
    return {
        "left": np.array([0.0, (height - 1) / 2.0]),
        "right": np.array([width - 1.0, (height - 1) / 2.0]),
        "top": np.array([(width - 1) / 2.0, 0.0]),
        "bottom": np.array([(width - 1) / 2.0, height - 1.0]),
    }


def _border_crossings(mask: np.ndarray) -> dict[EntrySide, np.ndarray]:
    # Wire pixels in each side's border ring, (k, 2) region coordinates (u, v).
    v, u = np.nonzero(mask)
    height, width = mask.shape
    ring = BORDER_RING_PX
    near: dict[EntrySide, np.ndarray] = {
        "left": u < ring,
        "right": u >= width - ring,
        "top": v < ring,
        "bottom": v >= height - ring,
    }
    return {side: np.column_stack([u[hit], v[hit]]).astype(float) for side, hit in near.items()}


def _fit_line(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    # Orthogonal regression (total least squares, Fig. 2.10 step 4): the line through the
    # weighted centroid along the principal axis minimises the weighted sum of squared
    # perpendicular distances, and unlike y = m x + q it has no trouble with vertical wires.
    # Contrast weights let anti-aliased edge pixels count for their coverage: on a 4 px wire
    # that takes the worst angle error over the full circle from 2.8° to 0.4° (measured on
    # the tests' half-size sweep, red on grey).
    total = float(weights.sum())
    centroid = (weights[:, None] * points).sum(axis=0) / total
    centred = (points - centroid) * np.sqrt(weights)[:, None]
    _, singular_values, vt = np.linalg.svd(centred, full_matrices=False)
    return centroid, vt[0], float(singular_values[-1] / np.sqrt(total))


def _farthest_along(points: np.ndarray, point: np.ndarray, direction: np.ndarray) -> np.ndarray:
    return point + direction * float(np.max((points - point) @ direction))


def _end_edge(contrast: np.ndarray, threshold: float, tip: np.ndarray, direction: np.ndarray) -> np.ndarray:
    # The half-plateau crossing of the contrast profile along L near the mask's extreme pixel.
    # Keeps the mask's estimate when there is no plateau above the wire threshold (L runs off
    # the wire there) or the profile leaves the region.
    along = np.arange(-PROFILE_INSIDE_PX, PROFILE_OUTSIDE_PX + PROFILE_STEP_PX / 2, PROFILE_STEP_PX)
    across = np.arange(-PROFILE_HALF_WIDTH_PX, PROFILE_HALF_WIDTH_PX + 1e-9, 0.5)
    normal = np.array([-direction[1], direction[0]])
    samples = tip + along[:, None, None] * direction + across[None, :, None] * normal  # (S, A, 2)
    values = cv2.remap(
        contrast,
        samples[..., 0].astype(np.float32),
        samples[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=np.nan,
    )
    profile = values.mean(axis=1)
    if np.isnan(profile).any():
        return tip
    plateau = float(np.median(profile[along <= -PLATEAU_FROM_PX]))
    start = int(np.searchsorted(along, -PLATEAU_FROM_PX))
    drops = np.flatnonzero(profile[start:] < plateau / 2.0)
    if not plateau > threshold or len(drops) == 0 or drops[0] == 0:
        return tip
    last_high = start + int(drops[0]) - 1
    high, low = profile[last_high], profile[last_high + 1]
    return tip + direction * float(along[last_high] + (high - plateau / 2.0) / (high - low) * PROFILE_STEP_PX)


def estimate_terminal_frame(
    image_rgb: np.ndarray,
    centre_px: npt.ArrayLike,
    side_px: float,
    *,
    entry_side: EntrySide | None = None,
    crop_radius_px: float | None = None,
    refine: bool = True,
    block_size_px: int | None = None,
    threshold: float | None = None,
    keep: np.ndarray | None = None,
) -> TerminalFrame2D:
    """H_w = (y_w, θ_w) of the wire end in a detector's square region (Fig. 2.10, eq. 2.4).

    :func:`wire_mask`; H⊥ on the mid point of the side whose border ring holds the most
    wire pixels (the side nearest the wire's crossing), or of ``entry_side``; the orthogonal
    regression line L of all mask pixels, oriented from the crossing towards the mask's far
    end; y_w the farthest mask pixel along it, projected on L. With ``refine`` the fit and
    y_w are redone on the mask pixels within ``crop_radius_px`` of that y_w (Fig. 2.10 row
    2), which follows the terminal rather than the whole bent wire (the first fit stands if
    the circle holds too few pixels). Finally y_w is moved along L onto the end edge, where
    the contrast falls to half (sub-pixel). The regression weights each pixel by its
    contrast, saturating at the mask's median, so anti-aliased edge pixels count for their
    coverage.

    Args:
        image_rgb: (H, W, 3) uint8 image.
        centre_px: (2,) region centre (u, v), pixels (the box centre y_c).
        side_px: region side, pixels. A region reaching past the image is clipped to it.
        entry_side: the side the wire enters through, when known (the side camera's side
            nearest the fingers). Give it when the region may also cut the terminal's end:
            that is a second crossing, and the larger one would be taken as the entry.
        crop_radius_px: second-pass circle radius, pixels; default
            ``CROP_RADIUS_FRACTION · side``.
        refine: do the second pass.
        block_size_px: background block, see :func:`wire_mask`.
        threshold: wire colour distance, see :func:`wire_mask`.
        keep: (H, W) bool, the pixels where the wire may be (others are never wire pixels):
            the side camera leaves out the gripper's own outline.

    Returns:
        The terminal's 2D frame, full-image pixel coordinates.

    Raises:
        ValueError: a malformed image or side, an unknown ``entry_side``.
        NoTerminal: the region is outside the image, holds too few wire pixels (fewer than
            ``max(MIN_PIXELS, MIN_PIXELS_PER_SIDE_PX · side)``), or the wire crosses no
            side and ``entry_side`` was not given.
    """
    if entry_side is not None and entry_side not in get_args(EntrySide):
        raise ValueError(f"entry_side must be one of left, right, top, bottom, got {entry_side!r}")
    wires = wire_mask(image_rgb, centre_px, side_px, block_size_px=block_size_px, threshold=threshold)
    if keep is not None:
        (u0, v0), (h, w) = wires.origin_px, wires.mask.shape
        wires = replace(wires, mask=wires.mask & np.asarray(keep, dtype=bool)[v0 : v0 + h, u0 : u0 + w])
    v, u = np.nonzero(wires.mask)
    points = np.column_stack([u, v]).astype(float)
    min_pixels = max(MIN_PIXELS, round(MIN_PIXELS_PER_SIDE_PX * side_px))
    if len(points) < min_pixels:
        raise NoTerminal(
            f"{len(points)} wire pixels in the region, need {min_pixels} "
            f"(colour-distance threshold {wires.threshold:.1f})"
        )
    contrast = wires.contrast[v, u]
    weights = np.clip(contrast / float(np.median(contrast)), 0.0, 1.0)

    crossings = _border_crossings(wires.mask)
    if entry_side is None:
        entry_side = max(crossings, key=lambda side: len(crossings[side]))
        if len(crossings[entry_side]) == 0:
            raise NoTerminal("the wire crosses no side of the region; pass entry_side")
    entry = _side_midpoints(wires.mask.shape)[entry_side]
    # The crossing itself, not H⊥, orients L: the tip is the mask's end away from it.
    crossing = crossings[entry_side].mean(axis=0) if len(crossings[entry_side]) else entry

    point, direction, residual = _fit_line(points, weights)
    extent = (points - point) @ direction
    near_end, far_end = point + direction * extent.min(), point + direction * extent.max()
    if np.linalg.norm(near_end - crossing) > np.linalg.norm(far_end - crossing):
        direction = -direction
    tip = _farthest_along(points, point, direction)
    inliers = len(points)

    if refine:
        radius = crop_radius_px if crop_radius_px is not None else CROP_RADIUS_FRACTION * side_px
        inside = np.linalg.norm(points - tip, axis=1) <= radius
        carved = points[inside]
        if len(carved) >= min_pixels:
            point, direction, residual = _fit_line(carved, weights[inside])
            # The carved pixels lie behind the circle's centre (the first y_w): tipward is
            # from their centroid towards it.
            if np.dot(direction, tip - point) < 0.0:
                direction = -direction
            tip = _farthest_along(carved, point, direction)
            inliers = len(carved)

    tip = _end_edge(wires.contrast, wires.threshold, tip, direction)
    origin = wires.origin_px.astype(float)
    return TerminalFrame2D(
        tip_px=tip + origin,
        angle_rad=float(np.arctan2(direction[1], direction[0])),
        line_point_px=point + origin,
        line_direction=direction,
        entry_px=entry + origin,
        entry_side=entry_side,
        inliers=inliers,
        residual_px=residual,
    )
