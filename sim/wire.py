"""An elasto-plastic electrical wire with a rigid ferrule, as one PyBullet multibody.

The model that matched beam theory on a 2 mm cantilever (``shared/notes``): per node a
small knuckle link on a revolute joint about the wire's z, then a capsule link on a revolute
joint about its y; every link's rotational inertia inflated (mass kept) so that the stiff
joint springs stay stable at the physics step; every joint on POSITION_CONTROL towards its
rest angle with a force cap equal to the yield moment. Elastic below the cap; beyond an
elastic angle the rest angle follows the joint (plastic set), so a bent wire stays bent,
and still pushes back when its tip meets an edge, because the motors keep resisting.

Wire frame: the root at the origin, the wire along +x, the ferrule at the far end. The
ferrule frame has its x along the ferrule axis pointing out of the tip.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as p

from .poses import matrix, position_quaternion

# The physics step at which the joint gains were calibrated (EI ≈ 0.02 N·m², shared/notes;
# the scenes' time_step). drive() keeps the stiffness at other steps.
CALIBRATED_STEP_S = 1 / 300
DAMPING = 0.04  # body-wide linear and angular damping (Bullet's multibody damping)
# Rotates a shape's z axis (PyBullet capsules and cylinders) onto the link's x axis.
_Z_TO_X = p.getQuaternionFromEuler([0.0, math.pi / 2, 0.0])


@dataclass(frozen=True)
class WireSpec:
    """What a wire is made of.

    Attributes:
        name: W1, W2, ...
        diameter_m: conductor + insulation (DESIGN §7: 2.0 or 3.5 mm).
        segments: capsule segments of the flexible part.
        segment_length_m: length of each.
        ferrule_length_m, ferrule_diameter_m: the rigid crimped tip.
        rgba: insulation colour.
        mass_per_m_kg: 0.0157 kg/m for 2 mm (0.157 g per 10 mm, shared/notes), more for 3.5 mm.
        yield_moment_nm: motor force cap = the bending moment at which the wire yields
            (0.01 N·m held a 2 mm wire as a 0.2 m cantilever, shared/notes).
        elastic_angle_rad: per-joint deviation beyond which the deformation is plastic.
        kp, kd: joint motor gains. The effective bending stiffness depends on kp, the inertia
            scale, the time step and the solver iterations together (shared/notes): kp 0.15
            at 1/300 s and 50 iterations (the scenes' physics; ``drive`` scales kp with the
            step's square so other steps keep it) gives a 2 mm wire EI ≈
            0.015–0.03 N·m² (beam theory for it: ≈ 0.02), checked by tests/test_sim.py's
            cantilever.
        inertia_scale: rotational inertia multiplier that keeps the joint springs stable.
    """

    name: str
    diameter_m: float = 0.002
    segments: int = 14
    segment_length_m: float = 0.015
    ferrule_length_m: float = 0.018
    ferrule_diameter_m: float = 0.0026
    rgba: tuple[float, float, float, float] = (0.8, 0.1, 0.1, 1.0)
    mass_per_m_kg: float = 0.0157
    yield_moment_nm: float = 0.01
    elastic_angle_rad: float = 0.02
    kp: float = 0.15
    kd: float = 1.0
    inertia_scale: float = 1000.0
    lateral_friction: float = 0.8
    # None: Bullet turns spinning friction into a torque of its own at every contact point
    # (spin_a·μ_b + spin_b·μ_a per point, measured), torsion beyond the line contact's Coulomb.
    spinning_friction: float = 0.0
    ferrule_rgba: tuple[float, float, float, float] = (0.75, 0.75, 0.72, 1.0)  # tinned copper
    defective: bool = False  # a bad-crimped ferrule (the detector's second class, thesis §2.5.1)
    # A rope (thesis ch. 5) is elastic and soft: it keeps a dropped shape by the table's
    # friction alone, takes no set, and cannot pass through itself.
    plastic: bool = True
    self_collision: bool = False
    # Drawn as the solid it is (a mesh; see _along_x), not as Bullet's primitive, which the
    # renderer inflates by 1 mm all round. False, the primitive, for now: a corner (README)
    # until the models that learn from renders (detector, grasp classifier's side-camera
    # labels, rope segmenter, DQN) are trained on exact wires and the benchmarks rerun.
    exact_visual: bool = False

    @property
    def radius_m(self) -> float:
        return self.diameter_m / 2

    @property
    def length_m(self) -> float:
        """Flexible part plus ferrule."""
        return self.segments * self.segment_length_m + self.ferrule_length_m


def wire_2mm(name: str, rgba: tuple[float, float, float, float]) -> WireSpec:
    return WireSpec(name=name, rgba=rgba)


def wire_3_5mm(name: str, rgba: tuple[float, float, float, float]) -> WireSpec:
    # A 3.5 mm wire: about 3× the copper of the 2 mm one, so ~3× the yield moment and mass.
    return WireSpec(
        name=name,
        diameter_m=0.0035,
        ferrule_diameter_m=0.004,
        rgba=rgba,
        mass_per_m_kg=0.04,
        yield_moment_nm=0.03,
    )


def bad_crimped(spec: WireSpec) -> WireSpec:
    """The same wire with a bad-crimped ferrule: a short, flared sleeve showing bare copper."""
    from dataclasses import replace

    return replace(
        spec,
        ferrule_length_m=spec.ferrule_length_m * 0.55,
        ferrule_diameter_m=spec.ferrule_diameter_m * 1.35,
        ferrule_rgba=(0.78, 0.45, 0.22, 1.0),  # bare copper strands
        defective=True,
    )


def _along_x(
    client: int, geometry: int, radius: float, length: float, rgba: Sequence[float], exact_visual: bool = False
) -> tuple[int, int]:
    """Collision and visual shapes of a capsule or cylinder from x = 0 to x = length (a
    capsule's caps reach ``radius`` beyond both ends, as Bullet's capsule does).

    The visual is a mesh of the same solid unless ``exact_visual`` is False: PyBullet's
    TinyRenderer draws a primitive capsule or cylinder as the convex hull of its points
    with Bullet's 1 mm collision margin around it (measured: an 18 × Ø2.6 mm cylinder
    renders 19.8-20.0 × 4.6 mm, a box as it is), so every camera saw a wire 2 mm thicker and a
    ferrule 1 mm longer than the solid the fingers and the terminal touch."""
    centre = [length / 2, 0, 0]
    collision = p.createCollisionShape(
        geometry,
        radius=radius,
        height=length,
        collisionFramePosition=centre,
        collisionFrameOrientation=_Z_TO_X,
        physicsClientId=client,
    )
    if exact_visual:
        vertices, normals, indices = _round_mesh(radius, length, caps=geometry == p.GEOM_CAPSULE)
        visual = p.createVisualShape(
            p.GEOM_MESH,
            vertices=vertices,
            normals=normals,
            indices=indices,
            rgbaColor=list(rgba),
            physicsClientId=client,
        )
    else:
        visual = p.createVisualShape(
            geometry,
            radius=radius,
            length=length,
            rgbaColor=list(rgba),
            visualFramePosition=centre,
            visualFrameOrientation=_Z_TO_X,
            physicsClientId=client,
        )
    return collision, visual


MESH_SIDES = 24  # facets around a wire's mesh (a Ø3.5 mm wire's facet is 0.46 mm wide)
CAP_RINGS = 4  # latitude rings in a capsule's hemispherical cap


def _round_mesh(radius: float, length: float, caps: bool) -> tuple[list, list, list]:
    """A cylinder of ``radius`` along x from 0 to ``length`` as a triangle mesh, closed by
    flat ends or (``caps``) hemispheres: vertices, per-vertex normals, indices (outward)."""
    angles = np.linspace(0.0, 2 * math.pi, MESH_SIDES, endpoint=False)
    ring = np.column_stack([np.cos(angles), np.sin(angles)])
    vertices: list[list[float]] = []
    normals: list[list[float]] = []
    indices: list[int] = []

    def band(x0: float, r0: float, n0: np.ndarray, x1: float, r1: float, n1: np.ndarray) -> None:
        # A ring of quads from circle (x0, r0) to (x1, r1); n0/n1 (x, radial) their normals.
        start = len(vertices)
        for x, r, n in ((x0, r0, n0), (x1, r1, n1)):
            for c, s in ring:
                vertices.append([x, r * c, r * s])
                normals.append([float(n[0]), float(n[1]) * c, float(n[1]) * s])
        k = MESH_SIDES
        for i in range(k):
            j = (i + 1) % k
            indices.extend([start + i, start + j, start + k + j, start + i, start + k + j, start + k + i])

    band(0.0, radius, np.array([0.0, 1.0]), length, radius, np.array([0.0, 1.0]))
    if caps:
        # Latitudes from the equator (radial normal) to the pole (axial normal), both ends.
        phis = np.linspace(0.0, math.pi / 2, CAP_RINGS + 1)
        for a, b in itertools.pairwise(phis):
            na, nb = np.array([math.sin(a), math.cos(a)]), np.array([math.sin(b), math.cos(b)])
            band(length + radius * na[0], radius * na[1], na, length + radius * nb[0], radius * nb[1], nb)
            flip_a, flip_b = na * [-1, 1], nb * [-1, 1]
            band(-radius * nb[0], radius * nb[1], flip_b, -radius * na[0], radius * na[1], flip_a)
    else:
        for x, nx in ((0.0, -1.0), (length, 1.0)):
            centre = len(vertices)
            vertices.append([x, 0.0, 0.0])
            normals.append([nx, 0.0, 0.0])
            for c, s in ring:
                vertices.append([x, radius * c, radius * s])
                normals.append([nx, 0.0, 0.0])
            for i in range(MESH_SIDES):
                a, b = centre + 1 + i, centre + 1 + (i + 1) % MESH_SIDES
                indices.extend([centre, b, a] if nx > 0 else [centre, a, b])
    return vertices, normals, indices


def _capsule_inertia(mass: float, radius: float, length: float, scale: float) -> list[float]:
    # Solid cylinder about its centre, axis along x.
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12
    return [axial * scale, transverse * scale, transverse * scale]


def shape_rest_angles(spec: WireSpec, shape: str, amount_rad: float = 0.6) -> np.ndarray:
    """Rest angles (2 per node: about z, about y) for a named shape of the free end.

    The bends of ``c1`` and ``c2`` are those of thesis Fig. 4.1: in the free end between the
    fingers and the terminal, here the last two joints, 15 and 30 mm behind the ferrule (the
    grasp, 43 mm from the tip, holds 17-33 mm behind it), bent about the wire's y axis so
    that the terminal droops (a bent end on the rack hangs so anyway).

    Args:
        spec: the wire.
        shape: ``straight``; ``c1`` a single curve (Fig. 4.1a): the joint 15 mm behind the
            ferrule; ``c2`` an s-shape (Fig. 4.1b): the joint 30 mm behind the ferrule one
            way, the one 15 mm behind it back, so the terminal comes out parallel, offset.
        amount_rad: the bend of each curve.

    Returns:
        (2 * (segments - 1),) angles, [z0, y0, z1, y1, ...] from the root.
    """
    joints = spec.segments - 1
    angles = np.zeros((joints, 2))
    if shape == "straight":
        return angles.ravel()
    if shape == "c1":
        angles[-1, 1] = amount_rad
    elif shape == "c2":
        angles[-2, 1] = amount_rad
        angles[-1, 1] = -amount_rad
    else:
        raise ValueError(f"unknown wire shape '{shape}' (straight, c1, c2)")
    return angles.ravel()


def natural_set(spec: WireSpec, in_plane_rad: float, out_of_plane_rad: float) -> np.ndarray:
    """Rest angles of a wire whose free end has a mild set: the last 40 % curves by
    ``in_plane_rad`` about z (in the table's plane) and ``out_of_plane_rad`` about y, spread
    evenly over its joints (a wire off its reel is never quite straight)."""
    joints = spec.segments - 1
    angles = np.zeros((joints, 2))
    span = max(2, round(joints * 0.4))
    angles[-span:, 0] = in_plane_rad / span
    angles[-span:, 1] = out_of_plane_rad / span
    return angles.ravel()


class Wire:
    """One wire in a PyBullet world.

    Args:
        client: the physics client id.
        spec: what the wire is made of.
        root_pose: (4, 4) world pose of the wire's root frame (wire along its +x).
        rest_angles: the initial rest shape (see :func:`shape_rest_angles`); straight if None.
    """

    def __init__(
        self,
        client: int,
        spec: WireSpec,
        root_pose: np.ndarray,
        rest_angles: Sequence[float] | None = None,
    ):
        self.client = client
        self.spec = spec
        n = spec.segments
        self.rest = np.array(rest_angles if rest_angles is not None else np.zeros(2 * (n - 1)), dtype=float)
        if self.rest.shape != (2 * (n - 1),):
            raise ValueError(f"rest angles: expected {2 * (n - 1)} values, got {self.rest.shape}")
        length, radius = spec.segment_length_m, spec.radius_m
        seg_mass = spec.mass_per_m_kg * length
        capsule, capsule_visual = _along_x(client, p.GEOM_CAPSULE, radius, length, spec.rgba, spec.exact_visual)
        f_len, f_rad = spec.ferrule_length_m, spec.ferrule_diameter_m / 2
        ferrule, ferrule_visual = _along_x(client, p.GEOM_CYLINDER, f_rad, f_len, spec.ferrule_rgba, spec.exact_visual)
        knuckle_mass = seg_mass * 0.05
        masses, collisions, visuals, positions, inertial_pos, parents, axes = [], [], [], [], [], [], []
        inertias = []
        # Links: for each node after the root, a knuckle (revolute about z) at the end of
        # the previous capsule, then a capsule (revolute about y); finally the ferrule
        # fixed to the last capsule.
        for node in range(1, n):
            parent_capsule = 0 if node == 1 else 2 * (node - 1)  # link index + 1 (0 = base)
            masses += [knuckle_mass, seg_mass]
            collisions += [-1, capsule]
            visuals += [-1, capsule_visual]
            positions += [[length, 0, 0], [0, 0, 0]]
            inertial_pos += [[0, 0, 0], [length / 2, 0, 0]]
            parents += [parent_capsule, len(masses) - 1]
            axes += [[0, 0, 1], [0, 1, 0]]
            inertias += [
                [knuckle_mass * radius**2 * spec.inertia_scale] * 3,
                _capsule_inertia(seg_mass, radius, length, spec.inertia_scale),
            ]
        ferrule_mass = 8960 * math.pi * f_rad**2 * f_len * 0.6  # copper, hollow-ish sleeve
        masses.append(ferrule_mass)
        collisions.append(ferrule)
        visuals.append(ferrule_visual)
        positions.append([length, 0, 0])
        inertial_pos.append([f_len / 2, 0, 0])
        parents.append(2 * (n - 1))
        axes.append([0, 0, 1])
        inertias.append(_capsule_inertia(ferrule_mass, f_rad, f_len, spec.inertia_scale))
        joint_types = [p.JOINT_REVOLUTE] * (2 * (n - 1)) + [p.JOINT_FIXED]
        count = len(masses)
        # createMultiBody places the base's link frame; getBasePositionAndOrientation and
        # resetBasePositionAndOrientation speak of its centre of mass, half a segment along x.
        self._base_com_offset = np.array([length / 2, 0.0, 0.0])
        position, orientation = position_quaternion(root_pose)
        self.body = p.createMultiBody(
            baseMass=seg_mass,
            baseCollisionShapeIndex=capsule,
            baseVisualShapeIndex=capsule_visual,
            basePosition=position,
            baseOrientation=orientation,
            baseInertialFramePosition=[length / 2, 0, 0],
            linkMasses=masses,
            linkCollisionShapeIndices=collisions,
            linkVisualShapeIndices=visuals,
            linkPositions=positions,
            linkOrientations=[[0, 0, 0, 1]] * count,
            linkInertialFramePositions=inertial_pos,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * count,
            linkParentIndices=parents,
            linkJointTypes=joint_types,
            linkJointAxis=axes,
            flags=(p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT) if spec.self_collision else 0,
            physicsClientId=client,
        )
        self.joint_indices = list(range(2 * (n - 1)))
        self.ferrule_link = count - 1
        self.capsule_links = [-1, *range(1, 2 * (n - 1), 2)]
        if spec.self_collision:
            # Neighbouring capsules overlap at their shared node (and the ferrule its capsule):
            # only links two or more nodes apart may touch (shared/notes: 5-7 contacts where a
            # crossed rope lies on itself, stable).
            solid = [*self.capsule_links, self.ferrule_link]
            for a, b in itertools.pairwise(solid):
                p.setCollisionFilterPair(self.body, self.body, a, b, 0, physicsClientId=client)
        base_inertia = _capsule_inertia(seg_mass, radius, length, spec.inertia_scale)
        p.changeDynamics(self.body, -1, mass=seg_mass, localInertiaDiagonal=base_inertia, physicsClientId=client)
        for link, inertia in enumerate(inertias):
            # shared/notes: localInertiaDiagonal without mass= sets the mass to NaN.
            p.changeDynamics(self.body, link, mass=masses[link], localInertiaDiagonal=inertia, physicsClientId=client)
        # Damping is body-wide: on the base alone. On a multibody *link*, changeDynamics
        # drops the whole call, friction included, when it carries linearDamping or
        # angularDamping (measured: the links kept friction 0.5 and spinning 0), so friction
        # goes to every link in calls of its own.
        p.changeDynamics(self.body, -1, linearDamping=DAMPING, angularDamping=DAMPING, physicsClientId=client)
        for link in [-1, *range(count)]:
            p.changeDynamics(
                self.body,
                link,
                lateralFriction=spec.lateral_friction,
                spinningFriction=spec.spinning_friction,
                rollingFriction=1e-4,  # shared/notes: stops the chain rolling and drifting
                physicsClientId=client,
            )
        for joint, angle in zip(self.joint_indices, self.rest, strict=True):
            p.resetJointState(self.body, joint, angle, physicsClientId=client)
        self.drive()

    # shape ---------------------------------------------------------------------------------
    def drive(self) -> None:
        """Set every joint's motor: the rest angles, the bending gains, the yield moment as its cap.

        Call it again whenever the physics step changes: Bullet keeps the cap as an impulse,
        and a position motor's stiffness goes as kp / step² (it asks for kp × error / step of
        velocity in one step), so ``kp`` is scaled by (step / ``CALIBRATED_STEP_S``)² to keep
        the wire as stiff at the contact step as it was calibrated (measured on the 0.228 m
        cantilever: unscaled, 1/1000 s sagged 0.17 mm against 1.86 mm at 1/300 s and gave
        0.24 mm against 2.63 mm under a 0.02 N tip push; scaled, 1.53 mm and 2.43 mm).
        """
        n = len(self.joint_indices)
        step_s = p.getPhysicsEngineParameters(physicsClientId=self.client)["fixedTimeStep"]
        kp = self.spec.kp * (step_s / CALIBRATED_STEP_S) ** 2
        p.setJointMotorControlArray(
            self.body,
            self.joint_indices,
            p.POSITION_CONTROL,
            targetPositions=self.rest.tolist(),
            targetVelocities=[0.0] * n,
            forces=[self.spec.yield_moment_nm] * n,
            positionGains=[kp] * n,
            velocityGains=[self.spec.kd] * n,
            physicsClientId=self.client,
        )

    def place(self, root_pose: np.ndarray) -> None:
        """Move the whole wire, shape kept, so that its root frame is at ``root_pose``."""
        position, orientation = position_quaternion(root_pose)
        position = (np.asarray(root_pose)[:3, :3] @ self._base_com_offset + position).tolist()
        p.resetBasePositionAndOrientation(self.body, position, orientation, physicsClientId=self.client)
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def joint_angles(self) -> np.ndarray:
        states = p.getJointStates(self.body, self.joint_indices, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def update_plasticity(self) -> bool:
        """Let the rest shape follow joints bent past the elastic angle (the plastic set).

        Returns:
            Whether any rest angle moved.
        """
        if not self.spec.plastic:
            return False
        angles = self.joint_angles()
        deviation = angles - self.rest
        limit = self.spec.elastic_angle_rad
        over = np.abs(deviation) > limit
        if not over.any():
            return False
        self.rest[over] = angles[over] - np.sign(deviation[over]) * limit
        self.drive()
        return True

    def set_shape(self, angles: Sequence[float]) -> None:
        """Put the joints at ``angles`` (2 per node), the rest shape kept: how an elastic
        rope is laid out in a shape its friction must then hold.

        A teleport of the rope's own joints, used only while a scene is built, before any
        physics step: the start shapes lie flat above the table (a tangled one lifts each
        turn so its crossing starts resolved); tests/test_rope.py checks that no part of a
        built rope starts inside the table or inside itself."""
        for joint, angle in zip(self.joint_indices, angles, strict=True):
            p.resetJointState(self.body, joint, float(angle), physicsClientId=self.client)

    def set_rest_shape(self, rest_angles: Sequence[float], reset: bool = True) -> None:
        """Give the wire a new rest shape (a bent wire fault), optionally placing it there."""
        self.rest = np.array(rest_angles, dtype=float)
        if reset:
            for joint, angle in zip(self.joint_indices, self.rest, strict=True):
                p.resetJointState(self.body, joint, angle, physicsClientId=self.client)
        self.drive()

    # where things are ----------------------------------------------------------------------
    def ferrule_pose(self) -> np.ndarray:
        """(4, 4) world pose of the ferrule: origin at its root end, x out of the tip."""
        state = p.getLinkState(self.body, self.ferrule_link, computeForwardKinematics=True, physicsClientId=self.client)
        return matrix(state[4], state[5])

    def tip_position(self) -> np.ndarray:
        """World position of the ferrule's tip, (3,) m."""
        pose = self.ferrule_pose()
        return pose[:3, 3] + pose[:3, 0] * self.spec.ferrule_length_m

    def root_pose(self) -> np.ndarray:
        """(4, 4) world pose of the wire's root frame."""
        pose = matrix(*p.getBasePositionAndOrientation(self.body, physicsClientId=self.client))
        pose[:3, 3] -= pose[:3, :3] @ self._base_com_offset
        return pose

    def centreline(self) -> np.ndarray:
        """(segments + 2, 3) world points from the root to the ferrule tip."""
        points = [self.root_pose()[:3, 3]]
        for link in self.capsule_links[1:]:
            state = p.getLinkState(self.body, link, computeForwardKinematics=True, physicsClientId=self.client)
            points.append(np.array(state[4]))
        ferrule = self.ferrule_pose()
        points.append(ferrule[:3, 3])
        points.append(self.tip_position())
        return np.array(points)

    def axis_samples(self, step_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Points along the wire's axis about ``step_m`` apart, and its radius at each.

        Returns:
            ((n, 3) world points, (n,) radii m): the insulation's radius along the capsules,
            the ferrule's along the ferrule. Each sample stands for ``step_m`` of wire.
        """
        nodes = self.centreline()
        radii = [self.spec.radius_m] * (len(nodes) - 2) + [self.spec.ferrule_diameter_m / 2]
        points, radius = [], []
        for start, end, r in zip(nodes[:-1], nodes[1:], radii, strict=True):
            count = max(1, round(float(np.linalg.norm(end - start)) / step_m))
            t = (np.arange(count) + 0.5) / count
            points.append(start + t[:, None] * (end - start))
            radius.append(np.full(count, r))
        return np.concatenate(points), np.concatenate(radius)

    def link_ids(self) -> list[int]:
        return [-1, *range(p.getNumJoints(self.body, physicsClientId=self.client))]

    def max_speed_m_s(self) -> float:
        """The fastest link's linear speed: explosion and settling checks."""
        speeds = [np.linalg.norm(p.getBaseVelocity(self.body, physicsClientId=self.client)[0])]
        for link in range(p.getNumJoints(self.body, physicsClientId=self.client)):
            state = p.getLinkState(self.body, link, computeLinkVelocity=True, physicsClientId=self.client)
            speeds.append(np.linalg.norm(state[6]))
        return float(max(speeds))
