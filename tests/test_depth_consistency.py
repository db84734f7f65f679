"""Depth-model estimation and the consistency gates on simulated faults (SIMULATED)."""

from dataclasses import replace

import numpy as np
import pytest

from lrbo_lib import CalibrationConfig, calibrate, calibrate_capture, simulate_capture
from lrbo_lib.capture import Capture
from lrbo_lib.registration import apply_depth_model
from lrbo_lib.sim.cell import NoiseModel


def _sim(mode, seed, **noise):
    return simulate_capture("ur5e", mode, seed, noise=replace(NoiseModel(), **noise)).capture


@pytest.mark.parametrize("mode,seed", [("eye-to-hand", 1002), ("eye-in-hand", 1004)])
@pytest.mark.parametrize("scale,offset_m", [(1.03, 0.0), (0.97, 0.0), (1.0, 0.015),
                                            (1.0, -0.015)])
def test_depth_model_is_recovered_and_corrected(mode, seed, scale, offset_m):
    cap = _sim(mode, seed, depth_scale=scale, depth_offset_m=offset_m)
    r = calibrate_capture(cap)
    q = r.quality
    assert abs(q["depth_scale"] - scale) < 0.002  # the bar: within 0.2%
    assert abs(q["depth_offset_mm"] - 1000 * offset_m) < 3.0
    assert q["depth_correction"].startswith("applied")
    assert r.error["translation_mm"] < 1.5 and r.error["rotation_deg"] < 0.3
    # without the estimate the same capture is badly off (the fault is real)
    fixed = calibrate_capture(cap, CalibrationConfig().replace(depth_scale="fixed"))
    assert fixed.error["translation_mm"] > 10.0


def test_known_depth_model_is_applied_and_reported():
    cap = _sim("eye-to-hand", 1002, depth_scale=1.03)
    r = calibrate_capture(cap, CalibrationConfig().replace(depth_scale=1.03))
    assert r.error["translation_mm"] < 1.5
    assert r.extra["depth_model"] == {"scale": 1.03, "offset_m": 0.0, "estimated": False}
    assert r.quality["depth_correction"].startswith("given")


def test_apply_depth_model_round_trip():
    rng = np.random.default_rng(0)
    P = rng.uniform([-0.3, -0.2, 0.4], [0.3, 0.2, 1.2], (100, 3))
    z = P[:, 2:3]
    measured = P / z * (1.02 * z + 0.01)
    np.testing.assert_allclose(apply_depth_model(measured, 1.02, 0.01), P, atol=1e-12)
    with pytest.raises(ValueError, match="depth scale"):
        apply_depth_model(P, 0.0)


@pytest.mark.parametrize("mode", ["eye-to-hand", "eye-in-hand"])
@pytest.mark.parametrize("shuffle", [False, True])
def test_mirrored_cloud_is_flagged(mode, shuffle):
    cap = simulate_capture("ur5e", mode, 1002).capture
    P = cap.points_cam * [-1.0, 1.0, 1.0]
    if shuffle:  # an unorganised cloud: only the mirrored-model fit can tell
        P = P[np.random.default_rng(0).permutation(len(P))]
    r = calibrate_capture(cap.with_points(P))
    assert not r.ok
    assert "mirrored" in r.quality["reason"]


@pytest.mark.parametrize("joint,deg,what", [(0, 20.0, "θ1"), (1, 20.0, "joint state")])
def test_joint_state_from_another_moment_is_flagged(joint, deg, what):
    cap = simulate_capture("ur5e", "eye-to-hand", 1002).capture
    bad = cap.with_points(cap.points_cam)
    bad.joints_rad = cap.joints_rad.copy()
    bad.joints_rad[joint] += np.radians(deg)
    bad.tcp_pose = None  # (with tcp_pose the capture check refuses it at load time)
    r = calibrate_capture(bad)
    assert not r.ok
    assert what in r.quality["reason"]


def test_unorganised_clean_capture_is_checked_against_the_mirror_image():
    cap = simulate_capture("ur5e", "eye-to-hand", 1001).capture
    order = np.random.default_rng(0).permutation(len(cap.points_cam))
    r = calibrate_capture(Capture(**{**cap.__dict__, "points_cam": cap.points_cam[order]}))
    assert r.ok, r.quality["reason"]
    assert r.quality["pixel_order_reversed"] is None
    assert r.quality["mirror_score"] < 0.5 * r.quality["model_score"]


def test_clean_captures_pass_the_consistency_gates():
    for mode, seed in (("eye-to-hand", 1001), ("eye-to-hand", 1005), ("eye-in-hand", 1001)):
        r = calibrate_capture(simulate_capture("ur5e", mode, seed).capture)
        assert r.ok, r.quality["reason"]
        q = r.quality
        assert q["mirror_score"] < 0.5 * q["model_score"]
        assert q["arm_rotation_deg"] < 2.0 and q["pixel_order_reversed"] < 0.1
        pe = q["predicted_error"]
        assert r.error["translation_mm"] < 3 * pe["translation_mm"]  # the prediction is honest


def test_wrong_mode_is_named():
    caps = []
    for i in range(3):
        c = simulate_capture("ur5e", "eye-in-hand", 500 + i, rig_seed=500).capture
        gt = {"T_base_cam": c.T_base_flange() @ c.ground_truth["T_flange_cam"]}
        caps.append(Capture(c.points_cam, c.robot, "eye-to-hand", c.joints_rad, c.tcp_pose, gt,
                            c.meta, None))
    r = calibrate(caps)
    assert not r.ok
    assert "agree as eye-in-hand" in r.quality["reason"]


@pytest.mark.parametrize("scale, offset_m, range_m, verdict", [
    (1.0004, 0.0, 0.6, "within"),       # noise
    (1.005, 0.0, 0.6, "apply"),         # 0.5% at 0.6 m: floor 0.1%, corrected
    (1.005, 0.0, 1.1, "within"),        # the same at 1.1 m: floor 0.34%, not trusted
    (1.03, 0.0, 1.0, "apply"),
    (1.0, 0.015, 1.0, "apply"),
    (1.0083, -0.0087, 1.02, "cancel"),  # scale and offset trade off at this range
    (1.08, 0.0, 0.8, "implausible"),
])
def test_depth_model_verdict(scale, offset_m, range_m, verdict):
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.quality import depth_model_verdict

    got, reason = depth_model_verdict(scale, 0.0005, offset_m, 0.0005, range_m,
                                      RegistrationConfig())
    assert got.startswith(verdict) if verdict != "cancel" else "cancel" in got
    assert bool(reason) == (verdict in ("cancel", "implausible"))


def test_small_depth_scale_error_is_corrected_near():
    """Issue 13's bar: a 0.5% depth-scale error, estimation on: X within 1 mm (eye-in-hand,
    base at about 0.65 m; simulated)."""
    cap = _sim("eye-in-hand", 0, depth_scale=1.005)
    r = calibrate_capture(cap)
    assert r.quality["depth_correction"].startswith("applied")
    assert r.error["translation_mm"] < 1.0 and r.error["rotation_deg"] < 0.1


def test_ambiguous_depth_model_is_flagged_not_applied():
    """A clean far eye-to-hand capture whose fit trades scale against offset (1.0083 /
    -8.7 mm at 1.02 m): applying it gave 8.6 mm, reported ok. Now flagged, not applied."""
    cap = _sim("eye-to-hand", 26)
    r = calibrate_capture(cap)
    assert "cancel" in r.quality["depth_correction"]
    assert not r.ok and "ambiguous depth model" in r.quality["reason"]
    assert r.error["translation_mm"] < 1.0


@pytest.mark.parametrize("scale, range_m, verdict", [
    (1.0008, 0.6, "within"),   # noise: floor 0.1%
    (1.0015, 0.6, "apply"),
    (1.0015, 1.01, "within"),  # floor 0.17% at 1.01 m
    (0.9965, 1.15, "apply"),   # 0.5% at 1.15 m estimated 0.35%: floor 0.19%
    (1.005, 1.01, "apply"),    # the 0.5% error at 1 m that the two-parameter model missed
    (0.995, 1.12, "apply"),
    (1.07, 0.8, "implausible"),
])
def test_scale_only_verdict(scale, range_m, verdict):
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.quality import depth_model_verdict

    got, reason = depth_model_verdict(scale, 0.0002, 0.0, 0.0, range_m, RegistrationConfig(),
                                      scale_only=True)
    assert got.startswith(verdict)
    assert bool(reason) == (verdict == "implausible")


@pytest.mark.parametrize("offset_mm, range_m, significant", [
    (4.0, 0.86, False), (7.0, 1.01, False), (-7.3, 1.12, False),   # scale faults' offsets
    (11.7, 1.01, True), (-12.0, 0.9, True), (3.0, 0.6, True),
])
def test_offset_model_selection(offset_mm, range_m, significant):
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.quality import offset_is_significant

    assert offset_is_significant(offset_mm / 1e3, 0.0005, range_m,
                                 RegistrationConfig()) is significant


def test_half_percent_scale_error_at_one_metre_is_corrected():
    """Eye-to-hand, base about 1.03 m away, 0.5% scale error: the two-parameter fit left it
    uncorrected (7.3 mm reported ok, simulated); the scale-only refit corrects it."""
    cap = _sim("eye-to-hand", 3107, depth_scale=0.995)
    r = calibrate_capture(cap)
    q = r.quality
    assert q["depth_model_fitted"].startswith("scale (offset not significant")
    assert q["depth_correction"].startswith("applied")
    assert abs(q["depth_scale"] - 0.995) < 0.002
    assert r.error["translation_mm"] < 2.5 and r.error["rotation_deg"] < 0.1
    fixed = calibrate_capture(cap, CalibrationConfig().replace(depth_scale="fixed"))
    assert fixed.error["translation_mm"] > 4.0


def test_part_consistency_takes_the_robots_own_link_names():
    """The part checks are built from ``robot.reference_links``, not UR link names: a robot
    registered with only base + shoulder as its reference still calibrates (the upper-arm
    check is skipped, NaN), and the base check still runs."""
    from dataclasses import replace as dc_replace

    from lrbo_lib.robots import get_robot, register_robot

    cap = _sim("eye-in-hand", 1004)
    register_robot(dc_replace(get_robot("ur5e"), name="ur5e-two-links",
                              reference_links=("base", "shoulder_link")))
    two = Capture(**{**cap.__dict__, "robot": "ur5e-two-links"})
    r = calibrate_capture(two)
    assert r.quality.get("arm_rotation_deg") is None or np.isnan(r.quality["arm_rotation_deg"])
    assert np.isfinite(r.quality["base_yaw_deg"])
