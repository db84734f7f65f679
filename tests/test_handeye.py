"""Classical hand-eye solvers (lrbo_lib.handeye, lrbo_lib.handeye_dual) cross-checked
against OpenCV 5.1 ``cv2.calibrateHandEye`` / ``cv2.calibrateRobotWorldHandEye`` on the
same synthetic poses (noise-free and with target-pose noise), the refusals of
degenerate motions, input checks, and the cases where OpenCV itself misbehaves."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib.handeye import AX_XB_METHODS, loop_residuals, solve_ax_xb
from lrbo_lib.handeye_dual import AX_YB_METHODS, solve_ax_yb
from lrbo_lib.transforms import (
    invert_transform,
    make_transform,
    random_transform,
    transform_errors,
)

CV_AXXB = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
           "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
           "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
CV_AXYB = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
MODES = ("eye-in-hand", "eye-to-hand")


def test_opencv_version_pinned():
    assert cv2.__version__ == "5.1.0"  # the misbehaviours below were measured on it


# ------------------------------------------------------------------ data and OpenCV calls
def make_poses(rng, n, mode, *, max_angle=np.pi, X=None, with_target=False):
    """Random flange poses and the exact target observations of one cell.
    eye-in-hand: C = inv(F X) W (W = T_base_target); eye-to-hand: C = inv(X) F W
    (W = T_flange_target). Returns F, C, X (and W with ``with_target``)."""
    X = random_transform(rng, 1.2, 0.1) if X is None else X
    W = random_transform(rng, np.pi, 0.5)
    F = [random_transform(rng, max_angle, 0.8) for _ in range(n)]
    if mode == "eye-in-hand":
        C = [invert_transform(f @ X) @ W for f in F]
    else:
        C = [invert_transform(X) @ f @ W for f in F]
    return (F, C, X, W) if with_target else (F, C, X)


def add_noise(C, rng, sigma_mm=0.2, sigma_deg=0.03):
    out = []
    for c in C:
        dR = Rotation.from_rotvec(rng.normal(scale=np.radians(sigma_deg) / np.sqrt(3), size=3))
        out.append(make_transform(dR.as_matrix(), rng.normal(scale=sigma_mm / 1e3 / np.sqrt(3),
                                                                 size=3)) @ c)
    return out


def cv_ax_xb(F, C, method, mode):
    """OpenCV's convention: eye-to-hand passes base2gripper (inv F) and returns cam2base."""
    G = F if mode == "eye-in-hand" else [invert_transform(f) for f in F]
    R, t = cv2.calibrateHandEye([g[:3, :3] for g in G], [g[:3, 3] for g in G],
                                [c[:3, :3] for c in C], [c[:3, 3] for c in C],
                                method=CV_AXXB[method])
    return make_transform(R, t)


def cv_ax_yb(F, C, method, mode):
    """OpenCV solves cTw wTb = cTg gTb; returns our (X, Y)."""
    W = C if mode == "eye-in-hand" else [invert_transform(c) for c in C]
    G = [invert_transform(f) for f in F]
    Rb, tb, Rg, tg = cv2.calibrateRobotWorldHandEye(
        [w[:3, :3] for w in W], [w[:3, 3:4].copy() for w in W],
        [g[:3, :3] for g in G], [g[:3, 3:4].copy() for g in G], method=CV_AXYB[method])
    return invert_transform(make_transform(Rg, tg)), invert_transform(make_transform(Rb, tb))


def max_diff(T1, T2):
    return float(np.abs(np.asarray(T1) - np.asarray(T2)).max())


# ------------------------------------------------------------------ noise-free agreement
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("method", AX_XB_METHODS)
def test_ax_xb_noise_free_matches_opencv_and_truth(method, mode):
    rng = np.random.default_rng(10)
    for _ in range(5):
        F, C, X = make_poses(rng, 8, mode, max_angle=1.5)
        ours = solve_ax_xb(F, C, method, mode)
        assert max_diff(ours, cv_ax_xb(F, C, method, mode)) < 1e-6
        assert max_diff(ours, X) < 1e-9


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("method", AX_YB_METHODS)
def test_ax_yb_noise_free_matches_opencv_and_truth(method, mode):
    rng = np.random.default_rng(11)
    for _ in range(5):
        F, C, hand_eye, W = make_poses(rng, 8, mode, with_target=True)
        Xo, Yo = solve_ax_yb(F, C, method, mode)
        Xc, Yc = cv_ax_yb(F, C, method, mode)
        assert max_diff(Xo, Xc) < 1e-6 and max_diff(Yo, Yc) < 1e-6
        if mode == "eye-in-hand":  # X = T_flange_cam, Y = T_base_target
            assert max_diff(Xo, hand_eye) < 1e-9 and max_diff(Yo, W) < 1e-9
        else:  # X = T_flange_target, Y = T_base_cam
            assert max_diff(Xo, W) < 1e-9 and max_diff(Yo, hand_eye) < 1e-9


# ------------------------------------------------------------------ under noise
@pytest.mark.parametrize("mode", MODES)
def test_ax_xb_under_noise_close_to_opencv(mode):
    """0.2 mm / 0.03 deg target-pose noise, 10 poses: ours and OpenCV's answers agree
    far inside their own error. Park, Horaud, Andreff and Daniilidis use the same
    formulation as OpenCV (1e-3 deg / 1e-3 mm apart); Tsai differs because OpenCV drops
    motion pairs under 17.2 deg (up to 0.05 deg / 2 mm apart)."""
    rng = np.random.default_rng(12)
    diff = {m: [] for m in AX_XB_METHODS}
    err = {m: [] for m in AX_XB_METHODS}
    cv_err = {m: [] for m in AX_XB_METHODS}
    for _ in range(12):
        F, C, X = make_poses(rng, 10, mode, max_angle=0.8)
        Cn = add_noise(C, rng)
        for m in AX_XB_METHODS:
            ours, cv = solve_ax_xb(F, Cn, m, mode), cv_ax_xb(F, Cn, m, mode)
            d = transform_errors(ours, cv)
            diff[m].append((d["rotation_deg"], d["translation_mm"]))
            err[m].append(tuple(transform_errors(ours, X).values()))
            cv_err[m].append(tuple(transform_errors(cv, X).values()))
    for m in AX_XB_METHODS:
        d, e, c = np.array(diff[m]), np.array(err[m]), np.array(cv_err[m])
        tol_r, tol_t = (0.05, 2.0) if m == "tsai" else (1e-3, 1e-3)
        assert d[:, 0].max() < tol_r and d[:, 1].max() < tol_t, m
        assert np.median(e[:, 0]) < 0.06 and np.median(e[:, 1]) < 0.8, m  # sane accuracy
        # where the answers differ, ours is not the less accurate one (median)
        assert np.all(np.median(e, 0) <= 1.15 * np.median(c, 0) + 1e-3), (m, e, c)


@pytest.mark.parametrize("mode", MODES)
def test_ax_yb_under_noise_close_to_opencv(mode):
    """Rotations agree with OpenCV to 0.01 deg; translations (solved here in the base
    frame, by OpenCV in the camera frame) within 0.3 mm."""
    rng = np.random.default_rng(13)
    for _ in range(8):
        F, C, hand_eye, W = make_poses(rng, 10, mode, with_target=True)
        X = hand_eye if mode == "eye-in-hand" else W
        Cn = add_noise(C, rng)
        for m in AX_YB_METHODS:
            Xo, Yo = solve_ax_yb(F, Cn, m, mode)
            Xc, Yc = cv_ax_yb(F, Cn, m, mode)
            for a, b in ((Xo, Xc), (Yo, Yc)):
                d = transform_errors(a, b)
                assert d["rotation_deg"] < 0.01 and d["translation_mm"] < 0.3, m
            e = transform_errors(Xo, X)
            assert e["rotation_deg"] < 0.06 and e["translation_mm"] < 0.8


# ------------------------------------------------------------------ robustness
@pytest.mark.parametrize("method", AX_XB_METHODS)
@pytest.mark.parametrize("angle", [np.pi - 1e-3, np.pi - 1e-9, np.pi])
def test_hand_eye_rotation_of_180_deg_is_exact(method, angle):
    """A camera turned 180 deg from the flange: Tsai's tan(θ/2) is infinite there."""
    rng = np.random.default_rng(14)
    X = make_transform(Rotation.from_rotvec(angle * np.array([0.6, 0.8, 0.0])).as_matrix(),
                       [0.03, 0.05, 0.02])
    for mode in MODES:
        F, C, _ = make_poses(rng, 6, mode, max_angle=1.0, X=X)
        assert max_diff(solve_ax_xb(F, C, method, mode), X) < 1e-9


def half_turns(eps, seed=15):
    """Poses whose motions from the first are (almost) half turns about 4 axes."""
    rng = np.random.default_rng(seed)
    axes = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]]
    F = [np.eye(4)] + [make_transform(Rotation.from_rotvec(
        (np.pi - eps) * np.array(a) / np.linalg.norm(a)).as_matrix(), rng.uniform(-0.5, 0.5, 3))
        for a in axes]
    X = random_transform(rng, 2.5, 0.1)
    W = random_transform(rng, np.pi, 0.5)
    return F, [invert_transform(f @ X) @ W for f in F], X


@pytest.mark.parametrize("method", AX_XB_METHODS)
@pytest.mark.parametrize("eps", [0.0, 1e-9, 1e-4])
def test_motions_of_180_deg_are_exact(method, eps):
    """Relative motions of (almost) a half turn: quaternion w = 0, the sign is free."""
    F, C, X = half_turns(eps)
    assert max_diff(solve_ax_xb(F, C, method), X) < 1e-9


def two_half_turns(rng):
    """3 poses whose motions from the first are half turns (within 1e-12..1e-3 rad)."""
    return [np.eye(4)] + [make_transform(Rotation.from_rotvec(
        (np.pi - 10 ** rng.uniform(-12, -3)) * a / np.linalg.norm(a)).as_matrix(),
        rng.uniform(-0.5, 0.5, 3)) for a in rng.normal(size=(2, 3))]


@pytest.mark.parametrize("mode", MODES)
def test_two_half_turns_resolved_by_translations(mode):
    """3 poses, both motions from the first a half turn (different axes): the rotation
    equations alone also fit R_X turned by 180° about the axes' normal; every solver
    must still return the true X (the translations decide)."""
    rng = np.random.default_rng(24)
    for _ in range(10):
        F = two_half_turns(rng)
        X, W = random_transform(rng, np.pi, 0.3), random_transform(rng, np.pi, 0.5)
        if mode == "eye-in-hand":
            C = [invert_transform(f @ X) @ W for f in F]
            X_yb, Y_yb = X, W
        else:
            C = [invert_transform(X) @ f @ W for f in F]
            X_yb, Y_yb = W, X
        for m in AX_XB_METHODS:
            assert max_diff(solve_ax_xb(F, C, m, mode), X) < 1e-8, m
        for m in AX_YB_METHODS:
            Xo, Yo = solve_ax_yb(F, C, m, mode)
            assert max_diff(Xo, X_yb) < 1e-8 and max_diff(Yo, Y_yb) < 1e-8, m


def test_opencv_on_two_half_turns():
    """The same 10 eye-in-hand cells through OpenCV 5.1: Tsai wrong on all, Park on
    most; Horaud, Andreff, Daniilidis and Li right (Shah was wrong on 2 of 10 other such
    cells in a probe, on none of these)."""
    rng = np.random.default_rng(24)
    wrong = {m: 0 for m in (*AX_XB_METHODS, *AX_YB_METHODS)}
    for _ in range(10):
        F = two_half_turns(rng)
        X, W = random_transform(rng, np.pi, 0.3), random_transform(rng, np.pi, 0.5)
        C = [invert_transform(f @ X) @ W for f in F]
        for m in AX_XB_METHODS:
            wrong[m] += max_diff(cv_ax_xb(F, C, m, "eye-in-hand"), X) > 1e-3
        for m in AX_YB_METHODS:
            Xc, Yc = cv_ax_yb(F, C, m, "eye-in-hand")
            wrong[m] += max(max_diff(Xc, X), max_diff(Yc, W)) > 1e-3
    assert wrong["tsai"] == 10 and wrong["park"] >= 5
    assert wrong["horaud"] == wrong["andreff"] == wrong["daniilidis"] == wrong["li"] == 0


def test_opencv_breaks_on_half_turn_motions():
    """The same kind of data on 5 cells: OpenCV 5.1's Tsai, Park and Daniilidis are
    wrong on some (Park already 1e-4 rad from the half turn), Horaud and Andreff on none
    (see lrbo_lib.handeye's docstring)."""
    worst = {m: 0.0 for m in AX_XB_METHODS}
    park_1e4 = 0.0
    for seed in range(5):
        F, C, X = half_turns(1e-9, seed)
        for m in AX_XB_METHODS:
            worst[m] = max(worst[m], max_diff(cv_ax_xb(F, C, m, "eye-in-hand"), X))
        F, C, X = half_turns(1e-4, seed)
        park_1e4 = max(park_1e4, max_diff(cv_ax_xb(F, C, "park", "eye-in-hand"), X))
    assert worst["tsai"] > 0.05 and worst["park"] > 0.05 and worst["daniilidis"] > 0.05
    assert worst["horaud"] < 1e-9 and worst["andreff"] < 1e-9
    assert park_1e4 > 0.05


def test_opencv_tsai_breaks_at_180_deg_but_ours_does_not():
    rng = np.random.default_rng(16)
    X = make_transform(Rotation.from_rotvec(np.pi * np.array([0.6, 0.8, 0.0])).as_matrix(),
                       [0.03, 0.05, 0.02])
    F, C, _ = make_poses(rng, 6, "eye-in-hand", max_angle=1.0, X=X)
    assert transform_errors(cv_ax_xb(F, C, "tsai", "eye-in-hand"), X)["rotation_deg"] > 10
    assert max_diff(solve_ax_xb(F, C, "tsai"), X) < 1e-9


def test_opencv_tsai_returns_identity_for_small_rotations():
    """OpenCV 5.1 drops motion pairs under 17.2 deg and then returns the identity
    (an error line on stderr, no exception). Ours solves the same 5-8 deg motions."""
    rng = np.random.default_rng(5)
    F, C, X = make_poses(rng, 6, "eye-in-hand", max_angle=0.12, X=random_transform(rng, 1.0, 0.1))
    assert max_diff(cv_ax_xb(F, C, "tsai", "eye-in-hand"), np.eye(4)) < 1e-12
    assert max_diff(solve_ax_xb(F, C, "tsai"), X) < 1e-9


def test_opencv_eye_to_hand_needs_inverted_robot_poses():
    """OpenCV's eye-to-hand convention: passing T_base_flange unchanged (instead of its
    inverse) returns a wrong T_base_cam without complaint; ours takes ``mode``, and the
    wrong mode is refused (no X fits its motions)."""
    rng = np.random.default_rng(17)
    F, C, X = make_poses(rng, 8, "eye-to-hand")
    R, t = cv2.calibrateHandEye([f[:3, :3] for f in F], [f[:3, 3] for f in F],
                                [c[:3, :3] for c in C], [c[:3, 3] for c in C])
    assert transform_errors(make_transform(R, t), X)["translation_mm"] > 10
    assert max_diff(solve_ax_xb(F, C, "tsai", "eye-to-hand"), X) < 1e-9
    right = loop_residuals(F, C, solve_ax_xb(F, C, "park", "eye-to-hand"), "eye-to-hand")
    assert right["translation_mm"] < 1e-6 and right["rotation_deg"] < 1e-4
    with pytest.raises(ValueError, match="mode right"):
        solve_ax_xb(F, C, "park", "eye-in-hand")


# ------------------------------------------------------------------ degenerate motions
def test_fewer_than_three_poses_refused():
    rng = np.random.default_rng(18)
    F, C, _ = make_poses(rng, 2, "eye-in-hand")
    with pytest.raises(ValueError, match="at least 3"):
        solve_ax_xb(F, C)
    with pytest.raises(ValueError, match="at least 3"):
        solve_ax_yb(F, C)


@pytest.mark.parametrize("method", AX_XB_METHODS)
def test_parallel_rotation_axes_refused(method):
    """Turning the flange about one axis only (a turntable) leaves X unknown."""
    rng = np.random.default_rng(19)
    axis = np.array([0.2, 0.3, 0.9]) / np.linalg.norm([0.2, 0.3, 0.9])
    F = [make_transform(Rotation.from_rotvec(a * axis).as_matrix(), rng.uniform(-0.4, 0.4, 3))
         for a in (0.0, 0.4, 0.9, -0.7, 1.3)]
    X, W = random_transform(rng, 1.0, 0.1), random_transform(rng, np.pi, 0.5)
    C = [invert_transform(f @ X) @ W for f in F]
    with pytest.raises(ValueError, match="parallel axes"):
        solve_ax_xb(F, C, method)
    with pytest.raises(ValueError, match="parallel axes"):
        solve_ax_yb(F, C)


def test_tiny_rotations_and_pure_translations_refused():
    rng = np.random.default_rng(20)
    X, W = random_transform(rng, 1.0, 0.1), random_transform(rng, np.pi, 0.5)
    for max_angle in (0.0, np.radians(0.2)):
        F = [random_transform(rng, max_angle, 0.5) for _ in range(6)]
        C = [invert_transform(f @ X) @ W for f in F]
        with pytest.raises(ValueError, match="below 1.0 deg"):
            solve_ax_xb(F, C, "park")


def test_swapped_or_inverted_observations_caught():
    """Observations in another order turn the camera by other angles than the robot:
    refused. T_target_cam given instead of T_cam_target has the same angles (it looks
    like eye-to-hand data), so only the motion residual shows it: refused too."""
    rng = np.random.default_rng(21)
    F, C, _ = make_poses(rng, 8, "eye-in-hand", max_angle=1.0)
    with pytest.raises(ValueError, match="motions disagree"):
        solve_ax_xb(F, C[::-1])
    inv = [invert_transform(c) for c in C]
    with pytest.raises(ValueError, match="not their inverses"):
        solve_ax_xb(F, inv, "park")


# ------------------------------------------------------------------ input checks
def test_input_validation_messages():
    rng = np.random.default_rng(22)
    F, C, _ = make_poses(rng, 5, "eye-in-hand")
    with pytest.raises(ValueError, match="has 5 poses but T_cam_target_list has 4"):
        solve_ax_xb(F, C[:4])
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        solve_ax_xb([f[:3] for f in F], C)
    with pytest.raises(ValueError, match="single array"):
        solve_ax_xb(F[0], C)
    scaled = [f.copy() for f in F]
    scaled[2][:3, :3] *= 1.1
    with pytest.raises(ValueError, match=r"T_base_flange_list\[2\].*orthonormal"):
        solve_ax_xb(scaled, C)
    mm = [f.copy() for f in F]
    for f in mm:
        f[:3, 3] *= 1000.0
    mm[0][:3, 3] = [400.0, 0.0, 300.0]
    with pytest.raises(ValueError, match="millimetres"):
        solve_ax_xb(mm, C)
    with pytest.raises(ValueError, match="unknown method"):
        solve_ax_xb(F, C, "opencv")
    with pytest.raises(ValueError, match="mode must be"):
        solve_ax_xb(F, C, "tsai", "eye-on-hand")
    with pytest.raises(ValueError, match="unknown method"):
        solve_ax_yb(F, C, "tsai")


def test_inputs_not_mutated_and_arrays_accepted():
    rng = np.random.default_rng(23)
    F, C, X = make_poses(rng, 6, "eye-in-hand")
    F0, C0 = [f.copy() for f in F], [c.copy() for c in C]
    out = solve_ax_xb(np.stack(F), np.stack(C), "daniilidis")
    solve_ax_yb(F, C, "li")
    assert all(np.array_equal(a, b) for a, b in zip(F, F0))
    assert all(np.array_equal(a, b) for a, b in zip(C, C0))
    assert out.shape == (4, 4) and out.dtype == np.float64 and max_diff(out, X) < 1e-9


@pytest.mark.parametrize("mode", MODES)
def test_inverted_target_poses_are_refused(mode):
    """T_target_cam passed for T_cam_target keeps every motion's rotation angle (so the
    angle check passes) but no X fits; the same poses the right way round solve."""
    rng = np.random.default_rng(41)
    F, C, X = make_poses(rng, 8, mode)
    C = add_noise(C, rng)
    assert max_diff(solve_ax_xb(F, C, "park", mode), X) < 5e-3
    inv = [invert_transform(c) for c in C]
    for m in AX_XB_METHODS:
        with pytest.raises(ValueError, match="T_cam_target"):
            solve_ax_xb(F, inv, m, mode)
    other = "eye-to-hand" if mode == "eye-in-hand" else "eye-in-hand"
    with pytest.raises(ValueError, match="mode right"):
        solve_ax_xb(F, C, "park", other)
