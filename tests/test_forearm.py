"""The forearm in the final fit (``registration.fit_forearm``), on SIMULATED captures: it
tightens a far eye-to-hand answer, it is left out when switched off or not seen, and an
elbow angle that does not belong to the cloud is caught by the forearm's own fit."""

import dataclasses
from functools import lru_cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import calibrate_capture
from lrbo_lib.config import CalibrationConfig
from lrbo_lib.consistency import forearm_move
from lrbo_lib.evaluation.faults import joint_offset
from lrbo_lib.quality import gate_forearm
from lrbo_lib.reference import reference_model
from lrbo_lib.sim.cell import simulate_capture
from lrbo_lib.transforms import make_transform, transform_points

FAR_SEED = 1001  # eye-to-hand, the base 1.09 m away, most of the forearm in view


@lru_cache(maxsize=None)
def _sim(seed):
    return simulate_capture("ur5e", "eye-to-hand", seed)


def _config(**registration):
    cfg = CalibrationConfig()
    return dataclasses.replace(cfg, registration=dataclasses.replace(cfg.registration,
                                                                     **registration))


def test_forearm_tightens_a_far_eye_to_hand_answer():
    cap = _sim(FAR_SEED).capture
    on = calibrate_capture(cap)
    off = calibrate_capture(cap, _config(fit_forearm=False))
    assert on.quality["n_forearm_points"] >= CalibrationConfig().registration.min_forearm_points
    assert on.quality["forearm_move_mm"] < CalibrationConfig().gates.max_forearm_move_mm
    assert on.ok, on.quality["reason"]
    # simulated: 0.38 mm / 0.05 deg with the forearm, 1.3 mm / 0.09 deg without
    assert on.error["translation_mm"] < 1.0 and on.error["rotation_deg"] < 0.1
    assert on.error["translation_mm"] < off.error["translation_mm"]
    assert on.quality["predicted_error"]["translation_mm"] < \
        off.quality["predicted_error"]["translation_mm"]


def test_forearm_switched_off_is_left_out():
    res = calibrate_capture(_sim(FAR_SEED).capture, _config(fit_forearm=False))
    assert res.quality["n_forearm_points"] == 0
    assert res.quality["forearm_move_mm"] is None


def test_forearm_not_seen_leaves_the_fit_as_before():
    """Seed 1000's forearm is out of view: nothing joins, and the answer is the base's."""
    cap = _sim(1000).capture
    on, off = calibrate_capture(cap), calibrate_capture(cap, _config(fit_forearm=False))
    assert on.quality["n_forearm_points"] == 0
    np.testing.assert_allclose(on.X, off.X, atol=1e-12)


@pytest.mark.parametrize("offset_deg", [3.0, -3.0])
def test_elbow_that_does_not_belong_to_the_cloud_is_not_trusted(offset_deg):
    """θ3 off: the forearm joins the fit where the joints put it and pulls X. The result
    must be flagged, or right (within 1 deg / 5 mm of the simulated truth)."""
    sim = _sim(FAR_SEED)
    cap = joint_offset(sim, np.random.default_rng(0), joint=2, offset_deg=offset_deg)
    res = calibrate_capture(cap)
    if res.ok:
        assert res.error["translation_mm"] <= 5.0 and res.error["rotation_deg"] <= 1.0
    else:
        assert res.quality["reason"]


def test_forearm_move_measures_a_known_turn():
    """Round trip: the forearm's own samples, turned about the elbow by a known angle and
    seen from a camera, are fitted back by forearm_move; an unturned copy gives ~0."""
    cap = _sim(FAR_SEED).capture
    ref = reference_model(cap, CalibrationConfig())
    F, Fn = ref.forearm
    T_cam_base = np.linalg.inv(_sim(FAR_SEED).T_base_cam)
    mid = F.mean(axis=0)
    axis = np.linalg.svd(F - mid, full_matrices=False)[2][0]  # the forearm's length
    across = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
    R = Rotation.from_rotvec(np.radians(2.0) * across / np.linalg.norm(across)).as_matrix()
    pts = F[::3]
    assert forearm_move(transform_points(T_cam_base, pts), F, Fn, ref.forearm_tree(),
                        T_cam_base) < 0.2
    turn = make_transform(t=mid) @ make_transform(R) @ make_transform(t=-mid)
    moved = transform_points(T_cam_base @ turn, pts)
    got = forearm_move(moved, F, Fn, ref.forearm_tree(), T_cam_base)
    assert got > 1.5  # the 2 deg turn, a few mm at the forearm's ends, is seen
    assert gate_forearm(got, CalibrationConfig().gates)
    assert gate_forearm(float("nan"), CalibrationConfig().gates) == ""
    assert gate_forearm(0.5, CalibrationConfig().gates) == ""


def test_a_cloud_that_needs_a_depth_correction_is_fitted_without_the_forearm():
    """A 3% depth scale at 0.76 m (seed 1004, the forearm in view): the forearm was picked
    in the uncorrected cloud, so the corrected fit is redone without it, and the answer is
    the base's alone."""
    from lrbo_lib.evaluation.faults import depth_bias

    cap = depth_bias(_sim(1004), np.random.default_rng(0), scale=1.03)
    on, off = calibrate_capture(cap), calibrate_capture(cap, _config(fit_forearm=False))
    assert on.quality["depth_correction_applied"]
    assert on.quality["forearm"].startswith("left out")
    assert on.quality["n_forearm_points"] == 0
    np.testing.assert_allclose(on.X, off.X, atol=1e-12)
    assert on.ok and on.error["translation_mm"] < 1.5


def test_the_intrinsics_are_read_once_on_the_fit_that_is_kept(monkeypatch):
    """On that redo path the first fit's lateral and principal-point fits were thrown away
    with it (stop 41): they now run once, on the fit without the forearm, and the kept
    result carries them and their gates as the fit without the forearm does."""
    from lrbo_lib import depth_correction
    from lrbo_lib.evaluation.faults import depth_bias

    seen, check = [], depth_correction._check_intrinsics
    monkeypatch.setattr(depth_correction, "_check_intrinsics",
                        lambda fit, *a: seen.append(len(fit.forearm)) or check(fit, *a))
    cap = depth_bias(_sim(1004), np.random.default_rng(0), scale=1.03)
    on = calibrate_capture(cap)
    assert on.quality["forearm"].startswith("left out") and seen == [0]
    seen.clear()
    off = calibrate_capture(cap, _config(fit_forearm=False))
    assert seen == [0]
    for key in ("lateral_scale", "lateral_scale_xy", "principal_shift_deg",
                "principal_checked_to_deg", "principal_field_share", "reason"):
        assert on.quality[key] == off.quality[key], key
    assert abs(on.quality["lateral_scale"] - 1) < 0.01
