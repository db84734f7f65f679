"""Learned base detection: model box fit, shipped weights on simulated scenes, training smoke."""

import numpy as np
import pytest

from lrbo_lib.boxes import box_iou_3d
from lrbo_lib.learned_detection import (DEFAULT_DET_WEIGHTS, MAX_POINTS, detect_base_learned,
                                        fit_base_box, train_detection)
from lrbo_lib.scenes import generate_detection_dataset, load_detection_dataset

needs_weights = pytest.mark.skipif(not DEFAULT_DET_WEIGHTS.is_file(),
                                   reason="no shipped detection weights")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("det")
    generate_detection_dataset(d, 6, seed=11, kinds=("cell", "distractors"))
    return d, load_detection_dataset(d, None)


def test_box_fit_recovers_the_label_box(scenes):
    _, data = scenes
    ious = []
    for s in data:
        if s.box is None or s.n_base_points < 1000:
            continue
        P = s.points_cam[:: max(1, int(np.ceil(len(s.points_cam) / MAX_POINTS)))]
        # a rough guess: the base points' centroid shifted by 3 cm
        fit = fit_base_box(P, s.points_cam[s.labels == 1].mean(0) + [0.03, 0, 0])
        assert fit is not None
        ious.append(box_iou_3d(fit.box, s.box))
        # the plane is the table: the box stands on it, upright
        assert np.degrees(np.arccos(np.clip(fit.box.T_cam_box[:3, 2] @ s.up_cam, -1, 1))) < 1.0
    assert ious and np.median(ious) > 0.9


@pytest.fixture(scope="module")
def empty_scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("det_empty")
    generate_detection_dataset(d, 4, seed=12, kinds=("empty",))
    return load_detection_dataset(d, None)


@needs_weights
def test_detects_the_base_and_refuses_robot_free_scenes(scenes, empty_scenes):
    _, data = scenes
    found = []
    for s in data:
        if not (s.has_robot and s.n_base_points >= 1000):
            continue
        r = detect_base_learned(s.points_cam)
        assert r.best is not None and 0.0 < r.best.score <= 1.0
        found.append(r.ok and box_iou_3d(r.best.box, s.box) > 0.9)
        if r.ok:  # the ROI holds the base points
            base = np.flatnonzero(s.labels == 1)
            assert np.isin(base, r.best.roi_index).mean() > 0.8
    # the shipped model finds about three bases in four (benchmarks/detection.py)
    assert len(found) >= 4 and np.mean(found) >= 0.6
    for s in empty_scenes:
        r = detect_base_learned(s.points_cam)
        assert not r.ok and r.reason.startswith("base not found")
        assert all(d.score < 0.5 for d in r.detections)


def test_bad_input_and_missing_weights(tmp_path):
    with pytest.raises(ValueError, match="points_cam"):
        detect_base_learned(np.zeros((10, 2)))
    r = detect_base_learned(np.random.default_rng(0).normal(size=(50, 3)))
    assert not r.ok and "too few points" in r.reason
    with pytest.raises(FileNotFoundError, match="train detection"):
        detect_base_learned(np.random.default_rng(0).uniform(0.3, 1, size=(5000, 3)),
                            weights=tmp_path / "none.pt")


def test_training_smoke(scenes, tmp_path):
    d, _ = scenes
    out = tmp_path / "w.pt"
    hist = train_detection(d, out, epochs=1, max_scenes=2, log_path=tmp_path / "log.jsonl")
    assert out.is_file() and out.stat().st_size < 20e6
    assert len(hist) == 1 and np.isfinite(hist[0]["loss"])
    assert {"val_point_iou", "val_precision", "val_recall"} <= set(hist[0])
    assert (tmp_path / "log.jsonl").read_text().count("\n") == 1
