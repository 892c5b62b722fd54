"""One way between PyBullet's (position, quaternion) pairs and (4, 4) homogeneous poses."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pybullet as p

from wiring_bt.backend import Pose


def matrix(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """The (4, 4) pose of a PyBullet position and xyzw quaternion."""
    pose = np.eye(4)
    pose[:3, :3] = np.array(p.getMatrixFromQuaternion(quaternion_xyzw)).reshape(3, 3)
    pose[:3, 3] = position
    return pose


def position_quaternion(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """PyBullet's (position, xyzw quaternion) of a (4, 4) pose."""
    return np.asarray(pose)[:3, 3].tolist(), Pose.from_matrix(pose).quaternion_xyzw.tolist()


def link_frame_pose(client: int, body: int, link: int) -> np.ndarray:
    """World pose of a link's URDF frame (the base's for link -1)."""
    if link < 0:
        return matrix(*p.getBasePositionAndOrientation(body, physicsClientId=client))
    state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    return matrix(state[4], state[5])


def link_com_pose(client: int, body: int, link: int) -> np.ndarray:
    """World pose of a link's centre-of-mass (inertial) frame: where constraints and
    external forces are framed (the base's position is its centre of mass)."""
    if link < 0:
        return matrix(*p.getBasePositionAndOrientation(body, physicsClientId=client))
    state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    return matrix(state[0], state[1])
