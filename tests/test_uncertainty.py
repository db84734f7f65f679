"""The 6-DoF uncertainty of X (lrbo_lib.uncertainty; all data SIMULATED or synthetic)."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import uncertainty as U
from lrbo_lib.transforms import make_transform, random_transform


def _random_spd(rng, scale_r=1e-3, scale_t=1e-3):
    A = rng.normal(size=(6, 6))
    C = A @ A.T + 6 * np.eye(6)
    D = np.diag([scale_r] * 3 + [scale_t] * 3)
    return D @ C @ D / 10


def _exp(xi):
    return make_transform(Rotation.from_rotvec(xi[:3]).as_matrix(), xi[3:])


@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_covariance_of_x_matches_monte_carlo_through_the_kinematics(mode):
    """A left update of T_base_cam drawn from C, carried through X = inv(F) T_base_cam: the
    sampled errors of X have the covariance the function reports (a wrong frame, a missing
    lever arm or a sign error in the rotation part would all show)."""
    rng = np.random.default_rng(3)
    C = _random_spd(rng)
    F = random_transform(rng, max_angle_rad=np.pi, max_translation_m=0.6)
    X_mount = make_transform(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), [0.01, 0.08, 0.05])
    T_base_cam = F @ X_mount if mode == "eye-in-hand" else \
        random_transform(rng, max_angle_rad=np.pi, max_translation_m=1.0)
    X = X_mount if mode == "eye-in-hand" else T_base_cam
    L = np.linalg.cholesky(C)
    E = []
    for _ in range(4000):
        xi = L @ rng.normal(size=6)
        Tp = _exp(xi) @ T_base_cam
        Xp = np.linalg.inv(F) @ Tp if mode == "eye-in-hand" else Tp
        E.append(U.error_vector(Xp, X))
    emp = np.cov(np.array(E), rowvar=False)
    pred = U.covariance_of_x(C, X, mode, F if mode == "eye-in-hand" else None)
    sd_e, sd_p = np.sqrt(np.diag(emp)), np.sqrt(np.diag(pred))
    np.testing.assert_allclose(sd_e[:3], sd_p[:3], rtol=0.08)  # rotation (rad)
    np.testing.assert_allclose(sd_e[3:], sd_p[3:], rtol=0.08)  # translation (m)
    corr = lambda M: M / np.outer(np.sqrt(np.diag(M)), np.sqrt(np.diag(M)))  # noqa: E731
    assert np.max(np.abs(corr(emp) - corr(pred))) < 0.08


def test_bootstrap_covariance_of_a_mean_shrinks_with_sqrt_n():
    """n transforms with 1 mm / 0.1 deg noise per component: the bootstrap 1-sigma of their
    robust mean is about sigma / sqrt(n)."""
    rng = np.random.default_rng(5)
    T0 = random_transform(rng)
    n, s_t, s_r = 20, 1e-3, np.radians(0.1)
    Ts = [make_transform(Rotation.from_rotvec(s_r * rng.normal(size=3)).as_matrix() @ T0[:3, :3],
                         T0[:3, 3] + s_t * rng.normal(size=3)) for _ in range(n)]
    s_rot, s_tr = U.sigmas(U.bootstrap_covariance(Ts, n_boot=120, seed=1))
    np.testing.assert_allclose(s_tr, 1000 * s_t / np.sqrt(n), rtol=0.35)
    np.testing.assert_allclose(s_rot, 0.1 / np.sqrt(n), rtol=0.35)


def test_coverage_of_draws_from_their_own_covariance_is_nominal():
    rng = np.random.default_rng(0)
    C = _random_spd(rng)
    L = np.linalg.cholesky(C)
    E = (L @ rng.normal(size=(6, 3000))).T
    cov = U.coverage(E, np.repeat(C[None], len(E), 0))
    assert abs(cov["all"] - 0.95) < 0.015 and abs(cov["joint"] - 0.95) < 0.015
    half = U.coverage(E, np.repeat(C[None] / 4, len(E), 0))  # over-confident by 2x
    assert half["all"] < 0.7


def test_bad_input_is_refused_with_a_clear_message():
    with pytest.raises(ValueError, match=r"\(6, 6\)"):
        U.covariance_of_x(np.eye(3), np.eye(4), "eye-to-hand")
    with pytest.raises(ValueError, match="mode"):
        U.covariance_of_x(np.eye(6), np.eye(4), "hand-in-eye")
    with pytest.raises(ValueError, match="T_base_flange"):
        U.covariance_of_x(np.eye(6), np.eye(4), "eye-in-hand")
    with pytest.raises(ValueError, match="at least 2"):
        U.bootstrap_covariance([np.eye(4)])
    with pytest.raises(ValueError, match="as many"):
        U.coverage(np.zeros((3, 6)), np.zeros((2, 6, 6)))
    assert np.all(np.isinf(U.single_shot_covariance(np.full((6, 6), np.inf), np.eye(4),
                                                    "eye-to-hand")))


def _without_doubt(q, key):
    """The predicted error ``q["predicted_error"][key]`` less the depth-model decision's
    doubt, which joins it in quadrature (lrbo_lib.depth_correction.with_correction_doubt)
    but not the covariance."""
    d = (q.get("depth_correction_doubt") or {}).get(key, 0.0)
    return float(np.sqrt(max(q["predicted_error"][key] ** 2 - d ** 2, 0.0)))


def test_calibration_reports_its_covariance_in_quality_and_json(eye_to_hand_sim):
    """A single shot: quality["uncertainty"] is a finite 6x6 covariance in the documented
    frame, JSON-safe, consistent with the older predicted_error (same fit) and the old keys
    are still there; several captures: a bootstrap of the robust mean."""
    from lrbo_lib.calibration import calibrate, calibrate_capture

    res = calibrate_capture(eye_to_hand_sim.capture)
    assert res.ok
    u = res.quality["uncertainty"]
    C = np.array(u["covariance"], dtype=float)
    assert C.shape == (6, 6) and np.all(np.isfinite(C)) and np.allclose(C, C.T)
    assert np.all(np.linalg.eigvalsh(C) > 0)
    assert u["method"].startswith("information matrix") and "base for eye-to-hand" in u["frame"]
    # sqrt(trace) of the un-inflated rotation block, before the depth-model doubt
    pe = {k: _without_doubt(res.quality, k) for k in ("rotation_deg", "translation_mm")}
    assert res.quality["predicted_error"]["translation_mm"] >= pe["translation_mm"]
    f = u["inflation"]
    assert np.degrees(np.sqrt(np.trace(C[:3, :3]))) == pytest.approx(f * pe["rotation_deg"],
                                                                     rel=0.01)
    assert 1000 * np.sqrt(np.trace(C[3:, 3:])) == pytest.approx(f * pe["translation_mm"],
                                                                rel=0.01)
    doc = json.loads(json.dumps(res.to_dict()))
    for key in ("mode", "T_base_cam", "T_cam_base", "quality", "timing_s", "config",
                "error_vs_ground_truth"):
        assert key in doc
    assert len(doc["quality"]["uncertainty"]["sigma_translation_mm"]) == 3
    # the same capture twice (the same rig) gives a combined result with a bootstrap spread
    two = calibrate([eye_to_hand_sim.capture, eye_to_hand_sim.capture])
    assert two.quality["uncertainty"]["method"].startswith("bootstrap")
    assert np.allclose(np.array(two.quality["uncertainty"]["covariance"]), 0, atol=1e-12)


def test_fixed_depth_scale_still_reports_a_covariance(eye_to_hand_sim):
    """With depth_scale fixed the depth fit still runs (it checks the held model), and the
    covariance is its own, as with auto; the point-to-plane one is the API's fallback when
    no fit covariance is given."""
    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.config import CalibrationConfig

    res = calibrate_capture(eye_to_hand_sim.capture,
                            CalibrationConfig().replace(depth_scale="fixed"))
    u = res.quality["uncertainty"]
    C = np.array(u["covariance"], dtype=float)
    assert "depth fit" in u["method"] and np.all(np.isfinite(C))
    assert 0.005 < max(u["sigma_translation_mm"]) < 5.0
    assert res.quality["depth_check"].startswith("consistent")


def test_without_a_fit_covariance_the_point_to_plane_one_is_used(reference_model,
                                                                 render_reference):
    _, model, normals = reference_model
    P, T = render_reference(30.0, 40.0, seed=0)
    u = U.single_shot_uncertainty(None, np.linalg.inv(T), "eye-to-hand", points_cam=P,
                                  model_base=model, normals_base=normals, T_cam_base=T)
    assert "point-to-plane" in u["method"] and u["inflation"] == 1.0
    assert 0.001 < max(u["sigma_translation_mm"]) < 5.0


def test_reported_one_sigma_is_honest_over_seeded_runs():
    """The empirical coverage of the single-shot 95% intervals over seeded simulated
    eye-in-hand clouds (the six configurations x three camera mounts x one noise draw,
    study seed 11; the inflation factor was measured on other captures, see
    COVARIANCE_INFLATION) lies in 85-99%: the covariance is neither over- nor
    under-confident; and the test can tell: the same errors against sigmas 2x too small or
    2x too large fall outside that band."""
    from lrbo_lib.study import StudyConfig, make_tasks, run_tasks
    from lrbo_lib.study_tables import study_coverage

    cfg = StudyConfig(n_groups=3, n_clouds=1, seeds=(11,))
    records = run_tasks(make_tasks(cfg))
    cov = study_coverage(records)
    assert cov["n"] >= 15
    assert 0.85 <= cov["all"] <= 0.99, cov
    use = [r for r in records if r["ok"]]
    E = [r["error_vector"] for r in use]
    C = np.array([r["covariance"] for r in use])
    assert U.coverage(E, C / 4)["all"] < 0.85 and U.coverage(E, C * 4)["all"] > 0.99


def test_tukey_sandwich_matches_the_spread_when_the_window_truncates():
    """The depth fit's covariance (an M-estimator sandwich) against Monte Carlo: a Tukey
    location estimate with the window at 1 sigma of the noise. The sandwich follows the
    estimator's real spread; the older ``var(r) (J^T W J)^-1`` (residuals inside the window
    taken for the noise) under-states it, and the test tells the two apart."""
    from lrbo_lib.registration.depth import tukey_sandwich_covariance

    rng = np.random.default_rng(4)
    n, sigma, c = 1500, 1.0, 1.0
    J = np.ones((n, 1))
    est, sand, old = [], [], []
    for _ in range(300):
        y = rng.normal(0.0, sigma, n)
        theta = float(np.median(y))
        for _ in range(40):  # IRLS to the Tukey M-estimate
            r = y - theta
            w = (1.0 - np.minimum((r / c) ** 2, 1.0)) ** 2
            theta += float((w * r).sum() / w.sum())
        r = y - theta
        w = (1.0 - np.minimum((r / c) ** 2, 1.0)) ** 2
        est.append(theta)
        sand.append(tukey_sandwich_covariance(J, r, c)[0, 0])
        old.append(float((w * r ** 2).sum() / (w.sum() - 1)) / w.sum())
    empirical = np.var(est)
    assert np.median(sand) == pytest.approx(empirical, rel=0.25)
    assert np.median(old) < 0.6 * empirical  # what the depth fit used before
    # a wide window: both agree with the classical sigma^2 / n
    r = rng.normal(0.0, sigma, n)
    assert tukey_sandwich_covariance(J, r, 20 * sigma)[0, 0] == pytest.approx(
        sigma ** 2 / n, rel=0.15)


def test_fixed_depth_scale_is_gated_on_its_predicted_error(eye_to_hand_sim):
    """With the depth model known (``depth_scale`` fixed or a number) no depth fit runs;
    the predicted error still comes (from the point-to-plane sandwich at the final pose)
    and its gate still applies."""
    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.config import CalibrationConfig

    cfg = CalibrationConfig().replace(depth_scale="fixed")
    res = calibrate_capture(eye_to_hand_sim.capture, cfg)
    pe = res.quality["predicted_error"]
    assert 0.05 < pe["translation_mm"] < 5.0 and 0.001 < pe["rotation_deg"] < 0.5
    strict = calibrate_capture(eye_to_hand_sim.capture,
                               cfg.replace(max_predicted_translation_mm=0.01))
    assert not strict.ok and "predicted error of X too large" in strict.quality["reason"]


def test_tukey_sandwich_is_inf_when_the_window_is_far_too_narrow():
    """Residuals crowded at the window's edge (noise far wider than the window): the
    precision is unknown, so the covariance is inf (the gate flags), not a small number."""
    from lrbo_lib.registration.depth import tukey_sandwich_covariance

    rng = np.random.default_rng(1)
    J = rng.normal(size=(500, 6))
    r = rng.choice([-1.0, 1.0], 500) * rng.uniform(0.6, 0.99, 500)  # all beyond c / sqrt(5)
    assert np.all(np.isinf(tukey_sandwich_covariance(J, r, 1.0)))
    assert np.all(np.isfinite(tukey_sandwich_covariance(J, 0.1 * r, 1.0)))


def test_a_fused_cloud_is_predicted_as_one_shot(eye_to_hand_sim):
    """A cloud fused from n shots (``meta["n_clouds_fused"]``, written by capture sessions)
    has n-fold smaller residuals, but a real camera's low-frequency depth error does not
    average over shots: the fit covariance is put back at one shot's (x n). The same cloud
    with and without the count: the same X, the predicted error sqrt(n) larger, and the
    count recorded. A count that is not a number >= 1 is one shot."""
    from dataclasses import replace

    from lrbo_lib.calibration import calibrate_capture

    cap = eye_to_hand_sim.capture
    one = calibrate_capture(cap)
    four = calibrate_capture(replace(cap, meta={**cap.meta, "n_clouds_fused": 4}))
    assert np.allclose(one.X, four.X, atol=1e-12)
    assert four.quality.get("depth_correction_doubt") == one.quality.get("depth_correction_doubt")
    for k in ("rotation_deg", "translation_mm"):  # the doubt (a pose move) does not scale
        assert _without_doubt(four.quality, k) == pytest.approx(
            2.0 * _without_doubt(one.quality, k), rel=5e-3)
    u = four.quality["uncertainty"]
    assert u["n_shots_fused"] == 4 and "4 fused shots" in u["method"]
    assert "n_shots_fused" not in one.quality["uncertainty"]
    C = np.eye(6) * 1e-6
    assert np.allclose(U.fused_shot_covariance(C, {"n_clouds_fused": 25}), 25 * C)
    for bad in ({}, None, {"n_clouds_fused": "ten"}, {"n_clouds_fused": -3},
                {"n_clouds_fused": True}, {"n_clouds_fused": float("nan")}):
        assert np.array_equal(U.fused_shot_covariance(C, bad), C)
    assert U.fused_shot_covariance(None, {"n_clouds_fused": 4}) is None
    X = make_transform(np.eye(3), [0.5, 0.0, 0.5])
    for bad in ("ten", -3, None):  # the report reads the count as the covariance did
        assert "n_shots_fused" not in U.single_shot_uncertainty(C, X, "eye-to-hand",
                                                                n_shots=bad)


def test_a_fused_far_capture_is_not_trusted_on_its_shrunken_residuals():
    """Eye-to-hand at 1.09 m, 10 shots fused with one low-frequency depth field for all of
    them (``NoiseModel(correlated_seed=...)``: a structured-light camera's static wobble;
    SIMULATED). Fusing shrank the sandwich's predicted error about 3x while the error
    stayed (3.0 mm against 0.7 mm predicted); counted as one shot the prediction is honest
    again, and so is the low-frequency field term without the count."""
    from dataclasses import replace

    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.cameras import fuse_clouds
    from lrbo_lib.sim.cell import NoiseModel, render, simulate_capture

    sim = simulate_capture("ur5e", "eye-to-hand", 1035)
    noise = NoiseModel(correlated_seed=11035)
    shots = [render(sim.scene, sim.T_base_cam, None, noise,
                    np.random.default_rng([1035, k])).points_cam for k in range(10)]
    cap = replace(sim.capture, points_cam=fuse_clouds(shots),
                  meta={**sim.capture.meta, "n_clouds_fused": 10})
    from lrbo_lib.config import CalibrationConfig

    default = calibrate_capture(cap)  # the forearm in the fit: 0.5 mm off here
    assert default.error["translation_mm"] < 5.0 or not default.ok
    base = CalibrationConfig().replace(fit_forearm=False)  # the fit as the case was found
    r = calibrate_capture(cap, base)
    err, pred = r.error["translation_mm"], r.quality["predicted_error"]["translation_mm"]
    assert err / pred < 1.5, (err, pred)
    # without the shot count, the sandwich alone (the gate before the field term) is 4x
    # overconfident: what the count mends
    sandwich_only = base.replace(depth_field_error=False)
    one = replace(cap, meta={**cap.meta, "n_clouds_fused": 1})
    naive = calibrate_capture(one, sandwich_only)
    assert err / _without_doubt(naive.quality, "translation_mm") > 3.0
    # the low-frequency field read from the fused residuals sees the static wobble on its
    # own, shot count or not (2.1 mm predicted against 3.0 mm)
    field = calibrate_capture(one, base).quality["predicted_error"]["translation_mm"]
    assert err / field < 1.5, (err, field)


def test_a_static_correlated_field_is_the_same_in_every_shot():
    from lrbo_lib.sim.cell import NoiseModel, render, simulate_capture

    sim = simulate_capture("ur5e", "eye-to-hand", 1002)
    quiet = dict(sigma_mm_at_0p5=0.0, flying_pixel_prob=0.0, dropout_prob=0.0,
                 dropout_black_prob=0.0)
    shots = {}
    for name, seed in (("static", 7), ("fresh", None)):
        noise = NoiseModel(correlated_seed=seed, **quiet)
        shots[name] = [render(sim.scene, sim.T_base_cam, None, noise,
                              np.random.default_rng(k)).points_cam for k in (1, 2)]
    assert np.array_equal(shots["static"][0], shots["static"][1])
    a, b = shots["fresh"]
    assert a.shape == b.shape and np.abs(a[:, 2] - b[:, 2]).max() > 1e-4
