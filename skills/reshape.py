"""``reshape_rope`` and ``pick_and_drop``: rope reshaping by pick-and-drop (thesis ch. 5).

Each step (§5.5.1, Fig. 5.5): the arm parks out of the top camera's view; the camera's RGB
goes through the rope segmenter (never the simulator's state) to a mask; the mask gives the
key-points path P^t and the 16 × 10 grid M_g (§5.5.2); the state s = 2·M_g + M_g* and the
overlap q(s) follow (eq. 5.1-5.2). Until q reaches the goal, a policy picks the grasp cell
(the DQN's argmax over valid cells, §5.5.5; or the scripted expert, or random valid cells,
the benchmark's baselines); the grasp point is the path's key point in that cell, the
release point its projection s = ⌊k·m/n + ½⌋ on the target's path with the ends matched
(§5.5.3), and the gripper's yaw follows a line fitted to the rope in the cell, turned with
the path so that the rope is not twisted on the way. Pick-and-drop as §5.3: 5 cm above,
down, close, up, over, down, open, up — each motion planned and checked by the motion layer
(the fingers may come within 0.5 mm of the table, never touch it) — and the next frame's
mask judges the drop (:func:`drop_failure`: nothing grasped, or the rope slipped on the way).

The pixel-to-table map is the top camera's ray through the pixel met with the table's
plane (z = 0, known as the thesis' z_*).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from wiring_bt.errors import UserError
from wiring_bt.registry import Param

from .base import SkillFailure
from .motion import CLOSED_ON_NOTHING_M, MotionSkill, fingers_stopped, follow_handle
from .perception.geometry import pixel_ray, project
from .perception.rope import (
    GRID_COLS,
    GRID_ROWS,
    NoRope,
    RopePath,
    cell_centre,
    cell_edges,
    cell_of,
    key_points,
    overlap,
    release_index,
    resample,
    rope_only,
    spatial_grid,
    state,
)
from .reshape_shapes import DEFAULT_TARGET, load_key_points, shape_points

PARK_RAD = (0.0, -1.2, 0.0, -2.9, 0.0, 1.9, 0.785)  # the arm out of the top camera's view
GRASP_Z_M = 0.010  # TCP over the table when grasping: the pads' lower edge 2 mm above it
DROP_Z_M = 0.012
LIFT_M = 0.05  # z' of §5.3, for a carry at least this long
# The least lift: a shorter carry lifts as high as it is long. 1 cm, was 2: on short carries
# the rope more than 15 cm from the grasp moved 0.63 and 0.73 times as far with 1 cm (median
# of 24 paired trials each, carries 0 and 9.5 mm: benchmarks/pick_and_drop.py --least-lift
# 0.02,0.01), and the last steps of a reshaping are such carries.
LOW_LIFT_M = 0.01
# The descent to drop. A simulator corner: a stretch of rope hanging straight below the
# fingers, pushed end-on into the table, does not buckle in Bullet as a real rope does at
# any speed: too fast, it goes through the table and the rope flies off. At 5 cm/s world
# 7000022 (hook@60, cell (3, 11)) sank a link 4 mm under the table, then 15 m/s; with the
# targets placed on the grid (ff2da7e) the same grasp drops elsewhere and at 2 cm/s a link
# sank 2 mm with the TCP 29 mm over the table (the DQN's lost rope in benchmark world
# 7000022); at 1 and 1.5 cm/s it stayed. 1 cm/s: tests/test_rope.py holds that world to it.
# It costs robot time: the expert's median episode took 92.7 s against 63.3 s at 2 cm/s, 0.800
# < 12 steps both (benchmarks/reshape.py at 7321677, targets centred); with the targets on
# the grid, 84.0 s and 0.900 at 1 cm/s (c0c6725) against 0.800 at 2 cm/s (ff2da7e, where 7
# of the 30 targets were also placed otherwise).
DROP_SPEED_M_S = 0.01
TABLE_MARGIN_M = 0.0005  # how near the table the fingers' planned paths may come
ROPE_WIDTH_M = 0.005
KEY_POINTS = 32
VOID_LIMIT = 3  # void grasps in a row: the step fails


# -- what the top camera sees --------------------------------------------------------------
@dataclass
class TableCamera:
    """The top camera's geometry: pixels to the table's plane and back."""

    K: np.ndarray
    T_world_cam: np.ndarray
    shape: tuple[int, int]  # (H, W)
    table_z_m: float = 0.0

    def to_table(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 2) table points (x, y), m."""
        origins, directions = pixel_ray(self.K, self.T_world_cam, np.atleast_2d(uv))
        s = (self.table_z_m - origins[:, 2]) / directions[:, 2]
        return (origins + s[:, None] * directions)[:, :2]

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) table points -> (N, 2) pixels."""
        xy = np.atleast_2d(xy)
        points = np.column_stack([xy, np.full(len(xy), self.table_z_m)])
        return project(self.K, self.T_world_cam, points)[0]

    def width_px(self, metres: float) -> float:
        centre = np.array([[self.shape[1] / 2, self.shape[0] / 2]])
        a = self.to_table(centre)[0]
        b = self.to_pixels((a + np.array([metres, 0.0]))[None])[0]
        return float(np.linalg.norm(b - centre[0]))


@dataclass
class RopeView:
    """The rope as one frame shows it."""

    mask: np.ndarray
    path: RopePath
    grid: np.ndarray
    holes: list[np.ndarray]  # centroids (u, v) of the table the rope closes around

    @property
    def loops(self) -> int:
        """How many loops the rope makes: where it crosses itself, it closes one."""
        return len(self.holes)


def holes_in(mask: np.ndarray, min_area_px: float = 30.0) -> list[np.ndarray]:
    """The centroids of the mask's holes (a rope crossing itself closes a loop around the table)."""
    contours, hierarchy = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    holes = []
    for contour, links in zip(contours, hierarchy[0], strict=True):
        if links[3] >= 0 and cv2.contourArea(contour) >= min_area_px:
            holes.append(contour[:, 0, :].astype(float).mean(axis=0))
    return holes


def observe(mask: np.ndarray) -> RopeView:
    """The path, the grid and the loops of a rope mask, stray detections away from the
    rope dropped (raises NoRope)."""
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
    closed = rope_only(closed)
    return RopeView(closed, key_points(closed, KEY_POINTS), spatial_grid(closed), holes_in(closed))


@dataclass
class Target:
    """A target shape as the grid and the path on the top camera's image."""

    name: str
    grid: np.ndarray
    path: RopePath
    points_m: np.ndarray | None = None


def drawn_mask(pixels: np.ndarray, camera: TableCamera) -> np.ndarray:
    """The mask of a rope lying along the polyline ``pixels`` (u, v), drawn as the top
    camera sees the rope (ROPE_WIDTH_M wide)."""
    mask = np.zeros(camera.shape, np.uint8)
    width = max(1, round(camera.width_px(ROPE_WIDTH_M)))
    cv2.polylines(mask, [pixels.round().astype(np.int32)], False, 1, width)
    return mask.astype(bool)


def drawn_grid(pixels: np.ndarray, camera: TableCamera) -> np.ndarray:
    """M_g of a rope lying along the polyline ``pixels``, drawn as :func:`drawn_mask`."""
    return spatial_grid(drawn_mask(pixels, camera))


def _rope_pixels(xy_m: np.ndarray, camera: TableCamera) -> np.ndarray:
    """(200, 2) pixels along the rope through table points ``xy_m``: the polyline drawn."""
    return camera.to_pixels(resample(np.asarray(xy_m, dtype=float), 200))


def target_from_points(name: str, xy_m: np.ndarray, camera: TableCamera) -> Target:
    """A target from table points along the rope: drawn as the rope would lie there."""
    pixels = _rope_pixels(xy_m, camera)
    return Target(name, drawn_grid(pixels, camera), RopePath(resample(pixels, KEY_POINTS)), np.asarray(xy_m))


def check_target(target: str) -> None:
    """Refuse a target that cannot be resolved, before anything moves (UserError)."""
    suffix = Path(target).suffix.lower()
    if suffix in (".yaml", ".yml", ".json"):
        load_key_points(Path(target))
    elif suffix in (".png", ".jpg", ".jpeg"):
        if cv2.imread(target, cv2.IMREAD_COLOR) is None:
            raise UserError(f"target image {target}: cannot be read")
    else:
        name, _, heading = target.partition("@")
        shape_points(name)
        try:
            float(heading or 0.0)
        except ValueError:
            raise UserError(f"target '{target}': expected NAME or NAME@HEADING_DEG") from None


def resolve_target(target: str, camera: TableCamera, segment: Any) -> Target:
    """A named shape (``arc120``, ``u``, ... ``name@heading_deg``), a key-points file
    (``.yaml``/``.json``, metres on the table) or an image of the rope in the target shape
    (``.png``/``.jpg`` from the top camera, segmented as every frame is)."""
    suffix = Path(target).suffix.lower()
    if suffix in (".yaml", ".yml", ".json"):
        return target_from_points(target, load_key_points(Path(target)), camera)
    if suffix in (".png", ".jpg", ".jpeg"):
        image = cv2.imread(target, cv2.IMREAD_COLOR)
        if image is None:
            raise UserError(f"target image {target}: cannot be read")
        if image.shape[:2] != camera.shape:
            raise UserError(f"target image {target}: {image.shape[1]}x{image.shape[0]}, the top camera's frames are "
                            f"{camera.shape[1]}x{camera.shape[0]}")  # fmt: skip
        try:
            view = observe(segment(image[:, :, ::-1].copy()))
        except NoRope as exc:
            raise UserError(f"target image {target}: no rope in it ({exc})") from None
        return Target(target, view.grid, view.path)
    name, _, heading = target.partition("@")
    try:
        heading_deg = float(heading) if heading else 90.0
    except ValueError:
        raise UserError(f"target '{target}': expected NAME or NAME@HEADING_DEG") from None
    return named_target(name, heading_deg, camera, label=target)


# Where a named shape lies: near the view's centre, on the grid where it runs through the
# cells rather than along their edges. q counts cells (g_Th: 4 % of a cell's pixels), so a
# target drawn along a cell edge marks the cells on both sides, and a rope lying 2 px to
# one side of it misses half of them: centred on the view's centre (a corner of four cells),
# straight@90 ran exactly along a row edge, and a rope 4 px off any of the 30 shapes scored
# q 0.817 on the mean of the nine shifts (0, ±4 px) against 0.938 placed so. Searched over
# offsets that span one cell (a step of a sixth), the first best kept: deterministic.
PLACEMENT_SHIFT_PX = 4.0
PLACEMENT_STEPS = 6


def placement_tolerance(target: Target, camera: TableCamera, shift_px: float = PLACEMENT_SHIFT_PX) -> float:
    """The mean q of the target's own path, drawn as the rope is seen (:func:`drawn_grid`),
    moved by 0 and ±``shift_px`` in u and v: how much a rope lying a few pixels off the
    target keeps."""
    if target.points_m is not None:  # the rope as target_from_points drew its grid
        dense = _rope_pixels(target.points_m, camera)
    else:
        dense = resample(target.path.points_px, 200)
    shifts = [np.array([du, dv]) for du in (-shift_px, 0.0, shift_px) for dv in (-shift_px, 0.0, shift_px)]
    return float(np.mean([overlap(state(drawn_grid(dense + shift, camera), target.grid)) for shift in shifts]))


def named_target(name: str, heading_deg: float, camera: TableCamera, label: str | None = None) -> Target:
    """Shape ``name`` turned to ``heading_deg``, placed near the view's centre where a rope
    lying a few pixels off it keeps the most of q (PLACEMENT_*: within half a cell of the
    centre either way)."""
    h, w = camera.shape
    steps = (np.arange(PLACEMENT_STEPS) / PLACEMENT_STEPS - 0.5).tolist()
    centres_px = [(w / 2 + w / GRID_COLS * i, h / 2 + h / GRID_ROWS * j) for i in steps for j in steps]
    candidates = (
        target_from_points(
            label or name, shape_points(name, tuple(camera.to_table(np.array([c]))[0]), heading_deg), camera
        )
        for c in centres_px
    )
    return max(candidates, key=lambda target: placement_tolerance(target, camera))  # the first best


# -- deciding ------------------------------------------------------------------------------
END_FIRST_PX = 40.0  # the expert puts the ends in place first while either is this far off
END_POINTS = 3  # key points at each end that the expert counts as the end, not the body
END_OVER_BODY = 2.0  # an astray end this many times farther off than the body's worst goes first


def expert_cell(s: np.ndarray, view: RopeView, target: Target, shape: tuple[int, int]) -> tuple[int, int]:
    """The scripted expert (the demonstrator of §5.5.6). It chooses among the cells a policy
    can pick (the rope's, s ≥ 2), each judged by what its grasp would do: the key point the
    grasp takes (:func:`grasp_key_point`) and how far the drop would carry it (its place on
    the matched target path). While a cell whose grasp takes an end of the rope (one of the
    END_POINTS key points at either end) would carry it more than END_FIRST_PX, the farthest
    such (§5.6: the agent "learns to stretch the DLO in only 2 steps by simply adjusting the
    two extremities"). Then the grid's mismatches: of the cells of the rope only (s = 2) or
    whose drop lands in a cell of the target only (s = 1), the one carried farthest — each
    such move fills or clears a cell that costs q — in the rope's body first, at its ends
    when the body has none or when an end would be carried more than END_OVER_BODY times as
    far as the body's farthest. A cell already in the right cells is picked only when no
    mismatch is left to chase.

    Judged by cells, not key points: an expert that chose a key point and then grasped the
    one its cell's grasp takes (another cell than this rule's in 24 % of 300 synthetic
    states) chose by one point and moved another, and its choice was no function of what a
    grasp in each cell would do, which is what the DQN reads (:func:`action_features`)."""
    current = view.path.points_px
    goal = target.path.matched_to(view.path).points_px
    n, m = len(current), len(goal)
    cells = [(int(i), int(j)) for i, j in np.argwhere(np.asarray(s) >= 2)]
    if not cells:
        raise ValueError("no cell of the rope to pick")
    filling = filling_key_points(view, target)
    keys = [grasp_key_point(cell, current, shape, filling) for cell in cells]
    places = [goal[release_index(k, n, m)] for k in keys]
    distances = np.array([np.linalg.norm(current[k] - place) for k, place in zip(keys, places, strict=True)])
    end = np.array([k < END_POINTS or k >= n - END_POINTS for k in keys])
    if (end & (distances > END_FIRST_PX)).any():
        return cells[int(np.argmax(np.where(end, distances, -1.0)))]
    astray = np.array([s[cell] == 2 or k in filling for cell, k in zip(cells, keys, strict=True)])
    # The body before the ends: a rope lying straighter than the target reaches past its
    # end, and pulling the end back only slides the rope along itself.
    pool = next(p for p in (astray & ~end, astray, np.ones(len(cells), dtype=bool)) if p.any())
    i = int(np.argmax(np.where(pool, distances, -1.0)))
    # ... unless an end lies much farther off than anything in the body: then the body is
    # near enough, and the end is what keeps q down.
    e = int(np.argmax(np.where(astray & end, distances, -1.0)))
    if astray[e] and end[e] and distances[e] > END_OVER_BODY * distances[i]:
        i = e
    return cells[i]


def refused_after(
    refused: set[tuple[int, int]], cell: tuple[int, int], before: np.ndarray, after: np.ndarray, void: bool = False
) -> set[tuple[int, int]]:
    """The cells a policy must not pick now: a cell whose pick-and-drop left the state as
    it was (nothing grasped, a path refused, or a drop that changed no cell) is not picked
    again until the state changes — a greedy policy facing the same state would pick it
    again and again. A changed state frees every cell, unless the step was void (``void``:
    it failed, and let go of the rope where the arm stopped): a let-go changes the state
    without the grasp having done anything, and the same failing grasp would be tried again
    (the scripted expert's three contacts in a row at world 7000014's table edge,
    benchmarks/reshape.py at 5b3c6c7). Then the cell joins the refused ones, which stay.
    Measured over the benchmark's 30 scenarios, within the rope's chaos: the expert 0.700 ->
    0.733 in < 12 steps, random 0.600 -> 0.633, the DQN 0.867 -> 0.833 (world 7000029, where
    a retry of the cell after a contact on the way down had taken, and 7000019, where the
    refused cell, marked empty in the DQN's input, turned its next choice: the DQN now
    leaves refused cells out of its argmax instead, ``reshape_dqn.best_cell``); void steps 25 -> 21
    over the three (at 7e4856b)."""
    if void or np.array_equal(before, after):
        return refused | {cell}
    return set()


def choosable(s: np.ndarray, refused: set[tuple[int, int]]) -> np.ndarray:
    """The state as the scripted expert and random grasps choose from it: the refused cells
    marked as holding no rope (at most 1, the target's), so that neither picks them. The DQN
    reads the state itself and leaves the refused cells out of its argmax
    (:func:`skills.learning.reshape_dqn.best_cell`)."""
    s = s.copy()
    for cell in refused:
        s[cell] = min(int(s[cell]), 1)
    return s


def random_cell(s: np.ndarray, rng: np.random.Generator) -> tuple[int, int]:
    cells = np.argwhere(s >= 2)
    i, j = cells[int(rng.integers(len(cells)))]
    return int(i), int(j)


@dataclass
class Action:
    """One pick-and-drop in pixels: where to grasp and release, and the rope's direction there."""

    cell: tuple[int, int]
    k: int
    release: int
    grasp_px: np.ndarray
    grasp_dir_px: np.ndarray
    release_px: np.ndarray
    release_dir_px: np.ndarray


UNTANGLE_PULL_M = 0.15  # an end is pulled this far out of its loop: past where it crosses


WORKSPACE_M = (0.30, 0.62, -0.30, 0.30)  # x0, x1, y0, y1: the table the arm reaches straight down


def untangle_action(
    view: RopeView, camera: TableCamera, end: int = 0, workspace: tuple[float, ...] = WORKSPACE_M
) -> Action:
    """Undo a crossing: grasp an end of the rope and pull it straight out, away from the
    loop it closes, by more than the length between the end and the crossing (a flat loop
    is no knot: the pulled strand slides off the other, over it or from under it)."""
    points = view.path.points_px
    k = 0 if end == 0 else len(points) - 1
    tip = points[k]
    centre = min(view.holes, key=lambda c: float(np.linalg.norm(c - tip)))
    out = tip - centre
    out /= max(float(np.linalg.norm(out)), 1e-9)
    reach_px = camera.width_px(UNTANGLE_PULL_M)
    x0, x1, y0, y1 = workspace
    release_xy = np.clip(camera.to_table((tip + out * reach_px)[None])[0], [x0, y0], [x1, y1])
    release = camera.to_pixels(release_xy[None])[0]
    along = view.path.tangent(k)
    return Action(cell_of(tip, view.mask.shape), k, k, tip, along, release, out)


def grasp_key_point(
    cell: tuple[int, int], points: np.ndarray, shape: tuple[int, int], filling: Collection[int] = ()
) -> int:
    """The key point a grasp in ``cell`` takes: of those inside the cell, the nearest its
    centre (of all, if none lies inside) — of those whose drop fills a missing cell of the
    target (``filling``: :func:`filling_key_points`) where the cell holds any; never the
    rope's last key point at either end, its neighbour instead (one key-point spacing in,
    ~1.6 cm on the reshape rope).

    The last key point is the centroid of the walk's end superpixel, ~3 px (5 mm) from the
    tip: the fingers closed there can push the free tip aside and shut on nothing (world
    7000007's rope end, grasped so twice by the DQN at 3fce374, stayed out of the target's
    end cell for ten steps; 6 of its 9 void steps over benchmarks/reshape.py's 30 scenarios
    closed on nothing). Grasped one key point in and dropped on its own place, the tip
    trails along the target's direction there. A cell holds 2-4 of the 32 key points, and
    the one nearest its centre need not be the one whose drop fills the cell the target
    still misses (world 7000014 stayed at q 0.9 for four steps, its one missing cell the
    drop place of a key point that no cell's grasp took)."""
    inside = [k for k, pt in enumerate(points) if cell_of(pt, shape) == cell]
    centre = cell_centre(cell, shape)
    pool = [k for k in inside if k in filling] or inside or range(len(points))
    k = min(pool, key=lambda i: float(np.linalg.norm(points[i] - centre)))
    return int(np.clip(k, 1, len(points) - 2))


def release_points(view: RopeView, target: Target) -> np.ndarray:
    """(n, 2) where a grasp of each key point k is dropped: its place on the matched target
    path, s = ⌊k·m/n + ½⌋, moved across the path into the target's cells
    (:func:`into_target_cells`, into a cell the rope misses first)."""
    goal = target.path.matched_to(view.path)
    n, m = len(view.path.points_px), len(goal.points_px)
    missing = state(view.grid, target.grid) == 1
    drops = []
    for k in range(n):
        s = release_index(k, n, m)
        drops.append(
            into_target_cells(goal.points_px[s], goal.tangent(s), target.grid, view.mask.shape, missing=missing)
        )
    return np.array(drops)


def filling_key_points(view: RopeView, target: Target, drops: np.ndarray | None = None) -> frozenset[int]:
    """The key points (never the last at either end) whose drop (``drops``: of
    :func:`release_points`, computed if not given) lands in a cell of the target that the
    rope misses (s = 1)."""
    s = state(view.grid, target.grid)
    if not (s == 1).any():
        return frozenset()
    drops = release_points(view, target) if drops is None else drops
    n = len(view.path.points_px)
    return frozenset(k for k in range(1, n - 1) if s[cell_of(drops[k], view.mask.shape)] == 1)


CARRY_CLIP_CELLS = 20.0  # farther reads as this far: past the view's diagonal (18.9 cells), for a target off it


def carry_grid(view: RopeView, target: Target, filling: frozenset[int] | None = None) -> np.ndarray:
    """(10, 16) per cell of the rope (M_g's), how far the path projection would carry the key point
    a grasp there takes (its place on the matched target path, s = ⌊k·m/n + ½⌋), in cell
    widths, clipped at CARRY_CLIP_CELLS; 0 elsewhere. The DQN's second input channel (a
    departure from §5.5.5, whose input is s alone: s does not say which end is which, and
    which key point goes where follows from the order along the path, beyond what five
    3 × 3 convolutions see; benchmarks/reshape_inputs.py and the README have the figures).
    ``filling``: the state's :func:`filling_key_points`, computed if not given."""
    shape = view.mask.shape
    points = view.path.points_px
    goal = target.path.matched_to(view.path).points_px
    n, m = len(points), len(goal)
    width_px = shape[1] / GRID_COLS
    filling = filling_key_points(view, target) if filling is None else filling
    carry = np.zeros(view.grid.shape, np.float32)
    for i, j in np.argwhere(view.grid > 0):
        cell = (int(i), int(j))
        k = grasp_key_point(cell, points, shape, filling)
        distance = float(np.linalg.norm(points[k] - goal[release_index(k, n, m)])) / width_px
        carry[cell] = min(distance, CARRY_CLIP_CELLS)
    return carry


FEATURES = ("carry", "ends", "fills")  # action_features' channels, in order


def action_features(view: RopeView, target: Target, s: np.ndarray) -> np.ndarray:
    """(3, 10, 16) float32, what the DQN reads beside s of a grasp in each cell (a departure
    from §5.5.5, whose input is s alone; benchmarks/reshape_inputs.py measures each):
    - carry: :func:`carry_grid`, how far the grasp's key point would be carried, in cell widths;
    - ends: 1 in the cells whose grasp takes an end of the rope, one of the END_POINTS key
      points at either end of the path (s does not say where the rope ends, and an end moves
      differently from the body: it slides along the rope where a body point drags it);
    - fills: 1 in the rope's cells whose grasp would be dropped in a cell of the target only
      (s = 1), a drop that fills a missing cell (:func:`filling_key_points`)."""
    shape = view.mask.shape
    points = view.path.points_px
    n = len(points)
    filling = filling_key_points(view, target)
    ends = np.zeros(view.grid.shape, np.float32)
    fills = np.zeros(view.grid.shape, np.float32)
    for i, j in np.argwhere(view.grid > 0):
        k = grasp_key_point((int(i), int(j)), points, shape, filling)
        ends[i, j] = float(k < END_POINTS or k >= n - END_POINTS)
        fills[i, j] = float(k in filling)
    return np.stack([carry_grid(view, target, filling), ends, fills])


def plan_action(cell: tuple[int, int], view: RopeView, target: Target) -> Action:
    """The grasp key point in ``cell``, the gripper's direction there (a line fitted to the
    rope's pixels in the cell, pointing along the path), its release point and direction."""
    shape = view.mask.shape
    points = view.path.points_px
    drops = release_points(view, target)
    k = grasp_key_point(cell, points, shape, filling_key_points(view, target, drops))
    r_edges, c_edges = cell_edges(shape, *view.grid.shape)  # the cell's window, as M_g cuts it
    r0, r1 = r_edges[cell[0]], r_edges[cell[0] + 1]
    c0, c1 = c_edges[cell[1]], c_edges[cell[1] + 1]
    ys, xs = np.nonzero(view.mask[r0:r1, c0:c1])
    along = view.path.tangent(k)
    direction = along
    if len(xs) >= 5:
        vx, vy, _, _ = cv2.fitLine(np.column_stack([xs + c0, ys + r0]).astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01)
        fitted = np.array([float(vx[0]), float(vy[0])])
        direction = fitted if fitted @ along >= 0 else -fitted
    goal = target.path.matched_to(view.path)
    s = release_index(k, len(points), len(goal.points_px))
    return Action(cell, k, s, points[k], direction, drops[k], goal.tangent(s))


NUDGE_PX = 4.0  # the release point moves at most this far across the target's path (~6 mm)
FILL_DEPTH_PX = 2.0  # a drop this deep inside a missing cell fills it: the rope (3 px wide) lies mostly in it


def _depth_inside(cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Per pixel, how deep (px) it lies inside the union of ``cells``' windows (0 outside)."""
    cells = np.asarray(cells > 0)
    return _depth_of(cells.tobytes(), cells.shape, tuple(shape))


@lru_cache(maxsize=16)
def _depth_of(cells: bytes, grid: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    r_edges, c_edges = cell_edges(shape, *grid)
    inside = np.zeros(shape, np.uint8)
    for i, j in np.argwhere(np.frombuffer(cells, dtype=bool).reshape(grid)):
        inside[r_edges[i] : r_edges[i + 1], c_edges[j] : c_edges[j + 1]] = 1
    depth = cv2.distanceTransform(inside, cv2.DIST_L2, 3)
    depth.flags.writeable = False  # shared by every caller with the same cells
    return depth


def into_target_cells(
    point: np.ndarray,
    tangent: np.ndarray,
    grid: np.ndarray,
    shape: tuple[int, int],
    reach_px: float = NUDGE_PX,
    missing: np.ndarray | None = None,
) -> np.ndarray:
    """The release point moved across the target's path, by at most ``reach_px``, to where
    it lies deepest inside the target's grid cells. q counts cells: a target running along a
    cell's edge is met or missed by a rope lying a few pixels to one side or the other (a
    drop lands within ~5 px of where it aims), so the drop aims at the side that keeps the
    rope in the target's cells. Where the point already lies ``reach_px`` deep, it stays.

    First, though, into a cell of the target that the rope misses (``missing``: s = 1),
    where one lies within reach at least FILL_DEPTH_PX deep: the same rule with those cells
    alone. A target that clips a cell's corner marks it, and a rope a few pixels beside the
    target there misses it (world 7000014 stayed at q 0.9 for four steps, the one cell
    missing, the rope 2-3 px beside the target's path across its corner: benchmarks/
    reshape.py at 3fce374, the DQN)."""
    h, w = shape
    normal = np.array([-tangent[1], tangent[0]])
    offsets = np.linspace(-reach_px, reach_px, 2 * int(reach_px) + 1)

    def best(cells: np.ndarray) -> tuple[np.ndarray, float]:
        depth = _depth_inside(cells, shape)

        def deep(p: np.ndarray) -> float:
            u, v = int(np.clip(round(p[0]), 0, w - 1)), int(np.clip(round(p[1]), 0, h - 1))
            return min(float(depth[v, u]), reach_px)

        depths = np.array([deep(point + t * normal) for t in offsets])
        i = int(np.argmax(depths - 0.01 * np.abs(offsets)))  # the nearest of the deepest
        return point + offsets[i] * normal, float(depths[i])

    if missing is not None and missing.any():
        filled, depth = best(missing)
        if depth >= FILL_DEPTH_PX:
            return filled
    return best(grid)[0]


# -- pick and drop -------------------------------------------------------------------------
@dataclass
class Hands:
    """What pick-and-drop needs: the backend, the motion layer and the robot's clock (a
    skill's, or a training loop's driver)."""

    backend: Any
    motion: Any
    now_s: Callable[[], float]


def tcp_over(xy: np.ndarray, direction_xy: np.ndarray, z_m: float) -> np.ndarray:
    """The TCP pose over table point ``xy``: z down, x along the rope (fingers across it)."""
    x = np.array([direction_xy[0], direction_xy[1], 0.0])
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, -1.0])
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = [xy[0], xy[1], z_m]
    return pose


STRAIGHT_SLOWER = (1.0, 0.5, 0.25)  # a line too fast for a joint is tried at these fractions


def _straight(motion: Any, target: np.ndarray, speed_m_s: float) -> Any:
    """A straight line to ``target``. Where the line would need a joint faster than its
    limit (near a singularity), the same line slower (half, then a quarter of the speed);
    only then a joint move there (over 5 cm, nearly as straight, but not quite: from the
    grasp height, world 7000018's lift by joint move dipped the TCP 0.4 mm and tilted it
    0.9°, and a finger pressed 15 N into the table; the line needed joint 1 at 0.67 rad/s
    against its 0.65, and at half the speed it was planned and the step went on). A path
    that collides is refused either way."""
    from wiring_bt.motion.collision import PathCollides
    from wiring_bt.motion.kinematics import Unreachable

    for fraction in STRAIGHT_SLOWER:
        try:
            return motion.move_linear(target, speed_m_s=speed_m_s * fraction)
        except PathCollides:
            raise
        except Unreachable:
            continue
    return motion.move_to_pose(target, speed=0.3)


PARK_VIA_M = (0.42, 0.15)  # x at least, z at least: the TCP's way point before parking


def park(hands: Hands, park_rad: np.ndarray, what: str) -> Iterator[None]:
    """The arm out of the top camera's view. From low over the table's near side the joint
    path to the park can take the fingers through the table (the motion layer refuses it):
    then the TCP first goes out over the table and up (x ≥ 0.42 m, z ≥ 0.15 m: straight up
    from there is out of the arm's reach), and parks from there.

    Raises:
        SkillFailure: no collision-free way to the park from here.
    """
    from wiring_bt.motion.kinematics import Unreachable

    goal = np.asarray(park_rad, dtype=float)
    try:
        try:
            handle = hands.motion.move_joints(goal)
        except Unreachable:
            via = hands.motion.frame_pose().copy()
            via[0, 3], via[2, 3] = max(via[0, 3], PARK_VIA_M[0]), max(via[2, 3], PARK_VIA_M[1])
            yield from follow_handle(hands.motion.move_to_pose(via, speed=0.3), f"{what} (on the way to park)")
            handle = hands.motion.move_joints(goal)
    except Unreachable as exc:
        raise SkillFailure(f"cannot park the arm out of the camera's view: {exc}") from None
    yield from follow_handle(handle, what)


def lift_for(carry_m: float, least_m: float = LOW_LIFT_M) -> float:
    """How high a pick-and-drop lifts the rope for a carry of ``carry_m``, ``least_m`` at
    least (see pick_and_drop)."""
    return min(LIFT_M, max(least_m, carry_m))


def pick_and_drop(
    hands: Hands,
    grasp: np.ndarray,
    release: np.ndarray,
    force_n: float = 3.0,
    width_m: float = 0.03,
    what: str = "pick_and_drop",
    least_lift_m: float = LOW_LIFT_M,
) -> Iterator[None]:
    """§5.3 with the TCP poses ``grasp`` and ``release`` (z at the grasp height): above,
    down, close, up, over, down, open, up. Up is z' = 5 cm for a carry of 5 cm or more (the
    thesis' z'), as high as the carry is long for a shorter one, and ``least_lift_m`` (1 cm)
    at least: a rope lifted 5 cm lifts ~5 cm of itself on either side of the fingers off
    the table, and it lands wherever the carry drags it. Measured on one world (seed
    7000008, arc120@120, the expert, 10 steps): 5 cm for every carry left the rope 6.6-11 px
    from the target after step 3, 2 cm for every carry 3.3-5 px. How precisely a drop puts
    the rope, and how far it moves the rest: benchmarks/pick_and_drop.py.

    Raises:
        SkillFailure: the fingers closed on nothing (after opening and rising again: a void
            grasp leaves the arm clear), a planned path collides, or a contact stopped it;
            a failure with the rope in the fingers opens them first.
    """
    from wiring_bt.motion.kinematics import Unreachable

    motion = hands.motion
    above, over = grasp.copy(), release.copy()
    lift = lift_for(float(np.linalg.norm(release[:2, 3] - grasp[:2, 3])), least_lift_m)
    above[2, 3] += lift
    over[2, 3] += lift
    phase = "going over the grasp"

    def move(handle: Any) -> Iterator[None]:
        yield from follow_handle(handle, f"{what} ({phase})")

    holding = False
    try:
        hands.backend.command_gripper(width_m, 20.0)
        yield from move(motion.move_joints(top_down_joints(motion, above, motion.commanded_q)))
        with motion.close_to("table", TABLE_MARGIN_M):
            phase = "descending to grasp"
            yield from move(_straight(motion, grasp, 0.05))
            hands.backend.command_gripper(0.0, force_n)
            holding = True
            yield from fingers_stopped(hands.backend, hands.now_s)
            width = hands.backend.gripper_state().width_m
            phase = "lifting"
            if width < CLOSED_ON_NOTHING_M:
                holding = False
                hands.backend.command_gripper(width_m, 20.0)
                yield from fingers_stopped(hands.backend, hands.now_s)
                yield from move(_straight(motion, above, 0.1))
                raise SkillFailure(f"nothing grasped: the gripper closed on nothing (width {1000 * width:.1f} mm)")
            yield from move(_straight(motion, above, 0.1))
        phase = "carrying"
        yield from move(motion.move_joints(top_down_joints(motion, over, motion.commanded_q), speed=0.5))
        with motion.close_to("table", TABLE_MARGIN_M):
            phase = "descending to drop"
            yield from move(_straight(motion, release, DROP_SPEED_M_S))
            hands.backend.command_gripper(width_m, 20.0)
            holding = False
            yield from fingers_stopped(hands.backend, hands.now_s)
            phase = "rising"
            yield from move(_straight(motion, over, 0.1))
    except (SkillFailure, Unreachable) as exc:
        failure = f"cannot reach the rope there ({phase}): {exc.reason}" if isinstance(exc, Unreachable) else str(exc)
        if holding:
            # Stopped (a contact, a path refused) with the rope in the fingers: let go of it
            # where the arm stands, so that whatever moves the arm next (the park, the next
            # step) does not drag the rope along. Two worlds of the benchmark (7000011 and
            # 7000013) parked with it held after a contact stop: the rope was hauled off the
            # table and lost.
            hands.backend.command_gripper(width_m, 20.0)
            yield from fingers_stopped(hands.backend, hands.now_s)
            failure += "; let go of the rope where the arm stopped"
        raise SkillFailure(failure) from None


ARRIVED_PX = 15.0  # rope within this of the release point arrived there (~2.4 cm: spring-back)


def _disc(shape: tuple[int, int], centre: np.ndarray, radius_px: float) -> np.ndarray:
    v, u = np.ogrid[: shape[0], : shape[1]]
    return (u - centre[0]) ** 2 + (v - centre[1]) ** 2 <= radius_px**2


def drop_failure(before: np.ndarray, after: np.ndarray, action: Action, radius_px: float = ARRIVED_PX) -> str | None:
    """What the rope masks before and after a pick-and-drop say went wrong, or None.

    It went right when rope lies at the release point now (and either none lay there
    before, or the rope left the grasp point: the mask changed there). Nothing was grasped
    when the mask did not change at the grasp point and no rope came to the release point;
    the rope slipped on the way when it left the grasp point but did not arrive. A move
    shorter than twice the radius cannot be told from the masks and passes."""
    if np.linalg.norm(action.release_px - action.grasp_px) <= 2 * radius_px:
        return None
    at_grasp = _disc(before.shape, action.grasp_px, radius_px)
    at_release = _disc(before.shape, action.release_px, radius_px)
    enough = 2 * radius_px  # pixels: a few rope widths' worth of rope
    here_now, here_before = after[at_release].sum() > enough, before[at_release].sum() > enough
    moved = np.logical_xor(before, after)[at_grasp].sum() >= 0.3 * max(int(before[at_grasp].sum()), 1)
    if here_now and (moved or not here_before):
        return None
    u, v = action.release_px
    if not moved:
        return (f"nothing grasped: the mask did not change where it should (the rope still lies at the grasp "
                f"point, none came to the release point ({u:.0f}, {v:.0f}) px)")  # fmt: skip
    return f"the rope did not arrive at the release point ({u:.0f}, {v:.0f}) px: it slipped from the fingers"


def poses_for(
    action: Action,
    camera: TableCamera,
    motion: Any,
    z_grasp: float = GRASP_Z_M,
    z_drop: float = DROP_Z_M,
) -> tuple[np.ndarray, np.ndarray]:
    """The grasp and release TCP poses of an action, for the arm where ``motion`` has it.
    The gripper turns by the angle between the rope's directions at the two points; of the
    two yaws that grasp the rope (the fingers are symmetric), the pair is taken that keeps
    the arm farther from its joint limits at both (:func:`limit_margin`)."""
    g, r = camera.to_table(np.array([action.grasp_px, action.release_px]))
    g_dir = camera.to_table(np.array([action.grasp_px + action.grasp_dir_px]))[0] - g
    r_dir = camera.to_table(np.array([action.release_px + action.release_dir_px]))[0] - r
    pairs = [(tcp_over(g, sign * g_dir, z_grasp), tcp_over(r, sign * r_dir, z_drop)) for sign in (1.0, -1.0)]
    return max(pairs, key=lambda pair: limit_margin(*pair, motion))


def top_down_joints(motion: Any, pose: np.ndarray, q_from: np.ndarray) -> np.ndarray:
    """The joints that put the TCP at ``pose`` (top down), IK from ``q_from`` with joint 7
    first turned to where the hand's yaw puts it in the arm's usual posture: yaw = q1 - q7
    + 45° (the Panda's hand sits 45° turned on its flange), of its values within joint 7's
    travel the one nearest ``q_from``'s. From ``q_from`` as it is, the IK (each step clamped
    to the limits) ran joint 7 into its limit for a yaw far from the seed's and made up the
    rest with the other joints: world 7000013's first drop, joints 1 and 3 at theirs.

    Raises:
        Unreachable: no IK solution.
    """
    lower, upper = motion.joint_limits_rad
    seed = np.array(q_from, dtype=float)
    natural = seed[0] + np.pi / 4 - np.arctan2(pose[1, 0], pose[0, 0])
    turns = natural + 2 * np.pi * np.arange(-2, 3)
    inside = turns[(turns >= lower[6]) & (turns <= upper[6])]  # joint 7's ±170° leaves a 20° gap
    seed[6] = inside[np.argmin(np.abs(inside - seed[6]))] if inside.size else np.clip(natural, lower[6], upper[6])
    return motion.joints_for(pose, q_seed=seed)


def limit_margin(grasp: np.ndarray, release: np.ndarray, motion: Any) -> float:
    """How near its limits (rad) the arm comes at ``grasp`` (from where ``motion`` has it)
    and then at ``release`` (from there), as pick_and_drop's joint moves seed them: the
    least distance of any joint to either of its limits; -inf where either is out of reach.

    A carry may turn the gripper through 180°, and which way the fingers face matters to
    the joints: the rule this replaced kept the two yaws nearest +x; over 200 random
    actions on the workspace (from the parked arm) it left a joint within 0.05 rad of a
    limit in 14, this rule in 3. World 7000013's first grasp (the wrist turned from 2° to
    -142°) had its joint move over the drop refused three times in a row (a finger 5 mm
    over the table: the joint path sagged between far postures); carried by a line
    instead, joint 7 ran into its limit (2.967 rad), read as a collision of 14.6 N·m. Now
    it carries the rope there."""
    from wiring_bt.motion.kinematics import Unreachable

    try:
        at_grasp = top_down_joints(motion, grasp, motion.commanded_q)
        at_release = top_down_joints(motion, release, at_grasp)
    except Unreachable:
        return float("-inf")
    lower, upper = motion.joint_limits_rad
    return float(min(np.minimum(q - lower, upper - q).min() for q in (at_grasp, at_release)))


# -- the skills ----------------------------------------------------------------------------
@dataclass
class Reshaping:
    """A reshaping in progress: the target, the overlap after each step, void grasps."""

    target: Target
    overlaps: list[float] = field(default_factory=list)
    void: int = 0  # steps in a row that did nothing
    lost: int = 0  # steps that did nothing, in all
    steps: int = 0
    untangles: int = 0
    refused: set[tuple[int, int]] = field(default_factory=set)


class ReshapeRope(MotionSkill):
    """Reshape the rope into a target shape by pick-and-drop (thesis ch. 5)."""

    NAME = "reshape_rope"
    PARAMS = (
        Param("target", "str", DEFAULT_TARGET, "a shape (arc120, u, s, ...; NAME@HEADING), key-points file, image"),
        Param("policy", "str", "dqn", "who picks the grasp cell", choices=("dqn", "expert", "random")),
        Param("goal_overlap", "float", 0.9, "stop when q(s) reaches this", minimum=0.0, maximum=1.0),
        Param("max_steps", "int", 18, "pick-and-drops at most", minimum=1),
        Param("force_n", "float", 3.0, "grip force", minimum=0.5, maximum=20.0),
        Param("park_rad", "list", list(PARK_RAD), "joints that keep the arm out of the top camera's view"),
        Param("camera", "str", "top", "the camera over the table"),
        Param("workspace", "list", list(WORKSPACE_M), "x0, x1, y0, y1 (m): the table the arm reaches straight down"),
        Param("weights", "str", "", "DQN weights (default: the shipped ones)"),
        Param("segmenter", "str", "", "rope segmenter weights (default: the shipped ones)"),
    )  # fmt: skip

    def load(self) -> None:
        from .learning.reshape_dqn import load_dqn
        from .learning.rope_segmenter import load_segmenter

        if "target" not in self._dynamic:
            check_target(str(self.params.get("target", DEFAULT_TARGET)))
        load_segmenter(self.params.get("segmenter") or None)
        if self.params.get("policy", "dqn") == "dqn":
            load_dqn(self.params.get("weights") or None)

    def run(
        self,
        target: str,
        policy: str,
        goal_overlap: float,
        max_steps: int,
        force_n: float,
        park_rad: list[float],
        camera: str,
        workspace: list[float],
        weights: str,
        segmenter: str,
    ) -> Iterator[None]:
        from .learning.reshape_dqn import best_cell, load_dqn
        from .learning.rope_segmenter import load_segmenter, rope_mask

        model = load_segmenter(segmenter or None)
        dqn = load_dqn(weights or None) if policy == "dqn" else None
        rng = np.random.default_rng([self.context.seed, 0x209E])
        hands = Hands(self.backend, self.motion, lambda: self.clock.now_s)

        def segment(image: np.ndarray) -> np.ndarray:
            return rope_mask(model, image)

        progress: Reshaping | None = None
        dropped: tuple[np.ndarray, Action] | None = None  # the mask before the last drop, and its action
        tried: tuple[tuple[int, int], np.ndarray] | None = None  # the last step's cell, the state it met
        try:
            for step in range(max_steps + 1):
                yield from park(hands, np.asarray(park_rad), self.NAME)
                yield from self.sleep(0.2)
                frame = self.backend.capture(camera)
                if frame.is_black:
                    raise SkillFailure(f"the {camera} camera returned a black frame")
                geometry = TableCamera(frame.K, frame.T_world_cam, frame.image_rgb.shape[:2])
                if progress is None:
                    progress = Reshaping(resolve_target(target, geometry, segment))
                try:
                    view = observe(segment(frame.image_rgb))
                except NoRope as exc:
                    raise SkillFailure(f"the {camera} camera sees no rope ({exc})") from None
                void = dropped is None  # the last pick-and-drop failed before its drop
                if dropped is not None:  # the masks tell whether the last drop did what it meant
                    reason = drop_failure(dropped[0], view.mask, dropped[1])
                    dropped = None
                    if reason is None:
                        progress.void = 0
                    else:
                        progress.void += 1
                        progress.lost += 1
                        self.context.events.emit("reshape.void", node_path=self.node_path, step=step, reason=reason)
                        if progress.void >= VOID_LIMIT:
                            raise SkillFailure(f"{reason} ({VOID_LIMIT} steps in a row did nothing)")
                s = state(view.grid, progress.target.grid)
                if tried is not None:  # the last pick-and-drop's cell and the state it met
                    progress.refused = refused_after(progress.refused, *tried, s, void=void)
                    tried = None
                q = overlap(s)
                progress.overlaps.append(round(q, 4))
                self.context.events.emit(
                    "reshape.step", node_path=self.node_path, step=step, overlap=round(q, 3), loops=view.loops
                )
                if q >= goal_overlap:
                    return
                if step == max_steps:
                    crossed = f"; the rope crosses itself ({view.loops} loop)" if view.loops else ""
                    raise SkillFailure(
                        f"overlap {q:.2f} after {max_steps} pick-and-drops, short of {goal_overlap:g}{crossed}"
                    )
                if view.loops:  # crossed over itself: first pull an end out of the loop
                    action = untangle_action(view, geometry, progress.untangles % 2, tuple(workspace))
                    progress.untangles += 1
                    self.context.events.emit(
                        "reshape.untangle", node_path=self.node_path, step=step, end=int(action.k), loops=view.loops
                    )
                else:
                    pickable = choosable(s, progress.refused)  # a cell whose step changed nothing waits for a change
                    if not (pickable >= 2).any():
                        raise SkillFailure(
                            f"no part of the rope left to grasp: each cell's last pick-and-drop changed nothing "
                            f"({sorted(progress.refused)})"
                        )
                    if policy == "dqn":
                        cell = best_cell(dqn, s, action_features(view, progress.target, s), progress.refused)
                    elif policy == "expert":
                        cell = expert_cell(pickable, view, progress.target, view.mask.shape)
                    else:
                        cell = random_cell(pickable, rng)
                    action = plan_action(cell, view, progress.target)
                grasp, release = poses_for(action, geometry, hands.motion)
                progress.steps += 1
                tried = (action.cell, s)
                try:
                    yield from pick_and_drop(hands, grasp, release, force_n, what=self.NAME)
                    dropped = (view.mask, action)  # judged by the next frame's mask
                except SkillFailure as exc:
                    # A void grasp or a refused path: the step is lost, the next one chooses
                    # again (the cell left out until a step that is not void changes the state).
                    progress.void += 1
                    progress.lost += 1
                    if not str(exc).startswith("nothing grasped"):
                        self.motion.stop()
                    self.context.events.emit("reshape.void", node_path=self.node_path, step=step, reason=str(exc))
                    if progress.void >= VOID_LIMIT:
                        raise SkillFailure(f"{exc} ({VOID_LIMIT} steps in a row did nothing)") from None
        finally:
            if progress is not None:
                self.context.events.emit(
                    "reshape.result",
                    node_path=self.node_path,
                    summary={
                        "reshape": {
                            "overlap": progress.overlaps[-1] if progress.overlaps else None,
                            "steps": progress.steps,
                            "target": progress.target.name,
                            "overlaps": progress.overlaps,
                            "policy": policy,
                            "lost_steps": progress.lost,
                            "untangle_steps": progress.untangles,
                        }
                    },
                )
