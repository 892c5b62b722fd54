"""Tactile-force data as in thesis §4.3.1, in the simulator.

Each grasp: pick a straight wire (W1 or W2, 2 or 3.5 mm) at a varied offset along it and
across the pads (from their middle to the fingertips' row, as the tree's grasps leave it), lift
it, tare the pad; then press the ferrule on a board along +x, ±y, ±z of the wire-terminal
frame {wt} (x out of the tip, y the pads' normal, as the TCP's y, z completing it: the
plane {y, z} parallel to the gripper's; the thesis' sixth move, -x, needs something that
pulls the tip, which a board cannot), slowly (2 mm/s), each press
2.5 mm past the first touch, held, and back. Every tactile sample (25 ms) is recorded with
the force the ferrule presses on the board with (its contacts' normal and friction forces),
in the tool frame, bias (the reading before the press) removed, smoothed by a 5-sample
moving average: the ground truth. (Not the simulated wrist F/T, which the thesis used: it
reads only 0.14 N of a 0.76 N push along the fingers' closing axis, measured, while the
pads' normal forces shift by ±0.38 N; the fingers' gear constraint carries that load, and
Bullet's joint sensor does not see constraint forces.) The presses run at the contact
step insertion uses (the backend's ``contact_time_step``), the moves between them at the
scene's step.

Deterministic: grasp k of a run is the world of seed ``seed * 100000 + k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from ..poses import position_quaternion

# Where the presses happen: the TCP straight down, the wire pointing +x, clear of everything.
STATION = np.array([[1.0, 0.0, 0.0, 0.45], [0.0, -1.0, 0.0, -0.15], [0.0, 0.0, -1.0, 0.30], [0.0, 0.0, 0.0, 1.0]])
# Small, so that only the ferrule's end of the wire meets it: the fingers, 17 mm and more
# behind the ferrule's root, stay clear of it.
BOARD_HALF = (0.012, 0.012, 0.01)
# How far above the wire's axis the TCP closes: where across the pads the wire then lies.
# The tree's grasps leave it anywhere from the pads' middle (rows 1-2, the harness's grasp at
# the axis) to the fingertips' row (switchgear seed 0's W2 retries: rows 0-1 read 2.74 and
# 0.47 N, as a grasp 6-7 mm above the axis does). Trained on the middle alone, the RNN read
# W2 pushed back at the fingertips' row, sliding 5.5 mm in the fingers under 2.4 N of pad
# shear, as 0-1 N (hole_misaligned:mm=2.5 on X1.2, traced): the push went on blind.
ABOVE_AXIS_M = (-0.001, 0.007)
APPROACH_M = 0.004  # start this far from the board (the wire flexes as the hand turns)
SEARCH_M = 0.012  # the farthest it goes looking for the touch
TOUCH_N = 0.3  # the wrist force that says the ferrule touched
PRESS_M = 0.0025  # past the first touch
SPEED_M_S = 0.002
HOLD_S = 0.4
BIAS_S = 0.3
SMOOTH = 5
# The ferrule moves along these (the board pushes back against it). Not -x: a board cannot
# pull a ferrule out of the fingers; an insertion's axial force is always the tip pushed back.
DIRECTIONS = ("+x", "+y", "-y", "+z", "-z")


@dataclass
class Press:
    """One press: its direction in {wt}, the taxel frames and the true force (tool frame, N)."""

    grasp: int
    wire: str
    direction: str
    taxels_n: np.ndarray  # (T, 16)
    force_n: np.ndarray  # (T, 3), in the TCP frame: what the ferrule presses on the board with


def _board(client: int, contact: np.ndarray, u: np.ndarray) -> int:
    """A small static board whose face, normal to ``u``, stands APPROACH_M ahead of
    ``contact`` along ``u`` (the ferrule will move along ``u`` into it)."""
    z = -u / np.linalg.norm(u)  # the face's outward normal
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    pose[:3, 3] = contact + u * (APPROACH_M + BOARD_HALF[2])
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=BOARD_HALF, physicsClientId=client)
    visual = p.createVisualShape(
        p.GEOM_BOX, halfExtents=BOARD_HALF, rgbaColor=[0.6, 0.5, 0.4, 1], physicsClientId=client
    )
    position, quaternion = position_quaternion(pose)
    return p.createMultiBody(0.0, shape, visual, position, quaternion, physicsClientId=client)


def _wire_frame(tcp: np.ndarray, ferrule: np.ndarray) -> np.ndarray:
    """{wt}: x along the ferrule out of the tip, y the TCP's y (pads' normal), z = x × y."""
    x = ferrule[:3, 0] / np.linalg.norm(ferrule[:3, 0])
    y = tcp[:3, 1] - x * (tcp[:3, 1] @ x)
    y /= np.linalg.norm(y)
    frame = np.eye(4)
    frame[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    frame[:3, 3] = ferrule[:3, 3]
    return frame


def collect_presses(
    seed: int, above_axis_m: float | None = None, directions: tuple[str, ...] = DIRECTIONS
) -> list[Press]:
    """The presses of one grasp (one per direction that completed) in the world of
    ``seed``; empty if the grasp failed. ``above_axis_m`` (else drawn) and ``directions``
    pin a grasp for a check of the shipped networks."""
    from sim.harness import World

    rng = np.random.default_rng([seed, 0xF0CE])
    world = World(seed=seed)
    try:
        backend = world.backend
        wire = str(rng.choice(["W1", "W2"]))
        toward_tip = float(rng.uniform(-0.008, 0.010))
        drawn = float(rng.uniform(*ABOVE_AXIS_M))
        above_axis = drawn if above_axis_m is None else above_axis_m
        world.pick(wire, force_n=3.0, lift_m=0.10, toward_tip_m=toward_tip, above_axis_m=above_axis)
        if backend.grasped_wire != wire:
            return []
        ferrule_len = world.wire(wire).spec.ferrule_length_m
        ferrule_radius = world.wire(wire).spec.ferrule_diameter_m / 2
        world.follow(world.motion.move_to_pose(STATION, speed=0.5))
        world.wait(0.3)
        presses: list[Press] = []
        for direction in directions:
            tcp = world.motion.frame_pose()
            wt = _wire_frame(tcp, world.wire(wire).ferrule_pose())
            axis = {"x": 0, "y": 1, "z": 2}[direction[1]]
            u = (1.0 if direction[0] == "+" else -1.0) * wt[:3, axis]  # the ferrule moves along u
            # The point that touches: the tip for +x, the middle of the ferrule's side else.
            if direction == "+x":
                contact = wt[:3, 3] + wt[:3, 0] * ferrule_len
            else:
                contact = wt[:3, 3] + wt[:3, 0] * (ferrule_len / 2) + u * ferrule_radius
            board = _board(backend.client, contact, u)
            backend.set_time_step(backend.contact_time_step_s)
            world.wait(0.2)
            backend.reset_tactile_offsets()  # read only what the press adds (thesis §4.3.1)
            rows = _press(world, tcp, u, board)
            backend.set_time_step(backend.free_time_step_s)
            p.removeBody(board, physicsClientId=backend.client)
            if backend.grasped_wire != wire:
                break
            if rows is not None:
                presses.append(Press(seed, wire, direction, *rows))
            world.follow(world.motion.move_to_pose(STATION, speed=0.5))
            world.wait(0.3)
        return presses
    finally:
        world.close()


def board_force(client: int, wire_body: int, board: int) -> np.ndarray:
    """(3,) world force the ferrule presses on the board with (normal and friction, N)."""
    total = np.zeros(3)
    for c in p.getContactPoints(bodyA=wire_body, bodyB=board, physicsClientId=client):
        # c[7]: the normal on the board, pointing to the wire; the wire pushes the other way.
        total -= c[9] * np.array(c[7]) + c[10] * np.array(c[11]) + c[12] * np.array(c[13])
    return total


def _press(world, start: np.ndarray, u: np.ndarray, board: int) -> tuple[np.ndarray, np.ndarray] | None:
    """A guarded press, streamed by the servo: down at 2 mm/s until the wrist feels the
    touch, PRESS_M further, held, and back up; the samples recorded from the start down."""
    from wiring_bt.motion import ServoRefused

    backend = world.backend
    wire_body = world.wire(backend.grasped_wire).body
    servo = world.motion.servo()
    step = SPEED_M_S * world.period_s
    taxels, forces, bias = [], [], []
    last, depth, touched_at, held, phase = -1.0, 0.0, None, 0, "bias"
    for _ in range(round(60.0 / world.period_s)):
        if phase == "bias" and len(bias) >= round(BIAS_S / 0.025):
            phase = "down"
        elif phase == "down":
            depth += step
            if touched_at is not None and depth >= touched_at + PRESS_M:
                phase = "hold"
            elif depth > SEARCH_M:
                break  # never touched
        elif phase == "hold":
            held += 1
            if held * world.period_s >= HOLD_S:
                phase = "up"
        elif phase == "up":
            depth -= step
            if depth <= 0.0:
                break
        target = start.copy()
        target[:3, 3] += u * depth
        try:
            servo.track(target)
        except ServoRefused:
            return None
        world.tick()
        frame = backend.tactile()
        if frame.time_s == last:
            continue
        last = frame.time_s
        tcp = world.motion.frame_pose(backend.joint_state().positions_rad)
        force_tcp = tcp[:3, :3].T @ board_force(backend.client, wire_body, board)
        if phase == "bias":
            bias.append(force_tcp)
            continue
        if p.getContactPoints(bodyA=backend.robot.body, bodyB=board, physicsClientId=backend.client):
            servo.stop()
            world.wait(0.1)
            return None  # the hand touched the board: not a press of the ferrule alone
        if touched_at is None and np.linalg.norm(force_tcp - np.mean(bias, axis=0)) > TOUCH_N:
            touched_at = depth
        taxels.append(frame.taxels_n.copy())
        forces.append(force_tcp)
    servo.stop()
    world.wait(0.1)
    if touched_at is None or not taxels:
        return None
    force = np.array(forces) - np.mean(bias, axis=0)
    kernel = np.ones(SMOOTH) / SMOOTH
    smoothed = np.column_stack([np.convolve(force[:, i], kernel, mode="same") for i in range(3)])
    return np.array(taxels), smoothed
