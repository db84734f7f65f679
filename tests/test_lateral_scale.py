"""The camera's lateral scale (focal lengths) checked against the base geometry.

A cloud deprojected with focal lengths 1 / k of the true ones has its depths right and its
rays wrong: x and y are k times too large. At one range a depth offset of about
(k - 1) x the range makes the base look as wide, so the depth model alone "corrects" it
and X ends 8-25 mm off. The depth fit with the lateral scale free tells the two apart
(:func:`lrbo_lib.registration.refine_icp_depth`, ``fit_lateral``), and the calibration
flags a lateral scale off 1 (:func:`lrbo_lib.quality.gate_lateral_scale`). Every capture
here is simulated.
"""

from __future__ import annotations

import math

import pytest

from lrbo_lib import quality as q
from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig, GateConfig
from lrbo_lib.evaluation.faults import wrong_intrinsics
from lrbo_lib.sim import simulate_capture


def test_lateral_scale_gate_limits_and_words():
    g = GateConfig()
    assert q.gate_lateral_scale(math.nan, math.nan, g) == ""  # not fitted: nothing to say
    assert q.gate_lateral_scale(1.0 + 0.9 * g.max_lateral_scale_error, 0.001, g) == ""
    msg = q.gate_lateral_scale(1.03, 0.002, g)
    assert "+3.0% wider" in msg and "focal lengths" in msg
    assert f"limit {100 * g.max_lateral_scale_error:.1f}%" in msg
    assert "narrower" not in q.gate_lateral_scale(0.97, 0.002, g)
    assert q.gate_lateral_scale(0.97, 0.002, g).startswith("the cloud is -3.0%")
    # the sigma multiple takes over where the fit is loose: 3% at 1 sigma 1% passes
    assert q.gate_lateral_scale(1.03, 0.01, g) == ""
    assert "limit 2.0%" in q.gate_lateral_scale(1.03, 0.005, g)
    off = GateConfig(max_lateral_scale_error=math.inf)
    assert q.gate_lateral_scale(1.2, 0.0, off) == ""


def test_per_axis_lateral_scale_gate_limits_and_words():
    """When the one k passes, k_x - k_y is checked like it, with its own 1-sigma; a common
    shift of both (the one k's business, or a smooth depth error) is not held against it."""
    g = GateConfig()
    assert q.gate_lateral_scale(1.0, 0.002, g, (1.005, 0.995), 0.003) == ""
    assert q.gate_lateral_scale(0.99, 0.002, g, (0.985, 0.988), 0.003) == ""  # both alike
    msg = q.gate_lateral_scale(1.0, 0.002, g, (1.028, 0.969), 0.003)
    assert msg.startswith("the cloud is +5.9% wider along the image's x than along its y")
    assert "fx and fy" in msg and "limit 1.4%" in msg
    assert "limit 2.0%" in q.gate_lateral_scale(1.0, 0.002, g, (1.0, 1.03), 0.005)
    assert q.gate_lateral_scale(1.0, 0.002, g, (1.03, 1.0), 0.01) == ""  # 3 sigma
    assert "across the image" in q.gate_lateral_scale(1.03, 0.002, g, (1.03, 1.0), 0.001)
    assert q.gate_lateral_scale(1.0, 0.002, g, (math.nan, math.nan), 0.001) == ""
    assert q.gate_lateral_scale(1.0, 0.002, g, (1.03, 1.0), None) == ""  # not fitted


def test_lateral_scale_limit_is_a_share():
    with pytest.raises(ValueError, match="max_lateral_scale_error"):
        CalibrationConfig().replace(max_lateral_scale_error=1.5)  # percent given for a share
    with pytest.raises(ValueError, match="lateral_scale_sigmas"):
        CalibrationConfig().replace(lateral_scale_sigmas=-1.0)


@pytest.mark.parametrize("mode,seed", [("eye-in-hand", 8000), ("eye-to-hand", 8001)])
def test_focal_lengths_off_on_a_pedestal_are_flagged_by_the_lateral_scale(mode, seed):
    """The robot on a pedestal (no surface around the base to check an offset against):
    focal lengths 3% short were corrected as a +13-16 mm depth offset and reported ok,
    17-18 mm off, before the lateral scale was fitted (simulated, these seeds). Now the
    lateral scale reads about 1.03 and the result is flagged; with that gate off the same
    answer is trusted and wrong, so the gate is what catches it. The clean capture stays
    trusted and right, its lateral scale within 1% of 1."""
    sim = simulate_capture("ur5e", mode, seed, mount="pedestal")
    clean = calibrate_capture(sim.capture)
    assert clean.ok, clean.quality["reason"]
    assert clean.error["translation_mm"] < 2 and abs(clean.quality["lateral_scale"] - 1) < 0.01
    wrong = calibrate_capture(wrong_intrinsics(sim, lateral_scale=1.03))
    assert wrong.error["translation_mm"] > 10
    assert not wrong.ok and "wider across the image" in wrong.quality["reason"]
    assert wrong.quality["lateral_scale"] == pytest.approx(1.03, abs=0.01)
    gate_off = calibrate_capture(wrong_intrinsics(sim, lateral_scale=1.03),
                                 CalibrationConfig().replace(max_lateral_scale_error=math.inf))
    assert gate_off.ok and gate_off.error["translation_mm"] > 10  # the hole it closes


def test_focal_lengths_off_apart_are_flagged_by_the_per_axis_lateral_scale():
    """fx 3% short and fy 3% long (x times 1.03, y times 0.97): one k reads 0.989 +- 0.008
    and passes, and the answer was trusted, 9.6 mm off (simulated eye-in-hand seed 2001,
    before the per-axis fit). Per axis the lateral scales read about 1.03 and 0.97 and the
    result is flagged; with the lateral gate off it is trusted and wrong again."""
    sim = simulate_capture("ur5e", "eye-in-hand", 2001)
    clean = calibrate_capture(sim.capture)
    assert clean.ok and clean.error["translation_mm"] < 2
    assert all(abs(k - 1) < 0.01 for k in clean.quality["lateral_scale_xy"])
    cap = wrong_intrinsics(sim, lateral_scale=1.03, lateral_scale_y=0.97)
    wrong = calibrate_capture(cap)
    assert wrong.error["translation_mm"] > 5
    assert abs(wrong.quality["lateral_scale"] - 1) < 0.014  # one k does not see it
    assert wrong.quality["lateral_scale_xy"] == pytest.approx((1.03, 0.97), abs=0.006)
    assert not wrong.ok and "along the image's x than along its y" in wrong.quality["reason"]
    gate_off = calibrate_capture(cap, CalibrationConfig().replace(max_lateral_scale_error=math.inf))
    assert gate_off.ok and gate_off.error["translation_mm"] > 5  # the hole it closes
    # how finely the focal lengths were checked is reported: the gate's own limits
    g, cq = GateConfig(), clean.quality
    assert cq["focal_checked_to_pct"] == pytest.approx(
        100 * q.lateral_limit(cq["lateral_scale_sigma"], g), abs=0.006)
    assert cq["focal_aspect_checked_to_pct"] == pytest.approx(
        100 * q.lateral_limit(cq["lateral_aspect_sigma"], g), abs=0.006)
    assert cq["focal_checked_to_pct"] >= 1.4 and cq["focal_aspect_checked_to_pct"] >= 1.4
    assert gate_off.quality["focal_checked_to_pct"] is None  # the gate off checks nothing


def test_lateral_limit_is_the_floor_or_the_sigma_multiple():
    """A loose fit (a far or small view of the base) widens what passes, and says so."""
    g = GateConfig()
    assert q.lateral_limit(0.001, g) == pytest.approx(0.014)
    assert q.lateral_limit(0.006, g) == pytest.approx(0.024)
    assert q.lateral_limit(0.001, GateConfig(max_lateral_scale_error=math.inf)) == math.inf
