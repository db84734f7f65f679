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
    assert r.ok and r.error["translation_mm"] < 1.5
    assert r.extra["depth_model"] == {"scale": 1.03, "offset_m": 0.0, "estimated": False}
    assert r.quality["depth_correction"].startswith("given")
    assert r.quality["depth_check"].startswith("consistent")
    assert abs(r.quality["depth_scale"] - 1.03) < 0.002  # the camera's whole model


@pytest.mark.parametrize("mode,seed", [("eye-to-hand", 1002), ("eye-in-hand", 1004)])
@pytest.mark.parametrize("scale,offset_m,held", [(1.03, 0.0, "fixed"), (1.03, 0.0, 1.0),
                                                 (1.03, 0.0, 1.02), (1.0, 0.015, "fixed")])
def test_a_stale_or_wrong_held_depth_model_is_flagged(mode, seed, scale, offset_m, held):
    """``--depth-scale fixed`` on a camera that is not perfect, or a stale / another camera's
    VALUE: the pose is the held model's and badly off (simulated: 5.9-19 mm, all reported ok
    before the check). The depth fit still runs on the cloud as held and finds a further
    scale or offset: flagged, and the camera's whole model is reported for reuse."""
    cap = _sim(mode, seed, depth_scale=scale, depth_offset_m=offset_m)
    r = calibrate_capture(cap, CalibrationConfig().replace(depth_scale=held))
    q = r.quality
    assert r.error["translation_mm"] > 4.0  # the mistake is real
    assert not r.ok and "disagrees with the base geometry" in q["reason"]
    assert "--depth-scale auto" in q["reason"] and q["depth_check"].startswith("disagrees")
    assert abs(q["depth_scale"] - scale) < 0.002
    assert abs(q["depth_offset_mm"] - 1000 * offset_m) < 3.0
    assert r.extra["depth_model"]["estimated"] is False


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


@pytest.mark.parametrize("association", ["nearest", "ray"])
def test_whole_model_pulled_off_its_axis_is_flagged(association):
    """theta2 + 20 deg (joints and tcp_pose from another moment). With the nearest-sample
    depth fit, on this seed the whole model leans about 4 deg to fit the arm where the
    joints say, 35-46 mm wrong; the base and shoulder alone turn by less than the part
    gate's 5 deg, but the base no longer stands on the surface it was found on. The ray
    fit (the default) stays upright (0.2 deg) but undoes the 6-DOF fit's lean, a 33 mm
    move, and the forearm stands where the camera sees through: flagged for the joint
    state all the same."""
    from lrbo_lib.evaluation.faults import FAULTS

    sim = simulate_capture("ur5e", "eye-to-hand", 2001)
    bad = FAULTS["theta2_+20deg"][0](sim, np.random.default_rng(0))
    r = calibrate_capture(bad, CalibrationConfig().replace(depth_association=association))
    assert not r.ok
    assert "joint state" in r.quality["reason"], r.quality["reason"]
    if association == "nearest":
        assert "leans" in r.quality["reason"], r.quality["reason"]
        assert r.quality["standing_tilt_deg"] > 2.5


def test_free_space_check_counts():
    """A wall of scan points at 1 m; model points in front of it are seen through, on it
    seen, behind it occluded, outside the view unknown."""
    from lrbo_lib.consistency import free_space_check

    g = np.linspace(-0.2, 0.2, 201)
    wall = np.array([[x, y, 1.0] for x in g for y in g])
    n = np.tile([0.0, 0.0, -1.0], (50, 1))  # facing the camera
    xy = np.random.default_rng(0).uniform(-0.15, 0.15, (50, 2))
    for z, key in ((0.8, "violations"), (1.01, "seen"), (1.2, "occluded")):
        model = np.column_stack([xy * z, np.full(50, z)])  # the same viewing directions
        out = free_space_check(wall, model, n)
        assert out[key] == 50 and sum(out[k] for k in ("violations", "seen", "occluded",
                                                         "unknown")) == 50, (z, out)
    assert free_space_check(wall, np.column_stack([xy * 0.8, np.full(50, 0.8)]), n)[
        "fraction"] == 1.0
    off = np.column_stack([xy + 2.0, np.full(50, 1.0)])  # outside the view
    assert free_space_check(wall, off, n)["unknown"] == 50
    back = free_space_check(wall, np.column_stack([xy * 0.8, np.full(50, 0.8)]), -n)
    assert back["unknown"] == 0 and back["violations"] == 0  # facing away: not counted
    near = free_space_check(wall, np.column_stack([xy * 0.1, np.full(50, 0.1)]), n)
    assert near["violations"] == 0  # nearer than the sensor's minimum range: not counted


def test_joint_state_from_another_moment_seen_through_the_forearm():
    """Seed 2008: the other moment's theta1 differs by 94 deg (the base repeats every 90)
    and theta2 by 2 deg, so base, shoulder and upper arm all fit (reported ok, 94 deg off,
    before the free-space check); the forearm and wrists stand where the camera sees the
    table."""
    from lrbo_lib.evaluation.faults import FAULTS, fault_set

    case = next(c for c in fault_set(["eye-to-hand"], [2008], ["joints_other_moment"])
                if c.name == "joints_other_moment")
    r = calibrate_capture(case.capture)
    assert not r.ok
    assert "sees through" in r.quality["reason"], r.quality["reason"]
    assert r.quality["free_space_fraction"] > 0.5
    assert "joints_other_moment" in FAULTS


def test_gate_standing():
    from lrbo_lib.config import GateConfig
    from lrbo_lib.quality import gate_standing

    g = GateConfig()
    assert gate_standing(1.0, 0.002, g) == ""
    assert gate_standing(-0.0, -0.009, g) == ""
    assert "leans 3.0 deg" in gate_standing(3.0, 0.0, g)
    assert "height offset 15 mm" in gate_standing(0.5, 0.015, g)
    assert "height offset -15 mm" in gate_standing(0.5, -0.015, g)


def test_unorganised_clean_capture_is_checked_against_the_mirror_image():
    # seed 1000 (0.87 m): 1001 (1.09 m) sits at the predicted-error limit since the offset
    # left out counts in it there too, which is not what this test is about
    cap = simulate_capture("ur5e", "eye-to-hand", 1000).capture
    order = np.random.default_rng(0).permutation(len(cap.points_cam))
    r = calibrate_capture(Capture(**{**cap.__dict__, "points_cam": cap.points_cam[order]}))
    assert r.ok, r.quality["reason"]
    assert r.quality["pixel_order_reversed"] is None
    assert r.quality["mirror_score"] < 0.5 * r.quality["model_score"]


def test_clean_captures_pass_the_consistency_gates():
    # eye-to-hand 1001 (1.09 m) is now flagged by its predicted error alone (the left-out
    # offset's move counts in it): 1000 (0.87 m) instead
    for mode, seed in (("eye-to-hand", 1000), ("eye-to-hand", 1005), ("eye-in-hand", 1001)):
        r = calibrate_capture(simulate_capture("ur5e", mode, seed).capture)
        assert r.ok, r.quality["reason"]
        q = r.quality
        assert q["mirror_score"] < 0.5 * q["model_score"]
        assert q["arm_rotation_deg"] < 2.0 and q["pixel_order_reversed"] < 0.1
        assert q["standing_tilt_deg"] < 1.5 and abs(q["standing_offset_mm"]) < 5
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
    (1.0077, -0.0053, 0.76, "cancel"),  # a clean capture: 4.8 and 3.3 floored sigma
    (1.0105, -0.0092, 0.65, "apply"),   # a real 1% / -9 mm camera near: 9 and 8 sigma
    (1.041, -0.0112, 1.01, "offset not clear"),  # 4.0 floored sigma: a 3% scale, mis-split
    (1.0, 0.009, 1.01, "offset not clear"),  # 9 mm at 1 m: 3.2 floored sigma
    (1.0, 0.015, 0.7, "apply"),  # 15 mm at 0.7 m: 11 floored sigma
    (1.08, 0.0, 0.8, "implausible"),
])
def test_depth_model_verdict(scale, offset_m, range_m, verdict):
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.quality import depth_model_verdict

    got, reason = depth_model_verdict(scale, 0.0005, offset_m, 0.0005, range_m,
                                      RegistrationConfig())
    assert got.startswith(verdict) if verdict != "cancel" else "cancel" in got
    assert bool(reason) == (verdict in ("cancel", "implausible", "offset not clear"))
    _assert_named_verdict(got, verdict)


def _assert_named_verdict(got, verdict):
    """The verdicts callers act on are the named constants (the held-model check passes on
    WITHIN_VERDICTS: a reworded verdict must not turn every held model into a flag)."""
    from lrbo_lib import quality

    assert (got in quality.WITHIN_VERDICTS) == (verdict == "within")
    assert (got == quality.APPLY) == (verdict == "apply")
    assert (got == quality.IMPLAUSIBLE) == (verdict == "implausible")


def test_small_depth_scale_error_is_corrected_near():
    """Issue 13's bar: a 0.5% depth-scale error, estimation on: X within 1 mm (eye-in-hand,
    base at about 0.65 m; simulated)."""
    cap = _sim("eye-in-hand", 0, depth_scale=1.005)
    r = calibrate_capture(cap)
    assert r.quality["depth_correction"].startswith("applied")
    assert r.error["translation_mm"] < 1.0 and r.error["rotation_deg"] < 0.1


def test_ambiguous_depth_model_is_flagged_not_applied():
    """A clean far eye-to-hand capture whose fit once traded scale against offset (1.0083 /
    -8.7 mm at 1.02 m): applying it gave 8.6 mm, reported ok. The verdict for that model is
    tested above; here, whatever the fit finds on this capture, no correction is applied
    and the answer is right (trusted, or flagged as ambiguous)."""
    cap = _sim("eye-to-hand", 26)
    r = calibrate_capture(cap)
    assert not r.quality["depth_correction"].startswith("applied")
    assert r.error["translation_mm"] < 2.0
    assert r.ok or "ambiguous depth model" in r.quality["reason"]


@pytest.mark.parametrize("scale, range_m, verdict", [
    (1.0008, 0.6, "within"),   # noise: floor 0.1%
    (1.0015, 0.6, "apply"),
    (1.0015, 1.01, "within"),  # floor 0.17% at 1.01 m
    (1.005, 0.95, "apply"),    # 0.5% at 0.95 m: floor 0.16%
    (1.005, 1.01, "too far"),  # beyond 1 m a correction is flagged, not applied
    (0.9965, 1.15, "too far"),
    (1.0015, 1.12, "within"),  # ... but noise there is not flagged
    (1.07, 0.8, "implausible"),
])
def test_scale_only_verdict(scale, range_m, verdict):
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.quality import depth_model_verdict

    got, reason = depth_model_verdict(scale, 0.0002, 0.0, 0.0, range_m, RegistrationConfig(),
                                      scale_only=True)
    assert got.startswith(verdict)
    assert bool(reason) == (verdict in ("implausible", "too far"))
    _assert_named_verdict(got, verdict)
    if verdict == "too far":
        assert "capture closer" in reason and f"{range_m:.2f} m" in reason


@pytest.mark.parametrize("offset_mm, range_m, significant", [
    (4.0, 0.86, False), (7.0, 1.01, False), (-7.3, 1.12, False),   # scale faults' offsets
    (11.7, 1.01, True), (-12.0, 0.9, True), (3.0, 0.6, True),
])
def test_offset_model_selection(offset_mm, range_m, significant):
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.quality import offset_is_significant

    assert offset_is_significant(offset_mm / 1e3, 0.0005, range_m,
                                 RegistrationConfig()) is significant


def test_half_percent_scale_error_at_one_metre_is_estimated_and_flagged():
    """Eye-to-hand, base about 1.03 m away, 0.5% scale error: the two-parameter fit left it
    uncorrected (7.3 mm reported ok, simulated). The scale-only refit estimates it, but
    beyond 1 m one capture's correction is not trusted (elsewhere it left answers 5-6.5 mm
    off with a predicted 2 mm): flagged, with the estimate reported; given as known, the
    estimate corrects the capture."""
    cap = _sim("eye-to-hand", 3107, depth_scale=0.995)
    r = calibrate_capture(cap)
    q = r.quality
    assert q["depth_model_fitted"].startswith("scale (offset not significant")
    assert q["depth_correction"].startswith("not applied (too far")
    assert not r.ok and "capture closer" in q["reason"]
    assert abs(q["depth_scale"] - 0.995) < 0.002
    fixed = calibrate_capture(cap, CalibrationConfig().replace(depth_scale="fixed"))
    assert fixed.error["translation_mm"] > 4.0
    known = calibrate_capture(cap, CalibrationConfig().replace(depth_scale=q["depth_scale"]))
    assert known.error["translation_mm"] < 3.0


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


@pytest.mark.parametrize("yaw_deg", [0.0, 2.0, -3.5])
def test_base_link_yaw_recovers_a_turn_of_the_link_alone(yaw_deg):
    """The fine base-link yaw on the link's own surface turned by a known angle (0.5 mm
    noise along the normals, a 2 mm shift): the turn back within 0.1 deg, a finite sigma;
    too few points give NaN, never a number."""
    from lrbo_lib.consistency import base_link_yaw
    from lrbo_lib.robots import get_robot, link_part
    from lrbo_lib.transforms import rotation_z, transform_points

    P, N, tree = link_part(get_robot("ur5e"), "base")
    rng = np.random.default_rng(0)
    keep = rng.random(len(P)) < 0.5
    pts = P[keep] + N[keep] * rng.normal(0.0, 0.0005, (keep.sum(), 1)) + [0.002, -0.001, 0.0]
    # the scan is the link turned by +yaw: the model must turn by +yaw to fit it
    scan = transform_points(rotation_z(np.radians(yaw_deg)), pts)
    got, sigma = base_link_yaw(scan, P, N, tree, starts_deg=(0.0, round(yaw_deg / 2) * 2))
    assert abs(got - yaw_deg) < 0.1 and 0 < sigma < 0.1
    assert all(np.isnan(base_link_yaw(scan[:50], P, N, tree)))


@pytest.mark.parametrize("offset_deg", [3.0, -5.0])
def test_theta1_a_few_degrees_off_is_flagged_by_the_base_link(offset_deg):
    """θ1 a few degrees off (tcp_pose consistent): the shoulder and arm carry the whole
    model along, X is 30-70 mm off, and only the base link's own features see it. Before
    the fine yaw this was reported ok on 7 of 8 simulated seeds."""
    from lrbo_lib.evaluation.faults import joint_offset

    cap = _sim("eye-to-hand", 2003)
    r = calibrate_capture(joint_offset(cap, None, joint=0, offset_deg=offset_deg))
    assert r.error["translation_mm"] > 20  # the fault makes X wrong ...
    assert not r.ok and "θ1 in joints_rad does not belong" in r.quality["reason"]  # flagged
    assert abs(r.quality["base_yaw_fine_deg"] - offset_deg) < 1.0
    clean = calibrate_capture(cap)
    assert "base link alone" not in clean.quality["reason"]
    assert abs(clean.quality["base_yaw_fine_deg"]) < 1.0


def test_theta1_under_the_base_links_resolution_passes_and_the_report_says_how_far():
    """The base link's fine yaw sees θ1 only to its limit (1.2 deg, or 4.5 sigma). θ1 off by
    1 deg passes every gate and turns X by as much: the report says how finely θ1 was
    checked and how far an error just under that would move the camera, and the true
    error stays within it (simulated)."""
    from lrbo_lib.config import GateConfig
    from lrbo_lib.evaluation.faults import joint_offset
    from lrbo_lib.quality import theta1_resolution

    cap = _sim("eye-to-hand", 2003)
    clean = calibrate_capture(cap)
    q = clean.quality
    sig = q["base_yaw_sigma_deg"]
    g = GateConfig()
    assert q["theta1_checked_to_deg"] == pytest.approx(
        max(g.max_base_yaw_fine_deg, g.base_yaw_sigmas * sig), abs=0.01)
    lever_mm = 1000 * np.hypot(*clean.X[:2, 3])
    assert q["theta1_unseen_move_mm"] == pytest.approx(
        np.radians(q["theta1_checked_to_deg"]) * lever_mm, rel=0.01)
    bad = calibrate_capture(joint_offset(cap, None, joint=0, offset_deg=1.0))
    assert bad.ok, bad.quality["reason"]  # the blind spot: under the limit, trusted ...
    assert bad.error["translation_mm"] > 5.0  # ... and wrong by more than 5 mm,
    assert bad.error["translation_mm"] < bad.quality["theta1_unseen_move_mm"]  # as said
    parts = {"base_yaw_sigma_deg": 0.2}
    assert theta1_resolution(parts, clean.X, GateConfig(), "eye-in-hand") == {}
    hidden = theta1_resolution({"base_yaw_sigma_deg": float("nan")}, clean.X, GateConfig(),
                               "eye-to-hand")
    assert hidden == {"theta1_checked_to_deg": None, "theta1_unseen_move_mm": None}


def test_theta1_one_and_a_half_degrees_off_is_flagged_by_the_fine_yaw_floor():
    """θ1 off by 1.5 deg (tcp_pose consistent) moves X 16 mm on this seed. The base link's
    fine yaw reads it (+1.3 deg, 1 sigma 0.08), which the floor of 1.5 deg let through, as on
    9 of 20 default-cell seeds; the floor of 1.2 deg (stop 36) flags it, and the reason
    names θ1 (simulated)."""
    from lrbo_lib.config import CalibrationConfig, GateConfig
    from lrbo_lib.evaluation.faults import joint_offset

    bad = joint_offset(_sim("eye-to-hand", 2003), None, joint=0, offset_deg=1.5)
    r = calibrate_capture(bad)
    assert r.error["translation_mm"] > 10.0  # wrong ...
    assert not r.ok and "joint-1 zero is off" in r.quality["reason"]  # ... and flagged
    assert GateConfig().max_base_yaw_fine_deg < abs(r.quality["base_yaw_fine_deg"]) < 1.5
    old = CalibrationConfig().replace(max_base_yaw_fine_deg=1.5)
    assert calibrate_capture(bad, old).ok  # the floor before: trusted and wrong


def test_theta1_a_few_degrees_off_eye_in_hand_leaves_x_right_and_trusted():
    """Eye-in-hand, θ1 off by 3 deg with a consistent tcp_pose turns the flange pose and the
    fitted base together: X is right, so the base link's fine yaw (which sees the 3 deg) is
    reported but does not flag it."""
    from lrbo_lib.robots import get_robot
    from lrbo_lib.transforms import ur_pose_from_transform

    cap = _sim("eye-in-hand", 1004)
    q = cap.joints_rad.copy()
    q[0] += np.radians(3.0)
    bad = Capture(**{**cap.__dict__, "joints_rad": q,
                     "tcp_pose": ur_pose_from_transform(get_robot(cap.robot).fk(q))})
    r = calibrate_capture(bad)
    assert r.error["translation_mm"] < 2.0 and r.error["rotation_deg"] < 0.2
    assert r.ok, r.quality["reason"]
    assert abs(r.quality["base_yaw_fine_deg"] - 3.0) < 1.0


def _cell_b_camera():
    from lrbo_lib.sim.cell import CameraModel

    return CameraModel(width=424, height=240, hfov_deg=87.0, vfov_deg=58.0)


def _cell_b(mode, seed):
    """A capture of the second simulated cell of benchmarks/faults.py (a 424 x 240 camera
    with an 87 x 58 degree view, 1.5x the depth noise)."""
    return simulate_capture("ur5e", mode, seed, noise=NoiseModel().scaled(1.5),
                            camera=_cell_b_camera()).capture


def test_an_ambiguous_depth_model_is_flagged_saying_how_much_it_matters():
    """Clean, eye-to-hand (second cell), with the nearest-sample fit: it trades scale
    against offset (about 1.007 / -5..-8 mm, its noise bias), which one capture cannot
    split. Flagged, not applied, and the reason says how far applying it would move X. At
    0.76 m that is about 1.5 mm, at 0.98 m about 5 mm. A small move does not clear the
    flag: on the fault sets small moves came with wrong answers as often as right ones (a
    θ1 +90° capture moved 1.2 mm). The ray fit (the default) finds no depth model there
    (1.0003 and 0.9989, offsets not significant): nothing to apply, no ambiguity. The
    forearm is left out of both fits (as before it joined): its points span other depths
    than the base's, and with them the nearest-sample fit tells scale from offset here."""
    nearest = CalibrationConfig().replace(depth_association="nearest", fit_forearm=False)
    for seed, low, high in ((3004, 0.5, 3.0), (3009, 3.0, 8.0)):
        r = calibrate_capture(_cell_b("eye-to-hand", seed), nearest)
        q = r.quality
        assert q["depth_correction"].startswith("not applied (scale and offset cancel")
        assert not r.ok and "ambiguous depth model" in q["reason"]
        assert "applying it would move X by" in q["reason"]
        assert low < q["depth_correction_shift"]["translation_mm"] < high
        assert r.error["translation_mm"] < 2.0  # the answer itself is right
        r = calibrate_capture(_cell_b("eye-to-hand", seed), nearest.replace(
            depth_association="ray"))
        assert r.quality["depth_correction"].startswith("not applied (within its uncertainty")
        assert abs(r.quality["depth_scale"] - 1.0) < 0.002
        assert "ambiguous" not in r.quality["reason"] and r.error["translation_mm"] < 2.0


def test_an_applied_correction_says_how_far_it_moved_x():
    cap = _sim("eye-to-hand", 1002, depth_scale=1.03)
    q = calibrate_capture(cap).quality
    assert q["depth_correction"].startswith("applied") and "X moved" in q["depth_correction"]
    assert q["depth_correction_shift"]["translation_mm"] > 10.0  # 3% of the ~0.9 m range


def _not_wrong_and_ok(result):
    """Flagged, or right: within 1 deg / 5 mm of the simulated truth."""
    if result.ok:
        assert result.error["rotation_deg"] <= 1.0 and result.error["translation_mm"] <= 5.0


def test_a_weak_correction_counts_its_move_in_the_predicted_error():
    """A camera with a 1% scale and a -9 mm offset (they nearly cancel at 0.9 m), second
    simulated cell, base at 0.98 m: the offset is not significant, the scale alone is
    refitted and applied at 1.0x its threshold. It moved X 2.6 mm the wrong way (6.7 mm
    off, 2.9 mm predicted: reported ok before). A decision that weak may be the mistake,
    so its move joins the predicted error, which the gate then refuses. (The nearest-sample
    fit; the ray fit, the default, finds a scale of 1.0011 there, within its uncertainty,
    applies nothing, and is 4.5 mm off, right.)"""
    from lrbo_lib.evaluation.faults import FAULTS

    source = simulate_capture("ur5e", "eye-to-hand", 3009, noise=NoiseModel().scaled(1.5),
                              camera=_cell_b_camera())
    rng = np.random.default_rng([3009, list(FAULTS).index("depth_scale_1.01_offset_-9mm")])
    cap = FAULTS["depth_scale_1.01_offset_-9mm"][0](source, rng)
    nearest = CalibrationConfig().replace(depth_association="nearest")
    _not_wrong_and_ok(calibrate_capture(cap, nearest))  # the forearm in the fit (default)
    # the mechanism, on the fit as found (without the forearm, whose points at other depths
    # keep the scale within its uncertainty here)
    r = calibrate_capture(cap, nearest.replace(fit_forearm=False))
    q = r.quality
    assert r.error["translation_mm"] > 5.0  # the answer is wrong ...
    assert not r.ok and "predicted error of X too large" in q["reason"]  # ... and flagged
    assert "a weak correction" in q["depth_correction"]
    doubt = q["depth_correction_doubt"]["translation_mm"]
    cov_only = q["uncertainty"]["sigma_translation_mm"]
    assert doubt > 1.5 and q["predicted_error"]["translation_mm"] > np.linalg.norm(cov_only)


def test_leaving_a_small_offset_out_counts_in_the_predicted_error():
    """A third simulated cell (640 x 400, 70 x 45 degrees, 2x the depth noise), a camera
    with a 1% scale and a -9 mm offset, base at 0.76 m. The two-parameter fit finds -5.3 mm,
    not significant, so the scale alone (1.0030) is applied: X 8.3 mm off with a predicted
    2.5 mm, reported ok before. The two-parameter pose is 2.4 mm away from the scale-only
    one; that move joins the predicted error (3.4 mm), and the gate refuses it."""
    from lrbo_lib.evaluation.faults import FAULTS
    from lrbo_lib.sim.cell import CameraModel

    source = simulate_capture("ur5e", "eye-to-hand", 4005, noise=NoiseModel().scaled(2.0),
                              camera=CameraModel(width=640, height=400, hfov_deg=70.0,
                                                 vfov_deg=45.0))
    rng = np.random.default_rng([4005, list(FAULTS).index("depth_scale_1.01_offset_-9mm")])
    cap = FAULTS["depth_scale_1.01_offset_-9mm"][0](source, rng)
    _not_wrong_and_ok(calibrate_capture(cap))  # the forearm in the fit (default): 4.7 mm
    r = calibrate_capture(cap, CalibrationConfig().replace(fit_forearm=False))  # as found
    q = r.quality
    assert r.error["translation_mm"] > 5.0  # wrong ...
    assert not r.ok and "predicted error of X too large" in q["reason"]  # ... and flagged
    assert "leaving the offset out moved X" in q["depth_correction"]
    sel = q["depth_selection_shift"]["translation_mm"]
    assert q["depth_correction_doubt"]["translation_mm"] == pytest.approx(sel, abs=1e-3)
    assert q["predicted_error"]["translation_mm"] > max(3.0, sel)


def test_a_base_too_hidden_to_check_theta1_is_flagged():
    """A fourth simulated cell (848 x 480, 87 x 58 degrees, 1.25x the depth noise),
    eye-to-hand seed 5000: 40% of the base in view, too little for the base link's own yaw.
    θ1 +10° (joints and tcp_pose from another moment) was reported ok 106 mm off: nothing
    checked θ1. Now the result is flagged, and only trusting the joint state explicitly
    passes it."""
    from lrbo_lib.evaluation.faults import FAULTS
    from lrbo_lib.sim.cell import CameraModel

    source = simulate_capture("ur5e", "eye-to-hand", 5000, noise=NoiseModel().scaled(1.25),
                              camera=CameraModel(width=848, height=480, hfov_deg=87.0,
                                                 vfov_deg=58.0))
    rng = np.random.default_rng([5000, list(FAULTS).index("theta1_+10deg")])
    bad = FAULTS["theta1_+10deg"][0](source, rng)
    r = calibrate_capture(bad)
    assert r.error["translation_mm"] > 50.0
    assert not r.ok and "too hidden for its own yaw" in r.quality["reason"]
    assert r.quality["base_yaw_fine_deg"] is None
    trusting = calibrate_capture(bad, CalibrationConfig().replace(require_base_yaw_check=False))
    assert trusting.ok  # what the gate catches: with it off the wrong X passes


def test_depth_model_margin_and_the_doubt_it_adds():
    from lrbo_lib.config import RegistrationConfig
    from lrbo_lib.depth_correction import with_correction_doubt
    from lrbo_lib.quality import depth_model_margin

    rc = RegistrationConfig()
    # scale only: threshold max(sigma, 0.1% x range / 0.6 m) = 0.2% at 1.2 m
    assert depth_model_margin(1.003, 0.0005, 0.0, 0.0, 1.2, rc, scale_only=True) == \
        pytest.approx(1.5)
    assert depth_model_margin(0.996, 0.004, 0.0, 0.0, 0.6, rc, scale_only=True) == \
        pytest.approx(1.0)
    # scale and offset: the larger of |s - 1| / 2 sigma and |o| / 2 sigma (floored)
    assert depth_model_margin(1.0, 0.0001, 0.006, 0.0001, 0.6, rc) == pytest.approx(3.0)
    pred = {"rotation_deg": 0.3, "translation_mm": 3.0}
    assert with_correction_doubt(pred, {}) == pred
    got = with_correction_doubt(pred, {"depth_correction_doubt": {"rotation_deg": 0.4,
                                                                  "translation_mm": 4.0}})
    assert got == pytest.approx({"rotation_deg": 0.5, "translation_mm": 5.0})


@pytest.mark.parametrize("mode,seed", [("eye-in-hand", 1000), ("eye-to-hand", 1002)])
def test_a_near_camera_with_both_scale_and_offset_is_corrected(mode, seed):
    """A camera with a 1% scale and a -9 mm offset, base at about 0.6-0.7 m: the two nearly
    cancel at the base's depth, but near the base tells them apart (5-12 floored sigma
    each on the simulated fault set), so the model is applied, not flagged as ambiguous
    (before: flagged with "capture closer" at 0.6 m). Uncorrected, X is 5-8 mm off."""
    cap = _sim(mode, seed, depth_scale=1.01, depth_offset_m=-0.009)
    r = calibrate_capture(cap)
    q = r.quality
    assert q["depth_correction"].startswith("applied"), q["depth_correction"]
    assert abs(q["depth_scale"] - 1.01) < 0.002 and abs(q["depth_offset_mm"] + 9.0) < 2.0
    assert r.ok and r.error["translation_mm"] < 1.5 and r.error["rotation_deg"] < 0.15
    fixed = calibrate_capture(cap, CalibrationConfig().replace(depth_scale="fixed"))
    assert fixed.error["translation_mm"] > 4.0  # the fault is real
