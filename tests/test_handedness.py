"""Handedness checks: the organised cloud's pixel order (both image axes) and the mirror
gate in mirror-symmetric poses (a UR with θ2 = -90°, the paper's robustness poses).
All captures SIMULATED."""

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from lrbo_lib import calibrate_capture, simulate_capture
from lrbo_lib.capture import Capture
from lrbo_lib.config import GateConfig
from lrbo_lib.consistency import pixel_order_handedness
from lrbo_lib.quality import gate_mirror
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.cell import NoiseModel, build_scene, render
from lrbo_lib.study import NOMINAL_T_FLANGE_CAM, PAPER_CONFIGURATIONS_DEG
from lrbo_lib.transforms import ur_pose_from_transform


@lru_cache(maxsize=None)
def _symmetric_capture(config=2, seed=0):
    """An eye-in-hand capture at one of the paper's θ2 = -90° configurations."""
    robot = get_robot("ur5e")
    q = np.radians(PAPER_CONFIGURATIONS_DEG[config])
    T_base_flange = robot.fk(q)
    scene = build_scene(robot, q, np.random.default_rng(seed))
    scan = render(scene, T_base_flange @ NOMINAL_T_FLANGE_CAM, None, NoiseModel(),
                  np.random.default_rng(seed + 1))
    return Capture(scan.points_cam, "ur5e", "eye-in-hand", q, ur_pose_from_transform(T_base_flange),
                   {"T_flange_cam": NOMINAL_T_FLANGE_CAM}, {"simulated": True})


@pytest.mark.parametrize("flip, mirrored", [((1, 1, 1), False), ((-1, 1, 1), True),
                                            ((1, -1, 1), True), ((-1, -1, 1), False)])
def test_pixel_order_sees_both_image_axes(flip, mirrored):
    P = _symmetric_capture().points_cam * np.array(flip, dtype=float)
    share, n = pixel_order_handedness(P)
    assert n > 10_000
    assert share == pytest.approx(1.0 if mirrored else 0.0, abs=0.02)


def test_pixel_order_of_an_unorganised_cloud_is_unknown():
    P = _symmetric_capture().points_cam
    share, _ = pixel_order_handedness(P[np.random.default_rng(0).permutation(len(P))])
    assert np.isnan(share)


@pytest.mark.parametrize("model, mirror, order, refused", [
    (0.40, 0.10, 0.0, False),            # clear: the model fits, the mirror does not
    (0.40, 0.10, 1.0, True),             # pixel order reversed
    (0.40, 0.42, 0.0, False),            # symmetric pose, right-handed pixel order
    (0.40, 0.42, float("nan"), True),    # symmetric pose, no pixel order: cannot tell
    (0.40, 0.42, 0.3, True),             # symmetric pose, pixel order not clear
    (0.30, 0.40, 0.0, True),             # the mirror fits clearly better
])
def test_gate_mirror(model, mirror, order, refused):
    reason = gate_mirror(model, mirror, order, GateConfig())
    assert bool(reason) == refused
    if refused and np.isnan(order):
        assert "cannot be checked" in reason and "θ2" in reason


def test_symmetric_pose_organised_cloud_is_trusted_and_right():
    r = calibrate_capture(_symmetric_capture())
    assert r.quality["mirror_score"] > 0.8 * r.quality["model_score"]  # symmetric pose
    assert r.ok, r.quality["reason"]
    assert r.error["rotation_deg"] < 0.3 and r.error["translation_mm"] < 2.0


@pytest.mark.parametrize("flip", [(-1, 1, 1), (1, -1, 1)])
def test_symmetric_pose_mirrored_cloud_is_refused(flip):
    cap = _symmetric_capture()
    r = calibrate_capture(replace(cap, points_cam=cap.points_cam * np.array(flip, float)))
    assert not r.ok


def test_symmetric_pose_unorganised_cloud_is_refused_with_the_reason():
    cap = _symmetric_capture()
    P = cap.points_cam[np.random.default_rng(1).permutation(len(cap.points_cam))]
    r = calibrate_capture(replace(cap, points_cam=P))
    assert not r.ok and "cannot be checked" in r.quality["reason"]


@pytest.mark.parametrize("mode, seed", [("eye-to-hand", 2004), ("eye-in-hand", 2000)])
def test_mirrored_cloud_written_bottom_row_first_is_not_trusted(mode, seed):
    """y negated and the rows written bottom first: the pixel order looks right-handed,
    so only the mirror-image fit can see it (skipping that fit for 'right-handed'
    organised clouds once let this through: eye-to-hand seed 2004, 90 deg off, ok)."""
    cap = simulate_capture("ur5e", mode, seed).capture
    P = cap.points_cam
    u, v = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    pitch = np.median(np.abs(np.diff(u)))
    rows = np.split(np.arange(len(P)), np.flatnonzero(np.diff(v) > 0.5 * pitch) + 1)
    Q = (P * np.array([1.0, -1.0, 1.0]))[np.concatenate(rows[::-1])]
    assert pixel_order_handedness(Q)[0] < 0.05  # the pixel order is fooled
    r = calibrate_capture(replace(cap, points_cam=Q))
    assert not r.ok
