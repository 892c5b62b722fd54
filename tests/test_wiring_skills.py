"""The wiring skills' math and measurements: grasp targets, the side-camera measurement of a
grasped wire, the TCP correction, the tactile classifier's training."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.harness import World
from sim.training.grasp_data import GraspSample
from sim.training.train_grasp import fit, out_of_fold_good_probability, precision_recall_bad
from skills.correct_pose import correction_about_y
from skills.detect_terminal import view_path
from skills.grasp import grasp_target
from skills.learning.grasp_classifier import GraspClassifier, features, good_probability
from skills.perception.side_view import admissible, measure_in_gripper
from skills.perception.terminal_frame import NoTerminal


def test_grasp_target_is_behind_the_tip_with_the_fingers_across_the_wire() -> None:
    terminal = np.eye(4)
    terminal[:3, :3] = np.diag([-1.0, -1.0, 1.0])  # terminal pointing at the robot (-x)
    terminal[:3, 3] = [0.44, 0.0, 0.081]
    target = grasp_target(terminal, 0.043)
    np.testing.assert_allclose(target[:3, 3], [0.483, 0.0, 0.081], atol=1e-12)
    np.testing.assert_allclose(target[:3, 2], [0, 0, -1], atol=1e-12)  # z down
    np.testing.assert_allclose(target[:3, 0], [1, 0, 0], atol=1e-12)  # x towards the root
    assert np.linalg.det(target[:3, :3]) == pytest.approx(1.0)


def test_a_grasp_is_made_at_the_height_of_the_wire_s_plane() -> None:
    terminal = np.eye(4)
    terminal[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    terminal[:3, 3] = [0.44, 0.0, 0.061]  # the tip hangs 20 mm under the rack's 0.081
    np.testing.assert_allclose(grasp_target(terminal, 0.043, plane_z_m=0.081)[:3, 3], [0.483, 0.0, 0.081])
    assert grasp_target(terminal, 0.043)[2, 3] == pytest.approx(0.061)  # no plane: the tip's height


@pytest.mark.parametrize("tilt_deg", [-25.0, -5.0, 0.0, 12.0, 30.0])
def test_the_correction_turns_the_terminal_onto_the_tcp_axis(tilt_deg: float) -> None:
    m = math.radians(tilt_deg)
    axis = np.array([-math.cos(m), 0.0, math.sin(m)])  # tilted by m about the TCP's y
    corrected = correction_about_y(m)[:3, :3].T @ axis
    np.testing.assert_allclose(corrected, [-1.0, 0.0, 0.0], atol=1e-12)


def test_view_paths_are_parallel_or_orthogonal_to_the_table() -> None:
    centre = np.array([0.44, 0.0, 0.08])
    parallel = view_path(centre, 5, 0.2, 0.1, "parallel")
    assert {round(p[2, 3], 9) for p in parallel} == {0.28}
    assert parallel[-1][1, 3] - parallel[0][1, 3] == pytest.approx(0.1)
    rising = view_path(centre, 5, 0.2, 0.1, "orthogonal")
    assert [round(p[2, 3], 3) for p in rising] == [0.23, 0.255, 0.28, 0.305, 0.33]


def test_the_side_camera_measures_a_grasped_wire() -> None:
    world = World()
    try:
        world.pick("W1", lift_m=0.05)
        world.move_to(world.backend.named_poses()["inspection"].matrix())
        world.wait(0.2)
        tcp = world.backend.tcp_pose()
        measured = measure_in_gripper(world.backend.capture("side"), tcp)
        tip_tcp = np.linalg.inv(tcp) @ np.append(world.wire("W1").tip_position(), 1.0)
        truth = float(np.hypot(tip_tcp[0], tip_tcp[2]))
        assert measured.distance_m == pytest.approx(truth, abs=0.003)
        assert abs(math.degrees(measured.angle_rad)) < 5
        ok, why = admissible(measured, 0.02, 0.05, math.radians(20))
        assert ok, why
    finally:
        world.close()


def test_a_terminal_hidden_by_the_fingers_is_not_found_on_the_hand() -> None:
    # Grasped 15 mm from the tip, the ferrule barely shows past the fingers; the hand's
    # tapered outline must not be taken for it.
    world = World()
    try:
        world.pick("W1", lift_m=0.05, toward_tip_m=0.028)
        world.move_to(world.backend.named_poses()["inspection"].matrix())
        world.wait(0.2)
        with pytest.raises(NoTerminal):
            measure_in_gripper(world.backend.capture("side"), world.backend.tcp_pose())
    finally:
        world.close()


def _tiny_grasps(seed: int) -> list[GraspSample]:
    """40 grasps, even ones good (a central blob), odd ones bad (the corners)."""
    rng = np.random.default_rng(seed)
    samples = []
    for k in range(40):
        good = k % 2 == 0
        taxels = np.zeros(16)
        taxels[[5, 6, 9, 10] if good else [0, 3, 12, 15]] = 0.8 + rng.uniform(0, 0.2, 4)
        samples.append(GraspSample(taxels, good, 0.04, 0.0, "W1", "good" if good else "tilted", grip_width_m=0.002))
    return samples


def test_the_classifier_learns_from_tiny_data() -> None:
    samples = _tiny_grasps(0)
    model, losses = fit(samples, seed=0, epochs=300)
    assert losses[-1] < 0.5 * losses[0]
    figures = precision_recall_bad(model, samples, 0.5)
    assert figures["bad_grasp_precision"] == 1.0 and figures["bad_grasp_recall"] == 1.0
    assert isinstance(model, GraspClassifier)
    assert good_probability(model, samples[0].taxels_n, 0.002)[0] > 0.5


def test_the_classifier_tells_a_grasp_on_the_ferrule_by_the_fingers_opening() -> None:
    """The same straight line across the pad, on W1's 2.0 mm insulation or on its 2.6 mm
    ferrule, W2's 3.5 mm or its 4.0 mm: only the opening differs, and the model learns it."""
    rng = np.random.default_rng(3)
    samples = []
    for k in range(48):
        wire, insulation, ferrule = ("W1", 0.002, 0.0026) if k % 4 < 2 else ("W2", 0.0035, 0.004)
        good = k % 2 == 0
        taxels = np.zeros(16)
        taxels[[1, 5, 9, 13]] = 0.7 + rng.uniform(0, 0.1, 4)
        width = (insulation if good else ferrule) + rng.normal(0, 5e-5)
        samples.append(GraspSample(taxels, good, 0.04, 0.0, wire, "good" if good else "short", grip_width_m=width))
    model, _ = fit(samples, seed=0, epochs=400)
    figures = precision_recall_bad(model, samples, 0.5)
    assert figures["bad_grasp_precision"] == 1.0 and figures["bad_grasp_recall"] == 1.0
    line = samples[0].taxels_n
    assert good_probability(model, line, 0.0)[0] > 0.5 > good_probability(model, line, 0.0006)[0]


def test_the_classifier_refuses_a_frame_without_an_opening() -> None:
    with pytest.raises(ValueError, match="finite opening"):
        features(np.zeros(16), float("nan"))
    assert features(np.zeros((3, 16)), 0.002).shape == (3, 17)


def test_out_of_fold_scores_come_from_models_that_never_saw_the_grasp() -> None:
    samples = _tiny_grasps(1)
    # One good grasp that feels exactly like a bad one: the models that never saw it call
    # it bad, the rest stay right.
    samples[10] = GraspSample(samples[11].taxels_n.copy(), True, 0.04, 0.0, "W1", "good", grip_width_m=0.002)
    unseen = out_of_fold_good_probability(samples, seed=0, epochs=300)
    assert unseen.shape == (40,)
    assert unseen[10] < 0.5
    assert np.all(unseen[[k for k in range(0, 40, 2) if k != 10]] > 0.5)


@pytest.mark.slow  # ~2 min: the training command twice on a dozen grasps, each collected afresh
def test_the_grasp_classifier_training_command_reproduces_its_weights(tmp_path, monkeypatch) -> None:
    import torch

    from sim.training.train_grasp import train_grasp_classifier

    weights, thresholds = [], []
    for name in ("a", "b"):
        monkeypatch.setenv("WIRING_BT_CACHE", str(tmp_path / name))
        figures = train_grasp_classifier(grasps=12, seed=3, epochs=20, out=str(tmp_path / f"{name}.pt"), workers=1)
        assert figures["grasps_from"] == "collected"
        weights.append(torch.load(tmp_path / f"{name}.pt"))
        thresholds.append(figures["threshold"])
    assert thresholds[0] == thresholds[1]
    for key, value in weights[0].items():
        assert torch.equal(value, weights[1][key]), key
