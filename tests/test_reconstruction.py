"""Multi-view fusion and wall sharpness: the metric on planes with a known offset, its growth
with calibration error on the SIMULATED room corner, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest

from lrbo_lib.reconstruction import fuse_views, plane_thickness, voxel_fuse
from lrbo_lib.sim.cell import CameraModel
from lrbo_lib.sim.poses import random_flange_camera_mount
from lrbo_lib.sim.room import room_sharpness, simulate_room_views
from lrbo_lib.sim.tabletop import nominal_camera_mount, perturb_calibration
from lrbo_lib.transforms import make_transform

X_TRUE = random_flange_camera_mount(np.random.default_rng(7))


def _plane_views(offsets_m, sigma_m, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    P, v = [], []
    for k, off in enumerate(offsets_m):
        xy = rng.uniform(-0.5, 0.5, size=(n, 2))
        P.append(np.c_[xy, off + rng.normal(scale=sigma_m, size=n)])
        v.append(np.full(n, k))
    return np.vstack(P), np.concatenate(v)


def test_thickness_of_two_offset_planes():
    # two views 2 mm apart, 1 mm noise: spread 1 mm, fused RMS sqrt(1 + 1), floor 1 mm
    P, v = _plane_views([-0.001, 0.001], 0.001)
    P_in = P.copy()
    t = plane_thickness(P, v, trim_sigma=10.0)
    assert np.array_equal(P, P_in)
    assert t["view_offset_spread_mm"] == pytest.approx(1.0, abs=0.05)
    assert t["rms_mm"] == pytest.approx(np.sqrt(2.0), abs=0.05)
    assert t["floor_mm"] == pytest.approx(1.0, abs=0.05)
    assert t["excess_mm"] == pytest.approx(1.0, abs=0.1)
    # per-view cell means average the noise (10 mm cells hold ~4 points here) but keep the
    # offsets
    assert 1.0 < t["rms_denoised_mm"] < t["rms_mm"]
    aligned = plane_thickness(*_plane_views([0.0, 0.0], 0.001), trim_sigma=10.0)
    assert aligned["view_offset_spread_mm"] < 0.05
    assert aligned["rms_mm"] == pytest.approx(1.0, abs=0.05)


def test_single_view_is_refused():
    P, v = _plane_views([0.0], 0.001)
    with pytest.raises(ValueError, match="single view cannot show"):
        plane_thickness(P, v)
    with pytest.raises(ValueError, match="view_index has"):
        plane_thickness(P, v[:-1])


def test_fuse_views_checks_inputs():
    with pytest.raises(ValueError, match="2 views but 1 flange poses"):
        fuse_views([np.zeros((3, 3))] * 2, [np.eye(4)], np.eye(4))
    with pytest.raises(ValueError, match="T_flange_cam"):
        fuse_views([np.zeros((3, 3))], [np.eye(4)], np.eye(3))
    P, v = fuse_views([np.zeros((2, 3)), np.ones((3, 3))],
                      [np.eye(4), make_transform(t=[1.0, 0, 0])], make_transform(t=[0, 0, 1.0]))
    assert P.shape == (5, 3) and list(v) == [0, 0, 1, 1, 1]
    assert np.allclose(P[2], [2.0, 1.0, 2.0])


def test_voxel_fuse_averages_within_voxels():
    P = np.array([[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.021, 0.0, 0.0]])
    out = voxel_fuse(P, 0.01)
    assert len(out) == 2
    assert np.allclose(sorted(out[:, 0]), [0.002, 0.021])
    with pytest.raises(ValueError, match="voxel_m"):
        voxel_fuse(P, 0.0)


@pytest.fixture(scope="module")
def views():
    return simulate_room_views(X_TRUE, 4, seed=1, camera=CameraModel(width=160, height=120),
                               min_wall_points=500)


def test_thickness_grows_with_calibration_error(views):
    true = room_sharpness(views, X_TRUE)["mean"]
    rng = np.random.default_rng(2)
    t3 = room_sharpness(views, perturb_calibration(X_TRUE, rng, translation_mm=3.0))["mean"]
    t10 = room_sharpness(views, perturb_calibration(X_TRUE, rng, translation_mm=10.0))["mean"]
    r1 = room_sharpness(views, perturb_calibration(X_TRUE, rng, rotation_deg=1.0))["mean"]
    nominal = room_sharpness(views, nominal_camera_mount())["mean"]
    assert true["view_offset_spread_mm"] < 0.3
    assert true["view_offset_spread_mm"] < t3["view_offset_spread_mm"] < \
        t10["view_offset_spread_mm"]
    assert true["rms_denoised_mm"] < t3["rms_denoised_mm"] < t10["rms_denoised_mm"]
    assert true["rms_mm"] < r1["rms_mm"] < nominal["rms_mm"]
    # the noise floor is the sensor's, whatever the mount
    assert abs(t10["floor_mm"] - true["floor_mm"]) < 0.1
    assert abs(true["placement_error_mm"]) < 0.5 < abs(nominal["placement_error_mm"])
