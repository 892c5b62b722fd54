"""Self-labelled training images for the terminal detector (thesis §2.5.1, eq. 2.1).

The thesis' robot knew where the wire ends were (touched once by hand) and moved its hand
camera around them; projecting the known ends into every picture gave the labels for free.
Here the simulator's :meth:`labelling_truth` plays the touched positions, and every
episode is a new domain-randomised scene (colours, clutter, wire places, ~35 % bad-crimped
ferrules, light direction per picture), so the detector never learns one scene.

Per view the hand camera looks (nearly) straight down over the ferrule tips in front of the
rack, at a random height, place, full-circle yaw and a small tilt; some views are aimed
beside the tips so that terminals are cut by the border or absent (negatives). Every wire
end is labelled by eq. 2.1: the ferrule's root and tip are projected; the label is a square
centred on the ferrule's midpoint (side ``2.5 ×`` the projected ferrule length or diameter,
clamped to 12-80 px), its class (terminal / bad-crimped) and the image angle root → tip,
LOOP-encoded at training time (:mod:`skills.learning.loop`). A label whose centre is outside
the image, or whose ferrule does not show in the segmentation mask, is dropped.

Negatives: views aimed beside the tips, and views in which one wire's ferrule is hidden (the
backend's ``detection_miss`` fault), so a bare wire end is not taken for a terminal.

The simulator is reached only through the backend registry and duck typing (``reset_arm``,
``labelling_truth``, ``scene``, ``on_scope``), never by importing ``sim``: ``skills``
must not import it.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from skills.learning.loop import CLASS_BAD, CLASS_GOOD, angle_of
from skills.perception.geometry import project

__all__ = [
    "LABEL_COLUMNS",
    "DetectorDataset",
    "LabelledView",
    "TerminalLabel",
    "dataset_cache_path",
    "generate_dataset",
    "generate_episode",
    "label_view",
    "load_or_generate",
    "sample_camera_pose",
]

# Scene geometry (sim/scenes/switchgear.yaml): rack top at z = 0.04 + 0.08 / 2, front edge at
# x = 0.60 - 0.20 / 2; five wires at y = -0.10 .. 0.10 whose ferrule tips stick out 6 cm past
# the edge (overhang) and are jittered by ±1 cm in randomised scenes.
RACK_TOP_Z_M = 0.08
TIP_REGION_X_M = (0.40, 0.49)  # where the ferrules' midpoints lie, m
TIP_REGION_Y_M = (-0.13, 0.13)
# Views aimed beside the tips: terminals cut by the border or out of the picture.
OFF_REGION_X_M = (0.26, 0.62)
OFF_REGION_Y_M = (-0.32, 0.32)
OFF_TARGET_SHARE = 0.2
# Views in which one wire's ferrule is hidden (the backend's ``detection_miss`` fault, "the
# terminal is not visible"): without them the detector reported a terminal at the bare wire
# end in 6 of 45 hidden-ferrule views; with them in 1 of 45.
HIDDEN_FERRULE_SHARE = 0.2
CAMERA_HEIGHT_M = (0.12, 0.35)  # above the rack top (the brief's range; 0.18 m in detect_terminal)
CAMERA_TILT_DEG = 10.0  # off straight down, each of two axes, deg
# Camera looking straight down, x along world x: OpenCV axes z forward (down), y down in the
# image (world -y).
_LOOK_DOWN = np.diag([1.0, -1.0, -1.0])

# The self-labelled square (thesis §2.5.1 "square regions drawn around the wire end"): large
# enough to hold the ferrule and a little of the insulation behind it.
BOX_SCALE = 2.5  # side / projected ferrule length (or diameter, whichever larger)
BOX_MIN_PX = 12.0
BOX_MAX_PX = 80.0
# A ferrule counts as visible when at least this many pixels of its wire's body lie within its
# projected outline (+1 px) and at least this share of the outline's expected pixel count:
# TinyRenderer draws a 1-2 px wide ferrule with gaps, so the share is lenient.
MIN_VISIBLE_PX = 3
MIN_VISIBLE_SHARE = 0.2

SCENE_SEED_STRIDE = 1000  # scene seed = seed * 1000 + episode (the brief's convention)
VIEWS_PER_EPISODE = 20  # ~0.45 s to build a scene, ~25 ms a view: 20 views amortise the build
DATASET_VERSION = 2  # bump when what a cached file holds changes

LABEL_COLUMNS = ("image", "cx", "cy", "side", "class", "angle", "length")
"""Columns of :attr:`DetectorDataset.labels`: image index, centre u, v (px), square side (px),
class (0 terminal, 1 bad-crimped), image angle root → tip (rad, [0, 2π)), projected ferrule
length (px)."""


@dataclass(frozen=True)
class TerminalLabel:
    """One self-labelled wire end in one picture.

    Attributes:
        wire: the wire's name (W1, ...).
        centre_px: (2,) ferrule midpoint (u, v), px.
        side_px: side of the square label, px.
        class_index: :data:`~skills.learning.loop.CLASS_GOOD` or ``CLASS_BAD``.
        angle_rad: image angle root → tip, [0, 2π) (thesis eq. 3.1).
        length_px: projected ferrule length, px.
        visible_px: pixels of the wire's body inside the projected ferrule outline.
    """

    wire: str
    centre_px: np.ndarray
    side_px: float
    class_index: int
    angle_rad: float
    length_px: float
    visible_px: int


@dataclass(frozen=True)
class LabelledView:
    """One hand-camera picture and its labels.

    Attributes:
        image_rgb: (H, W, 3) uint8.
        labels: the visible wire ends.
        episode: the episode (scene) it comes from.
        K: (3, 3) intrinsics, px.
        T_world_cam: (4, 4) camera pose, OpenCV axes.
        segmentation: (H, W) int32 body ids, kept only when asked (tests).
        wire_bodies: wire name -> body id in ``segmentation``.
        hidden_wire: the wire whose ferrule was hidden in this view (never labelled), if any.
    """

    image_rgb: np.ndarray
    labels: tuple[TerminalLabel, ...]
    episode: int
    K: np.ndarray
    T_world_cam: np.ndarray
    segmentation: np.ndarray | None = None
    wire_bodies: dict[str, int] = field(default_factory=dict)
    hidden_wire: str | None = None


def _rotation(axis: str, angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sample_camera_pose(rng: np.random.Generator) -> np.ndarray:
    """A random hand-camera pose over the ferrule tips (or, sometimes, beside them).

    The optical axis goes through a target point on the rack-top plane, from a height of
    :data:`CAMERA_HEIGHT_M` above it; yaw about the optical axis is uniform over the full
    circle (the detector must see terminals at any image angle), tilt uniform within
    ±:data:`CAMERA_TILT_DEG` about the camera's x and y.

    Args:
        rng: the view's random stream.

    Returns:
        (4, 4) ``T_world_cam``, OpenCV axes.
    """
    if rng.random() < OFF_TARGET_SHARE:
        x, y = rng.uniform(*OFF_REGION_X_M), rng.uniform(*OFF_REGION_Y_M)
    else:
        x, y = rng.uniform(*TIP_REGION_X_M), rng.uniform(*TIP_REGION_Y_M)
    height = rng.uniform(*CAMERA_HEIGHT_M)
    yaw = rng.uniform(0.0, 2.0 * math.pi)
    tilt_x, tilt_y = np.radians(rng.uniform(-CAMERA_TILT_DEG, CAMERA_TILT_DEG, 2))
    # Post-multiplied rotations turn about the camera's own axes: yaw about the optical axis.
    rotation = _LOOK_DOWN @ _rotation("z", yaw) @ _rotation("x", tilt_x) @ _rotation("y", tilt_y)
    optical_axis = rotation[:, 2]
    target = np.array([x, y, RACK_TOP_Z_M])
    pose = np.eye(4)
    pose[:3, :3] = rotation
    # Back along the optical axis until the camera is `height` above the rack top.
    pose[:3, 3] = target - optical_axis * height / -optical_axis[2]
    return pose


def _pixels_near_segment(mask: np.ndarray, a: np.ndarray, b: np.ndarray, radius_px: float) -> int:
    """How many True pixels of ``mask`` (H, W) lie within ``radius_px`` of segment a-b ((2,) u, v each)."""
    height, width = mask.shape
    low = np.floor(np.minimum(a, b) - radius_px).astype(int)
    high = np.ceil(np.maximum(a, b) + radius_px).astype(int)
    u0, v0 = max(low[0], 0), max(low[1], 0)
    u1, v1 = min(high[0] + 1, width), min(high[1] + 1, height)
    if u0 >= u1 or v0 >= v1:
        return 0
    v, u = np.mgrid[v0:v1, u0:u1]
    points = np.stack([u, v], axis=-1).astype(float)
    direction = b - a
    length_sq = float(direction @ direction)
    t = np.zeros(u.shape) if length_sq < 1e-12 else np.clip((points - a) @ direction / length_sq, 0.0, 1.0)
    near = np.linalg.norm(points - (a + t[..., None] * direction), axis=-1) <= radius_px
    return int(np.count_nonzero(near & mask[v0:v1, u0:u1]))


def label_view(
    K: np.ndarray,
    T_world_cam: np.ndarray,
    image_shape: tuple[int, int],
    truth: list[dict[str, Any]],
    segmentation: np.ndarray,
    wire_bodies: dict[str, int],
) -> tuple[TerminalLabel, ...]:
    """Label every visible wire end of one picture (thesis eq. 2.1).

    Args:
        K: (3, 3) intrinsics, px.
        T_world_cam: (4, 4) camera pose, OpenCV axes.
        image_shape: (H, W).
        truth: the backend's ``labelling_truth()`` at the time of the picture.
        segmentation: (H, W) int body ids of the picture.
        wire_bodies: wire name -> its body id.

    Returns:
        The labels of ends whose midpoint is inside the image and whose ferrule shows.
    """
    height, width = image_shape
    labels = []
    for end in truth:
        uv, depth = project(K, T_world_cam, np.stack([end["root"], end["tip"]]))
        if np.any(depth <= 0.0):
            continue
        root_px, tip_px = uv
        centre = 0.5 * (root_px + tip_px)
        # Pixel centres sit at integer coordinates: the image spans [-0.5, W - 0.5).
        if not (-0.5 <= centre[0] < width - 0.5 and -0.5 <= centre[1] < height - 0.5):
            continue
        length_px = float(np.linalg.norm(tip_px - root_px))
        diameter_px = float(K[0, 0] * end["ferrule_diameter_m"] / depth.mean())
        side = float(np.clip(BOX_SCALE * max(length_px, diameter_px), BOX_MIN_PX, BOX_MAX_PX))
        body = segmentation == wire_bodies[end["wire"]]
        visible = _pixels_near_segment(body, root_px, tip_px, diameter_px / 2 + 1.0)
        expected = max(length_px, 1.0) * max(diameter_px, 1.0)
        if visible < max(MIN_VISIBLE_PX, MIN_VISIBLE_SHARE * expected):
            continue
        labels.append(
            TerminalLabel(
                wire=end["wire"],
                centre_px=centre,
                side_px=side,
                class_index=CLASS_GOOD if end["good"] else CLASS_BAD,
                angle_rad=float(angle_of(tip_px - root_px)),
                length_px=length_px,
                visible_px=visible,
            )
        )
    return tuple(labels)


_KINEMATICS: dict[str, Any] = {}


def _kinematics(urdf: Path) -> Any:
    # Pinocchio parses the URDF once per process (workers reuse it across episodes).
    from wiring_bt.motion.kinematics import Kinematics

    key = str(urdf)
    if key not in _KINEMATICS:
        _KINEMATICS[key] = Kinematics(urdf)
    return _KINEMATICS[key]


def generate_episode(
    seed: int, episode: int, views: int = VIEWS_PER_EPISODE, keep_segmentation: bool = False
) -> list[LabelledView]:
    """Build one randomised scene and take ``views`` labelled hand-camera pictures in it.

    Deterministic in (seed, episode): the scene seed is ``seed * 1000 + episode`` and the
    views draw from ``numpy.random.default_rng([seed, episode])``. In a share
    :data:`HIDDEN_FERRULE_SHARE` of the views one wire's ferrule is hidden (a negative).

    Args:
        seed: the dataset's seed.
        episode: the episode index, in [0, 1000).
        views: pictures to take.
        keep_segmentation: keep each view's segmentation (tests check the labels with it).

    Returns:
        ``views`` labelled views.

    Raises:
        ValueError: episode outside [0, 1000) (its scene seed would collide with another seed's).
    """
    from wiring_bt.backend import BackendConfig
    from wiring_bt.builtins import default_registry
    from wiring_bt.faults import Scope, parse_plan
    from wiring_bt.motion.kinematics import Unreachable

    if not 0 <= episode < SCENE_SEED_STRIDE:
        raise ValueError(f"episode must be in [0, {SCENE_SEED_STRIDE}), got {episode}")
    factory = default_registry().backend("pybullet")
    config = BackendConfig(
        kind="pybullet",
        scene="switchgear",
        seed=seed * SCENE_SEED_STRIDE + episode,
        options={"randomize": True, "domain_randomization": True},
    )
    backend: Any = factory(config)
    rng = np.random.default_rng([seed, episode])
    out = []
    try:
        # detection_miss:views=1 hides the ferrule of the task's wire in the first hand
        # capture after each new task context, and nothing while there is no task.
        backend.start(parse_plan(["detection_miss:views=1"]))
        kinematics = _kinematics(backend.robot_urdf)
        home = backend.home_rad
        wire_bodies = {name: slot.wire.body for name, slot in backend.scene.wires.items()}
        names = sorted(wire_bodies)
        while len(out) < views:
            pose = sample_camera_pose(rng)
            try:
                q = kinematics.ik(pose, home, frame="hand_camera")
            except Unreachable:
                continue  # some yaws are beyond the wrist: draw another view
            backend.reset_arm(q)
            backend.step(0.01)
            hidden = names[int(rng.integers(len(names)))] if rng.random() < HIDDEN_FERRULE_SHARE else None
            if hidden is not None:
                backend.on_scope(Scope(wire=hidden, attempt=len(out) + 1))  # a new scope: this capture hides it
            frame = backend.capture("hand", with_segmentation=True)
            if hidden is not None:
                backend.on_scope(Scope())
            labels = label_view(
                frame.K,
                frame.T_world_cam,
                frame.image_rgb.shape[:2],
                backend.labelling_truth(),
                frame.segmentation,
                wire_bodies,
            )
            labels = tuple(label for label in labels if label.wire != hidden)
            out.append(
                LabelledView(
                    image_rgb=frame.image_rgb,
                    labels=labels,
                    episode=episode,
                    K=frame.K,
                    T_world_cam=frame.T_world_cam,
                    segmentation=frame.segmentation if keep_segmentation else None,
                    wire_bodies=wire_bodies,
                    hidden_wire=hidden,
                )
            )
    finally:
        backend.close()
    return out


@dataclass(frozen=True)
class DetectorDataset:
    """Images and their labels, as cached and as trained on.

    Attributes:
        images: (N, H, W, 3) uint8.
        labels: (L, 7) float64, columns :data:`LABEL_COLUMNS` (column 0 indexes ``images``).
        episodes: (N,) int, the episode of each image (the held-out split is by episode).
        seed: the dataset's seed (scene seeds are ``seed * 1000 + episodes``).
    """

    images: np.ndarray
    labels: np.ndarray
    episodes: np.ndarray
    seed: int

    def __len__(self) -> int:
        return len(self.images)

    def labels_of(self, index: int) -> np.ndarray:
        """(n, 7) the labels of image ``index``."""
        return self.labels[self.labels[:, 0] == index]

    def subset(self, indices: np.ndarray) -> DetectorDataset:
        """The images ``indices`` (in that order) with their labels re-indexed."""
        indices = np.asarray(indices, dtype=np.int64)
        new_index = np.full(len(self.images), -1, dtype=np.int64)
        new_index[indices] = np.arange(len(indices))
        rows = self.labels[new_index[self.labels[:, 0].astype(np.int64)] >= 0].copy()
        rows[:, 0] = new_index[rows[:, 0].astype(np.int64)]
        rows = rows[np.argsort(rows[:, 0], kind="stable")]
        return DetectorDataset(self.images[indices], rows, self.episodes[indices], self.seed)

    def split_by_episode(self, held_out_share: float) -> tuple[DetectorDataset, DetectorDataset]:
        """(train, held-out): the last ``held_out_share`` of the episodes (other scene seeds) are held out.

        At least one episode is held out and at least one kept for training.
        """
        episodes = np.unique(self.episodes)
        held_count = min(max(1, round(held_out_share * len(episodes))), len(episodes) - 1)
        held = np.isin(self.episodes, episodes[len(episodes) - held_count :])
        return self.subset(np.flatnonzero(~held)), self.subset(np.flatnonzero(held))

    def save(self, path: Path) -> None:
        """Write to an .npz (uncompressed: flat-coloured renders would compress, but slowly)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial.npz")
        np.savez(
            partial,
            images=self.images,
            labels=self.labels,
            episodes=self.episodes,
            seed=self.seed,
            version=DATASET_VERSION,
        )
        partial.replace(path)  # never leave a half-written cache under the real name

    @staticmethod
    def load(path: Path) -> DetectorDataset:
        """Read a file written by :meth:`save`.

        Raises:
            ValueError: the file was written by another :data:`DATASET_VERSION`.
        """
        with np.load(path) as data:
            if int(data["version"]) != DATASET_VERSION:
                raise ValueError(f"{path}: dataset version {int(data['version'])}, expected {DATASET_VERSION}")
            return DetectorDataset(data["images"], data["labels"], data["episodes"], int(data["seed"]))


def _episode_job(job: tuple[int, int, int]) -> tuple[np.ndarray, list[np.ndarray]]:
    # Module level so a spawned worker can unpickle it.
    seed, episode, views = job
    result = generate_episode(seed, episode, views)
    images = np.stack([view.image_rgb for view in result])
    rows = [
        np.array(
            [[0.0, *lab.centre_px, lab.side_px, lab.class_index, lab.angle_rad, lab.length_px] for lab in view.labels],
            dtype=float,
        ).reshape(-1, len(LABEL_COLUMNS))
        for view in result
    ]
    return images, rows


def generate_dataset(
    images: int,
    seed: int = 0,
    views_per_episode: int = VIEWS_PER_EPISODE,
    workers: int | None = None,
    progress: bool = True,
) -> DetectorDataset:
    """Generate ``images`` self-labelled pictures over ``⌈images / views_per_episode⌉`` scenes.

    Episodes run in ``workers`` processes (spawned: PyBullet and torch threads do not
    survive a fork well); the result does not depend on how many. As with any spawned
    pool, a calling script needs an ``if __name__ == "__main__":`` guard.

    Args:
        images: pictures in all.
        seed: the dataset's seed.
        views_per_episode: pictures per scene.
        workers: processes; default ``min(2, cpu_count)``; 1 runs in this process.
        progress: show a tqdm bar over episodes.

    Returns:
        The dataset, images in episode order.

    Raises:
        ValueError: ``images`` < 1, or more than 1000 episodes would be needed.
    """
    from tqdm import tqdm

    if images < 1:
        raise ValueError(f"images must be at least 1, got {images}")
    episodes = math.ceil(images / views_per_episode)
    if episodes > SCENE_SEED_STRIDE:
        raise ValueError(f"{images} images need {episodes} episodes; at most {SCENE_SEED_STRIDE} per seed")
    jobs = [(seed, e, min(views_per_episode, images - e * views_per_episode)) for e in range(episodes)]
    workers = workers or min(2, os.cpu_count() or 1)
    bar = tqdm(total=images, desc="detector data", unit="img", disable=not progress)
    all_images, all_rows, all_episodes = [], [], []
    try:
        if workers == 1:
            results = map(_episode_job, jobs)
            pool = None
        else:
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))
            results = pool.map(_episode_job, jobs)
        for (episode_images, rows), (_, episode, _) in zip(results, jobs, strict=True):
            for image, row in zip(episode_images, rows, strict=True):
                row[:, 0] = len(all_images)
                all_images.append(image)
                all_rows.append(row)
                all_episodes.append(episode)
            bar.update(len(episode_images))
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    return DetectorDataset(
        np.stack(all_images),
        np.concatenate(all_rows) if all_rows else np.zeros((0, len(LABEL_COLUMNS))),
        np.array(all_episodes, dtype=np.int64),
        seed,
    )


def dataset_cache_path(images: int, seed: int, cache_dir: Path | None = None) -> Path:
    """Where the dataset of (images, seed) is cached: named by a digest of the world and of
    this labelling (:mod:`sim.training.cache`), so a simulator change regenerates it.

    ``cache_dir`` defaults to :func:`sim.training.cache.cache_dir`.
    """
    import skills.learning.loop
    import skills.perception.geometry

    from . import cache

    folder = Path(cache_dir) if cache_dir is not None else cache.cache_dir()
    labelling = [Path(__file__), Path(skills.learning.loop.__file__), Path(skills.perception.geometry.__file__)]
    digest = cache.sources_digest(labelling)
    return folder / f"detector_data_v{DATASET_VERSION}_n{images}_s{seed}_{digest}.npz"


def load_or_generate(
    images: int,
    seed: int = 0,
    cache_dir: Path | None = None,
    workers: int | None = None,
    progress: bool = True,
    fresh: bool = False,
) -> DetectorDataset:
    """The cached dataset of (images, seed), generated and cached first if missing.

    ``fresh`` regenerates and overwrites it anyway.
    """
    path = dataset_cache_path(images, seed, cache_dir)
    if path.exists() and not fresh:
        return DetectorDataset.load(path)
    dataset = generate_dataset(images, seed, workers=workers, progress=progress)
    dataset.save(path)
    return dataset
