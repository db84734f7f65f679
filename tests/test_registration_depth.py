"""The depth-model fit's association and estimator (lrbo_lib.registration.depth).

The measured depth carries the camera's noise. Matched to the nearest model sample, with
the measured point in the scale's regressor, the fit drifts with the noise squared toward
a larger scale and a nearer offset; matched along each point's own ray, with the hit's
depth as the scale's instrument, it does not. Every number here is simulated.
"""

from __future__ import annotations

import numpy as np
import pytest

from lrbo_lib.config import CalibrationConfig
from lrbo_lib.pointcloud import MeshRaycaster
from lrbo_lib.reference import annulus_mesh, reference_model
from lrbo_lib.registration import refine_icp_depth
from lrbo_lib.registration.depth import SIGMA_INFLATION
from lrbo_lib.transforms import invert_transform


@pytest.fixture(scope="module")
def far_base():
    """A noise-free eye-to-hand view of base + shoulder + upper arm 1.19 m away (seed
    1034), the pose, the posed reference and its ray model."""
    from lrbo_lib.sim.cell import NoiseModel, render, simulate_capture

    sc = simulate_capture(mode="eye-to-hand", seed=1034)
    ideal = render(sc.scene, sc.T_base_cam, None, NoiseModel.ideal(), np.random.default_rng(0))
    P0 = ideal.points_cam[(ideal.labels == 1) | (ideal.labels == 2)]
    P0 = P0[np.random.default_rng(9).permutation(len(P0))[:8000]]
    ref = reference_model(sc.capture, CalibrationConfig())
    return P0, invert_transform(sc.T_base_cam), ref


def _fits(far_base, rays, n_rep):
    P0, T_cam_base, ref = far_base
    z = P0[:, 2]
    d = P0 / z[:, None]
    rng_m = float(np.linalg.norm(T_cam_base[:3, 3]))
    grow = min((rng_m / 0.8) ** 2, 2.5)
    schedule = ((0.004 * grow, 10), (0.003 * grow, 15))
    out = []
    for rep in range(n_rep):
        noise = 1e-3 * (z / 0.5) ** 2 * np.random.default_rng(rep).normal(size=len(z))
        f = refine_icp_depth(d * (z + noise)[:, None], ref.model, ref.normals, T_cam_base,
                             tree=ref.tree, fit_offset=True, schedule=schedule,
                             raycaster=ref.raycaster() if rays else None)
        assert f.ok, f.reason
        t_err = np.linalg.norm(invert_transform(f.T_cam_base)[:3, 3]
                               - invert_transform(T_cam_base)[:3, 3])
        out.append((f.scale, f.offset_m, f.offset_sigma_m, t_err))
    return np.array(out)


def test_ray_association_keeps_the_depth_noise_out_of_the_depth_model(far_base):
    """1 mm at 0.5 m growing with z^2 (4.8 mm at the base), ten noise draws: the nearest
    sample fit drifts to a scale about 1.4% large and an offset about -15 mm; along the
    rays the mean is within a few tenths of a percent and a few mm, and the pose is closer."""
    near = _fits(far_base, False, 6)
    ray = _fits(far_base, True, 10)
    assert near[:, 0].mean() > 1.008 and near[:, 1].mean() < -0.008  # the bias, measured
    assert abs(ray[:, 0].mean() - 1.0) < 0.002
    assert abs(ray[:, 1].mean()) < 0.0025
    assert ray[:, 3].mean() < 0.75 * near[:, 3].mean()
    # the 1-sigma it reports (the nearest-sample sandwich at its solution, x the inflation)
    # follows the real spread of the offset
    spread = ray[:, 1].std(ddof=1)
    assert 0.6 < np.median(ray[:, 2]) / SIGMA_INFLATION / spread < 1.7


def test_ray_fit_recovers_a_real_depth_model(far_base):
    """A camera with scale 1.02 and offset +10 mm, noise-free: both are recovered."""
    P0, T_cam_base, ref = far_base
    z = P0[:, 2]
    measured = (P0 / z[:, None]) * (1.02 * z + 0.010)[:, None]
    f = refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, tree=ref.tree,
                         fit_offset=True, raycaster=ref.raycaster(),
                         schedule=((0.03, 15), (0.006, 20), (0.003, 20)))
    assert f.ok
    assert f.scale == pytest.approx(1.02, abs=2e-4)
    assert f.offset_m == pytest.approx(0.010, abs=5e-4)


@pytest.mark.parametrize("k", [1.03, 0.98])
def test_the_lateral_fit_tells_focal_lengths_from_a_depth_offset(far_base, k):
    """Noise-free, 1.19 m away: a cloud deprojected with focal lengths 1 / k of the true ones
    (x and y times k, depths right). The two-parameter fit takes it for a depth offset of
    tens of mm; with the lateral scale free, k is recovered and the offset goes back to 0."""
    P0, T_cam_base, ref = far_base
    measured = P0 * np.array([k, k, 1.0])
    kw = dict(tree=ref.tree, fit_offset=True, raycaster=ref.raycaster(),
              schedule=((0.03, 15), (0.006, 20), (0.003, 20)))
    two = refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, **kw)
    assert two.ok and abs(two.offset_m) > 0.01  # the focal error passes for an offset
    assert (two.lateral_scale, two.lateral_scale_sigma) == (1.0, 0.0)  # not fitted
    lat = refine_icp_depth(measured, ref.model, ref.normals, two.T_cam_base, fit_lateral=True,
                           scale_init=two.scale, offset_init=two.offset_m, **kw)
    assert lat.ok, lat.reason
    assert lat.lateral_scale == pytest.approx(k, abs=2e-4)
    assert 0 < lat.lateral_scale_sigma < 0.01
    assert abs(lat.offset_m) < 5e-4 and lat.scale == pytest.approx(1.0, abs=2e-4)
    t_err = np.linalg.norm(invert_transform(lat.T_cam_base)[:3, 3]
                           - invert_transform(T_cam_base)[:3, 3])
    assert t_err < 5e-4


def test_the_per_axis_lateral_fit_tells_fx_from_fy(far_base):
    """Noise-free, 1.19 m away: focal lengths off apart (fx 3% short, fy 2% long: x times
    1.03, y times 0.98). One k for both reads neither; with a factor per axis each is
    recovered and the offset goes back to 0. A per-axis start is refused for one k."""
    P0, T_cam_base, ref = far_base
    measured = P0 * np.array([1.03, 0.98, 1.0])
    kw = dict(tree=ref.tree, fit_offset=True, raycaster=ref.raycaster(), fit_lateral=True,
              schedule=((0.03, 15), (0.006, 20), (0.003, 20)))
    one = refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, **kw)
    assert one.lateral_scale_xy == (1.0, 1.0)  # one k: the per-axis fields stay unset
    axes = refine_icp_depth(measured, ref.model, ref.normals, one.T_cam_base, lateral_per_axis=True,
                            lateral_init=one.lateral_scale, scale_init=one.scale,
                            offset_init=one.offset_m, **kw)
    assert axes.ok, axes.reason
    assert axes.lateral_scale_xy == pytest.approx((1.03, 0.98), abs=3e-4)
    assert all(0 < s < 0.01 for s in axes.lateral_scale_xy_sigma)
    assert 0 < axes.lateral_aspect_sigma < 0.02
    assert axes.lateral_scale == pytest.approx(1.005, abs=3e-4)  # their mean
    assert abs(axes.offset_m) < 5e-4 and axes.scale == pytest.approx(1.0, abs=3e-4)
    with pytest.raises(ValueError, match="one number"):
        refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, lateral_init=(1.0, 1.02),
                         **kw)
    with pytest.raises(ValueError, match="lateral_init"):
        refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, lateral_per_axis=True,
                         lateral_init=(1.0, 3.0), **kw)


def test_the_principal_point_fit_recovers_a_shear(far_base):
    """Noise-free, 1.19 m away: the principal point off (x' = x + 0.02 z, y' = y - 0.01 z:
    about 8 and 5 pixels on the default camera), which a pose turns into millimetres of X.
    With ``fit_principal`` the shear is recovered and k_x, k_y stay 1; without it the fit
    does not report one; it needs the per-axis lateral fit."""
    P0, T_cam_base, ref = far_base
    measured = P0 + P0[:, 2:3] * np.array([0.02, -0.01, 0.0])
    kw = dict(tree=ref.tree, fit_offset=True, raycaster=ref.raycaster(), fit_lateral=True,
              lateral_per_axis=True, schedule=((0.03, 15), (0.006, 20), (0.003, 20)))
    f = refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, fit_principal=True, **kw)
    assert f.ok, f.reason
    assert f.principal_shift == pytest.approx((0.02, -0.01), abs=3e-4)
    assert all(0 < s < 0.005 for s in f.principal_shift_sigma)
    assert f.lateral_scale_xy == pytest.approx((1.0, 1.0), abs=5e-4)
    t_err = np.linalg.norm(invert_transform(f.T_cam_base)[:3, 3]
                           - invert_transform(T_cam_base)[:3, 3])
    assert t_err < 1e-3
    plain = refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, **kw)
    assert plain.principal_shift == (0.0, 0.0)
    with pytest.raises(ValueError, match="fit_principal needs"):
        refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, fit_principal=True,
                         fit_lateral=True)


def test_the_lateral_fit_finds_none_on_a_right_cloud(far_base):
    """The same view with the random noise of the default camera (1 mm at 0.5 m, growing
    with z^2) and right focal lengths: the lateral scale is 1 within 4 of its 1-sigma."""
    P0, T_cam_base, ref = far_base
    z = P0[:, 2]
    noise = 1e-3 * (z / 0.5) ** 2 * np.random.default_rng(3).normal(size=len(z))
    measured = P0 / z[:, None] * (z + noise)[:, None]
    f = refine_icp_depth(measured, ref.model, ref.normals, T_cam_base, tree=ref.tree,
                         fit_offset=True, fit_lateral=True, raycaster=ref.raycaster(),
                         schedule=((0.008, 10), (0.006, 15)))
    assert f.ok, f.reason
    assert abs(f.lateral_scale - 1.0) < 4 * f.lateral_scale_sigma
    assert f.lateral_scale_sigma < 0.015  # 4.8 mm of noise at the base


def test_mesh_raycaster_hits_and_faces_the_origin():
    """A 2 m square at z = 1 (two triangles, wound either way): straight rays hit at 1 with
    normals toward the origin, slanted ones at 1 / cos, rays beside it miss."""
    v = np.array([[-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], float)
    for faces in (np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0, 2, 1], [0, 3, 2]])):
        rc = MeshRaycaster([(v, faces)])
        dirs = np.array([[0, 0, 1.0], [0.6, 0, 0.8], [0.9, 0, 0.1 ** 0.5]])
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        t, n = rc.cast(np.zeros(3), dirs)
        assert t[0] == pytest.approx(1.0, abs=1e-6) and t[1] == pytest.approx(1.25, abs=1e-6)
        assert np.isinf(t[2])
        assert np.allclose(n[:2], [[0, 0, -1], [0, 0, -1]], atol=1e-6)


def test_posed_raycaster_matches_one_raycaster_of_the_posed_meshes(far_base):
    """The reference's raycaster (each link's own, placed by θ1 and θ2, and the annulus)
    gives the first hits and normals of one raycaster built on the posed meshes, for rays
    through the scan points (hits on every part) and rays that miss; a second capture's
    θ1 reuses the links' raycasters."""
    P0, T_cam_base, ref = far_base
    robot = ref.robot
    posed = robot.posed_meshes(ref.q_ref, links=tuple(robot.reference_links))
    whole = MeshRaycaster([*[(p.vertices_base, p.faces) for p in posed],
                           annulus_mesh(*ref.support_radius_m)])
    T_base_cam = invert_transform(T_cam_base)
    o = T_base_cam[:3, 3]
    p = P0 @ T_base_cam[:3, :3].T + o
    u = np.vstack([p - o, [[0.0, 0.0, 1.0]], -(p[:5] - o)])  # up and away from the base: misses
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    t1, n1 = ref.raycaster().cast(o, u)
    t2, n2 = whole.cast(o, u)
    assert np.isfinite(t2[: len(p)]).mean() > 0.95 and np.all(np.isinf(t2[len(p):]))
    assert np.array_equal(np.isfinite(t1), np.isfinite(t2))
    hit = np.isfinite(t2)
    assert np.max(np.abs(t1[hit] - t2[hit])) < 1e-5  # float32 casts in other frames
    assert np.mean(np.einsum("ij,ij->i", n1[hit], n2[hit]) > 1 - 1e-6) > 0.999
    from lrbo_lib.robots import link_raycaster

    assert link_raycaster(robot, robot.reference_links[0]) is link_raycaster(
        robot, robot.reference_links[0])


def test_mesh_raycaster_cast_rays_names_the_mesh_hit_in_input_order():
    """Two squares at z = 1 (x < 0) and z = 2 (x > 0), with an empty mesh between them in
    the list: rays from their own origins report the index given (2 for the second, not
    Open3D's 1), the stored normal unturned, and -1 / inf on a miss."""
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    near, far = sq + [-1.0, -0.5, 1.0], sq + [0.0, -0.5, 2.0]
    rc = MeshRaycaster([(near, faces), (np.zeros((3, 3)), np.zeros((0, 3), int)), (far, faces)])
    origins = np.array([[-0.5, 0, 0], [0.5, 0, 0], [3.0, 0, 0], [0.5, 0, 3.0]])
    dirs = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0]])
    t, n, mesh = rc.cast_rays(origins, dirs)
    assert mesh.tolist() == [0, 2, -1, 2]
    assert t[:2] == pytest.approx([1.0, 2.0], abs=1e-6) and np.isinf(t[2])
    assert t[3] == pytest.approx(1.0, abs=1e-6)
    assert np.allclose(n[[0, 1, 3]], [[0, 0, 1]] * 3, atol=1e-6)  # as wound, not turned


def test_mesh_raycaster_refuses_bad_meshes():
    with pytest.raises(ValueError, match=r"\(V, 3\) vertices"):
        MeshRaycaster([(np.zeros((4, 2)), np.zeros((1, 3), int))])
    with pytest.raises(ValueError, match="at least one triangle"):
        MeshRaycaster([(np.zeros((3, 3)), np.zeros((0, 3), int))])


def test_annulus_mesh_covers_the_ring_only():
    rc = MeshRaycaster([annulus_mesh(0.10, 0.35, margin_m=0.0)])
    x = np.array([0.05, 0.12, 0.30, 0.40])
    origins = np.column_stack([x, np.zeros(4), np.ones(4)])
    hits = [rc.cast(o, np.array([[0.0, 0.0, -1.0]]))[0][0] for o in origins]
    assert np.isinf(hits[0]) and np.isinf(hits[3])
    assert hits[1] == pytest.approx(1.0, abs=1e-6) and hits[2] == pytest.approx(1.0, abs=1e-6)


def test_unknown_depth_association_is_refused():
    with pytest.raises(ValueError, match="depth_association"):
        CalibrationConfig().replace(depth_association="closest")


@pytest.mark.parametrize("mode,seed", [("eye-to-hand", 1002), ("eye-in-hand", 1004)])
@pytest.mark.parametrize("scale,offset_m", [(1.03, 0.0), (1.0, -0.015)])
@pytest.mark.parametrize("association", ["ray", "nearest"])
def test_the_pipeline_with_either_association_recovers_and_corrects(mode, seed, scale, offset_m,
                                                                     association):
    """Both associations end to end (ray is the default, nearest the one before it), on
    the captures of tests/test_depth_consistency.py: the same bars (scale within 0.2%, X
    within 1.5 mm / 0.3 deg once corrected); the result says which fit it used."""
    from dataclasses import replace

    from lrbo_lib import calibrate_capture, simulate_capture
    from lrbo_lib.sim.cell import NoiseModel

    cap = simulate_capture("ur5e", mode, seed, noise=replace(
        NoiseModel(), depth_scale=scale, depth_offset_m=offset_m)).capture
    r = calibrate_capture(cap, CalibrationConfig().replace(depth_association=association))
    q = r.quality
    assert r.config["registration"]["depth_association"] == association
    assert q["depth_association"] == association
    assert abs(q["depth_scale"] - scale) < 0.002
    assert abs(q["depth_offset_mm"] - 1000 * offset_m) < 3.0
    assert q["depth_correction"].startswith("applied")
    assert r.ok and r.error["translation_mm"] < 1.5 and r.error["rotation_deg"] < 0.3


def _smooth_field(P, rng, node_deg=5.0, sigma_mm=0.6):
    """A depth error (m) per point, bilinear between independent nodes ``node_deg`` apart
    in viewing angle, ``sigma_mm`` at 0.5 m growing with z^2 (the simulator's kind)."""
    from scipy.interpolate import RegularGridInterpolator

    tan = P[:, :2] / P[:, 2:3]
    step = np.tan(np.radians(node_deg))
    lo, hi = tan.min(0) - step, tan.max(0) + step
    gx, gy = (np.arange(lo[i], hi[i] + step, step) for i in (0, 1))
    nodes = rng.normal(size=(len(gx), len(gy)))
    f = RegularGridInterpolator((gx, gy), nodes)(tan)
    return 1e-3 * sigma_mm * (P[:, 2] / 0.5) ** 2 * f


def _field_fit(far_base, dz):
    P0, T_cam_base, ref = far_base
    z = P0[:, 2]
    d = P0 / z[:, None]
    f = refine_icp_depth(d * (z + dz)[:, None], ref.model, ref.normals, T_cam_base,
                         tree=ref.tree, fit_offset=True,
                         schedule=((0.004 * 2.2, 10), (0.003 * 2.2, 15)),
                         raycaster=ref.raycaster())
    assert f.ok, f.reason
    e = invert_transform(f.T_cam_base)[:3, 3] - invert_transform(T_cam_base)[:3, 3]
    return f, float(np.linalg.norm(e))


def _predicted_mm(f, C):
    from lrbo_lib.consistency import predicted_error

    return predicted_error(C, invert_transform(f.T_cam_base), "eye-to-hand")["translation_mm"]


def test_a_smooth_depth_error_is_seen_in_the_residuals_and_predicted(far_base):
    """A depth error that is smooth over the image (0.6 mm at 0.5 m, 3.4 mm at the base
    1.19 m away, no random noise) moves X by 9-19 mm here (the base and upper arm alone,
    no mounting surface), which the independent-noise sandwich (0.6-0.9 mm) cannot see. The field term reads the amplitude from the residuals and predicts
    an error of the size the draws show; the sandwich says a fraction of it."""
    P0 = far_base[0]
    ratios_field, ratios_sandwich, sig = [], [], []
    for rep in range(6):
        f, err_mm = _field_fit(far_base, _smooth_field(P0, np.random.default_rng(100 + rep)))
        assert f.pose_covariance_field is not None and f.field_cells >= 10
        err_mm *= 1000
        ratios_field.append(err_mm / _predicted_mm(f, f.pose_covariance_field))
        ratios_sandwich.append(err_mm / _predicted_mm(f, f.pose_covariance))
        sig.append(f.field_sigma_mm_at_0p5)
    # the field's cell means: a bilinear field's spread is below its nodes' 0.6 mm
    assert 0.15 < np.median(sig) < 0.6, sig
    rms_field = float(np.sqrt(np.mean(np.square(ratios_field))))
    rms_sandwich = float(np.sqrt(np.mean(np.square(ratios_sandwich))))
    assert 0.4 < rms_field < 2.0, ratios_field  # measured: 0.8-1.6 per draw, rms 1.3
    assert rms_sandwich > 3 * rms_field, (ratios_sandwich, ratios_field)


def test_random_depth_noise_is_not_taken_for_a_smooth_error(far_base):
    """Independent noise of the default camera (4.8 mm at 1.19 m), no smooth error: the
    field's amplitude is near zero and the sandwich's prediction stays the larger."""
    P0 = far_base[0]
    z = P0[:, 2]
    for rep in range(3):
        noise = 1e-3 * (z / 0.5) ** 2 * np.random.default_rng(200 + rep).normal(size=len(z))
        f, _ = _field_fit(far_base, noise)
        assert f.field_sigma_mm_at_0p5 is not None and f.field_sigma_mm_at_0p5 < 0.1
        assert _predicted_mm(f, f.pose_covariance_field) < _predicted_mm(f, f.pose_covariance)
