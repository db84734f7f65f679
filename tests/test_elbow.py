"""θ3 read from the cloud (``consistency.elbow_bend``), on SIMULATED captures: where the
forearm's tube is in view the bend about the elbow is measured, it reads a θ3 that does
not belong to the cloud, the result is flagged, and how finely θ3 was checked is reported;
where only the elbow's round housing is in view θ3 is not read (a known hole, kept as a
strict xfail)."""

import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from lrbo_lib import calibrate_capture
from lrbo_lib.config import CalibrationConfig, GateConfig
from lrbo_lib.consistency import elbow_axis
from lrbo_lib.evaluation.faults import joint_offset
from lrbo_lib.quality import gate_forearm, theta3_resolution
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.cell import simulate_capture

#: eye-to-hand, default cell: the forearm's tube in view (1604 of its points beyond 0.1 m
#: of the elbow axis); θ3 + 3 deg is right (0.28 mm) but read and flagged
TUBE_SEED = 1004


@lru_cache(maxsize=None)
def _sim(seed):
    return simulate_capture("ur5e", "eye-to-hand", seed)


def test_elbow_axis_is_the_ur5e_elbow():
    """UR5e: the elbow axis is horizontal, along the shoulder's axis (turned by θ1), and
    passes through the forearm link's origin."""
    robot = get_robot("ur5e")
    q = np.radians([30.0, -60.0, 45.0, -90.0, 10.0, 0.0])
    a, c = elbow_axis(robot, q, "forearm_link", "upper_arm_link")
    assert abs(a[2]) < 1e-6 and np.linalg.norm(a) == pytest.approx(1.0)
    shoulder_axis, _ = elbow_axis(robot, q, "upper_arm_link", "shoulder_link")
    assert abs(abs(a @ shoulder_axis) - 1.0) < 1e-6  # UR joints 2 and 3 are parallel
    np.testing.assert_allclose(c, robot.link_transforms(q)["forearm_link"][:3, 3])
    assert elbow_axis(robot, q, "upper_arm_link", "upper_arm_link") is None


def test_clean_capture_reads_no_bend_and_says_how_finely_theta3_was_checked():
    res = calibrate_capture(_sim(TUBE_SEED).capture)
    q = res.quality
    assert q["elbow_bend_points"] >= 100
    assert abs(q["elbow_bend_deg"]) < 0.5 and 0 < q["elbow_bend_sigma_deg"] < 0.5
    assert q["theta3_checked_to_deg"] == pytest.approx(GateConfig().max_elbow_bend_deg)
    assert q["theta3_unseen_move_mm"] == pytest.approx(
        q["theta3_checked_to_deg"] * q["elbow_move_mm_per_deg"], abs=0.06)
    assert "about the elbow" not in q["reason"]


@pytest.mark.parametrize("seed, offset_deg", [(TUBE_SEED, 3.0), (TUBE_SEED, 5.0), (1023, 1.5)])
def test_theta3_that_does_not_belong_to_the_cloud_is_read_and_flagged(seed, offset_deg):
    """The bend reads the error (with the opposite sign: the cloud's forearm turned back
    onto the joints'); the gate flags it, and with the gate off it would pass (these three
    answers are right, within 2 mm, but their joint state is not the cloud's)."""
    cap = joint_offset(_sim(seed), np.random.default_rng(0), joint=2, offset_deg=offset_deg)
    res = calibrate_capture(cap)
    q = res.quality
    assert q["elbow_bend_deg"] == pytest.approx(-offset_deg, abs=0.4)
    assert not res.ok and "about the elbow" in q["reason"]
    off = calibrate_capture(cap, CalibrationConfig().replace(max_elbow_bend_deg=float("inf")))
    assert "about the elbow" not in off.quality["reason"]


def test_gate_limits_and_unread_bend():
    g = GateConfig()
    fields = {"elbow_bend_points": 500, "elbow_move_mm_per_deg": 2.0}
    assert gate_forearm(np.nan, g, {**fields, "elbow_bend_deg": 0.9,
                                    "elbow_bend_sigma_deg": 0.1}) == ""
    assert "about the elbow" in gate_forearm(np.nan, g, {**fields, "elbow_bend_deg": -1.1,
                                                         "elbow_bend_sigma_deg": 0.1})
    # 4 sigma over the floor: 1.5 deg passes at a 1-sigma of 0.4 deg (limit 1.6)
    assert gate_forearm(np.nan, g, {**fields, "elbow_bend_deg": 1.5,
                                    "elbow_bend_sigma_deg": 0.4}) == ""
    unread = {**fields, "elbow_bend_deg": np.nan, "elbow_bend_sigma_deg": np.nan}
    assert gate_forearm(np.nan, g, unread) == ""
    assert theta3_resolution(unread, g) == {"theta3_checked_to_deg": None,
                                            "theta3_unseen_move_mm": None}
    assert theta3_resolution({"elbow_move_mm_per_deg": np.nan}, g) == {}
    assert theta3_resolution({**fields, "elbow_bend_deg": 0.1, "elbow_bend_sigma_deg": 0.4},
                             g) == {"theta3_checked_to_deg": 1.6, "theta3_unseen_move_mm": 3.2}


def test_no_forearm_in_the_fit_reports_nothing_for_theta3():
    """Seed 1000's forearm is out of view: no bend, no θ3 limit (X does not depend on θ3)."""
    q = calibrate_capture(_sim(1000).capture).quality
    assert q["n_forearm_points"] == 0
    assert q["elbow_bend_deg"] is None and q["elbow_move_mm_per_deg"] is None
    assert "theta3_checked_to_deg" not in q


@pytest.mark.xfail(strict=True, reason="θ3 with only the elbow's round housing in view is "
                   "not read, and the housing pulls X (known hole, README Known holes)")
def test_theta3_with_only_the_elbow_housing_in_view():
    """Cell G (800x600 at 80x62 deg, depth noise x1.3), eye-to-hand 10006 at 1.0 m: every
    forearm point lies within 8 cm of the elbow axis. θ3 + 3 deg moves X 6.3 mm; the
    forearm alone moves 0.44 mm RMS and the bend is not read, so it is trusted."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from faults import cell_options

    cell = cell_options("800x600@80x62", 1.3)
    sim = simulate_capture("ur5e", "eye-to-hand", 10006, noise=cell["noise"],
                           camera=cell["camera"])
    res = calibrate_capture(joint_offset(sim, np.random.default_rng(0), joint=2,
                                         offset_deg=3.0))
    assert res.quality["theta3_checked_to_deg"] is None
    assert not res.ok or (res.error["rotation_deg"] < 1.0 and res.error["translation_mm"] < 5.0)


def test_cli_says_how_finely_theta3_was_checked(tmp_path, capsys):
    from lrbo_lib.capture import save_capture
    from lrbo_lib.cli import main

    save_capture(_sim(TUBE_SEED).capture, tmp_path / "cap")
    assert main(["calibrate", str(tmp_path / "cap")]) == 0
    out = capsys.readouterr().out
    assert "θ3 in joints_rad checked against the cloud to 1.00 deg" in out
    assert "mm per deg" in out
