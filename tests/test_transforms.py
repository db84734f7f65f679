"""Tests for lrbo_lib.transforms: validation, conversions, errors and the robust SE(3) mean."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import transforms as tf


def _random_transforms(rng, n, **kw):
    return [tf.random_transform(rng, **kw) for _ in range(n)]


def _perturb(T, rng, deg, mm):
    """``T`` with a random rotation of exactly ``deg`` and a random shift of exactly ``mm``."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift = rng.normal(size=3)
    shift *= 1e-3 * mm / np.linalg.norm(shift)
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(np.radians(deg) * axis).as_matrix() @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + shift
    return out


# -------------------------------------------------------------------- check_transform
@pytest.mark.parametrize("bad, match", [
    (np.eye(3), r"T_base_cam must have shape \(4, 4\), got \(3, 3\)"),
    (np.eye(4)[:3], r"T_base_cam must have shape \(4, 4\), got \(3, 4\)"),
    (np.eye(4).ravel(), r"T_base_cam must have shape \(4, 4\), got \(16,\)"),
    ("not a matrix", r"T_base_cam must be a \(4, 4\) numeric array"),
])
def test_check_transform_shape(bad, match):
    with pytest.raises(ValueError, match=match):
        tf.check_transform(bad, "T_base_cam")


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_check_transform_not_finite(value):
    T = np.eye(4)
    T[1, 3] = value
    with pytest.raises(ValueError, match="T_x contains NaN or inf"):
        tf.check_transform(T, "T_x")


def test_check_transform_last_row():
    T = np.eye(4)
    T[3, 0] = 0.5
    with pytest.raises(ValueError, match=r"T last row must be \[0, 0, 0, 1\]"):
        tf.check_transform(T)
    T = np.eye(4)
    T[3, 3] = 2.0
    with pytest.raises(ValueError, match="last row"):
        tf.check_transform(T)


@pytest.mark.parametrize("M", [1.001 * np.eye(3),                      # scaled
                               np.diag([1.0, 1.0, 0.5]),               # anisotropic scale
                               np.array([[1, 0.1, 0], [0, 1, 0], [0, 0, 1.0]])])  # shear
def test_check_transform_not_orthonormal(M):
    with pytest.raises(ValueError, match="not orthonormal"):
        tf.check_transform(tf.make_transform(M, [0.1, 0.2, 0.3]), "T")


def test_check_transform_reflection():
    with pytest.raises(ValueError, match=r"det -1 \(a reflection"):
        tf.check_transform(tf.make_transform(np.diag([1.0, 1.0, -1.0])))


def test_check_transform_accepts_and_copies():
    T = tf.random_transform(np.random.default_rng(1))
    out = tf.check_transform(T.tolist())
    assert out.dtype == np.float64 and out.shape == (4, 4)
    np.testing.assert_array_equal(out, T)
    arr = T.copy()
    out = tf.check_transform(arr)
    out[0, 3] += 1.0
    np.testing.assert_array_equal(arr, T)  # a copy, not a view


# ---------------------------------------------------------------------- check_points
@pytest.mark.parametrize("bad, match", [
    (np.zeros(3), r"pts must have shape \(N, 3\), got \(3,\)"),
    (np.zeros((5, 2)), r"pts must have shape \(N, 3\), got \(5, 2\)"),
    (np.zeros((2, 5, 3)), r"pts must have shape \(N, 3\), got \(2, 5, 3\)"),
    ([[0, 0, "a"]], r"pts must be an \(N, 3\) numeric array"),
    (np.array([[0, 0, np.nan]]), "pts contains NaN or inf"),
    (np.array([[0, np.inf, 0]]), "pts contains NaN or inf"),
    (np.zeros((0, 3)), "pts has 0 points, at least 1 needed"),
])
def test_check_points_errors(bad, match):
    with pytest.raises(ValueError, match=match):
        tf.check_points(bad, "pts")


def test_check_points_min_points_and_ok():
    with pytest.raises(ValueError, match="has 4 points, at least 5 needed"):
        tf.check_points(np.zeros((4, 3)), min_points=5)
    P = tf.check_points([[1, 2, 3]])
    assert P.dtype == np.float64 and P.shape == (1, 3)


# ------------------------------------------------------------ inverse and application
def test_invert_round_trip():
    rng = np.random.default_rng(2)
    for T in _random_transforms(rng, 50):
        Ti = tf.invert_transform(T)
        np.testing.assert_allclose(T @ Ti, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(Ti, np.linalg.inv(T), atol=1e-12)
        np.testing.assert_allclose(tf.invert_transform(Ti), T, atol=1e-12)


def test_transform_points_matches_homogeneous_multiply():
    rng = np.random.default_rng(3)
    T_a_b = tf.random_transform(rng)
    P_b = rng.normal(size=(100, 3))
    expected = (T_a_b @ np.hstack([P_b, np.ones((100, 1))]).T).T[:, :3]
    np.testing.assert_allclose(tf.transform_points(T_a_b, P_b), expected, atol=1e-12)
    # chains cancel adjacent letters: T_a_c = T_a_b @ T_b_c
    T_b_c = tf.random_transform(rng)
    np.testing.assert_allclose(tf.transform_points(T_a_b @ T_b_c, P_b),
                               tf.transform_points(T_a_b, tf.transform_points(T_b_c, P_b)),
                               atol=1e-12)


# --------------------------------------------------------------------------- UR poses
def test_ur_pose_known_value():
    # 90 degrees about z, at (0.1, -0.2, 0.3) m
    T = tf.transform_from_ur_pose([0.1, -0.2, 0.3, 0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [0.1, -0.2, 0.3])


def test_ur_pose_round_trip_random():
    rng = np.random.default_rng(4)
    for _ in range(200):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, np.pi - 1e-3)  # a rotation vector is unique below pi
        pose = np.concatenate([rng.uniform(-1, 1, 3), angle * axis])
        np.testing.assert_allclose(tf.ur_pose_from_transform(tf.transform_from_ur_pose(pose)),
                                   pose, atol=1e-9)


@pytest.mark.parametrize("angle", [np.pi - 1e-9, np.pi, np.pi + 1e-9, 1.5 * np.pi, 1e-12, 0.0])
def test_ur_pose_round_trip_near_pi(angle):
    """At angle pi the rotation vector's sign is ambiguous and above pi it wraps, so the
    pose may differ, but the transform it describes must come back."""
    rng = np.random.default_rng(5)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    pose = np.concatenate([[0.4, -0.1, 0.2], angle * axis])
    T = tf.transform_from_ur_pose(pose)
    back = tf.ur_pose_from_transform(T)
    assert np.linalg.norm(back[3:]) <= np.pi + 1e-9
    np.testing.assert_allclose(tf.transform_from_ur_pose(back), T, atol=1e-9)


def test_ur_pose_errors():
    with pytest.raises(ValueError, match="6 values"):
        tf.transform_from_ur_pose([0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="NaN or inf"):
        tf.transform_from_ur_pose([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="det -1"):
        tf.ur_pose_from_transform(tf.make_transform(-np.eye(3)))


def test_transform_from_quaternion_xyzw():
    # (x, y, z, w) order: 90 degrees about x
    s = np.sqrt(0.5)
    T = tf.transform_from_quaternion([s, 0, 0, s], [1, 2, 3])
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize("deg", [0.0, 0.01, 1.0, 10.0, 90.0, 179.0, 180.0])
def test_rotation_error_known_values(deg):
    T = tf.rotation_z(np.radians(deg))
    assert tf.rotation_error_deg(T, np.eye(4)) == pytest.approx(deg, abs=1e-6)
    assert tf.rotation_error_deg(np.eye(4), T) == pytest.approx(deg, abs=1e-6)


def test_rotation_error_is_geodesic_and_invariant():
    rng = np.random.default_rng(6)
    for _ in range(20):
        A = tf.random_transform(rng)
        axis = rng.normal(size=3)
        D = tf.make_transform(Rotation.from_rotvec(np.radians(10) * axis / np.linalg.norm(axis))
                              .as_matrix())
        assert tf.rotation_error_deg(A @ D, A) == pytest.approx(10.0, abs=1e-9)
        assert tf.rotation_error_deg(D @ A, A) == pytest.approx(10.0, abs=1e-9)
        # translations do not enter
        assert tf.rotation_error_deg(tf.make_transform(A[:3, :3], [5, 5, 5]), A) < 1e-5


def test_translation_error_mm():
    A = tf.make_transform(t=[0.1, 0.2, 0.3])
    B = tf.make_transform(tf.rotation_z(1.0)[:3, :3], [0.1 + 0.003, 0.2 - 0.004, 0.3])
    assert tf.translation_error_mm(A, B) == pytest.approx(5.0, abs=1e-9)
    assert tf.translation_error_mm(A, A) == 0.0
    err = tf.transform_errors(B, A)
    assert err["translation_mm"] == pytest.approx(5.0, abs=1e-9)
    assert err["rotation_deg"] == pytest.approx(np.degrees(1.0), abs=1e-6)


# ------------------------------------------------------------------ SO(3) projection
def test_project_to_so3():
    rng = np.random.default_rng(7)
    for _ in range(50):
        M = rng.normal(size=(3, 3))
        R = tf.project_to_so3(M)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    # a reflection is mapped to a proper rotation, and a rotation is a fixed point
    assert np.linalg.det(tf.project_to_so3(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)
    R0 = tf.random_transform(rng)[:3, :3]
    np.testing.assert_allclose(tf.project_to_so3(R0), R0, atol=1e-12)
    # a small perturbation is projected back close to the rotation
    np.testing.assert_allclose(tf.project_to_so3(R0 + 1e-4 * rng.normal(size=(3, 3))), R0,
                               atol=3e-4)


def test_random_transform_is_seeded_and_rigid():
    a = tf.random_transform(np.random.default_rng(8), max_angle_rad=0.1, max_translation_m=0.05)
    b = tf.random_transform(np.random.default_rng(8), max_angle_rad=0.1, max_translation_m=0.05)
    np.testing.assert_array_equal(a, b)
    tf.check_transform(a)
    assert tf.rotation_error_deg(a, np.eye(4)) <= np.degrees(0.1) + 1e-9
    assert np.all(np.abs(a[:3, 3]) <= 0.05)


# ------------------------------------------------------------------------ mean_transform
def test_mean_transform_identical_inputs_exact():
    T = tf.random_transform(np.random.default_rng(9))
    M, w = tf.mean_transform([T] * 5)
    np.testing.assert_allclose(M, T, atol=1e-12)
    np.testing.assert_allclose(w, 1.0)
    assert w.shape == (5,)
    M1, w1 = tf.mean_transform([T])
    np.testing.assert_allclose(M1, T, atol=1e-12)


def test_mean_transform_recovers_truth_from_noisy_copies():
    rng = np.random.default_rng(10)
    T = tf.random_transform(rng)
    noisy = [_perturb(T, rng, deg=rng.uniform(0, 0.2), mm=rng.uniform(0, 1.0)) for _ in range(30)]
    M, w = tf.mean_transform(noisy)
    single = max(tf.rotation_error_deg(N, T) for N in noisy)
    assert tf.rotation_error_deg(M, T) < 0.05 < single
    assert tf.translation_error_mm(M, T) < 0.2
    assert np.all(w > 0.9)  # all inside the Huber threshold


def test_mean_transform_downweights_an_outlier():
    rng = np.random.default_rng(11)
    T = tf.random_transform(rng)
    inliers = [_perturb(T, rng, deg=0.02, mm=0.1) for _ in range(12)]
    outlier = _perturb(T, rng, deg=10.0, mm=30.0)
    M, w = tf.mean_transform(inliers[:6] + [outlier] + inliers[6:])
    assert w[6] < 0.2
    assert np.all(np.delete(w, 6) > 0.9)
    assert tf.rotation_error_deg(M, T) < 0.05
    assert tf.translation_error_mm(M, T) < 0.2
    # the plain average would be pulled far off
    plain = np.mean([I[:3, 3] for I in inliers + [outlier]], axis=0)
    assert 1000 * np.linalg.norm(plain - T[:3, 3]) > 1.0


def test_mean_transform_rejects_an_outlier_among_few():
    rng = np.random.default_rng(12)
    T = tf.random_transform(rng)
    inliers = [_perturb(T, rng, deg=0.02, mm=0.1) for _ in range(3)]
    M, w = tf.mean_transform(inliers + [_perturb(T, rng, deg=10.0, mm=30.0)])
    assert w[-1] < 0.2
    assert tf.translation_error_mm(M, T) < 0.2
    assert tf.rotation_error_deg(M, T) < 0.05


def test_mean_transform_errors():
    with pytest.raises(ValueError, match="at least one transform"):
        tf.mean_transform([])
    with pytest.raises(ValueError, match=r"transforms\[1\] rotation block has det -1"):
        tf.mean_transform([np.eye(4), tf.make_transform(-np.eye(3))])


# --------------------------------------------------------------------- no side effects
def test_inputs_are_not_mutated():
    rng = np.random.default_rng(13)
    T = tf.random_transform(rng)
    Ts = _random_transforms(rng, 4, max_angle_rad=0.01, max_translation_m=0.001)
    P = rng.normal(size=(20, 3))
    saved = (T.copy(), [X.copy() for X in Ts], P.copy())
    tf.check_transform(T)
    tf.invert_transform(T)
    tf.transform_points(T, P)
    tf.ur_pose_from_transform(T)
    tf.rotation_error_deg(T, Ts[0])
    tf.translation_error_mm(T, Ts[0])
    tf.project_to_so3(T[:3, :3])
    tf.mean_transform(Ts)
    tf.check_points(P)
    np.testing.assert_array_equal(T, saved[0])
    for X, Y in zip(Ts, saved[1]):
        np.testing.assert_array_equal(X, Y)
    np.testing.assert_array_equal(P, saved[2])
    # results are new arrays
    assert not np.shares_memory(tf.transform_points(T, P), P)
    assert not np.shares_memory(tf.invert_transform(T), T)
