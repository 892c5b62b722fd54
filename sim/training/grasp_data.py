"""Self-labelled grasps for the grasp classifier (thesis §2.5.3).

Each sample is one grasp in a fresh simulated cell: the robot grasps a wire somewhere
behind its terminal, sometimes too close to the tip and sometimes with the fingers pitched
in the pads' plane (what a bad grasp looks like: made by where and how the fingers close,
the wire only ever touched by them), records the tactile frame once the fingers have
closed, lifts the wire, shows it to the side camera, and labels the grasp with ĥ: whether
the side camera measures the terminal inside the admissible region
(:func:`skills.perception.side_view.admissible`). The label comes from the camera, not
from what was intended, as the thesis' classifier was "self-trained over the outcomes" of
the pose-correction module. A grasp whose wire left the fingers by the time it reached
the camera (the pads unloaded) is no grasp at all: it is kept, marked ``lost``, and the
trainer counts it apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from skills.grasp import grasp_target
from skills.perception.side_view import admissible, measure_in_gripper
from skills.perception.terminal_frame import NoTerminal
from wiring_bt.backend import BackendConfig
from wiring_bt.drive import Driver
from wiring_bt.faults import FaultPlan
from wiring_bt.motion.kinematics import Unreachable

# The admissible region the labels use: the working region of thesis §2.6 (m within ±20°,
# d ≤ 50 mm) and a terminal protruding beyond the fingers (d ≥ 20 mm).
MIN_DISTANCE_M, MAX_DISTANCE_M, MAX_ANGLE_RAD = 0.02, 0.05, math.radians(20.0)
WIRES = ("W1", "W2", "W3", "W4")
LOST_BELOW_N = 0.5  # pad normal force at the side camera below this: the wire left the fingers


@dataclass(frozen=True)
class GraspSample:
    """One labelled grasp: taxels (16,) N, ĥ, and what was measured and intended.

    ``distance_m`` and ``angle_rad`` are the side camera's d and m (NaN when it sees no
    terminal beyond the fingers); ``intended_distance_m`` where the grasp was aimed, from
    the true tip.
    """

    taxels_n: np.ndarray
    good: bool
    distance_m: float
    angle_rad: float
    wire: str
    intended: str
    intended_distance_m: float = float("nan")
    pad_load_n: float = float("nan")  # the pad's normal force at the side camera
    lost: bool = False  # the wire had left the fingers by then (or was never reached)
    reached: bool = True  # False: the arm could not make this approach (no grasp at all)
    grip_width_m: float = float("nan")  # the fingers' opening once closed (their encoders)


def _intent(rng: np.random.Generator, kind: str | None = None) -> tuple[str, float, float]:
    """(kind, distance from the tip m, tilt deg): mostly good grasps, some short, some tilted.

    ``kind`` forces one: ``good``, ``short``, ``tilted``, or ``on_ferrule`` (pads on the
    ferrule alone; never drawn at random, see below).
    """
    roll = rng.random() if kind is None else {"good": 0.0, "short": 0.6, "tilted": 0.9, "on_ferrule": 2.0}[kind]
    if roll < 0.5:
        return "good", rng.uniform(0.030, 0.047), rng.uniform(-8.0, 8.0)
    if roll < 0.75:
        # The pads straddle the ferrule's root: the ferrule, thicker than the insulation,
        # bears on the tip-side part of the pad alone. (From 12 mm down to 8 mm the pads sit
        # on the ferrule alone, a whole line across them as in a good grasp: a flat pad cannot
        # tell, see benchmarks/detect.py; correct_pose's side camera still refuses it.)
        return "short", rng.uniform(0.012, 0.018), rng.uniform(-5.0, 5.0)
    if roll < 1.0:
        # Pitched 32-45° as the fingers close: pressed onto the rack, the wire bends and ends
        # 20-40° off in the fingers (measured by the side camera, which labels it).
        return "tilted", rng.uniform(0.032, 0.045), float(rng.choice([-1.0, 1.0]) * rng.uniform(32.0, 45.0))
    return "on_ferrule", rng.uniform(0.008, 0.012), rng.uniform(-5.0, 5.0)


def collect_grasp(backend_factory: Callable[[BackendConfig], Any], seed: int, kind: str | None = None) -> GraspSample:
    """One grasp in a fresh world of seed ``seed``, of a random kind unless ``kind`` is given."""
    rng = np.random.default_rng([seed, 0x6A5B])
    backend = backend_factory(BackendConfig(kind="pybullet", scene="switchgear", seed=seed))
    backend.start(FaultPlan())
    try:
        robot = Driver(backend)
        wire = str(rng.choice(WIRES))
        truth = {t["wire"]: t for t in backend.labelling_truth()}[wire]
        kind, distance, tilt = _intent(rng, kind)
        axis = truth["tip"] - truth["root"]
        pose = np.eye(4)
        pose[:3, 0] = axis / np.linalg.norm(axis)
        pose[:3, 3] = truth["tip"]
        target = grasp_target(pose, distance)
        target[1, 3] += rng.uniform(-0.0015, 0.0015)  # a little off-centre across the pads
        # Pitched about the closing axis (TCP y): the fingers meet the wire at that angle
        # in the pads' plane (positive: the root side up).
        a = math.radians(tilt)
        pitch = np.array(
            [[math.cos(a), 0, math.sin(a), 0], [0, 1, 0, 0], [-math.sin(a), 0, math.cos(a), 0], [0, 0, 0, 1]]
        )
        target = target @ pitch
        above = target.copy()
        above[2, 3] += 0.03
        # The arm is put above the wire (free space) to save the approach's time; from
        # there it moves, and only the fingers ever touch the wire.
        try:
            robot.teleport(robot.motion.kinematics.ik(above, backend.home_rad))
            backend.command_gripper(0.02, 20.0)
            robot.wait(0.3)
            robot.follow(robot.motion.move_linear(target, speed_m_s=0.05))
        except Unreachable:  # a pitched approach near a singularity: no grasp was made
            nothing = np.zeros(16)
            return GraspSample(nothing, False, math.nan, math.nan, wire, kind, distance, math.nan, True, False)
        backend.command_gripper(0.0, 3.0)
        robot.wait(0.6)
        taxels = backend.tactile().taxels_n.copy()
        width = float(backend.gripper_state().width_m)
        robot.move_by([0.0, 0.0, 0.05], speed_m_s=0.1)
        robot.move_to(backend.named_poses()["inspection"].matrix())
        robot.wait(0.1)
        load = float(backend.gripper_state().force_n)
        if load < LOST_BELOW_N:
            return GraspSample(
                taxels, False, float("nan"), float("nan"), wire, kind, distance, load, lost=True, grip_width_m=width
            )
        frame = backend.capture("side")
        try:
            measured = measure_in_gripper(frame, robot.tcp())
            good, _ = admissible(measured, MIN_DISTANCE_M, MAX_DISTANCE_M, MAX_ANGLE_RAD)
            d, m = measured.distance_m, measured.angle_rad
        except NoTerminal:
            good, d, m = False, float("nan"), float("nan")  # nothing beyond the fingers
        return GraspSample(taxels, bool(good), d, m, wire, kind, distance, load, grip_width_m=width)
    finally:
        backend.close()
