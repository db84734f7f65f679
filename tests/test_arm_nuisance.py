"""A real arm against the nominal model (SIMULATED): link placements off by a calibration's
worth, a tool cable along the arm, and the predicted error's term for the links."""

import dataclasses

import numpy as np
import pytest

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.arm_nuisance import kinematic_deltas, with_kinematic_deltas
from lrbo_lib.sim.cell import simulate_capture


def _perturbed(seed, scale=1.0):
    robot = get_robot("ur5e")
    return with_kinematic_deltas(robot, kinematic_deltas(
        robot, np.random.default_rng([seed, 0xD17A]), scale=scale))


def test_kinematic_deltas_move_the_meshes_not_the_dh():
    robot = get_robot("ur5e")
    q = np.array([0.3, -1.2, 1.0, -0.5, 0.4, 0.1])
    zero = with_kinematic_deltas(robot, kinematic_deltas(robot, np.random.default_rng(0),
                                                         scale=0.0))
    for name, T in robot.link_transforms(q).items():  # zero deltas: the nominal chain
        np.testing.assert_allclose(zero.link_transforms(q)[name], T, atol=1e-12)
    moved = _perturbed(3)
    assert moved.name == robot.name
    np.testing.assert_allclose(moved.fk(q), robot.fk(q), atol=1e-12)
    Ts, Tm = robot.link_transforms(q), moved.link_transforms(q)
    np.testing.assert_allclose(Tm["base"], Ts["base"], atol=1e-12)
    d = [np.linalg.norm(Tm[k][:3, 3] - Ts[k][:3, 3]) for k in ("upper_arm_link", "wrist_3_link")]
    assert 1e-5 < d[0] < 0.005 and d[1] > d[0] * 0.5  # carried down the chain
    again = _perturbed(3)
    np.testing.assert_array_equal(again.link_transforms(q)["forearm_link"], Tm["forearm_link"])
    with pytest.raises(ValueError, match="scale"):
        kinematic_deltas(robot, np.random.default_rng(0), scale=-1.0)


def test_the_cable_lies_on_the_arm_and_leaves_the_rest_of_the_capture_alone():
    a = simulate_capture("ur5e", "eye-to-hand", 1001)
    b = simulate_capture("ur5e", "eye-to-hand", 1001, cable=True)
    np.testing.assert_array_equal(a.T_base_cam, b.T_base_cam)
    np.testing.assert_array_equal(a.capture.joints_rad, b.capture.joints_rad)
    assert b.capture.meta["cable"] is True and "cable" not in a.capture.meta
    assert "cable" in b.scene.names
    i = b.scene.names.index("cable")
    V = b.scene.vertices[i]
    from scipy.spatial import cKDTree

    from lrbo_lib.robots import posed_link_cloud

    arm, _ = posed_link_cloud(get_robot("ur5e"), b.capture.joints_rad,
                              ["upper_arm_link", "forearm_link"], spacing_m=0.004)
    d, _ = cKDTree(arm).query(V)
    assert np.median(d) < 0.02  # strapped along the links, not floating away


def test_nominal_simulated_arm_keeps_the_kinematic_term_out_of_the_gate():
    cap = simulate_capture("ur5e", "eye-to-hand", 1001).capture
    r = calibrate_capture(cap)
    k = r.quality["predicted_error_kinematic"]
    assert r.quality["kinematic_in_gate"] is False
    assert k["translation_mm"] > 0.3 and k["rotation_deg"] > 0.01  # reported all the same
    forced = calibrate_capture(cap, CalibrationConfig().replace(gate_kinematic=True))
    assert forced.quality["kinematic_in_gate"] is True
    p0, p1 = r.quality["predicted_error"], forced.quality["predicted_error"]
    assert p1["translation_mm"] == pytest.approx(np.hypot(p0["translation_mm"],
                                                          k["translation_mm"]), rel=1e-3)
    # the reported covariance carries the links' term exactly where the gate does
    u0, u1 = r.quality["uncertainty"], forced.quality["uncertainty"]
    assert "links_included" not in u0 and u1["links_included"] is True
    assert "links' placement" in u1["method"] and "links' placement" not in u0["method"]
    s0, s1 = (np.linalg.norm(u["sigma_translation_mm"]) for u in (u0, u1))
    assert s1 > s0 and s1 ** 2 == pytest.approx(s0 ** 2 + k["translation_mm"] ** 2, rel=0.02)
    doubt = r.quality.get("depth_correction_doubt")  # a size without a direction: named
    assert ("not_included" in u0) == bool(doubt)
    if doubt:
        assert u0["not_included"]["depth_correction_doubt"] == doubt
    # a real capture (no simulated flag) has real links: in the gate
    real = dataclasses.replace(cap, meta={k: v for k, v in cap.meta.items()
                                          if k != "simulated"})
    assert calibrate_capture(real).quality["kinematic_in_gate"] is True


@pytest.mark.parametrize("mode,seed", [("eye-to-hand", 1001), ("eye-to-hand", 1005),
                                       ("eye-in-hand", 1000)])
def test_links_off_nominal_are_flagged_or_within_twice_the_predicted_error(mode, seed):
    """Base-frame links placed off nominal by UR-like deltas moved X by 3-4 mm where the
    fit alone predicted under 1.2 mm (seeds 1001, 1005: 3.96 / 3.19 mm, predicted 0.95 /
    0.80). With the links' term in the gate the answer is flagged or the prediction holds."""
    cap = simulate_capture(_perturbed(seed), mode, seed).capture
    assert cap.meta["kinematic_deltas"] is True
    r = calibrate_capture(cap)
    assert r.quality["kinematic_in_gate"] is True
    pred = r.quality["predicted_error"]
    fit_only = calibrate_capture(cap, CalibrationConfig().replace(gate_kinematic=False))
    assert pred["translation_mm"] > fit_only.quality["predicted_error"]["translation_mm"]
    if r.ok:
        assert r.error["translation_mm"] <= 2.0 * pred["translation_mm"]
        assert r.error["rotation_deg"] <= 2.0 * pred["rotation_deg"]
    elif "predicted error" in r.quality["reason"]:  # the reason names the links' share
        assert "links' placement against the nominal model" in r.quality["reason"]
    if (mode, seed) == ("eye-to-hand", 1001):  # 3.96 mm off: refused by its prediction
        assert not r.ok and "links' placement" in r.quality["reason"]


def test_kinematic_config_is_checked():
    with pytest.raises(ValueError, match="gate_kinematic"):
        CalibrationConfig().replace(gate_kinematic="yes")
    with pytest.raises(ValueError, match="kinematic_sigma_links"):
        CalibrationConfig().replace(kinematic_sigma_links=(0.3,))
    with pytest.raises(ValueError, match="kinematic_inflation"):
        CalibrationConfig().replace(kinematic_inflation=float("nan"))


def test_link_placement_covariance_scales_with_its_sigmas():
    from lrbo_lib.kinematic_doubt import link_placement_covariance
    from lrbo_lib.reference import reference_model

    cap = simulate_capture("ur5e", "eye-to-hand", 1002).capture
    cfg = CalibrationConfig()
    r = calibrate_capture(cap, cfg)
    ref = reference_model(cap, cfg)
    pts = cap.points_cam[r.roi_index]
    one = {"shoulder_link": (0.2, 0.02), "upper_arm_link": (0.3, 0.1)}
    C1 = link_placement_covariance(pts, r.T_cam_base, ref, one)
    C2 = link_placement_covariance(pts, r.T_cam_base, ref,
                                   {k: (2 * a, 2 * b) for k, (a, b) in one.items()})
    np.testing.assert_allclose(C2, 4 * C1, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(C1, C1.T, atol=1e-15)
    assert np.linalg.eigvalsh(C1).min() > -1e-15 and np.trace(C1) > 0
    np.testing.assert_array_equal(link_placement_covariance(pts, r.T_cam_base, ref, {}),
                                  np.zeros((6, 6)))  # exact links: no term
    C3 = link_placement_covariance(pts, r.T_cam_base, ref, one, inflation=1.5)
    np.testing.assert_allclose(C3, 2.25 * C1, rtol=1e-9, atol=1e-18)
