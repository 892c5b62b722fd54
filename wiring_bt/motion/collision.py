"""Avoid what the cell model knows: every planned path checked against the robot's own
collision geometry and the cell's static bodies before the arm moves (DESIGN §5).

The robot is the URDF's collision geometry through Pinocchio's geometry model, each mesh
replaced by its convex hull (coal): a hull is slightly larger than the mesh, never
smaller, and a hull-hull or hull-box test costs a few µs where a mesh-box one costs tens.
The cell is boxes: what the backend's :meth:`cell_model` says is there (table, rack,
terminal blocks, at their nominal poses: the cell model, not the truth). A held wire is a
capsule on the hand (:meth:`CollisionModel.hold`), checked against the cell and the arm's
links up to the forearm (the hand and fingers hold it).

Pairs that are never checked: links whose joints are at most two apart along the chain
(neighbours always touch, as the Panda's own SRDF disables), the base against the table it
stands on. Everything else is checked, self-collision included.

Nothing passes between samples: a path is sampled so that between two samples no point of
the robot moves more than twice the margin (the joint steps times each joint's reach, an
upper bound), and a sample counts as colliding when two bodies come within the margin.
A point that moved at most 2·margin between two samples was within the margin of one of
them at every instant in between.

A pair already touching where a motion starts (backing a ferrule out of its hole, lifting
fingers off a wire) may stay in touch while it comes apart: going deeper than where it
started (by more than the margin) is a collision, and once it has come apart, touching
again is one.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from wiring_bt.robot import PANDA_ARM_JOINTS, panda_urdf

from .kinematics import Unreachable
from .trajectory import JointTrajectory

__all__ = ["CellBody", "Collision", "CollisionModel", "PathCollides"]

MARGIN_M = 0.005  # two bodies closer than this count as colliding
_TOOL_REACH_M = 0.25  # from joint 7's origin: the hand, fingers and a held wire's free end
HELD = "held wire"


@dataclass(frozen=True, eq=False)
class CellBody:
    """A static box of the cell model: ``size_m`` (3,) full extents, ``pose`` (4, 4) of its
    centre in the world."""

    name: str
    size_m: tuple[float, float, float]
    pose: np.ndarray


@dataclass(frozen=True, eq=False)
class Collision:
    """Where a path collides: the two bodies, the point on the first (world, m), and when
    (s into the motion)."""

    first: str
    second: str
    point_m: np.ndarray
    at_s: float

    def __str__(self) -> str:
        x, y, z = (1000 * self.point_m).round().astype(int)
        return f"{self.first} against {self.second} at ({x}, {y}, {z}) mm, {self.at_s:.2f} s into the motion"


class PathCollides(Unreachable):
    """A planned path collides with the cell model (or the robot with itself); nothing moved."""

    def __init__(self, collision: Collision):
        super().__init__(f"the planned path collides: {collision}")
        self.collision = collision


def _depth(model: pin.Model, joint: int) -> int:
    """How many joints from the root to ``joint`` (the universe is 0)."""
    depth = 0
    while joint != 0:
        joint = model.parents[joint]
        depth += 1
    return depth


class CollisionModel:
    """The robot's and the cell's collision geometry, and the path check.

    Args:
        urdf_path: the robot (the bundled Panda by default).
        cell: the cell's static boxes.
        arm_joints: the arm's joints, in model order (the others, the fingers, are set from
            the gripper opening).
        margin_m: bodies closer than this collide.
    """

    def __init__(
        self,
        urdf_path: Path | None = None,
        cell: Sequence[CellBody] = (),
        arm_joints: Sequence[str] = PANDA_ARM_JOINTS,
        margin_m: float = MARGIN_M,
    ):
        path = Path(urdf_path) if urdf_path is not None else panda_urdf()
        self.model, self.geometry = pin.buildModelsFromUrdf(
            str(path), str(path.parent), geometry_types=pin.GeometryType.COLLISION
        )
        self.margin_m = float(margin_m)
        self._arm = [self.model.idx_qs[self.model.getJointId(name)] for name in arm_joints]
        self._fingers = [i for i in range(self.model.nq) if i not in self._arm]
        for obj in self.geometry.geometryObjects:
            if isinstance(obj.geometry, coal.BVHModelBase):
                obj.geometry.buildConvexHull(True, "Qt")
                obj.geometry = obj.geometry.convex
        self._robot = list(range(self.geometry.ngeoms))
        self._cell: list[int] = []
        for body in cell:
            placement = pin.SE3(np.asarray(body.pose, dtype=float))
            obj = pin.GeometryObject(body.name, 0, placement, coal.Box(*map(float, body.size_m)))
            self._cell.append(self.geometry.addGeometryObject(obj))
        hand = self.model.getJointId(arm_joints[-1])
        self._tcp_in_hand = self.model.frames[self.model.getFrameId("tcp")].placement
        # The held wire: a capsule on the hand, its pairs active only while it is held.
        self._held = self.geometry.addGeometryObject(
            pin.GeometryObject(HELD, hand, pin.SE3.Identity(), coal.Capsule(0.001, 0.01))
        )
        depth = {i: _depth(self.model, self.geometry.geometryObjects[i].parentJoint) for i in self._robot}
        pairs: list[tuple[int, int]] = []
        for n, a in enumerate(self._robot):
            for b in self._robot[n + 1 :]:
                if abs(depth[a] - depth[b]) > 2:
                    pairs.append((a, b))
            for c in self._cell:
                if not (depth[a] <= 1 and self.geometry.geometryObjects[c].name == "table"):
                    pairs.append((a, c))
        self._held_pairs = [(self._held, c) for c in self._cell]
        self._held_pairs += [(self._held, a) for a in self._robot if depth[a] <= 5]  # links 0-5
        for a, b in pairs + self._held_pairs:
            self.geometry.addCollisionPair(pin.CollisionPair(a, b))
        index = {(p.first, p.second): k for k, p in enumerate(self.geometry.collisionPairs)}
        self._held_ks = [index[pair] for pair in self._held_pairs]
        self._data = self.model.createData()
        self._holding = False
        self._new_data()
        # Each arm joint's reach: from its origin to the end of the chain along the links
        # (an upper bound of how far any point past it is from its axis), plus the tool.
        placements = [np.linalg.norm(self.model.jointPlacements[j].translation) for j in range(self.model.njoints)]
        arm_ids = [self.model.getJointId(name) for name in arm_joints]
        self._reach = np.array([sum(placements[j + 1 : hand + 1]) + _TOOL_REACH_M for j in arm_ids])

    # -- the held wire ---------------------------------------------------------------------
    def hold(self, length_m: float, radius_m: float, tip_in_tcp: np.ndarray | None = None) -> None:
        """A wire is held: a capsule of ``radius_m`` from the TCP to its tip, ``length_m``
        away along the TCP's -x (the free end; ``tip_in_tcp`` (3,) where it was measured)."""
        tip = np.array([-length_m, 0.0, 0.0]) if tip_in_tcp is None else np.asarray(tip_in_tcp, dtype=float)
        length = float(np.linalg.norm(tip))
        if not length > 0.0:
            raise ValueError("a held wire needs a free length")
        axis = tip / length
        # The capsule's axis is its z: turn z onto the wire, centre it halfway out.
        rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis).matrix()
        in_tcp = pin.SE3(rotation, tip / 2)
        obj = self.geometry.geometryObjects[self._held]
        obj.geometry = coal.Capsule(float(radius_m), length)  # radius, full length
        obj.placement = self._tcp_in_hand * in_tcp
        self._holding = True
        self._new_data()

    def release(self) -> None:
        """Nothing is held any more."""
        self._holding = False
        self._activate()

    def _new_data(self) -> None:
        """Fresh geometry data (after a geometry changed), every request with the margin."""
        self._gdata = pin.GeometryData(self.geometry)
        for request in self._gdata.collisionRequests:
            request.security_margin = self.margin_m
        self._activate()

    def _activate(self, off: Sequence[int] = ()) -> None:
        for k in range(len(self.geometry.collisionPairs)):
            self._gdata.activateCollisionPair(k)
        for k in self._held_ks if not self._holding else ():
            self._gdata.deactivateCollisionPair(k)
        for k in off:
            self._gdata.deactivateCollisionPair(k)

    @contextlib.contextmanager
    def close_to(self, body: str, margin_m: float) -> Iterator[None]:
        """Within this block, the robot may come within ``margin_m`` (instead of the margin)
        of cell body ``body``: fingers that must reach down to a rope on the table, 2 mm
        above it. Touching it is still a collision.

        Raises:
            ValueError: no such body in the cell model, or a negative margin.
        """
        if margin_m < 0:
            raise ValueError(f"close_to: margin {margin_m} m must not be negative")
        cell = [c for c in self._cell if self.geometry.geometryObjects[c].name == body]
        if not cell:
            known = ", ".join(self.geometry.geometryObjects[c].name for c in self._cell) or "none"
            raise ValueError(f"close_to: no body '{body}' in the cell model (bodies: {known})")
        ks = [k for k, pair in enumerate(self.geometry.collisionPairs) if pair.second in cell or pair.first in cell]
        for k in ks:
            self._gdata.collisionRequests[k].security_margin = float(margin_m)
        try:
            yield
        finally:
            for k in ks:
                self._gdata.collisionRequests[k].security_margin = self.margin_m

    # -- checks --------------------------------------------------------------------------
    def _full_q(self, q: np.ndarray, finger_m: float) -> np.ndarray:
        full = np.zeros(self.model.nq)
        full[self._arm] = q
        full[self._fingers] = finger_m
        return full

    def touching(self, q: np.ndarray, finger_m: float = 0.0) -> list[int]:
        """Indices of the active pairs within the margin at arm joints ``q``."""
        pin.computeCollisions(self.model, self._data, self.geometry, self._gdata, self._full_q(q, finger_m), False)
        return self._hits()

    def _hits(self) -> list[int]:
        """The active pairs whose latest result is a collision (an inactive pair's result is
        stale; with stop-at-first, the first hit in pair order is fresh)."""
        active = self._gdata.activeCollisionPairs
        return [k for k, r in enumerate(self._gdata.collisionResults) if active[k] and r.isCollision()]

    def names(self, k: int) -> tuple[str, str]:
        pair = self.geometry.collisionPairs[k]
        objects = self.geometry.geometryObjects
        return _body_name(objects[pair.first].name), _body_name(objects[pair.second].name)

    def _collision(self, k: int, at_s: float) -> Collision:
        result = pin.computeDistance(self.geometry, self._gdata, k)
        first, second = self.names(k)
        return Collision(first, second, np.array(result.getNearestPoint1()), at_s)

    def check(self, trajectory: JointTrajectory, finger_m: float = 0.0, period_s: float = 0.01) -> Collision | None:
        """The first collision along ``trajectory`` (sampled every ``period_s`` and finer
        where the arm moves fast, see the module docstring), or ``None``."""
        q0 = trajectory.at(0.0)[0]
        # Pairs touching at the start: how close (or deep) they are there.
        start = {k: self._distance(k) for k in self.touching(q0, finger_m)}
        if start:  # let those pairs come apart; they may not touch again
            self._activate(off=sorted(start))
        try:
            return self._walk(trajectory, finger_m, period_s, start)
        finally:
            self._activate()

    def _distance(self, k: int) -> float:
        """Pair ``k``'s distance at the placements last computed (negative: penetrating)."""
        return float(pin.computeDistance(self.geometry, self._gdata, k).min_distance)

    def _walk(
        self, trajectory: JointTrajectory, finger_m: float, period_s: float, start: dict[int, float]
    ) -> Collision | None:
        duration = trajectory.duration_s
        ticks = max(1, int(np.ceil(duration / period_s)))
        previous_q, t_prev = trajectory.at(0.0)[0], 0.0
        for k in range(1, ticks + 1):
            t = min(duration, k * period_s)
            q = trajectory.at(t)[0]
            moved = float(np.abs(q - previous_q) @ self._reach)
            steps = max(1, int(np.ceil(moved / (2 * self.margin_m))))
            for s in range(1, steps + 1):
                ts = t_prev + (t - t_prev) * s / steps
                qs = trajectory.at(ts)[0] if steps > 1 else q
                full = self._full_q(qs, finger_m)
                if pin.computeCollisions(self.model, self._data, self.geometry, self._gdata, full, True):
                    return self._collision(self._hits()[0], ts)
                for pair in sorted(start):
                    distance = self._distance(pair)
                    if distance < start[pair] - self.margin_m:  # going deeper, not coming apart
                        return self._collision(pair, ts)
                    if distance > self.margin_m:
                        del start[pair]  # came apart: from now on it counts
                        self._gdata.activateCollisionPair(pair)
            previous_q, t_prev = q, t
        return None


def _body_name(geometry_name: str) -> str:
    """``panda_link5_0`` → ``panda_link5`` (Pinocchio numbers a link's geometries)."""
    head, _, tail = geometry_name.rpartition("_")
    return head if head and tail.isdigit() else geometry_name
