"""The tactile insertion controller of thesis §4.4–4.5, discrete at T (§4.6).

Each period it takes the force f on the grasped wire (tool frame, the regressor's thresholded
estimate) and the tool pose, forms the error state e = [e_ρr, e_θy, e_θz, e_d] (eq. 4.1),
and updates the tool's target pose by M = M_ρ M_θ (base frame):

- translation along the hole axis x̄_h by ρ_r = ρ_r+ − ρ_r− − ρ*: a damped-forward step
  (eq. 4.2), a PI spring-backward step saturated in [0, 2Δ_a] (eq. 4.3–4.4), a feed-forward
  contact-force compensation ρ* = (k_rp + k_ri Δ_t) f_r*;
- rotation about ȳ_h and z̄_h through the hole's origin, M_θ = Q_h R_y(θ_y) R_z(θ_z) Q_h⁻¹
  (eq. 4.5), the angles PI actions on the force (eq. 4.6);
- and, not in the thesis (which takes the hole's pose as known, §4.5) and off by default
  (``k_lat = 0``), a lateral compliance: the tool moves across the hole axis along the
  lateral force beyond ε_θ, so that a hole known within ±1 mm takes a 4 mm ferrule with
  0.5 mm of clearance (a rotation about the nominal mouth barely moves a tip already there).

The integrals are over the last Δ_t seconds, ∫_0^{Δ_t} g(kT − τ) dτ ≈ Σ_{i=0}^{⌈Δ_t/T⌉} g(k − i) T,
as in §4.6. The task is done when every error lies in its ball (§4.6).

Two readings the thesis leaves to its frames, made explicit here:

- e_θy and e_θz are the force's components along z̄_h and ȳ_h (the force in the tool frame
  turned into the hole's frame by R_tl): the axes the rotations about ȳ_h and z̄_h correct.
- Signs: with positive gains both rotations turn the tool the way the contact force's
  moment about the hole's origin turns it (it complies): a force along +z̄_h on a tip short
  of the mouth turns the tool by +θ_y about ȳ_h, which moves the tip towards +z̄_h; one along
  +ȳ_h turns it by −θ_z about z̄_h, which moves the tip towards +ȳ_h. So θ_z enters R_z with
  a minus sign. Once the tip is past the mouth the moment's sense flips, and so do both
  turns (``tip_depth_m`` of :meth:`InsertionController.step`): measured on a 4 mm ferrule
  jammed 2.3 mm in (seed 1000, W2 in X1.2), the turns of the tip-short sense kept it at
  2.3 mm, the flipped ones took it to 5.1 mm.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

__all__ = ["Gains", "InsertionController", "SpiralSearch", "Step", "sat"]


def sat(x: float, low: float, high: float) -> float:
    """sat(x, x_min, x_max) of eq. 4.2 and 4.4."""
    return min(max(x, low), high)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class Gains:
    """The controller's parameters (thesis §4.5–4.6; the thesis gives f_r*, Δ_p* and T).

    Attributes:
        f_r: f_r*, the equilibrium contact force along the hole axis, N (thesis: 0).
        delta_p: Δ_p*, the desired tool-to-hole distance, m (thesis: 0.015; in this cell the
            skill derives it from the measured protrusion and the clamp's depth).
        delta_a: Δ_a, the largest forward step per period, m.
        k_f: how strongly lateral force slows the forward step, 1/N².
        beta: β of eq. 4.2 (> 1), 1/m.
        k_rp, k_ri: PI gains of the spring-backward step, m/N and m/(N·s).
        k_yp, k_yi, k_zp, k_zi: PI gains of the rotations about ȳ_h and z̄_h, rad/N and rad/(N·s).
        window_s: Δ_t, the integrals' window, s.
        period_s: T, s (thesis: 10 ms).
        ball_rho, ball_theta, ball_d: ε_ρr, ε_θy = ε_θz (N) and ε_d (m): done inside them.
        max_theta: the largest rotation per period, rad (a bound the thesis leaves implicit).
        max_turn: the largest rotation of the tool from its first target, in all, rad (a bound
            the thesis leaves implicit; ``inf``: none). The target it starts from is already
            turned onto the measured wire's end, so the turns correct what the side camera
            missed; a wire wedged in the hole, its tool off the axis, otherwise turns the tool
            on and on under the lasting force (measured: 26°, its rear swung 16 mm aside).
        k_lat: lateral compliance, m/N per period: the tool moves across the hole axis along
            the force's lateral part beyond ε_θ (not in the thesis, which takes the hole's
            pose as known; 0 by default, the thesis' controller). For a hole known only
            within a tolerance larger than the terminal's clearance.
        max_lateral_m: the largest lateral move per period, m; ``lateral_range_m``: in all.
            3.5 mm: a hole moved 3 mm (beyond the funnel and the clearance together) is found
            by the spiral ~1 mm from where the push stalled, and the compliance carries the
            tool the rest across; with 2 mm it ran out there, the wire bowed and wedged 4-6 mm in.
    """

    f_r: float = 0.0
    delta_p: float = 0.015
    delta_a: float = 0.00005
    k_f: float = 4.0
    beta: float = 2000.0
    k_rp: float = 0.00004
    k_ri: float = 0.0002
    k_yp: float = 0.0015
    k_yi: float = 0.004
    k_zp: float = 0.0015
    k_zi: float = 0.004
    window_s: float = 0.1
    period_s: float = 0.01
    ball_rho: float = 0.3
    ball_theta: float = 0.3
    ball_d: float = 0.0005
    max_theta: float = 0.004
    max_turn: float = math.inf
    k_lat: float = 0.0
    max_lateral_m: float = 0.00005
    lateral_range_m: float = 0.0035


@dataclass(frozen=True)
class Step:
    """One period of the controller: its errors, its actions and the new target."""

    errors: np.ndarray  # e(k) = [e_ρr (N), e_θy (N), e_θz (N), e_d (m)]
    rho_forward: float  # ρ_r+, m
    rho_backward: float  # ρ_r−, m
    rho: float  # ρ_r, m
    theta_y: float  # rad
    theta_z: float  # rad
    target: np.ndarray  # (4, 4) the tool's new target pose, base frame
    done: bool


@dataclass
class InsertionController:
    """Eq. 4.1–4.6 for one hole. ``hole``: Q_h, (4, 4), origin p_h at the mouth, x̄_h into the hole."""

    hole: np.ndarray
    gains: Gains = field(default_factory=Gains)

    def __post_init__(self) -> None:
        self.hole = np.asarray(self.hole, dtype=float)
        samples = math.ceil(self.gains.window_s / self.gains.period_s) + 1  # i = 0 .. ⌈Δ_t/T⌉
        self._history: deque[np.ndarray] = deque(maxlen=samples)
        self.lateral_m = np.zeros(2)  # the lateral compliance's offset so far, along ȳ_h, z̄_h
        self.reference: np.ndarray | None = None  # the first target's rotation (max_turn's origin)

    def errors(self, force_tool: np.ndarray, tool: np.ndarray) -> np.ndarray:
        """e(t) of eq. 4.1 for the force on the wire (tool frame, N) at tool pose ``tool``."""
        g, hole = self.gains, self.hole
        f = tool[:3, :3] @ np.asarray(force_tool, dtype=float)  # R_tl f: the force in the base frame
        e_rho = abs(min(0.0, float(hole[:3, 0] @ f))) - g.f_r
        e_theta_y = float(hole[:3, 2] @ f)
        e_theta_z = float(hole[:3, 1] @ f)
        e_d = float(np.linalg.norm(hole[:3, 3] - tool[:3, 3])) - g.delta_p
        return np.array([e_rho, e_theta_y, e_theta_z, e_d])

    def step(self, force_tool: np.ndarray, target: np.ndarray, tip_depth_m: float = -1.0) -> Step:
        """One period: the errors at the current target Q_tl*, and the next target M Q_tl*.

        ``tip_depth_m``: how far past the mouth the wire's tip is (negative: short of it).
        The contact pushes on the tip; its moment about the hole's origin, about which M_θ
        turns, changes sense as the tip passes the mouth, and so does the turn that
        complies with it."""
        g, hole = self.gains, self.hole
        e = self.errors(force_tool, target)
        self._history.append(e)
        integral = np.sum(self._history, axis=0) * g.period_s
        e_rho, e_y, e_z, e_d = e
        rho_forward = g.delta_a / (1.0 + g.k_f * (e_y**2 + e_z**2)) * sat(g.beta * e_d, 0.0, 1.0)  # eq. 4.2
        rho_u = g.k_rp * e_rho + g.k_ri * integral[0]  # eq. 4.3
        rho_backward = 2.0 * g.delta_a * sat(rho_u / (2.0 * g.delta_a), 0.0, 1.0)  # eq. 4.4
        rho_star = (g.k_rp + g.k_ri * g.window_s) * g.f_r
        rho = rho_forward - rho_backward - rho_star
        theta_y = sat(g.k_yp * e_y + g.k_yi * integral[1], -g.max_theta, g.max_theta)  # eq. 4.6
        theta_z = sat(g.k_zp * e_z + g.k_zi * integral[2], -g.max_theta, g.max_theta)
        m_rho = np.eye(4)
        m_rho[:3, 3] = rho * hole[:3, 0]
        local = np.eye(4)  # eq. 4.5: rotate about the hole's ȳ_h and z̄_h through its origin
        sense = 1.0 if tip_depth_m <= 0.0 else -1.0
        local[:3, :3] = _rotation(np.array([0.0, 1.0, 0.0]), sense * theta_y) @ _rotation(
            np.array([0.0, 0.0, 1.0]), -sense * theta_z
        )
        m_theta = hole @ local @ np.linalg.inv(hole)
        m_rho[:3, 3] += self._lateral(e_z, e_y) @ np.array([hole[:3, 1], hole[:3, 2]])
        if self.reference is None:
            self.reference = np.asarray(target, dtype=float)[:3, :3].copy()
        new_target = m_rho @ m_theta @ target
        if math.isfinite(g.max_turn) and self.turn(new_target) > max(g.max_turn, self.turn(target)):
            new_target, theta_y, theta_z = m_rho @ target, 0.0, 0.0  # no further from the start
        done = abs(e_rho) <= g.ball_rho and abs(e_y) <= g.ball_theta and abs(e_z) <= g.ball_theta
        done = done and abs(e_d) <= g.ball_d
        return Step(e, rho_forward, rho_backward, rho, theta_y, theta_z, new_target, bool(done))

    def turn(self, target: np.ndarray) -> float:
        """How far ``target`` is turned from the first target the controller stepped, rad."""
        if self.reference is None:
            return 0.0
        return float(np.linalg.norm(pin.log3(self.reference.T @ np.asarray(target, dtype=float)[:3, :3])))

    def _lateral(self, along_y: float, along_z: float) -> np.ndarray:
        """This period's lateral move (along ȳ_h, z̄_h), m: the force's part beyond the ball,
        times k_lat, each axis bounded per period and in all."""
        g = self.gains
        if g.k_lat <= 0.0:
            return np.zeros(2)
        beyond = np.array([along_y, along_z])
        beyond = np.sign(beyond) * np.maximum(np.abs(beyond) - g.ball_theta, 0.0)
        move = np.clip(g.k_lat * beyond, -g.max_lateral_m, g.max_lateral_m)
        total = np.clip(self.lateral_m + move, -g.lateral_range_m, g.lateral_range_m)
        move, self.lateral_m = total - self.lateral_m, total
        return move


@dataclass
class SpiralSearch:
    """A lateral search for a hole the push stalled beside: an Archimedean spiral about
    where it stalled, r = p φ / 2π in the hole's (ȳ_h, z̄_h) plane, traced at ``speed_m_s``
    out to ``radius_m`` (not in the thesis, which knows the hole's pose; §4.5).

    The industrial answer to a hole known less well than its clearance (here ±1 mm against
    0.5 mm for a 4 mm ferrule in a 5 mm hole): the controller keeps pressing along the axis
    while the tool sweeps across it, and the tip drops in where the bore is. With a pitch
    under twice the clearance every point of the disc lies within half a pitch of the path.
    ``step`` gives each period's lateral move, None once the spiral is spent."""

    pitch_m: float
    radius_m: float
    speed_m_s: float
    period_s: float
    phi: float = 0.0

    def offset(self, phi: float | None = None) -> np.ndarray:
        """The spiral's point at angle ``phi`` (now, by default), m along (ȳ_h, z̄_h)."""
        phi = self.phi if phi is None else phi
        r = self.pitch_m * phi / (2.0 * math.pi)
        return np.array([r * math.cos(phi), r * math.sin(phi)])

    def step(self) -> np.ndarray | None:
        """This period's move along (ȳ_h, z̄_h), m: an arc of ``speed_m_s`` × T."""
        a = self.pitch_m / (2.0 * math.pi)
        if a * self.phi >= self.radius_m:
            return None
        before, arc = self.offset(), self.speed_m_s * self.period_s
        # ds = sqrt(r² + a²) dφ at the start of the step; then scaled so that the chord is
        # the arc (the tighter first turns would otherwise run up to 6 % fast).
        d_phi = arc / math.hypot(a * self.phi, a)
        chord = float(np.linalg.norm(self.offset(self.phi + d_phi) - before))
        self.phi = min(self.phi + d_phi * arc / chord, self.radius_m / a)
        return self.offset() - before
