"""The committed sample captures (data/samples/, SIMULATED) calibrate within tolerance."""

from pathlib import Path

import numpy as np
import pytest

from lrbo_lib import calibrate_capture, load_capture, save_capture

SAMPLES = Path(__file__).resolve().parents[1] / "data" / "samples"


@pytest.mark.parametrize("name", ["eye_in_hand", "eye_to_hand"])
def test_sample_calibrates_within_tolerance(name):
    cap = load_capture(SAMPLES / name)
    assert cap.meta.get("simulated") is True
    assert len(cap.points_cam) < 25000  # small enough for the fast tests
    r = calibrate_capture(cap)
    assert r.ok, r.quality["reason"]
    assert r.error["rotation_deg"] < 0.5
    assert r.error["translation_mm"] < 3.0
    assert r.config["registration"]["method"] == "yaw-search"


def test_sample_mm_round_trip_gives_the_same_answer(tmp_path):
    cap = load_capture(SAMPLES / "eye_to_hand")
    back = load_capture(save_capture(cap, tmp_path / "mm", units="mm"))
    np.testing.assert_allclose(back.points_cam, cap.points_cam, atol=1e-6)
    r1, r2 = calibrate_capture(cap), calibrate_capture(back)
    assert r1.ok and r2.ok
    assert np.abs(r1.X - r2.X).max() < 1e-4
