"""Learned base detection (lrbo_lib.detection.learned): the shipped weights on simulated
scenes, the proposal gates, bad input, and a training smoke test (lrbo_lib.train)."""

import numpy as np
import pytest

from lrbo_lib.boxes import box_iou_3d
from lrbo_lib.detection.learned import detect_base_learned, gate_reason, prepare_points
from lrbo_lib.detection.nets import SCORE_FEATURES, detection_weights, score_weights
from lrbo_lib.sim.scenes import generate_detection_dataset, load_detection_dataset

DEFAULT_DET_WEIGHTS = detection_weights("ur5e")
needs_weights = pytest.mark.skipif(not DEFAULT_DET_WEIGHTS.is_file(),
                                   reason="no shipped detection weights")


def test_training_targets_include_the_housing_not_the_arm(detection_scenes):
    pytest.importorskip("torch")
    from lrbo_lib.train.detection import _scene_sample

    _, data = detection_scenes
    s = max((s for s in data if s.box is not None), key=lambda s: s.n_base_points)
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
def test_detects_the_base_and_refuses_robot_free_scenes(detection_scenes, empty_scenes):
    _, data = detection_scenes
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
        assert all(d.score < 0.5 for d in r.candidates)


def test_gates_name_why_a_proposal_is_refused():
    good = {"coverage": 0.6, "coverage_shoulder": 0.7}
    assert gate_reason(good) == ""
    assert "base model seen" in gate_reason({**good, "coverage": 0.05})
    assert "shoulder" in gate_reason({**good, "coverage_shoulder": 0.02})
    assert "shoulder" in gate_reason({**good, "coverage_shoulder": float("nan")})


def test_bad_input_and_missing_weights(tmp_path):
    with pytest.raises(ValueError, match="points_cam"):
        detect_base_learned(np.zeros((10, 2)))
    r = detect_base_learned(np.random.default_rng(0).normal(size=(50, 3)))
    assert not r.ok and "too few points" in r.reason
    with pytest.raises(FileNotFoundError, match="train detection"):
        detect_base_learned(np.random.default_rng(0).uniform(0.3, 1, size=(5000, 3)),
                            weights=tmp_path / "none.npz")


@pytest.mark.slow
def test_training_smoke(detection_scenes, tmp_path):
    pytest.importorskip("torch")
    from lrbo_lib.train.detection import train_detection, train_detection_score

    d, _ = detection_scenes
    out = tmp_path / "w.npz"
    hist = train_detection(d, out, epochs=1, max_scenes=2, log_path=tmp_path / "log.jsonl")
    assert out.is_file() and out.stat().st_size < 20e6
    assert len(hist) == 1 and hist[0]["loss"] > 0
    assert {"val_point_iou", "val_precision", "val_recall"} <= set(hist[0])
    assert (tmp_path / "log.jsonl").read_text().count("\n") == 1
    # the trainer writes the checkpoint the NumPy inference reads, hyper-parameters included
    from lrbo_lib.detection.nets import load_segmentation
    from lrbo_lib.models import load_checkpoint

    header, _ = load_checkpoint(out, "detection-segmentation")
    assert header["meta"]["epochs"] == 1 and header["hparams"]["voxel_m"] > 0
    V, _ = prepare_points(load_detection_dataset(d, None)[0].points_cam,
                          voxel_m=header["hparams"]["voxel_m"])
    prob = load_segmentation(str(out)).predict(V)
    assert prob.shape == (len(V),) and np.all((prob >= 0) & (prob <= 1))
    # the scoring head on the shipped segmentation weights (needs base and other proposals)
    if DEFAULT_DET_WEIGHTS.is_file():
        w = tmp_path / "seg.npz"
        w.write_bytes(DEFAULT_DET_WEIGHTS.read_bytes())
        mixed = tmp_path / "mixed"  # robot and robot-free scenes: base and other proposals
        generate_detection_dataset(mixed, 6, seed=5, kinds=("cell", "empty"))
        res = train_detection_score(mixed, w, steps=50, log_path=tmp_path / "score.json")
        assert score_weights(w).is_file() and res["features"] == list(SCORE_FEATURES)
        load_checkpoint(score_weights(w), "detection-score")
        assert res["positives"] >= 1 and res["proposals"] > res["positives"]
        r = detect_base_learned(load_detection_dataset(mixed, None)[0].points_cam, weights=w)
        assert r.best is None or 0.0 <= r.best.score <= 1.0


@needs_weights
def test_detect_base_learned_finds_the_simulated_base(eye_to_hand_sim):
    """detect_base with the (default) learned detector: the best candidate sits on the true
    base origin and plane, and its ROI is the yaw-free cylinder the registration needs."""
    from lrbo_lib.config import DetectionConfig
    from lrbo_lib.detection import detect_base

    cap = eye_to_hand_sim.capture
    T = cap.T_cam_base_gt()
    det = detect_base(cap.points_cam, "ur5e", cap.joints_rad, DetectionConfig())
    assert det.ok and det.detector == "learned" and det.note == ""
    c = det.best
    assert np.linalg.norm(c.centre_cam - T[:3, 3]) < 0.01
    assert np.degrees(np.arccos(np.clip(c.normal_cam @ T[:3, 2], -1, 1))) < 1.0
    assert c.score >= 0.5 and all(k.score >= 0.5 * c.score for k in det.candidates)
    base = np.flatnonzero(eye_to_hand_sim.scan.labels == 1)
    assert np.isin(base, c.roi_index).mean() > 0.9
    # the ROI reaches past the box, up the upper arm (the cylinder of the posed model)
    rel = cap.points_cam[c.roi_index] - c.centre_cam
    assert (rel @ c.normal_cam).max() > 0.4


def test_detect_base_falls_back_without_weights(eye_to_hand_sim, monkeypatch, tmp_path):
    """A robot without learned weights runs the geometric detector, and says so."""
    import lrbo_lib.detection as detection
    from lrbo_lib.config import DetectionConfig

    monkeypatch.setattr(detection, "detection_weights", lambda name: tmp_path / "none.npz")
    cap = eye_to_hand_sim.capture
    det = detection.detect_base(cap.points_cam, "ur5e", cap.joints_rad, DetectionConfig())
    assert det.ok and det.detector == "geometric"
    assert "no learned detection weights for ur5e (none.npz)" in det.note


def test_smooth_depth_along_rays_keeps_rays_and_averages_depth_noise():
    from lrbo_lib.pointcloud import smooth_depth_along_rays

    rng = np.random.default_rng(0)
    uv = rng.uniform(-0.3, 0.3, (20000, 2))
    z = 0.8 + rng.normal(0.0, 0.003, len(uv))  # a wall 0.8 m away, 3 mm depth noise
    P = np.column_stack([uv * z[:, None], z])
    before = P.copy()
    S = smooth_depth_along_rays(P, 16)
    assert np.array_equal(P, before)  # the input is not changed
    np.testing.assert_allclose(S[:, :2] / S[:, 2:3], uv, atol=1e-12)  # the same rays
    # 2.7x here: the neighbours are found in 3D, where the noise (3 mm) is about the point
    # spacing, so they lean towards points of similar depth
    assert np.std(S[:, 2] - 0.8) < np.std(z - 0.8) / 2.0
    assert abs(np.mean(S[:, 2]) - 0.8) < 2e-4
    np.testing.assert_array_equal(smooth_depth_along_rays(P, 1), P)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        smooth_depth_along_rays(P[:, :2])
    with pytest.raises(ValueError, match="z <= 0"):
        smooth_depth_along_rays(P * np.array([1.0, 1.0, -1.0]))


def test_a_noisy_camera_is_detected_on_a_second_look(empty_scenes):
    """Eye-to-hand seed 4003 with twice the default depth noise (simulated): the learned
    detector finds no base in the measured cloud, finds it in the depth-averaged copy, and
    says so; the ROI is cut from the measured cloud. Robot-free scenes stay empty."""
    from lrbo_lib.config import DetectionConfig
    from lrbo_lib.detection import detect_base
    from lrbo_lib.sim.cell import NoiseModel, simulate_capture

    cap = simulate_capture("ur5e", "eye-to-hand", 4003, noise=NoiseModel().scaled(2.0)).capture
    T = cap.T_cam_base_gt()
    once = detect_base(cap.points_cam, "ur5e", cap.joints_rad,
                       DetectionConfig(smoothed_retry_neighbours=0))
    assert not once.ok and once.reason.startswith("base not found")
    det = detect_base(cap.points_cam, "ur5e", cap.joints_rad, DetectionConfig())
    assert det.ok and det.detector == "learned"
    assert "found no base in the cloud as measured" in det.note and "averaged" in det.note
    c = det.best
    assert np.linalg.norm(c.centre_cam - T[:3, 3]) < 0.03
    assert np.degrees(np.arccos(np.clip(c.normal_cam @ T[:3, 2], -1, 1))) < 2.0
    assert len(c.roi_index) > 1000
    # the ROI is the measured cloud's cylinder about the found axis, not the averaged
    # copy's: re-cut from each and compare (the two cuts differ, so this can fail)
    from lrbo_lib.detection import detect_rois, roi_size
    from lrbo_lib.pointcloud import smooth_depth_along_rays
    from lrbo_lib.robots import reference_cloud

    cfg = DetectionConfig()
    rr, hh = roi_size(reference_cloud("ur5e", cap.joints_rad)[0], cfg.roi_margin_m)
    measured = detect_rois(cap.points_cam, [c], rr, hh, cfg.min_height_m)[0]
    averaged = detect_rois(smooth_depth_along_rays(cap.points_cam,
                                                   cfg.smoothed_retry_neighbours),
                           [c], rr, hh, cfg.min_height_m)[0]
    assert np.array_equal(np.sort(c.roi_index), np.sort(measured))
    assert not np.array_equal(np.sort(measured), np.sort(averaged))
    for s in empty_scenes:
        r = detect_base(s.points_cam, "ur5e", np.zeros(6), DetectionConfig())
        assert not r.ok and r.note == ""


def test_a_calibration_found_on_the_second_look_says_so():
    """The same noisy capture calibrated end to end: the quality report carries the note,
    and the answer is right or flagged (here: flagged, its predicted error is ~10 mm)."""
    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.sim.cell import NoiseModel, simulate_capture

    cap = simulate_capture("ur5e", "eye-to-hand", 4003, noise=NoiseModel().scaled(2.0)).capture
    res = calibrate_capture(cap)
    assert "averaged" in res.quality["detector_note"]
    right = res.error["rotation_deg"] < 1.0 and res.error["translation_mm"] < 5.0
    assert right or not res.ok
    assert not res.ok and "predicted error of X too large" in res.quality["reason"]
