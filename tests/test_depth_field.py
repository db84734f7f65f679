"""A camera whose depth error is mostly low-frequency: the predicted error must see it.

The sandwich covariance of the final fit treats depth noise as independent from point to
point; a smooth depth error (structured-light wobble) moves regions of the base together
and does not average. The fit reads that error's amplitude from its residuals
(``lrbo_lib.registration.depth.correlated_field_covariance``) and the predicted-error
gate takes the larger prediction (``GateConfig.depth_field_error``). Simulated captures.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig
from lrbo_lib.sim.cell import NoiseModel, simulate_capture

#: 0.3x the default camera's random noise, 2x its smooth field
SMOOTH = replace(NoiseModel(), sigma_mm_at_0p5=0.3, correlated_sigma_mm=0.6)


def _config(field: bool) -> CalibrationConfig:
    return CalibrationConfig().replace(depth_field_error=field)


@pytest.fixture(scope="module")
def smooth_far():
    """Eye-to-hand seed 1034 (base 1.19 m away) seen by the smooth-error camera."""
    return simulate_capture("ur5e", "eye-to-hand", 1034, noise=SMOOTH).capture


def test_a_smooth_depth_error_is_flagged_where_the_sandwich_passed_a_wrong_answer(smooth_far):
    """Fitted without the forearm, as when the hole was found (with it, the default, the
    answer is flagged or right either way)."""
    default = calibrate_capture(smooth_far)
    if default.ok:
        assert default.error["translation_mm"] <= 5.0 and default.error["rotation_deg"] <= 1.0
    before = calibrate_capture(smooth_far, _config(False).replace(fit_forearm=False))
    assert before.ok  # the hole: the sandwich alone predicts about 1.3 mm ...
    assert before.error["translation_mm"] > 5.0  # ... for an X 7 mm off
    assert before.quality["predicted_error"]["translation_mm"] < 2.0
    after = calibrate_capture(smooth_far, _config(True).replace(fit_forearm=False))
    assert not after.ok
    assert "predicted error of X too large" in after.quality["reason"]
    q = after.quality
    assert q["predicted_error"] == q["predicted_error_field"]  # the field's is the larger
    assert q["predicted_error"]["translation_mm"] > 3.0
    assert q["depth_field_sigma_mm_at_0p5"] > 0.1 and q["depth_field_cells"] >= 10
    assert q["uncertainty"]["method"].startswith("low-frequency depth error")
    # the same X either way: only the gate and the reported uncertainty differ
    assert after.error == before.error


def test_on_the_default_camera_the_sandwich_prediction_stands():
    """Seed 1034 with the default noise: the sandwich predicts more than the field, so the
    gated prediction and the reported uncertainty are the sandwich's, as before."""
    cap = simulate_capture("ur5e", "eye-to-hand", 1034).capture
    on, off = calibrate_capture(cap, _config(True)), calibrate_capture(cap, _config(False))
    assert on.quality["predicted_error_field"]["translation_mm"] < \
        on.quality["predicted_error"]["translation_mm"]
    assert on.quality["predicted_error"] == off.quality["predicted_error"]
    assert on.quality["uncertainty"] == off.quality["uncertainty"]
    assert on.ok == off.ok and on.quality["reason"] == off.quality["reason"]


def test_fusing_shots_does_not_shrink_the_smooth_error(smooth_far):
    """A cloud fused from 10 shots: the sandwich's covariance is put back at one shot's
    (x10); the field's is read from the fused residuals and is not scaled."""
    fused = replace(smooth_far, meta={**smooth_far.meta, "n_clouds_fused": 10})
    a, b = calibrate_capture(smooth_far), calibrate_capture(fused)
    assert b.quality["predicted_error_field"] == a.quality["predicted_error_field"]
    assert not b.ok


@pytest.mark.xfail(strict=True, reason="known limit: a depth wobble far coarser than the "
                   "field term's 5 deg scale (nodes ~25 deg) is mostly absorbed by the pose, "
                   "so the residuals under-show it (benchmarks/correlated_depth.py, README)")
def test_a_coarse_depth_wobble_is_not_passed_as_a_wrong_answer():
    """Eye-to-hand seed 9002 seen by a camera with 0.3x the random noise and a 2x field on a
    3 x 4 node grid: X about 7 mm off, predicted about 1 mm, reported ok (simulated)."""
    coarse = replace(NoiseModel(), sigma_mm_at_0p5=0.3, correlated_sigma_mm=0.6,
                     correlated_grid=(3, 4))
    cap = simulate_capture("ur5e", "eye-to-hand", 9002, noise=coarse).capture
    res = calibrate_capture(cap)
    assert res.error["translation_mm"] > 5.0  # the capture is a wrong answer ...
    assert not res.ok  # ... so it must be flagged: today it is not
