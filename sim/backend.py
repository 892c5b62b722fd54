"""The ``pybullet`` backend (DESIGN §6–8): the switchgear and reshape worlds behind the
Backend protocol.

Physics runs at a fixed step (1/300 s by default, 3 sub-steps per 10 ms tick). Only the wire
being handled is simulated fully: the others sleep (Bullet skips them) until the gripper
comes near. A grasp is held by the pads' contact friction alone (sim/grasp.py: no
constraint, Coulomb in translation and at most Coulomb in torsion). The tactile pad reads
a wire as the contacts' total force laid along the wire's own axis under the pad
(sim/tactile.py). What each fault does lives in sim/faults.py; this module applies it
where the world runs (the arm's approach error of a bad grasp, a snag's pull, a hidden
view, a black frame, a silent pad). Every PyBullet call names its client.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pybullet as p

from wiring_bt.backend import (
    BackendConfig,
    CameraFrame,
    GripperState,
    JointState,
    Pose,
    TactileFrame,
    Wrench,
)
from wiring_bt.errors import BackendError, UserError
from wiring_bt.faults import FaultPlan, Scope
from wiring_bt.motion.collision import CellBody
from wiring_bt.robot import panda_urdf

from .camera import CameraSpec, MountedCamera, black_frame, look_at
from .faults import APPROACH_LIFT_M, ApproachError, FaultEffects, check_plan
from .grasp import SNAG_MIN_SPEED_M_S, Grasp, apply_snag, friction_n, held_link, set_pad_friction
from .obstacle import Obstacle
from .poses import link_com_pose, matrix
from .scene import (
    BLOCK_WALL_M,
    FACE_HALF_M,
    Draw,
    Scene,
    build_scene,
    load_scene_file,
    rot_x,
    transform,
    wire_diameters,
)
from .tactile import PadContact, TactileSensor, TactileSpec, line_contacts
from .terminal import Clamp, ClampSpec
from .truth import grasp_and_ferrule, true_grasp_pose, wire_ends
from .wire import DAMPING as WIRE_DAMPING
from .wire import Wire

PAD_THICKNESS_M = 0.0025  # robot_models/panda: each pad stands this far off its finger face
FINGER_MAX_M = 0.04  # panda_finger_joint limit
FINGER_STILL_M_S = 0.001  # a finger slower than this is still (its drive's limit is 0.05 m/s)
FINGER_STILL_TICKS = 5  # ticks still before a rope scene's fingers go back to the coarse step
ARM_EFFORT_NM = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # URDF effort limits
MIN_OPEN_M = 0.005  # a gripper command at least this wide opens (for a grasp, or to let go)
WAKE_DISTANCE_M = 0.08  # a sleeping wire wakes when the TCP comes this close
ACTIVE_WIRE_CHECK_S = 0.05
# The scene's start (_settle_swinging_wires): a wire faster than this after the first 0.3 s
# is swinging; it is damped (SETTLE_DAMPING) until slower than AT_REST_M_S, for SETTLE_MAX_S at most.
SWINGING_M_S = 0.02
SETTLE_DAMPING = 2.0
AT_REST_M_S = 0.002
SETTLE_MAX_S = 5.0
# Joint servo (PyBullet POSITION_CONTROL gains), tuned so the measured joint velocity follows
# a jerk-limited stop without ringing (tests/test_motion_skills.py).
SERVO_POSITION_GAIN = 0.3
SERVO_VELOCITY_GAIN = 1.0


class PyBulletBackend:
    """The simulated wiring cell (``--backend pybullet``, the default)."""

    name: ClassVar[str] = "pybullet"
    provides_robot: ClassVar[bool] = True
    supported_faults: ClassVar[frozenset[str]] = frozenset(
        {
            "terminal_displaced",
            "hole_misaligned",
            "wire_bent",
            "tactile_dropout",
            "camera_blackout",
            "unreachable_target",
            "grasp_slip",
            "rope_tangle",
            "bad_grasp",
            "detection_miss",
            "collision",
        }
    )
    default_scene: ClassVar[str] = "switchgear"

    def __init__(self, config: BackendConfig):
        self.config = config
        # A preset's name or a scene file's path (UserError, with file:line:col, if bad).
        self.scene_config = load_scene_file(config.scene or self.default_scene)
        self.scene_name = str(self.scene_config.get("kind", self.scene_config["name"]))
        physics = self.scene_config.get("physics", {})
        self.time_step_s = float(physics.get("time_step", 1 / 300))
        self.free_time_step_s = self.time_step_s
        # Near a terminal mouth the contacts need a finer step: at 1/300 s (50 iterations) a
        # ferrule pushed at 5 mm/s sank 3 mm into the cavity's back wall at 4.5 N, at 1/1000 s
        # 0.25 mm, at 1/2000 s 0.06 mm (measured; 200 iterations at 1/300 s gave 0.57 mm but
        # change the wire's bending stiffness, which is tuned with the iteration count).
        self.contact_time_step_s = float(physics.get("contact_time_step", 0.001))
        self.contact_zone_m = float(physics.get("contact_zone", 0.015))
        self._in_contact_zone = False
        # A rope's fingers (the reshape cell): the fine step from a command that closes the
        # fingers until they have stopped. At 1/300 s, fingers closing on the rope's 5 mm end
        # link (world 7000007 of benchmarks/reshape.py, the DQN's fourth grasp) pushed 1.4-1.9 mm into it
        # at first touch, squeezed it out, wedged it between a finger and the table (its
        # centre 6.4 mm below the table's top) and flung it at 10 m/s as they opened; at
        # 1/1000 s the same close held it at 4.8 mm, 0.15 mm into the pads (traced; the case
        # tests/test_rope.py holds: 4 mm in from the end of world 7000001's rope, 3 mm off it).
        # Not while they open: at 1/1000 s a drop's fingers opening over a rope lying partly
        # under the right one jammed it against the table at 14-27 N, and the contact monitor
        # stopped the rise (world 7000000, the expert's first step; 2.4 N before the opening).
        self._fingers_moving = False
        self._fingers_still_ticks = 0
        self._stepped_dt_s = self.time_step_s  # the step the contacts' forces were last solved at
        self.solver_iterations = int(physics.get("solver_iterations", 50))
        if config.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise UserError("--gui needs a display: DISPLAY is not set (run headless without --gui)")
        self.client = p.connect(p.GUI if config.gui else p.DIRECT)
        if self.client < 0:
            raise UserError("could not open a PyBullet window (--gui needs a display)")
        self.rng = np.random.default_rng(config.seed)
        self._time_s = 0.0
        self.period_s = 0.01  # the runner's period, learnt from step()
        self._started = False
        self.effects = FaultEffects(FaultPlan(), np.random.default_rng([config.seed, 0xFA17]))  # until start()
        self.clamps: dict[str, Clamp] = {}
        self._clamp_events: list[tuple[str, dict[str, Any]]] = []
        self._kinematics: Any = None  # Pinocchio, for a bad grasp's approach error (made when needed)
        self._torques: np.ndarray | None = None  # until the first step
        self._wrist_reaction: np.ndarray | None = None
        self._hand_velocities: dict[int, np.ndarray] = {}  # each hand link's COM velocity, last tick
        self._hand_accelerations: dict[int, np.ndarray] = {}  # ... and its mean acceleration over it
        self.scene: Scene | None = None

    @classmethod
    def check_faults(cls, plan: FaultPlan, config: BackendConfig) -> None:
        """Refuse, before the run, a fault the scene gives nothing to act on (UserError)."""
        check_plan(plan, load_scene_file(config.scene or cls.default_scene))

    # life cycle ---------------------------------------------------------------------------
    def start(self, faults: FaultPlan) -> None:
        check_plan(faults, self.scene_config)  # UserError: a fault this scene gives nothing to act on
        # The faults draw from their own stream: injecting one moves only what it names.
        self.effects = FaultEffects(faults, np.random.default_rng([self.config.seed, 0xFA17]))
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(self.time_step_s, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=self.solver_iterations, physicsClientId=c)
        if self.config.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        options = self.config.options
        draw = Draw(
            placement=bool(options.get("randomize", self.scene_config.get("randomize", True))),
            appearance=bool(options.get("domain_randomization", False)),
        )
        self.draw = draw
        self.scene = scene = build_scene(c, self.scene_config, self.config.seed, self.effects, draw)
        self._light_rng = np.random.default_rng([self.config.seed, 0x11]) if draw.placement else None
        self._hand_captures = 0
        robot = scene.robot
        self.robot = robot
        p.changeDynamics(robot.body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c)
        self._arm_target = robot.home_rad.copy()
        self._arm_previous = robot.home_rad.copy()
        self._arm_velocity = np.zeros(7)
        self._finger_target = FINGER_MAX_M
        self._finger_force = 20.0
        # The URDF's <mimic>, which PyBullet ignores: the Panda's fingers are one mechanism,
        # so they move together and the grip does not depend on how gravity pulls the
        # fingers (0.1 kg each; uncoupled, a wrist rolled 30° lost 0.5 N of a 3 N grip).
        left_finger, right_finger = robot.finger_joints
        gear = p.createConstraint(
            robot.body,
            left_finger,
            robot.body,
            right_finger,
            jointType=p.JOINT_GEAR,
            jointAxis=[1, 0, 0],
            parentFramePosition=[0, 0, 0],
            childFramePosition=[0, 0, 0],
            physicsClientId=c,
        )
        p.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=100, physicsClientId=c)
        self._drive_arm()
        self._drive_fingers()
        self.wrist_joint = robot.links["panda_hand"]
        p.enableJointForceTorqueSensor(robot.body, self.wrist_joint, True, physicsClientId=c)
        self._hand_links = [
            robot.links[n] for n in ("panda_hand", "panda_leftfinger", "panda_rightfinger", "tactile_pad", "right_pad")
        ]
        self.pad_link, self.right_pad_link = robot.links["tactile_pad"], robot.links["right_pad"]
        set_pad_friction(c, robot.body, [self.pad_link, self.right_pad_link])
        self.tactile_sensor = TactileSensor(TactileSpec(), self.rng)
        self._grasp: Grasp | None = None
        self._approach: ApproachError | None = None
        self._stopped_since: float | None = None
        self._awake: set[str] = set()
        self._next_wake_check = 0.0
        self._cameras = self._make_cameras()
        rail = self.scene_config.get("din_rail", {})
        clamp = ClampSpec(**{k: float(v) for k, v in rail.get("clamp", {}).items()})
        self.clamps = {
            name: Clamp(name, terminal.true, terminal.body, float(rail["hole_size"]), clamp)
            for name, terminal in scene.terminals.items()
        }
        self._clamp_events: list[tuple[str, dict[str, Any]]] = []
        self._obstacles = [Obstacle(fault, c, robot.body) for fault in faults.named("collision")]
        self._released = False  # the scope's wire was let go: moving away now is a retreat
        self._tcp_track: list[np.ndarray] = []  # the last three TCP positions, one per tick
        # Let the world settle (wires onto the rack), then put every wire to sleep.
        for _ in range(int(0.3 / self.time_step_s)):
            p.stepSimulation(physicsClientId=c)
        self._settle_swinging_wires()
        for name in scene.wires:
            self._set_asleep(name, True)
        if scene.rope is not None:  # awake until it has come to rest (a tangled start settles)
            self._set_asleep("rope", False)
        self._started = True

    def _make_cameras(self) -> dict[str, MountedCamera]:
        cameras: dict[str, MountedCamera] = {}
        for name, cam in self.scene_config.get("cameras", {}).items():
            spec = CameraSpec(name=name, width_px=cam["width"], height_px=cam["height"], fov_y_deg=cam["fov_y"])
            if name == "hand":
                link = self.robot.links["hand_camera"]
                cameras[name] = MountedCamera.on_link(spec, self.robot.body, link, np.eye(4))
            else:
                up = np.array(cam.get("up", [0.0, 0.0, 1.0]))  # image-up direction in the world
                pose = look_at(np.array(cam["eye"]), np.array(cam["target"]), up)
                cameras[name] = MountedCamera.fixed(spec, pose)
        return cameras

    def step(self, period_s: float) -> None:
        if not self._started:
            raise BackendError("pybullet backend: step() before start()")
        self.period_s = period_s
        c = self.client
        self._choose_time_step()
        substeps = max(1, round(period_s / self.time_step_s))
        start, goal = self._arm_previous, self._arm_target
        torques, reaction = np.zeros(7), np.zeros(6)
        for k in range(substeps):
            # The servo interpolates between setpoints, as a real controller does, so
            # the joints see a ramp rather than a step every tick.
            fraction = (k + 1) / substeps
            self._drive_arm(self._with_approach_error(start + (goal - start) * fraction))
            self._apply_slip()
            p.stepSimulation(physicsClientId=c)
            self._stepped_dt_s = self.time_step_s
            self._time_s += self.time_step_s
            torques += [s[3] for s in p.getJointStates(self.robot.body, self.robot.arm_joints, physicsClientId=c)]
            reaction += p.getJointState(self.robot.body, self.wrist_joint, physicsClientId=c)[2]
        # The joint torques as a sensor sampled every sub-step and averaged over the tick:
        # a position motor changes a joint's velocity within one sub-step, so the last
        # sub-step's torque alone misses the inertial part (measured: 24 N·m off RNEA on
        # joint 1 in a plain joint move; the mean is within 0.3 N·m of it).
        self._torques = torques / substeps
        # The wrist F/T likewise, the same tick's mean (on its own it changed little: 11.8 N
        # for 12.1 N on a swinging free hand, whose inertia wrist_wrench removes, from each
        # hand link's mean acceleration over the tick).
        self._wrist_reaction = reaction / substeps
        velocities = {
            link: np.array(p.getLinkState(self.robot.body, link, computeLinkVelocity=1, physicsClientId=c)[6])
            for link in self._hand_links
        }
        self._hand_accelerations = {
            link: (v - self._hand_velocities[link]) / period_s if link in self._hand_velocities else np.zeros(3)
            for link, v in velocities.items()
        }
        self._hand_velocities = velocities
        self._arm_previous = goal.copy()
        self._update_grasp()
        if self.scene is not None and self.clamps:
            wires = {name: slot.wire for name, slot in self.scene.wires.items()}
            tips = {name: wire.tip_position() for name, wire in wires.items()}
            for clamp in self.clamps.values():
                self._clamp_events.extend(clamp.update(c, wires, tips))
        for name in self._awake:
            self._wire(name).update_plasticity()
        if self.scene is not None and self.scene.rope is not None:
            self.scene.rope.update_plasticity()
        if self._time_s >= self._next_wake_check:
            self._manage_sleep()
            self._next_wake_check = self._time_s + ACTIVE_WIRE_CHECK_S
        if self._obstacles:
            self._move_obstacles()

    def _move_obstacles(self) -> None:
        """``collision``: each obstacle watches the hand (sim/obstacle.py)."""
        tcp = self.tcp_pose()[:3, 3]
        self._tcp_track = [*self._tcp_track[-2:], tcp]
        if len(self._tcp_track) < 3:
            return
        a, b, c = self._tcp_track
        velocity = (c - b) / self.period_s
        acceleration = (c - 2 * b + a) / self.period_s**2
        scope = self.effects.scope
        phase = "transport" if self._grasp is not None else "retreat" if self._released else "approach"
        speed = max(
            abs(s[1]) for s in p.getJointStates(self.robot.body, self.robot.arm_joints, physicsClientId=self.client)
        )
        for obstacle in self._obstacles:
            for what, fields in obstacle.update(self._time_s, scope, phase, tcp, velocity, acceleration, speed):
                self.effects.acted(obstacle.fault, what, **fields)

    def time_s(self) -> float:
        return self._time_s

    def _choose_time_step(self) -> None:
        """The fine step while a held wire's ferrule is near a terminal mouth (within the
        contact zone; left at twice it), or while a rope scene's fingers close; the scene's
        step elsewhere."""
        if self.scene is not None and self.scene.rope is not None:  # the reshape cell: no terminals
            self._choose_finger_step()
            return
        if not self.clamps or self.scene is None or self.contact_time_step_s >= self.free_time_step_s:
            return
        near = False
        if self._grasp is not None:
            tip = self._wire(self._grasp.wire).tip_position()
            reach = self.contact_zone_m * (2.0 if self._in_contact_zone else 1.0)
            near = any(np.linalg.norm(tip - clamp.hole[:3, 3]) < reach for clamp in self.clamps.values())
        if near != self._in_contact_zone:
            self._in_contact_zone = near
            self.set_time_step(self.contact_time_step_s if near else self.free_time_step_s)

    def _choose_finger_step(self) -> None:
        """The fine step from a command that closes the fingers until both have been still
        (< FINGER_STILL_M_S) for FINGER_STILL_TICKS ticks, or until a command opens them."""
        if self.contact_time_step_s >= self.free_time_step_s:
            return
        if self._fingers_moving:
            still = self._finger_speed_m_s() < FINGER_STILL_M_S
            self._fingers_still_ticks = self._fingers_still_ticks + 1 if still else 0
            self._fingers_moving = self._fingers_still_ticks < FINGER_STILL_TICKS
        step = self.contact_time_step_s if self._fingers_moving else self.free_time_step_s
        if step != self.time_step_s:
            self.set_time_step(step)

    def _finger_speed_m_s(self) -> float:
        """The faster finger's joint speed."""
        states = p.getJointStates(self.robot.body, self.robot.finger_joints, physicsClientId=self.client)
        return float(max(abs(s[1]) for s in states))

    def set_time_step(self, time_step_s: float) -> None:
        """Change the physics step (e.g. finer while in contact); the tick stays the runner's."""
        if not 1e-4 <= time_step_s <= self.period_s:
            raise BackendError(f"time step {time_step_s:g} s: expected 1e-4 s up to the tick, {self.period_s:g} s")
        self.time_step_s = float(time_step_s)
        p.setTimeStep(self.time_step_s, physicsClientId=self.client)
        # Bullet keeps a motor's force cap as an impulse (cap × the step when it was set):
        # unless every motor is set again, a 3 N grip squeezes with 10 N at 1/1000 s (measured)
        # and a wire's yield moment triples.
        self._drive_arm(self._arm_previous)
        self._drive_fingers()
        for clamp in self.clamps.values():
            clamp.set_cap(self.client)  # a constraint's cap is kept as an impulse too
        if self.scene is not None:
            for slot in self.scene.wires.values():
                slot.wire.drive()
            if self.scene.rope is not None:
                self.scene.rope.drive()

    def safe_stop(self) -> None:
        """Hold the arm where it is (zero velocity) and keep the gripper as it is."""
        if not self._started:
            return
        self._approach = None  # held where it really is: the error is in the target now
        states = p.getJointStates(self.robot.body, self.robot.arm_joints, physicsClientId=self.client)
        self._arm_target = np.array([s[0] for s in states])
        self._arm_previous = self._arm_target.copy()
        self._arm_velocity = np.zeros(7)
        self._drive_arm()

    def close(self) -> None:
        if self.client >= 0 and p.isConnected(self.client):
            p.disconnect(physicsClientId=self.client)
        self.client = -1

    # arm and gripper ----------------------------------------------------------------------
    def _drive_arm(self, target: np.ndarray | None = None) -> None:
        p.setJointMotorControlArray(
            self.robot.body,
            self.robot.arm_joints,
            p.POSITION_CONTROL,
            targetPositions=(self._arm_target if target is None else target).tolist(),
            targetVelocities=self._arm_velocity.tolist(),
            forces=list(ARM_EFFORT_NM),
            positionGains=[SERVO_POSITION_GAIN] * 7,
            velocityGains=[SERVO_VELOCITY_GAIN] * 7,
            physicsClientId=self.client,
        )

    def _drive_fingers(self) -> None:
        for joint in self.robot.finger_joints:
            p.setJointMotorControl2(
                self.robot.body,
                joint,
                p.POSITION_CONTROL,
                targetPosition=self._finger_target,
                force=self._finger_force,
                maxVelocity=0.05,
                physicsClientId=self.client,
            )

    def joint_state(self) -> JointState:
        states = p.getJointStates(self.robot.body, self.robot.arm_joints, physicsClientId=self.client)
        return JointState(
            np.array([s[0] for s in states]),
            np.array([s[1] for s in states]),
            self._time_s,
            None if self._torques is None else self._torques.copy(),
        )

    def command_joints(self, positions_rad: np.ndarray) -> None:
        target = np.asarray(positions_rad, dtype=float)
        if target.shape != (7,) or not np.all(np.isfinite(target)):
            raise BackendError(f"command_joints: expected 7 finite joint angles, got {target!r}")
        self._arm_velocity = (target - self._arm_target) / self.period_s
        self._arm_target = target

    def command_gripper(self, width_m: float, force_n: float) -> None:
        """Open or close to ``width_m`` between the pad faces, pushing with at most ``force_n``."""
        finger = min(max((width_m + 2 * PAD_THICKNESS_M) / 2, 0.0), FINGER_MAX_M)
        closing = finger < self._finger_target - 1e-4
        opening = finger > self._finger_target + 1e-4
        self._finger_target, self._finger_force = finger, float(force_n)
        if closing or opening:  # fine while they close, never while they open
            self._fingers_moving, self._fingers_still_ticks = closing, 0
        approach = self._approach
        grasping = closing and width_m < MIN_OPEN_M  # closing on something (not just narrowing)
        if closing:
            self.tactile_sensor.new_grasp()
        if grasping and approach is not None and not approach.closed:
            approach.closed, approach.closed_z = True, float(self.tcp_pose()[2, 3])
            self.effects.acted(approach.fault, f"the fingers close {approach.mode}, off the admissible region")
        if width_m >= MIN_OPEN_M and approach is not None and approach.closed:
            approach.fade(self._time_s)  # let go: the arm comes back to where it is told
        elif width_m >= MIN_OPEN_M and self._grasp is None and approach is None:
            # Fingers opened for a grasp to come: a bad_grasp in this scope makes the arm
            # drift off its commanded TCP as it approaches, so the fingers close off.
            fault = self.effects.bad_grasp()
            if fault is not None:
                self._approach = ApproachError(fault, self._time_s)
        if opening and self._grasp is not None:
            self._release()
        self._drive_fingers()

    def gripper_state(self) -> GripperState:
        q = [p.getJointState(self.robot.body, j, physicsClientId=self.client)[0] for j in self.robot.finger_joints]
        width = sum(q) - 2 * PAD_THICKNESS_M
        force = sum(c[9] for c in self._pad_contacts(self.pad_link))
        return GripperState(width, force, self._time_s)

    # the grasp ------------------------------------------------------------------------------
    def _pad_contacts(self, link: int) -> list[tuple]:
        return [
            contact
            for contact in p.getContactPoints(bodyA=self.robot.body, linkIndexA=link, physicsClientId=self.client)
            if contact[2] != self.robot.body
        ]

    def _wire_by_body(self, body: int) -> str | None:
        if self.scene is None:
            return None
        for name, slot in self.scene.wires.items():
            if slot.wire.body == body:
                return name
        if self.scene.rope is not None and self.scene.rope.body == body:
            return "rope"
        return None

    def _wire(self, name: str) -> Wire:
        assert self.scene is not None
        return self.scene.rope if name == "rope" else self.scene.wires[name].wire

    def _update_grasp(self) -> None:
        """Note the grasp once both pads touch one wire and the fingers have stopped for
        20 ms (the wire is then held by the pads' friction alone, sim/grasp.py)."""
        if self._grasp is not None or self._finger_force <= 0:
            return
        closing = self._finger_target < FINGER_MAX_M - 1e-4
        if not closing:
            return
        left, right = self._pad_contacts(self.pad_link), self._pad_contacts(self.right_pad_link)
        if not left or not right:
            self._stopped_since = None
            return
        held = {self._wire_by_body(c[2]) for c in left} & {self._wire_by_body(c[2]) for c in right}
        held.discard(None)
        if not held or self._finger_speed_m_s() > FINGER_STILL_M_S:
            self._stopped_since = None
            return
        if self._stopped_since is None:
            self._stopped_since = self._time_s
            return
        if self._time_s - self._stopped_since < 0.02:  # fingers at rest for 20 ms
            return
        name = sorted(held)[0]
        wire = self._wire(name)
        link = held_link([c for c in left if c[2] == wire.body])
        pad = self.link_pose("tactile_pad")
        in_pad = np.linalg.inv(pad) @ link_com_pose(self.client, wire.body, link)
        self._grasp = Grasp(name, link, self._time_s, in_pad)
        slip = self.effects.slip_m(name)
        if slip is not None:
            self._grasp.slip_fault, self._grasp.slip_m = slip
        self._set_asleep(name, False)

    def squeeze_n(self, body: int) -> float:
        """The two pads' normal force on ``body`` as the last physics step solved it, N.

        Bullet reports a contact's force as its impulse over the time step set now, not the
        one it was solved at: on the first sub-step after the step turned finer near a mouth,
        the pads' 16 N read 53 N, and grasp_slip's snag, pulling past what that friction
        would hold, shot W1 19.5 mm through the fingers in one tick for a fault of 8 mm
        (traced; tests/test_sim.py)."""
        normal = sum(c[9] for c in self._pad_contacts(self.pad_link) if c[2] == body)
        normal += sum(c[9] for c in self._pad_contacts(self.right_pad_link) if c[2] == body)
        return normal * self.time_step_s / self._stepped_dt_s

    def _apply_slip(self) -> None:
        """grasp_slip: while the arm carries the grasped wire, a snag pulls it through the
        fingers (sim/grasp.py) until it has slid the fault's distance."""
        grasp = self._grasp
        if grasp is None or grasp.slip_fault is None:
            return
        wire = self._wire(grasp.wire)
        pad = self.link_pose("tactile_pad")
        normal = self.squeeze_n(wire.body)
        c, robot = self.client, self.robot.body
        pad_velocity = np.array(p.getLinkState(robot, self.pad_link, computeLinkVelocity=True, physicsClientId=c)[6])
        if grasp.slip_fault.get("during", "transport") == "insertion":
            acting = self._in_contact_zone  # the ferrule near a mouth: being pushed in
        else:
            hand = p.getLinkState(robot, self.wrist_joint, computeLinkVelocity=True, physicsClientId=c)
            acting = float(np.linalg.norm(hand[6])) >= SNAG_MIN_SPEED_M_S  # carried: the hand moves
        apply_snag(c, grasp, wire, pad, pad_velocity, normal, acting)
        if not grasp.sliding():
            self.effects.acted(grasp.slip_fault, f"{grasp.wire} slid {1000 * grasp.slid_m:.1f} mm in the fingers")
            grasp.slip_fault = None

    def _release(self) -> None:
        if self._grasp is not None:
            self._released = True
        self._grasp = None
        self._stopped_since = None

    @property
    def grasped_wire(self) -> str | None:
        return self._grasp.wire if self._grasp else None

    # sleeping wires -----------------------------------------------------------------------
    def _set_asleep(self, name: str, asleep: bool) -> None:
        wire = self._wire(name)
        state = p.ACTIVATION_STATE_ENABLE_SLEEPING if asleep else p.ACTIVATION_STATE_DISABLE_SLEEPING
        for link in wire.link_ids():
            p.changeDynamics(wire.body, link, activationState=state, physicsClientId=self.client)
        p.changeDynamics(
            wire.body,
            -1,
            activationState=p.ACTIVATION_STATE_SLEEP if asleep else p.ACTIVATION_STATE_WAKE_UP,
            physicsClientId=self.client,
        )
        if asleep:
            self._awake.discard(name)
        else:
            self._awake.add(name)

    def _settle_swinging_wires(self) -> None:
        """A bent wire (``wire_bent``) is laid with its curve in the table's plane; on the
        rack its overhang rolls over to hang under gravity, and with the wire's light damping
        it swings on (measured, C1 20° on seed 2000: the tip ±18 mm across the rack, a 1.4 s
        period, no decay seen in 4 s), where a wire put into a real cell has come to rest
        before the job starts. Such a wire is damped to rest here, before the run's first
        tick (scene time, not robot time); it hangs as gravity leaves it. A scene without
        one (the straight wires move at most 8 mm/s here, seeds 0-7) starts as it did."""
        assert self.scene is not None
        c = self.client
        swinging = [slot.wire for slot in self.scene.wires.values() if slot.wire.max_speed_m_s() > SWINGING_M_S]
        if not swinging:
            return
        for wire in swinging:
            p.changeDynamics(
                wire.body, -1, linearDamping=SETTLE_DAMPING, angularDamping=SETTLE_DAMPING, physicsClientId=c
            )
        steps = int(SETTLE_MAX_S / self.time_step_s)
        check = max(1, int(0.05 / self.time_step_s))
        for k in range(steps):
            p.stepSimulation(physicsClientId=c)
            if k % check == 0 and all(wire.max_speed_m_s() < AT_REST_M_S for wire in swinging):
                break
        for wire in swinging:
            p.changeDynamics(wire.body, -1, linearDamping=WIRE_DAMPING, angularDamping=WIRE_DAMPING, physicsClientId=c)

    def _manage_sleep(self) -> None:
        """Wires and the rope sleep while the TCP is far from them and they are still (a
        resting rope costs 8 ms a physics step awake, measured); they wake as it comes near,
        and Bullet wakes a sleeping body that something touches."""
        if self.scene is None:
            return
        tcp = self.tcp_pose()[:3, 3]
        bodies = {name: slot.wire for name, slot in self.scene.wires.items()}
        if self.scene.rope is not None:
            bodies["rope"] = self.scene.rope
        for name, wire in bodies.items():
            near = np.min(np.linalg.norm(wire.centreline() - tcp, axis=1)) < WAKE_DISTANCE_M
            held = self.grasped_wire == name
            if (near or held) and name not in self._awake:
                self._set_asleep(name, False)
            elif not near and not held and name in self._awake and wire.max_speed_m_s() < 1e-3:
                self._set_asleep(name, True)

    # sensors -------------------------------------------------------------------------------
    def tcp_pose(self) -> np.ndarray:
        state = p.getLinkState(
            self.robot.body,
            self.robot.links["tcp"],
            computeForwardKinematics=True,
            physicsClientId=self.client,
        )
        return matrix(state[4], state[5])

    def link_pose(self, link_name: str) -> np.ndarray:
        state = p.getLinkState(
            self.robot.body,
            self.robot.links[link_name],
            computeForwardKinematics=True,
            physicsClientId=self.client,
        )
        return matrix(state[4], state[5])

    def pad_contacts(self) -> list[PadContact]:
        """Contacts on the tactile pad, in the pad frame (the sensor model's input).

        A wire's contact is the physics' total force laid along the wire's own axis under
        the pad (:func:`sim.tactile.line_contacts`); anything else (a rack edge, a terminal
        block) keeps the contact points PyBullet gives. A wire held between both pads sinks
        into the layer by its own thickness there, so its gaps come from its radius alone:
        the soft contacts let its axis lie up to ~0.1 mm off parallel to the pad, which a
        real wire between two parallel pads cannot.
        """
        pad = self.link_pose("tactile_pad")
        rotation, origin = pad[:3, :3], pad[:3, 3]
        spec = self.tactile_sensor.spec
        contacts: list[PadContact] = []
        by_body: dict[int, list[tuple[np.ndarray, float, np.ndarray]]] = {}
        for c in self._pad_contacts(self.pad_link):
            position = rotation.T @ (np.array(c[5]) - origin)
            # Normal c[7] points from B (the object) to A (the pad): the force on the pad
            # is along +normal; friction acts on the pad along +direction × force and on
            # the object along -direction × force (measured: a block pushed along the pad's
            # +x and held by it loads the pad along +x).
            shear = rotation.T @ friction_n(c)
            by_body.setdefault(c[2], []).append((position, float(c[9]), np.array([shear[0], shear[2]])))
        opposite: dict[int, np.ndarray] = {}  # the right pad's friction per body, world frame
        for c in self._pad_contacts(self.right_pad_link):
            opposite[c[2]] = opposite.get(c[2], np.zeros(3)) + friction_n(c)
        for body, points in by_body.items():
            name = self._wire_by_body(body)
            if name is not None:
                axis, radii = self._wire(name).axis_samples(spec.line_step_m)
                local = (axis - origin) @ rotation
                shear = sum(shear for _, _, shear in points)
                if body in opposite:
                    local[:, 1] = 0.0  # on the face: the gap is -radius
                    shear = self._shared_shear(shear, opposite[body], rotation)
                laid = line_contacts(spec, local, radii, sum(force for _, force, _ in points), shear)
                if laid:
                    contacts += laid
                    continue
            contacts += [PadContact(np.array([pos[0], pos[2]]), force, shear) for pos, force, shear in points]
        return contacts

    @staticmethod
    def _shared_shear(own_n: np.ndarray, opposite_world_n: np.ndarray, pad_rotation: np.ndarray) -> np.ndarray:
        """The tactile pad's share of the friction on a body held between both pads: half of
        the two pads' total, in the pad's (x, z).

        Corner cut, said here and in the README: a body gripped by two pads with friction
        anchors is statically indeterminate, and PyBullet's solver splits the friction between
        them (and between the wire's links under each) arbitrarily and drifts. Measured on a
        held W2 carried through free air (benchmarks/insert.py's seed 1006, nothing else
        touching it, the wrist reading 0.01 N): the pads carried ±0.2–0.75 N along the wire,
        equal and opposite, turning over in 0.2 s, and the RNN read that as pushes of up to
        3.4 N at the hole's mouth. Two like pads, compliant in shear, share what the wire
        transmits equally; that split is what the pad reads here, so it feels the net force
        (a push, a pull, the wire's weight) and not the solver's fight. A grip's own locked-in
        shear, which a real pad keeps from the closing, is thereby not simulated.
        """
        opposite = pad_rotation.T @ opposite_world_n
        return 0.5 * (np.asarray(own_n, dtype=float) + np.array([opposite[0], opposite[2]]))

    def tactile(self) -> TactileFrame:
        fault = self.effects.tactile_dropout(self.grasped_wire, self._time_s, self._in_contact_zone)
        if fault is not None:
            mode = fault.get("mode", "silent")
            self.effects.acted(
                fault, f"the tactile pad {'answers NaN' if mode == 'nan' else 'sends nothing new'}", once=True
            )
            if mode == "nan":
                return TactileFrame(np.full(16, np.nan), self._time_s, valid=False)
            return self.tactile_sensor.latest  # no new samples: a stale frame
        return self.tactile_sensor.sample(self.pad_contacts(), self._time_s)

    def reset_tactile_offsets(self) -> None:
        """Tare the pad on its current load (thesis §4.3)."""
        self.tactile_sensor.tare(self.pad_contacts())

    def wrist_wrench(self) -> Wrench:
        """The wrist F/T sensor in the flange frame, with the hand's weight compensated: the mean
        of the sub-steps of the last tick, as a sensor sampled faster than the control period."""
        c = self.client
        if self._wrist_reaction is None:  # before the first step
            reaction = np.array(p.getJointState(self.robot.body, self.wrist_joint, physicsClientId=c)[2])
        else:
            reaction = self._wrist_reaction
        flange = self.link_pose("panda_hand")
        # The joint sensor reports what the hand subtree exerts on its parent, in the
        # hand's frame; the weight of the hand, fingers and pads is removed (tool
        # compensation, as the thesis' F/T was "cleared out by the biases"), and so is the
        # force that accelerates them (dynamic tool compensation, from each link's mean
        # acceleration over the tick: a bad grasp's approach error swinging the hand read
        # 11 N on a free hand without it).
        weight_force = np.zeros(3)
        weight_torque = np.zeros(3)
        origin = flange[:3, 3]
        for link in self._hand_links:
            mass = p.getDynamicsInfo(self.robot.body, link, physicsClientId=c)[0]
            com = np.array(p.getLinkState(self.robot.body, link, physicsClientId=c)[0])
            gravity = mass * (np.array([0.0, 0.0, -9.81]) - self._hand_accelerations.get(link, np.zeros(3)))
            weight_force += gravity
            weight_torque += np.cross(com - origin, gravity)
        rotation = flange[:3, :3]
        force = reaction[:3] - rotation.T @ (-weight_force)
        torque = reaction[3:] - rotation.T @ (-weight_torque)
        return Wrench(-force, -torque, self._time_s)

    def capture(self, camera: str, with_depth: bool = False, with_segmentation: bool = False) -> CameraFrame:
        """An RGB frame; depth and segmentation only on request, for labelling and tests."""
        if camera not in self._cameras:
            known = ", ".join(sorted(self._cameras)) or "none"
            raise BackendError(f"scene '{self.scene_name}' has no camera '{camera}' (cameras: {known})")
        light = None
        if self._light_rng is not None:  # domain randomisation: the light comes from anywhere above
            light = [*self._light_rng.uniform(-1, 1, 2), self._light_rng.uniform(0.3, 1.0)]
        hidden = []
        wire = self.effects.scope.wire
        if camera == "hand":
            self._hand_captures += 1
            wires = self.scene.wires if self.scene is not None else {}
            missing = self.effects.hidden_in_view(self._hand_captures)
            if missing is not None and wire in wires:
                hidden.append(wires[wire].wire)
                self.effects.acted(missing, f"{wire} hidden from hand-camera view {self._hand_captures}")
        for wire_model in hidden:  # the terminal is not visible in this view
            p.changeVisualShape(
                wire_model.body, wire_model.ferrule_link, rgbaColor=[0, 0, 0, 0], physicsClientId=self.client
            )
        try:
            frame = self._cameras[camera].capture(
                self.client,
                self._time_s,
                with_depth=with_depth,
                with_segmentation=with_segmentation,
                light_direction=light,
            )
        finally:
            for wire_model in hidden:
                p.changeVisualShape(
                    wire_model.body,
                    wire_model.ferrule_link,
                    rgbaColor=list(wire_model.spec.ferrule_rgba),
                    physicsClientId=self.client,
                )
        blackout = self.effects.blackout(camera)
        if blackout is not None:
            self.effects.acted(blackout, f"the {camera} camera sends black frames", once=True)
            return black_frame(frame)
        return frame

    def camera_names(self) -> list[str]:
        return sorted(self._cameras)

    # what the robot is doing (the world uses it to aim faults) ----------------------------
    def on_scope(self, scope: Scope) -> None:
        """The runner's word of where the tree is (DESIGN §6): faults' ``wire=``,
        ``terminal=`` and ``attempt=`` limits match it. A new wire or try restarts the count
        of hand-camera views (``detection_miss:views=k`` hides the first k)."""
        old = self.effects.scope
        if (scope.wire, scope.attempt) != (old.wire, old.attempt):
            self._hand_captures = 0
        if scope.wire != old.wire:
            self._released = False
        self.effects.scope = scope

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        events, self._clamp_events = self._clamp_events, []
        return self.effects.take_events() + events

    def _with_approach_error(self, q: np.ndarray) -> np.ndarray:
        """The joint target with a bad grasp's approach error on it, if one is on."""
        approach = self._approach
        if approach is None:
            return q
        if self._kinematics is None:
            from wiring_bt.motion.kinematics import Kinematics

            self._kinematics = Kinematics(self.robot_urdf)
        if approach.closed and not approach.fading and self.tcp_pose()[2, 3] > approach.closed_z + APPROACH_LIFT_M:
            # Lifted clear of the rack: the arm comes back to its commanded pose, and the
            # wire, held where the fingers closed, comes with it (off in the fingers).
            approach.fade(self._time_s)
        target = approach.joint_target(self._kinematics, q, self._time_s)
        if target is None:  # faded away
            self._approach = None
            return q
        return target

    # ground truth for self-labelling (the thesis measured it once by touching) ------------
    def labelling_truth(self) -> list[dict[str, Any]]:
        """Every wire end as it really is (sim/truth.py), for self-labelled training data."""
        assert self.scene is not None
        return wire_ends(self.scene)

    def true_grasp_pose(self, name: str) -> np.ndarray:
        """The TCP pose grasping wire ``name`` where it really lies (sim/truth.py): for
        experiments and data collection, never for a tree, which must detect the wire."""
        assert self.scene is not None
        return true_grasp_pose(self.scene, name)

    def reset_arm(self, q: np.ndarray) -> None:
        """Teleport the arm (data collection only; a run moves through the motion layer)."""
        for joint, angle in zip(self.robot.arm_joints, q, strict=True):
            p.resetJointState(self.robot.body, joint, float(angle), physicsClientId=self.client)
        self._arm_target = np.array(q, dtype=float)
        self._arm_previous = self._arm_target.copy()
        self._arm_velocity = np.zeros(7)
        self._approach = None
        self._drive_arm()

    # what a tree may know ------------------------------------------------------------------
    def named_poses(self) -> dict[str, Pose]:
        """Nominal poses a tree can name: ``W1`` (a TCP target grasping the wire 2.5 cm
        behind the ferrule, fingers across it, TCP x towards the wire's root), ``W1.ferrule``
        (the ferrule's root end, x out of the tip), ``X1.1`` (the hole's mouth, x along the
        hole axis), ``inspection`` (the TCP target presenting a grasped wire to the side
        camera)."""
        assert self.scene is not None
        poses: dict[str, Pose] = {}
        rack = self.scene_config.get("rack", {})
        for name, slot in self.scene.wires.items():
            grasp, ferrule_root = grasp_and_ferrule(slot.nominal_root, slot.spec, rack.get("grasp_back", 0.025))
            poses[name] = Pose.from_matrix(grasp)
            poses[f"{name}.ferrule"] = Pose.from_matrix(ferrule_root)
        for name, terminal in self.scene.terminals.items():
            poses[name] = Pose.from_matrix(terminal.nominal)
        inspection = self.scene_config.get("inspection")
        if inspection:
            # Presenting the wire to the side camera: TCP z down, x towards +x (the grasp's turn).
            poses["inspection"] = Pose.from_matrix(transform(rot_x(math.pi), inspection["tcp"]))
        return poses

    def wire_diameters(self) -> dict[str, float]:
        """Each wire's insulation diameter, m, from the scene file."""
        return wire_diameters(self.scene_config)

    def cell_model(self) -> list[CellBody]:
        """The cell's static bodies as the cell model knows them (DESIGN §5): the table, the
        rack and each terminal block as a box at its nominal pose (and its housing's face as
        a plate), from the scene file; not
        where the seed really put the blocks, and no holes (a wire goes into one only under
        the servo, which the path check does not plan)."""
        config = self.scene_config
        table = config["table"]["size"]
        bodies = [CellBody("table", tuple(table), transform(np.eye(3), [0.35, 0.0, -table[2] / 2]))]
        if "rack" in config:
            rack = config["rack"]
            bodies.append(CellBody("rack", tuple(rack["size"]), transform(np.eye(3), rack["center"])))
        rail = config.get("din_rail")
        if rail and self.scene is not None:
            depth = rail["hole_depth"] + BLOCK_WALL_M
            outer = rail["hole_size"] + 2 * BLOCK_WALL_M
            for name, terminal in self.scene.terminals.items():
                centre = terminal.nominal.copy()  # x into the block from the mouth
                centre[:3, 3] += centre[:3, 0] * depth / 2
                bodies.append(CellBody(f"terminal block {name}", (depth, outer, outer), centre))
                face = terminal.nominal.copy()  # the housing's face around the mouth
                face[:3, 3] += face[:3, 0] * BLOCK_WALL_M / 2
                side = 2 * FACE_HALF_M
                bodies.append(CellBody(f"terminal face {name}", (BLOCK_WALL_M, side, side), face))
        return bodies

    @property
    def robot_urdf(self) -> Path:
        return panda_urdf()

    @property
    def home_rad(self) -> np.ndarray:
        return self.robot.home_rad.copy() if self._started else np.array(self.scene_config["robot"]["home_rad"])
