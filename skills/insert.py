"""``insert_wire`` and ``verify_connection``: the held terminal into its hole, and a pull
test that it stayed there (thesis §2.5.5, ch. 4).

``insert_wire`` lines the measured terminal (``correct_pose``'s ^{ee}T_w) up with the
hole's axis a little before its mouth, tares the pad, and then pushes it in:

- ``closed_loop`` (ch. 4): the controller of eq. 4.1–4.6 (:mod:`skills.insert_control`),
  fed each 10 ms with the force the tactile RNN estimates from the 16 taxels, streams the
  tool's target through the motion layer's servo. Done when every error is inside its
  ball.
- ``open_loop`` (§2.5.5): straight along the hole axis at a constant speed, watched by the
  collision regressor (an MLP from one tactile frame to the magnitude of the force on the
  wire, trained with the force RNN) at the mouth, where a ferrule that misses the hole
  meets the block's face: above ``collision_n`` for ``collision_frames`` frames on end
  there, a collision. Past the mouth (``collision_within_m``) the ferrule is in the hole
  and what the regressor reads is rubbing, as high as a collision for a thick ferrule
  bent onto a wall: the push goes on.

Both fail, after backing out to where they started, with the reason: the tactile sensor
silent or NaN (nothing is pushed blind), a force beyond ``max_force_n``, the push stalled
against something short of ``judged_stall_m`` (a collision the controller cannot resolve;
stalled deeper, in the hole, the push ends and the pull test judges), the wire bowing between
fingers and hole (buckling: the tool went on under a lasting load across the hole and back
along it), or the timeout. Everything they judge by is the robot's own sensing: encoders, pad, wrist.

``verify_connection`` pulls the wire back gently with the fingers still closed: a clamped
ferrule holds, and the wrist feels the pull; a loose one comes along and the wrist feels
next to nothing. Only then does it let go and retreat.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pinocchio as pin

from wiring_bt.backend import Pose
from wiring_bt.registry import REQUIRED, Param

from .base import SkillFailure, tactile_problem
from .insert_control import Gains, InsertionController, SpiralSearch
from .motion import GripperSkill, MotionSkill

TARE_SETTLE_S = 0.3  # still before the pad is tared and the wrist's bias read
BACK_OFF_SPEED_M_S = 0.01
TRACE_EVERY = 10  # an insert.trace event (debug) every this many ticks
# A spiral search has found the hole when the tip is this much deeper than where it stalled
# (the chamfer is 1.5 mm deep: at 1 mm, a ferrule that had slid down the funnel counted as
# in, and stalled again on the bore's edge, W2 with X1.2 2.6 mm off); caught again less
# deep than SEARCH_RESUME_M past where it stalled, the spiral goes on.
SEARCH_ENTERED_M = 0.002
SEARCH_RESUME_M = 0.004
SHORTER_STEPS = 3  # a step too fast for a joint is halved up to this many times


def _frame(x: np.ndarray, y: np.ndarray, origin: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    pose[:3, 3] = origin
    return pose


def aligned_tcp(hole: np.ndarray, wire_in_tcp: np.ndarray, tip_depth_m: float, roll_rad: float = 0.0) -> np.ndarray:
    """The TCP pose that puts the measured terminal on the hole's axis with its tip
    ``tip_depth_m`` past the mouth (negative: before it), its axis along the hole's.

    Of the turns about the hole axis that do so, the one with the TCP's z nearest straight
    down (the grasp's way of holding), then turned by ``roll_rad`` about the axis.

    Args:
        hole: (4, 4) Q_h, origin at the mouth, x into the hole.
        wire_in_tcp: (4, 4) ^{ee}T_w, origin at the tip, x along the terminal towards it.
    """
    x = hole[:3, 0]
    tip = hole[:3, 3] + x * tip_depth_m
    inverse = np.linalg.inv(wire_in_tcp)
    seed = hole[:3, 1]
    best, best_down = None, -2.0
    for k in range(72):
        angle = 2.0 * math.pi * k / 72
        y = math.cos(angle) * seed + math.sin(angle) * np.cross(x, seed)
        tcp = _frame(x, y, tip) @ inverse
        if -tcp[2, 2] > best_down:
            best, best_down = angle, -tcp[2, 2]
    assert best is not None
    angle = best + roll_rad
    y = math.cos(angle) * seed + math.sin(angle) * np.cross(x, seed)
    return _frame(x, y, tip) @ inverse


def tip_depth(hole: np.ndarray, tcp: np.ndarray, wire_in_tcp: np.ndarray) -> float:
    """How far past the mouth the terminal's tip is, along the hole axis, for a TCP pose."""
    tip = (tcp @ wire_in_tcp)[:3, 3]
    return float(hole[:3, 0] @ (tip - hole[:3, 3]))


def track_within_speed(servo: Any, target: np.ndarray, tries: int = SHORTER_STEPS) -> np.ndarray:
    """Track ``target``; a step that would need a joint faster than its limit in one tick
    (near a singularity a small turn of the tool can) is halved, up to ``tries`` times, along
    the way from the servo's target to it. Returns the pose tracked, for the controller to
    go on from.

    Raises:
        ServoRefused: for any other reason, or still too fast at the shortest step.
    """
    from wiring_bt.motion import ServoRefused

    start = servo.target
    turn = pin.log3(start[:3, :3].T @ target[:3, :3])
    share = 1.0
    for attempt in range(tries + 1):
        step = target.copy()
        if share < 1.0:
            step[:3, :3] = start[:3, :3] @ pin.exp3(share * turn)
            step[:3, 3] = start[:3, 3] + share * (target[:3, 3] - start[:3, 3])
        try:
            servo.track(step)
            return step
        except ServoRefused as exc:
            if not exc.too_fast or attempt == tries:
                raise
            share /= 2.0
    raise AssertionError("unreachable")


def _beside(weights: str | None, name: str) -> str | None:
    """A file next to given RNN weights (the trainer writes them together); None: shipped."""
    if not weights:
        return None
    from pathlib import Path

    return str(Path(weights).with_name(name))


class _HoleSkill(MotionSkill):
    """What insertion and the pull test share: the hole, the measured wire, sensing."""

    def hole_pose(self, terminal: str) -> np.ndarray:
        known = getattr(self.backend, "named_poses", dict)()
        if terminal not in known:
            names = ", ".join(sorted(n for n in known if "." in n and not n.endswith(".ferrule"))) or "none"
            raise SkillFailure(f"no terminal named '{terminal}' in this scene (terminals: {names})")
        return known[terminal].matrix()

    def wire_matrix(self, wire_in_gripper: Any) -> np.ndarray:
        if isinstance(wire_in_gripper, Pose):
            return wire_in_gripper.matrix()
        matrix = np.asarray(wire_in_gripper, dtype=float)
        if matrix.shape != (4, 4):
            raise SkillFailure("wire_in_gripper: expected correct_pose's measured pose of the wire in the gripper")
        return matrix

    def wrist_force_world(self) -> np.ndarray:
        """The wrist F/T's force (what the world exerts on the tool), world frame, N."""
        hand = self.motion.frame_pose(self.backend.joint_state().positions_rad, frame="panda_hand")
        return hand[:3, :3] @ np.asarray(self.backend.wrist_wrench().force_n, dtype=float)

    def check_tactile(self, frame: Any, what: str) -> None:
        problem = tactile_problem(frame, self.clock.now_s)
        if problem:
            raise SkillFailure(f"tactile sensor: {problem} during {what}: stopped")


_GAINS = Gains()
LEFT_FINGERS_SHARE = 0.3  # the pad reads less than this share of its load when holding: the wire is gone


class InsertWire(_HoleSkill):
    """Insert the held terminal into a hole, closed loop on the tactile force or open loop.

    Closed loop: the controller of thesis ch. 4 on the RNN's force; open loop: straight in,
    the collision regressor watching (§2.5.5)."""

    NAME = "insert_wire"
    PARAMS = (
        Param("terminal", "str", REQUIRED, "the terminal hole (a scene name: X1.1, ...)"),
        Param(
            "mode",
            "str",
            "closed_loop",
            "closed_loop (thesis ch. 4) or open_loop (§2.5.5)",
            choices=("closed_loop", "open_loop"),
        ),
        Param("wire_in_gripper", "any", "{wire_in_gripper}", "correct_pose's ^{ee}T_w"),
        Param(
            "depth_m",
            "float",
            0.0115,
            "tip depth to reach past the mouth (clamp line 9 mm, bottom 12 mm)",
            minimum=0.0,
            maximum=0.05,
        ),
        Param("standoff_m", "float", 0.01, "start with the tip this far before the mouth", minimum=0.002, maximum=0.05),
        Param(
            "approach_above_m",
            "float",
            0.06,
            "come down onto the hole's axis from this far above it (0: straight there)",
            minimum=0.0,
            maximum=0.2,
        ),
        Param("roll_deg", "float", 0.0, "turn of the hand about the hole axis", minimum=-90.0, maximum=90.0),
        Param(
            "carry_grip_n",
            "float",
            8.0,
            "squeeze this hard on the way to the hole (a tail dragged on the table turns the wire less)",
            minimum=0.5,
            maximum=30.0,
        ),
        Param(
            "hold_n", "float", 3.0, "the grip to insert with: grasp_wire's, the force RNN's", minimum=0.5, maximum=30.0
        ),
        Param("speed_m_s", "float", 0.005, "open loop: push speed along the hole axis", minimum=0.0005, maximum=0.05),
        Param("timeout_s", "float", 20.0, "give up after this long pushing", minimum=0.5),
        Param("max_force_n", "float", 6.0, "a force beyond this is a collision: stop", minimum=0.5, maximum=50.0),
        Param(
            "collision_n",
            "float",
            1.5,
            "open loop: the collision regressor's reading above which the push is a collision "
            "(rubbing inside the hole reads below it)",
            minimum=0.1,
            maximum=50.0,
        ),
        Param(
            "collision_frames",
            "int",
            3,
            "open loop: that many 25 ms frames on end above collision_n make a collision",
            minimum=1,
            maximum=40,
        ),
        Param(
            "collision_within_m",
            "float",
            0.0025,
            "open loop: the collision regressor judges the push while the tip is short of this far "
            "past the mouth, where a ferrule meets the block's face (deeper, what it reads is the "
            "ferrule rubbing inside the hole)",
            minimum=0.0,
            maximum=0.05,
        ),
        Param(
            "stall_s",
            "float",
            2.0,
            "pushed back without progress this long: a collision (past judged_stall_m: the pull test judges)",
            minimum=0.1,
        ),
        Param(
            "judged_stall_m",
            "float",
            0.005,
            "a push stalled with the tip this far in or more ends, and the pull test judges; "
            "once the tip was this deep no spiral search starts or resumes "
            "(the clamp line is 9 mm in; the tip's depth is known to a few mm)",
            minimum=0.0,
            maximum=0.05,
        ),
        Param(
            "judged_retreat_m",
            "float",
            0.0015,
            "closed loop: once the tip was judged_stall_m in, the controller backing it out this "
            "far ends the push, and the pull test judges (its spring-back, under a load across "
            "the wire, pulled W2 from 10.3 mm to 1.1 mm in 1.2 s and out of the fingers)",
            minimum=0.0002,
            maximum=0.05,
        ),
        Param(
            "buckle_m",
            "float",
            0.004,
            "tool travel under a lasting load across the hole and back along it that is buckling (the wire bowing)",
            minimum=0.0005,
        ),
        Param("f_r", "float", _GAINS.f_r, "f_r*, equilibrium contact force along the hole axis, N", minimum=0.0),
        Param(
            "delta_p",
            "float",
            0.0,
            "Δ_p*, tool-to-hole distance when done, m (0: from depth_m and the "
            "measured protrusion; the thesis' 0.015 fits its grasp)",
            minimum=0.0,
        ),
        Param("delta_a", "float", _GAINS.delta_a, "Δ_a, the largest forward step per period, m", minimum=1e-6),
        Param("k_f", "float", _GAINS.k_f, "k_f, lateral force slows the forward step, 1/N²", minimum=0.0),
        Param("beta", "float", _GAINS.beta, "β of eq. 4.2, 1/m", minimum=1.0),
        Param("k_rp", "float", _GAINS.k_rp, "spring-backward P gain, m/N", minimum=0.0),
        Param("k_ri", "float", _GAINS.k_ri, "spring-backward I gain, m/(N·s)", minimum=0.0),
        Param("k_yp", "float", _GAINS.k_yp, "rotation about ȳ_h, P gain, rad/N", minimum=0.0),
        Param("k_yi", "float", _GAINS.k_yi, "rotation about ȳ_h, I gain, rad/(N·s)", minimum=0.0),
        Param("k_zp", "float", _GAINS.k_zp, "rotation about z̄_h, P gain, rad/N", minimum=0.0),
        Param("k_zi", "float", _GAINS.k_zi, "rotation about z̄_h, I gain, rad/(N·s)", minimum=0.0),
        Param(
            "k_lat",
            "float",
            _GAINS.k_lat,
            "lateral compliance, m/N per period (not in the thesis, which knows the hole's pose; 0: off)",
            minimum=0.0,
            maximum=0.001,
        ),
        Param(
            "lateral_range_m",
            "float",
            _GAINS.lateral_range_m,
            "the lateral compliance's reach across the hole axis, in all, m",
            minimum=0.0,
            maximum=0.01,
        ),
        Param(
            "max_turn_deg",
            "float",
            0.0,
            "closed loop: the largest turn of the tool from its start, in all, deg (0: no bound)",
            minimum=0.0,
            maximum=90.0,
        ),
        Param(
            "search_radius_m",
            "float",
            0.0,
            "closed loop: a push stalled at the mouth sweeps a spiral this far about the axis "
            "for the hole (not in the thesis, which knows the hole's pose; 0: off)",
            minimum=0.0,
            maximum=0.005,
        ),
        Param(
            "search_pitch_m",
            "float",
            0.0006,
            "the spiral's pitch, m (under twice the ferrule's clearance in the hole)",
            minimum=0.0001,
            maximum=0.005,
        ),
        Param("search_speed_m_s", "float", 0.003, "the spiral's speed across the axis", minimum=0.0005, maximum=0.02),
        Param("search_after_s", "float", 0.5, "pushed back at the mouth this long: search", minimum=0.05),
        Param(
            "search_within_m",
            "float",
            0.004,
            "a stall counts as at the mouth with the tip less than this far in (its measured depth)",
            minimum=0.0,
            maximum=0.05,
        ),
        Param("window_s", "float", _GAINS.window_s, "Δ_t, the integrals' window, s", minimum=0.01),
        Param("ball_rho", "float", _GAINS.ball_rho, "ε_ρr, N", minimum=0.0),
        Param("ball_theta", "float", _GAINS.ball_theta, "ε_θy = ε_θz, N", minimum=0.0),
        Param("ball_d", "float", _GAINS.ball_d, "ε_d, m", minimum=0.0),
        Param("weights", "str", "", "force RNN weights (default: the shipped ones)"),
        Param("out", "key", "insertion", "key written with what the insertion measured", writes=True),
    )

    def load(self) -> None:
        from .learning.force_regressor import load_collision, load_rnn

        if "weights" not in self._dynamic:
            load_rnn(self.params.get("weights") or None)
            if self.params.get("mode") == "open_loop":
                load_collision(_beside(self.params.get("weights"), "collision_mlp.pt"))

    def run(
        self,
        terminal: str,
        mode: str,
        wire_in_gripper: Any,
        depth_m: float,
        standoff_m: float,
        approach_above_m: float,
        roll_deg: float,
        carry_grip_n: float,
        hold_n: float,
        speed_m_s: float,
        timeout_s: float,
        max_force_n: float,
        collision_n: float,
        collision_frames: int,
        collision_within_m: float,
        stall_s: float,
        judged_stall_m: float,
        judged_retreat_m: float,
        buckle_m: float,
        search_radius_m: float,
        search_pitch_m: float,
        search_speed_m_s: float,
        search_after_s: float,
        search_within_m: float,
        weights: str,
        out: str,
        **gains: float,
    ) -> Iterator[None]:
        from wiring_bt.motion import ServoRefused
        from wiring_bt.motion.kinematics import Unreachable

        from .learning.force_regressor import ForceEstimator, load_collision, load_rnn, predict

        hole = self.hole_pose(terminal)
        wire = self.wire_matrix(wire_in_gripper)
        start = aligned_tcp(hole, wire, -standoff_m, math.radians(roll_deg))
        goal = aligned_tcp(hole, wire, depth_m, math.radians(roll_deg))
        clear = start.copy()
        clear[:3, 3] -= hole[:3, 0] * 0.03
        above = clear.copy()
        above[2, 3] += approach_above_m
        # A firmer grip on the way: a C1 bend of 34-43° turned onto the hole's axis tips the
        # wire's straight part, and its tail behind the fingers, as far down; W2's 18 cm tail
        # then reaches the table as the hand comes down, presses on it at 0.1-0.3 N and turned
        # the wire in the 3 N grip by 6°, its tip 10 mm below the axis, after it was measured
        # (benchmarks/insert.py C1 seeds 2023, 2044; traced). The grip's torsional hold grows
        # with the squeeze (sim/grasp.py); at 8 N both went in. (Rolling the hand about the
        # axis to swing the tail sideways, tried, put the hand into the rack.) Back to
        # hold_n before the pad is tared: the force RNN knows the grasp's grip.
        if carry_grip_n > hold_n:
            self.backend.command_gripper(0.0, carry_grip_n)
        try:
            # Down onto the hole's axis from above: the wire's tail behind the fingers (tipped
            # down by as much as the hand is tipped up for a bent end) then passes over what
            # the hand passed over. Straight from the side camera, a 32–43° C1 bend dragged
            # W2's tail over the rack's corner, which turned the wire in the fingers by up
            # to 25° after it was measured (seeds 2020, 2023, 2044 of benchmarks/insert.py).
            if approach_above_m > 0:
                yield from self.follow(self.motion.move_to_pose(above))
                yield from self.follow(self.motion.move_linear(clear, speed_m_s=0.05))
            else:
                yield from self.follow(self.motion.move_to_pose(clear))
            yield from self.follow(self.motion.move_linear(start, speed_m_s=0.03))
        except Unreachable as exc:
            raise SkillFailure(f"cannot reach terminal {terminal}: {exc.reason}") from None
        finally:  # on the way there or not, the rest of the tree holds the wire at the grasp's grip
            if carry_grip_n > hold_n:
                self.backend.command_gripper(0.0, hold_n)
        estimator = ForceEstimator(*load_rnn(weights or None))
        tare_frames = []
        for _ in range(round(TARE_SETTLE_S / self.clock.period_s)):
            yield
            frame = self.backend.tactile()
            self.check_tactile(frame, f"insertion into {terminal} (taring the pad)")
            if not tare_frames or frame.time_s > tare_frames[-1].time_s:
                tare_frames.append(frame)
        estimator.tare(np.array([f.taxels_n for f in tare_frames]), tare_frames[-1].time_s)
        held_n = float(np.mean([f.taxels_n.sum() for f in tare_frames]))  # the pad's load, holding the wire
        # The wrist in free air, holding the wire: what the pull test measures its pull from.
        free_wrist_n = self.wrist_force_world()
        collision_model = load_collision(_beside(weights, "collision_mlp.pt")) if mode == "open_loop" else None
        if gains["delta_p"] <= 0:
            gains["delta_p"] = float(np.linalg.norm(hole[:3, 3] - goal[:3, 3]))
        max_turn_deg = gains.pop("max_turn_deg")
        max_turn = math.radians(max_turn_deg) if max_turn_deg > 0 else math.inf
        controller = InsertionController(hole, Gains(**gains, max_turn=max_turn, period_s=self.clock.period_s))
        began_s = self.clock.now_s
        servo = self.motion.servo()
        target = start.copy()
        peak_n, best_depth, best_since, stall_peak_n = 0.0, -standoff_m, began_s, 0.0
        loaded_from: float | None = None  # tool depth where the latest lateral load began
        over_run = 0  # frames on end the collision regressor has read more than collision_n
        search: SpiralSearch | None = None  # for the hole, after a stall at the mouth
        sweeping = False  # along the spiral now (else stopped where the tip dropped in)
        search_from, found_m = 0.0, None  # the depth it began at; how far off it found the hole
        in_hole: str | None = None  # stalled past judged_stall_m, left to the pull test
        across = np.array([hole[:3, 1], hole[:3, 2]])  # ȳ_h, z̄_h
        result = "timeout"
        step = None
        ticks = 0
        # Touching on purpose: the arm's contact monitor stops only beyond twice the
        # controller's own force limit (the controller stops first, with its reason).
        with self.motion.expect_contact(2 * max_force_n):
            try:
                while True:
                    yield
                    frame = self.backend.tactile()
                    self.check_tactile(frame, f"insertion into {terminal}")
                    new_frame = estimator.feed(frame.taxels_n, frame.time_s)
                    force = estimator.force_n
                    load_n = float(frame.taxels_n.sum())
                    if load_n < LEFT_FINGERS_SHARE * held_n:
                        # Nothing between the pads any more: every force estimate from here
                        # on would be the tare's ghost (an empty pad reads as a pull).
                        result = (
                            f"the wire left the fingers: the pad reads {load_n:.2f} N of the {held_n:.2f} N "
                            "it read holding it"
                        )
                        break
                    peak_n = max(peak_n, float(np.linalg.norm(force)))
                    tool = self.measured_tcp()
                    depth = tip_depth(hole, tool, wire)
                    axial = -float(hole[:3, 0] @ (tool[:3, :3] @ force))  # pushing the wire back out
                    if depth > best_depth + 0.0002:
                        best_depth, best_since, stall_peak_n = depth, self.clock.now_s, 0.0
                    stall_peak_n = max(stall_peak_n, axial)
                    if np.linalg.norm(force) > max_force_n:
                        result = f"collision: {np.linalg.norm(force):.1f} N on the wire (more than {max_force_n:g} N)"
                        break
                    if collision_model is not None and new_frame:
                        magnitude = float(predict(collision_model, estimator.latest[None])[0, 0])
                        # A ferrule that misses the hole meets the block's face at the mouth,
                        # and a blocked wire reads there at once. Past the mouth the regressor
                        # reads the ferrule rubbing inside the hole, as high as a collision: W2's
                        # 4 mm ferrule in a hole 0.8-1.2 mm off, its wire bent onto a wall, read
                        # 1-4.1 N (up to 7 frames above 3.3 N) and went in, clamped, where a
                        # ferrule on the face read 3.3-4.4 N from 1.5 mm of tool depth on
                        # (benchmarks/insert.py open_loop_in_region seeds 4021, 4042, 4045; the
                        # face: X1.1 8 mm off, X1.2 2.5 and 5 mm off). Deeper, a jam is left to
                        # the force limit, the buckling watch and the pull test.
                        at_mouth = depth < collision_within_m
                        over_run = over_run + 1 if magnitude > collision_n and at_mouth else 0
                        if over_run >= collision_frames:
                            result = (
                                f"collision: the collision regressor reads {magnitude:.1f} N "
                                f"(more than {collision_n:g} N, {over_run} frames on end), the tip "
                                f"{1000 * depth:.1f} mm in"
                            )
                            break
                    ticks += 1
                    if ticks % TRACE_EVERY == 0:
                        self.context.events.emit(
                            "insert.trace",
                            level="debug",
                            node_path=self.node_path,
                            depth_mm=round(1000 * depth, 2),
                            force_n=[round(float(v), 2) for v in force],
                            raw_n=[round(float(v), 2) for v in estimator.raw_n],
                            pad_n=round(load_n, 2),
                            errors=None if step is None else [round(float(v), 4) for v in step.errors],
                            theta=None
                            if step is None
                            else [round(float(step.theta_y), 5), round(float(step.theta_z), 5)],
                        )
                    if mode == "closed_loop":
                        step = controller.step(force, target, tip_depth(hole, target, wire))
                        if step.done:
                            result = "done"
                            break
                        target = step.target
                        # A stall once the tip has been past judged_stall_m is left to the
                        # stall rule and the pull test, never to a spiral: switchgear seed 12's
                        # W2 went 7.9 mm in, was clamped, stalled, resumed the spiral, jammed,
                        # and backing out pulled the clamped wire from the fingers.
                        stalled = (
                            self.clock.now_s - best_since > search_after_s
                            and stall_peak_n > gains["ball_rho"]
                            and best_depth < judged_stall_m
                        )
                        if sweeping and search is not None:
                            if depth > search_from + SEARCH_ENTERED_M:  # the tip dropped in: stay here
                                sweeping, found_m = False, float(np.linalg.norm(search.offset()))
                                best_depth, best_since = depth, self.clock.now_s
                                self._search_event(found=True, offset_mm=1000 * found_m, depth_mm=1000 * depth)
                            else:
                                move = search.step()
                                if move is None:
                                    result = (
                                        f"collision: stalled {1000 * (depth_m - depth):.1f} mm short of depth at "
                                        f"the mouth, pushed back with up to {stall_peak_n:.1f} N; a spiral "
                                        f"{1000 * search_radius_m:g} mm about the axis did not find the hole"
                                    )
                                    break
                                target = target.copy()
                                target[:3, 3] += move @ across
                                best_since = self.clock.now_s  # the spiral's length bounds the search
                        elif search is not None and stalled and depth < search_from + SEARCH_RESUME_M:
                            # Caught again, not much deeper: it had slid down the funnel, not into
                            # the bore. The spiral goes on from where it stopped.
                            sweeping, search_from, found_m = True, best_depth, None
                            self._search_event(found=False, depth_mm=1000 * depth, pushed_n=stall_peak_n)
                        elif search is None and search_radius_m > 0 and depth < search_within_m and stalled:
                            search = SpiralSearch(
                                search_pitch_m, search_radius_m, search_speed_m_s, self.clock.period_s
                            )
                            sweeping, search_from = True, best_depth
                            self._search_event(found=False, depth_mm=1000 * depth, pushed_n=stall_peak_n)
                    else:
                        advance = min(
                            speed_m_s * self.clock.period_s, max(0.0, depth_m - tip_depth(hole, target, wire))
                        )
                        target = target.copy()
                        target[:3, 3] += hole[:3, 0] * advance
                        if advance <= 0 and depth >= depth_m - 0.0005:
                            result = "done"
                            break
                    lateral = math.hypot(
                        float(force @ (tool[:3, :3].T @ hole[:3, 1])), float(force @ (tool[:3, :3].T @ hole[:3, 2]))
                    )
                    tool_depth = tip_depth(hole, target, wire)
                    # A wire bowing between fingers and hole loads the fingers across the hole
                    # and pushes them back along it while the tool keeps going: sensed as travel
                    # under a lasting load across and along. Across alone is a wire held off the
                    # hole's axis, its ferrule rubbing on a wall as it goes in (benchmarks/
                    # insert.py's open loop, W2's 4 mm ferrule in a hole 0.8-1.1 mm off: ~1 N
                    # across and nothing along for 7 mm, and it went in).
                    if lateral > 2 * gains["ball_theta"] and axial > 2 * gains["ball_rho"]:
                        loaded_from = tool_depth if loaded_from is None else loaded_from
                        if tool_depth - loaded_from > buckle_m:
                            result = (
                                f"buckling: the tool went {1000 * (tool_depth - loaded_from):.1f} mm on under "
                                f"{lateral:.1f} N across the hole and {axial:.1f} N back along it (the wire "
                                "bowing between fingers and hole)"
                            )
                            break
                    else:
                        loaded_from = None
                    if mode == "closed_loop" and best_depth >= judged_stall_m and best_depth - depth > judged_retreat_m:
                        # The controller's answer to a load across the wire, deep in the hole, is
                        # to back it out (eq. 4.3-4.4 read it along the hole's axis as the target
                        # turns): stopped here, a clamped wire is not pulled from the fingers.
                        result = "done"
                        in_hole = (
                            f"backed {1000 * (best_depth - depth):.1f} mm out from {1000 * best_depth:.1f} mm in, "
                            "in the hole: the pull test judges"
                        )
                        break
                    if self.clock.now_s - best_since > stall_s:
                        stalled = (
                            f"stalled {1000 * (depth_m - depth):.1f} mm short of depth for {stall_s:g} s, "
                            f"pushed back with up to {stall_peak_n:.1f} N"
                        )
                        if depth >= judged_stall_m:
                            # In the hole, perhaps held: the clamp may have the ferrule where the
                            # tip's estimate says short (the wire slides in the fingers under a
                            # push). Backing out would leave a clamped wire in the hole and
                            # empty fingers; the pull test judges instead (switchgear seed 1:
                            # W2 stalled at 7.2 mm, backed out, stayed clamped in X1.2, and
                            # every retry found the fingers empty).
                            result, in_hole = "done", f"{stalled}, in the hole: the pull test judges"
                        else:
                            result = f"collision: {stalled}"
                        break
                    if self.clock.now_s - began_s > timeout_s:
                        result = f"timeout: {timeout_s:g} s, the tip {1000 * depth:.1f} mm in of {1000 * depth_m:.1f}"
                        break
                    try:
                        target = track_within_speed(servo, target)
                    except ServoRefused as exc:  # the controller asked for a step the arm cannot keep
                        result = f"the servo refused the controller's step: {exc.reason}"
                        break
            except SkillFailure:
                yield from self._back_off(servo, start, 2 * max_force_n)
                raise
        tool = self.measured_tcp()
        depth = tip_depth(hole, tool, wire)
        row = {
            "insertion_mode": mode,
            "depth_mm": round(1000 * depth, 2),
            "insert_s": round(self.clock.now_s - began_s, 2),
            "peak_force_n": round(peak_n, 2),
        }
        if mode == "closed_loop":  # how far the controller turned the tool from its start
            row["turn_deg"] = round(math.degrees(controller.turn(target)), 1)
        if search is not None:  # a spiral search ran: how far off the axis it found the hole (None: not)
            row["search_offset_mm"] = None if found_m is None else round(1000 * found_m, 2)
        if in_hole is not None:
            row["stalled_short_mm"] = round(1000 * (depth_m - depth), 2)
        self.context.events.emit(
            "insert.result",
            node_path=self.node_path,
            terminal=terminal,
            result=in_hole or result,
            row=row,
            errors=None if step is None else [round(float(v), 4) for v in step.errors],
        )
        if result != "done":
            yield from self._back_off(servo, start, 2 * max_force_n)
            raise SkillFailure(f"insertion into {terminal}: {result}")
        yield from self._settle(servo)
        self.context.blackboard.set(
            out,
            {
                "terminal": terminal,
                "depth_m": depth,
                "mode": mode,
                "hole": Pose.from_matrix(hole),
                "wire_in_gripper": Pose.from_matrix(wire),
                "free_wrist_n": [float(v) for v in free_wrist_n],
            },
        )

    def _search_event(self, found: bool, depth_mm: float, **fields: float) -> None:
        """insert.search: a spiral search began (or went on), or found the hole."""
        rounded = {key: round(float(value), 2) for key, value in fields.items()}
        self.context.events.emit(
            "insert.search", node_path=self.node_path, found=found, depth_mm=round(depth_mm, 2), **rounded
        )

    def _settle(self, servo: Any) -> Iterator[None]:
        for _ in range(50):
            if servo.settled():
                return
            yield

    def _back_off(self, servo: Any, start: np.ndarray, force_n: float) -> Iterator[None]:
        """A controlled stop, then straight back out to where the push began (a jammed
        ferrule may drag: contact up to ``force_n`` is expected)."""
        with self.motion.expect_contact(force_n):
            yield from self.follow(servo.stop())
            yield from self.follow(self.motion.move_linear(start, speed_m_s=BACK_OFF_SPEED_M_S))


class VerifyConnection(_HoleSkill, GripperSkill):
    """Pull-test the inserted wire by its own sensing; let go only of a clamped one.

    A clamped ferrule holds (the wrist feels the pull), a loose one comes along. Passed: let
    go and retreat. Failed: still held, backed out."""

    NAME = "verify_connection"
    PARAMS = (
        Param("insertion", "any", "{insertion}", "insert_wire's output (with its free_wrist_n)"),
        Param(
            "pull_n",
            "float",
            3.0,
            "the pull that passes: well below the clamp's hold (tens of N), well above what a "
            "loose ferrule resists (0.06 N measured) or a ferrule wedged askew in the mouth held "
            "(1.6 N seen), below where a clamped wire slides in the test's grip",
            minimum=0.2,
        ),
        Param(
            "grip_n",
            "float",
            8.0,
            "squeeze this hard for the test (a 3 N grip lets a clamped W2 slide at 1.7 N)",
            minimum=0.5,
            maximum=20.0,
        ),
        Param("hold_n", "float", 3.0, "the grip to go back to when the test fails (grasp_wire's)", minimum=0.5),
        Param("pull_m", "float", 0.003, "pull back at most this far", minimum=0.0005, maximum=0.02),
        Param(
            "give_m",
            "float",
            0.0005,
            "a clamp holds pull_n within this much pull (0.01-0.2 mm measured); a ferrule wedged "
            "askew in the bore gave 1.44 mm before it held 4.2 N, unclamped",
            minimum=0.0001,
            maximum=0.02,
        ),
        Param("speed_m_s", "float", 0.002, "pull speed", minimum=0.0005, maximum=0.02),
        Param("lift_m", "float", 0.03, "after letting go, rise this far off the wire", minimum=0.0, maximum=0.2),
        Param("retreat_m", "float", 0.05, "then back out along the hole axis this far", minimum=0.0),
        Param(
            "width_m",
            "float",
            0.012,
            "opening to let go: clear of the wire (3.5 mm at most), narrow enough not to sweep the "
            "wires in the neighbouring terminals, 30 mm away",
            minimum=0.004,
            maximum=0.075,
        ),
        Param("out", "key", "pull_test", "key written with the pull test's figures", writes=True),
    )

    def run(
        self,
        insertion: Any,
        pull_n: float,
        grip_n: float,
        hold_n: float,
        pull_m: float,
        give_m: float,
        speed_m_s: float,
        lift_m: float,
        retreat_m: float,
        width_m: float,
        out: str,
    ) -> Iterator[None]:
        if not isinstance(insertion, dict) or "hole" not in insertion:
            raise SkillFailure("insertion: expected insert_wire's output")
        if insertion.get("free_wrist_n") is None:  # measured here instead, a push easing off reads as a hold
            raise SkillFailure(
                "insertion: no free_wrist_n (the wrist's force in free air before the push, as "
                "insert_wire writes it): the pull test cannot tell a hold from a push easing off"
            )
        hole = insertion["hole"].matrix()
        axis = hole[:3, 0]
        self.backend.command_gripper(0.0, grip_n)
        yield from self.wait_for_fingers()
        yield from self.sleep(TARE_SETTLE_S)
        # The pull is measured from the wrist in free air before the push (insert_wire's),
        # not from here: a wire pushed against the block's face beside the hole still presses
        # the tool back, and that push easing off as the tool pulls read as the clamp's hold
        # (X1.1 moved 8 mm: 3.2 N "held", nothing clamped, the wire fell when let go).
        bias = np.asarray(insertion["free_wrist_n"], dtype=float)
        start = self.tcp_now()
        # Pulling on a clamped wire is contact on purpose.
        with self.motion.expect_contact(max(10.0, 3 * pull_n)):
            servo = self.motion.servo()
            pulled_m, force_n, peak_n = 0.0, 0.0, 0.0
            ticks = math.ceil(pull_m / (speed_m_s * self.clock.period_s))
            for k in range(1, ticks + 1):
                target = start.copy()
                target[:3, 3] -= axis * min(pull_m, speed_m_s * self.clock.period_s * k)
                servo.track(target)
                yield
                # The world pulls the tool back into the hole while the clamp holds.
                force_n = float((self.wrist_force_world() - bias) @ axis)
                peak_n = max(peak_n, force_n)
                pulled_m = float(axis @ (start[:3, 3] - self.measured_tcp()[:3, 3]))
                if force_n >= pull_n:
                    break
            yield from self.follow(servo.stop())
        held = peak_n >= pull_n
        passed = held and pulled_m <= give_m
        figures = {"pull_n": round(peak_n, 2), "pull_mm": round(1000 * pulled_m, 2), "passed": passed}
        self.context.events.emit(
            "pull.tested",
            node_path=self.node_path,
            terminal=insertion.get("terminal"),
            row={"pull_force_n": figures["pull_n"], "pull_mm": figures["pull_mm"]},
            **figures,
        )
        self.context.blackboard.set(out, figures)
        if not passed:
            # Back to the grasp's own grip: what the tactile models were trained on.
            self.backend.command_gripper(0.0, hold_n)
            yield from self.wait_for_fingers()
            back = start.copy()
            back[:3, 3] -= axis * 0.02
            with self.motion.expect_contact(max(10.0, 3 * pull_n)):
                yield from self.follow(self.motion.move_linear(back, speed_m_s=0.01))
            if held:
                raise SkillFailure(
                    f"pull test: the wire gave {1000 * pulled_m:.2f} mm before it held {pull_n:g} N (a clamp "
                    f"holds within {1000 * give_m:g} mm): wedged in the hole, not clamped"
                )
            raise SkillFailure(
                f"pull test: the wire came out with the fingers ({1000 * pulled_m:.1f} mm pulled, at most "
                f"{peak_n:.2f} N of {pull_n:g} N): not clamped"
            )
        self.backend.command_gripper(width_m, 20.0)
        self.motion.release_wire()
        yield from self.wait_for_fingers()
        # Up off the wire first (it leaves the fingers' gap at the bottom), then back along
        # the hole axis: backing out with the fingers around it would drag it out with them.
        up = self.tcp_now()
        up[:3, 3] += np.array([0.0, 0.0, lift_m])
        yield from self.follow(self.motion.move_linear(up, speed_m_s=0.02))
        back = up.copy()
        back[:3, 3] -= axis * retreat_m
        yield from self.follow(self.motion.move_linear(back, speed_m_s=0.05))
