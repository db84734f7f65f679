"""The simulated reconstruction protocols (SIMULATED): small static/dynamic scans of the
hemisphere and the cuboid, and what each metric can and cannot see."""

import numpy as np
import pytest

from lrbo_lib.evaluation import comparison
from lrbo_lib.evaluation import reconstruction_accuracy as ra
from lrbo_lib.sim import objects
from lrbo_lib.sim.poses import random_flange_camera_mount

X_TRUE = random_flange_camera_mount(np.random.default_rng(7))


@pytest.fixture(scope="module")
def sphere_scans():
    return ra.acquire(objects.HEMISPHERE, X_TRUE, n_static=3, n_dynamic=7, seed=3)


@pytest.fixture(scope="module")
def plane_scans():
    return ra.acquire(objects.CUBOID, X_TRUE, n_static=3, n_dynamic=7, seed=3)


@pytest.fixture(scope="module")
def sphere_results(sphere_scans):
    return {p: ra.run_protocol(sphere_scans, ra.perturb(X_TRUE, p),
                               icp=p in ("none", "trans_3mm_x"))
            for p in ("none", "trans_3mm_x", "trans_3mm_y", "rot_1deg_z")}


@pytest.fixture(scope="module")
def plane_results(plane_scans):
    return {p: ra.run_protocol(plane_scans, ra.perturb(X_TRUE, p), icp=p == "rot_1deg_x")
            for p in ("none", "rot_1deg_x", "rot_1deg_z", "trans_3mm_x")}


def test_true_calibration_gives_small_offsets_and_errors(sphere_results, plane_results):
    s, p = sphere_results["none"].summary, plane_results["none"].summary
    assert s["centre_offset_mm"] < 0.6 and s["true_centre_error_mm"] < 0.6
    assert abs(s["fused_radius_mm"] - 75.0) < 0.5
    assert p["normal_offset_deg"] < 0.3 and p["true_normal_error_deg"] < 0.3
    assert s["x_translation_error_mm"] < 1e-9 and p["x_rotation_error_deg"] < 1e-4
    assert len(sphere_results["none"].static) == 3 and len(sphere_results["none"].dynamic) == 7


def test_hemisphere_sees_translation_and_icp_absorbs_it(sphere_results):
    base = sphere_results["none"].summary
    for p in ("trans_3mm_x", "trans_3mm_y"):
        s = sphere_results[p].summary
        assert s["dynamic_dc_mean_mm"] > base["dynamic_dc_mean_mm"] + 1.0
        assert s["fused_rms_mm"] > base["fused_rms_mm"]
    s = sphere_results["trans_3mm_x"].summary
    assert s["centre_offset_mm"] > 1.0
    assert s["icp_centre_offset_mm"] < 0.5 * s["centre_offset_mm"]  # ICP "truth" hides it


def test_blind_spots_rotation_about_the_optical_axis_and_plane_translation(
        sphere_results, plane_results):
    # 1 deg about the optical axis barely moves the hemisphere centre (near that axis) ...
    assert sphere_results["rot_1deg_z"].summary["centre_offset_mm"] < 1.0
    # ... while the plane's normal, seen from varied views, tilts
    assert plane_results["rot_1deg_z"].summary["dynamic_normal_spread_deg"] > \
        plane_results["none"].summary["dynamic_normal_spread_deg"] + 0.2
    # a translation error never changes a normal
    assert plane_results["trans_3mm_x"].summary["normal_offset_deg"] == pytest.approx(
        plane_results["none"].summary["normal_offset_deg"], abs=1e-9)


def test_paper_angle_offset_is_blind_where_the_normal_offset_is_not(plane_results):
    s = plane_results["rot_1deg_x"].summary
    assert s["normal_offset_deg"] > 0.4
    assert s["paper_angle_offset_deg"] < 0.3  # static tilted by the same X: it cancels
    assert s["icp_normal_offset_deg"] < 0.5 * s["normal_offset_deg"]


def test_static_pose_and_gains(sphere_scans, plane_scans):
    assert sphere_scans.gains.shape == (3,) and plane_scans.gains.shape == (2,)
    assert sphere_scans.gains[-1] > 0 and plane_scans.gains[-1] > 0.3
    R = [np.eye(3), np.eye(3)]
    np.testing.assert_allclose(ra.offset_gains("sphere", R, 0), 0.0, atol=1e-12)


def test_depth_model_identity_is_a_no_op(sphere_scans):
    a = ra.run_protocol(sphere_scans, X_TRUE, icp=False)
    b = ra.run_protocol(sphere_scans, X_TRUE, icp=False, depth_model=(1.0, 0.0))
    assert a.summary == b.summary
    c = ra.run_protocol(sphere_scans, X_TRUE, icp=False, depth_model=(1.01, 0.0))
    # undoing a 1% scale that is not there shrinks each view about its camera: radius -1%,
    # the centres move towards the cameras and the dynamic spread grows
    assert c.dynamic["radius_mm"].mean() == pytest.approx(0.99 * a.dynamic["radius_mm"].mean(),
                                                          abs=0.2)
    assert c.summary["dynamic_dc_mean_mm"] > a.summary["dynamic_dc_mean_mm"] + 2.0


def test_perturb():
    np.testing.assert_allclose(ra.perturb(X_TRUE, "none"), X_TRUE)
    Xp = ra.perturb(X_TRUE, "trans_3mm_z")
    np.testing.assert_allclose(np.linalg.inv(X_TRUE) @ Xp[:, 3], [0, 0, 0.003, 1], atol=1e-12)
    with pytest.raises(KeyError):
        ra.perturb(X_TRUE, "rot_2deg_q")


def test_objects_and_cropped_camera():
    cam = objects.crop_camera(width=200, height=160)
    full = objects.CameraModel()
    assert cam.fx == pytest.approx(full.fx) and cam.fy == pytest.approx(full.fy)
    with pytest.raises(ValueError, match="must fit"):
        objects.crop_camera(width=800)
    V, F = objects.object_mesh(objects.HEMISPHERE)
    r = np.linalg.norm(V - objects.HEMISPHERE.true_centre, axis=1)
    assert np.allclose(r, 0.075) and V[:, 2].min() >= -1e-12 and F.max() < len(V)
    with pytest.raises(ValueError, match="kind"):
        objects.object_mesh(objects.ObjectSpec("cone"))


def test_comparison_table_rows():
    t = comparison.comparison_table()
    assert len(t) == 7 and t["source"].eq("paper, tab:comparison").all()
    assert t.loc[6, "position (mm)"] == 1.697 and t.loc[6, "rotation (deg)"] == 0.994
    acc = {"hemisphere": {"workbench": {"centre_offset_x_mm": 0.1, "centre_offset_y_mm": 0.2,
                                        "centre_offset_z_mm": 0.3, "centre_offset_mm": 0.37}},
           "plane": {"workbench": {"normal_offset_deg": 0.05}},
           "calibration": {"translation_error_xyz_mm": [0.3, -0.1, 0.0],
                           "translation_error_mm": 0.32, "rotation_error_deg": 0.03,
                           "median_time_s": 1.2}}
    t2 = comparison.comparison_table(comparison.workbench_rows(acc))
    assert len(t2) == 9 and "SIMULATED" in t2.loc[7, "method & year"]
    assert t2.loc[8, "position Y (mm)"] == 0.1
