"""Learned base detection: model box fit, shipped weights on simulated scenes, training smoke."""

import numpy as np
import pytest

from lrbo_lib.boxes import box_iou_3d
from lrbo_lib.learned_detection import (DEFAULT_DET_WEIGHTS, MAX_POINTS, SCORE_FEATURES,
                                        _head_path, _scene_sample, detect_base_learned,
                                        fit_base_box, train_detection, train_detection_score)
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


def test_box_fit_from_offset_guesses(scenes):
    """A proposal's centre is often 5-10 cm off the axis (toward the arm or the camera):
    the fit must still land on the base, not half a radius away or flipped onto the
    upper-arm housing."""
    _, data = scenes
    s = max((s for s in data if s.box is not None), key=lambda s: s.n_base_points)
    P = s.points_cam[:: max(1, int(np.ceil(len(s.points_cam) / MAX_POINTS)))]
    base = s.points_cam[s.labels == 1]
    arm = s.points_cam[s.labels == 2]
    ious = []
    for off in ([0.06, 0, 0], [-0.06, 0, 0], [0, 0.06, 0], [0, -0.06, 0]):
        fit = fit_base_box(P, base.mean(0) + off, seed_points_cam=base + off)
        ious.append(box_iou_3d(fit.box, s.box) if fit is not None else 0.0)
    # a seed set that mixes the base with the upper arm (a merged proposal)
    mixed = np.vstack([base[::4], arm[np.linalg.norm(arm - base.mean(0), axis=1) < 0.3][::4]])
    fit = fit_base_box(P, mixed.mean(0), seed_points_cam=mixed)
    ious.append(box_iou_3d(fit.box, s.box) if fit is not None else 0.0)
    assert min(ious) > 0.7 and np.median(ious) > 0.9, ious


def test_training_targets_include_the_housing_not_the_arm(scenes):
    _, data = scenes
    s = max((s for s in data if s.box is not None), key=lambda s: s.n_base_points)
    from lrbo_lib.learned_detection import prepare_points

    V, vidx = prepare_points(s.points_cam, voxel_m=0.025)
    lab = s.labels[vidx]
    *_, y, w = _scene_sample(s, 0.025)
    assert len(y) == len(V)
    assert np.all(y[lab == 1] == 1)  # base + shoulder
    assert np.all(y[(lab != 1) & (lab != 2)] == 0)  # table, clutter, the rest of the arm
    on_arm = lab == 2
    if on_arm.sum() > 20:  # part of the upper arm is housing (1), the rest 0, edge ignored
        assert 0 < y[on_arm].sum() < on_arm.sum()
        assert np.all(y[on_arm & (w == 0)] == 0)


@pytest.fixture(scope="module")
def empty_scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("det_empty")
    generate_detection_dataset(d, 4, seed=12, kinds=("empty",))
    return load_detection_dataset(d, None)


@needs_weights
def test_detects_the_base_and_refuses_robot_free_scenes(scenes, empty_scenes):
    _, data = scenes
    ious = []
    for s in data:
        if not (s.has_robot and s.n_base_points >= 1000):
            continue
        r = detect_base_learned(s.points_cam)
        assert r.best is not None and 0.0 < r.best.score <= 1.0
        ious.append(box_iou_3d(r.best.box, s.box) if r.ok else 0.0)
        if r.ok:  # the ROI holds the base points
            base = np.flatnonzero(s.labels == 1)
            assert np.isin(base, r.best.roi_index).mean() > 0.8
            assert set(SCORE_FEATURES) <= set(r.best.quality)
    # the shipped model finds every base (benchmarks/detection.py: recall 99.8%, IoU 0.967)
    assert len(ious) >= 4 and min(ious) > 0.5 and np.median(ious) > 0.9, ious
    for s in empty_scenes:
        r = detect_base_learned(s.points_cam)
        assert not r.ok and r.reason.startswith("base not found")
        assert all(d.score < 0.5 for d in r.detections)


def test_gates_name_why_a_proposal_is_refused():
    from lrbo_lib.learned_detection import _gated

    good = {"coverage": 0.6, "coverage_shoulder": 0.7}
    assert _gated(good) == ""
    assert "base model seen" in _gated({**good, "coverage": 0.05})
    assert "shoulder" in _gated({**good, "coverage_shoulder": 0.02})
    assert "shoulder" in _gated({**good, "coverage_shoulder": float("nan")})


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
    # the scoring head on the shipped segmentation weights (needs base and other proposals)
    if DEFAULT_DET_WEIGHTS.is_file():
        w = tmp_path / "seg.pt"
        w.write_bytes(DEFAULT_DET_WEIGHTS.read_bytes())
        mixed = tmp_path / "mixed"  # robot and robot-free scenes: base and other proposals
        generate_detection_dataset(mixed, 6, seed=5, kinds=("cell", "empty"))
        res = train_detection_score(mixed, w, steps=50, log_path=tmp_path / "score.json")
        assert _head_path(w).is_file() and res["features"] == list(SCORE_FEATURES)
        assert res["positives"] >= 1 and res["proposals"] > res["positives"]
        r = detect_base_learned(load_detection_dataset(mixed, None)[0].points_cam, weights=w)
        assert r.best is None or 0.0 <= r.best.score <= 1.0
