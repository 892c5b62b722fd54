"""What each injected fault does to the simulated world (DESIGN §8), in one place.

Scene-time faults shape the world as it is built (``sim/scene.py`` asks here): where a
wire lies (``terminal_displaced``, ``unreachable_target:target=wire``), its shape
(``wire_bent``), a hole's pose (``hole_misaligned``, ``unreachable_target:target=terminal``),
the rope (``rope_tangle``). Run-time faults act while the tree runs, in the scope the
runner hands the backend (the current ``for_each`` item, the innermost ``retry``
attempt): ``bad_grasp`` (how the fingers close), ``grasp_slip`` (the grasp gives way while
carrying), ``detection_miss`` (the terminal missing from the first hand-camera views),
``camera_blackout``, ``tactile_dropout``.

Before anything is built, :func:`check_plan` refuses a fault that could not act in this
scene: a wire, terminal or camera it does not have, a rope fault without a rope. Every act
is reported (:meth:`FaultEffects.acted`) so the run log shows when and where it happened,
and the summary counts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from wiring_bt.errors import UserError, did_you_mean
from wiring_bt.faults import Fault, FaultPlan, Scope

# terminal_displaced default (mm), hole_misaligned default (mm), grasp_slip default (mm)
DISPLACED_MM = 15.0
MISALIGNED_MM = 2.0
SLIP_MM = 8.0
BENT_DEG = 35.0  # wire_bent default: each curve of the free end turns the wire this much
UNREACHABLE_M = 0.9  # beyond the Panda's 0.855 m reach
# bad_grasp: how far off the fingers land. short: 28 mm towards the tip (the pads straddle
# the ferrule's root, 15 mm from it); long: 18 mm back (61 mm, the fingers' ±10.5 mm still
# clear of the rack's edge at the shortest drawn overhang, 75 mm); tilted: pitched 35° in the
# pads' plane, well beyond the ±20° admissible (thesis §2.6), the tip side up (the other
# way, joint 6 would need more than its limit at the rack's grasp poses).
BAD_GRASP_SHORT_M = 0.028
BAD_GRASP_LONG_M = 0.018
BAD_GRASP_TILT_DEG = 35.0
APPROACH_RAMP_S = 0.5  # the approach error grows (and later fades) over this robot time
APPROACH_LIFT_M = 0.02  # ... and fades once a held wire is lifted this far, clear of the rack


def approach_error(mode: str) -> np.ndarray:
    """The TCP-frame offset (4, 4) by which a ``bad_grasp`` of ``mode`` makes the arm miss:
    the fingers close where the real arm is, ``T_commanded @ offset``."""
    offset = np.eye(4)
    if mode == "tilted":
        a = -math.radians(BAD_GRASP_TILT_DEG)  # about the TCP's y, the closing axis
        offset[:3, :3] = [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]]
    else:  # TCP x points along the wire to its root: short lands towards the tip
        offset[0, 3] = -BAD_GRASP_SHORT_M if mode == "short" else BAD_GRASP_LONG_M
    return offset


def partial(offset: np.ndarray, fraction: float) -> np.ndarray:
    """``offset`` scaled by ``fraction`` ∈ [0, 1] (its angle and its translation)."""
    out = np.eye(4)
    out[:3, 3] = offset[:3, 3] * fraction
    out[:3, :3] = pin.exp3(pin.log3(offset[:3, :3]) * fraction)
    return out


def scene_names_of(config: dict[str, Any]) -> dict[str, list[str]]:
    """The wires, terminals and cameras a scene file has, by kind."""
    rail = config.get("din_rail")
    terminals = [f"{rail['name']}.{k + 1}" for k in range(rail["blocks"])] if rail else []
    return {
        "wire": [w["name"] for w in config.get("wires", [])],
        "terminal": terminals,
        "camera": list(config.get("cameras", {})),
    }


def check_plan(plan: FaultPlan, config: dict[str, Any]) -> None:
    """Refuse, before the run, a fault this scene gives nothing to act on.

    Raises:
        UserError: naming the fault and what the scene lacks.
    """
    names = scene_names_of(config)
    scene = config.get("name", "?")
    has_rope = "rope" in config
    # A hand in the arm's path acts on the reshape scene too: the fingers carry the rope.
    on_any_arm = ("rope_tangle", "camera_blackout", *(("collision",) if has_rope else ()))
    for fault in plan.faults:
        if fault.name == "rope_tangle" and not has_rope:
            raise UserError(f"--inject {fault}: scene '{scene}' has no rope: rope_tangle needs --scene reshape")
        if fault.name not in on_any_arm and not names["wire"]:
            raise UserError(f"--inject {fault}: scene '{scene}' has no wires or terminals: cannot apply {fault.name}")
        if fault.name == "camera_blackout":
            camera = fault.get("camera", "hand")
            if camera not in names["camera"]:
                known = ", ".join(names["camera"]) or "none"
                raise UserError(f"--inject {fault}: scene '{scene}' has no camera '{camera}' (cameras: {known})")
        if fault.name == "unreachable_target":
            target = fault.get("target", "wire")
            other = "terminal" if target == "wire" else "wire"
            if other in fault.params:
                raise UserError(
                    f"--inject {fault}: target={target} moves a {target}; limit it with {target}=, not {other}="
                )
        if fault.get("during") == "insertion" and not names["terminal"]:
            raise UserError(f"--inject {fault}: scene '{scene}' has no terminals: nothing is inserted there")
        for kind in ("wire", "terminal"):
            value = fault.get(kind)
            if value is not None and value not in names[kind]:
                known = ", ".join(names[kind]) or "none"
                hint = did_you_mean(value, names[kind])
                raise UserError(f"--inject {fault}: scene '{scene}' has no {kind} '{value}'{hint} ({kind}s: {known})")


@dataclass
class FaultEffects:
    """The fault plan as the simulated world applies it, with a log of every act."""

    plan: FaultPlan
    rng: np.random.Generator  # the faults' own stream: a fault moves only what it names
    scope: Scope = field(default_factory=Scope)
    _events: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    _once: set[tuple[str, Scope, str]] = field(default_factory=set)

    def acted(self, fault: Fault, what: str, once: bool = False, **fields: Any) -> None:
        """Report that ``fault`` acted (``once``: at most once per scope, for a continuing act)."""
        key = (str(fault), self.scope, what)
        if once and key in self._once:
            return
        self._once.add(key)
        self._events.append(
            (
                "fault.acted",
                {
                    "fault": str(fault),
                    "what": what,
                    "wire": self.scope.wire,
                    "attempt": self.scope.attempt,
                    **fields,
                },
            )
        )

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        events, self._events = self._events, []
        return events

    # scene time ----------------------------------------------------------------------------
    def wire_root(self, name: str, true_root: np.ndarray) -> np.ndarray:
        """Where wire ``name`` really lies on the rack after its scene-time faults."""
        moved = true_root.copy()
        for fault in self.plan.active("terminal_displaced", wire=name):
            mm = fault.get("mm", DISPLACED_MM)
            direction = self.rng.uniform(0, 2 * math.pi)
            offset = np.array([math.cos(direction), math.sin(direction), 0.0]) * mm / 1000
            moved[:3, 3] += offset
            self.acted(fault, f"moved {name} by {mm:g} mm on the rack", dx_mm=1000 * offset[0], dy_mm=1000 * offset[1])
        for fault in self.plan.active("unreachable_target", wire=name):
            if fault.get("target", "wire") == "wire":
                moved[:3, 3] += np.array([UNREACHABLE_M, 0.0, 0.0])
                self.acted(fault, f"put {name} {UNREACHABLE_M:g} m further out, beyond the arm's reach")
        return moved

    def wire_shape(self, name: str) -> tuple[str, float]:
        """Wire ``name``'s free-end shape and the bend of each of its curves, rad."""
        for fault in self.plan.active("wire_bent", wire=name):
            shape, deg = fault.get("shape", "c1"), fault.get("deg", BENT_DEG)
            self.acted(fault, f"bent {name}'s free end ({shape}, {deg:g}°)")
            return shape, math.radians(deg)
        return "straight", 0.0

    def terminal_pose(self, name: str, true: np.ndarray, rot_z: Any) -> np.ndarray:
        """Where terminal ``name``'s hole really is after its scene-time faults."""
        moved = true.copy()
        for fault in self.plan.active("hole_misaligned", terminal=name):
            mm, deg = fault.get("mm", MISALIGNED_MM), fault.get("deg", 0.0)
            moved[:3, 3] += moved[:3, :3] @ np.array([0.0, mm / 1000, 0.0])
            moved[:3, :3] = moved[:3, :3] @ rot_z(math.radians(deg))
            self.acted(fault, f"moved hole {name} by {mm:g} mm, turned {deg:g}°", terminal=name)
        return moved

    def terminal_out_of_reach(self, name: str) -> np.ndarray:
        """``unreachable_target:target=terminal``: the offset that puts terminal ``name``
        beyond the arm's reach. The cell model moves with it (a rail mounted where the arm
        cannot get): the nominal pose a tree knows and the true one alike, so the skill
        finds out by planning, before anything moves."""
        offset = np.zeros(3)
        for fault in self.plan.active("unreachable_target", terminal=name):
            if fault.get("target") == "terminal":
                offset += np.array([0.0, UNREACHABLE_M, 0.0])
                self.acted(fault, f"put {name} {UNREACHABLE_M:g} m away, beyond the arm's reach", terminal=name)
        return offset

    def rope_tangled(self) -> bool:
        for fault in self.plan.named("rope_tangle"):
            self.acted(fault, "the rope starts crossed over itself")
            return True
        return False

    # run time ------------------------------------------------------------------------------
    def bad_grasp(self) -> Fault | None:
        """The bad_grasp acting on the grasp about to be made in this scope (its wire, its try)."""
        for fault in self.plan.active("bad_grasp", self.scope):
            return fault
        return None

    def slip_m(self, wire: str) -> tuple[Fault, float] | None:
        """How far a grasp just made on ``wire`` will slide while it is carried."""
        for fault in self.plan.active("grasp_slip", self.scope, wire=wire):
            return fault, fault.get("mm", SLIP_MM) / 1000
        return None

    def hidden_in_view(self, view: int) -> Fault | None:
        """The detection_miss hiding the scope's wire in hand-camera view ``view`` (1-based)."""
        for fault in self.plan.active("detection_miss", self.scope):
            if view <= fault.get("views", 1):
                return fault
        return None

    def blackout(self, camera: str) -> Fault | None:
        for fault in self.plan.active("camera_blackout", self.scope):
            if fault.get("camera", "hand") == camera:
                return fault
        return None

    def tactile_dropout(self, wire: str | None, time_s: float, inserting: bool) -> Fault | None:
        """The dropout silencing the pad now; ``wire``: the wire in the fingers, if any;
        ``inserting``: its ferrule is within the contact zone of a terminal's mouth."""
        where = self.scope if wire is None else self.scope.replace(wire=wire)
        for fault in self.plan.active("tactile_dropout", where):
            if fault.get("during", "any") == "insertion" and not inserting:
                continue
            if time_s >= fault.get("after_s", 0.0):
                return fault
        return None


@dataclass
class ApproachError:
    """``bad_grasp``'s effect: the arm drifts off its commanded TCP by :func:`approach_error`
    (grown over APPROACH_RAMP_S as it approaches) and the fingers close there; the error
    fades once the wire is lifted clear of the rack (the wire, held off, comes along: the
    grasp stays bad) or once the fingers open again (nothing was lifted). The backend's
    servo drives the arm to :meth:`joint_target`: no teleport, of the arm or the wire."""

    fault: Fault
    started_s: float
    q: np.ndarray | None = None
    closed: bool = False
    closed_z: float = 0.0  # the TCP's height where the fingers closed
    fading: bool = False
    fade_from_s: float = 0.0
    fade_start_share: float = 1.0

    @property
    def mode(self) -> str:
        return str(self.fault.get("mode", "tilted"))

    def share(self, now_s: float) -> float:
        if self.fading:
            return max(0.0, self.fade_start_share - (now_s - self.fade_from_s) / APPROACH_RAMP_S)
        return min(1.0, (now_s - self.started_s) / APPROACH_RAMP_S)

    def fade(self, now_s: float) -> None:
        if not self.fading:
            self.fade_start_share, self.fade_from_s, self.fading = self.share(now_s), now_s, True

    def joint_target(self, kinematics: Any, q: np.ndarray, now_s: float) -> np.ndarray | None:
        """The joints that put the TCP at the commanded one (of ``q``) times the error's
        share now; None once it has faded. A few damped least-squares steps from the last
        such target, so that the target moves continuously."""
        share = self.share(now_s)
        if share <= 0 and self.fading:
            return None
        target = kinematics.frame_pose(q) @ partial(approach_error(self.mode), share)
        solution = q.copy() if self.q is None else self.q.copy()
        for _ in range(3):
            now = kinematics.frame_pose(solution)
            error = np.concatenate([target[:3, 3] - now[:3, 3], pin.log3(target[:3, :3] @ now[:3, :3].T)])
            jacobian = kinematics.frame_jacobian(solution)
            solution = solution + jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 1e-6 * np.eye(6), error)
        self.q = solution
        return solution
