"""Where the robot description lives: one URDF for the simulator and for Pinocchio."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
# A comfortable configuration with the gripper pointing down over the work area.
PANDA_HOME_RAD = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785398])


def robot_models_dir() -> Path:
    """The ``robot_models/`` folder: the checkout's, or the installed wheel's copy."""
    here = Path(__file__).resolve().parent
    checkout = here.parent / "robot_models"
    return checkout if checkout.is_dir() else here / "robot_models"


def panda_urdf() -> Path:
    return robot_models_dir() / "panda" / "panda_wiring.urdf"
