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
import yaml

from wiring_bt.errors import UserError, did_you_mean
from wiring_bt.faults import FaultPlan
from wiring_bt.robot import PANDA_ARM_JOINTS, PANDA_FINGER_JOINTS, panda_urdf

from .wire import Wire, WireSpec, bad_crimped, shape_rest_angles

SCENES_DIR = Path(__file__).resolve().parent / "scenes"


def scene_names() -> list[str]:
    return sorted(path.stem for path in SCENES_DIR.glob("*.yaml"))


def load_scene_file(name: str) -> dict[str, Any]:
    """The preset called ``name``.

    Raises:
        UserError: no such scene (the message lists them).
    """
    path = SCENES_DIR / f"{name}.yaml"
    if not path.exists():
        known = scene_names()
        raise UserError(f"unknown scene '{name}'{did_you_mean(name, known)} (scenes: {', '.join(known)})")
    return yaml.safe_load(path.read_text(encoding="utf-8"))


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


def _terminal_block(client: int, hole_pose: np.ndarray, hole: float, depth: float) -> int:
    """A terminal block around a square hole: four walls and a back, one static body.

    ``hole_pose``: origin at the mouth, x into the block.
    """
    wall, outer = 0.004, hole + 2 * 0.004
    shapes, positions = [], []
    half = hole / 2 + wall / 2
    for size, offset in (
        ([depth, wall, outer], [depth / 2, half, 0]),
        ([depth, wall, outer], [depth / 2, -half, 0]),
        ([depth, hole, wall], [depth / 2, 0, half]),
        ([depth, hole, wall], [depth / 2, 0, -half]),
        ([wall, outer, outer], [depth + wall / 2, 0, 0]),
    ):
        shapes.append(size)
        positions.append(offset)
    collision = p.createCollisionShapeArray(
        [p.GEOM_BOX] * len(shapes),
        halfExtents=[[s / 2 for s in size] for size in shapes],
        collisionFramePositions=positions,
        physicsClientId=client,
    )
    visual = p.createVisualShapeArray(
        [p.GEOM_BOX] * len(shapes),
        halfExtents=[[s / 2 for s in size] for size in shapes],
        visualFramePositions=positions,
        rgbaColors=[[0.55, 0.6, 0.65, 1.0]] * len(shapes),
        physicsClientId=client,
    )
    from wiring_bt.backend import Pose

    quaternion = Pose.from_matrix(hole_pose).quaternion_xyzw.tolist()
    return p.createMultiBody(
        0.0,
        collision,
        visual,
        basePosition=hole_pose[:3, 3].tolist(),
        baseOrientation=quaternion,
        physicsClientId=client,
    )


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


def build_switchgear(
    client: int,
    config: dict[str, Any],
    rng: np.random.Generator,
    faults: FaultPlan,
    fault_rng: np.random.Generator,
    randomize: bool = False,
) -> Scene:
    scene = _robot_on_table(client, config)
    rack = config["rack"]
    scene.static_bodies["rack"] = _box(client, rack["size"], rack["center"], [0.25, 0.25, 0.28, 1.0])
    front_x = rack["center"][0] - rack["size"][0] / 2
    top_z = rack["center"][2] + rack["size"][2] / 2
    appearance = Appearance.draw(rng if randomize else None)
    _colour(client, scene.static_bodies["table"], appearance.table_rgba)
    _colour(client, scene.static_bodies["rack"], appearance.rack_rgba)
    if randomize:
        _add_clutter(client, rng, scene, top_z)
    entries = config["wires"]
    for index, entry in enumerate(entries):
        spec = _wire_spec(entry, rack)
        if randomize:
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
        if randomize:  # where a dedicated machine left it: within a few mm and degrees
            true[:3, 3] += [rng.uniform(-0.01, 0.01), rng.uniform(-0.008, 0.008), 0.0]
            true[:3, :3] = true[:3, :3] @ rot_z(math.radians(rng.uniform(-3, 3)))
        for fault in faults.active("terminal_displaced", wire=spec.name):
            mm = fault.get("mm", 15.0)
            direction = fault_rng.uniform(0, 2 * math.pi)
            true[:3, 3] += np.array([math.cos(direction) * 0.3, math.sin(direction), 0.0]) * mm / 1000
        for fault in faults.active("unreachable_target", wire=spec.name):
            if fault.get("target", "wire") == "wire":
                true[:3, 3] += np.array([0.9, 0.0, 0.0])  # beyond the Panda's 0.855 m reach
        shape = "straight"
        for fault in faults.active("wire_bent", wire=spec.name):
            shape = fault.get("shape", "c1")
        rest = shape_rest_angles(spec, shape)
        wire = Wire(client, spec, true, rest)
        scene.wires[spec.name] = WireSlot(spec.name, spec, nominal, wire, shape)

    rail = config["din_rail"]
    unc = rail["uncertainty"]
    first = np.array(rail["first_hole"], dtype=float)
    for block in range(rail["blocks"]):
        name = f"{rail['name']}.{block + 1}"
        # Hole axis (x) along +y: the wire goes in moving away from the rack.
        nominal = transform(rot_z(math.pi / 2), first + np.array([block * rail["pitch"], 0.0, 0.0]))
        true = _perturb(rng, nominal, unc["mm"], unc["deg"])
        for fault in faults.active("hole_misaligned"):
            if fault.get("terminal") in (None, name):
                extra_mm, extra_deg = fault.get("mm", 2.0), fault.get("deg", 0.0)
                true[:3, 3] += true[:3, :3] @ np.array([0.0, extra_mm / 1000, 0.0])
                true[:3, :3] = true[:3, :3] @ rot_z(math.radians(extra_deg))
        for fault in faults.active("unreachable_target"):
            if fault.get("target") == "terminal":
                true[:3, 3] += np.array([0.0, 0.9, 0.0])
        body = _terminal_block(client, true, rail["hole_size"], rail["hole_depth"])
        scene.terminals[name] = Terminal(name, nominal, true, body)
    return scene


def build_reshape(
    client: int,
    config: dict[str, Any],
    rng: np.random.Generator,
    faults: FaultPlan,
    fault_rng: np.random.Generator,
    randomize: bool = False,
) -> Scene:
    scene = _robot_on_table(client, config)
    rope = config["rope"]
    spec = WireSpec(
        name="rope",
        diameter_m=rope["diameter"],
        segments=rope["segments"],
        segment_length_m=rope["segment_length"],
        ferrule_length_m=0.005,
        ferrule_diameter_m=rope["diameter"],
        rgba=(*rope["colour"], 1.0),
        mass_per_m_kg=0.02,
        yield_moment_nm=0.002,
    )
    start = np.array(rope["start"], dtype=float) + np.array([0.0, 0.0, spec.radius_m + 0.0005])
    heading = math.radians(rope["direction_deg"] + rng.uniform(-5, 5))
    rest = np.zeros(2 * (spec.segments - 1))
    if faults.active("rope_tangle"):
        # A loop: the rope turns ~400° within its length and crosses itself; lift each turn
        # slightly so that the crossing starts resolved instead of interpenetrating.
        rest[0::2] = math.radians(400) / (spec.segments - 1)
        rest[1::2] = -0.01
    scene.rope = Wire(client, spec, transform(rot_z(heading), start), rest)
    return scene


BUILDERS = {"switchgear": build_switchgear, "reshape": build_reshape}


def build_scene(client: int, name: str, seed: int, faults: FaultPlan, randomize: bool = False) -> Scene:
    """Build the preset ``name`` into PyBullet client ``client``, randomised by ``seed``.

    With ``randomize`` (domain randomisation for self-labelled training data, thesis §2.5.1
    and §3.3.3): colours of the table, rack and wires, clutter beside the rack, defective
    ferrules on some wires, and the wires' places within a few millimetres.
    """
    config = load_scene_file(name)
    builder = BUILDERS.get(config.get("kind", name))
    if builder is None:
        raise UserError(f"scene '{name}': no builder for it (kinds: {', '.join(BUILDERS)})")
    # The world's randomisation and the faults' draw from separate streams, so injecting a
    # fault moves only what the fault names.
    rng = np.random.default_rng(seed)
    fault_rng = np.random.default_rng([seed, 0xFA17])
    return builder(client, config, rng, faults, fault_rng, randomize)
