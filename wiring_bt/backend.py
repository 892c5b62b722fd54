"""The Backend protocol (DESIGN §6) and its value types.

A skill reaches the robot only through this protocol, so the same tree runs on the
simulator and on hardware. Only the runner calls :meth:`Backend.step`. Backends register
by name (entry-point group ``wiring_bt.backends``): a factory called with a
:class:`BackendConfig`, carrying the class attributes ``provides_robot`` and
``supported_faults``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from .errors import BackendError, UserError
from .faults import FaultPlan, Scope


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position (m) and unit quaternion (x, y, z, w), world frame unless named."""

    position_m: np.ndarray  # (3,)
    quaternion_xyzw: np.ndarray  # (4,)

    @staticmethod
    def from_matrix(matrix: np.ndarray) -> Pose:
        """From a (4, 4) homogeneous transform."""
        return Pose(np.array(matrix[:3, 3], dtype=float), _quaternion_from_rotation(matrix[:3, :3]))

    def matrix(self) -> np.ndarray:
        """The (4, 4) homogeneous transform."""
        x, y, z, w = self.quaternion_xyzw
        rotation = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        matrix = np.eye(4)
        matrix[:3, :3] = rotation
        matrix[:3, 3] = self.position_m
        return matrix


def _quaternion_from_rotation(r: np.ndarray) -> np.ndarray:
    # Shepperd's method: pick the largest of w, x, y, z for numerical stability.
    trace = np.trace(r)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    quaternion = np.array(q, dtype=float)
    return quaternion / np.linalg.norm(quaternion)


@dataclass(frozen=True)
class JointState:
    """Arm joint positions (rad) and velocities (rad/s), (n,) each, in URDF order, and the
    measured joint torques (N·m, the mean over the last control period; ``None`` from a
    robot that has no torque sensing)."""

    positions_rad: np.ndarray
    velocities_rad_s: np.ndarray
    time_s: float
    torques_nm: np.ndarray | None = None


@dataclass(frozen=True)
class GripperState:
    """Finger opening (m, between the pads) and the grip force (N)."""

    width_m: float
    force_n: float
    time_s: float


BLACK_LEVEL = 2.0  # mean pixel value (0-255) below which a frame counts as black


@dataclass(frozen=True)
class CameraFrame:
    """One image with what is needed to project into it.

    Attributes:
        camera: the camera's name (hand, side, top).
        image_rgb: (H, W, 3) uint8.
        K: (3, 3) intrinsics, pixels.
        T_world_cam: (4, 4) camera pose in the world frame (OpenCV axes: z forward, y down).
        time_s: robot time of capture.
        depth_m: (H, W) float32, only for labelling and tests.
        segmentation: (H, W) int32 body ids, only for labelling and tests.
    """

    camera: str
    image_rgb: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    time_s: float
    depth_m: np.ndarray | None = None
    segmentation: np.ndarray | None = None

    @property
    def is_black(self) -> bool:
        """Nothing in the picture (a camera that delivers black frames)."""
        return float(self.image_rgb.mean()) < BLACK_LEVEL


@dataclass(frozen=True)
class TactileFrame:
    """The 4×4 tactile pad: 16 taxel values (N), row-major, and when they were sampled."""

    taxels_n: np.ndarray  # (16,)
    time_s: float
    valid: bool = True


@dataclass(frozen=True)
class Wrench:
    """Wrist force (N) and torque (N·m), (3,) each: what the environment exerts on the tool,
    in the sensor frame (the hand frame for the Panda), with the tool's weight compensated."""

    force_n: np.ndarray
    torque_nm: np.ndarray
    time_s: float


@dataclass(frozen=True)
class BackendConfig:
    """How a backend is asked to start (tree ``backend:`` merged with the CLI flags)."""

    kind: str
    scene: str | None = None
    seed: int = 0
    gui: bool = False
    realtime: bool = False
    options: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Backend(Protocol):
    """The robot or simulator, as the runner and the skills see it."""

    name: ClassVar[str]
    provides_robot: ClassVar[bool]
    supported_faults: ClassVar[frozenset[str]]

    def start(self, faults: FaultPlan) -> None:
        """Ready the world (apply the fault plan) before the first tick."""

    def step(self, period_s: float) -> None:
        """Advance robot time by one control period (only the runner calls this)."""

    def time_s(self) -> float: ...

    def joint_state(self) -> JointState: ...

    def command_joints(self, positions_rad: np.ndarray) -> None:
        """Stream one joint-position setpoint, (n,) rad."""

    def command_gripper(self, width_m: float, force_n: float) -> None: ...

    def gripper_state(self) -> GripperState: ...

    def capture(self, camera: str) -> CameraFrame: ...

    def tactile(self) -> TactileFrame:
        """The latest tactile sample (the pad samples at 40 Hz)."""

    def wrist_wrench(self) -> Wrench: ...

    def safe_stop(self) -> None:
        """Bring the robot to rest and hold (after a failure, an exception or Ctrl-C)."""

    def close(self) -> None: ...

    def on_scope(self, scope: Scope) -> None:
        """Where the tree is now (for_each item, retry attempt): faults honour ``wire=``,
        ``terminal=`` and ``attempt=`` by it. The runner calls it on every change."""

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        """What the world did of itself since the last call (``fault.acted`` with the fault
        and what it did, ...); the runner logs them after every step."""


@runtime_checkable
class RobotBackend(Backend, Protocol):
    """A backend with an arm: what the motion layer and the skills need beyond the protocol."""

    @property
    def robot_urdf(self) -> Path:
        """The URDF the robot is built from (the motion layer loads the same file)."""

    @property
    def home_rad(self) -> np.ndarray:
        """The arm's home configuration, (7,) rad."""

    def named_poses(self) -> dict[str, Pose]:
        """Nominal TCP targets a tree may name (what a tree knows, never the truth)."""

    def wire_diameters(self) -> dict[str, float]:
        """Each wire's nominal insulation diameter, m (the cell's harness data)."""

    def reset_tactile_offsets(self) -> None:
        """Tare the tactile pad on its current load."""


BackendFactory = Callable[[BackendConfig], Backend]


class NullBackend:
    """``none``: a clock and nothing else, for trees of utility leaves (tests, dry runs)."""

    name: ClassVar[str] = "none"
    provides_robot: ClassVar[bool] = False
    supported_faults: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, config: BackendConfig):
        if config.scene is not None:
            raise UserError(f"backend 'none' has no scenes (got scene '{config.scene}')")
        if config.gui:
            raise UserError("backend 'none' has no window: --gui needs a simulator backend")
        self._time_s = 0.0

    def start(self, faults: FaultPlan) -> None:
        return None

    def step(self, period_s: float) -> None:
        self._time_s += period_s

    def time_s(self) -> float:
        return self._time_s

    def _no_robot(self, *args: Any, **kwargs: Any) -> Any:
        raise BackendError("backend 'none' has no robot")

    joint_state = command_joints = command_gripper = gripper_state = _no_robot
    capture = tactile = wrist_wrench = _no_robot

    def safe_stop(self) -> None:
        return None

    def close(self) -> None:
        return None

    def on_scope(self, scope: Scope) -> None:
        return None

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        return []
