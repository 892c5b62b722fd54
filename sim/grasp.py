"""The grasp: what the fingers hold, held by friction alone.

A wire between the pads is held by the pads' contact friction and nothing else: Coulomb
friction of the pad/wire pair (μ = pad 1.0 × wire 0.8) at the normal force the fingers
really press with, in translation and in torsion (benchmarks/grasp_hold.py measures slip
onset against μ·N and μ·N·a/2). Two settings make PyBullet's contacts honest here:

- friction anchors on both pads, so a load below the limit sticks instead of creeping
  (velocity-only friction let a lifted wire turn 34° in its grasp);
- torsion from Bullet's spinning friction, calibrated (``PAD_SPINNING_FRICTION``): a wire
  on a flat pad is a line contact, whose torsional limit μ·F·a/2 (a: half the length under
  the pad, 8 mm) Bullet's 1–6 contact points per pad cannot give by their lateral friction
  alone (0.2–0.6 of it, the wire creeping round at 0.2°/s), while the URDF's spinning
  friction of 0.3 held 8× too much.

Corner cut, said here and in the README: the torsional hold is a calibration over a few
contact points, not a patch integral: measured 0.75–1.46 of μ·N·a/2 (median 0.97) over W1
and W2 at 2, 3 and 5 N.

:class:`Grasp` is the record of a held wire (which wire, which link, where it sat in the
pad when the fingers stopped); there is no constraint, no "grasp aid". ``grasp_slip`` is a
snag: while the arm carries the wire, the wire's trailing length catches and pulls along
its axis with more than friction holds, until it has slid the fault's distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p

from wiring_bt.faults import Fault

from .poses import link_com_pose

PAD_WIRE_FRICTION = 0.8  # μ of the pad/wire pair: pad 1.0 × wire 0.8 (PyBullet multiplies them)
SNAG_OVER_FRICTION = 1.5  # a snag pulls at most this many times what friction holds
SNAG_SLIDE_M_S = 0.01  # ... so that the wire slides through the pads at about this speed
SNAG_GAIN = 0.2
SNAG_MIN_SPEED_M_S = 0.01  # it catches only while the arm carries the wire (the hand moves)


@dataclass
class Grasp:
    """A wire held between the pads since ``since_s``."""

    wire: str
    link: int  # the wire link bearing most of the tactile pad's load
    since_s: float
    link_in_pad: np.ndarray  # (4, 4) that link's centre-of-mass pose in the pad frame, at the grasp
    slip_fault: Fault | None = None  # grasp_slip acting on this grasp
    slip_m: float = 0.0  # how far it is to slide
    slid_m: float = 0.0  # how far it has slid (along the wire, in the pad)

    def sliding(self) -> bool:
        return self.slip_fault is not None and self.slid_m < self.slip_m


def pad_wire_contacts(client: int, robot: int, pad_link: int, wire_body: int) -> list[tuple[Any, ...]]:
    return [
        c for c in p.getContactPoints(bodyA=robot, linkIndexA=pad_link, physicsClientId=client) if c[2] == wire_body
    ]


# Torsional friction of one contact point, in metres: Bullet resists a point's spin with up
# to (pad spin × wire μ + wire spin × pad μ) × N. The pads' 0.0025 with the wire's μ 0.8
# (wire spin 0) gives 0.002 m × N; with the points' own lateral friction that makes the
# line contact's μ·N·a/2 (benchmarks/grasp_hold.py: median 0.97 of it, W1 and W2 at 2-5 N).
# The URDF's 0.3 held 8× too much.
PAD_SPINNING_FRICTION = 0.0025


def friction_n(contact: tuple[Any, ...]) -> np.ndarray:
    """A PyBullet contact point's friction on its body A (a pad), world frame, N: along each
    lateral friction direction times its force."""
    return np.array(contact[11]) * contact[10] + np.array(contact[13]) * contact[12]


def set_pad_friction(client: int, robot: int, pads: list[int]) -> None:
    """Friction anchors on and the calibrated spinning friction, on each pad."""
    for pad in pads:
        p.changeDynamics(robot, pad, spinningFriction=PAD_SPINNING_FRICTION, frictionAnchor=1, physicsClientId=client)


def held_link(contacts: list[tuple[Any, ...]]) -> int:
    """The wire link bearing most of a pad's normal load."""
    loads: dict[int, float] = {}
    for contact in contacts:
        loads[contact[4]] = loads.get(contact[4], 0.0) + contact[9]
    return max(loads, key=loads.get)


def apply_snag(
    client: int, grasp: Grasp, wire: Any, pad: np.ndarray, pad_velocity: np.ndarray, normal_n: float, acting: bool
) -> None:
    """One physics sub-step of ``grasp_slip``: while it acts (``acting``: the arm carries the
    wire, or, ``during=insertion``, pushes it in), the wire's trailing length catches and
    pulls it along its axis towards the root, just past what friction holds, so that it
    slides through the pads at about SNAG_SLIDE_M_S; update how far it slid."""
    link_in_pad = np.linalg.inv(pad) @ link_com_pose(client, wire.body, grasp.link)
    grasp.slid_m = float(abs(link_in_pad[0, 3] - grasp.link_in_pad[0, 3]))  # pad x: along the wire
    if not grasp.sliding() or not acting:
        return
    com = link_com_pose(client, wire.body, grasp.link)
    to_root = -com[:3, 0]  # the wire's links point from the root to the tip
    state = p.getLinkState(wire.body, grasp.link, computeLinkVelocity=True, physicsClientId=client)
    sliding = float((np.array(state[6]) - pad_velocity) @ to_root)
    # Friction's limit, and a little more or less to keep the slide near its speed.
    share = 1.0 + SNAG_GAIN * (SNAG_SLIDE_M_S - sliding) / SNAG_SLIDE_M_S
    pull = float(np.clip(share, 0.5, SNAG_OVER_FRICTION)) * PAD_WIRE_FRICTION * normal_n
    p.applyExternalForce(
        wire.body, grasp.link, (to_root * pull).tolist(), com[:3, 3].tolist(), p.WORLD_FRAME, physicsClientId=client
    )
