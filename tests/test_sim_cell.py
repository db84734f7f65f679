"""Tests for lrbo_lib.sim.cell: camera model, noise statistics, occlusion, determinism and
the ground truth of simulated captures. All data here is simulated."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from lrbo_lib import robots
from lrbo_lib.sim import cell
from lrbo_lib.sim.cell import CameraModel, NoiseModel, Scene, render
from lrbo_lib.transforms import make_transform, ur_pose_from_transform

#: only the random depth noise (item 1 of the noise model), nothing else
WHITE_NOISE = NoiseModel(sigma_mm_at_0p5=1.0, correlated_sigma_mm=0, flying_pixel_prob=0,
                         dropout_prob=0, dropout_black_prob=0, grazing_cos=0)
N_PIXELS = 640 * 480


def _add_box(scene, extents, centre, label=5, black=False, R=None):
    m = trimesh.creation.box(extents=extents, transform=make_transform(R, centre))
    scene.add(m.vertices, m.faces, label, black=black)
    return scene


def _wall(dist, black=False):
    """A 4 m x 4 m wall whose front face is at camera depth ``dist`` (camera = base frame)."""
    return _add_box(Scene(), [4.0, 4.0, 0.02], [0, 0, dist + 0.01], black=black)


def _render(scene, noise, seed=0):
    return render(scene, np.eye(4), CameraModel(), noise, np.random.default_rng(seed))


# ---------------------------------------------------------------------------- camera model
def test_camera_intrinsics_from_fov():
    cam = CameraModel()
    assert (cam.width, cam.height) == (640, 480)
    assert cam.fx == pytest.approx(320 / np.tan(np.radians(37)), rel=1e-12)
    assert cam.fy == pytest.approx(240 / np.tan(np.radians(25)), rel=1e-12)
    assert cam.fx == pytest.approx(424.66, abs=0.01)
    assert cam.fy == pytest.approx(514.68, abs=0.01)
    assert (cam.cx, cam.cy) == (319.5, 239.5)
    # the outer pixel borders (u = -0.5 and u = 639.5) span the full 74 x 50 degrees
    assert 2 * np.degrees(np.arctan((639.5 - cam.cx) / cam.fx)) == pytest.approx(74.0)
    assert 2 * np.degrees(np.arctan((479.5 - cam.cy) / cam.fy)) == pytest.approx(50.0)
    d = cam.ray_directions_cam()
    assert d.shape == (480, 640, 3)
    np.testing.assert_array_equal(d[..., 2], 1.0)
    # OpenCV: x right (columns), y down (rows)
    assert d[0, -1, 0] > 0 and d[-1, 0, 1] > 0 and d[0, 0, 0] < 0 and d[0, 0, 1] < 0


# ------------------------------------------------------------------------------ noise model
@pytest.mark.parametrize("dist, sigma_mm", [(0.5, 1.0), (1.0, 4.0)])
def test_depth_noise_grows_with_z_squared(dist, sigma_mm):
    scan = _render(_wall(dist), WHITE_NOISE)
    assert len(scan.points_cam) == N_PIXELS  # nothing dropped
    dz = 1000 * (scan.points_cam[:, 2] - dist)
    assert np.std(dz) == pytest.approx(sigma_mm, rel=0.05)
    assert abs(np.mean(dz)) < 0.05 * sigma_mm  # unbiased
    # the noise is per pixel: neighbours are uncorrelated
    img = scan.depth_m - dist
    assert abs(np.corrcoef(img[:, :-1].ravel(), img[:, 1:].ravel())[0, 1]) < 0.02


def test_correlated_noise_is_smooth():
    noise = replace(WHITE_NOISE, sigma_mm_at_0p5=0.0, correlated_sigma_mm=1.0)
    scan = _render(_wall(0.5), noise)
    img = scan.depth_m - 0.5
    assert 0.2e-3 < np.std(img) < 2e-3
    assert np.corrcoef(img[:, :-1].ravel(), img[:, 1:].ravel())[0, 1] > 0.95


def test_ideal_noise_gives_exact_depth():
    scan = _render(_wall(0.7), NoiseModel.ideal())
    assert len(scan.points_cam) == N_PIXELS
    np.testing.assert_allclose(scan.points_cam[:, 2], 0.7, atol=1e-6)
    np.testing.assert_allclose(scan.depth_m, 0.7, atol=1e-6)


def test_scan_fields_are_consistent():
    scan = _render(_wall(0.8), replace(WHITE_NOISE, dropout_prob=0.2))
    n = len(scan.points_cam)
    assert 0.75 * N_PIXELS < n < 0.85 * N_PIXELS  # 20 % dropped
    assert scan.labels.shape == (n,) and scan.labels.dtype == np.int8
    assert np.all(scan.labels == cell.LABELS["wall"])
    rows, cols = scan.pixels.T
    rays = CameraModel().ray_directions_cam()[rows, cols]
    np.testing.assert_allclose(scan.points_cam, rays * scan.depth_m[rows, cols, None], atol=1e-12)
    assert np.count_nonzero(scan.depth_m) == n


def test_black_surfaces_drop_more_points():
    noise = replace(WHITE_NOISE, dropout_black_prob=0.3)
    grey = _render(_wall(0.6), noise)
    black = _render(_wall(0.6, black=True), noise)
    assert len(grey.points_cam) == N_PIXELS
    # expected survivors: 1 - 0.3 (1.5 - cos(incidence)) per pixel
    d = CameraModel().ray_directions_cam()
    cos_inc = 1.0 / np.linalg.norm(d, axis=-1)
    expected = np.sum(1.0 - 0.3 * (1.5 - cos_inc))
    assert len(black.points_cam) == pytest.approx(expected, rel=0.01)
    assert len(black.points_cam) < 0.9 * len(grey.points_cam)
    # more loss at oblique incidence (image corners) than in the centre
    kept = black.depth_m > 0
    centre = kept[200:280, 280:360].mean()
    corners = np.concatenate([kept[:60, :60].ravel(), kept[-60:, -60:].ravel()]).mean()
    assert corners < centre - 0.02


def test_grazing_surfaces_are_dropped():
    # a floor seen at a shallow angle: cos(incidence) falls below grazing_cos far away
    scene = _add_box(Scene(), [4.0, 0.02, 4.0], [0, 0.3, 1.5])  # horizontal plane 0.3 m below
    kept_all = _render(scene, replace(WHITE_NOISE, sigma_mm_at_0p5=0.0))
    kept_some = _render(scene, replace(WHITE_NOISE, sigma_mm_at_0p5=0.0, grazing_cos=0.4))
    assert 0 < len(kept_some.points_cam) < len(kept_all.points_cam)
    # the kept points are those with |cos| >= 0.4: here cos = y / range on the plane y = 0.29
    p = kept_some.points_cam
    assert np.all(np.abs(p[:, 1]) / np.linalg.norm(p, axis=1) >= 0.4 - 1e-6)


def test_systematic_depth_error():
    noise = replace(NoiseModel.ideal(), depth_scale=1.02, depth_offset_m=0.003)
    scan = _render(_wall(0.6), noise)
    np.testing.assert_allclose(scan.points_cam[:, 2], 1.02 * 0.6 + 0.003, atol=1e-6)
    # the defaults are unbiased
    assert NoiseModel().depth_scale == 1.0 and NoiseModel().depth_offset_m == 0.0


def test_noise_scaled():
    n = NoiseModel().scaled(2.0)
    assert n.sigma_mm_at_0p5 == 2.0 and n.correlated_sigma_mm == pytest.approx(0.6)
    assert n.dropout_prob == NoiseModel().dropout_prob


def test_flying_pixels_at_depth_edges():
    """A 0.3 m square 0.49 m away in front of a wall at 1 m: with flying_pixel_prob = 1 the
    pixels along the square's outline (and only there) land between the two depths."""
    scene = _add_box(_wall(1.0), [0.3, 0.3, 0.02], [0, 0, 0.5], label=4)
    clean = _render(scene, NoiseModel.ideal())
    fly = _render(scene, replace(NoiseModel.ideal(), flying_pixel_prob=1.0))
    assert not np.any((clean.depth_m > 0.5) & (clean.depth_m < 0.99))
    between = (fly.depth_m > 0.5) & (fly.depth_m < 0.99)
    assert 500 < between.sum() < 5000
    changed = fly.depth_m != clean.depth_m
    assert changed.sum() >= between.sum()
    cam = CameraModel()
    rows, cols = np.nonzero(changed)  # every moved pixel lies on the square's outline
    du, dv = np.abs(cols - cam.cx), np.abs(rows - cam.cy)
    u_edge, v_edge = cam.fx * 0.15 / 0.49, cam.fy * 0.15 / 0.49
    on_outline = (((np.abs(du - u_edge) < 2) & (dv < v_edge + 2))
                  | ((np.abs(dv - v_edge) < 2) & (du < u_edge + 2)))
    assert np.all(on_outline)


# --------------------------------------------------------------------------- range, occlusion
@pytest.mark.parametrize("dist", [0.25, 1.6])
def test_out_of_range_walls_give_no_points(dist):
    assert len(_render(_wall(dist), NoiseModel.ideal()).points_cam) == 0


def test_range_filter_cuts_a_tilted_plane():
    # a plane tilted 60 degrees about x, seen at depths of about 0.28 to 2.6 m
    c, s = np.cos(np.radians(60)), np.sin(np.radians(60))
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    scene = _add_box(Scene(), [4.0, 6.0, 0.02], [0, 0, 0.5], R=R)
    scan = _render(scene, NoiseModel.ideal())
    z = scan.points_cam[:, 2]
    assert len(z) > 10000
    assert z.min() >= 0.3 and z.max() <= 1.5
    assert z.min() < 0.32 and z.max() > 1.48  # the cut, not the geometry, bounds the depths


def test_hidden_surfaces_are_hidden():
    back = _add_box(_wall(1.4), [0.1, 0.1, 0.1], [0, 0, 0.9], label=3)
    front_and_back = _add_box(_add_box(_wall(1.4), [0.1, 0.1, 0.1], [0, 0, 0.9], label=3),
                              [0.3, 0.3, 0.05], [0, 0, 0.6], label=4)
    seen = _render(back, NoiseModel.ideal())
    assert np.sum(seen.labels == 3) > 1000  # visible on its own
    hidden = _render(front_and_back, NoiseModel.ideal())
    assert np.sum(hidden.labels == 3) == 0
    front = hidden.points_cam[hidden.labels == 4]
    assert len(front) > 10000
    np.testing.assert_allclose(front[:, 2], 0.575, atol=1e-5)  # the front face only


# -------------------------------------------------------------------- simulated captures
def test_simulate_capture_is_deterministic():
    a = cell.simulate_capture(seed=1)
    b = cell.simulate_capture(seed=1)
    c = cell.simulate_capture(seed=7)
    np.testing.assert_array_equal(a.capture.points_cam, b.capture.points_cam)
    np.testing.assert_array_equal(a.scan.labels, b.scan.labels)
    np.testing.assert_array_equal(a.capture.joints_rad, b.capture.joints_rad)
    np.testing.assert_array_equal(a.T_base_cam, b.T_base_cam)
    assert not np.array_equal(a.capture.joints_rad, c.capture.joints_rad)
    assert a.capture.points_cam.shape != c.capture.points_cam.shape or not np.array_equal(
        a.capture.points_cam, c.capture.points_cam)
    assert not np.allclose(a.T_base_cam, c.T_base_cam)


def test_render_noise_is_seeded():
    scene = _wall(0.8)
    a, b = _render(scene, NoiseModel(), seed=3), _render(scene, NoiseModel(), seed=3)
    c = _render(scene, NoiseModel(), seed=4)
    np.testing.assert_array_equal(a.points_cam, b.points_cam)
    assert not np.array_equal(a.depth_m, c.depth_m)


def test_eye_to_hand_capture_ground_truth():
    sim = cell.simulate_capture(mode="eye-to-hand", seed=1)
    cap = sim.capture
    np.testing.assert_array_equal(cap.ground_truth["T_base_cam"], sim.T_base_cam)
    model = robots.get_robot("ur5e")
    np.testing.assert_allclose(cap.tcp_pose, ur_pose_from_transform(model.fk(cap.joints_rad)),
                               atol=1e-12)
    assert cap.meta["simulated"] is True and cap.meta["seed"] == 1
    assert np.sum(sim.scan.labels == cell.LABELS["base"]) >= 1500
    assert cap.points_cam.shape == sim.scan.points_cam.shape


def test_eye_in_hand_capture_ground_truth():
    """The labelled base points of a noise-free eye-in-hand capture lie on the posed base
    model once mapped by T_base_flange @ T_flange_cam."""
    sim = cell.simulate_capture(mode="eye-in-hand", seed=3, noise=NoiseModel.ideal())
    cap = sim.capture
    gt = cap.ground_truth["T_flange_cam"]
    np.testing.assert_allclose(sim.T_base_cam, cap.T_base_flange() @ gt, atol=1e-9)
    np.testing.assert_allclose(sim.T_base_cam, robots.get_robot("ur5e").fk(cap.joints_rad) @ gt,
                               atol=1e-9)
    # a plausible flange mount: 4-9 cm off the flange axis
    assert 0.04 <= np.hypot(gt[0, 3], gt[1, 3]) <= 0.1
    base = sim.scan.points_cam[sim.scan.labels == cell.LABELS["base"]]
    base_in_base = base @ sim.T_base_cam[:3, :3].T + sim.T_base_cam[:3, 3]
    model, _ = robots.reference_cloud("ur5e", cap.joints_rad, links=("base", "shoulder_link"))
    d, _ = cKDTree(model).query(base_in_base)
    assert len(base) >= 1500
    assert np.median(d) < 0.0015 and np.percentile(d, 99) < 0.003


def test_eye_to_hand_camera_distance_in_range():
    """The issue's fixed camera: 0.5-1.2 m from the base frame origin."""
    dists = [np.linalg.norm(cell.simulate_capture(mode="eye-to-hand", seed=s)
                            .T_base_cam[:3, 3]) for s in range(6)]
    assert all(0.5 <= d <= 1.2 for d in dists), dists


def test_base_visible_fraction():
    sim = cell.simulate_capture(mode="eye-to-hand", seed=1, clutter=False)
    full = cell.base_visible_fraction(sim.scene, sim.T_base_cam)
    assert 0.0 < full <= 1.0
    assert sim.capture.meta["base_visible_fraction"] == pytest.approx(full, abs=1e-4)
    # a large box right in front of the lens hides everything
    cam = sim.T_base_cam
    blocker = trimesh.creation.box(extents=[2.0, 2.0, 0.01],
                                   transform=cam @ make_transform(None, [0, 0, 0.35]))
    hidden = Scene(list(sim.scene.vertices) + [blocker.vertices],
                   list(sim.scene.faces) + [blocker.faces], list(sim.scene.labels) + [4],
                   list(sim.scene.black) + [False], list(sim.scene.names) + ["blocker"])
    assert cell.base_visible_fraction(hidden, cam) == 0.0
    # half of the image blocked: the fraction drops but stays in [0, 1]
    half = trimesh.creation.box(extents=[2.0, 2.0, 0.01],
                                transform=cam @ make_transform(None, [1.0, 0, 0.35]))
    part = Scene(list(sim.scene.vertices) + [half.vertices],
                 list(sim.scene.faces) + [half.faces], list(sim.scene.labels) + [4],
                 list(sim.scene.black) + [False], list(sim.scene.names) + ["half"])
    assert 0.0 <= cell.base_visible_fraction(part, cam) <= full


def test_simulate_capture_errors():
    with pytest.raises(ValueError, match="mode must be 'eye-in-hand' or 'eye-to-hand'"):
        cell.simulate_capture(mode="eye_in_hand")
    with pytest.raises(ValueError, match="has no meshes"):
        cell.simulate_capture(robot="ur10e")


def test_pedestal_mount_leaves_no_table_around_the_base():
    """mount="pedestal": the only surface at z = 0 is the 0.3 m column top; the floor and
    the clutter are 0.8 m below; the same seed on the table keeps its own scene."""
    sim = cell.simulate_capture(mode="eye-to-hand", seed=1000, mount="pedestal",
                                noise=NoiseModel.ideal())
    assert sim.capture.meta["mount"] == "pedestal"
    T = sim.T_base_cam
    P = sim.scan.points_cam @ T[:3, :3].T + T[:3, 3]  # base frame
    lab = sim.scan.labels
    surface = P[(lab == cell.LABELS["table"]) & (np.abs(P[:, 2]) < 0.005)]
    assert len(surface) > 100
    half = cell.PEDESTAL_SIZE_M / 2 + 1e-6
    assert np.all(np.abs(surface[:, :2]) <= half)
    clutter = P[lab == cell.LABELS["clutter"]]
    if len(clutter):
        assert clutter[:, 2].max() < -cell.PEDESTAL_HEIGHT_M + 0.41
    table = cell.simulate_capture(mode="eye-to-hand", seed=1000, noise=NoiseModel.ideal())
    assert "mount" not in table.capture.meta
    flat = (table.scan.labels == cell.LABELS["table"])
    Pt = table.scan.points_cam @ table.T_base_cam[:3, :3].T + table.T_base_cam[:3, 3]
    assert np.abs(Pt[flat, :2]).max() > 0.3  # the table reaches well beyond a pedestal
    with pytest.raises(ValueError, match="mount must be one of"):
        cell.simulate_capture(mode="eye-to-hand", seed=1, mount="wall")
