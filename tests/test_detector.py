"""The terminal detector: LOOP encoding (thesis eq. 3.1-3.3), self-labelled data (eq. 2.1),
the shipped weights on unseen scenes, and training on tiny data."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sim.training.detector_data import (
    LABEL_COLUMNS,
    DetectorDataset,
    generate_dataset,
    generate_episode,
)
from sim.training.train_detector import (
    _average_precision,
    _build_targets,
    _flip_labels,
    detection_loss,
    fit,
)
from skills.learning.detector import WEIGHTS, TerminalDetector, detect, load_detector, nms, square_iou
from skills.learning.loop import (
    BIN_RAD,
    CLASS_BAD,
    CLASS_GOOD,
    K_BINS,
    NUM_EXPANDED,
    angle_of,
    bin_count,
    f_o2u,
    f_u2o,
)


def _circular_deg(a: float, b: float) -> float:
    return math.degrees(abs((a - b + math.pi) % (2 * math.pi) - math.pi))


# -- LOOP ---------------------------------------------------------------------------------


def test_loop_10_has_36_bins_and_72_expanded_classes() -> None:
    assert K_BINS == 36 and math.isclose(BIN_RAD, math.radians(10))
    assert NUM_EXPANDED == 72
    assert bin_count(math.radians(45)) == 8
    assert bin_count(0.7) == 9  # ⌈2π / 0.7⌉: a narrower last bin


def test_angle_of_follows_eq_3_1_in_image_axes() -> None:
    # u right, v down: +v is a quarter turn clockwise on screen.
    assert angle_of([1.0, 0.0]) == 0.0
    assert math.isclose(angle_of([0.0, 1.0]), math.pi / 2)
    assert math.isclose(angle_of([-1.0, 0.0]), math.pi)
    assert math.isclose(angle_of([0.0, -1.0]), 3 * math.pi / 2)
    assert math.isclose(angle_of([1.0, -1e-9]), 2 * math.pi - 1e-9)
    many = angle_of(np.random.default_rng(0).normal(size=(1000, 2)))
    assert many.shape == (1000,) and np.all((many >= 0) & (many < 2 * math.pi))


@pytest.mark.parametrize("class_index", [CLASS_GOOD, CLASS_BAD])
def test_f_o2u_then_f_u2o_gives_the_class_and_the_bin_centre(class_index: int) -> None:
    angles = np.linspace(0, 2 * math.pi, 721, endpoint=False)
    expanded = f_o2u(np.full(angles.shape, class_index), angles)
    assert np.all((expanded >= class_index * K_BINS) & (expanded < (class_index + 1) * K_BINS))
    classes, centres = f_u2o(expanded)
    assert np.all(classes == class_index)
    errors = np.degrees(np.abs((centres - angles + np.pi) % (2 * np.pi) - np.pi))
    assert errors.max() <= 5.0 + 1e-9  # half a 10° bin


def test_f_u2o_then_f_o2u_is_the_identity_and_angles_wrap() -> None:
    for expanded in range(NUM_EXPANDED):
        assert f_o2u(*f_u2o(expanded)) == expanded
    assert f_u2o(f_o2u(1, math.radians(15))) == (1, pytest.approx(math.radians(15)))
    assert f_o2u(0, -math.radians(5)) == 35  # -5° is 355°
    assert f_o2u(1, 2 * math.pi) == K_BINS  # a full turn is 0°
    assert f_o2u(0, np.nextafter(2 * math.pi, 0)) == 35


def test_bin_count_rejects_a_bad_step() -> None:
    with pytest.raises(ValueError, match=r"bin_rad must be in \(0, 2π\], got 0.0"):
        bin_count(0.0)


# -- geometry helpers -----------------------------------------------------------------------


def test_square_iou_nms_and_average_precision() -> None:
    squares = np.array([[10.0, 10.0, 10.0], [12.0, 10.0, 10.0], [40.0, 40.0, 10.0]])
    iou = square_iou(squares, squares)
    assert np.allclose(np.diag(iou), 1.0) and iou[0, 2] == 0.0
    assert math.isclose(iou[0, 1], 80 / 120)
    assert nms(squares, np.array([0.9, 0.8, 0.7])).tolist() == [0, 2]
    assert _average_precision(np.array([0.9, 0.8]), np.array([True, True]), 2) == 1.0
    # One hit of two labels, ranked first, then a miss: the curve stops at recall 0.5.
    assert _average_precision(np.array([0.9, 0.8]), np.array([True, False]), 2) == 0.5


def test_flips_mirror_the_angles() -> None:
    row = np.array([[0, 10.0, 20.0, 16.0, 0, math.radians(30), 8.0]])
    both = _flip_labels(row, 100, 80, horizontal=True, vertical=True)
    assert both[0, 1:3].tolist() == [89.0, 59.0]
    assert math.isclose(both[0, 5], math.radians(210))
    assert math.isclose(_flip_labels(row, 100, 80, True, False)[0, 5], math.radians(150))
    assert math.isclose(_flip_labels(row, 100, 80, False, True)[0, 5], math.radians(330))


# -- self-labelled data ---------------------------------------------------------------------


def _ferrule_extent_px(body: np.ndarray, centre: np.ndarray, angle: float, radius: float) -> tuple[int, float, float]:
    """(pixels of the body within ``radius`` of ``centre``, their min and max extent along ``angle``)."""
    v, u = np.nonzero(body)
    offsets = np.stack([u, v], axis=1) - centre
    near = np.linalg.norm(offsets, axis=1) <= radius
    along = offsets[near] @ np.array([math.cos(angle), math.sin(angle)])
    if not near.any():
        return 0, 0.0, 0.0
    return int(near.sum()), float(along.min()), float(along.max())


def _assert_on_ferrule(segmentation: np.ndarray, body_id: int, row: np.ndarray) -> None:
    _, cx, cy, side, _, angle, length = row
    body = segmentation == body_id
    centre = np.array([cx, cy])
    close, _, _ = _ferrule_extent_px(body, centre, angle, 3.0)
    assert close > 0, f"no pixel of the wire within 3 px of the label centre {centre}"
    _, behind, ahead = _ferrule_extent_px(body, centre, angle, side / 2)
    # The wire ends at the tip, half a ferrule ahead of the centre; behind it the insulation goes on.
    assert abs(ahead - length / 2) <= 2.5, (ahead, length)
    assert behind < -length / 2 + 1.0, (behind, length)


@pytest.fixture(scope="module")
def labelled_views():
    return generate_episode(seed=11, episode=0, views=5, keep_segmentation=True)


def test_labels_land_on_the_ferrule_and_point_at_the_tip(labelled_views) -> None:
    count = 0
    for view in labelled_views:
        height, width = view.image_rgb.shape[:2]
        for label in view.labels:
            assert -0.5 <= label.centre_px[0] < width - 0.5 and -0.5 <= label.centre_px[1] < height - 0.5
            assert 12.0 <= label.side_px <= 80.0
            row = np.array([0, *label.centre_px, label.side_px, label.class_index, label.angle_rad, label.length_px])
            _assert_on_ferrule(view.segmentation, view.wire_bodies[label.wire], row)
            count += 1
        assert view.hidden_wire not in {label.wire for label in view.labels}  # a hidden ferrule is no label
    assert count >= 5


def test_flipped_labels_still_land_on_the_ferrule(labelled_views) -> None:
    view = next(v for v in labelled_views if v.labels)
    height, width = view.segmentation.shape
    flipped = view.segmentation[::-1, ::-1]
    for label in view.labels:
        row = np.array([[0, *label.centre_px, label.side_px, label.class_index, label.angle_rad, label.length_px]])
        mirrored = _flip_labels(row, width, height, horizontal=True, vertical=True)[0]
        _assert_on_ferrule(flipped, view.wire_bodies[label.wire], mirrored)


# -- the shipped detector on scenes it never saw ----------------------------------------------


@pytest.mark.skipif(not WEIGHTS.exists(), reason="no shipped detector weights")
def test_shipped_detector_finds_terminals_in_new_scenes() -> None:
    model = load_detector()
    assert load_detector() is model  # cached
    # Seed 7: scene seeds 7000+, never trained on (the shipped weights used seed 0: scenes 0-149).
    views = [view for episode in range(3) for view in generate_episode(seed=7, episode=episode, views=4)]
    good_total = good_found = bad_total = bad_told = 0
    for view in views:
        detections = detect(model, view.image_rgb)
        squares = np.array([[*d.centre_px, d.side_px] for d in detections]).reshape(-1, 3)
        for label in view.labels:
            iou = square_iou(np.array([[*label.centre_px, label.side_px]]), squares)[0]
            hits = [d for d, overlap in zip(detections, iou, strict=True) if overlap >= 0.5]
            if label.class_index == CLASS_GOOD:
                good_total += 1
                found = [d for d in hits if d.good and _circular_deg(d.angle_rad, label.angle_rad) <= 15.0]
                good_found += bool(found)
            else:
                bad_total += 1
                bad_told += any(not d.good for d in hits)
    assert good_total >= 10 and bad_total >= 1
    assert good_found / good_total >= 0.9, f"{good_found} of {good_total} terminals found"
    assert bad_told >= 1, f"no bad-crimped ferrule of {bad_total} told apart"


# -- training on tiny data ------------------------------------------------------------------


def _fixed_batch_loss(model: TerminalDetector, dataset: DetectorDataset) -> float:
    images = torch.from_numpy(np.ascontiguousarray(dataset.images.transpose(0, 3, 1, 2)))
    labels = [dataset.labels_of(i) for i in range(len(dataset))]
    model.train()  # batch statistics, as in training (the running ones are still the initial ones)
    with torch.no_grad():
        raw = model(images)
        loss, _ = detection_loss(raw, _build_targets(labels, tuple(raw.shape[-2:])))
    return loss.item()


def test_training_on_tiny_data_reduces_the_loss() -> None:
    dataset = generate_dataset(40, seed=13, workers=1, progress=False)
    assert dataset.images.shape == (40, 240, 320, 3) and dataset.labels.shape[1] == len(LABEL_COLUMNS)
    torch.manual_seed(0)
    model = TerminalDetector()
    before = _fixed_batch_loss(model, dataset)
    history = fit(model, dataset, epochs=2, seed=0, batch_size=8, progress=False)
    after = _fixed_batch_loss(model, dataset)
    assert len(history) == 2 and history[1] < history[0]
    assert after < 0.85 * before, (before, after)


@pytest.mark.slow  # ~15 s: the training command twice on two scenes, each from its own fresh data
def test_the_detector_training_command_reproduces_its_weights(tmp_path) -> None:
    from sim.training.train_detector import train_detector

    weights = []
    for name in ("a", "b"):
        out = tmp_path / f"{name}.pt"
        train_detector(images=40, seed=3, epochs=1, out=out, progress=False, cache_dir=tmp_path / name, workers=1)
        weights.append(torch.load(out)["state_dict"])
    assert weights[0].keys() == weights[1].keys()
    for key, value in weights[0].items():
        assert torch.equal(value, weights[1][key]), key
    with pytest.raises(ValueError, match="one scene"):  # nothing to hold out
        train_detector(images=20, out=tmp_path / "c.pt", progress=False, cache_dir=tmp_path / "c", workers=1)
