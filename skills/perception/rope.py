"""The rope's shape from its mask (thesis §5.5.2): the ordered key-points path, the spatial
grid M_g, the state s = 2·M_g + M_g* (eq. 5.1-5.2) and the overlap score q(s).

The path follows Ariadne's idea (§5.5.2: a walk over the region adjacency graph of a
superpixel over-segmentation, from one end of the rope to the other) on regular superpixels:
the mask is cut into small square cells, the cells the rope covers are the graph's nodes,
neighbouring covered cells its edges, and the walk is the graph's longest shortest path
(its two ends are the rope's ends: the pair of cells farthest apart along the rope). The
key points are the walk's cell centroids, resampled to equal spacing along it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

GRID_ROWS, GRID_COLS = 10, 16  # thesis §5.6: a 16 × 10 spatial grid
# g_Th: the share of a cell's pixels on the rope that makes it a rope cell. The thesis gives
# no value; 0.04 is the rope (3 px wide here) across a third of a 30 × 36 px cell, so a
# rope that only clips a cell's corner does not count, in the target as in the scene.
GRID_THRESHOLD = 0.04


class NoRope(ValueError):
    """The mask holds no rope (or too little of it to walk)."""


def cell_edges(shape: tuple[int, int], rows: int = GRID_ROWS, cols: int = GRID_COLS) -> tuple[np.ndarray, np.ndarray]:
    """The grid's window edges in pixels, rows then columns: equal windows, edges rounded
    (the image's size need not divide evenly)."""
    h, w = shape
    return np.linspace(0, h, rows + 1).round().astype(int), np.linspace(0, w, cols + 1).round().astype(int)


def spatial_grid(
    mask: np.ndarray, rows: int = GRID_ROWS, cols: int = GRID_COLS, threshold: float = GRID_THRESHOLD
) -> np.ndarray:
    """M_g: (rows, cols) of 0/1, a cell 1 where the mean of the mask over its window is at
    least ``threshold`` (thesis §5.5.2, Ω with g_Th). The image is cut into equal windows
    (its size need not divide evenly: the windows' edges are rounded)."""
    mask = np.asarray(mask, dtype=float)
    r_edges, c_edges = cell_edges(mask.shape, rows, cols)
    grid = np.zeros((rows, cols), dtype=np.uint8)
    for i in range(rows):
        for j in range(cols):
            window = mask[r_edges[i] : r_edges[i + 1], c_edges[j] : c_edges[j + 1]]
            grid[i, j] = window.mean() >= threshold
    return grid


def rope_only(mask: np.ndarray, gap_px: int = 6, large_share: float = 0.5) -> np.ndarray:
    """The mask without the segmenter's stray detections: the rope is one body, so its
    mask is the largest connected piece, the pieces of it that a missed stretch split off
    (within ``gap_px`` of what is kept, taken in turn), and any piece at least
    ``large_share`` of the largest. Blobs of a textured table elsewhere are dropped: each
    of them, as small as 4 % of a grid cell, would mark the cell as rope (g_Th) and count
    against q where there is no rope to move."""
    mask = np.asarray(mask).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count <= 2:
        return mask.astype(bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(count, dtype=bool)
    keep[1:] = areas >= large_share * areas.max()
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap_px + 1, 2 * gap_px + 1))
    while True:
        near = cv2.dilate(keep[labels].astype(np.uint8), kernel).astype(bool)
        grown = keep.copy()
        grown[np.unique(labels[near])] = True
        grown[0] = False
        if (grown == keep).all():
            return keep[labels]
        keep = grown


def state(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """s = 2·M_g + M_g* (eq. 5.1): 0 background, 1 target only, 2 rope only, 3 both."""
    return 2 * np.asarray(current, dtype=np.uint8) + np.asarray(target, dtype=np.uint8)


def overlap(s: np.ndarray) -> float:
    """q(s) = n(s = 3) / n(s ≠ 0): the share of the cells either shape covers that both do."""
    covered = int(np.count_nonzero(s))
    return float(np.count_nonzero(s == 3)) / covered if covered else 0.0


@dataclass(frozen=True)
class RopePath:
    """The rope's key points in image pixels (u, v), ordered from one end to the other."""

    points_px: np.ndarray  # (n, 2)

    @property
    def length_px(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.points_px, axis=0), axis=1)))

    def reversed(self) -> RopePath:
        return RopePath(self.points_px[::-1].copy())

    def matched_to(self, other: RopePath) -> RopePath:
        """This path, turned so that its first point is the end nearer ``other``'s first
        (thesis §5.5.3: A* is the target's end nearest A)."""
        a = other.points_px[0]
        if np.linalg.norm(self.points_px[-1] - a) < np.linalg.norm(self.points_px[0] - a):
            return self.reversed()
        return self

    def tangent(self, k: int) -> np.ndarray:
        """The unit direction of the path at point ``k`` (from its neighbours)."""
        n = len(self.points_px)
        before, after = self.points_px[max(k - 1, 0)], self.points_px[min(k + 1, n - 1)]
        d = after - before
        return d / max(float(np.linalg.norm(d)), 1e-9)


def _walk(
    cells: np.ndarray, start: tuple[int, int]
) -> tuple[dict[tuple[int, int], tuple[int, int] | None], tuple[int, int]]:
    """Breadth-first search over the 8-connected covered cells: parents and the farthest cell."""
    parents: dict[tuple[int, int], tuple[int, int] | None] = {start: None}
    queue = deque([start])
    last = start
    rows, cols = cells.shape
    while queue:
        last = queue.popleft()
        r, c = last
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nxt = (r + dr, c + dc)
                if (dr or dc) and 0 <= nxt[0] < rows and 0 <= nxt[1] < cols and cells[nxt] and nxt not in parents:
                    parents[nxt] = last
                    queue.append(nxt)
    return parents, last


def key_points(mask: np.ndarray, count: int = 32, cell_px: int = 6) -> RopePath:
    """The ordered key points of the rope in ``mask`` (see the module's doc).

    Args:
        mask: (H, W) rope mask (bool or 0/1).
        count: how many key points, equally spaced along the walk.
        cell_px: the superpixels' side (a few rope widths: a rope ~3 px wide at 1.6 mm/px).

    Raises:
        NoRope: fewer than three cells on the rope.
    """
    mask = np.asarray(mask).astype(bool)
    h, w = mask.shape
    rows, cols = -(-h // cell_px), -(-w // cell_px)
    padded = np.zeros((rows * cell_px, cols * cell_px), dtype=bool)
    padded[:h, :w] = mask
    blocks = padded.reshape(rows, cell_px, cols, cell_px)
    counts = blocks.sum(axis=(1, 3))
    cells = counts >= max(2, cell_px // 2)  # a cell the rope really crosses, not a stray pixel
    if cells.sum() < 3:
        raise NoRope(f"no rope in the mask ({int(mask.sum())} pixels)")
    # The largest connected group of cells is the rope (stray detections elsewhere are not).
    remaining = {tuple(c) for c in np.argwhere(cells)}
    best: set[tuple[int, int]] = set()
    while remaining:
        seed = next(iter(remaining))
        parents, _ = _walk(cells, seed)
        group = set(parents)
        remaining -= group
        if len(group) > len(best):
            best = group
    rope_cells = np.zeros_like(cells)
    for cell in best:
        rope_cells[cell] = True
    # The graph's diameter (two sweeps of breadth-first search): from any cell to the
    # farthest, A; from A to the farthest, B; the walk is the path A -> B.
    _, a = _walk(rope_cells, next(iter(best)))
    parents, b = _walk(rope_cells, a)
    walk = [b]
    while parents[walk[-1]] is not None:
        walk.append(parents[walk[-1]])  # type: ignore[arg-type]
    walk.reverse()
    # Each cell's centroid of rope pixels (u = column, v = row).
    centroids = []
    for r, c in walk:
        ys, xs = np.nonzero(blocks[r, :, c, :])
        centroids.append([c * cell_px + xs.mean() + 0.5, r * cell_px + ys.mean() + 0.5])
    return RopePath(resample(np.array(centroids), count))


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """(n,) the distance along the polyline ``points`` from its first point to each."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def resample(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` points equally spaced along the polyline ``points``."""
    points = np.asarray(points, dtype=float)
    if len(points) == 1:
        return np.repeat(points, count, axis=0)
    s = arc_lengths(points)
    wanted = np.linspace(0.0, s[-1], count)
    return np.stack([np.interp(wanted, s, points[:, 0]), np.interp(wanted, s, points[:, 1])], axis=1)


def release_index(k: int, n: int, m: int) -> int:
    """The target key point a grasp at current key point ``k`` (of ``n``) is dropped on,
    of ``m``: s = ⌊k·m/n + ½⌋ (thesis §5.5.3), kept on the path."""
    return min(int(np.floor(k * m / n + 0.5)), m - 1)


def cell_of(
    point_px: np.ndarray, shape: tuple[int, int], rows: int = GRID_ROWS, cols: int = GRID_COLS
) -> tuple[int, int]:
    """The grid cell (i, j) a pixel (u, v) lies in."""
    h, w = shape
    return min(int(point_px[1] * rows / h), rows - 1), min(int(point_px[0] * cols / w), cols - 1)


def cell_centre(
    cell: tuple[int, int], shape: tuple[int, int], rows: int = GRID_ROWS, cols: int = GRID_COLS
) -> np.ndarray:
    """The pixel (u, v) at the centre of grid cell (i, j)."""
    h, w = shape
    return np.array([(cell[1] + 0.5) * w / cols, (cell[0] + 0.5) * h / rows])
