"""Tests for lrbo_lib.viz: off-screen rendering of the simulated scene and the backend rule."""

import os

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pv = pytest.importorskip("pyvista")
viz = pytest.importorskip("lrbo_lib.viz")

from lrbo_lib.calibration import calibrate_capture  # noqa: E402
from lrbo_lib.sim.cell import simulate_capture  # noqa: E402


@pytest.fixture(scope="module")
def calibrated():
    sim = simulate_capture("ur5e", "eye-to-hand", seed=1)
    return sim, calibrate_capture(sim.capture)


def _green_pixels(img):
    r, g, b = (img[..., k].astype(int) for k in range(3))
    return int(np.sum((g > r + 60) & (g > b + 60)))


def test_scene_screenshot_shows_roi(calibrated, tmp_path):
    sim, result = calibrated
    assert result.ok
    points_before = sim.capture.points_cam.copy()
    pl = viz.result_plotter(sim.capture, result, off_screen=True)
    try:
        img = viz.screenshot(pl, tmp_path / "scene.png")
        assert (tmp_path / "scene.png").stat().st_size > 1000
        assert img.shape == (650, 900, 3) and img.dtype == np.uint8
        assert img.std() > 20  # not a blank image
        with_roi = _green_pixels(img)
        assert with_roi > 5000
        # the green comes from the ROI layer (not only the y axes): hide it and compare
        pl.actors["roi"].SetVisibility(False)
        assert _green_pixels(viz.screenshot(pl)) < 0.5 * with_roi
    finally:
        pl.close()
    np.testing.assert_array_equal(sim.capture.points_cam, points_before)


def test_scene_layers_are_named(calibrated):
    sim, result = calibrated
    pl = viz.result_plotter(sim.capture, result, off_screen=True)
    try:
        for name in ("scan", "roi", "model", "frame_labels-labels", "title", "legend"):
            assert name in pl.actors
        for frame in ("cam", "base", "flange"):
            assert all(f"frame_{frame}_{a}" in pl.actors for a in "xyz")
        assert viz.add_layer_toggles(pl) == ["scan", "roi", "model"]
    finally:
        pl.close()


def test_scan_only_and_bad_shape():
    pts = np.random.default_rng(0).uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.0], (500, 3))
    pl = viz.scene_plotter(pts, off_screen=True)
    try:
        assert "scan" in pl.actors and "roi" not in pl.actors and "model" not in pl.actors
        assert "frame_cam_z" in pl.actors and "frame_base_z" not in pl.actors
    finally:
        pl.close()
    with pytest.raises(ValueError, match=r"points_cam must have shape \(N, 3\)"):
        viz.scene_plotter(pts[:, :2], off_screen=True)


def test_failed_result_draws_scan_and_roi_only(calibrated):
    sim, result = calibrated
    from dataclasses import replace

    nan = np.full((4, 4), np.nan)
    failed = replace(result, X=nan, T_cam_base=nan, quality={"ok": False, "reason": "test"})
    pl = viz.result_plotter(sim.capture, failed, off_screen=True)
    try:
        assert "model" not in pl.actors and "frame_base_x" not in pl.actors
        assert "NOT TRUSTED" in pl.actors["title"].get_text(2)
    finally:
        pl.close()


def test_depth_image_figure(calibrated):
    sim, _ = calibrated
    fig = viz.depth_image_figure(sim.scan)
    assert len(fig.axes) == 4  # two images, two colour bars
    assert "simulated" in fig._suptitle.get_text()


def test_backend_static_when_requested(monkeypatch):
    monkeypatch.setenv("LRBO_VIZ_STATIC", "1")
    monkeypatch.setattr(viz, "_in_jupyter_kernel", lambda: True)
    assert viz.jupyter_backend() == "static"


@pytest.mark.parametrize("env", ["LRBO_VIZ_STATIC", "PYVISTA_OFF_SCREEN", "CI",
                                 "PYTEST_CURRENT_TEST", None])
def test_backend_rule(monkeypatch, env):
    for name in ("LRBO_VIZ_STATIC", "PYVISTA_OFF_SCREEN", "CI", "PYTEST_CURRENT_TEST"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(viz, "_in_jupyter_kernel", lambda: True)
    if env is None:
        assert viz.jupyter_backend() == "client"  # a live JupyterLab kernel
        monkeypatch.setattr(viz, "_in_jupyter_kernel", lambda: False)
    else:
        monkeypatch.setenv(env, "true")
    assert viz.jupyter_backend() == "static"


def test_set_backend_static(monkeypatch):
    monkeypatch.setattr(pv, "OFF_SCREEN", False)
    monkeypatch.setattr(pv.global_theme, "jupyter_backend", pv.global_theme.jupyter_backend)
    monkeypatch.setattr(viz, "_backend", viz._backend)
    monkeypatch.setenv("LRBO_VIZ_STATIC", "1")
    assert viz.set_backend() == "static"
    assert pv.OFF_SCREEN is True
    assert pv.global_theme.jupyter_backend == "static"
    with pytest.raises(ValueError, match="mode must be 'static' or 'client'"):
        viz.set_backend("html")


def test_detection_plotter_draws_best_candidate():
    from lrbo_lib.boxes import OrientedBox
    from lrbo_lib.detection import BaseCandidate, Detection
    from lrbo_lib.transforms import make_transform

    pts = np.random.default_rng(0).uniform([-0.3, -0.3, 0.5], [0.3, 0.3, 1.0], (2000, 3))
    box = OrientedBox(make_transform(np.eye(3), [0.0, 0.0, 0.75]), [0.15, 0.15, 0.2])
    cand = BaseCandidate(np.array([0.0, 0.1, 0.8]), np.array([0.0, -1.0, 0.0]),
                         np.arange(100), 0.9, box=box)
    det = Detection(True, "", [cand], detector="learned")
    pl = viz.detection_plotter(pts, det, box_true=box, off_screen=True)
    try:
        assert {"scan", "roi", "box", "box_true", "legend"} <= set(pl.actors)
    finally:
        pl.close()
    # the geometric circle detector fits no box: ROI only
    no_box = Detection(True, "", [BaseCandidate(cand.centre_cam, cand.normal_cam,
                                                cand.roi_index, 12.0)], detector="geometric")
    pl = viz.detection_plotter(pts, no_box, off_screen=True)
    try:
        assert "roi" in pl.actors and "box" not in pl.actors
    finally:
        pl.close()
    pl = viz.detection_plotter(pts, Detection(False, "no support plane"), off_screen=True)
    try:
        assert "roi" not in pl.actors and "box" not in pl.actors
        assert "no support plane" in pl.actors["title"].get_text(2)
    finally:
        pl.close()
