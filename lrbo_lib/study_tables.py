"""The robustness study's analysis (SIMULATED): the paper's filter module, its RV / SD
tables per group and axis with the error against ground truth beside them, the fused
multi-configuration estimate, and the single-shot coverage of the reported uncertainty.

:func:`run_study` ties :mod:`lrbo_lib.study` (tasks, executors) and this module together.

Axes follow the paper: translation x / y / z of ``X = T_flange_cam`` in mm and its rotation
as Euler angles x / y / z in degrees (``scipy`` extrinsic ``"xyz"``, roll-pitch-yaw). RV is
max - min over the configurations of a group, SD the sample standard deviation (ddof 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .study import StudyConfig, group_mounts, make_tasks, run_tasks
from .transforms import mean_transform, transform_errors
from .uncertainty import bootstrap_covariance, coverage, error_vector, sigmas

__all__ = ["AXES", "PAPER_AVERAGES", "filter_registrations", "axis_values", "group_tables",
           "fused_estimates", "study_coverage", "summarise", "StudyResult", "run_study",
           "analyse", "paper_comparison", "fused_error_vectors"]

AXES = ("x (mm)", "y (mm)", "z (mm)", "rx (deg)", "ry (deg)", "rz (deg)")

#: the paper's averages over its three groups (real L215u camera, no ground truth)
PAPER_AVERAGES = {"avg_rv_mm": 2.548, "avg_rv_deg": 0.704, "avg_sd_mm": 0.930,
                  "avg_sd_deg": 0.265}


def axis_values(T) -> np.ndarray:
    """(6,) translation x/y/z in mm and Euler x/y/z in degrees of a (4, 4) transform."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([1000 * T[:3, 3],
                           Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)])


def filter_registrations(records, keep_fraction: float = 0.5, *, n_boot: int = 100,
                         seed: int = 0) -> dict:
    """The filter module on the K records of one configuration: rank the trusted
    registrations by overlap ratio, keep the best ``ceil(keep_fraction * n_ok)``, and take
    their robust SE(3) mean. Returns ``X`` (None when nothing was trusted), ``n_clouds``,
    ``n_ok``, ``n_kept``, ``min_overlap_kept``, ``weights`` and ``covariance`` (bootstrap of
    the mean over the kept clouds; None with fewer than 2)."""
    recs = list(records)
    ok = [r for r in recs if r["ok"] and r["X"] is not None]
    out = {"n_clouds": len(recs), "n_ok": len(ok), "n_kept": 0, "X": None,
           "min_overlap_kept": np.nan, "weights": [], "covariance": None}
    if not ok:
        return out
    ok.sort(key=lambda r: -r["overlap"])
    kept = ok[: max(1, int(np.ceil(keep_fraction * len(ok))))]
    Ts = [np.array(r["X"]) for r in kept]
    X, w = mean_transform(Ts)
    out.update(X=X, n_kept=len(kept), min_overlap_kept=float(kept[-1]["overlap"]),
               weights=[float(v) for v in w])
    if len(Ts) > 1:
        out["covariance"] = bootstrap_covariance(Ts, n_boot=n_boot, seed=seed)
    return out


def _filtered(records, config: StudyConfig) -> dict:
    by = {}
    for r in records:
        by.setdefault((r["seed"], r["method"], r["group"], r["config"]), []).append(r)
    return {k: filter_registrations(v, config.keep_fraction) for k, v in sorted(by.items())}


def group_tables(filtered: dict, truths: dict):
    """One row per (seed, method, group, axis): the six filtered results' RV and SD, their
    mean, the truth, the mean error and the largest |error| (mm / deg). ``truths``:
    ``{(seed, group): T_flange_cam}``. A DataFrame, simulated."""
    import pandas as pd

    rows = []
    groups = sorted({k[:3] for k in filtered})
    for seed, method, g in groups:
        Xs = [f["X"] for k, f in filtered.items() if k[:3] == (seed, method, g)
              and f["X"] is not None]
        if not Xs:
            continue
        V = np.array([axis_values(X) for X in Xs])
        truth = axis_values(truths[(seed, g)])
        for i, axis in enumerate(AXES):
            err = V[:, i] - truth[i]
            rows.append({"seed": seed, "method": method, "group": g + 1, "axis": axis,
                         "n_configurations": len(Xs), "RV": float(np.ptp(V[:, i])),
                         "SD": float(np.std(V[:, i], ddof=1)) if len(Xs) > 1 else np.nan,
                         "mean": float(V[:, i].mean()), "truth": float(truth[i]),
                         "mean error": float(err.mean()),
                         "max |error|": float(np.abs(err).max())})
    df = pd.DataFrame(rows)
    if len(df):
        df = df.set_index(["seed", "method", "group", "axis"])
    df.attrs["simulated"] = True
    return df


def fused_estimates(filtered: dict, truths: dict, *, n_boot: int = 200):
    """Per (seed, method, group): the robust SE(3) mean of its filtered configuration
    results, its error against the group's true mount, and the bootstrap 1-sigma over the
    configurations. A DataFrame (simulated) and the fused transforms by key."""
    import pandas as pd

    rows, fused = [], {}
    for key in sorted({k[:3] for k in filtered}):
        Xs = [f["X"] for k, f in filtered.items() if k[:3] == key and f["X"] is not None]
        if not Xs:
            continue
        X, w = mean_transform(Xs)
        fused[key] = X
        e = transform_errors(X, truths[(key[0], key[2])])
        row = {"seed": key[0], "method": key[1], "group": key[2] + 1,
               "n_configurations": len(Xs), "error_rotation_deg": e["rotation_deg"],
               "error_translation_mm": e["translation_mm"]}
        if len(Xs) > 1:
            s_r, s_t = sigmas(bootstrap_covariance(Xs, n_boot=n_boot, seed=0))
            row.update(sigma_rotation_deg=float(np.linalg.norm(s_r)),
                       sigma_translation_mm=float(np.linalg.norm(s_t)))
        rows.append(row)
    df = pd.DataFrame(rows)
    if len(df):
        df = df.set_index(["seed", "method", "group"])
    df.attrs["simulated"] = True
    return df, fused


def study_coverage(records, level: float = 0.95) -> dict:
    """Coverage of the single-shot uncertainty over the trusted clouds of the study: the
    share of error components within their ``level`` interval (:func:`coverage`)."""
    use = [r for r in records if r["ok"] and r["covariance"] is not None
           and np.all(np.isfinite(r["covariance"]))]
    if not use:
        return {"level": level, "n": 0, "all": np.nan, "per_component": [np.nan] * 6,
                "joint": np.nan}
    return coverage([r["error_vector"] for r in use], [r["covariance"] for r in use], level)


def summarise(tables, fused) -> dict:
    """The headline numbers: average RV / SD (translation mm, rotation deg; mean over
    groups and axes, as the paper's averages), and the largest fused error."""
    if not len(tables):
        return {}
    t = tables.reset_index()
    tr, rot = t[t["axis"].str.endswith("(mm)")], t[t["axis"].str.endswith("(deg)")]
    out = {"avg_rv_mm": float(tr["RV"].mean()), "avg_rv_deg": float(rot["RV"].mean()),
           "avg_sd_mm": float(tr["SD"].mean()), "avg_sd_deg": float(rot["SD"].mean()),
           "max_abs_error_mm": float(tr["max |error|"].max()),
           "max_abs_error_deg": float(rot["max |error|"].max())}
    if len(fused):
        out.update(fused_error_mm=float(fused["error_translation_mm"].max()),
                   fused_error_deg=float(fused["error_rotation_deg"].max()),
                   fused_error_mm_mean=float(fused["error_translation_mm"].mean()),
                   fused_error_deg_mean=float(fused["error_rotation_deg"].mean()))
    return out


def paper_comparison(summary: dict):
    """The study's averages beside the paper's (its real camera; no ground truth)."""
    import pandas as pd

    rows = {k: {"this study (simulated)": summary.get(k, np.nan),
                "paper (real L215u)": v} for k, v in PAPER_AVERAGES.items()}
    return pd.DataFrame(rows).T


@dataclass
class StudyResult:
    """Everything one study produced (simulated): the config, the per-cloud records, the
    filtered result per (seed, method, group, configuration), the RV / SD table, the fused
    estimates, the truths, the single-shot coverage and the summary."""

    config: StudyConfig
    records: list
    filtered: dict
    tables: object
    fused: object
    fused_X: dict
    truths: dict
    coverage: dict
    summary: dict = field(default_factory=dict)

    def per_configuration(self):
        """One row per (seed, method, group, configuration): the filtered result's axis
        values, its error, and the filter's counts. A DataFrame, simulated."""
        import pandas as pd

        rows = []
        for (seed, method, g, c), f in self.filtered.items():
            row = {"seed": seed, "method": method, "group": g + 1, "configuration": c + 1,
                   "n_ok": f["n_ok"], "n_kept": f["n_kept"]}
            if f["X"] is not None:
                row.update(dict(zip(AXES, axis_values(f["X"]))))
                e = transform_errors(f["X"], self.truths[(seed, g)])
                row.update(error_rotation_deg=e["rotation_deg"],
                           error_translation_mm=e["translation_mm"])
            rows.append(row)
        df = pd.DataFrame(rows).set_index(["seed", "method", "group", "configuration"])
        df.attrs["simulated"] = True
        return df

    def comparison(self):
        return paper_comparison(self.summary)


def run_study(config: StudyConfig | None = None, executor=None, *, progress=None) -> StudyResult:
    """Run the whole protocol: tasks through ``executor`` (see
    :func:`lrbo_lib.study.run_tasks`), the filter per configuration, the tables, the fused
    estimates and the coverage. Simulated."""
    config = config or StudyConfig()
    records = run_tasks(make_tasks(config), executor, progress=progress)
    return analyse(config, records)


def analyse(config: StudyConfig, records) -> StudyResult:
    """The analysis of :func:`run_study` on given records (e.g. re-loaded from JSON)."""
    truths = {(s, g): T for s in config.seeds for g, T in enumerate(group_mounts(config, s))}
    filtered = _filtered(records, config)
    tables = group_tables(filtered, truths)
    fused, fused_X = fused_estimates(filtered, truths)
    res = StudyResult(config, list(records), filtered, tables, fused, fused_X, truths,
                      study_coverage(records))
    res.summary = summarise(tables, fused)
    return res


def fused_error_vectors(result: StudyResult) -> dict:
    """Error vectors (:func:`lrbo_lib.uncertainty.error_vector`) of the fused estimates."""
    return {k: error_vector(X, result.truths[(k[0], k[2])]) for k, X in result.fused_X.items()}
