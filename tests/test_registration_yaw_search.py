"""The axis-constrained yaw search (lrbo_lib.registration.yaw_search), lrbo's default
registration: given the true axis foot and support-plane normal, it must recover the
base's yaw about that axis, seeded at random, and the full pose. Scans are ray cast from
the reference meshes (simulated)."""

import numpy as np
import pytest

from lrbo_lib.registration import RegistrationResult, register_yaw_search
from lrbo_lib.transforms import transform_errors

#: measured: 0.06-0.25 deg, 0.6-0.9 mm from the true axis on default-noise scans
MAX_ROT_DEG, MAX_TRANS_MM = 0.5, 2.0


def _yaw_deg(T_est, T):
    """The yaw of T_est relative to T about T's base z axis, degrees in (-180, 180]."""
    R = T[:3, :3].T @ T_est[:3, :3]
    return float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_a_random_yaw(seed, reference_model, render_reference):
    _, model, normals = reference_model
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(0.0, 360.0)  # the base's yaw as the camera sees it
    P, T = render_reference(yaw, rng.uniform(15, 60), seed=seed)
    res = register_yaw_search([(P, T[:3, 3], T[:3, 2])], model, normals)
    assert isinstance(res, RegistrationResult) and res.ok and res.reason == ""
    assert res.method == "yaw-search" and res.candidate == 0
    e = transform_errors(res.T_cam_base, T)
    assert e["rotation_deg"] < MAX_ROT_DEG and e["translation_mm"] < MAX_TRANS_MM, e
    assert abs(_yaw_deg(res.T_cam_base, T)) < MAX_ROT_DEG
    # the shoulder and upper arm make the yaw unambiguous
    assert res.yaw_margin > 0.3 and res.fitness > 0.9 and res.overlap > 0.5


def test_an_offset_axis_estimate_still_converges(reference_model, render_reference):
    """A detector's axis foot is a few millimetres off and its normal a little tilted."""
    _, model, normals = reference_model
    P, T = render_reference(250.0, 40.0, seed=3)
    n = T[:3, 2] + np.array([0.01, -0.005, 0.0])
    n /= np.linalg.norm(n)
    res = register_yaw_search([(P, T[:3, 3] + [0.006, -0.004, 0.003], n)], model, normals)
    e = transform_errors(res.T_cam_base, T)
    assert res.ok and e["rotation_deg"] < MAX_ROT_DEG and e["translation_mm"] < MAX_TRANS_MM, e


def test_picks_the_right_candidate(reference_model, render_reference):
    """Two hypotheses: a wrong axis 30 cm to the side, then the true one."""
    _, model, normals = reference_model
    P, T = render_reference(60.0, seed=6)
    wrong = T[:3, 3] + 0.3 * T[:3, 0]
    res = register_yaw_search([(P, wrong, T[:3, 2]), (P, T[:3, 3], T[:3, 2])], model, normals)
    assert res.ok and res.candidate == 1
    e = transform_errors(res.T_cam_base, T)
    assert e["rotation_deg"] < MAX_ROT_DEG and e["translation_mm"] < MAX_TRANS_MM, e


def test_housing_offset_moves_the_foot_with_the_yaw(reference_model, render_reference):
    """With offset_base the circle is taken to be a model part off the axis: the true foot
    is recovered from a centre placed at that part."""
    q, model, normals = reference_model
    P, T = render_reference(300.0, seed=7)
    offset_base = np.array([0.0, -0.13, 0.0])  # a part 13 cm from the axis (base frame)
    centre = T[:3, 3] + T[:3, :3] @ offset_base
    res = register_yaw_search([(P, centre, T[:3, 2], offset_base)], model, normals)
    e = transform_errors(res.T_cam_base, T)
    assert res.ok and e["rotation_deg"] < MAX_ROT_DEG and e["translation_mm"] < MAX_TRANS_MM, e


def test_no_scan_near_any_hypothesis_is_a_failure(reference_model, render_reference):
    _, model, normals = reference_model
    P, T = render_reference(10.0, seed=8)
    far = P + [3.0, 0.0, 0.0]
    res = register_yaw_search([(far, T[:3, 3], T[:3, 2])], model, normals)
    assert not res.ok and "no hypothesis explains any scan point" in res.reason


def test_batched_yaw_scores_equal_one_call_per_pose(reference_model, render_reference):
    """The yaw search scores every yaw of a candidate in one batch: the same numbers as
    :func:`coverage_score` called once per pose, including poses that face no model point."""
    from lrbo_lib.pointcloud import axis_frame, voxel_down
    from lrbo_lib.registration import coverage_score, prepare_yaw_model
    from lrbo_lib.registration.yaw_search import _coverage_scores
    from lrbo_lib.transforms import rotation_z

    _, model, normals = reference_model
    P, T = render_reference(40.0, 30.0, seed=0)
    ym = prepare_yaw_model(model, normals)
    coarse, _ = voxel_down(P, 0.02)
    poses = [(axis_frame(T[:3, 2]) @ rotation_z(np.radians(y))[:3, :3], T[:3, 3])
             for y in range(0, 360, 12)]
    poses.append((np.eye(3), np.array([0.0, 0.0, -5.0])))  # the camera inside / behind
    got = _coverage_scores(coarse, poses, ym.coarse, ym.coarse_normals, ym.coarse_tree, 0.015)
    want = [coverage_score((coarse - c) @ R, ym.coarse, ym.coarse_normals, -(c @ R),
                           ym.coarse_tree, 0.015)[0] for R, c in poses]
    assert np.allclose(got, want, rtol=0, atol=1e-12)
    assert max(want) > 0.3  # the true yaw's neighbourhood scores


@pytest.mark.parametrize("offset_m", [0.0, -3.7, 5e4])  # the last: beyond the packed keys
def test_voxel_down_keeps_the_first_point_of_each_voxel_in_ijk_order(offset_m):
    """lrbo_lib.pointcloud.voxel_down, against a plain lexicographic reference."""
    from lrbo_lib.pointcloud import voxel_down

    rng = np.random.default_rng(5)
    P = rng.uniform(-0.4, 0.4, size=(5000, 3)) + offset_m
    pts, idx = voxel_down(P, 0.02)
    ijk = np.floor(P / 0.02).astype(np.int64)
    order = np.lexsort((np.arange(len(P)), ijk[:, 2], ijk[:, 1], ijk[:, 0]))
    s = ijk[order]
    first = order[np.r_[True, np.any(s[1:] != s[:-1], axis=1)]]
    assert np.array_equal(idx, first) and np.array_equal(pts, P[first])
    assert len(voxel_down(np.zeros((0, 3)), 0.02)[1]) == 0
