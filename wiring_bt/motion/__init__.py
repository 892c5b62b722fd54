"""Motion: kinematics and IK (Pinocchio), jerk-limited trajectories (Ruckig), and the
executor that streams one joint setpoint per tick."""

from .executor import MotionExecutor, MotionHandle
from .kinematics import Kinematics, Unreachable
from .trajectory import JointTrajectory, Limits, plan_joint, plan_linear, plan_stop

__all__ = [
    "JointTrajectory",
    "Kinematics",
    "Limits",
    "MotionExecutor",
    "MotionHandle",
    "Unreachable",
    "plan_joint",
    "plan_linear",
    "plan_stop",
]
