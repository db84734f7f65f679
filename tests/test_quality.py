"""lrbo_lib.quality: each trust gate passes at its threshold, fails just beyond it (and on
NaN), names the measure in its reason, and reads its threshold from GateConfig."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import quality as q
from lrbo_lib.config import GateConfig
from lrbo_lib.transforms import make_transform

G = GateConfig()


@pytest.mark.parametrize("gate, good, bad, words", [
    (q.gate_roi_points, G.min_roi_points, G.min_roi_points - 1, "too few base points"),
    (q.gate_fitness, G.min_fitness, G.min_fitness - 1e-3, "low fitness"),
    (q.gate_overlap, G.min_overlap, G.min_overlap - 1e-3, "low overlap"),
    (q.gate_inlier_rmse, G.max_inlier_rmse_m, G.max_inlier_rmse_m + 1e-5, "high inlier RMSE"),
    (q.gate_base_distance, G.max_base_distance_m, G.max_base_distance_m + 0.01,
     "move the camera closer"),
    (q.gate_yaw_margin, G.min_yaw_margin, G.min_yaw_margin - 1e-3, "ambiguous yaw"),
])
def test_threshold_gates(gate, good, bad, words):
    assert gate(good, G) == ""
    assert words in gate(bad, G)


@pytest.mark.parametrize("gate", [q.gate_fitness, q.gate_overlap, q.gate_inlier_rmse,
                                  q.gate_yaw_margin])
def test_nan_never_passes(gate):
    assert gate(float("nan"), G) != ""


def test_gates_read_their_threshold_from_the_config():
    strict = dataclasses.replace(G, min_fitness=0.9, min_roi_points=5000)
    assert q.gate_fitness(0.5, G) == "" and "0.50 < 0.9" in q.gate_fitness(0.5, strict)
    assert "(1000 < 5000)" in q.gate_roi_points(1000, strict)


def _pose(tilt_deg=0.0, lift_m=0.0):
    """A base pose in a camera frame whose table normal is the camera's -y axis."""
    R = Rotation.from_rotvec([np.radians(tilt_deg), 0.0, 0.0]).as_matrix()
    up = np.array([0.0, -1.0, 0.0])
    R_base = np.stack([np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), up], 1)  # z_base = up
    return make_transform(R @ R_base, np.array([0.0, 0.3, 0.8]) + lift_m * up)


def test_support_plane_gate():
    centre, normal = np.array([0.0, 0.3, 0.8]), np.array([0.0, -1.0, 0.0])
    reason, tilt, offset = q.gate_support_plane(_pose(), centre, normal, G)
    assert reason == "" and tilt == pytest.approx(0.0, abs=1e-6) and offset == pytest.approx(0)
    reason, tilt, _ = q.gate_support_plane(_pose(tilt_deg=G.max_axis_tilt_deg + 1), centre,
                                           normal, G)
    assert "does not stand on the detected support plane" in reason
    assert tilt == pytest.approx(G.max_axis_tilt_deg + 1, abs=1e-6)
    reason, _, offset = q.gate_support_plane(_pose(lift_m=0.03), centre, normal, G)
    assert offset == pytest.approx(0.03) and "height offset 30 mm" in reason
    # upside down: 180 deg of tilt
    flipped = _pose(tilt_deg=180.0)
    assert "axis tilt 180.0 deg" in q.gate_support_plane(flipped, centre, normal, G)[0]


def test_cross_check_gate():
    T = _pose()
    near = make_transform(Rotation.from_rotvec([0, 0, np.radians(1.0)]).as_matrix(),
                          [0.005, 0, 0]) @ T
    reason, d_rot, d_t = q.gate_cross_check(near, T, G)
    assert reason == "" and d_rot == pytest.approx(1.0, abs=1e-6)
    assert d_t == pytest.approx(np.linalg.norm(near[:3, 3] - T[:3, 3]))
    far = make_transform(Rotation.from_rotvec([0, 0, np.radians(3.0)]).as_matrix()) @ T
    assert "disagrees (3.0 deg" in q.gate_cross_check(far, T, G)[0]
    moved = make_transform(None, [0.02, 0, 0]) @ T
    assert "20 mm" in q.gate_cross_check(moved, T, G)[0]


def test_spread_and_robust_mean_gates():
    assert q.gate_spread(G.max_spread_deg, G.max_spread_mm, G) == ""
    assert "captures disagree" in q.gate_spread(G.max_spread_deg + 0.1, 1.0, G)
    assert "captures disagree" in q.gate_spread(0.1, G.max_spread_mm + 1, G)
    assert q.gate_robust_mean([1.0, 1.0, 0.0], 3) == ""      # 2 of 3 kept
    assert "rejected most" in q.gate_robust_mean([1.0, 0.2, 0.0], 3)
    assert q.gate_robust_mean([1.0], 1) == ""
    assert "rejected most" in q.gate_robust_mean([0.1], 1)


def test_verdict_joins_the_failed_reasons():
    assert q.verdict(["", "", ""]) == (True, "")
    assert q.verdict([]) == (True, "")
    assert q.verdict(["low fitness 0.1 < 0.2", "", "ambiguous yaw"]) == (
        False, "low fitness 0.1 < 0.2; ambiguous yaw")


def test_refusal_summary_counts_first_clauses():
    from lrbo_lib.quality import refusal_summary

    reasons = ["predicted error of X too large (0.20 deg / 3.5 mm, 1 sigma; limits 0.3 deg / "
               "2.8 mm): the base is 1.19 m from the camera", "base not found: best score 0.4",
               "predicted error of X too large (0.30 deg / 4.1 mm, 1 sigma; limits ...)", ""]
    assert refusal_summary(reasons) == ("2 x predicted error of X too large; "
                                        "1 x base not found; 1 x untrusted")
    # clauses that differ only in their numbers count together, the numbers as ranges;
    # parenthesised details (which may hold ';' or ':') are left out
    turned = ["the base link alone fits {} deg about its axis (1 sigma 0.10 deg; limit 1.5) "
              "away from the pose the joints give: θ1 in joints_rad ...".format(v)
              for v in ("+3.1", "+2.8", "-5.8")]
    far = ["the depth model (scale 1.0285, offset -0.0 mm) differs from the camera's, but the "
           "base is {} m away (> 1 m); capture closer".format(v) for v in ("1.21", "1.11")]
    assert refusal_summary([*far, *turned, "low fitness 0.16 < 0.2; the base ..."]) == (
        "3 x the base link alone fits -5.8 to +3.1 deg about its axis away from the pose the "
        "joints give; 2 x the depth model differs from the camera's, but the base is 1.11 to "
        "1.21 m away; 1 x low fitness 0.16 < 0.2")
