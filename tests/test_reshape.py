"""Scenario tests of rope reshaping on the simulator (thesis ch. 5): trees/reshape.yaml and
the reshape_rope skill, outcome and reason from summary.json and events.jsonl."""

from __future__ import annotations

import json

import pytest

from tests.conftest import REPO, run_cli

ONE_STEP = """
version: 1
name: reshape_one_step
backend: {{kind: pybullet, scene: reshape, seed: {seed}}}
root:
  reshape_rope: {{target: {target}, policy: expert, max_steps: {steps}}}
"""


def _events(run: object) -> list[dict]:
    return [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]  # type: ignore[operator]


def test_a_bad_target_is_refused_before_anything_moves(tree_file, tmp_path) -> None:
    path = tree_file(ONE_STEP.format(seed=0, target="spiral", steps=1))
    result = run_cli("run", str(path), "--out", str(tmp_path / "run"), timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "unknown target shape 'spiral'" in result.stdout + result.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "ERROR"


@pytest.mark.slow  # ~40 s: one pick-and-drop with the real arm
def test_one_pick_and_drop_is_reported_step_by_step(tree_file, tmp_path) -> None:
    path = tree_file(ONE_STEP.format(seed=3, target="arc120", steps=1))
    result = run_cli("run", str(path), "--out", str(tmp_path / "run"), timeout=600)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    reshape = summary["reshape"]
    assert reshape["target"] == "arc120" and reshape["policy"] == "expert"
    assert reshape["steps"] == 1 and len(reshape["overlaps"]) == 2
    assert reshape["overlap"] == reshape["overlaps"][-1]
    if summary["status"] != "SUCCESS":
        assert result.returncode == 1
        assert summary["failures"][-1]["reason"].startswith(f"overlap {reshape['overlap']:.2f} after 1 pick-and-drops")
    steps = [e for e in _events(tmp_path / "run") if e["event"] == "reshape.step"]
    assert [e["step"] for e in steps] == [0, 1]
    assert "reshape.step" in result.stdout  # one console line per step


@pytest.mark.slow  # ~2 min: the untangling pick-and-drops
def test_rope_tangle_is_seen_as_a_loop_and_pulled_out_of_it(tree_file, tmp_path) -> None:
    # The rope starts crossed over itself (a loop in its mask): the skill pulls an end out
    # of the loop until the mask has none, or fails within its steps saying the rope still
    # crosses itself.
    path = tree_file(ONE_STEP.format(seed=1, target="arc120", steps=3))
    run_cli("run", str(path), "--inject", "rope_tangle", "--out", str(tmp_path / "run"), timeout=900)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    events = _events(tmp_path / "run")
    steps = [e for e in events if e["event"] == "reshape.step"]
    assert steps[0]["loops"] >= 1  # the crossing is seen
    assert summary["reshape"]["untangle_steps"] >= 1
    if steps[-1]["loops"]:
        assert "the rope crosses itself" in summary["failures"][-1]["reason"]
    else:  # untangled: the loop is gone and the skill went on to reshape
        untangled = next(e["step"] for e in steps if e["loops"] == 0)
        assert untangled <= summary["reshape"]["untangle_steps"]


@pytest.mark.slow  # ~30 s: two pick-and-drops
def test_a_hand_in_the_arm_s_path_stops_a_pick_and_drop_and_the_rope_is_let_go(tree_file, tmp_path) -> None:
    # --inject collision on the reshape scene: a hand reaches into the arm's path while
    # the fingers hold the rope. The contact monitor stops the arm, the fingers open there
    # (the rope is not dragged off the table by the park), and the skill goes on.
    path = tree_file(ONE_STEP.format(seed=3, target="arc120", steps=2))
    run_cli("run", str(path), "--inject", "collision", "--out", str(tmp_path / "run"), timeout=600)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    events = _events(tmp_path / "run")
    acts = [e["what"] for e in events if e["event"] == "fault.acted"]
    assert any(what.startswith("the arm hit the obstacle") for what in acts), acts
    void = [e for e in events if e["event"] == "reshape.void"]
    assert void and void[0]["reason"].startswith("collision during reshape_rope"), void
    assert void[0]["reason"].endswith("let go of the rope where the arm stopped")
    steps = [e for e in events if e["event"] == "reshape.step"]
    assert [e["step"] for e in steps] == [0, 1, 2]  # the rope was seen after the stop and used again
    assert summary["reshape"]["lost_steps"] >= 1


def test_the_reshape_tree_is_valid_and_names_its_target() -> None:
    result = run_cli("validate", str(REPO / "trees" / "reshape.yaml"))
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.slow  # ~2 min a seed: 6 pick-and-drops on seed 2, 10 on seed 3, 3 on seed 5 (4054d4c)
@pytest.mark.parametrize("seed", [2, 3, 5])
def test_the_reshape_tree_reaches_the_goal_on_the_default_target(tmp_path, seed: int) -> None:
    # trees/reshape.yaml as a user runs it: the shipped DQN picks the grasps, the top
    # camera's RGB through the shipped segmenter is all it sees, the arm really moves the rope.
    result = run_cli("run", str(REPO / "trees" / "reshape.yaml"), "--seed", str(seed), "--out", str(tmp_path / "run"), timeout=1500)  # fmt: skip
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert result.returncode == 0, summary.get("failures")
    reshape = summary["reshape"]
    assert reshape["policy"] == "dqn" and reshape["target"] == "arc120"
    assert reshape["overlap"] >= 0.9 and reshape["overlaps"][0] < 0.9
    assert reshape["steps"] <= 18 and len(reshape["overlaps"]) == reshape["steps"] + 1
