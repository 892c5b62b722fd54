"""Ground truth for self-labelling and experiments: where the wires really are.

The thesis measured it once on the real cell by touching (eq. 2.1); the simulator knows it.
Only data collection, benchmarks and the harness read it: a tree never does (it knows the
nominal poses and must detect the rest).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .scene import Scene, rot_x, rot_z, transform


def wire_ends(scene: Scene) -> list[dict[str, Any]]:
    """Every wire end as it really is: name, good (not bad-crimped), tip and ferrule root
    (3,) world points, diameters."""
    truth = []
    for name, slot in scene.wires.items():
        ferrule = slot.wire.ferrule_pose()
        truth.append(
            {
                "wire": name,
                "good": not slot.spec.defective,
                "tip": slot.wire.tip_position(),
                "root": ferrule[:3, 3].copy(),
                "diameter_m": slot.spec.diameter_m,
                "ferrule_diameter_m": slot.spec.ferrule_diameter_m,
            }
        )
    return truth


def grasp_and_ferrule(root: np.ndarray, spec: Any, grasp_back_m: float) -> tuple[np.ndarray, np.ndarray]:
    """From a (straight) wire's root pose: the TCP grasp pose ``grasp_back_m`` behind the
    ferrule and the ferrule's root-end pose (x out of the tip)."""
    axis = root[:3, 0]
    ferrule_root = root[:3, 3] + axis * spec.segments * spec.segment_length_m
    grasp = ferrule_root - axis * grasp_back_m
    # Level, by the axis's heading alone: a round wire's roll about its own axis (free
    # on the rack) says nothing about how to grasp it.
    heading = rot_z(math.atan2(axis[1], axis[0]))
    # TCP z down, x along the wire towards its root: the fingers close across the
    # wire, and the wrist stays near its home turn (the wires point at the robot).
    return transform(heading @ rot_z(math.pi) @ rot_x(math.pi), grasp), transform(heading, ferrule_root)


def true_grasp_pose(scene: Scene, name: str) -> np.ndarray:
    """The TCP pose grasping wire ``name`` where it really lies: the nominal grasp on the
    straight wire whose ferrule lies where this one's does (a set free end is not where a
    straight one would be)."""
    slot = scene.wires[name]
    back = scene.config.get("rack", {}).get("grasp_back", 0.025)
    ferrule = slot.wire.ferrule_pose()
    root = ferrule.copy()
    root[:3, 3] -= ferrule[:3, 0] * slot.spec.segments * slot.spec.segment_length_m
    return grasp_and_ferrule(root, slot.spec, back)[0]
