"""The mounting surface's own depth offset (lrbo_lib.surface_offset): a depth offset bends
a plane's depth map, focal lengths that are off do not; and the check against the offset a
calibration applied (SIMULATED captures)."""

import numpy as np
import pytest

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig
from lrbo_lib.evaluation.faults import depth_bias, wrong_intrinsics
from lrbo_lib.sim.cell import simulate_capture
from lrbo_lib.surface_offset import surface_offset
from lrbo_lib.transforms import invert_transform


def _look_at(eye):
    """T_base_cam of a camera at ``eye`` (base frame) looking at the base origin, +z forward."""
    z = -np.asarray(eye, float) / np.linalg.norm(eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


def _table(offset_m=0.0, lateral=1.0, sigma_mm=1.0, seed=0, eye=(0.65, 0.0, 0.45)):
    """The z = 0 plane around the base seen by a 74 x 50 deg camera: depths plus the
    z^2-growing noise and ``offset_m``, x and y times ``lateral`` (focal lengths 1 /
    ``lateral`` of the true ones). Returns (points_cam, T_cam_base)."""
    T_base_cam = _look_at(eye)
    T_cam_base = invert_transform(T_base_cam)
    u, v = np.meshgrid(np.linspace(-np.tan(np.radians(37)), np.tan(np.radians(37)), 320),
                       np.linspace(-np.tan(np.radians(25)), np.tan(np.radians(25)), 240))
    rays = np.column_stack([u.ravel(), v.ravel(), np.ones(u.size)])  # z = 1
    n_cam, c_cam = T_cam_base[:3, 2], T_cam_base[:3, 3]
    z = (n_cam @ c_cam) / (rays @ n_cam)  # depth of the plane along each ray
    keep = (z > 0.3) & (z < 1.5)
    rays, z = rays[keep], z[keep]
    rng = np.random.default_rng(seed)
    z = z + 1e-3 * sigma_mm * (z / 0.5) ** 2 * rng.normal(size=z.shape) + offset_m
    return rays * z[:, None] * np.array([lateral, lateral, 1.0]), T_cam_base


def test_a_depth_offset_is_read_off_the_surface_and_focal_lengths_are_not():
    exact = surface_offset(*_table(0.015, sigma_mm=0.0))
    assert exact["offset_m"] == pytest.approx(0.015, abs=1e-6)
    for o in (-0.015, 0.0, 0.02):
        res = surface_offset(*_table(o))
        assert abs(res["offset_m"] - o) < max(3 * res["sigma_m"], 0.001), res
        assert 0 < res["sigma_m"] < 0.003 and res["n_points"] > 2000
        assert res["depth_span_m"] > 0.3
    for k in (0.97, 1.03):  # focal lengths off: the surface stays a plane, no offset
        res = surface_offset(*_table(0.0, lateral=k))
        assert abs(res["offset_m"]) < 0.002, (k, res)


def test_the_noise_is_weighted_by_the_model_depth_so_it_does_not_bias_the_offset():
    """Weights from the measured depth (noise included) pulled a clean table by +6-8 mm at
    0.9-1.2 m (simulated, found while building this); from the model's depth they do not."""
    offsets = [surface_offset(*_table(0.0, sigma_mm=2.0, seed=s, eye=(0.95, 0.2, 0.5)))
               ["offset_m"] for s in range(4)]
    assert abs(np.mean(offsets)) < 0.0015, offsets


def test_too_little_surface_gives_nan():
    P, T = _table(0.0)
    res = surface_offset(P[:500], T)
    assert np.isnan(res["offset_m"]) and np.isnan(res["sigma_m"]) and res["n_points"] == 500
    P[:, 2] += 1.0  # nothing within the band of the base plane
    assert np.isnan(surface_offset(P, T)["offset_m"])


@pytest.mark.parametrize("mode,seed", [("eye-to-hand", 2003), ("eye-in-hand", 2001)])
def test_focal_lengths_off_are_flagged_and_a_true_offset_is_corrected(mode, seed):
    """Before the surface check, focal lengths 3% short were "corrected" as a +12-13 mm
    offset and reported ok 14-18 mm off (simulated, these seeds). A true +15 mm offset on
    the same capture is still corrected and trusted, the surface agreeing with it."""
    sim = simulate_capture("ur5e", mode, seed)
    wrong = calibrate_capture(wrong_intrinsics(sim, lateral_scale=1.03))
    q = wrong.quality
    assert q["depth_correction_applied"] and q["depth_offset_mm"] > 8  # the offset it took
    assert not wrong.ok and "surface the base stands on" in q["reason"]
    assert abs(q["surface_offset_mm"]) < 3 and wrong.error["translation_mm"] > 10
    off = calibrate_capture(depth_bias(sim, np.random.default_rng([seed, 7]), offset_m=0.015))
    assert off.ok, off.quality["reason"]
    assert off.error["translation_mm"] < 1.5 and off.error["rotation_deg"] < 0.1
    assert abs(off.quality["surface_offset_mm"] - 15.0) < 3
    unchecked = calibrate_capture(wrong_intrinsics(sim, lateral_scale=1.03),
                                  CalibrationConfig().replace(check_surface_offset=False))
    assert "surface_offset_mm" not in unchecked.quality
    assert "surface the base stands on" not in unchecked.quality["reason"]


def test_surface_offset_config_is_checked():
    with pytest.raises(ValueError, match="surface_offset_band_m"):
        CalibrationConfig().replace(surface_offset_band_m=40.0)  # mm given for metres
    with pytest.raises(ValueError, match="surface_offset_sigmas"):
        CalibrationConfig().replace(surface_offset_sigmas=float("nan"))


def test_a_surface_that_cannot_tell_does_not_decide():
    """A surface read to no better than surface_offset_max_sigma_mm decides nothing (a
    pedestal's small top read +194 +- 20 mm and flagged two right corrections, simulated)."""
    from lrbo_lib.surface_offset import check_applied_offset

    P, T = _table(0.0, sigma_mm=1.0)
    gates = CalibrationConfig().gates
    reason, q = check_applied_offset(P, (1.0, 0.015), T, 0.0005, gates)
    assert "surface the base stands on" in reason and abs(q["surface_offset_mm"]) < 2
    loose = CalibrationConfig().replace(surface_offset_max_sigma_mm=0.01).gates
    reason, q = check_applied_offset(P, (1.0, 0.015), T, 0.0005, loose)
    assert reason == "" and q["surface_offset_check"].startswith("not decided")


def test_bowed_surface_moves_only_the_surface_by_its_sag():
    from lrbo_lib.evaluation.faults import bowed_surface

    sim = simulate_capture("ur5e", "eye-to-hand", 2003)
    cap = sim.capture
    bowed = bowed_surface(sim, sag_m=-0.003)
    T = cap.T_cam_base_gt()
    n, c = T[:3, 2], T[:3, 3]
    h0, h1 = (cap.points_cam - c) @ n, (bowed.points_cam - c) @ n
    r = np.linalg.norm((cap.points_cam - c) - h0[:, None] * n, axis=1)
    on = (np.abs(h0) < 0.03) & (r > 0.12)
    assert on.sum() > 10000 and np.array_equal(bowed.points_cam[~on], cap.points_cam[~on])
    np.testing.assert_allclose((h1 - h0)[on], -0.003 * (r[on] / 0.5) ** 2, atol=1e-9)
    rays0 = cap.points_cam / np.linalg.norm(cap.points_cam, axis=1, keepdims=True)
    rays1 = bowed.points_cam / np.linalg.norm(bowed.points_cam, axis=1, keepdims=True)
    np.testing.assert_allclose(rays1, rays0, atol=1e-12)  # moved along their rays
    np.testing.assert_array_equal(bowed.T_cam_base_gt(), T)
    assert bowed.meta["fault"]["name"] == "bowed_surface"


@pytest.mark.parametrize("width_m", [None, 0.05])
def test_stepped_surface_raises_only_the_surface_beyond_the_line(width_m):
    """A mat's edge (a step) or a cable cover (a strip): the surface points beyond x = 0.2 m
    in the base frame (and before 0.25 m for the strip) rise by the height along their
    rays; nothing else moves."""
    from lrbo_lib.evaluation.faults import stepped_surface

    sim = simulate_capture("ur5e", "eye-to-hand", 2003)
    cap = sim.capture
    out = stepped_surface(sim, height_m=0.005, at_m=0.2, width_m=width_m)
    T = cap.T_cam_base_gt()
    n, c = T[:3, 2], T[:3, 3]
    h0, h1 = (cap.points_cam - c) @ n, (out.points_cam - c) @ n
    r = np.linalg.norm((cap.points_cam - c) - h0[:, None] * n, axis=1)
    x = (cap.points_cam - c) @ T[:3, 0]
    on = (np.abs(h0) < 0.03) & (r > 0.12) & (x > 0.2)
    if width_m is not None:
        on &= x < 0.25
    assert on.sum() > 1000 and np.array_equal(out.points_cam[~on], cap.points_cam[~on])
    np.testing.assert_allclose((h1 - h0)[on], 0.005, atol=1e-9)
    rays0 = cap.points_cam / np.linalg.norm(cap.points_cam, axis=1, keepdims=True)
    rays1 = out.points_cam / np.linalg.norm(out.points_cam, axis=1, keepdims=True)
    np.testing.assert_allclose(rays1, rays0, atol=1e-12)
    assert out.meta["fault"]["name"] == "stepped_surface"


def test_a_bowed_table_flags_a_right_correction_and_says_it_may_not_be_flat():
    """A table bowed 3 mm at 0.5 m reads an offset of its own (+31 mm against the true +15
    mm here, simulated): the right correction is flagged, never a wrong one accepted, and
    the reason names the surface, whose cells scatter 5x the camera's own depth error.
    benchmarks/surface_bow.py has the table (1 mm bows flag 3 of 12 right corrections)."""
    from lrbo_lib.evaluation.faults import bowed_surface

    sim = simulate_capture("ur5e", "eye-to-hand", 2003)
    off = depth_bias(sim, np.random.default_rng([2003, 7]), offset_m=0.015)
    flat, bowed = calibrate_capture(off), calibrate_capture(bowed_surface(off, sag_m=-0.003))
    assert flat.ok and "may not be flat" not in flat.quality["reason"]
    assert not bowed.ok and "surface the base stands on" in bowed.quality["reason"]
    assert "may not be flat" in bowed.quality["reason"]
    assert bowed.error["translation_mm"] < 2.0 and bowed.error["rotation_deg"] < 0.1
    rf = flat.quality["surface_residual_mm_at_0p5"]
    rb = bowed.quality["surface_residual_mm_at_0p5"]
    assert rb > 3 * rf, (rf, rb)
    assert bowed.quality["surface_offset_mm"] - 15.0 > 10  # the bow's own offset


def test_cells_that_stand_out_are_left_out_of_the_trimmed_offset():
    """A 5 mm strip 5 cm wide across a synthetic table biases the whole surface's offset
    and widens its sigma; the trimmed estimate leaves the strip's cells out and reads the
    true offset (measured: 1.04 +- 0.59 mm whole, 0.01 +- 0.18 mm trimmed). On a clean
    table the trimmed offset is the offset."""
    P, T = _table(0.0, sigma_mm=1.0, seed=4)
    clean = surface_offset(P, T)
    assert clean["trimmed_offset_m"] == pytest.approx(clean["offset_m"], abs=2e-4)
    y = (P - T[:3, 3]) @ T[:3, 1]  # base-frame y: the strip runs along x
    strip = (y > 0.2) & (y < 0.25)
    u = P / P[:, 2:3]
    Q = P.copy()
    Q[strip] = u[strip] * (P[strip, 2] + 0.005 / (u[strip] @ T[:3, 2]))[:, None]
    res = surface_offset(Q, T)
    assert strip.sum() > 1000 and res["cells_dropped"] > 0
    assert abs(res["trimmed_offset_m"]) < 0.3 * abs(res["offset_m"]), res
    assert abs(res["trimmed_offset_m"]) < 0.0005 and res["trimmed_sigma_m"] < res["sigma_m"]


def test_a_cable_cover_no_longer_hides_a_focal_error():
    """Eye-in-hand seed 2003, focal lengths 3% short, a 5 mm cable cover 5 cm wide at 0.2 m
    (simulated): the whole surface agreed with the offset the focal error was taken for
    (reported ok, 13.4 mm off, before the trimmed check); without its outlying cells it
    does not, and the result is flagged. X itself does not change."""
    from lrbo_lib.evaluation.faults import stepped_surface

    sim = simulate_capture("ur5e", "eye-in-hand", 2003)
    cap = stepped_surface(wrong_intrinsics(sim, lateral_scale=1.03), height_m=0.005,
                          width_m=0.05)
    res = calibrate_capture(cap)
    assert res.error["translation_mm"] > 10  # wrong: it must not be trusted
    assert not res.ok
    assert "cells that stand out are left out" in res.quality["reason"]
    assert res.quality["surface_cells_dropped"] > 0
