"""Push-in spring clamps of the terminal blocks: a ferrule pushed into its cavity past the
clamp line is held, up to the clamp's hold force; nothing else is.

The cavity itself is geometry (:func:`sim.scene._terminal_block`: four walls and a back
around a square hole): the ferrule and the wire collide with it. The clamp is a geometric
test and a force-limited hold. Each tick, a ferrule at rest whose tip lies deeper than
the clamp line, its axis in the bore from the line to the tip (:class:`FerruleInHole`:
``in_bore``; a ferrule cocked in the bore is clamped, as a real spring clamp presses it
against its bar), is held by one fixed constraint between the block and the ferrule, made where
the ferrule is (nothing moves when it engages) and capped at ``hold_n``. Pulled harder than that, the
ferrule slides in the clamp (the hold is re-anchored where it slid to, so it resists
motion, never drags the ferrule back); once its tip is back above the line (by half a
millimetre: the spring's edge bears on a patch) it is let go.

A closed clamp is one-way, as a push-in spring is: a push deeper passes it against
``push_n`` of spring friction (each tick the hold reads the load it bears along the hole; a
push of ``push_n`` or more that gives way inwards, borne ``PUSH_TICKS`` ticks on end, lowers
its cap to ``push_n``, and it is re-made where the ferrule has gone, so it never drags it
back), a pull meets ``hold_n``. Measured before this: a ferrule clamped where it paused at
9.5 mm held a further push at 4.6 N, and the 3 N grasp slid 1.9 mm along the wire in 0.4 s
instead.

Corner cuts: a real push-in clamp presses on the ferrule all the way in; here the clamp
closes only on a ferrule that has lain at rest past the line for ``REST_TICKS`` ticks, so a
ferrule pushed in without a pause meets the walls' friction alone until it stops. And
``push_n`` (0.5 N in the switchgear scene) is less than a real spring asks: the insertion
controller, at the thesis' f_r* = 0, pushes at most about 0.8 N steadily (its PI spring-back,
k_rp e + k_ri Δ_t e, balances the 0.05 mm forward step there), and the 3 N grasp slides along
the wire at about 4.5 N (measured above).
Bullet keeps a constraint's cap as an impulse (the cap × the step when it was set,
measured: a 2 N cap set at 1/300 s held 4.6 N at 1/1000 s): :meth:`Clamp.set_cap` sets it
again when the step changes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from .poses import link_com_pose, link_frame_pose, position_quaternion
from .wire import Wire

__all__ = ["Clamp", "ClampSpec", "FerruleInHole", "ferrule_in_hole"]

SLIP_REANCHOR_M = 0.0002  # a held ferrule dragged this far has slid: the hold moves with it ...
# ... if the hold bore at least this share of hold_n: the constraint gives a little under a
# lesser load and pulls back, and re-anchoring there let a ferrule out by ratchet
# (test_a_push_stalled_in_the_hole...: W1 cocked 1.5 mm off the axis, re-anchored every
# 2-3 ticks under pulls of 5-13 N against a 30 N hold, out 3.7 mm in 0.4 s and let go).
SLIP_SHARE = 0.9
AT_REST_M_S = 0.002  # the clamp closes on a ferrule moving slower than this along the hole ...
# ... for this many ticks on end: a push that falters for a tick is not a ferrule at rest
# (seed 4's W2 was clamped at 9.4 mm on one slow tick mid-push, and the controller's next
# push met the hold's one rigid tick: its spring-back then pulled against the 30 N hold and
# the wire slid out of the fingers).
REST_TICKS = 5
# A held ferrule is let go only when its tip is this far back above the clamp line: the
# spring's edge bears on a patch of the ferrule, not a line (without it, a ferrule that
# engaged at the line was let go again by the constraint's own 0.05 mm of give).
RELEASE_BACK_M = 0.0005
NEAR_M = 0.03  # ferrules whose tip is farther than this from a mouth are not looked at
PUSH_EASED = 0.8  # a push below this share of push_n has eased: the hold goes back to hold_n
# A push passes only once the hold has borne push_n for this many ticks on end. The hold's
# reading on the tick after it is re-made is not the wire's push: W2 cocked 0.66 mm in X1.2
# after a spiral search (switchgear seed 12), pulled out at 2 mm/s, read +1.5 N (a push) on
# each fresh hold and -0.5 N once capped; push and re-hold alternated every tick, the cap
# was push_n half the time, and the ferrule slid out 2.6 mm under a 1.2 N pull and was let
# go (each push there was read on one tick alone). A push deeper lasts: the controller's
# steps go on for many ticks.
PUSH_TICKS = 3
PUSH_REANCHOR_M = 0.00002  # a ferrule pushed this far deeper is held where it went


@dataclass(frozen=True)
class ClampSpec:
    """A terminal's clamp, from the scene file's ``din_rail.clamp``.

    Attributes:
        depth_m: the clamp line, from the mouth along the hole axis.
        hold_n: the pull-out force it holds (push-in clamps hold tens of newtons).
        push_n: the spring friction a push deeper meets once it is closed.
    """

    depth_m: float = 0.009
    hold_n: float = 30.0
    push_n: float = 0.5


@dataclass(frozen=True)
class FerruleInHole:
    """Where a ferrule lies relative to a hole (hole frame: x into the block from the mouth).

    Attributes:
        depth_m: how deep its tip is past the mouth (negative: still before it).
        lateral_m: the largest distance of its axis from the hole's, over its inserted length.
        inside: the inserted length lies within the cross-section (clear of the walls).
        in_bore: its axis lies within the hole's cross-section from ``line_m`` (the clamp
            line) to its tip: there, a ferrule can only be in the bore (the walls keep
            everything else out), however it is cocked and however far PyBullet's soft
            contacts let its surface sink into a wall under load (0.3 mm seen while pushed,
            0.8 mm once let go). ``False`` when the tip is not past ``line_m``.
    """

    depth_m: float
    lateral_m: float
    inside: bool
    in_bore: bool = False


def ferrule_in_hole(
    hole: np.ndarray,
    ferrule: np.ndarray,
    length_m: float,
    radius_m: float,
    hole_size_m: float,
    line_m: float | None = None,
) -> FerruleInHole:
    """The ferrule (world pose of its root end, x out of the tip) against the hole (world
    pose of the mouth, x into the block). ``inside``: every point of its axis past the
    mouth lies within half the hole less the ferrule's radius (+ 0.2 mm of contact give);
    ``in_bore``: see :class:`FerruleInHole` (needs ``line_m``)."""
    to_hole = np.linalg.inv(hole)
    root = (to_hole @ np.append(ferrule[:3, 3], 1.0))[:3]
    tip = (to_hole @ np.append(ferrule[:3, 3] + ferrule[:3, 0] * length_m, 1.0))[:3]
    depth = float(tip[0])
    if depth <= 0.0:
        return FerruleInHole(depth, float(np.linalg.norm(tip[1:])), False)

    def axis_at(x: float) -> np.ndarray:  # where the axis crosses depth x (the root, if deeper)
        return root if root[0] >= x else root + (tip - root) * ((x - root[0]) / (tip[0] - root[0]))

    # The inserted part: from where the axis crosses the mouth (or the root, if inside) to the tip.
    lateral = float(max(np.abs(axis_at(0.0)[1:]).max(), np.abs(tip[1:]).max()))
    in_bore = False
    if line_m is not None and depth >= line_m:
        in_bore = float(max(np.abs(axis_at(line_m)[1:]).max(), np.abs(tip[1:]).max())) < hole_size_m / 2
    return FerruleInHole(depth, lateral, lateral <= hole_size_m / 2 - radius_m + 0.0002, in_bore)


@dataclass
class Clamp:
    """One terminal's clamp in one world. ``wire``: the wire it holds, if any."""

    terminal: str
    hole: np.ndarray  # the true mouth pose
    body: int  # the terminal block
    hole_size_m: float
    spec: ClampSpec
    wire: str | None = None
    depth_m: float = 0.0  # of the held ferrule's tip
    _constraint: int | None = None
    _anchor: np.ndarray | None = None  # the held ferrule's COM in the block frame
    _pushed: bool = False  # a push deeper is passing the clamp: capped at push_n
    _push_ticks: int = 0  # ticks on end the hold (at hold_n) has borne a push of push_n or more
    _resting: dict[str, int] = field(default_factory=dict)  # ticks on end each wire has lain at rest in the bore

    def update(self, client: int, wires: dict[str, Wire], tips: dict[str, np.ndarray]) -> list[tuple[str, dict]]:
        """One tick: engage, slide or release. ``tips``: each wire's ferrule tip, world
        (measured once per tick for every clamp). Returns events (``clamp.engaged``, ...)."""
        events: list[tuple[str, dict]] = []
        if self.wire is not None:
            wire = wires[self.wire]
            where = self._where(wire)
            self.depth_m = where.depth_m
            if where.depth_m < self.spec.depth_m - RELEASE_BACK_M:
                events.append(("clamp.released", {"terminal": self.terminal, "wire": self.wire}))
                self._release(client)
            else:
                self._follow(client, wire)
            return events
        for name, wire in wires.items():
            if np.linalg.norm(tips[name] - self.hole[:3, 3]) > NEAR_M + wire.spec.ferrule_length_m:
                continue
            where = self._where(wire)
            resting = self._resting.get(name, 0) + 1 if where.in_bore and self._at_rest(client, wire) else 0
            self._resting[name] = resting
            if resting >= REST_TICKS:
                self._resting[name] = 0
                self._engage(client, name, wire)
                self.depth_m = where.depth_m
                depth_mm = round(1000 * where.depth_m, 2)
                events.append(("clamp.engaged", {"terminal": self.terminal, "wire": name, "depth_mm": depth_mm}))
                break
        return events

    def _at_rest(self, client: int, wire: Wire) -> bool:
        state = p.getLinkState(
            wire.body,
            wire.ferrule_link,
            computeLinkVelocity=1,
            physicsClientId=client,
        )
        return abs(float(np.dot(state[6], self.hole[:3, 0]))) < AT_REST_M_S

    def _where(self, wire: Wire) -> FerruleInHole:
        spec = wire.spec
        return ferrule_in_hole(
            self.hole,
            wire.ferrule_pose(),
            spec.ferrule_length_m,
            spec.ferrule_diameter_m / 2,
            self.hole_size_m,
            self.spec.depth_m,
        )

    def _ferrule_in_block(self, client: int, wire: Wire) -> np.ndarray:
        block = link_frame_pose(client, self.body, -1)
        return np.linalg.inv(block) @ link_com_pose(client, wire.body, wire.ferrule_link)

    def _engage(self, client: int, name: str, wire: Wire) -> None:
        # Made where the ferrule is: the constraint adds no motion, only a hold up to hold_n.
        anchor = self._ferrule_in_block(client, wire)
        self._hold(client, wire.body, wire.ferrule_link, anchor)
        self.wire = name

    def _follow(self, client: int, wire: Wire) -> None:
        """Let a push deeper through against push_n; re-anchor a ferrule that went deeper or
        slid out (pulled past hold_n): the hold resists motion, never drags it back."""
        now = self._ferrule_in_block(client, wire)
        assert self._anchor is not None
        push = self.push_load_n(client)
        # A push deeper: the hold bears push_n or more and gives way inwards. A ferrule cocked
        # against a wall and pulled out reads a push on a hold that is letting it out
        # (test_a_push_stalled_in_the_hole...: W1 1.5 mm off the axis, +2.9, +2.2, +1.5 N
        # while it slid out 0.015 mm a tick).
        deeper = self._deeper_m(client, now)
        pressed = push >= self.spec.push_n and deeper > 0.0
        self._push_ticks = self._push_ticks + 1 if pressed and not self._pushed else 0
        if self._pushed:
            if push < PUSH_EASED * self.spec.push_n:
                self._pushed = False
                self._rehold(client, wire, now)
            elif deeper > PUSH_REANCHOR_M:
                self._rehold(client, wire, now)
        elif self._push_ticks >= PUSH_TICKS:
            # Bullet caps every row of the constraint alike: while a push passes, the hold
            # across the hole and against turning is push_n too; the walls keep the ferrule
            # in the bore meanwhile.
            self._pushed = True
            self.set_cap(client)
        elif (
            np.linalg.norm(now[:3, 3] - self._anchor[:3, 3]) > SLIP_REANCHOR_M
            and -push >= SLIP_SHARE * self.spec.hold_n
        ):
            self._rehold(client, wire, now)

    def push_load_n(self, client: int) -> float:
        """The load the hold bears along the hole, N: positive, a push deeper; negative, a pull.
        The constraint's first three rows are its force along the axes of its frame on the
        block (the anchor's): measured, a 4.6 N push reads -4.6 on the row along the ferrule."""
        assert self._constraint is not None and self._anchor is not None
        rows = np.asarray(p.getConstraintState(self._constraint, physicsClientId=client)[:3])
        return -float((self._anchor[:3, :3] @ rows) @ self._axis_in_block(client))

    def set_cap(self, client: int) -> None:
        """Cap the hold for its state: push_n while a push passes, else hold_n. Called
        again whenever the physics step changes: Bullet keeps the cap as an impulse."""
        if self._constraint is not None:
            cap = self.spec.push_n if self._pushed else self.spec.hold_n
            p.changeConstraint(self._constraint, maxForce=cap, physicsClientId=client)

    def _axis_in_block(self, client: int) -> np.ndarray:
        block = link_frame_pose(client, self.body, -1)
        return block[:3, :3].T @ self.hole[:3, 0]

    def _deeper_m(self, client: int, now: np.ndarray) -> float:
        assert self._anchor is not None
        return float((now[:3, 3] - self._anchor[:3, 3]) @ self._axis_in_block(client))

    def _rehold(self, client: int, wire: Wire, anchor: np.ndarray) -> None:
        # The hold's frame on the block moves: a new constraint there (changeConstraint
        # sets only the child's pivot and frame, here the ferrule's own COM).
        p.removeConstraint(self._constraint, physicsClientId=client)
        self._hold(client, wire.body, wire.ferrule_link, anchor)

    def _hold(self, client: int, body: int, link: int, anchor: np.ndarray) -> None:
        """A fixed constraint from the block to the ferrule's COM at ``anchor`` (its pose in
        the block frame), capped at hold_n, the clamp's grip (push_n while a push passes,
        :meth:`set_cap`). ``anchor`` is always where the
        ferrule is now, so making it moves nothing and places nothing inside a solid; the cap
        is the clamp's rated hold (tests/test_terminal.py: held against the fingers' pull,
        slid out by it when weaker than the grip, let go above the line)."""
        position, quaternion = position_quaternion(anchor)
        self._constraint = p.createConstraint(
            self.body,
            -1,
            body,
            link,
            p.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=position,
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=quaternion,
            physicsClientId=client,
        )
        self._anchor = anchor
        self.set_cap(client)

    def _release(self, client: int) -> None:
        if self._constraint is not None:
            p.removeConstraint(self._constraint, physicsClientId=client)
        self._constraint, self._anchor, self.wire, self._pushed, self._push_ticks = None, None, None, False, 0
