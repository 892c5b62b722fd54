"""Scenes: YAML presets (``sim/scenes/*.yaml``) built into a PyBullet world with seeded
randomisation. What a tree may know (nominal poses) is kept apart from the truth (where
things really are after randomisation and faults)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from wiring_bt.errors import Location, Problem, TreeError, UserError, did_you_mean
from wiring_bt.robot import PANDA_ARM_JOINTS, PANDA_FINGER_JOINTS, panda_urdf
from wiring_bt.spec import display_path
from wiring_bt.yamlloc import LocDict, LocList, load_yaml, plain

from .faults import FaultEffects
from .wire import Wire, WireSpec, bad_crimped, natural_set, shape_rest_angles

SCENES_DIR = Path(__file__).resolve().parent / "scenes"


def scene_names() -> list[str]:
    return sorted(path.stem for path in SCENES_DIR.glob("*.yaml"))


# What a scene file may say (DESIGN §7): section -> key -> (type, shape). A number list is
# ("vector", n). Unknown sections and keys are errors, so a typo never silently does nothing.
_NUM, _INT, _STR, _BOOL = "number", "integer", "string", "bool"
_SCHEMA: dict[str, Any] = {
    "name": _STR,
    "description": _STR,
    "kind": _STR,
    "randomize": _BOOL,
    "robot": {"home_rad": ("vector", 7)},
    "table": {"size": ("vector", 3)},
    "rack": {
        "center": ("vector", 3),
        "size": ("vector", 3),
        "overhang": _NUM,
        "pitch": _NUM,
        "grasp_back": _NUM,
        "uncertainty": {"along_mm": _NUM, "across_mm": _NUM, "yaw_deg": _NUM, "set_deg": _NUM},
    },
    "wires": [{"name": _STR, "diameter": _NUM, "colour": ("vector", 3), "ferrule": _STR}],
    "din_rail": {
        "name": _STR,
        "first_hole": ("vector", 3),
        "pitch": _NUM,
        "blocks": _INT,
        "hole_size": _NUM,
        "hole_depth": _NUM,
        "chamfer": _NUM,
        "axis_deg": _NUM,
        "row_deg": _NUM,
        "uncertainty": {"mm": _NUM, "deg": _NUM},
        "clamp": {"depth_m": _NUM, "hold_n": _NUM, "push_n": _NUM},
    },
    "rope": {
        "start": ("vector", 3),
        "direction_deg": _NUM,
        "diameter": _NUM,
        "segments": _INT,
        "segment_length": _NUM,
        "colour": ("vector", 3),
        "workspace": ("vector", 4),
    },
    "cameras": (
        "cameras",
        {
            "width": _INT,
            "height": _INT,
            "fov_y": _NUM,
            "eye": ("vector", 3),
            "target": ("vector", 3),
            "up": ("vector", 3),
        },
    ),
    "inspection": {"tcp": ("vector", 3)},
    "physics": {"time_step": _NUM, "solver_iterations": _INT, "contact_time_step": _NUM, "contact_zone": _NUM},
}
_REQUIRED = {
    "switchgear": ("name", "robot", "table", "rack", "wires", "din_rail", "cameras"),
    "reshape": ("name", "robot", "table", "rope", "cameras"),
}


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check(value: Any, rule: Any, where: Location, problems: list[Problem], what: str) -> None:
    if isinstance(rule, dict):
        if not isinstance(value, dict):
            problems.append(Problem(where, f"{what}: expected a mapping"))
            return
        for key, item in value.items():
            loc = value.key_locs.get(key, where) if isinstance(value, LocDict) else where
            if key not in rule:
                hint = did_you_mean(str(key), rule)
                problems.append(Problem(loc, f"{what}: unknown key '{key}'{hint} (keys: {', '.join(rule)})"))
                continue
            vloc = value.value_locs.get(key, loc) if isinstance(value, LocDict) else loc
            _check(item, rule[key], vloc, problems, f"{what}.{key}" if what else str(key))
    elif isinstance(rule, list):
        if not isinstance(value, list) or not value:
            problems.append(Problem(where, f"{what}: expected a non-empty list"))
            return
        names: set[str] = set()
        for index, item in enumerate(value):
            loc = value.item_locs[index] if isinstance(value, LocList) else where
            _check(item, rule[0], loc, problems, f"{what}[{index + 1}]")
            name = item.get("name") if isinstance(item, dict) else None
            if name is None:
                problems.append(Problem(loc, f"{what}[{index + 1}]: needs a name"))
            elif name in names:
                problems.append(Problem(loc, f"{what}: '{name}' is named twice"))
            names.add(name)
    elif isinstance(rule, tuple) and rule[0] == "vector":
        if not isinstance(value, list) or len(value) != rule[1] or not all(_is_number(v) for v in value):
            problems.append(Problem(where, f"{what}: expected {rule[1]} finite numbers"))
    elif isinstance(rule, tuple) and rule[0] == "cameras":
        if not isinstance(value, dict):
            problems.append(Problem(where, f"{what}: expected a mapping of camera names"))
            return
        for name, camera in value.items():
            loc = value.value_locs.get(name, where) if isinstance(value, LocDict) else where
            _check(camera, rule[1], loc, problems, f"{what}.{name}")
    elif rule == _NUM and not _is_number(value):
        problems.append(Problem(where, f"{what}: expected a finite number, got {value!r}"))
    elif rule == _INT and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
        problems.append(Problem(where, f"{what}: expected a positive integer, got {value!r}"))
    elif rule == _STR and not isinstance(value, str):
        problems.append(Problem(where, f"{what}: expected a string, got {value!r}"))
    elif rule == _BOOL and not isinstance(value, bool):
        problems.append(Problem(where, f"{what}: expected true or false, got {value!r}"))


def validate_scene(document: Any, file: str) -> list[Problem]:
    """Every problem of a scene document, each at its ``file:line:col``."""
    top = Location(file, 1, 1)
    if not isinstance(document, dict):
        return [Problem(top, "a scene file is a mapping (name:, robot:, table:, ...)")]
    problems: list[Problem] = []
    _check(document, _SCHEMA, top, problems, "")
    kind = document.get("kind", document.get("name"))
    if kind not in _REQUIRED:
        where = document.value_locs.get("kind", top) if isinstance(document, LocDict) else top
        problems.append(Problem(where, f"scene kind {kind!r} is not one of {', '.join(_REQUIRED)} (set kind:)"))
        return problems
    for key in _REQUIRED[kind]:
        if key not in document:
            problems.append(Problem(top, f"a {kind} scene needs '{key}:'"))
    for section, keys in _REQUIRED_KEYS.items():
        value = document.get(section)
        entries = value if isinstance(value, list) else [value] if isinstance(value, dict) else []
        if section == "cameras" and isinstance(value, dict):
            entries = list(value.values())
        for entry in entries:
            if not isinstance(entry, dict):
                continue
            where = entry.loc if isinstance(entry, LocDict) else top
            needed = keys + (("eye", "target") if section == "cameras" and entry is not value.get("hand") else ())
            for key in needed:
                if key not in entry:
                    problems.append(Problem(where, f"{section}: needs '{key}:'"))
    return problems


# Keys a section cannot do without (where the section is there at all).
_REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "robot": ("home_rad",),
    "table": ("size",),
    "rack": ("center", "size", "overhang", "pitch"),
    "wires": ("name", "diameter", "colour"),
    "din_rail": ("name", "first_hole", "pitch", "blocks", "hole_size", "hole_depth", "uncertainty"),
    "rope": ("start", "direction_deg", "diameter", "segments", "segment_length", "colour"),
    "cameras": ("width", "height", "fov_y"),
    "inspection": ("tcp",),
}


def load_scene_file(name: str | Path) -> dict[str, Any]:
    """The preset called ``name``, or the scene file at path ``name``, validated.

    Raises:
        UserError: no such preset or file (the message lists the presets); TreeError (a
            UserError) with every problem of the file at ``file:line:col``.
    """
    text = str(name)
    path = SCENES_DIR / f"{text}.yaml"
    if not path.exists():
        path = Path(text).expanduser()
        if path.suffix.lower() not in (".yaml", ".yml") and not path.exists():
            known = scene_names()
            hint = did_you_mean(text, known)
            raise UserError(f"unknown scene '{text}'{hint} (scenes: {', '.join(known)}, or a scene file's path)")
        if path.exists() and not path.is_file():
            raise UserError(f"--scene {text}: not a file")
        if path.exists() and path.stat().st_size > MAX_SCENE_BYTES:
            raise UserError(f"--scene {text}: larger than {MAX_SCENE_BYTES // 1024} KiB: not a scene file")
    document, problems = load_yaml(path, display_path(path))
    if not problems:
        problems = validate_scene(document, display_path(path))
    if problems:
        raise TreeError(problems)
    return plain(document)


MAX_SCENE_BYTES = 256 * 1024


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def transform(rotation: np.ndarray, translation: Any) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


@dataclass
class Robot:
    """The arm's PyBullet body and the link/joint indices the backend needs."""

    body: int
    arm_joints: list[int]
    finger_joints: list[int]
    links: dict[str, int]
    home_rad: np.ndarray


@dataclass
class Terminal:
    """A terminal hole: its name, the nominal pose a tree knows and the true pose.

    Poses: origin at the hole's mouth, x along the hole axis into the block.
    """

    name: str
    nominal: np.ndarray
    true: np.ndarray
    body: int


@dataclass
class WireSlot:
    """A wire on the rack: nominal and true root poses, and the wire itself."""

    name: str
    spec: WireSpec
    nominal_root: np.ndarray
    wire: Wire
    shape: str = "straight"


@dataclass
class Scene:
    name: str
    config: dict[str, Any]
    robot: Robot
    static_bodies: dict[str, int] = field(default_factory=dict)
    wires: dict[str, WireSlot] = field(default_factory=dict)
    terminals: dict[str, Terminal] = field(default_factory=dict)
    rope: Wire | None = None


def _box(client: int, size: Any, center: Any, rgba: Any, mass: float = 0.0) -> int:
    half = [s / 2 for s in size]
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    visual = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    return p.createMultiBody(mass, shape, visual, basePosition=list(center), physicsClientId=client)


def _load_robot(client: int, config: dict[str, Any]) -> Robot:
    body = p.loadURDF(
        str(panda_urdf()),
        useFixedBase=True,
        flags=p.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=client,
    )
    names: dict[str, int] = {}
    joints: dict[str, int] = {}
    for index in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, index, physicsClientId=client)
        joints[info[1].decode()] = index
        names[info[12].decode()] = index
    home = np.array(config.get("robot", {}).get("home_rad", [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785398]))
    arm = [joints[name] for name in PANDA_ARM_JOINTS]
    fingers = [joints[name] for name in PANDA_FINGER_JOINTS]
    for joint, angle in zip(arm, home, strict=True):
        p.resetJointState(body, joint, float(angle), physicsClientId=client)
    for joint in fingers:
        p.resetJointState(body, joint, 0.04, physicsClientId=client)
    return Robot(body, arm, fingers, names, home)


def _wire_spec(entry: dict[str, Any], rack: dict[str, Any]) -> WireSpec:
    from .wire import wire_2mm, wire_3_5mm

    rgba = (*entry["colour"], 1.0)
    maker = wire_3_5mm if entry.get("diameter", 0.002) > 0.0025 else wire_2mm
    return maker(entry["name"], rgba)


def wire_diameters(config: dict[str, Any]) -> dict[str, float]:
    """Each wire's insulation diameter, m, as the scene file names it and the simulated wire
    has it (what a real cell's harness data gives)."""
    rack = config.get("rack", {})
    return {entry["name"]: _wire_spec(entry, rack).diameter_m for entry in config.get("wires", [])}


BLOCK_WALL_M = 0.004  # a terminal block's walls around the hole and its back
# A block's housing face around its mouth: a real block is a solid housing, its face wider than
# the hole's walls (the blocks here stand 30 mm apart on the rail). Without it a ferrule aimed
# 8 mm off the hole passed beside the 13 mm walls into free air, and the robot, feeling
# nothing, took it for inserted (the pull test found it loose).
FACE_HALF_M = 0.012


def _terminal_block(client: int, hole_pose: np.ndarray, hole: float, depth: float, chamfer: float = 0.0) -> int:
    """A terminal block around a square hole: four walls and a back, one static body, and
    the face of its housing around the mouth (``FACE_HALF_M``).

    ``hole_pose``: origin at the mouth, x into the block. ``chamfer``: each wall's edge at
    the mouth is cut at 45° by this much, so the mouth is a funnel (a push-in terminal's
    conductor entry) that turns a ferrule arriving off-centre into the hole. The walls are
    convex hulls (links of the block, fixed), each inset by Bullet's collision margin for a
    hull (1 mm, measured; a link's margin cannot be changed), which rounds it out again to
    the wall's true faces, its edges rounded by 1 mm. The chamfer is not drawn (the walls'
    pictures are boxes): no camera looks into the holes.
    """
    wall, outer = BLOCK_WALL_M, hole + 2 * BLOCK_WALL_M
    half, rim = hole / 2, hole / 2 + wall
    c = min(max(chamfer, 0.0), wall, depth)
    # One wall, hole side towards -v (v the wall's outward normal in the hole plane), as a
    # section in (x, v) extruded across the face: the corner at the mouth cut by the chamfer.
    section = _inset([(0.0, half + c), (c, half), (depth, half), (depth, rim), (0.0, rim)], HULL_MARGIN_M)
    walls = []
    for v, w in ((1, 2), (2, 1)):  # v: the axis of the wall's normal, w: the extrusion axis
        for sign in (1.0, -1.0):
            vertices = []
            for x, along in section:
                for across in (-rim + HULL_MARGIN_M, rim - HULL_MARGIN_M):
                    point = [x, 0.0, 0.0]
                    point[v], point[w] = sign * along, across
                    vertices.append(point)
            walls.append(vertices)
    hulls = [p.createCollisionShape(p.GEOM_MESH, vertices=v, physicsClientId=client) for v in walls]
    boxes = [
        ([depth, wall, outer], [depth / 2, half + wall / 2, 0]),
        ([depth, wall, outer], [depth / 2, -half - wall / 2, 0]),
        ([depth, hole, wall], [depth / 2, 0, half + wall / 2]),
        ([depth, hole, wall], [depth / 2, 0, -half - wall / 2]),
    ]
    # The housing's face: four plates around the walls, flush with the mouth, as deep as a wall.
    span = (FACE_HALF_M - rim) / 2
    plates = [([wall, 2 * FACE_HALF_M, 2 * span], [wall / 2, 0, sign * (rim + span)]) for sign in (1.0, -1.0)]
    plates += [([wall, 2 * span, 2 * rim], [wall / 2, sign * (rim + span), 0]) for sign in (1.0, -1.0)]
    hulls += [
        p.createCollisionShape(
            p.GEOM_BOX, halfExtents=[s / 2 for s in size], collisionFramePosition=offset, physicsClientId=client
        )
        for size, offset in plates
    ]
    boxes += plates  # pictured like the walls
    grey = [0.55, 0.6, 0.65, 1.0]
    pictures = [
        p.createVisualShape(
            p.GEOM_BOX,
            halfExtents=[s / 2 for s in size],
            visualFramePosition=offset,
            rgbaColor=grey,
            physicsClientId=client,
        )
        for size, offset in boxes
    ]
    back_half = [wall / 2, outer / 2, outer / 2]
    back = p.createCollisionShape(
        p.GEOM_BOX, halfExtents=back_half, collisionFramePosition=[depth + wall / 2, 0, 0], physicsClientId=client
    )
    back_picture = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=back_half,
        visualFramePosition=[depth + wall / 2, 0, 0],
        rgbaColor=grey,
        physicsClientId=client,
    )
    from wiring_bt.backend import Pose

    quaternion = Pose.from_matrix(hole_pose).quaternion_xyzw.tolist()
    count = len(hulls)
    body = p.createMultiBody(
        0.0,
        back,
        back_picture,
        basePosition=hole_pose[:3, 3].tolist(),
        baseOrientation=quaternion,
        linkMasses=[0.0] * count,
        linkCollisionShapeIndices=hulls,
        linkVisualShapeIndices=pictures,
        linkPositions=[[0.0, 0.0, 0.0]] * count,
        linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * count,
        linkInertialFramePositions=[[0.0, 0.0, 0.0]] * count,
        linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * count,
        linkParentIndices=[0] * count,
        linkJointTypes=[p.JOINT_FIXED] * count,
        linkJointAxis=[[0.0, 0.0, 1.0]] * count,
        physicsClientId=client,
    )
    return body


HULL_MARGIN_M = 0.001  # Bullet's collision margin around a convex hull (getDynamicsInfo)


def _inset(polygon: list[tuple[float, float]], margin: float) -> list[tuple[float, float]]:
    """A convex polygon (counter-clockwise or clockwise) with every edge moved ``margin``
    inwards: the hull that, grown by the margin, is the polygon again."""
    points = np.array(polygon, dtype=float)
    n = len(points)
    centre = points.mean(axis=0)
    lines = []
    for i in range(n):
        a, b = points[i], points[(i + 1) % n]
        normal = np.array([b[1] - a[1], a[0] - b[0]])
        normal /= np.linalg.norm(normal)
        if normal @ (centre - a) < 0:  # point it inwards
            normal = -normal
        lines.append((normal, float(normal @ a) + margin))
    out = []
    for i in range(n):
        (n1, d1), (n2, d2) = lines[i - 1], lines[i]
        out.append(tuple(np.linalg.solve(np.array([n1, n2]), np.array([d1, d2]))))
    return out


DEFECTIVE_SHARE = 0.35  # of the wires get a bad-crimped ferrule in randomised scenes


@dataclass(frozen=True)
class Appearance:
    """Colours of one randomised scene (the nominal ones when not randomised)."""

    table_rgba: tuple[float, float, float, float] = (0.78, 0.72, 0.62, 1.0)
    rack_rgba: tuple[float, float, float, float] = (0.25, 0.25, 0.28, 1.0)

    @staticmethod
    def draw(rng: np.random.Generator | None) -> Appearance:
        if rng is None:
            return Appearance()
        table = (*rng.uniform(0.25, 0.95, 3), 1.0)
        rack = (*rng.uniform(0.05, 0.6, 3), 1.0)
        return Appearance(table, rack)

    @staticmethod
    def wire_rgba(rng: np.random.Generator) -> tuple[float, float, float, float]:
        # Saturated insulation colours (red, blue, yellow, green, black, white, grey ...).
        if rng.random() < 0.25:
            grey = rng.uniform(0.05, 0.9)
            return (grey, grey, grey, 1.0)
        hue = rng.uniform(0, 6)
        c = np.clip(np.abs(((hue + np.array([0, 4, 2])) % 6) - 3) - 1, 0, 1)
        return (*(0.15 + 0.8 * c), 1.0)


def _colour(client: int, body: int, rgba: Any) -> None:
    p.changeVisualShape(body, -1, rgbaColor=list(rgba), physicsClientId=client)


def _add_clutter(client: int, rng: np.random.Generator, scene: Scene, rack_top_z: float) -> None:
    """Small objects on the table in front of the rack: things that resemble nothing we want."""
    for index in range(int(rng.integers(2, 7))):
        size = rng.uniform(0.005, 0.03, 3)
        size[2] = rng.uniform(0.003, 0.02)
        x, y = rng.uniform(0.30, 0.48), rng.uniform(-0.25, 0.25)
        body = _box(client, size, [x, y, size[2] / 2], (*rng.uniform(0, 1, 3), 1.0))
        p.resetBasePositionAndOrientation(
            body,
            [x, y, size[2] / 2],
            p.getQuaternionFromEuler([0, 0, rng.uniform(0, math.pi)]),
            physicsClientId=client,
        )
        scene.static_bodies[f"clutter{index}"] = body


def _perturb(rng: np.random.Generator, pose: np.ndarray, mm: float, deg: float) -> np.ndarray:
    """A pose moved by up to ``mm`` in the plane ⟂ to its x axis and turned by up to ``deg``."""
    offset = rng.uniform(-1, 1, 3) * mm / 1000
    offset[0] = 0.0
    angle = math.radians(rng.uniform(-deg, deg))
    moved = pose.copy()
    moved[:3, 3] = pose[:3, 3] + pose[:3, :3] @ offset
    moved[:3, :3] = pose[:3, :3] @ rot_z(angle)
    return moved


def _robot_on_table(client: int, config: dict[str, Any]) -> Scene:
    """What every scene has: the arm and the table (its top at z = 0)."""
    scene = Scene(name=config["name"], config=config, robot=_load_robot(client, config))
    table = config["table"]["size"]
    scene.static_bodies["table"] = _box(client, table, [0.35, 0.0, -table[2] / 2], [0.78, 0.72, 0.62, 1.0])
    return scene


# The cell's real uncertainty, drawn by the seed unless the scene says ``randomize: false``
# (rack: where a dedicated machine left each wire; the ranges the detector is trained on).
PLACEMENT = {"along_mm": 10.0, "across_mm": 8.0, "yaw_deg": 3.0, "set_deg": 3.0}


@dataclass(frozen=True)
class Draw:
    """What a scene draws from its seed.

    placement: the world's uncertainty (wire places and free-end sets, terminal poses,
        the light), on by default; off (``randomize: false``) for the nominal cell.
    appearance: domain randomisation for self-labelled training data (thesis §3.3.3):
        colours of the table, rack and wires, clutter, bad-crimped ferrules.
    """

    placement: bool = True
    appearance: bool = False


def build_switchgear(
    client: int, config: dict[str, Any], rng: np.random.Generator, effects: FaultEffects, draw: Draw
) -> Scene:
    # The placement draws from its own stream, first, so turning appearance on or off does
    # not move anything.
    place_rng = np.random.default_rng(rng.integers(2**63))
    scene = _robot_on_table(client, config)
    rack = config["rack"]
    scene.static_bodies["rack"] = _box(client, rack["size"], rack["center"], [0.25, 0.25, 0.28, 1.0])
    front_x = rack["center"][0] - rack["size"][0] / 2
    top_z = rack["center"][2] + rack["size"][2] / 2
    appearance = Appearance.draw(rng if draw.appearance else None)
    _colour(client, scene.static_bodies["table"], appearance.table_rgba)
    _colour(client, scene.static_bodies["rack"], appearance.rack_rgba)
    if draw.appearance:
        _add_clutter(client, rng, scene, top_z)
    spread = {**PLACEMENT, **rack.get("uncertainty", {})}
    entries = config["wires"]
    for index, entry in enumerate(entries):
        spec = _wire_spec(entry, rack)
        if draw.appearance:
            spec = replace(spec, rgba=appearance.wire_rgba(rng))
            if rng.random() < DEFECTIVE_SHARE:
                spec = bad_crimped(spec)
        elif entry.get("ferrule") == "bad":
            spec = bad_crimped(spec)
        y = (index - (len(entries) - 1) / 2) * rack["pitch"]
        # The wire points at the robot (-x): its tip `overhang` past the rack's front edge.
        root_x = front_x - rack["overhang"] + spec.length_m
        nominal = transform(rot_z(math.pi), [root_x, y, top_z + spec.radius_m])
        true = nominal.copy()
        along, across, yaw, bend, lift = place_rng.uniform(-1, 1, 5)
        if draw.placement:  # where a dedicated machine left it: within a few mm and degrees
            true[:3, 3] += [along * spread["along_mm"] / 1000, across * spread["across_mm"] / 1000, 0.0]
            true[:3, :3] = true[:3, :3] @ rot_z(math.radians(yaw * spread["yaw_deg"]))
        true = effects.wire_root(spec.name, true)
        shape, bend_rad = effects.wire_shape(spec.name)
        rest = shape_rest_angles(spec, shape, bend_rad)
        if draw.placement and shape == "straight":
            # A mild natural set: the free end curves by a few degrees in the table's plane
            # and less out of it (a real wire off its reel is never quite straight).
            rest = natural_set(spec, math.radians(bend * spread["set_deg"]), math.radians(lift * spread["set_deg"] / 3))
        wire = Wire(client, spec, true, rest)
        scene.wires[spec.name] = WireSlot(spec.name, spec, nominal, wire, shape)

    rail = config["din_rail"]
    unc = rail["uncertainty"] if draw.placement else {"mm": 0.0, "deg": 0.0}
    first = np.array(rail["first_hole"], dtype=float)
    # The hole axis (x, into the block) points along axis_deg; the blocks stand in a row
    # along row_deg (headings about the vertical).
    axis = rot_z(math.radians(rail.get("axis_deg", 90.0)))
    row = rot_z(math.radians(rail.get("row_deg", 0.0)))[:, 0]
    for block in range(rail["blocks"]):
        name = f"{rail['name']}.{block + 1}"
        nominal = transform(axis, first + row * block * rail["pitch"])
        nominal[:3, 3] += effects.terminal_out_of_reach(name)
        true = effects.terminal_pose(name, _perturb(place_rng, nominal, unc["mm"], unc["deg"]), rot_z)
        body = _terminal_block(client, true, rail["hole_size"], rail["hole_depth"], rail.get("chamfer", 0.0))
        scene.terminals[name] = Terminal(name, nominal, true, body)
    return scene


def _texture_image(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    """A procedural table-top texture (BGR uint8): wood grain, blotches, tiles or weave,
    in random colours and scales (domain randomisation for the rope's segmenter, and the
    run-time table: a real bench is never a uniform colour)."""
    import cv2

    kind = rng.integers(4)
    u, v = np.meshgrid(np.arange(size), np.arange(size))
    base, other = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
    if kind == 0:  # wood grain
        noise = cv2.resize(rng.uniform(0, 1, (8, 8)), (size, size), interpolation=cv2.INTER_CUBIC)
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (v / rng.uniform(8, 40) + 3 * noise))
    elif kind == 1:  # blotches
        cells = int(rng.integers(4, 32))
        t = cv2.resize(rng.uniform(0, 1, (cells, cells)), (size, size), interpolation=cv2.INTER_CUBIC)
    elif kind == 2:  # tiles
        pitch = int(rng.integers(16, 96))
        t = (((u // pitch) + (v // pitch)) % 2).astype(float)
        t = np.where((u % pitch < 2) | (v % pitch < 2), 0.5, t)
    else:  # weave
        pitch = rng.uniform(3, 10)
        t = 0.5 + 0.25 * (np.sin(2 * np.pi * u / pitch) + np.sin(2 * np.pi * v / pitch))
    t = np.clip(t + rng.normal(0, 0.05, t.shape), 0, 1)[..., None]
    return (base * (1 - t) + other * t).astype(np.uint8)


def _dress_table(client: int, rng: np.random.Generator, scene: Scene) -> None:
    """Texture the table and lay flat clutter on it: paper, labels, strips of tape, drawn
    into the texture (as flat as they are; separate thin bodies were drawn over the rope by
    the TinyRenderer whatever their height, measured)."""
    import os
    import tempfile

    import cv2

    top = _texture_image(rng)  # 512 texels over the table's 1.2 m: 2.3 mm each
    size = top.shape[0]
    for _ in range(int(rng.integers(8, 24))):
        if rng.random() < 0.4:  # tape, 5-14 mm wide: long and thin, like the rope but flat
            extent = (rng.uniform(0.1, 0.35) * size, rng.uniform(0.004, 0.012) * size)
        else:  # paper, labels
            extent = (rng.uniform(0.03, 0.15) * size, rng.uniform(0.03, 0.1) * size)
        box = cv2.boxPoints(((rng.uniform(0, size), rng.uniform(0, size)), extent, rng.uniform(0, 180)))
        cv2.fillPoly(top, [box.astype(np.int32)], [int(c) for c in rng.uniform(0, 255, 3)])
    # A PyBullet box maps its top face onto the last quarter of the texture in u and in v
    # (measured: a texture coding each texel's (u, v) in its colour, seen by the top camera).
    image = np.tile(top, (4, 4, 1))
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "table.png")
        cv2.imwrite(path, image)
        texture = p.loadTexture(path, physicsClientId=client)
    p.changeVisualShape(
        scene.static_bodies["table"], -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=client
    )


def rope_spec(config: dict[str, Any]) -> WireSpec:
    """The reshape rope (thesis ch. 5): soft, elastic, self-colliding.

    shared/notes/rope-measurements.md: the wire's 2e-3 N·m cap made a stiff wire (a lift
    raised it all in two straight arms; a dropped shape stood 4 mm high); 2e-4 N·m with
    inertia ×10 drapes as a rope, keeps a dropped shape, and neither explodes (×1 did) nor
    creeps (×1000 with a lower cap did). No plastic set: its rest shape stays straight, and
    the table's friction holds whatever shape it is dropped in.

    Corner cut: a finger coming down on the rope presses it into the table (a 0.5 g segment
    squeezed between a finger the arm drives and the static table is more than 50 solver
    iterations resolve: it sank its whole 5 mm at 4 N at the wrist, under the contact
    monitor's limit). Tried and left: a contact stiffness on the rope's links (1e5-1e7 N/m)
    stopped such a finger as a collision, but let the pads squeeze a grasped rope out (world
    7000013's first grasp: the fingers closed to 0.6 mm and flung it) and, at 1e7, stopped
    six steps of two benchmark episodes by the contact monitor (two lowering the held rope
    onto the table, two coming down on it, two going over a grasp). tests/test_rope.py
    holds the consequence: the step closes on nothing, and the rope ends on the table near
    where it lay.
    """
    return WireSpec(
        name="rope",
        diameter_m=config["diameter"],
        segments=config["segments"],
        segment_length_m=config["segment_length"],
        ferrule_length_m=0.005,
        ferrule_diameter_m=config["diameter"],
        rgba=(*config["colour"], 1.0),
        mass_per_m_kg=0.02,
        yield_moment_nm=2e-4,
        inertia_scale=10.0,
        plastic=False,
        self_collision=True,
    )


def rope_start_angles(spec: WireSpec, rng: np.random.Generator | None) -> np.ndarray:
    """Joint angles (2 per node) of a start shape: a smooth random curve in the table's
    plane (two sine modes along the rope, up to ~200° of total turn), straight if no rng."""
    joints = spec.segments - 1
    angles = np.zeros((joints, 2))
    if rng is not None:
        s = (np.arange(joints) + 0.5) / joints
        curvature = rng.uniform(-1, 1) * 0.12 + rng.uniform(-1, 1) * 0.18 * np.sin(math.pi * s * rng.choice([1, 2]))
        angles[:, 0] = curvature
    return angles.ravel()


def build_reshape(
    client: int, config: dict[str, Any], rng: np.random.Generator, effects: FaultEffects, draw: Draw
) -> Scene:
    place_rng = np.random.default_rng(rng.integers(2**63))
    scene = _robot_on_table(client, config)
    rope = config["rope"]
    spec = rope_spec(rope)
    if draw.appearance:  # the rope's colour varies a little between training scenes
        spec = replace(spec, rgba=(*np.clip(np.array(spec.rgba[:3]) + rng.uniform(-0.12, 0.12, 3), 0, 1), 1.0))
    start = np.array(rope["start"], dtype=float) + np.array([0.0, 0.0, spec.radius_m + 0.0005])
    heading = math.radians(rope["direction_deg"] + (place_rng.uniform(-10, 10) if draw.placement else 0.0))
    angles = rope_start_angles(spec, place_rng if draw.placement else None)
    if effects.rope_tangled():
        # A loop: the rope turns ~400° within its length and crosses itself; each turn
        # lifted slightly so that the crossing starts resolved (self-collision keeps it so).
        angles = np.zeros(2 * (spec.segments - 1))
        angles[0::2] = math.radians(400) / (spec.segments - 1)
        angles[1::2] = -0.01
    scene.rope = Wire(client, spec, transform(rot_z(heading), start), rest_angles=np.zeros_like(angles))
    scene.rope.set_shape(angles)
    if draw.placement:
        # Wherever its shape took it, the rope lies where the arm reaches it straight down
        # and the top camera sees it (`rope.workspace`: x0, x1, y0, y1): its bounding box
        # centred there, then moved at random within what is left.
        x0, x1, y0, y1 = rope.get("workspace", (0.30, 0.62, -0.30, 0.30))
        points = scene.rope.centreline()[:, :2]
        low, high = points.min(axis=0), points.max(axis=0)
        room = np.maximum(np.array([x1 - x0, y1 - y0]) / 2 - (high - low) / 2, 0.0)
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2]) + place_rng.uniform(-1, 1, 2) * room
        pose = scene.rope.root_pose()
        pose[:2, 3] += centre - (low + high) / 2
        scene.rope.place(pose)
    if draw.placement or draw.appearance:
        _dress_table(client, rng, scene)
    return scene


BUILDERS = {"switchgear": build_switchgear, "reshape": build_reshape}


def build_scene(client: int, config: dict[str, Any], seed: int, effects: FaultEffects, draw: Draw) -> Scene:
    """Build the scene ``config`` (a loaded scene file) into PyBullet client ``client``,
    drawn by ``seed`` as ``draw`` says; ``effects`` shapes it by the scene-time faults."""
    builder = BUILDERS.get(config.get("kind", config["name"]))
    if builder is None:
        raise UserError(f"scene '{config['name']}': no builder for it (kinds: {', '.join(BUILDERS)})")
    return builder(client, config, np.random.default_rng(seed), effects, draw)
