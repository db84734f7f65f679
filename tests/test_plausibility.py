"""Plausible camera poses (issue 11, item 5), and the cloud already in the flange's frame.

A camera whose cloud was written in the flange's frame (a hand-eye transform the camera's
SDK or a driver applied) registers as well as the right one and gives X about the
identity. Every capture here is simulated.
"""

from __future__ import annotations

import numpy as np
import pytest

from lrbo_lib import quality as q
from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig, GateConfig
from lrbo_lib.evaluation.faults import other_frame
from lrbo_lib.sim import simulate_capture
from lrbo_lib.transforms import make_transform, rotation_z


def _at(t):
    return make_transform(np.eye(3), np.asarray(t, dtype=float))


def test_eye_in_hand_camera_pose_limits_and_words():
    g = GateConfig()
    assert q.gate_camera_pose("eye-in-hand", _at([0.0, 0.05, 0.03]), g) == ""
    assert "not a plausible eye-in-hand mounting" in q.gate_camera_pose(
        "eye-in-hand", _at([0.0, 0.35, 0.0]), g)
    msg = q.gate_camera_pose("eye-in-hand", _at([0.002, 0.0, 0.003]), g)
    assert msg.startswith("camera 3.6 mm from the flange's centre (< 10 mm)")
    assert "flange's frame already" in msg
    assert q.gate_camera_pose("eye-in-hand", _at([0.002, 0.0, 0.003]),
                              GateConfig(min_flange_cam_m=0.0)) == ""


def test_eye_to_hand_camera_pose_limits_and_words():
    g = GateConfig()
    assert q.gate_camera_pose("eye-to-hand", _at([0.8, 0.2, 0.5]), g) == ""
    assert "below the robot's mounting surface" in q.gate_camera_pose(
        "eye-to-hand", _at([0.8, 0.0, -0.1]), g)
    assert "inside the robot's base" in q.gate_camera_pose("eye-to-hand", _at([0.0, 0.0, 0.1]), g)
    assert "beyond a 3D camera's range" in q.gate_camera_pose("eye-to-hand", _at([3.5, 0, 1]), g)


def test_min_flange_distance_is_checked_for_units():
    with pytest.raises(ValueError, match="min_flange_cam_m"):
        CalibrationConfig().replace(min_flange_cam_m=25.0)  # mm given for m


@pytest.mark.parametrize("seed", [1000, 1003])
def test_a_cloud_in_the_flange_frame_is_flagged(seed):
    """Simulated eye-in-hand: the cloud in the flange's frame registers and X comes out
    within about 1 mm of the identity, 56-101 mm and 2-17 deg from the true mounting; before
    the distance floor it was reported ok. With the floor off it is trusted and wrong
    again, so the floor is what catches it."""
    sim = simulate_capture("ur5e", "eye-in-hand", seed)
    cap = other_frame(sim, frame="flange")
    res = calibrate_capture(cap)
    assert not res.ok and "flange's frame already" in res.quality["reason"]
    assert np.linalg.norm(res.X[:3, 3]) < 0.005 and res.error["translation_mm"] > 20
    off = calibrate_capture(cap, CalibrationConfig().replace(min_flange_cam_m=0.0,
                                                             tool_frame_max_deg=0.0))
    assert off.ok and off.error["translation_mm"] > 20  # the hole the floor closes


def test_a_base_not_found_says_what_to_check():
    """A cloud 10% too large (a depth-unit or depth-scale mistake) is "base not found"
    (simulated: best score 0.17 < 0.5); the reason names what the user can check."""
    from lrbo_lib.evaluation.faults import rescale_depth

    sim = simulate_capture("ur5e", "eye-to-hand", 1000)
    res = calibrate_capture(rescale_depth(sim, scale=1.1))
    reason = res.quality["reason"]
    assert not res.ok and reason.startswith("base not found")
    assert "in metres" in reason and "optical frame" in reason and "depth scale" in reason


def test_tool_frame_words_and_switch():
    g = GateConfig()
    tcp = _at([0.0002, 0.0001, 0.15])
    msg = q.gate_camera_pose("eye-in-hand", tcp, g)
    assert msg.startswith("T_flange_cam is a pure offset of 150.0 mm along the flange's axis")
    assert "tool (TCP) frame" in msg
    assert q.gate_camera_pose("eye-in-hand", tcp, GateConfig(tool_frame_max_deg=0.0)) == ""
    assert q.gate_camera_pose("eye-in-hand", _at([0.003, 0.0, 0.15]), g) == ""  # off the axis
    tilted = tcp.copy()
    tilted[:3, :3] = rotation_z(np.radians(0.5))[:3, :3]
    assert q.gate_camera_pose("eye-in-hand", tilted, g) == ""  # a turned camera


def test_a_cloud_in_a_tool_frame_is_flagged():
    """Simulated eye-in-hand 1002: the cloud in a 150 mm TCP's frame gave X = that offset
    ((-0.3, -0.1, 149.9) mm, 0.06 deg from no rotation), 122 mm and 14.5 deg from the true
    mounting, and ok; flagged now, and ok and wrong again with that check off."""
    cap = other_frame(simulate_capture("ur5e", "eye-in-hand", 1002), frame="tool")
    res = calibrate_capture(cap)
    assert not res.ok and "tool (TCP) frame" in res.quality["reason"]
    assert res.error["translation_mm"] > 50
    off = calibrate_capture(cap, CalibrationConfig().replace(tool_frame_max_deg=0.0))
    assert off.ok and off.error["translation_mm"] > 50
