"""Scenario tests of tactile insertion and the pull test (issue 10): one connection of the
switchgear tree on the simulator, outcome and reason from summary.json, and the same
checked from the simulator's side (the ferrule in its cavity at depth, the clamp engaged)."""

from __future__ import annotations

import json
from typing import ClassVar

import numpy as np
import pytest

from sim.backend import PyBulletBackend
from sim.terminal import ferrule_in_hole
from tests.conftest import REPO
from wiring_bt.runner import Runner, RunOptions, prepare

ONE_CONNECTION = """
version: 1
name: one_connection
include: {switchgear}
backend: {{kind: pybullet, scene: switchgear, seed: {seed}}}
blackboard:
  netlist: [{{wire: {wire}, terminal: {terminal}}}]
root:
  for_each: {{items: "{{netlist}}", as: connection, report: connections, child: {{subtree: connect_wire}}}}
"""


class Inspected(PyBulletBackend):
    """The simulator's view at the end of the run: where each ferrule lies in each hole."""

    final: ClassVar[dict] = {}

    def close(self) -> None:
        truth = {"clamps": {name: clamp.wire for name, clamp in self.clamps.items()}, "held": self.grasped_wire}
        for terminal_name, terminal in self.scene.terminals.items():
            for wire_name, slot in self.scene.wires.items():
                wire = slot.wire
                where = ferrule_in_hole(
                    terminal.true,
                    wire.ferrule_pose(),
                    wire.spec.ferrule_length_m,
                    wire.spec.ferrule_diameter_m / 2,
                    0.005,
                )
                truth[(wire_name, terminal_name)] = where
        truth["tcp"] = self.tcp_pose()
        truth["nominal"] = {name: t.nominal for name, t in self.scene.terminals.items()}
        truth["true"] = {name: t.true for name, t in self.scene.terminals.items()}
        Inspected.final = truth
        super().close()


def run_connection(tree_file, tmp_path, inject=(), wire="W1", terminal="X1.1", seed=0, text=None):
    path = tree_file(
        text
        or ONE_CONNECTION.format(switchgear=REPO / "trees" / "switchgear.yaml", wire=wire, terminal=terminal, seed=seed)
    )
    options = RunOptions(out_dir=tmp_path / "run", console=None, inject=list(inject))
    result = Runner(prepare(path, options), options).run(backend_factory=Inspected)
    return result, json.loads((tmp_path / "run" / "summary.json").read_text())


def events(tmp_path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]


def _clamped(wire: str, terminal: str) -> bool:
    truth = Inspected.final
    where = truth[(wire, terminal)]
    return truth["clamps"][terminal] == wire and where.depth_m > 0.009


@pytest.mark.slow  # 60-70 s: `python -m pytest -m slow` runs it
def test_a_hole_off_its_nominal_pose_is_still_inserted(tree_file, tmp_path) -> None:
    # Seed 1 draws X1.2 0.9 mm off its nominal place along the hole's y; the fault adds 1.5.
    # The 1.5 mm funnel guides W1's 2.6 mm ferrule in under the force RNN's 0.3 N dead zone
    # (peak 0.0 N at 90b54eb, 0.21 N at 68890b2): it is the funnel, not touch, that finds it.
    inject = ["hole_misaligned:mm=1.5,terminal=X1.2"]
    result, summary = run_connection(tree_file, tmp_path, inject=inject, terminal="X1.2", seed=1)
    off = np.linalg.inv(Inspected.final["nominal"]["X1.2"]) @ Inspected.final["true"]["X1.2"]
    assert np.linalg.norm(off[1:3, 3]) > 0.0022  # more than the 1.2 mm clearance + 1 mm
    assert result.status == "SUCCESS", summary["reason"]
    (row,) = summary["connections"]
    assert row["status"] == "SUCCESS" and row["insertion_mode"] == "closed_loop"
    # In the hole by the robot's own estimate, which knows the tip's depth to a few mm (the
    # side camera's): past judged_stall_m (5 mm) a stalled push is left to the pull test. On
    # 2026-12-25's machine (at 02016e8 and at 04d8a8e alike) the push stalled 8.74 mm in by
    # the estimate, 9.08 mm by the simulator's, the ferrule jammed 2.4 mm off the nominal
    # axis just past the 9 mm clamp line, and the pull test held 3.08 N; the test asked > 9.0
    # of the estimate, which the machine that wrote it met and this one missed.
    assert row["pull_force_n"] >= 1.0 and row["depth_mm"] > 5.0
    assert _clamped("W1", "X1.2")  # the simulator agrees: in its cavity past the clamp line, held
    assert Inspected.final["held"] is None  # let go


@pytest.mark.slow  # about 60 s: `python -m pytest -m slow` runs it
def test_a_hole_beyond_the_funnels_reach_is_taken_by_the_lateral_compliance(tree_file, tmp_path) -> None:
    # W2's 4 mm ferrule has 0.5 mm of clearance in its hole, and the funnel is 1.5 mm; X1.2
    # moved 3 mm on seed 0. The tip lands on the block's face beside the funnel; the push
    # stalls (the first touches chatter: ~1 N across the hole in 10-30 ms knocks, which
    # the pads do not feel), the spiral finds the funnel ~1 mm from there, and in the funnel
    # the RNN reads the wire pushed across, 0.4-0.9 N, and the lateral compliance (k_lat)
    # carries the tool the rest of the way across: in on the first try (clamped at 10.7 mm,
    # the pull test held 3.35 N within 0.04 mm, the tool turned 7.2°). With the compliance's
    # reach at 2 mm it ran out there and the turns took over, 26° of them, the tool's rear
    # swinging 16 mm aside and the ferrule wedged 4-6 mm in: all three tries failed safely
    # (traced at 42f7a74). Before the RNN was trained on grasps at the fingertips' row it
    # read ~0 N in the funnel and the compliance did nothing (W2 pushed in askew, 8.6 mm).
    inject = ["hole_misaligned:mm=3.0,terminal=X1.2"]
    result, summary = run_connection(tree_file, tmp_path, inject=inject, wire="W2", terminal="X1.2")
    off = np.linalg.inv(Inspected.final["nominal"]["X1.2"]) @ Inspected.final["true"]["X1.2"]
    assert np.linalg.norm(off[1:3, 3]) > 0.0025  # beyond the funnel and the clearance together
    assert result.status == "SUCCESS", summary["reason"]
    (row,) = summary["connections"]
    assert row["attempts_by_stage"]["insert until held"] == 1
    assert _clamped("W2", "X1.2")
    assert Inspected.final["held"] is None


@pytest.mark.slow  # 60-70 s each: `python -m pytest -m slow` runs them
@pytest.mark.parametrize(
    ("wire", "terminal", "named"),
    [
        # W2's 3.5 mm wire pushed on the block's face reads the grasp's slip, ~4 N: the push
        # stalls at the mouth, the spiral finds nothing, and it is a collision.
        ("W2", "X1.2", ("collision",)),
        # W1's 2 mm wire bows against the face near the RNN's 0.3 N dead zone. Under it
        # (traced at f17cc87: Bullet's contact 1-6 N on the face, the RNN 0 most ticks, the
        # tool 8 mm on) the push reports done and the pull test, measured from the wrist in
        # free air, finds it loose; over it (bf78a01, the retrained regressor and this
        # install's libraries) all three tries stall at the mouth, a collision. Either is the
        # safe failure. (Measured from the wrist after the push, the push easing off had read
        # 3.2 N "held": nothing clamped, the wire fell when let go.)
        ("W1", "X1.1", ("pull test", "collision")),
    ],
)
def test_a_misalignment_beyond_what_contact_corrects_fails_safely_and_puts_the_wire_back(
    tree_file, tmp_path, wire: str, terminal: str, named: tuple[str, ...]
) -> None:
    result, summary = run_connection(
        tree_file, tmp_path, inject=[f"hole_misaligned:mm=8,terminal={terminal}"], wire=wire, terminal=terminal
    )
    assert result.status == "FAILURE"
    (row,) = summary["connections"]
    assert row["status"] == "FAILURE" and any(n in row["failure_reason"] for n in named), row["failure_reason"]
    assert row["attempts_by_stage"]["insert until held"] == 3
    names = [e["event"] for e in events(tmp_path)]
    # Pushing against the block's face never tripped the arm's contact monitor.
    assert "motion.collision" not in names
    assert "place.released" in names  # the wire put back on the rack, let go by the fingers' sensing
    truth = Inspected.final
    assert truth["held"] is None and truth["clamps"][terminal] is None
    assert truth[(wire, terminal)].depth_m < 0.0  # never went in


OPEN_LOOP = """
version: 1
name: open_loop
backend: {{kind: pybullet, scene: switchgear, seed: {seed}}}
root:
  sequence:
    children:
      - detect_terminal: {{wire: {wire}, views: 12, out: terminal_pose}}
      - grasp_wire: {{pose: "{{terminal_pose}}", out: grasp_pose}}
      - verify_grasp: {{}}
      - correct_pose: {{}}
      - insert_wire: {{terminal: {terminal}, mode: open_loop}}
      - verify_connection: {{}}
"""


def test_open_loop_stops_on_a_collision_the_regressor_reads(tree_file, tmp_path) -> None:
    # Open loop (thesis §2.5.5) pushes straight in; with the hole 8 mm off, the ferrule meets
    # the block's face and the collision regressor, not the force limit, stops it.
    text = OPEN_LOOP.format(seed=0, wire="W1", terminal="X1.1")
    result, summary = run_connection(tree_file, tmp_path, inject=["hole_misaligned:mm=8,terminal=X1.1"], text=text)
    assert result.status == "FAILURE"
    assert "collision: the collision regressor reads" in summary["reason"], summary["reason"]
    (done,) = [e for e in events(tmp_path) if e["event"] == "insert.result"]
    assert done["row"]["insertion_mode"] == "open_loop" and done["row"]["peak_force_n"] < 6.0
    assert Inspected.final[("W1", "X1.1")].depth_m < 0.0  # it never went in
    assert Inspected.final["held"] == "W1"  # backed out, still holding it


@pytest.mark.slow  # each about 40 s: `python -m pytest -m slow` runs them
@pytest.mark.parametrize(
    "seed",
    [
        # benchmarks/insert.py's open_loop_in_region seeds, W2's 4 mm ferrule in X1.2 (0.5 mm
        # of clearance). 4000: with one frame above collision_n enough to stop, it stopped
        # 9.7 mm before the mouth (the regressor read 2.0 N on the third frame of the push,
        # nothing touching the wire).
        4000,
        # 4042, the hole 0.8 mm off: the ferrule rubbed on a wall inside the hole and the
        # regressor read up to 4.1 N, 7 frames on end above 3.3 N; judged over the whole
        # push, it was stopped as a collision 4.4 mm in.
        4042,
        # 4027, the hole 0.95 mm off: ~1 N across the hole and nothing along it for 7 mm (a
        # wire held off the axis): called buckling when a load across was enough.
        4027,
    ],
)
def test_open_loop_inserts_in_the_admissible_region_rubbing_and_all(tree_file, tmp_path, seed: int) -> None:
    result, summary = run_connection(tree_file, tmp_path, text=OPEN_LOOP.format(seed=seed, wire="W2", terminal="X1.2"))
    assert result.status == "SUCCESS", summary["reason"]
    assert _clamped("W2", "X1.2")


def test_a_tactile_dropout_during_insertion_stops_it_naming_the_sensor(tree_file, tmp_path) -> None:
    result, summary = run_connection(tree_file, tmp_path, inject=["tactile_dropout:during=insertion"])
    assert result.status == "FAILURE"
    (row,) = summary["connections"]
    assert "tactile sensor" in row["failure_reason"] and "insertion" in row["failure_reason"], row["failure_reason"]
    assert Inspected.final["clamps"]["X1.1"] is None  # nothing was pushed in blind
    assert Inspected.final["held"] is None


# W1 into X1.1 on seed 0 after the switchgear tree's grasp stage; {steps}: the sequence's
# later children (literal YAML, indented as children of it).
W1_AFTER_THE_GRASP = """
version: 1
name: {name}
include: {switchgear}
backend: {{kind: pybullet, scene: switchgear, seed: 0}}
blackboard:
  netlist: [{{wire: W1, terminal: X1.1}}]
root:
  for_each:
    items: "{{netlist}}"
    as: connection
    report: connections
    child:
      sequence:
        children:
          - subtree: grasp_until_good
{steps}"""

SHORT_FIRST_STEPS = """\
          - retry:
              name: insert until held
              attempts: 2
              as: insert_attempt
              child:
                sequence:
                  children:
                    - correct_pose: {}
                    - selector:
                        children:
                          # The first try stops 5 mm in, short of the 9 mm clamp line.
                          - sequence:
                              children:
                                - check: {key: insert_attempt, equals: 1}
                                - insert_wire: {terminal: X1.1, depth_m: 0.005}
                          - insert_wire: {terminal: X1.1}
                    - verify_connection: {}
"""


def test_a_ferrule_short_of_the_clamp_fails_the_pull_test_and_the_retry_inserts_it(tree_file, tmp_path) -> None:
    text = W1_AFTER_THE_GRASP.format(
        name="short_first", switchgear=REPO / "trees" / "switchgear.yaml", steps=SHORT_FIRST_STEPS
    )
    result, summary = run_connection(tree_file, tmp_path, text=text)
    assert result.status == "SUCCESS", summary["reason"]
    pulls = [e for e in events(tmp_path) if e["event"] == "pull.tested"]
    assert [p["passed"] for p in pulls] == [False, True]
    assert pulls[0]["pull_n"] < 0.5  # the loose ferrule came along: next to no force
    assert any("pull test" in f["reason"] for f in summary["failures"])
    assert summary["connections"][0]["attempts_by_stage"]["insert until held"] == 2
    assert _clamped("W1", "X1.1")


BOTTOMED_STEPS = """\
          - correct_pose: {}
          # Past the hole's 12 mm bottom: the push stalls there, clamped.
          - insert_wire: {terminal: X1.1, depth_m: 0.02}
          - verify_connection: {}
"""


@pytest.mark.slow  # about 45 s: `python -m pytest -m slow` runs it
def test_a_push_stalled_in_the_hole_is_judged_by_the_pull_test(tree_file, tmp_path) -> None:
    # Backing out of a stall deep in the hole would leave a clamped wire there and the fingers
    # empty (switchgear seed 1: W2 stalled 7.2 mm in, clamped, and every retry found nothing
    # in the fingers); past judged_stall_m the push ends and the pull test judges.
    text = W1_AFTER_THE_GRASP.format(
        name="bottomed", switchgear=REPO / "trees" / "switchgear.yaml", steps=BOTTOMED_STEPS
    )
    result, summary = run_connection(tree_file, tmp_path, text=text)
    assert result.status == "SUCCESS", summary["reason"]
    (done,) = [e for e in events(tmp_path) if e["event"] == "insert.result"]
    assert "in the hole: the pull test judges" in done["result"], done["result"]
    assert done["row"]["stalled_short_mm"] > 5.0
    (pull,) = [e for e in events(tmp_path) if e["event"] == "pull.tested"]
    assert pull["passed"]
    assert _clamped("W1", "X1.1")


def test_an_unreachable_terminal_fails_before_moving_naming_it(tree_file, tmp_path) -> None:
    result, summary = run_connection(tree_file, tmp_path, inject=["unreachable_target:target=terminal,terminal=X1.1"])
    assert result.status == "FAILURE"
    reason = summary["connections"][0]["failure_reason"]
    assert "cannot reach terminal X1.1" in reason, reason
    starts = [e for e in events(tmp_path) if e["event"] == "skill.start" and e["skill"] == "insert_wire"]
    failures = [e for e in events(tmp_path) if e["event"] == "node.failure" and e.get("skill") == "insert_wire"]
    assert starts and all(f["sim_time_s"] == s["sim_time_s"] for s, f in zip(starts, failures, strict=True))


@pytest.mark.parametrize("bad", ["during=sometimes", "during=insertion,mm=0"])
def test_insertion_scoped_faults_are_checked(bad) -> None:
    from wiring_bt.errors import UserError
    from wiring_bt.faults import parse_plan

    with pytest.raises(UserError):
        parse_plan([f"grasp_slip:{bad}"])


@pytest.mark.slow
def test_a_slip_during_insertion_is_caught_and_the_retry_inserts(tree_file, tmp_path) -> None:
    result, summary = run_connection(tree_file, tmp_path, inject=["grasp_slip:during=insertion,attempt=1,mm=8"])
    assert result.status == "SUCCESS", summary["reason"]
    acted = [e for e in events(tmp_path) if e["event"] == "fault.acted" and e["fault"].startswith("grasp_slip")]
    assert acted  # it slid
    assert summary["connections"][0]["attempts_by_stage"]["insert until held"] == 2
    assert _clamped("W1", "X1.1")
    assert np.isfinite(summary["connections"][0]["pull_force_n"])


@pytest.mark.parametrize(
    ("shape", "deg", "grasps"),
    [
        # A single curve 15 mm behind the ferrule: the first grasp holds the straight wire
        # behind it, the side camera sees the terminal tilted by the bend, closed loop puts
        # it in (seed 2000 W3: 35.2° measured).
        pytest.param("c1", 35.0, 1, marks=pytest.mark.slow),
        # An s-shape 15-30 mm behind it: the first grasp closes on the bend, which touch
        # calls bad; the retry grasps 15 mm further back, behind the bend (59 mm out).
        pytest.param("c2", 35.0, 2, marks=pytest.mark.slow),
    ],
)  # each about 50 s: `python -m pytest -m slow -k bent` runs them
def test_a_bent_free_end_is_inserted_by_closed_loop(tree_file, tmp_path, shape: str, deg: float, grasps: int) -> None:
    inject = [f"wire_bent:wire=W3,shape={shape},deg={deg:g}"]
    result, summary = run_connection(tree_file, tmp_path, inject=inject, wire="W3", terminal="X1.3", seed=2000)
    assert result.status == "SUCCESS", summary["reason"]
    connection = summary["connections"][0]
    assert connection["insertion_mode"] == "closed_loop"
    assert connection["attempts_by_stage"]["grasp until good"] == grasps
    measured = [e for e in events(tmp_path) if e["event"] == "correct.measured"][-1]
    if shape == "c1":
        assert measured["angle_deg"] > 0.8 * deg  # the terminal really came in tilted
    else:
        assert measured["distance_mm"] > 55  # held behind the bend
    assert _clamped("W3", "X1.3")


@pytest.mark.slow  # about 60 s: `python -m pytest -m slow` runs it
def test_a_bent_wires_tail_dragged_on_the_table_does_not_turn_it_in_the_fingers(tree_file, tmp_path) -> None:
    # benchmarks/insert.py C1 seed 2044: W2 bent 33.8° is turned onto the hole's axis with its
    # straight part, and its 18 cm tail behind the fingers, tipped down as far; the tail meets
    # the table as the hand comes down. In the 3 N grasp grip it turned the wire, and the
    # first insertion pushed the ferrule beside the hole (the pull test failed it); squeezed
    # to carry_grip_n on the way, the first one goes in.
    inject = ["wire_bent:wire=W2,shape=c1,deg=33.8"]
    result, summary = run_connection(tree_file, tmp_path, inject=inject, wire="W2", terminal="X1.2", seed=2044)
    assert result.status == "SUCCESS", summary["reason"]
    (row,) = summary["connections"]
    assert row["attempts_by_stage"]["insert until held"] == 1
    assert _clamped("W2", "X1.2")


BARE_PULL = """
version: 1
name: bare_pull
backend: {kind: pybullet, scene: switchgear, seed: 0}
blackboard:
  insertion: {terminal: X1.1, hole: somewhere}
root:
  verify_connection: {}
"""


def test_the_pull_test_refuses_an_insertion_that_did_not_measure_the_wrist_in_free_air(tree_file, tmp_path) -> None:
    # Measured after the push instead, a push easing off as the tool pulls reads as the
    # clamp's hold (X1.1 moved 8 mm: 3.2 N "held", nothing clamped): no judgement without it.
    result, summary = run_connection(tree_file, tmp_path, text=BARE_PULL)
    assert result.status == "FAILURE"
    assert "no free_wrist_n" in summary["reason"], summary["reason"]
