"""lrbo_lib.evaluation: the paper's registration metrics (pure functions) and the harness
loops that the benchmarks, the demo and the notebooks share (simulated data only)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib.evaluation import harness, metrics
from lrbo_lib.sim.pairs import load_registration_dataset
from lrbo_lib.transforms import make_transform


def _T(rotvec_deg, t):
    return make_transform(Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix(), t)


# ------------------------------------------------------------------------------ metrics
def test_metrics_known_values():
    gt = _T([0, 0, 0], [0.1, 0.2, 0.3])
    est = _T([0, 0, 10], [0.1, 0.2, 0.34])
    assert metrics.rre_deg(est, gt) == pytest.approx(10.0, abs=1e-9)
    assert metrics.rte_m(est, gt) == pytest.approx(0.04, abs=1e-12)
    assert metrics.rmse_translation(est, gt) == pytest.approx(0.04 / np.sqrt(3), abs=1e-12)
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    assert metrics.rmse_rotation(est, gt) == pytest.approx(
        np.sqrt((2 * (1 - c) ** 2 + 2 * s ** 2) / 9), abs=1e-12)
    # a pure yaw of 10 deg is 10 deg of RE (alpha only)
    assert metrics.re_deg(est, gt) == pytest.approx(10.0, abs=1e-9)
    m = metrics.registration_metrics(est, gt)
    assert not m["success"] and not m["success_strict"]
    m = metrics.registration_metrics(_T([0.5, 0, 0], [0.1, 0.2, 0.302]), gt)
    assert m["success"] and m["success_strict"]
    m = metrics.registration_metrics(_T([3, 0, 0], [0.1, 0.2, 0.32]), gt)
    assert m["success"] and not m["success_strict"]


def test_euler_round_trip_and_wrap():
    ang = np.array([20.0, -130.0, 170.0])  # beta (y), alpha (z), gamma (x)
    R = Rotation.from_euler("ZYX", [ang[1], ang[0], ang[2]], degrees=True).as_matrix()
    np.testing.assert_allclose(metrics.euler_zyx_deg(R), ang, atol=1e-9)
    a = _T([0, 0, 179], [0, 0, 0])
    b = _T([0, 0, -179], [0, 0, 0])
    assert metrics.re_deg(a, b) == pytest.approx(2.0, abs=1e-9)  # wrapped, not 358


def test_failed_estimate_gives_nan_not_success():
    m = metrics.registration_metrics(np.full((4, 4), np.nan), np.eye(4), np.zeros((5, 3)),
                                     np.zeros((5, 3)))
    assert np.isnan(m["rre_deg"]) and np.isnan(m["or"]) and not m["success"]
    with pytest.raises(ValueError):
        metrics.rre_deg(np.eye(3), np.eye(4))


def test_overlap_ratio():
    rng = np.random.default_rng(0)
    ref = rng.uniform(-0.2, 0.2, (20000, 3))
    half = ref[ref[:, 0] > 0]
    T = _T([10, 20, 30], [0.5, 0, 0])
    src = half @ T[:3, :3].T + T[:3, 3]
    full = metrics.overlap_ratio(src, ref, T)
    assert 0.4 < full < 0.6  # half of the reference is matched
    wrong = metrics.overlap_ratio(src, ref, _T([0, 0, 0], [0.5, 0, 0]))
    assert wrong < full
    assert metrics.overlap_ratio(np.zeros((0, 3)), ref, T) == 0.0


def test_evaluate_and_summarise(registration_dataset):
    test = load_registration_dataset(registration_dataset[0], "test")
    rows = harness.evaluate_registration(test, ["icp", "fpfh-ransac+icp"], max_pairs=2)
    assert len(rows) == 4 and set(rows["method"]) == {"icp", "fpfh-ransac+icp"}
    # every row's metrics are those of its own estimate against its pair's ground truth
    for _, r in rows.iterrows():
        gt = test[int(r["pair"])].T_src_base
        assert r["rre_deg"] == pytest.approx(metrics.rre_deg(r["T_est"], gt))
        assert r["rte_m"] == pytest.approx(metrics.rte_m(r["T_est"], gt))
        assert r["success_strict"] == metrics.is_success(r["rre_deg"], r["rte_m"], strict=True)
        assert isinstance(r["ok"], bool) and (r["reason"] == "") == r["ok"]
        assert r["sps"] == len(test[int(r["pair"])].source_points)
    table = harness.summarise_registration(rows)
    assert (table["N"] == 2).all()
    for name, g in rows.groupby("method"):
        assert table.loc[name, "RRE (deg)"] == pytest.approx(g["rre_deg"].mean())
        assert table.loc[name, "median RTE (mm)"] == pytest.approx(1000 * g["rte_m"].median())
        assert table.loc[name, "strict success (1 deg, 5 mm)"] == pytest.approx(
            g["success_strict"].mean())
    with pytest.raises(ValueError, match="unknown methods"):
        harness.evaluate_registration(test, ["magic"])


def _row(ok, correct, rot, tr, visible=0.9, total=1.0):
    return {"ok": ok, "correct": correct, "rotation_deg": rot, "translation_mm": tr,
            "base_visible_fraction": visible, "timing_s": {"total": total, "detection": 0.5}}


def test_summarise_single_shot_counts_flagged_and_unflagged_failures():
    rows = [_row(True, True, 0.1, 1.0), _row(True, True, 0.3, 2.0, total=3.0),
            _row(True, False, 4.0, 40.0, visible=0.2),  # trusted but wrong
            _row(False, True, 0.2, 1.5),                # flagged though right
            _row(False, False, np.nan, np.nan, visible=0.1)]
    s = harness.summarise_single_shot(rows)
    assert s["n"] == 5 and s["accepted"] == 3 and s["n_visible"] == 3
    assert s["success_rate"] == pytest.approx(3 / 5)
    assert s["success_rate_visible"] == pytest.approx(1.0)
    # right and trusted: rows 1 and 2 (row 4 is right but flagged)
    assert s["trusted_right_rate"] == pytest.approx(2 / 5)
    assert s["trusted_right_rate_visible"] == pytest.approx(2 / 3)
    assert s["unflagged_failures"] == 1 and s["flagged_but_correct"] == 1
    assert s["median_rot_deg_accepted"] == pytest.approx(0.3)
    assert s["median_trans_mm_all"] == pytest.approx(1.75)  # NaN rows left out
    assert s["median_time_s"] == pytest.approx(1.0)
    assert s["median_stage_s"]["detection"] == 0.5 and np.isnan(s["median_stage_s"]["refine"])


def test_check_same_rig():
    from lrbo_lib.capture import Capture

    P = np.random.default_rng(0).uniform(0.3, 1.0, (200, 3))
    q = np.zeros(6)
    X = make_transform(None, [0.5, 0.1, 0.8])
    a = Capture(P, "ur5e", "eye-to-hand", q, ground_truth={"T_base_cam": X}, source="a")
    b = Capture(P, "ur5e", "eye-to-hand", q, ground_truth={"T_base_cam": X @ _T([0, 0, 0.01],
                                                                              [0.0002, 0, 0])},
                source="b")
    c = Capture(P, "ur5e", "eye-to-hand", q, ground_truth={"T_base_cam": X @ _T([0, 0, 0],
                                                                              [0.002, 0, 0])},
                source="c")
    harness.check_same_rig([a, b])  # within 0.05 deg / 0.5 mm: one rig
    harness.check_same_rig([a, Capture(P, "ur5e", "eye-to-hand", q)])  # no truth: no check
    with pytest.raises(ValueError, match="different ground-truth T_base_cam"):
        harness.check_same_rig([a, c])


def test_registration_plotter_shows_scan_and_model(registration_dataset):
    pv = pytest.importorskip("pyvista")  # noqa: F841
    from lrbo_lib import viz

    test = load_registration_dataset(registration_dataset[0], "test")
    p = test[0]
    pl = viz.registration_plotter([("truth", p.source_points, test.reference_points,
                                    p.T_src_base),
                                   ("failed", p.source_points, test.reference_points,
                                    np.full((4, 4), np.nan))], off_screen=True)
    img = viz.screenshot(pl)
    r, g, b = (img[..., k].astype(int) for k in range(3))
    assert np.sum((g > 150) & (r < 120) & (b < 120)) > 500   # the aligned scan, green
    assert np.sum((r > 200) & (g > 100) & (g < 180) & (b < 60)) > 500  # the model, orange
    with pytest.raises(ValueError):
        viz.registration_plotter([])
