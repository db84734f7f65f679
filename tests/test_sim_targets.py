"""Checkerboard targets in the simulated cell (lrbo_lib.sim.targets, all SIMULATED): the
board geometry, the pose-noise model, reachable views in both modes, OpenCV's detector
on rendered images, and the classical AX = XB / AX = YB pipeline end to end."""

import numpy as np
import pytest

from lrbo_lib.handeye import AX_XB_METHODS, solve_ax_xb
from lrbo_lib.handeye_dual import solve_ax_yb
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.cell import CameraModel
from lrbo_lib.sim.targets import (
    Checkerboard,
    TargetNoise,
    detect_target_pose,
    render_target_image,
    simulate_target_session,
    target_visible,
)
from lrbo_lib.transforms import invert_transform, make_transform, transform_errors

MODES = ("eye-in-hand", "eye-to-hand")


@pytest.fixture(scope="module", params=MODES)
def clean_session(request):
    return simulate_target_session(request.param, 8, seed=3, noise=TargetNoise.ideal())


def test_board_corners():
    b = Checkerboard(cols=9, rows=6, square_m=0.03)
    P = b.corners_target()
    assert P.shape == (54, 3) and np.allclose(P[:, 2], 0) and np.allclose(P.mean(0), 0)
    assert np.isclose(P[1, 0] - P[0, 0], 0.03) and np.isclose(P[9, 1] - P[0, 1], 0.03)


def test_noise_model_size_and_distance_scaling():
    rng = np.random.default_rng(0)
    noise = TargetNoise(sigma_mm_at_0p5=0.2, sigma_deg_at_0p5=0.04)
    for d, k_t, k_r in ((0.5, 1.0, 1.0), (1.0, 4.0, 2.0)):
        T = make_transform(t=[0.05, -0.02, d])
        T[:3, 3] *= d / np.linalg.norm(T[:3, 3])
        e = [transform_errors(noise.perturb(T, rng), T) for _ in range(3000)]
        rms_t = np.sqrt(np.mean([x["translation_mm"] ** 2 for x in e]))
        rms_r = np.sqrt(np.mean([x["rotation_deg"] ** 2 for x in e]))
        assert abs(rms_t / (0.2 * k_t) - 1) < 0.08 and abs(rms_r / (0.04 * k_r) - 1) < 0.08
    T0 = make_transform(t=[0, 0, 0.5])
    assert np.array_equal(TargetNoise.ideal().perturb(T0, rng), T0)


def test_views_reachable_visible_and_exact(clean_session):
    s = clean_session
    robot = get_robot("ur5e")
    assert len(s.T_base_flange_list) == len(s.T_cam_target_list) == 8
    for q, F, C in zip(s.joints, s.T_base_flange_list, s.T_cam_target_true):
        assert np.allclose(robot.fk(q), F)  # A is the DH FK of a real joint vector
        assert target_visible(C, s.board, CameraModel())
        fixed = F @ s.X @ C if s.mode == "eye-in-hand" else invert_transform(F) @ s.X @ C
        assert np.allclose(fixed, s.T_fixed_target, atol=1e-12)
    assert s.meta["simulated"] is True


@pytest.mark.parametrize("method", AX_XB_METHODS)
def test_noise_free_session_solved_exactly(clean_session, method):
    s = clean_session
    X = solve_ax_xb(s.T_base_flange_list, s.T_cam_target_list, method, s.mode)
    assert np.abs(X - s.X).max() < 1e-8


def test_noise_free_session_robot_world(clean_session):
    s = clean_session
    X, Y = solve_ax_yb(s.T_base_flange_list, s.T_cam_target_list, "shah", s.mode)
    if s.mode == "eye-in-hand":  # X = T_flange_cam, Y = T_base_target
        assert np.abs(X - s.X).max() < 1e-8 and np.abs(Y - s.T_fixed_target).max() < 1e-8
    else:  # X = T_flange_target, Y = T_base_cam
        assert np.abs(X - s.T_fixed_target).max() < 1e-8 and np.abs(Y - s.X).max() < 1e-8


@pytest.mark.parametrize("mode", MODES)
def test_noisy_pipeline_end_to_end(mode):
    """Default noise (0.2 mm / 0.035 deg at 0.5 m), 12 poses: every solver within
    0.1 deg and 1 mm of the simulated truth."""
    errs = {m: [] for m in AX_XB_METHODS}
    for seed in range(3):
        s = simulate_target_session(mode, 12, seed=10 + seed)
        for m in AX_XB_METHODS:
            errs[m].append(transform_errors(
                solve_ax_xb(s.T_base_flange_list, s.T_cam_target_list, m, mode), s.X))
    for m in AX_XB_METHODS:
        assert max(e["rotation_deg"] for e in errs[m]) < 0.1, m
        assert max(e["translation_mm"] for e in errs[m]) < 1.0, m


def test_rendered_image_detected_by_opencv():
    s = simulate_target_session("eye-in-hand", 4, seed=5, noise=TargetNoise.ideal())
    rng = np.random.default_rng(1)
    for T in s.T_cam_target_true:
        img = render_target_image(T, s.board, rng=rng)
        assert img.shape == (480, 640) and img.dtype == np.uint8
        D = detect_target_pose(img, s.board)
        e = transform_errors(D, T)
        assert e["rotation_deg"] < 0.2 and e["translation_mm"] < 0.3
    away = make_transform(t=[2.0, 0.0, 0.5])  # the board outside the image
    assert detect_target_pose(render_target_image(away, s.board)) is None


def test_session_from_images_end_to_end():
    s = simulate_target_session("eye-to-hand", 8, seed=6, observe="image")
    assert s.meta["observe"] == "image" and len(s.T_cam_target_list) >= 6
    e = transform_errors(solve_ax_xb(s.T_base_flange_list, s.T_cam_target_list, "park",
                                     "eye-to-hand"), s.X)
    assert e["rotation_deg"] < 0.1 and e["translation_mm"] < 1.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="mode must be"):
        simulate_target_session("eye-on-hand")
    with pytest.raises(ValueError, match="observe must be"):
        simulate_target_session(observe="render")
    with pytest.raises(ValueError, match="at least 1"):
        simulate_target_session(n=0)
