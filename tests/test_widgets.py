"""Tests for lrbo_lib.widgets.CalibrationPanel, driven from code as a click would.

All captures here are simulated."""

import numpy as np
import pytest

pytest.importorskip("ipywidgets")

from lrbo_lib import DETECTORS, METHODS, CalibrationConfig, calibrate_capture  # noqa: E402
from lrbo_lib.sim.cell import simulate_capture  # noqa: E402
from lrbo_lib.widgets import CalibrationPanel  # noqa: E402


@pytest.fixture(scope="module")
def panel():
    return CalibrationPanel(simulated=[("eye-to-hand", 1), ("eye-in-hand", 0)])


def test_panel_runs_on_creation(panel):
    assert panel.runs == 1 and panel.result is not None
    assert panel.result.ok
    assert panel.result.error["rotation_deg"] < 1.0 and panel.result.error["translation_mm"] < 5.0
    html = panel.table.value
    assert "lrbo-result-table" in html and "simulated" in html and "yaw-search" in html
    assert set(panel.controls) == {"capture", "method", "detector", "noise", "icp_coarse_mm",
                                   "icp_fine_mm"}
    assert list(panel.controls["method"].options) == list(METHODS)
    assert list(panel.controls["detector"].options) == list(DETECTORS)


def test_control_change_reruns_and_updates_table(panel):
    runs, before = panel.runs, panel.table.value
    panel.controls["method"].value = "fpfh-ransac"
    assert panel.runs == runs + 1
    assert panel.result.quality["method"] == "fpfh-ransac"
    assert panel.table.value != before and "fpfh-ransac" in panel.table.value
    panel.controls["method"].value = "yaw-search"
    assert panel.result.quality["method"] == "yaw-search"


def test_icp_sliders_map_to_config(panel):
    panel.controls["icp_coarse_mm"].value = 8.0
    panel.controls["icp_fine_mm"].value = 2.5
    cfg = panel.config()
    assert cfg.registration.icp_final == ((0.008, 30), (0.0025, 30))
    assert cfg.method == panel.controls["method"].value
    assert cfg.detector == panel.controls["detector"].value
    panel.controls["icp_coarse_mm"].value = 6.0
    panel.controls["icp_fine_mm"].value = 3.0
    assert panel.config() == CalibrationConfig()  # the default controls: the default config


def test_capture_pick_and_noise(panel):
    panel.controls["capture"].value = "simulated eye-in-hand seed 0"
    assert panel.capture.mode == "eye-in-hand" and panel.result.x_name == "T_flange_cam"
    clean = panel.capture
    panel.controls["noise"].value = 2.0
    noisy = panel.capture
    assert noisy is not clean
    np.testing.assert_array_equal(noisy.joints_rad, clean.joints_rad)  # same viewpoint
    assert noisy.meta["noise"]["sigma_mm_at_0p5"] == 2.0
    panel.controls["noise"].value = 1.0
    assert panel.capture is clean  # cached, not re-simulated


def test_recorded_captures_disable_noise():
    cap = simulate_capture("ur5e", "eye-to-hand", seed=1).capture
    p = CalibrationPanel(captures={"my capture": cap})
    assert p.controls["noise"].disabled
    assert p.capture is cap
    ref = calibrate_capture(cap)
    np.testing.assert_allclose(p.result.X, ref.X, atol=1e-9)


def test_panel_errors():
    with pytest.raises(ValueError, match="noise_levels must include 1.0"):
        CalibrationPanel(noise_levels=(0.5, 2.0))
    with pytest.raises(ValueError, match="unknown detector"):
        CalibrationConfig().replace(detector="magic")


def test_layer_toggle_redraws_without_rerun(panel):
    runs = panel.runs
    panel.layers.value = ("scan", "frames")
    assert panel.runs == runs  # no recalibration
    vis = panel.visible
    assert vis["scan"] and not vis["roi"] and not vis["model"]
    assert all(v for n, v in vis.items() if n.startswith("frame_"))
    panel.layers.value = ("scan", "roi", "model", "frames")
    assert all(panel.visible[n] for n in ("scan", "roi", "model"))
