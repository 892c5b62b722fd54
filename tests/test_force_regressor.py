"""Tactile-force regression (issue 10, item 2): the networks' shapes, the sliding windows and
the thresholded force of thesis §4.3.2."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sim.training.force_data import DIRECTIONS, Press
from sim.training.train_force import windows
from skills.learning.force_regressor import WINDOW, ForceANN, ForceRNN, predict, thresholded


def test_the_networks_have_the_thesis_shapes() -> None:
    rnn = ForceRNN()
    assert rnn.lstm.num_layers == 2 and rnn.lstm.hidden_size == 100 and rnn.lstm.input_size == 16
    dense = [m.out_features for m in rnn.head if isinstance(m, torch.nn.Linear)]
    assert dense == [16, 8, 4, 3]
    assert predict(rnn, np.zeros((7, WINDOW, 16))).shape == (7, 3)
    ann = ForceANN()
    assert [m.out_features for m in ann.layers if isinstance(m, torch.nn.Linear)] == [16, 3]
    assert predict(ann, np.zeros((7, 16))).shape == (7, 3)


def test_windows_slide_by_one_frame_within_each_press() -> None:
    press = Press(
        0, "W1", "+x", np.arange(10 * 16, dtype=float).reshape(10, 16), np.arange(30, dtype=float).reshape(10, 3)
    )
    other = Press(1, "W2", "+y", np.ones((4, 16)), np.ones((4, 3)))  # shorter than a window: none
    x, y = windows([press, other])
    assert x.shape == (10 - WINDOW + 1, WINDOW, 16) and y.shape == (10 - WINDOW + 1, 3)
    # The label: the force on the wire, the opposite of what it pressed on the board with.
    assert np.array_equal(x[0], press.taxels_n[:WINDOW]) and np.array_equal(y[0], -press.force_n[WINDOW - 1])
    assert np.array_equal(x[-1], press.taxels_n[-WINDOW:]) and np.array_equal(y[-1], -press.force_n[-1])


def test_the_thresholded_force_is_zero_below_each_axis_threshold() -> None:
    force = np.array([[0.05, -0.3, 1.0], [-0.2, 0.01, -0.02]])
    cut = thresholded(force, np.array([0.1, 0.1, 0.05]))
    assert np.array_equal(cut, [[0.0, -0.3, 1.0], [-0.2, 0.0, 0.0]])


def test_the_presses_are_along_the_wire_frame_axes_a_board_can_push() -> None:
    assert DIRECTIONS == ("+x", "+y", "-y", "+z", "-z")


def test_missing_weights_name_the_command_that_makes_them(tmp_path) -> None:
    import pytest

    from skills.learning.force_regressor import load_rnn

    with pytest.raises(FileNotFoundError, match=r"run `wiring-bt train force-regressor`"):
        load_rnn(str(tmp_path / "none.pt"))


def test_inference_runs_on_one_thread_whatever_the_machine() -> None:
    # torch's CPU reductions depend on the thread count; a seed's run must not.
    import torch

    from skills.learning.checkpoint import INFERENCE_THREADS
    from skills.learning.force_regressor import load_collision

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        load_collision()
        assert torch.get_num_threads() == INFERENCE_THREADS == 1
    finally:
        torch.set_num_threads(before)


def test_the_simulator_still_makes_the_presses_the_shipped_regressor_was_trained_on() -> None:
    # The shipped weights are only reproducible while the world presses as it did when they
    # were trained: a change to the simulator that alters the presses calls for retraining
    # (found once: the shipped RNN came from presses the simulator no longer made). The
    # grasp's first two presses, the tip's along the wire and a side's across it, are
    # checked: a grasp presses its directions in turn, so they are the first two the run
    # made; all five took the suite 122 s on two cores.
    import json

    from sim.training.force_data import DIRECTIONS, collect_presses
    from sim.training.train_force import fingerprint, grasp_world
    from skills.learning.force_regressor import RNN_WEIGHTS

    figures = json.loads(RNN_WEIGHTS.with_suffix(".json").read_text())
    shipped = figures["first_grasp"][:2]
    now = fingerprint(collect_presses(grasp_world(figures["seed"], 0), directions=DIRECTIONS[:2]))
    retrain = "the simulator's presses changed: retrain with `wiring-bt train force-regressor`"
    assert [(p["direction"], p["frames"]) for p in now] == [(p["direction"], p["frames"]) for p in shipped], retrain
    for a, b in zip(now, shipped, strict=True):
        assert a["peak_force_n"] == pytest.approx(b["peak_force_n"], rel=0.01), retrain
        assert a["taxel_total_n"] == pytest.approx(b["taxel_total_n"], rel=0.01), retrain


def test_the_shipped_rnn_reads_a_push_on_a_wire_held_at_the_fingertips_row() -> None:
    # The tree's grasps can leave the wire at the fingertips' row of taxels; the presses the
    # RNN was first trained on all had it in the pads' middle, and it read W2 pushed back
    # there at 4.4 N as 0.03 N (median over the loaded frames): the insertion pushed blind.
    # A grasp 6 mm above the wire's axis, in a world none of the training grasps came from.
    from sim.training.force_data import collect_presses
    from sim.training.train_force import windows
    from skills.learning.force_regressor import load_rnn, predict

    (press,) = collect_presses(777, above_axis_m=0.006, directions=("+x",))
    x, y = windows([press])
    loaded = y[:, 0] > 1.0  # the tip pushed back along the wire by more than 1 N
    assert loaded.sum() > 20
    model, _ = load_rnn()
    estimate = predict(model, x)[:, 0]
    assert np.median(estimate[loaded]) > 0.7 * np.median(y[loaded, 0])
    assert np.abs(estimate[loaded] - y[loaded, 0]).mean() < 0.8
