"""A grasp-hold rig: slip onset of a held wire under a slowly ramped load, against
Coulomb friction of the pad/wire pair (benchmarks/grasp_hold.py, tests/test_sim.py).

The load goes on the wire links under the pads, each its share at its contacts' centroid
(no spurious moment): along the wire, across it in the pads' plane, or a twist about the
pad normal. Slip onset: the wire moves 0.5 mm in the pads or turns 1° about their normal.
The prediction is Coulomb at the normal force the pads really measure, N (both pads): μ·N
in translation, μ·N·a/2 in torsion (a line contact of half length a = 8 mm, uniformly
loaded: each pad's μ·F·a/2). Gravity's share along the load counts in it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pybullet as p

from .backend import PyBulletBackend
from .grasp import PAD_WIRE_FRICTION, pad_wire_contacts
from .harness import World
from .poses import link_com_pose

PAD_HALF_LENGTH_M = 0.008  # the wire lies under the whole 16 mm pad
SLIP_M, TURN_DEG = 0.0005, 1.0
RAMP_S = 2.5  # the load reaches the prediction in this much robot time
MAX_RATIO = 3.0


class Loaded(PyBulletBackend):
    """The backend with a load applied at every physics sub-step."""

    load = None

    def _apply_slip(self) -> None:
        super()._apply_slip()
        if self.load is not None:
            self.load(self)


@dataclass
class Case:
    wire: str
    grip_n: float
    direction: str
    normal_n: float
    predicted: float
    onset: float | None

    @property
    def ratio(self) -> float | None:
        return None if self.onset is None else self.onset / self.predicted

    def row(self) -> str:
        unit = "N·m" if self.direction == "twist" else "N"
        shown = f"{self.onset:.4g}" if self.onset is not None else f"> {MAX_RATIO:g}x"
        ratio = f"{self.ratio:.2f}" if self.ratio is not None else "-"
        return (
            f"{self.wire:4} {self.grip_n:4.1f} {self.direction:6} {self.normal_n:6.2f} "
            f"{self.predicted:9.4g} {shown:>9} {ratio:>6}  {unit}"
        )


def _contacts(backend: PyBulletBackend, body: int) -> list[tuple]:
    c, robot = backend.client, backend.robot.body
    return pad_wire_contacts(c, robot, backend.pad_link, body) + pad_wire_contacts(
        c, robot, backend.right_pad_link, body
    )


def _turn_deg(rotation: np.ndarray, axis: np.ndarray) -> float:
    w = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    sine = np.linalg.norm(w) / 2
    if sine < 1e-12:
        return 0.0
    angle = math.atan2(sine, (np.trace(rotation) - 1) / 2)
    return math.degrees(angle * float((w / (2 * sine)) @ axis))


def ramp(world: World, name: str, direction: str) -> tuple[float, float, float | None]:
    """(N, predicted, onset) of one slow ramp from the grasp as it stands."""
    backend: Loaded = world.backend
    c = backend.client
    wire = world.wire(name)
    world.wait(0.2)
    normals = []
    for _ in range(10):
        world.tick()
        normals.append(sum(x[9] for x in _contacts(backend, wire.body)))
    normal = float(np.mean(normals))
    contacts = _contacts(backend, wire.body)
    loads: dict[int, float] = {}
    for x in contacts:
        loads[x[4]] = loads.get(x[4], 0.0) + x[9]
    total = sum(loads.values())
    # Each loaded link takes its share at its contacts' centroid (no spurious moment).
    parts = []
    for link, load in loads.items():
        centroid = sum(np.array(x[6]) * x[9] for x in contacts if x[4] == link) / load
        frame = link_com_pose(c, wire.body, link)
        parts.append((link, load / total, (np.linalg.inv(frame) @ np.r_[centroid, 1])[:3]))
    pad = backend.link_pose("tactile_pad")
    axis = {"along": pad[:3, 0], "across": pad[:3, 2], "twist": pad[:3, 1]}[direction]
    mu_n = PAD_WIRE_FRICTION * normal
    predicted = mu_n * PAD_HALF_LENGTH_M / 2 if direction == "twist" else mu_n
    centre = pad[:3, 3] - pad[:3, 1] * wire.spec.radius_m
    gravity = 0.0  # gravity's force (or torque about the pad centre) along the axis
    for link in wire.link_ids():
        mass = p.getDynamicsInfo(wire.body, link, physicsClientId=c)[0]
        weight = np.array([0.0, 0.0, -9.81 * mass])
        com = link_com_pose(c, wire.body, link)[:3, 3]
        gravity += float((np.cross(com - centre, weight) if direction == "twist" else weight) @ axis)
    sign = 1.0 if gravity >= 0 else -1.0
    main = max(loads, key=loads.get)
    reference = np.linalg.inv(pad) @ link_com_pose(c, wire.body, main)
    state = {"load": 0.0}

    def load(b: Loaded) -> None:
        state["load"] += predicted / RAMP_S * b.time_step_s
        amount = state["load"] * sign
        for link, share, point in parts:
            if direction == "twist":
                p.applyExternalTorque(
                    wire.body, link, (axis * amount * share).tolist(), p.WORLD_FRAME, physicsClientId=c
                )
            else:
                at = (link_com_pose(c, wire.body, link) @ np.r_[point, 1])[:3]
                p.applyExternalForce(
                    wire.body, link, (axis * amount * share).tolist(), at.tolist(), p.WORLD_FRAME, physicsClientId=c
                )

    backend.load = load
    onset = None
    try:
        for _ in range(int(MAX_RATIO * RAMP_S / world.period_s)):
            world.tick()
            now = np.linalg.inv(backend.link_pose("tactile_pad")) @ link_com_pose(c, wire.body, main)
            moved = now[:3, 3] - reference[:3, 3]
            turn = _turn_deg(now[:3, :3] @ reference[:3, :3].T, np.array([0.0, 1.0, 0.0]))
            if math.hypot(moved[0], moved[2]) > SLIP_M or abs(turn) > TURN_DEG:
                onset = state["load"] + abs(gravity)
                break
    finally:
        backend.load = None
    return normal, predicted, onset


def measure(
    wires: list[str],
    grips: list[float],
    seed: int = 0,
    directions: tuple[str, ...] = ("along", "across", "twist"),
    progress: Callable[[Case], None] | None = None,
) -> list[Case]:
    """Pick each wire at each grip (lifted 10 cm) and ramp each load from that same state."""
    cases = []
    for name in wires:
        for grip in grips:
            world = World(seed=seed, backend_class=Loaded)
            try:
                world.pick(name, force_n=grip, lift_m=0.10)
                world.wait(0.3)
                if world.backend.grasped_wire != name:
                    raise SystemExit(f"the pick of {name} at {grip} N failed: nothing to load")
                wire = world.wire(name)
                saved, rest = p.saveState(physicsClientId=world.backend.client), wire.rest.copy()
                for direction in directions:
                    p.restoreState(saved, physicsClientId=world.backend.client)
                    wire.set_rest_shape(rest, reset=False)  # the saved state has the joints
                    normal, predicted, onset = ramp(world, name, direction)
                    cases.append(Case(name, grip, direction, normal, predicted, onset))
                    case = cases[-1]
                    if progress:
                        progress(case)
            finally:
                world.close()
    return cases
