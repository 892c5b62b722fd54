"""Arm kinematics with Pinocchio: frame poses, Jacobians and inverse kinematics.

The model is the one URDF the simulator also loads (``robot_models/``), reduced to the arm
joints: every other joint (the fingers) is locked at its neutral position. The robot base
is the world origin. Frames on the fingers (``tactile_pad``) are therefore placed for
closed fingers; the TCP, flange, hand and hand-camera frames do not depend on them.

One :class:`Kinematics` owns one Pinocchio ``Data`` that every call reuses, so an instance
is not to be shared between threads.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from wiring_bt.errors import MotionRefused
from wiring_bt.robot import PANDA_ARM_JOINTS, panda_urdf

__all__ = ["Kinematics", "Unreachable"]

_LOCAL = pin.ReferenceFrame.LOCAL
_LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# Damped least squares (Nakamura & Hanafusa 1986) on the SE(3) log error. The damping is
# λ = λ0 + λ_e·|e|² (Sugihara 2011, "Solvability-unconcerned inverse kinematics by the
# Levenberg–Marquardt method"): tiny near the solution for fast final convergence, larger
# far from it so the steps stay sane near singularities. Tuned on the 1000 random Panda
# poses of benchmarks/motion.py (seed 0) solved from home: 87.5 % converge without a
# restart (median 7 steps), 99.4 % with 8 restarts, all with 16 (the default).
_DAMPING = 1e-6  # λ0, unit of |e|² (m² and rad² mixed, as log6 is)
_ERROR_DAMPING = 0.01  # λ_e, dimensionless
# The largest change of any joint in one step, rad: a full Gauss-Newton step from far away
# overshoots; this cap keeps the iteration on the local branch (tuned as above).
_MAX_STEP_RAD = 0.8
# An attempt is given up when the error has not shrunk by this factor over this many
# steps: it is stuck against a joint limit or in a local minimum, and a restart is cheaper.
_STALL_FACTOR = 0.5
_STALL_STEPS = 10
# The reach estimate (largest distance from the shoulder to a frame over the joint space)
# comes from projected gradient ascent from a few random starts, ≈ 15 ms per frame. On the
# Panda it is within 0.01 mm of a 4x longer, 20x costlier search (TCP 0.9474 m, flange
# 0.8579 m: the datasheet's 855 mm reach) and above the best of 20 000 random samples; the
# margin (m) covers what it might miss elsewhere.
_REACH_MARGIN_M = 0.005
_REACH_STARTS = 16
_REACH_STEPS = 60

_IDENTITY3 = np.eye(3)


class Unreachable(MotionRefused):
    """No joint configuration puts the frame at the target (or the path cannot be followed).

    Attributes:
        reason: what is wrong, in words a user can act on (also ``str(exc)``).
    """


class Kinematics:
    """Forward and inverse kinematics of the arm, from the project URDF.

    Args:
        urdf_path: the URDF; the bundled Panda (:func:`wiring_bt.robot.panda_urdf`) by default.
        arm_joints: the actuated joints, in URDF (model) order; every other joint is locked.

    Raises:
        ValueError: a joint is unknown, not a single-axis joint, or out of model order.
    """

    def __init__(self, urdf_path: Path | None = None, arm_joints: Sequence[str] = PANDA_ARM_JOINTS):
        path = Path(urdf_path) if urdf_path is not None else panda_urdf()
        full = pin.buildModelFromUrdf(str(path))
        known = list(full.names[1:])
        unknown = [name for name in arm_joints if name not in known]
        if unknown:
            raise ValueError(f"unknown joint(s) {', '.join(unknown)} in {path.name} (known: {', '.join(known)})")
        locked = [full.getJointId(name) for name in known if name not in arm_joints]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        if list(model.names[1:]) != list(arm_joints):
            raise ValueError(f"arm_joints must follow the model order {list(model.names[1:])}, got {list(arm_joints)}")
        if model.nq != len(arm_joints) or model.nv != len(arm_joints):
            raise ValueError("every arm joint must have exactly one degree of freedom")
        self.model = model
        self._data = model.createData()
        self.joint_names: tuple[str, ...] = tuple(arm_joints)
        self.lower_rad = _read_only(model.lowerPositionLimit)
        self.upper_rad = _read_only(model.upperPositionLimit)
        self.velocity_limit_rad_s = _read_only(model.velocityLimit)
        # The first joint's origin lies on its own axis, so its distance to any frame does
        # not depend on that joint: the natural centre of the reach sphere (the Panda's shoulder).
        self.shoulder_m = _read_only(model.jointPlacements[1].translation)
        self._frame_ids: dict[str, int] = {}
        self._reach_m: dict[int, float] = {}
        self._identity6 = np.eye(6)

    @property
    def dof(self) -> int:
        return self.model.nq

    @property
    def frame_names(self) -> tuple[str, ...]:
        """Names of the link and tool frames (``tcp``, ``flange``, ...), in model order."""
        kinds = (pin.FrameType.BODY, pin.FrameType.OP_FRAME)
        return tuple(f.name for f in self.model.frames if f.type in kinds)

    def frame_pose(self, q: np.ndarray, frame: str = "tcp") -> np.ndarray:
        """World pose of a frame.

        Args:
            q: (7,) joint positions, rad.
            frame: a frame of the URDF.

        Returns:
            (4, 4) homogeneous transform, world (= robot base) frame.

        Raises:
            ValueError: unknown frame or wrong shape of q.
        """
        frame_id = self._frame_id(frame)
        pin.forwardKinematics(self.model, self._data, self._as_q(q))
        return pin.updateFramePlacement(self.model, self._data, frame_id).homogeneous

    def frame_jacobian(self, q: np.ndarray, frame: str = "tcp") -> np.ndarray:
        """Geometric Jacobian of a frame, at the frame origin, in world-aligned axes.

        Args:
            q: (7,) joint positions, rad.
            frame: a frame of the URDF.

        Returns:
            (6, 7): rows [linear velocity (m/s); angular velocity (rad/s)] per joint rate (rad/s).

        Raises:
            ValueError: unknown frame or wrong shape of q.
        """
        frame_id = self._frame_id(frame)
        pin.computeJointJacobians(self.model, self._data, self._as_q(q))
        pin.updateFramePlacement(self.model, self._data, frame_id)
        return pin.getFrameJacobian(self.model, self._data, frame_id, _LOCAL_WORLD_ALIGNED)

    def max_reach_m(self, frame: str = "tcp") -> float:
        """Largest distance from the shoulder (:attr:`shoulder_m`) the frame can be at, m.

        A slight over-estimate (by design), computed once per frame.
        """
        return self._max_reach(self._frame_id(frame))

    def check_reach(self, target: np.ndarray, frame: str = "tcp") -> None:
        """Fail fast for a target farther from the shoulder than the frame can ever be.

        Args:
            target: (4, 4) desired world pose of the frame (only its position matters).
            frame: the frame to place.

        Raises:
            Unreachable: the target is beyond the reach sphere, by how much in the reason.
            ValueError: unknown frame, target not a rigid transform.
        """
        self._check_reach(_as_se3(target).translation, self._frame_id(frame), frame)

    def ik(
        self,
        target: np.ndarray,
        q_seed: np.ndarray,
        frame: str = "tcp",
        position_tol_m: float = 1e-5,
        angle_tol_rad: float = 1e-4,
        max_iterations: int = 100,
        restarts: int = 16,
        rng_seed: int = 0,
    ) -> np.ndarray:
        """Joint positions that put ``frame`` at ``target``, within the joint limits.

        Damped least squares on the SE(3) log error ``log6(current⁻¹·target)`` with the
        body-frame Jacobian, each step clamped to the joint limits. The first attempt starts
        at the seed (a small-step iteration from there ends near it, so nearby solutions
        are preferred); when it fails, restarts begin at random configurations within the
        limits, drawn from ``numpy.random.default_rng(rng_seed)``, so a call is deterministic.

        Args:
            target: (4, 4) desired world pose of the frame.
            q_seed: (7,) joint positions to start from, rad (clamped into the limits).
            frame: the frame to place.
            position_tol_m: accepted position error, m.
            angle_tol_rad: accepted orientation error, rad.
            max_iterations: steps per attempt.
            restarts: attempts from random configurations after the seeded one (16 solve
                all 1000 benchmark poses; a target no attempt reaches costs ≈ 10–30 ms).
            rng_seed: seed of the restart configurations.

        Returns:
            (7,) joint positions, rad, within the limits.

        Raises:
            Unreachable: the target is beyond the reach of the arm, or no attempt converged.
            ValueError: unknown frame, target not a rigid transform, wrong shape of q_seed.
        """
        frame_id = self._frame_id(frame)
        goal = _as_se3(target)
        seed = np.clip(self._as_q(q_seed), self.lower_rad, self.upper_rad)
        self._check_reach(goal.translation, frame_id, frame)
        tolerances = (position_tol_m * position_tol_m, angle_tol_rad * angle_tol_rad)
        solution, best = self._solve(goal, seed, frame_id, tolerances, max_iterations)
        if solution is not None:
            return solution
        rng = np.random.default_rng(rng_seed)
        for _ in range(restarts):
            start = rng.uniform(self.lower_rad, self.upper_rad)
            solution, error = self._solve(goal, start, frame_id, tolerances, max_iterations)
            if solution is not None:
                return solution
            if error[0] < best[0]:
                best = error
        position_mm, angle_deg = self._pose_error(goal, best[1], frame_id)
        attempts = f"after {restarts} restarts" if restarts else "from the seed (no restarts)"
        raise Unreachable(
            f"no solution within joint limits {attempts} (best error {position_mm:.1f} mm, {angle_deg:.1f}°)"
        )

    # -- internals -----------------------------------------------------------------------

    def _solve(
        self,
        goal: pin.SE3,
        start: np.ndarray,
        frame_id: int,
        tolerances: tuple[float, float],
        max_iterations: int,
    ) -> tuple[np.ndarray | None, tuple[float, np.ndarray]]:
        """One attempt: (solution or None, (best squared error, configuration of it))."""
        model, data, lower, upper, identity6 = (
            self.model,
            self._data,
            self.lower_rad,
            self.upper_rad,
            self._identity6,
        )
        position_tol_sq, angle_tol_sq = tolerances
        q = start.copy()
        best_error_sq, best_q = np.inf, q.copy()
        stall_reference_sq = np.inf
        # Whether a joint sits on a limit: only then is the (costly) blocked-joint test run.
        at_limit = bool((q <= lower).any() or (q >= upper).any())
        solve = np.linalg.solve
        for step in range(max_iterations + 1):
            pin.computeJointJacobians(model, data, q)
            error = pin.log6(pin.updateFramePlacement(model, data, frame_id).actInv(goal)).vector
            # log6's linear part equals the position error rotated into the frame up to
            # second order in the angle, which is ≤ angle_tol here. Python floats: cheaper
            # than numpy scalars for six numbers.
            e0, e1, e2, e3, e4, e5 = error.tolist()
            position_sq = e0 * e0 + e1 * e1 + e2 * e2
            angle_sq = e3 * e3 + e4 * e4 + e5 * e5
            if position_sq <= position_tol_sq and angle_sq <= angle_tol_sq:
                return q, (0.0, q)
            error_sq = position_sq + angle_sq
            if error_sq < best_error_sq:
                best_error_sq, best_q = error_sq, q.copy()
            if step % _STALL_STEPS == 0:
                if error_sq > _STALL_FACTOR * stall_reference_sq:
                    break
                stall_reference_sq = error_sq
            if step == max_iterations:
                break
            jacobian = pin.getFrameJacobian(model, data, frame_id, _LOCAL)
            damped = identity6 * (_DAMPING + _ERROR_DAMPING * error_sq)
            dq = jacobian.T @ solve(jacobian @ jacobian.T + damped, error)
            if at_limit:
                # A joint held at a limit that the step pushes further out takes no part in
                # this step: solving again without it lets the others make up the motion,
                # instead of the clamp silently eating part of the step (with 8 restarts
                # it lifted the success on random poses from ≈ 98 % to 99.4 %).
                blocked = ((q <= lower) & (dq < 0.0)) | ((q >= upper) & (dq > 0.0))
                if blocked.any():
                    jacobian = jacobian.copy()
                    jacobian[:, blocked] = 0.0
                    dq = jacobian.T @ solve(jacobian @ jacobian.T + damped, error)
            largest = np.abs(dq).max()
            if largest > _MAX_STEP_RAD:
                dq *= _MAX_STEP_RAD / largest
            q += dq
            at_limit = bool((q <= lower).any() or (q >= upper).any())
            if at_limit:
                np.minimum(np.maximum(q, lower, out=q), upper, out=q)
        return None, (best_error_sq, best_q)

    def _check_reach(self, position_m: np.ndarray, frame_id: int, frame: str) -> None:
        distance_m = float(np.linalg.norm(position_m - self.shoulder_m))
        reach_m = self._max_reach(frame_id)
        if distance_m > reach_m:
            excess_m = distance_m - reach_m
            excess = f"{excess_m:.2f} m" if excess_m >= 0.01 else f"{1e3 * excess_m:.1f} mm"
            raise Unreachable(
                f"target {format_point_m(position_m)} is {excess} beyond the arm's reach "
                f"(frame '{frame}' reaches {reach_m:.2f} m from the shoulder)"
            )

    def _pose_error(self, goal: pin.SE3, q: np.ndarray, frame_id: int) -> tuple[float, float]:
        """(position error mm, orientation error degrees) of the frame at q."""
        pin.forwardKinematics(self.model, self._data, q)
        current = pin.updateFramePlacement(self.model, self._data, frame_id)
        position_mm = 1e3 * float(np.linalg.norm(goal.translation - current.translation))
        angle_deg = float(np.degrees(np.linalg.norm(pin.log3(current.rotation.T @ goal.rotation))))
        return position_mm, angle_deg

    def _max_reach(self, frame_id: int) -> float:
        if frame_id not in self._reach_m:
            self._reach_m[frame_id] = self._estimate_reach(frame_id) + _REACH_MARGIN_M
        return self._reach_m[frame_id]

    def _estimate_reach(self, frame_id: int) -> float:
        """Projected gradient ascent of |frame - shoulder| from a few seeded starts, m."""
        model, data = self.model, self._data
        rng = np.random.default_rng(0)
        best_m = 0.0
        for start in rng.uniform(self.lower_rad, self.upper_rad, size=(_REACH_STARTS, self.dof)):
            q = start
            for step in range(_REACH_STEPS):
                pin.computeJointJacobians(model, data, q)
                offset = pin.updateFramePlacement(model, data, frame_id).translation - self.shoulder_m
                best_m = max(best_m, float(np.linalg.norm(offset)))
                gradient = pin.getFrameJacobian(model, data, frame_id, _LOCAL_WORLD_ALIGNED)[:3].T @ offset
                norm = np.linalg.norm(gradient)
                if norm < 1e-12:
                    break
                # Coarse steps to climb, then fine ones to settle on the maximum (rad).
                step_rad = 0.2 if step < _REACH_STEPS // 2 else 0.04
                q = np.clip(q + step_rad * gradient / norm, self.lower_rad, self.upper_rad)
            pin.forwardKinematics(model, data, q)
            offset = pin.updateFramePlacement(model, data, frame_id).translation - self.shoulder_m
            best_m = max(best_m, float(np.linalg.norm(offset)))
        return best_m

    def _frame_id(self, frame: str) -> int:
        frame_id = self._frame_ids.get(frame)
        if frame_id is None:
            if frame not in self.frame_names:
                raise ValueError(f"unknown frame '{frame}' (known: {', '.join(self.frame_names)})")
            frame_id = self._frame_ids[frame] = self.model.getFrameId(frame)
        return frame_id

    def _as_q(self, q: np.ndarray) -> np.ndarray:
        array = np.asarray(q, dtype=float)
        if array.shape != (self.dof,):
            raise ValueError(f"joint positions must have shape ({self.dof},), got {array.shape}")
        return array


def format_point_m(point_m: np.ndarray) -> str:
    """A position for a message: "(0.46, 0.00, 0.40) m" (cm resolution, no "-0.00")."""
    return "(" + ", ".join(f"{round(float(c), 2) + 0.0:.2f}" for c in point_m) + ") m"


def _as_se3(target: np.ndarray) -> pin.SE3:
    """A (4, 4) rigid transform as a Pinocchio SE3; ValueError if it is not one."""
    matrix = np.asarray(target, dtype=float)
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        raise ValueError(f"target must be a finite (4, 4) homogeneous transform, got shape {matrix.shape}")
    rotation = matrix[:3, :3]
    # Orthonormal columns and a positive determinant (a rotation, not a reflection). Spelled
    # out: np.allclose and np.linalg.det cost ~15 µs together, as much as an IK iteration.
    (a, b, c), (d, e, f), (g, h, i) = rotation.tolist()
    determinant = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if np.abs(rotation.T @ rotation - _IDENTITY3).max() > 1e-6 or determinant <= 0.0:
        raise ValueError("target rotation (upper-left 3x3) is not a proper rotation matrix")
    return pin.SE3(rotation.copy(), matrix[:3, 3].copy())


def _read_only(values: np.ndarray) -> np.ndarray:
    array = np.array(values, dtype=float)
    array.setflags(write=False)
    return array
