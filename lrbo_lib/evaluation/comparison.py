"""The paper's tables beside this workbench's (SIMULATED) numbers, and tab:comparison.

Every ``PAPER_*`` constant is copied from Li, Yang, Wang, Zhang (2024),
/work/shared/paper/lrbo_paper.tex, with the table label it comes from; the rows of other
methods in :data:`PAPER_COMPARISON` are the numbers *that paper* cites from each
method's own publication (its tab:comparison), not re-measured here. ``None`` = the
paper's "None" (not reported). The workbench rows are built from runs of this session
(:func:`workbench_rows`), labelled simulated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["PAPER_COMPARISON", "PAPER_DETECTION", "PAPER_REGISTRATION", "PAPER_ROBUSTNESS",
           "PAPER_PLANE", "PAPER_HEMISPHERE", "comparison_table", "workbench_rows",
           "detection_beside_paper", "registration_beside_paper", "robustness_beside_paper",
           "results_dir", "read_result"]

_COLS = ("method & year", "position X (mm)", "position Y (mm)", "position Z (mm)",
         "position (mm)", "rotation (deg)", "runtime (s)", "camera type", "source")

#: tab:comparison (position error per axis and overall, rotation error, runtime, camera)
PAPER_COMPARISON = [
    ("Zhe 2020 [wang2020efficient]", 1.334, 0.511, 0.925, 1.108, 1.231, None, "Line laser"),
    ("Mingyang 2021 [li2021robot]", 0.82, 1.22, 1.22, 1.910, None, 1227, "Line laser"),
    ("Murali 2021 [murali2021situ]", 0.701, 0.443, 0.366, 0.906, 1, None, "Laser profile"),
    ("Shiyu 2022 [xing2022reconstruction]", None, None, None, 1.7, 0.4, 10.9,
     "Structured light"),
    ("Lei 2023 [zhang2023novel]", None, None, None, 1.84, 0.325, None, "Structured light"),
    ("Peters 2024 [peters2024robot]", None, None, None, 1.77, 0.547, 15984,
     "Structured light"),
    ("Li et al. 2024 (the paper)", 1.159, 0.697, 1.025, 1.697, 0.994, "<1 + 5 (move)",
     "Low-cost structured light"),
]
#: tab:detection_evaluation (468 real test clouds)
PAPER_DETECTION = {"score mean": 0.960, "score SD": 0.081, "IoU mean": 0.866, "IoU SD": 0.084,
                   "N": 468, "time (s)": 0.09}
#: tab:reg (mean over the paper's real test pairs); RRE/RE in deg, RTE in m, OR in %
PAPER_REGISTRATION = {
    "ICP": (0.144, 0.315, 2.09, 0.109, 152.058, 5.356, 0.137),
    "GOICP": (0.138, 0.303, 2.089, 0.105, 155.189, 7.543, 3.077),
    "FGR-FPFH": (0.03, 0.073, 2.031, 0.025, 54.777, 5.234, 1.401),
    "4PCS": (0.14, 0.296, 2.086, 0.103, 181.776, 3.105, 1.092),
    "CPD": (0.133, 0.294, 2.089, 0.102, 148.577, 11.261, 6.569),
    "TEASER++": (0.156, 0.344, 2.091, 0.119, 185.603, 1.215, 0.749),
    "PREDATOR": (0.009, 0.017, 2.028, 0.006, 15.058, 21.145, 0.505),
    "PREDATOR+ICP": (0.004, 0.008, 2.028, 0.003, 5.283, 25.695, 0.514),
}
_REG_COLS = ("RMSE[R]", "RMSE[T]", "RRE (deg)", "RTE (m)", "RE (deg)", "OR (%)", "T (s)")
#: robustness section (six joint configurations x three groups): average RV and SD
PAPER_ROBUSTNESS = {"avg_rv_mm": 2.548, "avg_rv_deg": 0.704, "avg_sd_mm": 0.930,
                    "avg_sd_deg": 0.265}
#: tab:boxrecon means: static, dynamic / dynamic with ICP, |offset| (angle deg, RMS mm)
PAPER_PLANE = {"static_angle_deg": 0.794, "static_rms_mm": 1.006,
               "dynamic_angle_deg": 1.788, "dynamic_rms_mm": 1.182,
               "dynamic_icp_angle_deg": 1.754, "dynamic_icp_rms_mm": 1.505,
               "offset_angle_deg": 0.994, "offset_rms_mm": 0.177,
               "offset_icp_angle_deg": 0.960, "offset_icp_rms_mm": 0.499}
#: tab:hemisphererecon means (mm): per-axis centre offsets, their norm, radius, RMS, DC
PAPER_HEMISPHERE = {"offset_x_mm": 1.159, "offset_y_mm": 0.697, "offset_z_mm": 1.025,
                    "offset_mm": 1.697, "offset_icp_x_mm": 0.129, "offset_icp_y_mm": 0.816,
                    "offset_icp_z_mm": 1.146, "offset_icp_mm": 1.412,
                    "static_radius_mm": 72.707, "static_rms_mm": 0.694, "static_dc_mm": 0.095,
                    "dynamic_radius_mm": 71.953, "dynamic_rms_mm": 1.210,
                    "dynamic_dc_mm": 1.140}


def results_dir() -> Path:
    """benchmarks/results of the source tree this package sits in."""
    return Path(__file__).resolve().parents[2] / "benchmarks" / "results"


def read_result(name: str):
    """The JSON ``benchmarks/results/<name>`` as a dict, or None when it is absent."""
    p = results_dir() / name
    return json.loads(p.read_text()) if p.is_file() else None


def comparison_table(extra_rows=()) -> "pd.DataFrame":  # noqa: F821
    """tab:comparison's rows (cited from the paper) followed by ``extra_rows`` (dicts with
    the table's column names, e.g. from :func:`workbench_rows`)."""
    import pandas as pd

    rows = [dict(zip(_COLS, (*r, "paper, tab:comparison"))) for r in PAPER_COMPARISON]
    return pd.DataFrame(rows + [dict(r) for r in extra_rows], columns=list(_COLS))


def workbench_rows(accuracy: dict) -> list:
    """Two rows from a ``benchmarks/accuracy.py`` result: the indirect metrics (hemisphere
    centre offsets, plane normal offset) and the calibration's true error (simulated)."""
    h, p, c = accuracy["hemisphere"]["workbench"], accuracy["plane"]["workbench"], \
        accuracy["calibration"]
    cam = accuracy.get("camera", "simulated L215u-like structured light")
    ind = {"method & year": "lrbo workbench (indirect: reconstruction, SIMULATED)",
           "position X (mm)": h["centre_offset_x_mm"], "position Y (mm)": h["centre_offset_y_mm"],
           "position Z (mm)": h["centre_offset_z_mm"], "position (mm)": h["centre_offset_mm"],
           "rotation (deg)": p["normal_offset_deg"], "runtime (s)": c.get("median_time_s"),
           "camera type": cam, "source": "benchmarks/accuracy.py (simulated)"}
    t = np.abs(np.asarray(c["translation_error_xyz_mm"], float))
    true = {"method & year": "lrbo workbench (true error vs simulated ground truth)",
            "position X (mm)": t[0], "position Y (mm)": t[1], "position Z (mm)": t[2],
            "position (mm)": c["translation_error_mm"], "rotation (deg)": c["rotation_error_deg"],
            "runtime (s)": c.get("median_time_s"), "camera type": cam,
            "source": "benchmarks/accuracy.py (simulated ground truth; X error in the "
                      "flange frame)"}
    return [ind, true]


def detection_beside_paper(table) -> "pd.DataFrame":  # noqa: F821
    """The workbench's detection summary (``evaluation.summarise_detection``) with the
    paper's tab:detection_evaluation row on top."""
    import pandas as pd

    paper = pd.DataFrame([{"score mean": PAPER_DETECTION["score mean"],
                           "score SD": PAPER_DETECTION["score SD"],
                           "IoU mean": PAPER_DETECTION["IoU mean"],
                           "IoU SD": PAPER_DETECTION["IoU SD"], "N": PAPER_DETECTION["N"],
                           "median t (s)": PAPER_DETECTION["time (s)"]}],
                         index=["paper: PV-RCNN++ (real clouds, GPU)"])
    ours = pd.DataFrame(table).copy()
    ours.index = [f"lrbo {i} (simulated)" for i in ours.index]
    return pd.concat([paper, ours[[c for c in paper.columns if c in ours.columns]]])


def registration_beside_paper(table) -> "pd.DataFrame":  # noqa: F821
    """The paper's tab:reg rows and the workbench's (``summarise_registration``'s table or
    the ``summary`` of registration.json as {method: {key: value}}; RTE in m, OR in %)."""
    import pandas as pd

    paper = pd.DataFrame(PAPER_REGISTRATION, index=list(_REG_COLS)).T
    paper.index = [f"paper: {i}" for i in paper.index]
    t = pd.DataFrame(table)
    if "rmse_r" in t.index:  # {method: {...}} read as columns = methods
        t = t.T
    if "rmse_r" in t.columns:  # benchmarks/results/registration.json "summary" keys
        t = t.rename(columns={"rmse_r": "RMSE[R]", "rmse_t": "RMSE[T]", "rre_deg": "RRE (deg)",
                              "rte_m": "RTE (m)", "re_deg": "RE (deg)", "or": "OR",
                              "time_s": "T (s)"})
    ours = t[["RMSE[R]", "RMSE[T]", "RRE (deg)", "RTE (m)", "RE (deg)", "T (s)"]].copy()
    ours.insert(5, "OR (%)", 100 * t["OR"].astype(float))
    ours.index = [f"lrbo {i} (simulated)" for i in ours.index]
    return pd.concat([paper, ours])


def robustness_beside_paper(study: dict | None) -> "pd.DataFrame":  # noqa: F821
    """The paper's robustness numbers beside ``calibration_study.json``'s (or NaN)."""
    import pandas as pd

    keys = list(PAPER_ROBUSTNESS)
    ours = [float(study.get(k, np.nan)) if study else np.nan for k in keys]
    return pd.DataFrame({"paper (real UR5e, 3 groups)": [PAPER_ROBUSTNESS[k] for k in keys],
                         "lrbo (simulated)": ours}, index=keys)
