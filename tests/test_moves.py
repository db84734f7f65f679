"""The comparison by robot moves and time (lrbo_lib.evaluation.moves, SIMULATED): the
interface that benchmarks/calibration_study.py calls, the crossover rule, and that the
multi-capture combination is the one lrbo_lib.calibrate uses."""

import numpy as np
import pandas as pd
import pytest

from lrbo_lib import calibrate, simulate_capture
from lrbo_lib.evaluation.moves import MOVE_S, combine_results, compare_by_moves, poses_to_match
from lrbo_lib.handeye import AX_XB_METHODS


@pytest.fixture(scope="module")
def quick():
    return compare_by_moves(seed=0, quick=True)


def test_interface_and_table(quick):
    out = quick
    assert {"table", "axxb_poses_to_match_single_shot", "single_shot", "figure"} <= set(out)
    t = out["table"]
    assert isinstance(t, pd.DataFrame)
    assert {"method", "moves", "time_s", "rotation_error_deg", "translation_error_mm",
            "seeds", "simulated"} <= set(t.columns)
    assert t["simulated"].all() and out["simulated"] and out["single_shot"]["simulated"]
    methods = set(t["method"])
    assert {"single-shot", "multi-config"} | {f"axxb-{m}" for m in AX_XB_METHODS} == methods
    one = t[t["method"] == "single-shot"]
    assert list(one["moves"]) == [1]
    assert sorted(t[t["method"] == "multi-config"]["moves"]) == [2, 3]
    assert t[t["method"] == "axxb-tsai"]["moves"].min() == 3
    # the time model: every move costs MOVE_S, plus capture and measured compute
    assert np.all(t["time_s"] > MOVE_S * t["moves"]) and np.all(t["time_s"] < 7 * t["moves"] + 5)
    # single-shot accuracy is that of a good capture (simulated truth)
    assert out["single_shot"]["rotation_error_deg"] < 0.2
    assert out["single_shot"]["translation_error_mm"] < 2.0
    assert set(out["axxb_poses_to_match_single_shot"]) == set(AX_XB_METHODS)
    fig = out["figure"]
    assert len(fig.axes) >= 2 and fig.axes[0].get_xscale() == "log"


def test_axxb_error_falls_with_more_poses(quick):
    t = quick["table"]
    park = t[t["method"] == "axxb-park"].set_index("moves")
    assert park.loc[20, "translation_error_mm"] < park.loc[3, "translation_error_mm"]
    assert park.loc[20, "rotation_error_deg"] < park.loc[3, "rotation_error_deg"]


def test_poses_to_match_rule():
    rows = []
    for n, rot, tr in ((3, 0.1, 1.0), (5, 0.03, 0.5), (8, 0.01, 0.2), (10, 0.005, 0.1)):
        for m in AX_XB_METHODS:
            rows.append({"method": f"axxb-{m}", "moves": n, "rotation_error_deg": rot,
                         "translation_error_mm": tr if m != "andreff" else 9.0})
    table = pd.DataFrame(rows)
    got = poses_to_match(table, {"rotation_error_deg": 0.02, "translation_error_mm": 0.4})
    assert got["park"] == 8  # n = 5 meets translation but not rotation
    assert got["andreff"] is None  # never both


def test_combine_results_is_what_calibrate_does():
    caps = [simulate_capture("ur5e", "eye-in-hand", 40 + i, rig_seed=7).capture
            for i in range(2)]
    out = calibrate(caps)
    res = out.extra["per_capture_results"]  # calibrate_capture of each capture
    X, n_used = combine_results(res)
    assert n_used == sum(r.ok for r in res) == out.quality["n_used"]
    assert np.abs(X - out.X).max() < 1e-12
