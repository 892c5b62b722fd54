"""Motion: kinematics and IK (Pinocchio), jerk-limited trajectories (Ruckig), and the
executor that streams one joint setpoint per tick, planned motions or a Cartesian servo."""

from .executor import MotionExecutor
from .handle import MotionHandle
from .kinematics import Kinematics, Unreachable
from .protocol import Motion
from .servo import CartesianServo, ServoRefused, ServoStep
from .trajectory import JointTrajectory, Limits, plan_joint, plan_linear, plan_stop

__all__ = [
    "CartesianServo",
    "JointTrajectory",
    "Kinematics",
    "Limits",
    "Motion",
    "MotionExecutor",
    "MotionHandle",
    "ServoRefused",
    "ServoStep",
    "Unreachable",
    "plan_joint",
    "plan_linear",
    "plan_stop",
]
