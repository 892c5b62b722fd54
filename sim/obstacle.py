"""``--inject collision``: a hand reaching into the cell, into the arm's path (DESIGN §8).

A real body, not a flag: a static box the size of a hand (8 × 8 × 8 cm) that the arm
really hits. It appears once per connection (once per try with ``attempt=``; once per run on
the reshape scene, whose fingers carry the rope) in the phase
the fault names: ``transport`` while the fingers hold a wire, ``approach`` while the hand moves to a
wire it has not grasped yet, ``retreat`` while it moves away from one it let go. Once the
hand has travelled :data:`TRIGGER_M` in that phase, the box is put where the hand will be
:data:`AHEAD_S` later if it keeps its velocity and acceleration (its path extrapolated,
never read from the plan: the world does not know the plan), pushed on along the way it
moves until it clears the robot by :data:`CLEAR_M` and overlaps nothing else (the first
part of the arm in the way hits it: lifting, the forearm above the hand). It withdraws (the body is removed)
once the arm has been hit and then stood still for :data:`WITHDRAW_AFTER_S` (backed off);
with ``stay=yes`` it stays until the tree moves on to another connection. A hand
the arm went past without touching reaches in again (:data:`MAX_TRIES`), and each miss is
in the fault log.

Corner cut: a hand is soft and moves; this one is a rigid box and still (the harder case for
the arm: the contact force rises within a tick).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from wiring_bt.faults import Fault, Scope

HALF_M = 0.04  # the box's half size
TRIGGER_M = 0.03  # the hand has travelled this far in the phase ...
MIN_SPEED_M_S = 0.02  # ... and moves at least this fast: the box appears
AHEAD_S = 0.35  # where the hand will be this long after, extrapolated
CLEAR_M = 0.01  # never made overlapping the robot: pushed along until this far from it,
MARCH_M, MARCH_STEPS = 0.005, 200  # in steps of 5 mm, up to 1 m (lifting, the arm is above the hand)
WITHDRAW_AFTER_S = 0.5  # hit, then the arm at rest this long: the hand withdraws
REST_RAD_S = 0.01
MISS_AFTER_S = 2.0  # not touched this long after it appeared: the arm went past it ...
MAX_TRIES = 3  # ... and the hand reaches in again, up to this many times per scope


@dataclass
class Obstacle:
    """One ``collision`` fault's obstacle in one world."""

    fault: Fault
    client: int
    robot: int
    body: int | None = None
    scope: Scope | None = None  # where it appeared (once per scope)
    travelled_m: float = 0.0
    last_tcp: np.ndarray | None = None
    touched_s: float | None = None  # last contact with the robot
    peak_n: float = 0.0
    hits: int = 0
    placed_s: float = 0.0
    rest_since: float | None = None  # the arm at rest since, after a hit
    tries: int = 0  # placements in this scope (a hand that missed reaches in again)
    done_scopes: set[tuple[str | None, int | None]] = field(default_factory=set)

    def _key(self, scope: Scope) -> tuple[str | None, int | None]:
        """Once per wire, or per wire and try when the fault names its try."""
        return scope.wire, (scope.attempt if "attempt" in self.fault.params else None)

    @property
    def during(self) -> str:
        return str(self.fault.get("during", "transport"))

    def update(
        self,
        now_s: float,
        scope: Scope,
        phase: str | None,
        tcp: np.ndarray,
        velocity: np.ndarray,
        acceleration: np.ndarray,
        joint_speed: float,
    ) -> list[tuple[str, dict]]:
        """One tick; returns what it did, for the fault log (``(what, fields)``)."""
        acts: list[tuple[str, dict]] = []
        key = self._key(scope)
        if self.body is not None:
            acts += self._watch(now_s, scope, joint_speed)
            return acts
        if key in self.done_scopes or phase != self.during or not self.fault.applies_to(scope):
            self.travelled_m, self.last_tcp = 0.0, None
            return acts
        if self.last_tcp is not None:
            self.travelled_m += float(np.linalg.norm(tcp - self.last_tcp))
        self.last_tcp = tcp.copy()
        speed = float(np.linalg.norm(velocity))
        if self.travelled_m < TRIGGER_M or speed < MIN_SPEED_M_S:
            return acts
        ahead = tcp + velocity * AHEAD_S + 0.5 * acceleration * AHEAD_S**2
        direction = velocity / speed
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[HALF_M] * 3, physicsClientId=self.client)
        look = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[HALF_M] * 3, rgbaColor=[0.9, 0.75, 0.6, 1.0], physicsClientId=self.client
        )
        centre = ahead + direction * HALF_M  # its near face where the hand will be
        self.body = p.createMultiBody(0.0, shape, look, basePosition=centre.tolist(), physicsClientId=self.client)
        placed = False
        # Never inside the robot: on along the way the hand moves; never through the table
        # (a hand comes from above it).
        for _ in range(MARCH_STEPS):
            if centre[2] < HALF_M:
                break
            close = p.getClosestPoints(self.body, self.robot, CLEAR_M, physicsClientId=self.client)
            if not close and not self._inside_something():
                placed = True
                break
            centre = centre + direction * MARCH_M
            # A teleport of the box itself, made this tick and touched by nothing yet: it is
            # only being placed, and is left only where it clears the robot, overlaps nothing
            # and stands above the table (tests/test_collision.py checks all three).
            p.resetBasePositionAndOrientation(self.body, centre.tolist(), [0, 0, 0, 1], physicsClientId=self.client)
        if not placed:  # the arm or the table fills the way ahead: no room for a hand (it reaches in later)
            p.removeBody(self.body, physicsClientId=self.client)
            self.body = None
            self.travelled_m = 0.0
            return acts
        self.scope, self.touched_s, self.peak_n, self.hits, self.placed_s = scope, None, 0.0, 0, now_s
        self.rest_since = None
        self.tries += 1
        self.done_scopes.add(key)
        x, y, z = (1000 * centre).round(1)
        acts.append(
            (
                f"an obstacle appeared in the arm's path during {self.during} at ({x:.0f}, {y:.0f}, {z:.0f}) mm",
                {"at_mm": [float(x), float(y), float(z)]},
            )
        )
        return acts

    def _inside_something(self) -> bool:
        """The box overlaps a body of the cell (a wire, the rack, the table): a hand is not
        made inside things, and PyBullet would throw them apart."""
        assert self.body is not None
        low, high = p.getAABB(self.body, physicsClientId=self.client)
        for body, _ in p.getOverlappingObjects(low, high, physicsClientId=self.client) or ():
            if body in (self.body, self.robot):
                continue
            if p.getClosestPoints(self.body, body, 0.0, physicsClientId=self.client):
                return True
        return False

    def _watch(self, now_s: float, scope: Scope, joint_speed: float) -> list[tuple[str, dict]]:
        assert self.body is not None
        acts: list[tuple[str, dict]] = []
        contacts = p.getContactPoints(bodyA=self.body, bodyB=self.robot, physicsClientId=self.client)
        if contacts:
            force = float(sum(c[9] for c in contacts))
            if self.touched_s is None or now_s - self.touched_s > 0.1:
                self.hits += 1
                links = sorted({_link_name(self.client, self.robot, c[4]) for c in contacts})
                acts.append((f"the arm hit the obstacle ({', '.join(links)})", {"hit": self.hits, "links": links}))
            self.touched_s = now_s
            self.peak_n = max(self.peak_n, force)
        # Hit, and the arm has stopped: the person pulls their hand back (touching or not:
        # backing off along its path, the arm may still brush it).
        if self.touched_s is None or joint_speed >= REST_RAD_S:
            self.rest_since = None
        elif self.rest_since is None:
            self.rest_since = now_s
        stays = self.fault.get("stay", "no") == "yes"
        moved_on = self.scope is not None and scope.wire != self.scope.wire
        backed_off = not stays and self.rest_since is not None and now_s - self.rest_since >= WITHDRAW_AFTER_S
        missed = self.touched_s is None and now_s - self.placed_s > MISS_AFTER_S
        if missed and not moved_on:
            p.removeBody(self.body, physicsClientId=self.client)
            self.body = None
            if self.tries < MAX_TRIES and self.scope is not None:  # reach in again, further ahead
                self.done_scopes.discard(self._key(self.scope))
                self.travelled_m, self.last_tcp = 0.0, None
            acts.append(("the arm went past the obstacle without touching it", {"try": self.tries}))
            return acts
        if backed_off or moved_on:
            p.removeBody(self.body, physicsClientId=self.client)
            self.body = None
            self.tries = 0
            why = "the arm backed off" if backed_off else "the tree moved on"
            acts.append(
                (
                    f"the obstacle withdrew ({why}; hit {self.hits}×, up to {self.peak_n:.0f} N)",
                    {"peak_n": round(self.peak_n, 1)},
                )
            )
        return acts


def _link_name(client: int, body: int, link: int) -> str:
    return "base" if link < 0 else p.getJointInfo(body, link, physicsClientId=client)[12].decode()
