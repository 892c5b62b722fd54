"""Scenario tests of the wiring tree on the simulator: outcome and reason from summary.json,
with faults injected (issue: detect, grasp with tactile verification and retry, correct)."""

from __future__ import annotations

import json
import statistics

import numpy as np
import pytest

from sim.backend import PyBulletBackend
from tests.conftest import REPO, run_cli
from wiring_bt.runner import Runner, RunOptions, prepare

ONE_WIRE = """
version: 1
name: one_wire
include: {switchgear}
backend: {{kind: pybullet, scene: switchgear, seed: {seed}}}
blackboard:
  netlist: [{{wire: {wire}, terminal: X1.1}}]
root:
  for_each:
    items: "{{netlist}}"
    as: connection
    report: connections
    child:
      # The switchgear tree's grasp stage, then the wire measured and put back: these tests
      # are about finding and grasping (insertion's own are in tests/test_insertion.py).
      sequence:
        children:
          - subtree: grasp_until_good
          - correct_pose: {admissible}
          - subtree: put_back
"""


SWITCHGEAR_ADMITS = "{max_angle_deg: 45.0, max_distance_m: 0.065}"  # trees/switchgear.yaml's correct_pose


def run_one_wire(
    tree_file, tmp_path, wire="W1", seed=0, inject=(), backend_class=PyBulletBackend, admissible=SWITCHGEAR_ADMITS
):
    path = tree_file(
        ONE_WIRE.format(switchgear=REPO / "trees" / "switchgear.yaml", wire=wire, seed=seed, admissible=admissible)
    )
    options = RunOptions(out_dir=tmp_path / "run", console=None, inject=list(inject))
    result = Runner(prepare(path, options), options).run(backend_factory=backend_class)
    return result, json.loads((tmp_path / "run" / "summary.json").read_text())


def events(tmp_path) -> list[dict]:
    return [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]


def test_a_clean_run_wires_every_connection(tmp_path) -> None:
    # The whole tree: every connection detected, grasped, verified, corrected, inserted and
    # pull-tested; and, from the simulator's side at the end, every wire still clamped in
    # its terminal (letting go and backing off dragged none out, nor swept a neighbour).
    from tests.test_insertion import Inspected

    options = RunOptions(out_dir=tmp_path / "run", console=None)
    result = Runner(prepare(REPO / "trees" / "switchgear.yaml", options), options).run(backend_factory=Inspected)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert result.status == "SUCCESS", summary.get("reason")
    rows = summary["connections"]
    assert [(c["wire"], c["terminal"], c["status"]) for c in rows] == [
        ("W1", "X1.1", "SUCCESS"),
        ("W2", "X1.2", "SUCCESS"),
        ("W3", "X1.3", "SUCCESS"),
    ]
    for row in rows:
        assert row["insertion_mode"] == "closed_loop" and row["pull_force_n"] >= 3.0 and row["robot_s"] > 0
        assert set(row["attempts_by_stage"]) == {"grasp until good", "transport until clear", "insert until held"}
    # The figure is the median over connections: a connection that needed a second
    # insertion takes longer (seed 0's W2 since the retrained force regressor: the first push
    # stalled at X1.2's mouth, the retry went in; 34.6 s, the others 19.6 and 21.7 s).
    assert statistics.median(row["robot_s"] for row in rows) <= 30
    truth = Inspected.final
    assert truth["clamps"] == {"X1.1": "W1", "X1.2": "W2", "X1.3": "W3", "X1.4": None}
    for wire, terminal in (("W1", "X1.1"), ("W2", "X1.2"), ("W3", "X1.3")):
        assert truth[(wire, terminal)].depth_m > 0.009
    measured = [e for e in events(tmp_path) if e["event"] == "correct.measured"]
    # Once per connection on the way to the hole, and again before each later insertion.
    tries = sum(row["attempts_by_stage"]["insert until held"] for row in rows)
    assert len(measured) == tries and all(e["admissible"] for e in measured)
    # Insertion and the pull test touch on purpose: the arm's contact monitor never tripped.
    assert not [e for e in events(tmp_path) if e["event"] == "motion.collision"]


@pytest.mark.parametrize("mode", ["", ",mode=short"], ids=["tilted", "short"])
def test_a_bad_grasp_is_caught_by_touch_and_retried(tree_file, tmp_path, mode) -> None:
    # tilted (the default): pitched 35° in the pads' plane; short: the pads straddle the
    # ferrule's root, 15 mm from the tip.
    result, summary = run_one_wire(tree_file, tmp_path, inject=[f"bad_grasp:wire=W1,attempt=1{mode}"])
    assert result.status == "SUCCESS", summary["reason"]
    (connection,) = summary["connections"]
    assert connection["status"] == "SUCCESS" and connection["attempts"] == 2
    failures = [f for f in summary["failures"] if f["node"].endswith("verify_grasp")]
    assert len(failures) == 1 and failures[0]["reason"].startswith("bad grasp: the classifier gives P(good)")
    bad, good = (e["excess_mm"] for e in events(tmp_path) if e["event"] == "grasp.classified")
    # Short: the pads on the ferrule, the fingers stop wider than on the insulation (what
    # the flat pad alone cannot tell); tilted: on the insulation, caught by the taxels. (On
    # the insulation the pads and the wire overlap by up to ~0.2 mm under the grip, the
    # contacts' penetration: the excess reads -0.2 to 0 mm.)
    assert (bad > 0.3) if mode else (bad < 0.1)
    assert good < 0.1


def test_detection_miss_succeeds_with_the_remaining_views(tree_file, tmp_path) -> None:
    result, summary = run_one_wire(tree_file, tmp_path, inject=["detection_miss:views=4"])
    assert result.status == "SUCCESS", summary["reason"]
    detected = next(e for e in events(tmp_path) if e["event"] == "detect.terminal")
    # The terminal was hidden in the first 4 views (the detector may still fire on the bare
    # wire end in one or two of them); the rest sufficed.
    assert detected["views"] == 12 and detected["seen"] < 12
    assert summary["connections"][0]["status"] == "SUCCESS"


def test_detection_miss_of_every_view_fails_saying_how_many_saw_it(tree_file, tmp_path) -> None:
    result, summary = run_one_wire(tree_file, tmp_path, inject=["detection_miss:views=40"])
    assert result.status == "FAILURE"
    assert "the terminal of W1 was seen in 0 of 24 views (at least 3 needed" in summary["reason"]
    assert summary["connections"][0]["attempts"] == 3


def test_a_blacked_out_hand_camera_fails_naming_it(tree_file, tmp_path) -> None:
    result, summary = run_one_wire(tree_file, tmp_path, inject=["camera_blackout:camera=hand"])
    assert result.status == "FAILURE" and result.exit_code == 1
    assert "the hand camera returned black frames (24 of 24 views)" in summary["reason"]


def test_a_displaced_wire_is_found_and_grasped_where_it_really_lies(tree_file, tmp_path) -> None:
    truth = {}

    class Probe(PyBulletBackend):
        def start(self, faults):
            super().start(faults)
            truth["nominal"] = self.named_poses()["W2.ferrule"].position_m
            truth["tip"] = self.scene.wires["W2"].wire.tip_position()

        def close(self):
            truth["held"] = self.grasped_wire
            super().close()

    result, summary = run_one_wire(
        tree_file, tmp_path, wire="W2", inject=["terminal_displaced:wire=W2,mm=15"], backend_class=Probe
    )
    assert result.status == "SUCCESS", summary["reason"]
    detected = next(e for e in events(tmp_path) if e["event"] == "detect.terminal")
    error = np.linalg.norm(np.array(detected["tip_m"]) - truth["tip"])
    assert error < 0.006  # found where it really lies ...
    assert np.linalg.norm(truth["tip"][:2] - truth["nominal"][:2]) > 0.008  # ... which is not where it should be


def test_a_grasp_too_far_back_passes_touch_and_is_refused_by_the_side_camera(tree_file, tmp_path) -> None:
    # Held 61 mm from the tip the pads feel a wire like any other; correct_pose's side
    # camera measures it outside the thesis' admissible region (d <= 50 mm, correct_pose's
    # default; trees/switchgear.yaml's closed loop admits 65 mm) and the connection fails safely.
    result, summary = run_one_wire(tree_file, tmp_path, inject=["bad_grasp:wire=W1,mode=long"], admissible="{}")
    assert result.status == "FAILURE" and result.exit_code == 1
    (connection,) = summary["connections"]
    assert connection["status"] == "FAILURE" and connection["attempts"] == 1
    assert "the terminal protrudes" in connection["failure_reason"]
    assert "(at most 50 mm)" in connection["failure_reason"]
    assert not [f for f in summary["failures"] if f["node"].endswith("verify_grasp")]


# faults act where and when they say (DESIGN §8) -------------------------------------------


def acted(summary: dict, name: str) -> int:
    return next(f["acted"] for f in summary["faults"] if f["name"] == name)


def tip_probe(truth: dict[str, np.ndarray], wire: str = "W1") -> type[PyBulletBackend]:
    """The PyBullet backend, noting where ``wire``'s tip really is at the start and the end."""

    class Probe(PyBulletBackend):
        def start(self, faults):
            super().start(faults)
            truth["tip"] = self.scene.wires[wire].wire.tip_position()

        def close(self):
            truth["tip_after"] = self.scene.wires[wire].wire.tip_position()
            super().close()

    return Probe


def test_a_silent_tactile_sensor_undoes_the_grasp_names_the_sensor_and_the_retry_succeeds(tree_file, tmp_path) -> None:
    truth: dict[str, np.ndarray] = {}
    Probe = tip_probe(truth)

    result, summary = run_one_wire(tree_file, tmp_path, inject=["tactile_dropout:attempt=1"], backend_class=Probe)
    assert result.status == "SUCCESS", summary["reason"]
    assert summary["connections"][0]["attempts"] == 2
    (failure,) = [f for f in summary["failures"] if f["node"].endswith("verify_grasp")]
    assert failure["reason"].startswith("tactile sensor: nothing new for")
    assert acted(summary, "tactile_dropout") == 1  # in attempt 1 only
    # The grasp was undone (open, retract) before the retry detected the wire again: it saw
    # the terminal in every view, and the wire ended where it began.
    detections = [e for e in events(tmp_path) if e["event"] == "detect.terminal"]
    assert len(detections) == 2 and detections[1]["seen"] == detections[1]["views"]
    assert np.linalg.norm(truth["tip_after"] - truth["tip"]) < 0.005


def test_a_wire_put_back_after_a_retried_bad_grasp_lies_where_it_was(tree_file, tmp_path) -> None:
    # Issue: after bad_grasp:attempt=1 and a good retry, W1 used to be put back 30 mm
    # sideways (the old grasp aid held the wire bent; let go, it sprang). place_wire checks
    # its own release; the truth says where the wire really lies.
    truth: dict[str, np.ndarray] = {}
    Probe = tip_probe(truth)

    result, summary = run_one_wire(
        tree_file, tmp_path, inject=["bad_grasp:wire=W1,attempt=1,mode=short"], backend_class=Probe
    )
    assert result.status == "SUCCESS", summary["reason"]
    assert summary["connections"][0]["attempts"] == 2
    (released,) = [e for e in events(tmp_path) if e["event"] == "place.released"]
    assert released["off_mm"] < 2.0 and released["pad_n_held"] > 1.0
    assert released["pad_n_open"] < 0.6 and released["pad_n_risen"] < 0.6
    assert np.linalg.norm(truth["tip_after"][:2] - truth["tip"][:2]) < 0.004


@pytest.mark.slow  # 25-30 s, two runs; tests/test_sim.py slides the wire in the fingers too
def test_grasp_slip_slides_the_wire_says_so_and_the_side_camera_measures_it(tree_file, tmp_path) -> None:
    run_one_wire(tree_file, tmp_path / "clean")
    result, summary = run_one_wire(tree_file, tmp_path, inject=["grasp_slip:wire=W1,mm=8"])
    assert result.status == "SUCCESS", summary["reason"]
    (slid,) = [e for e in events(tmp_path) if e["event"] == "fault.acted" and e["fault"].startswith("grasp_slip")]
    assert "W1 slid" in slid["what"] and acted(summary, "grasp_slip") == 1
    measured = [e["distance_mm"] for e in events(tmp_path) if e["event"] == "correct.measured"]
    (clean_measured,) = [
        json.loads(line)["distance_mm"]
        for line in (tmp_path / "clean" / "run" / "events.jsonl").read_text().splitlines()
        if json.loads(line)["event"] == "correct.measured"
    ]
    assert clean_measured - measured[0] > 5.0  # the terminal protrudes ~8 mm less


def test_an_attempt_limited_fault_acts_only_in_that_try(tree_file, tmp_path) -> None:
    # The first try succeeds, so grasp_slip:attempt=2 never meets its try: it does not act,
    # and the summary says so (acted 0) rather than pretending.
    result, summary = run_one_wire(tree_file, tmp_path, inject=["grasp_slip:wire=W1,attempt=2"])
    assert result.status == "SUCCESS", summary["reason"]
    assert acted(summary, "grasp_slip") == 0
    assert not [e for e in events(tmp_path) if e["event"] == "fault.acted"]
    unused = [e for e in events(tmp_path) if e["event"] == "fault.unused"]
    assert [e["fault"] for e in unused] == ["grasp_slip:wire=W1,attempt=2"]


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("bad_grasp:wire=W9", "scene 'switchgear' has no wire 'W9'"),
        ("camera_blackout:camera=top", "scene 'switchgear' has no camera 'top' (cameras: hand, side)"),
        ("hole_misaligned:terminal=X1.9", "scene 'switchgear' has no terminal 'X1.9'"),
        ("hole_misaligned:wire=W2", "fault 'hole_misaligned' has no key 'wire'"),
        ("tactile_dropout:attempt=0", "is below the minimum 1"),
        ("terminal_displaced:mm=nan", "expected a finite number"),
        ("terminal_displaced:attempt=1", "cannot be limited to one try"),
    ],
)
def test_a_fault_that_cannot_act_is_refused_before_the_run(tmp_path, fault: str, message: str) -> None:
    result = run_cli("run", "trees/switchgear.yaml", "--inject", fault, "--out", str(tmp_path / "r"), "--quiet")
    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stdout + result.stderr
    assert "Traceback" not in result.stderr
