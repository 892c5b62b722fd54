"""Detect what the cell model does not know: a contact monitor on the robot's own sensing.

Each tick while the arm moves, two estimates of what the world does to the robot:

- the wrist F/T: the force on the tool less what it read when the motion began (a held
  wire's weight, the sensor's bias);
- the external joint torques: the measured joint torques less what the dynamics model says
  the motion needs, ``τ_ext = τ − RNEA(q, q̇, q̈)`` (Pinocchio), with q̈ the change of the
  measured q̇ over the tick (the torques are the tick's mean, so the mean acceleration is
  what they drove). In free motion on the simulated Panda this stays within 0.3 N·m on
  every joint (measured); a hit on any link shows here, on the hand also at the wrist.

Either above its threshold is a contact. Thresholds are parameters (:class:`ContactLimits`)
with defaults well above free motion's figures; a skill that touches on purpose declares
its own (:meth:`MotionExecutor.expect_contact`), and is still stopped beyond them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from wiring_bt.backend import JointState, Wrench

__all__ = ["Contact", "ContactLimits", "ContactMonitor"]


@dataclass(frozen=True)
class ContactLimits:
    """What counts as a contact.

    Attributes:
        force_n: wrist force change since the motion began, N. Free motion with a held wire
            reads up to ~2 N (the hand's inertia at full acceleration).
        torque_nm: (7,) external torque per joint, N·m (free motion: below 0.3).
    """

    force_n: float = 10.0
    torque_nm: tuple[float, ...] = (6.0, 6.0, 6.0, 6.0, 3.0, 3.0, 3.0)

    def scaled(self, force_n: float) -> ContactLimits:
        """These limits with the wrist's at ``force_n`` and each joint's scaled alike (a
        force at the tool loads the joints in proportion): raised for a skill that touches
        on purpose, lowered for one that must be gentler than the default."""
        ratio = force_n / self.force_n
        return ContactLimits(float(force_n), tuple(t * ratio for t in self.torque_nm))


@dataclass(frozen=True, eq=False)
class Contact:
    """A contact the monitor saw: its peak so far and when it began (robot time, s)."""

    force_n: float
    torques_nm: np.ndarray
    joint: int | None  # 1-based joint whose torque tripped it (None: the wrist force did)
    began_s: float
    detected_s: float

    def describe(self) -> str:
        if self.joint is None:
            what = f"{self.force_n:.1f} N at the wrist"
        else:
            what = f"{abs(self.torques_nm[self.joint - 1]):.1f} N·m on joint {self.joint}"
            if self.force_n >= 1.0:
                what += f", {self.force_n:.1f} N at the wrist"
        return what


@dataclass
class ContactMonitor:
    """The external-torque and wrist-force watch of one arm.

    Args:
        model: the arm's Pinocchio model (the kinematics' reduced model: arm joints only).
        period_s: the control period, s.
        limits: the default thresholds.
    """

    model: pin.Model
    period_s: float
    limits: ContactLimits = field(default_factory=ContactLimits)

    def __post_init__(self) -> None:
        self._data = self.model.createData()
        self._previous_qd: np.ndarray | None = None
        self._tare: np.ndarray | None = None
        self._began_s: float | None = None
        self.peak_force_n = 0.0

    def reset(self) -> None:
        """A new motion: tare the wrist at its next reading."""
        self._previous_qd = None
        self._tare = None
        self._began_s = None
        self.peak_force_n = 0.0

    def external_torques(self, state: JointState) -> np.ndarray | None:
        """(n,) τ − RNEA(q, q̇, q̈), N·m; ``None`` on the first reading or without torques."""
        qd = np.asarray(state.velocities_rad_s, dtype=float)
        previous, self._previous_qd = self._previous_qd, qd.copy()
        if previous is None or state.torques_nm is None:
            return None
        qdd = (qd - previous) / self.period_s
        expected = pin.rnea(self.model, self._data, np.asarray(state.positions_rad, dtype=float), qd, qdd)
        return np.asarray(state.torques_nm, dtype=float) - expected

    def update(self, state: JointState, wrench: Wrench | None, limits: ContactLimits) -> Contact | None:
        """One tick: the contact if a threshold is crossed, else ``None``."""
        torques = self.external_torques(state)
        force = 0.0
        if wrench is not None and np.all(np.isfinite(wrench.force_n)):
            if self._tare is None:
                self._tare = np.array(wrench.force_n, dtype=float)
            force = float(np.linalg.norm(np.asarray(wrench.force_n) - self._tare))
        if torques is None:
            torques = np.zeros(self.model.nv)
        self.peak_force_n = max(self.peak_force_n, force)
        limit_t = np.asarray(limits.torque_nm, dtype=float)
        # Contact begins where either signal first passes half its limit.
        if self._began_s is None and (force > limits.force_n / 2 or np.any(np.abs(torques) > limit_t / 2)):
            self._began_s = state.time_s
        elif self._began_s is not None and force <= limits.force_n / 2 and np.all(np.abs(torques) <= limit_t / 2):
            self._began_s = None
        over = np.abs(torques) / limit_t
        if force <= limits.force_n and np.all(over <= 1.0):
            return None
        # Named by the wrist when it is over its limit (a sharp hit also spikes the torque
        # estimate through the acceleration term), else by the joint most over its own.
        joint = None if force > limits.force_n else int(np.argmax(over)) + 1
        began = self._began_s if self._began_s is not None else state.time_s
        return Contact(force, torques.copy(), joint, began, state.time_s)
