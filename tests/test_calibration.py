"""End-to-end tests of the calibration pipeline (lrbo_lib.calibration) on simulated captures
(all results here are simulated): accuracy, the I = A·X·B identity, multi-capture fusion,
every method, and failure reporting."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from lrbo_lib import robots
from lrbo_lib.calibration import calibrate, calibrate_capture, hand_eye_from_base_pose
from lrbo_lib.capture import Capture
from lrbo_lib.config import METHODS, CalibrationConfig, GateConfig
from lrbo_lib.sim import cell
from lrbo_lib.transforms import (
    check_transform,
    invert_transform,
    make_transform,
    transform_errors,
    transform_points,
    ur_pose_from_transform,
)

MAX_ROT_DEG = 0.5
MAX_TRANS_MM = 3.0
#: seeds whose single-capture calibration is expected to be trusted and accurate
CASES = [("eye-to-hand", 1), ("eye-to-hand", 3), ("eye-in-hand", 1), ("eye-in-hand", 3)]
#: 29% of the base in view, too little of the base link for its own yaw (θ1 unchecked)
HIDDEN_BASE_LINK = {("eye-to-hand", 3)}
GT_KEY = {"eye-in-hand": "T_flange_cam", "eye-to-hand": "T_base_cam"}
Q_ANY = np.array([0.3, -1.2, 1.0, -1.4, -1.57, 0.0])


@pytest.fixture(scope="module")
def sims():
    return {case: cell.simulate_capture(mode=case[0], seed=case[1]) for case in CASES}


@pytest.fixture(scope="module")
def runs(sims):
    """(result, points before, points after) per case; the copies check for side effects."""
    out = {}
    for case, sim in sims.items():
        before = sim.capture.points_cam.copy()
        result = calibrate_capture(sim.capture)
        out[case] = (result, before, sim.capture.points_cam)
    return out


# --------------------------------------------------------------------------- end to end
@pytest.mark.parametrize("case", CASES, ids=[f"{m}-{s}" for m, s in CASES])
def test_single_capture_accuracy(runs, sims, case):
    result, _, _ = runs[case]
    mode, _ = case
    if case in HIDDEN_BASE_LINK:  # right, but θ1 could not be checked: flagged, saying so
        assert not result.ok
        assert "too hidden for its own yaw" in result.quality["reason"]
    else:
        assert result.ok, result.quality["reason"]
        assert result.quality["reason"] == ""
    assert result.mode == mode and result.x_name == GT_KEY[mode]
    err = transform_errors(result.X, sims[case].capture.ground_truth[GT_KEY[mode]])
    assert err["rotation_deg"] < MAX_ROT_DEG
    assert err["translation_mm"] < MAX_TRANS_MM
    assert result.error == pytest.approx(err)
    # the registration itself against the simulator's camera pose
    reg = transform_errors(result.T_cam_base, invert_transform(sims[case].T_base_cam))
    assert reg["rotation_deg"] < MAX_ROT_DEG and reg["translation_mm"] < MAX_TRANS_MM


@pytest.mark.parametrize("case", CASES[:1] + CASES[2:3], ids=["eye-to-hand", "eye-in-hand"])
def test_result_cardinality_and_consistency(runs, sims, case):
    result, _, _ = runs[case]
    cap = sims[case].capture
    check_transform(result.X, "X")
    check_transform(result.T_cam_base, "T_cam_base")
    np.testing.assert_allclose(
        result.X, hand_eye_from_base_pose(cap.mode, result.T_cam_base, cap.T_base_flange()),
        atol=1e-12)
    assert result.roi_index.ndim == 1 and result.roi_index.max() < len(cap.points_cam)
    assert result.quality["n_roi_points"] == len(result.roi_index) >= 300
    # a trusted result passed every gate, with the thresholds of the configuration it records
    g, q = GateConfig(), result.quality
    assert result.config == CalibrationConfig().to_dict()
    assert g.min_fitness <= q["fitness"] <= 1.0 and g.min_overlap <= q["overlap"] <= 1.0
    assert 0.0 < q["inlier_rmse_mm"] <= 1000 * g.max_inlier_rmse_m
    assert q["yaw_margin"] >= g.min_yaw_margin and q["registration_ok"] is True
    assert q["base_distance_m"] == pytest.approx(np.linalg.norm(result.T_cam_base[:3, 3]),
                                                 abs=1e-3)
    # the ROI it reports lies on the model under the answer
    model, _ = robots.reference_cloud("ur5e", cap.joints_rad)
    d, _ = cKDTree(model).query(transform_points(invert_transform(result.T_cam_base),
                                                 cap.points_cam[result.roi_index]))
    assert np.median(d) < 0.002 and np.percentile(d, 95) < 0.01
    assert result.timing_s["total"] > 0
    d = json.loads(json.dumps(result.to_dict()))
    assert d["mode"] == cap.mode and np.asarray(d[GT_KEY[cap.mode]]).shape == (4, 4)
    assert CalibrationConfig.from_dict(d["config"]) == CalibrationConfig()
    assert d["error_vs_ground_truth"]["simulated"] is True


def test_pipeline_does_not_mutate_the_capture(runs):
    for result, before, after in runs.values():
        np.testing.assert_array_equal(after, before)


# ------------------------------------------------------------------------- I = A·X·B
@pytest.mark.parametrize("mode", ["eye-to-hand", "eye-in-hand"])
def test_hand_eye_identity_on_ground_truth(sims, mode):
    """With the simulator's camera pose as B and the controller's flange pose as A, the
    solver gives the true X, and A·X·B is the identity (eye-to-hand: X·B)."""
    case = next(c for c in CASES if c[0] == mode)
    sim = sims[case]
    cap = sim.capture
    B = invert_transform(sim.T_base_cam)  # T_cam_base, from the simulator
    A = cap.T_base_flange()
    np.testing.assert_allclose(cap.T_cam_base_gt(), B, atol=1e-9)
    X = hand_eye_from_base_pose(mode, B, A)
    np.testing.assert_allclose(X, cap.ground_truth[GT_KEY[mode]], atol=1e-9)
    ident = (A @ X @ B) if mode == "eye-in-hand" else (X @ B)
    np.testing.assert_allclose(ident, np.eye(4), atol=1e-9)


def test_hand_eye_from_base_pose_errors():
    with pytest.raises(ValueError, match="eye-in-hand needs T_base_flange"):
        hand_eye_from_base_pose("eye-in-hand", np.eye(4))
    with pytest.raises(ValueError, match="mode must be 'eye-in-hand' or 'eye-to-hand'"):
        hand_eye_from_base_pose("hand-in-eye", np.eye(4), np.eye(4))


# ---------------------------------------------------------------------- several captures
def _eye_in_hand_session(seed, n, min_base_points=1500):
    """``n`` simulated eye-in-hand captures sharing one camera mount (one T_flange_cam)."""
    model = robots.get_robot("ur5e")
    rng = np.random.default_rng(seed)
    T_flange_cam = cell.random_flange_camera_mount(rng)
    caps = []
    while len(caps) < n:
        q, T_base_cam = cell.sample_eye_in_hand(model, rng, T_flange_cam)
        scan = cell.render(cell.build_scene(model, q, rng), T_base_cam, rng=rng)
        if np.sum(scan.labels == cell.LABELS["base"]) < min_base_points:
            continue
        caps.append(Capture(scan.points_cam, "ur5e", "eye-in-hand", q,
                            ur_pose_from_transform(model.fk(q)),
                            {"T_flange_cam": T_flange_cam},
                            meta={"simulated": True, "session_seed": seed}))
    return caps


def test_multi_capture_eye_in_hand():
    caps = _eye_in_hand_session(102, 3)
    result = calibrate(caps)
    assert result.ok
    assert result.quality["n_used"] == 3 and result.quality["n_captures"] == 3
    assert len(result.quality["weights"]) == 3
    per = result.extra["per_capture"]
    assert [p["ok"] for p in per] == [True, True, True]
    worst_rot = max(p["error"]["rotation_deg"] for p in per)
    worst_mm = max(p["error"]["translation_mm"] for p in per)
    err = transform_errors(result.X, caps[0].ground_truth["T_flange_cam"])
    assert result.error == pytest.approx(err)
    assert err["rotation_deg"] < min(worst_rot + 0.01, MAX_ROT_DEG)
    assert err["translation_mm"] < min(worst_mm + 0.1, MAX_TRANS_MM)
    # the combined X is the robust mean of the per-capture X
    Xs = [r.X for r in result.extra["per_capture_results"]]
    assert transform_errors(result.X, Xs[0])["translation_mm"] < 5.0
    assert "per_capture_results" not in result.to_dict()


def test_calibrate_argument_errors(sims):
    with pytest.raises(ValueError, match="at least one capture"):
        calibrate([])
    mixed = [sims[CASES[0]].capture, sims[CASES[2]].capture]
    with pytest.raises(ValueError, match="captures mix modes"):
        calibrate(mixed)
    with pytest.raises(ValueError, match="unknown method 'icp-only'"):
        calibrate_capture(sims[CASES[0]].capture, CalibrationConfig().replace(method="icp-only"))


# ----------------------------------------------------------------------- failure paths
def _robot_free_scene(seed, T_base_cam):
    """A table with boxes only (no robot), seen from about 0.8 m; eye-to-hand capture."""
    rng = np.random.default_rng(seed)
    scene = cell.Scene()
    table = trimesh.creation.box(extents=[1.8, 1.4, 0.05],
                                 transform=make_transform(t=[0, 0, -0.025]))
    scene.add(table.vertices, table.faces, cell.LABELS["table"])
    for _ in range(6):
        box = trimesh.creation.box(extents=rng.uniform(0.05, 0.25, 3))
        box.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 2 * np.pi),
                                                                    [0, 0, 1]))
        box.apply_translation([*rng.uniform(-0.4, 0.4, 2), -box.bounds[0][2]])
        scene.add(box.vertices, box.faces, cell.LABELS["clutter"])
    scan = cell.render(scene, T_base_cam, rng=rng)
    assert len(scan.points_cam) > 50000
    return Capture(scan.points_cam, "ur5e", "eye-to-hand", Q_ANY, None,
                   {"T_base_cam": T_base_cam}, meta={"simulated": True})


def _assert_untrusted(result):
    assert not result.ok
    assert result.quality["ok"] is False
    assert isinstance(result.quality["reason"], str) and result.quality["reason"]
    assert result.X.shape == (4, 4)
    assert not np.allclose(result.X, np.eye(4))  # never a silent identity


@pytest.mark.parametrize("seed", [3, 5])
def test_no_robot_in_view_is_not_trusted(seed):
    """Robot-free table scenes reach overlap 0.23-0.25, close under the 0.25 gate (these two
    seeds are the closest seen), so this guards against loosening the gates too far."""
    cap = _robot_free_scene(seed, cell.look_at([0.7, 0.3, 0.5], [0, 0, 0.1]))
    result = calibrate_capture(cap)
    _assert_untrusted(result)


@pytest.mark.parametrize("detector, message", [("learned", "base not found"),
                                               ("geometric", "base not visible")])
def test_plane_patch_only_is_not_trusted(detector, message):
    rng = np.random.default_rng(20)
    n = 20000
    P = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n),
                         0.8 + 0.001 * rng.normal(size=n)])
    result = calibrate_capture(Capture(P, "ur5e", "eye-to-hand", Q_ANY),
                               CalibrationConfig().replace(detector=detector))
    _assert_untrusted(result)
    assert message in result.quality["reason"]
    assert result.quality["detector"] == detector
    assert np.all(np.isnan(result.X))


@pytest.mark.parametrize("detector, message", [("learned", "too few points in the cloud"),
                                               ("geometric", "no support plane")])
def test_tiny_cloud_is_not_trusted(detector, message):
    rng = np.random.default_rng(21)
    P = rng.uniform(-0.2, 0.2, (50, 3)) + [0, 0, 0.8]
    result = calibrate_capture(Capture(P, "ur5e", "eye-in-hand", Q_ANY,
                                       ur_pose_from_transform(robots.get_robot("ur5e").fk(Q_ANY))),
                               CalibrationConfig().replace(detector=detector))
    _assert_untrusted(result)
    assert message in result.quality["reason"]


@pytest.mark.parametrize("points, match", [
    (np.zeros((0, 3)), "points_cam has 0 points"),
    (np.full((200, 3), np.nan), "points_cam contains NaN or inf"),
    (np.vstack([np.random.default_rng(22).uniform(0.3, 1, (200, 3)), [[np.inf, 0, 0]]]),
     "points_cam contains NaN or inf"),
])
def test_empty_or_nan_cloud_raises(points, match):
    cap = Capture(points, "ur5e", "eye-to-hand", Q_ANY)  # Capture itself checks shape only
    with pytest.raises(ValueError, match=match):
        calibrate_capture(cap)


def test_joints_in_degrees_raise():
    cap = Capture(np.random.default_rng(23).uniform(0.3, 1, (200, 3)), "ur5e", "eye-to-hand",
                  np.degrees(Q_ANY))
    with pytest.raises(ValueError, match="degrees"):
        calibrate_capture(cap)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_end_to_end_and_is_right_when_trusted(sims, method):
    """Each configured method calibrates the same capture; the result names the method and
    records it; a trusted answer is accurate, an untrusted one says why. The default and
    the learned matcher are expected to be trusted here."""
    sim = sims[CASES[0]]
    result = calibrate_capture(sim.capture, CalibrationConfig().replace(method=method))
    assert result.quality["method"] == method
    assert result.config["registration"]["method"] == method
    if result.ok:
        err = transform_errors(result.X, sim.capture.ground_truth["T_base_cam"])
        assert err["rotation_deg"] < MAX_ROT_DEG and err["translation_mm"] < MAX_TRANS_MM
    else:
        assert result.quality["reason"]
    if method in ("yaw-search", "learned"):
        assert result.ok, result.quality["reason"]
    if method != "yaw-search":  # checked against the axis-constrained search
        assert "axis_tilt_deg" in result.quality


def test_robot_without_learned_weights_falls_back_to_geometric(sims, monkeypatch, tmp_path):
    """The default detector is the learned one; without weights for the capture's robot the
    geometric detector runs, and the quality report says so (never silently)."""
    cap = sims[CASES[0]].capture
    assert CalibrationConfig().detector == "learned"
    import lrbo_lib.detection as detection

    monkeypatch.setattr(detection, "detection_weights", lambda name: tmp_path / "none.npz")
    result = calibrate_capture(cap)
    assert result.quality["detector"] == "geometric"
    assert "no learned detection weights" in result.quality["detector_note"]
    assert result.ok
