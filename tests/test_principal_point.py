"""The principal point checked against the base geometry (every capture here is simulated).

A cloud deprojected with cx, cy off by (du, dv) px has its depths right and every ray
turned by about atan(du / fx): ``x' = x + a z``, ``y' = y + b z``. At one range that passes
for a camera rotation, and X ends millimetres off, trusted (15 of 96 at 10-20 px before
this check; ``benchmarks/principal_point.py``). The per-axis lateral fit fits (a, b) too
(``registration.fit_principal_point``, on by default) and
:func:`lrbo_lib.intrinsics.gate_principal_point` flags a turn beyond max(floor, 3 sigma).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from lrbo_lib import intrinsics, quality
from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig, GateConfig
from lrbo_lib.depth_correction import _principal_report
from lrbo_lib.evaluation.faults import FAULTS, wrong_principal_point
from lrbo_lib.sim import simulate_capture
from lrbo_lib.sim.cell import CameraModel


def test_principal_point_gate_limits_and_words():
    g = GateConfig()
    gate = intrinsics.gate_principal_point
    assert quality.gate_principal_point is gate  # re-exported with the other gates
    assert gate(None, None, g) == "" and gate([0.1, 0.2], None, g) == ""  # not fitted
    assert gate([math.nan, 0.0], [0.1, 0.1], g) == ""
    assert gate([0.49, -0.49], [0.1, 0.1], g) == ""  # under the 0.5 deg floor
    msg = gate([1.2, -0.1], [0.1, 0.1], g)
    assert msg.startswith("the cloud's rays are turned by +1.20 deg along the image's x")
    assert "principal point (cx, cy)" in msg and "limits 0.50 / 0.50 deg" in msg
    assert "; " not in msg  # one clause in the stored reasons
    assert gate([0.0, -0.8], [0.1, 0.1], g) != ""  # either axis
    # the sigma multiple (3) takes over where the fit is loose: 1.2 deg at 1 sigma 0.45 passes
    assert gate([1.2, 0.0], [0.45, 0.1], g) == ""
    assert gate([1.2, 0.0], [0.35, 0.1], g) != ""  # 3.4 sigma
    assert "limits 1.20 / 0.50 deg" in gate([1.7, 0.0], [0.4, 0.1], g)
    off = GateConfig(max_principal_shift_deg=math.inf)
    assert gate([5.0, 5.0], [0.0, 0.0], off) == ""
    assert intrinsics.principal_limit_deg(0.2, g) == pytest.approx(0.6)


def test_checked_to_reports_the_gate_limits():
    g = GateConfig()
    out = intrinsics.checked_to({"lateral_scale_sigma": 0.001,
                                 "principal_shift_sigma_deg": [0.05, 0.3]}, g)
    assert out["principal_checked_to_deg"] == [0.5, 0.9]
    assert out["focal_checked_to_pct"] == pytest.approx(1.4)
    assert out["focal_aspect_checked_to_pct"] is None
    assert "principal_checked_to_deg" not in intrinsics.checked_to({}, g)
    assert intrinsics.checked_to({"principal_shift_sigma_deg": [math.nan, 0.1]},
                                 g)["principal_checked_to_deg"] is None


def test_principal_limit_is_in_degrees():
    with pytest.raises(ValueError, match="max_principal_shift_deg"):
        CalibrationConfig().replace(max_principal_shift_deg=200.0)
    with pytest.raises(ValueError, match="principal_shift_sigmas"):
        CalibrationConfig().replace(principal_shift_sigmas=-1.0)


@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_clean_capture_reads_no_turn(mode):
    res = calibrate_capture(simulate_capture("ur5e", mode, 1000).capture)
    q = res.quality
    assert res.ok, q.get("reason")
    assert res.error["rotation_deg"] < 0.2 and res.error["translation_mm"] < 1.0
    assert np.all(np.abs(q["principal_shift_deg"]) < 0.3)
    assert np.all(np.asarray(q["principal_shift_sigma_deg"]) > 0)
    assert q["principal_field_share"] == "not needed"  # the turn passes without it


def test_principal_point_off_ten_pixels_was_trusted_and_is_now_flagged():
    """Eye-in-hand seed 1000, cx 10 px off (fx 425): X 7.3 mm off, trusted without the
    check; with it the turn reads about 10 px and the result is flagged. X is the same:
    the check moves nothing."""
    fx = CameraModel().fx
    cap = wrong_principal_point(simulate_capture("ur5e", "eye-in-hand", 1000), shift_x=10 / fx)
    before = calibrate_capture(cap, CalibrationConfig().replace(fit_principal_point=False))
    assert before.ok and before.error["translation_mm"] > 5.0  # the hole this closes
    assert "principal_shift_deg" not in before.quality
    res = calibrate_capture(cap)
    assert not res.ok
    assert "principal point (cx, cy)" in res.quality["reason"]
    ax, ay = res.quality["principal_shift_deg"]
    assert fx * np.tan(np.radians(ax)) == pytest.approx(10.0, abs=1.5) and abs(ay) < 0.5
    assert np.allclose(res.X, before.X)


@pytest.mark.parametrize("name", ["principal_point_x_0.025", "principal_point_y_0.025"])
def test_principal_point_classes_are_registered_for_both_modes(name):
    fn, modes = FAULTS[name]
    assert set(modes) == {"eye-in-hand", "eye-to-hand"}
    cap = fn(simulate_capture("ur5e", "eye-to-hand", 1001))
    assert cap.meta["fault"]["name"] == "wrong_principal_point"


def test_a_smooth_depth_error_widens_the_shift_instead_of_flagging_a_right_answer():
    """A camera whose depth error is mostly smooth (random 0.3 of the default's, a 0.6 mm
    field): the field turns the rays too, eye-in-hand 9015 reads 1.11 deg along y on a
    right answer (0.56 mm off). Its 1-sigma takes the field's share (0.15 deg without it:
    flagged at 7 sigma), so it passes."""
    from dataclasses import replace

    from lrbo_lib.sim.cell import NoiseModel

    noise = replace(NoiseModel(), sigma_mm_at_0p5=0.3, correlated_sigma_mm=0.6)
    res = calibrate_capture(simulate_capture("ur5e", "eye-in-hand", 9015, noise=noise).capture)
    q = res.quality
    assert res.error["translation_mm"] < 1.0 and res.error["rotation_deg"] < 0.2
    assert abs(q["principal_shift_deg"][1]) > 0.8  # the field's turn, large
    assert q["principal_shift_sigma_deg"][1] > 0.3  # ... and its share in the 1-sigma
    assert q["principal_field_share"] == "included"  # computed: flagged without it
    assert res.ok, q.get("reason")


def _axes(turn_deg, sigma_deg, share):
    return SimpleNamespace(principal_shift=tuple(np.tan(np.radians(turn_deg))),
                           principal_shift_sigma=tuple(np.radians(sigma_deg)),
                           principal_field_share=share)


def test_the_field_share_is_computed_only_where_the_turn_would_be_flagged():
    """The smooth field's share of the turn's 1-sigma costs about 6% of a capture and only
    widens the gate, so it is computed only where the sandwich's 1-sigma alone flags the
    turn; the verdict equals the one with the share computed everywhere."""
    g = GateConfig()

    def never():
        raise AssertionError("the field's share was computed for a turn that passes")

    out = _principal_report(_axes([0.3, 0.0], [0.1, 0.1], never), g)
    assert out["principal_field_share"] == "not needed"
    assert out["principal_shift_sigma_deg"] == [0.1, 0.1]
    wide = np.diag(np.radians([0.4, 0.0]) ** 2)
    out = _principal_report(_axes([1.0, 0.0], [0.1, 0.1], lambda: wide), g)
    assert out["principal_field_share"] == "included"
    assert out["principal_shift_sigma_deg"][0] == pytest.approx(np.hypot(0.1, 0.4), abs=1e-4)
    assert intrinsics.gate_principal_point(out["principal_shift_deg"],
                                           out["principal_shift_sigma_deg"], g) == ""
    out = _principal_report(_axes([1.0, 0.0], [0.1, 0.1], lambda: None), g)
    assert out["principal_field_share"] == "not estimable"
    assert intrinsics.gate_principal_point(out["principal_shift_deg"],
                                           out["principal_shift_sigma_deg"], g) != ""
    rng = np.random.default_rng(7)  # the lazy verdict is the eager one
    for _ in range(300):
        turn, sig, extra = rng.uniform(-2, 2, 2), rng.uniform(0.01, 0.5, 2), rng.uniform(0, 0.5, 2)
        C = np.diag(np.radians(extra) ** 2)
        lazy = _principal_report(_axes(turn, sig, lambda C=C: C), g)
        eager = _principal_report(_axes(turn, np.hypot(sig, extra), never), GateConfig(
            max_principal_shift_deg=np.inf))
        assert (intrinsics.gate_principal_point(lazy["principal_shift_deg"],
                                                lazy["principal_shift_sigma_deg"], g) == "") == (
            intrinsics.gate_principal_point(eager["principal_shift_deg"],
                                            eager["principal_shift_sigma_deg"], g) == "")


def test_a_depth_fit_pickles_with_its_on_demand_share(monkeypatch):
    """The on-demand share is a partial of module functions, not a closure, so a DepthFit
    can leave the process (a worker pool, a cache); unpickled, it gives the same share."""
    import pickle

    import lrbo_lib.depth_correction as dc

    fits, real = [], dc.refine_icp_depth

    def spy(*args, **kw):
        fits.append(real(*args, **kw))
        return fits[-1]

    monkeypatch.setattr(dc, "refine_icp_depth", spy)
    calibrate_capture(simulate_capture("ur5e", "eye-to-hand", 1001).capture)
    shared = [f for f in fits if f.principal_field_share is not None]
    assert shared, "no depth fit with the principal turn was made"
    for fit in shared:
        back = pickle.loads(pickle.dumps(fit))
        a, b = fit.principal_field_share(), back.principal_field_share()
        assert (a is None) == (b is None)
        if a is not None:
            assert a.shape == (2, 2)
            np.testing.assert_allclose(b, a, rtol=0, atol=0)
