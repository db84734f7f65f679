"""lrbo_lib.accuracy: plane and sphere fits, the paper's metrics and tables, object
extraction (synthetic points; simulated scans are in test_reconstruction_accuracy.py)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import accuracy as acc


def _plane_points(rng, n=2000, normal=(0.1, -0.2, 1.0), offset=0.3, sigma=1e-3):
    nrm = np.asarray(normal, float) / np.linalg.norm(normal)
    R = Rotation.align_vectors([nrm], [[0, 0, 1]])[0].as_matrix()
    uv = rng.uniform(-0.1, 0.1, (n, 2))
    P = np.c_[uv, rng.normal(scale=sigma, size=n)] @ R.T + offset * nrm
    return P, nrm, offset


def _cap_points(rng, n=3000, centre=(0.4, -0.2, 0.01), r=0.075, cap_deg=90.0, axis=(0, 0, 1),
                sigma=1e-3):
    u = rng.uniform(np.cos(np.radians(cap_deg)), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - u**2)
    d = np.stack([s * np.cos(phi), s * np.sin(phi), u], 1)
    R = Rotation.align_vectors([np.asarray(axis, float)], [[0, 0, 1]])[0].as_matrix()
    return np.asarray(centre) + r * d @ R.T + rng.normal(scale=sigma, size=(n, 3))


def test_fit_plane_recovers_a_noisy_plane_and_orients_to_plus_z():
    rng = np.random.default_rng(0)
    P, n_true, d_true = _plane_points(rng)
    for pts, sign in ((P, 1), (-P, -1)):  # -P: the same plane through -offset, normal +z
        n, d, rms = acc.fit_plane(pts)
        assert n[2] > 0 and abs(np.linalg.norm(n) - 1) < 1e-12
        assert acc.normal_angle_deg(n, n_true) < 0.05
        assert abs(d - sign * d_true) < 1e-4
        assert 0.9e-3 < rms < 1.1e-3


def test_fit_plane_robust_to_gross_outliers():
    rng = np.random.default_rng(1)
    P, n_true, d_true = _plane_points(rng)
    P[:100] += rng.normal(scale=0.05, size=(100, 3))  # 5% flying pixels
    n, d, rms = acc.fit_plane(P)
    n_ls, _, _ = acc.fit_plane(P, robust=False)
    assert acc.normal_angle_deg(n, n_true) < 0.1
    assert abs(d - d_true) < 3e-4
    assert rms < 1.2e-3
    assert acc.normal_angle_deg(n_ls, n_true) > acc.normal_angle_deg(n, n_true)


@pytest.mark.parametrize("cap_deg, sigma, tol_c, tol_r", [
    (180.0, 1e-3, 1e-4, 1e-4),   # full sphere
    (90.0, 1e-3, 2e-4, 2e-4),    # the hemisphere
    (45.0, 5e-4, 4e-4, 4e-4),    # a cap seen from one side
    (30.0, 2e-4, 4e-4, 4e-4),    # a shallow cap, low noise
])
def test_fit_sphere_full_and_partial(cap_deg, sigma, tol_c, tol_r):
    rng = np.random.default_rng(2)
    centre = np.array([0.4, -0.2, 0.01])
    P = _cap_points(rng, centre=centre, cap_deg=cap_deg, axis=(0.3, -0.5, 0.8), sigma=sigma)
    c, r, rms = acc.fit_sphere(P)
    assert np.linalg.norm(c - centre) < tol_c
    assert abs(r - 0.075) < tol_r
    assert 0.85 * sigma < rms < 1.15 * sigma


def test_fit_sphere_robust_to_outliers_and_geometric_beats_algebraic():
    rng = np.random.default_rng(3)
    centre = np.array([0.1, 0.2, 0.5])
    P = _cap_points(rng, centre=centre, cap_deg=45.0, sigma=1e-3)
    clean = acc.fit_sphere(P)
    assert np.linalg.norm(clean.centre - centre) < 6e-4 and abs(clean.radius_m - 0.075) < 6e-4
    P[:150] += rng.normal(scale=0.05, size=(150, 3))
    c, r, _ = acc.fit_sphere(P)
    c_ls, _, _ = acc.fit_sphere(P, robust=False)
    assert np.linalg.norm(c - centre) < 6e-4 and abs(r - 0.075) < 6e-4
    assert np.linalg.norm(c_ls - centre) > 2 * np.linalg.norm(c - centre)


def test_fits_do_not_mutate_inputs():
    rng = np.random.default_rng(4)
    P = _cap_points(rng, n=500)
    Q = P.copy()
    acc.fit_sphere(P)
    acc.fit_plane(P)
    S = _synthetic_scene(rng)[0]
    S0 = S.copy()
    acc.extract_object(S, "sphere")
    np.testing.assert_array_equal(P, Q)
    np.testing.assert_array_equal(S, S0)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((10, 2)), r"shape \(N, 3\)"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, np.nan]] * 3, float), "NaN"),
    (np.zeros((2, 3)), "at least 3"),
    (np.c_[np.arange(6.0), 2 * np.arange(6.0), np.zeros(6)], "collinear"),
    (np.ones((5, 3)), "collinear"),
])
def test_fit_plane_rejects_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        acc.fit_plane(bad)


@pytest.mark.parametrize("bad, match", [
    (np.zeros((10, 4)), r"shape \(N, 3\)"),
    (np.zeros((3, 3)) + np.eye(3), "at least 4"),
    (np.c_[np.random.default_rng(0).normal(size=(20, 2)), np.zeros(20)], "coplanar"),
    (np.c_[np.arange(6.0), np.arange(6.0), np.arange(6.0)], "coplanar, collinear"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.inf]], "NaN or inf"),
])
def test_fit_sphere_rejects_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        acc.fit_sphere(bad)


def test_plane_angle_is_blind_to_yaw_and_to_tilt_direction():
    n = np.array([np.sin(np.radians(1.0)), 0.0, np.cos(np.radians(1.0))])
    yawed = Rotation.from_euler("z", 70, degrees=True).apply(n)
    assert acc.plane_angle_deg(n) == pytest.approx(1.0, abs=1e-9)
    assert acc.plane_angle_deg(yawed) == pytest.approx(1.0, abs=1e-9)
    assert acc.normal_angle_deg(n, yawed) > 1.0  # the vectors differ, the metric does not
    assert acc.plane_angle_deg(-n) == pytest.approx(1.0, abs=1e-9)


def test_paper_rms_is_bounded_by_tau():
    rng = np.random.default_rng(5)
    P, _, _ = _plane_points(rng, 3000, sigma=5e-4)
    own = acc.paper_rms_m(P)
    near = acc.paper_rms_m(P + [0, 0, 0.002], P)
    far = acc.paper_rms_m(P + [0, 0, 0.05], P)
    spacing = np.sqrt(0.2 * 0.2 / 3000)  # about the mean neighbour spacing
    assert 0 < own < 1.5 * 2 * spacing
    assert near < 1.5 * 2 * spacing  # 2 mm off, still "small"
    assert np.isnan(far)  # 5 cm off: no pair closer than tau, undefined


def test_centre_distances_and_summaries():
    C = np.array([[0.0, 0, 0], [0.002, 0, 0], [0.001, 0.003, 0]])
    dc = acc.centre_distances_m(C)
    np.testing.assert_allclose(dc, np.linalg.norm(C - C.mean(0), axis=1))
    s = acc.summarise({"angle_deg": [1.0, 2.0, 4.0]})
    assert list(s.index) == list(acc.STATS)
    assert s.loc["RV", "angle_deg"] == 3.0 and s.loc["Median", "angle_deg"] == 2.0
    assert s.loc["SD", "angle_deg"] == pytest.approx(np.std([1, 2, 4], ddof=1))
    off = acc.offset_table({"angle_deg": [1.0, 1.0]}, {"angle_deg": [2.0, 3.0]})
    assert off.loc["Mean", "angle_deg"] == 1.5 and off.loc["RV", "angle_deg"] == 1.0


def test_paper_layout_tables():
    st = {"angle_deg": [0.1, 0.2], "rms_mm": [1.0, 1.1]}
    dy = {"angle_deg": [0.3, 0.5], "rms_mm": [1.2, 1.4]}
    t = acc.plane_table(st, dy, dy)
    assert ("Static test", "Angle (deg)") in t.columns and ("|Offset|", "RMS (mm)") in t.columns
    assert t.loc["Mean", ("|Offset|", "Angle (deg)")] == pytest.approx(0.25)
    row = {"centre_x_mm": [1.0, 2.0], "centre_y_mm": [0.0, 0.0], "centre_z_mm": [0.0, 0.0],
           "radius_mm": [75.0, 75.0], "rms_mm": [0.5, 0.5], "dc_mm": [0.5, 0.5]}
    h = acc.hemisphere_table(row, row)
    assert list(h.columns) == ["RV (mm)", "SD (mm)", "Median (mm)", "Mean (mm)"]
    assert ("|Offset|", "Center point(x)") in h.index
    assert h.loc[("|Offset|", "Radius"), "Mean (mm)"] == 0.0


def _synthetic_scene(rng):
    """Camera at the origin looking down +z at a table 0.6 m away with a hemisphere on it,
    a box top 10 cm above the table elsewhere, and some flying pixels."""
    g = np.stack(np.meshgrid(np.linspace(-0.3, 0.3, 200), np.linspace(-0.3, 0.3, 200)), -1)
    g = g.reshape(-1, 2)
    table = np.c_[g, np.full(len(g), 0.6)]
    sphere_c = np.array([-0.12, 0.0, 0.6])
    d = g[:, :2] - sphere_c[:2]
    on_sphere = np.linalg.norm(d, axis=1) < 0.07
    z = 0.6 - np.sqrt(np.clip(0.075**2 - np.sum(d**2, 1), 0, None))
    table[on_sphere, 2] = z[on_sphere]
    on_box = (np.abs(g[:, 0] - 0.15) < 0.08) & (np.abs(g[:, 1]) < 0.06)
    table[on_box, 2] = 0.5
    P = table + rng.normal(scale=5e-4, size=table.shape)
    fly = rng.uniform([-0.3, -0.3, 0.3], [0.3, 0.3, 0.6], (40, 3))
    return np.vstack([P, fly]), on_sphere, on_box, sphere_c


def test_extract_object_sphere_and_plane():
    rng = np.random.default_rng(6)
    P, on_sphere, on_box, c = _synthetic_scene(rng)
    n = len(on_sphere)
    idx = acc.extract_object(P, "sphere")
    assert np.all(idx < n) and np.mean(on_sphere[idx]) > 0.99
    fit = acc.fit_sphere(P[idx])
    assert np.linalg.norm(fit.centre - c) < 1e-3 and abs(fit.radius_m - 0.075) < 1e-3
    top = acc.extract_object(P, "plane")
    assert np.mean(on_box[top[top < n]]) > 0.99 and len(top) > 0.9 * on_box.sum()
    assert acc.fit_plane(P[top]).offset_m == pytest.approx(0.5, abs=5e-4)  # n = +z


def test_extract_object_crop_and_errors():
    rng = np.random.default_rng(7)
    P, on_sphere, on_box, _ = _synthetic_scene(rng)
    idx = acc.extract_object(P, "plane", crop=([0.08, -0.05, 0.45], [0.22, 0.05, 0.55]))
    assert len(idx) > 100 and np.mean(on_box[idx[idx < len(on_box)]]) > 0.99
    with pytest.raises(ValueError, match="kind must be"):
        acc.extract_object(P, "cube")
    with pytest.raises(ValueError, match="inside the crop box"):
        acc.extract_object(P, "sphere", crop=([5, 5, 5], [6, 6, 6]))
    with pytest.raises(ValueError, match="crop box must be"):
        acc.extract_object(P, "sphere", crop=([0, 0, 0], [0, 1, 1]))
    flat = np.c_[rng.uniform(-0.3, 0.3, (5000, 2)), np.full(5000, 0.6)]
    with pytest.raises(ValueError, match="above the support plane|no face found"):
        acc.extract_object(flat, "sphere")
    with pytest.raises(ValueError, match="no face found"):
        acc.extract_object(flat, "plane")


def test_camera_in_frame():
    X = np.eye(4)
    X[:3, 3] = [0.0, 0.05, 0.03]
    A = np.eye(4)
    A[:3, 3] = [0.3, 0.1, 0.5]
    np.testing.assert_allclose(acc.camera_in_frame("eye-in-hand", X, A), A @ X)
    np.testing.assert_allclose(acc.camera_in_frame("eye-to-hand", X, A), np.linalg.inv(A) @ X)
    with pytest.raises(ValueError, match="mode"):
        acc.camera_in_frame("hand", X, A)
    with pytest.raises(ValueError, match="shape"):
        acc.camera_in_frame("eye-in-hand", np.eye(3), A)
