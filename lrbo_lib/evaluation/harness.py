"""The evaluation harness: one loop per experiment, shared by the benchmarks, the demo
and the notebooks (all on SIMULATED data).

* registration pairs: :func:`evaluate_registration` / :func:`summarise_registration`;
* detection scenes: :func:`evaluate_detection` / :func:`summarise_detection`;
* single-shot calibration: :func:`simulate_captures`, :func:`run_single_shot`,
  :func:`summarise_single_shot`, :func:`mm_roundtrip`;
* the demo: :func:`simulate_capture_folders` and :func:`demo_rows`.

Pure metrics live in :mod:`lrbo_lib.evaluation.metrics`. Nothing here prints: progress
goes through an optional ``tqdm``-like ``progress`` callable.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..boxes import box_iou_3d
from ..calibration import calibrate, calibrate_capture
from ..capture import load_capture, load_captures, save_capture
from ..config import DEPTH_ASSOCIATIONS, CalibrationConfig
from ..detection import detect_base_learned, detect_box_geometric
from ..registration import PAIR_METHODS as REG_METHODS
from ..registration import register
from ..sim.cell import LABELS, NoiseModel, simulate_capture
from .metrics import registration_metrics

__all__ = ["evaluate_registration", "summarise_registration", "evaluate_detection",
           "summarise_detection", "VISIBLE_BASE_POINTS", "simulate_captures",
           "run_single_shot", "summarise_single_shot", "mm_roundtrip", "ROT_OK_DEG",
           "TRANS_OK_MM", "VISIBLE_FRACTION", "simulate_capture_folders", "demo_rows",
           "check_same_rig", "add_depth_association_option"]


def add_depth_association_option(parser) -> None:
    """Add the benchmarks' ``--depth-association`` option to an argparse parser: the depth
    fit's correspondences (``RegistrationConfig.depth_association``), default the config's."""
    default = CalibrationConfig().registration.depth_association
    parser.add_argument("--depth-association", default=default, choices=DEPTH_ASSOCIATIONS,
                        help="the depth fit's correspondences (RegistrationConfig."
                             f"depth_association); default {default}")


def _it(progress, seq, desc, total=None):
    return progress(seq, total=total or len(seq), desc=desc) if progress else seq


def evaluate_registration(split, methods=None, *, max_pairs: int = 0, progress=None):
    """Run pair-registration methods on a dataset split; one row per (method, pair).

    Parameters
    ----------
    split : :class:`lrbo_lib.sim.pairs.RegistrationSplit`
    methods : iterable of names in :data:`lrbo_lib.registration.PAIR_METHODS` (default all)
    max_pairs : evenly spread subset of the split (0: all pairs)
    progress : optional ``tqdm``-like callable

    Returns a pandas DataFrame with the metrics, SPS/TPS, time_s, and the estimate.
    """
    import pandas as pd

    names = list(methods or REG_METHODS)
    unknown = [n for n in names if n not in REG_METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {list(REG_METHODS)}")
    idx = np.arange(len(split))
    if max_pairs and max_pairs < len(idx):
        idx = np.unique(np.linspace(0, len(idx) - 1, max_pairs).astype(int))
    M, N = split.reference_points, split.reference_normals
    rows = []
    for name in names:
        it = _it(progress, idx, name)
        for i in it:
            pair = split[int(i)]
            t0 = time.perf_counter()
            res = register(name, pair.source_points, M, N, sensor_origin=pair.sensor_origin)
            dt = time.perf_counter() - t0
            m = registration_metrics(res.T_cam_base, pair.T_src_base, pair.source_points, M)
            rows.append({"method": name, "pair": int(i), **m, "sps": len(pair.source_points),
                         "tps": len(M), "time_s": dt, "T_est": res.T_cam_base,
                         "ok": bool(res.ok), "reason": res.reason})
    return pd.DataFrame(rows)


def summarise_registration(rows):
    """The paper's registration table (means) plus medians and success rates, per method."""
    g = rows.groupby("method", sort=False)
    table = g[["rmse_r", "rmse_t", "rre_deg", "rte_m", "re_deg", "or", "sps", "tps",
               "time_s"]].mean()
    table.columns = ["RMSE[R]", "RMSE[T]", "RRE (deg)", "RTE (m)", "RE (deg)", "OR",
                     "SPS", "TPS", "T (s)"]
    table["median RRE (deg)"] = g["rre_deg"].median()
    table["median RTE (mm)"] = 1000 * g["rte_m"].median()
    table["success (5 deg, 5 cm)"] = g["success"].mean()
    table["strict success (1 deg, 5 mm)"] = g["success_strict"].mean()
    table["N"] = g.size()
    return table


#: a detection scene "shows the base" when at least this many base/shoulder points were
#: rendered (the recall and IoU statistics are stated on these scenes)
VISIBLE_BASE_POINTS = 500


def evaluate_detection(scenes, detectors=("learned", "geometric"), *, progress=None):
    """Run base detectors on detection scenes; one row per (scene, detector), a DataFrame.

    ``scenes``: a :class:`lrbo_lib.sim.scenes.DetectionSplit` (or any sequence of
    :class:`~lrbo_lib.sim.scenes.DetectionScene`). Columns: scene, kind, mode, has_robot,
    visible (>= VISIBLE_BASE_POINTS base points), detector, ok, score, iou (exact 3D IoU
    with the label box; 0 when nothing was detected), time_s, reason.
    """
    import pandas as pd

    run = {"learned": lambda s: detect_base_learned(s.points_cam),
           "geometric": lambda s: detect_box_geometric(s.points_cam, s.joints_rad)}
    bad = [d for d in detectors if d not in run]
    if bad:
        raise ValueError(f"unknown detector(s) {bad}; choose from {list(run)}")
    rows = []
    for name in detectors:  # one pass per detector: neither runs in the other's wake
        it = _it(progress, range(len(scenes)), f"{name} detector")
        for i in it:
            s = scenes[i]
            r = run[name](s)
            best = r.best
            iou = box_iou_3d(best.box, s.box) if (r.ok and s.box is not None) else 0.0
            rows.append({"scene": s.index, "kind": s.kind, "mode": s.mode,
                         "has_robot": s.has_robot,
                         "visible": bool(s.has_robot and s.n_base_points >= VISIBLE_BASE_POINTS),
                         "detector": name, "ok": bool(r.ok),
                         "score": float(best.score) if best is not None else 0.0,
                         "iou": float(iou), "time_s": float(r.time_s), "reason": r.reason})
    return pd.DataFrame(rows)


def summarise_detection(rows):
    """The paper's detection table per detector: score and 3D IoU (mean, SD, N) on scenes
    with a visible base, recall (IoU > 0.5), false detections on robot-free scenes, time."""
    import pandas as pd

    out = {}
    for name, g in rows.groupby("detector", sort=False):
        vis, empty = g[g["visible"]], g[~g["has_robot"]]
        out[name] = {"score mean": vis["score"].mean(), "score SD": vis["score"].std(ddof=0),
                     "IoU mean": vis["iou"].mean(), "IoU SD": vis["iou"].std(ddof=0),
                     "N": len(vis), "recall@0.5": (vis["iou"] > 0.5).mean(),
                     "N no robot": len(empty),
                     "false detections": (empty["ok"].mean() if len(empty) else float("nan")),
                     "median t (s)": g["time_s"].median()}
    return pd.DataFrame(out).T


# ------------------------------------------------------------ single-shot calibration
#: a calibration is correct within these (simulated ground truth)
ROT_OK_DEG, TRANS_OK_MM = 1.0, 5.0
#: "base visible": at least this share of the base's image footprint is unoccluded
#: (:func:`lrbo_lib.sim.cell.base_visible_fraction`); success is also stated on these
VISIBLE_FRACTION = 0.5


def simulate_captures(mode: str, n: int, seed0: int = 1000, *, robot: str = "ur5e",
                      progress=None) -> list:
    """``n`` seeded SIMULATED captures of one mode: [(seed, Capture), ...]."""
    return [(seed0 + i, simulate_capture(robot, mode, seed0 + i).capture)
            for i in _it(progress, range(n), f"simulating {mode}")]


def run_single_shot(captures, config: CalibrationConfig | None = None, *, progress=None,
                    desc="calibrating") -> list:
    """Calibrate each (seed, capture) on its own; one row per capture (dicts)."""
    cfg = config or CalibrationConfig()
    rows = []
    for seed, cap in _it(progress, captures, desc):
        r = calibrate_capture(cap, cfg)
        err = r.error or {"rotation_deg": np.nan, "translation_mm": np.nan}
        rot, tr = err["rotation_deg"], err["translation_mm"]
        correct = bool(np.isfinite(rot) and rot < ROT_OK_DEG and tr < TRANS_OK_MM)
        rows.append({"seed": seed, "ok": r.ok, "correct": correct, "rotation_deg": rot,
                     "translation_mm": tr, "reason": r.quality.get("reason", ""),
                     "n_roi_points": r.quality.get("n_roi_points", 0),
                     "base_distance_m": float(np.linalg.norm(cap.T_cam_base_gt()[:3, 3])),
                     "base_visible_fraction": cap.meta.get("base_visible_fraction", np.nan),
                     # what benchmarks/gate_sweep.py --clean re-judges at other limits
                     "predicted_error": r.quality.get("predicted_error"),
                     "depth_correction_applied": bool(r.quality.get("depth_correction_applied")),
                     "lateral_scale": r.quality.get("lateral_scale"),
                     "lateral_scale_sigma": r.quality.get("lateral_scale_sigma"),
                     "lateral_scale_xy": r.quality.get("lateral_scale_xy"),
                     "lateral_scale_xy_sigma": r.quality.get("lateral_scale_xy_sigma"),
                     "lateral_aspect_sigma": r.quality.get("lateral_aspect_sigma"),
                     "principal_shift_deg": r.quality.get("principal_shift_deg"),
                     "principal_shift_sigma_deg": r.quality.get("principal_shift_sigma_deg"),
                     "principal_field_share": r.quality.get("principal_field_share"),
                     "timing_s": r.timing_s})
    return rows


def summarise_single_shot(rows) -> dict:
    """Success rates, wrong-but-ok count, median / p90 errors of accepted results, times."""
    n = len(rows)
    vis = np.array([r["base_visible_fraction"] >= VISIBLE_FRACTION for r in rows])
    correct = np.array([r["correct"] for r in rows])
    ok = np.array([r["ok"] for r in rows])
    rot = np.array([r["rotation_deg"] for r in rows], float)
    tr = np.array([r["translation_mm"] for r in rows], float)
    acc = ok & np.isfinite(rot)
    tot = np.array([r["timing_s"].get("total", np.nan) for r in rows])
    stages = {}
    for k in ("detection", "registration", "refine", "checks", "model"):
        vals = [r["timing_s"].get(k) for r in rows if k in r["timing_s"]]
        stages[k] = float(np.median(vals)) if vals else float("nan")

    def stat(f, v, m):
        return float(f(v[m])) if m.any() else float("nan")

    fin = np.isfinite(rot)
    return {
        "n": n, "success_rate": float(correct.mean()), "n_visible": int(vis.sum()),
        "success_rate_visible": float(correct[vis].mean()) if vis.any() else float("nan"),
        # what the bar counts: right and trusted (a flagged right answer is no use)
        "trusted_right_rate": float((ok & correct).mean()) if n else float("nan"),
        "trusted_right_rate_visible": (float((ok & correct)[vis].mean()) if vis.any()
                                       else float("nan")),
        "accepted": int(ok.sum()), "unflagged_failures": int(np.sum(ok & ~correct)),
        "flagged_but_correct": int(np.sum(~ok & correct)),
        "median_rot_deg_all": stat(np.median, rot, fin),
        "median_trans_mm_all": stat(np.median, tr, fin),
        "median_rot_deg_accepted": stat(np.median, rot, acc),
        "median_trans_mm_accepted": stat(np.median, tr, acc),
        "p90_rot_deg_accepted": stat(lambda v: np.percentile(v, 90), rot, acc),
        "p90_trans_mm_accepted": stat(lambda v: np.percentile(v, 90), tr, acc),
        "median_time_s": float(np.nanmedian(tot)), "median_stage_s": stages,
    }


def mm_roundtrip(captures, k: int, config: CalibrationConfig | None = None) -> list:
    """Captures written in millimetres and read back must calibrate the same:
    [(same verdict, ok, translation error mm, max |X difference|), ...] for the first k."""
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed, cap in captures[:k]:
            d = Path(tmp) / f"cap_{seed}"
            save_capture(cap, d, units="mm")
            back = load_capture(d)
            r1, r2 = calibrate_capture(cap, config), calibrate_capture(back, config)
            out.append((r1.ok == r2.ok, r2.ok,
                        r2.error["translation_mm"] if r2.error else np.nan,
                        float(np.abs(r1.X - r2.X).max()) if r1.ok and r2.ok else np.nan))
    return out


# ------------------------------------------------------------------------- demo
#: a trusted demo result further than this from the simulated truth counts as WRONG
DEMO_TOL_DEG, DEMO_TOL_MM = 1.0, 5.0


def simulate_capture_folders(robot, mode, out, seed, count, units="m", noise_scale=1.0, *,
                             progress=None) -> list:
    """Simulate ``count`` captures into out/capture_000...; returns [(folder, n_points)].

    All captures share one camera rig (``rig_seed=seed``): the same camera mount
    (eye-in-hand) or the same fixed camera (eye-to-hand), with a new robot pose each,
    so they can be combined by ``lrbo calibrate``. Each folder also gets ``labels.npy``.
    """
    if count < 1:
        raise ValueError(f"--count must be at least 1, got {count}")
    if not math.isfinite(noise_scale) or noise_scale < 0:
        raise ValueError(f"--noise-scale must be a finite number >= 0, got {noise_scale}")
    if units not in ("m", "mm"):
        raise ValueError(f"--units must be 'm' or 'mm', got {units!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    noise = NoiseModel().scaled(noise_scale)
    written = []
    for i in _it(progress, range(count), f"simulating {mode}"):
        sim = simulate_capture(robot, mode, seed=seed + i, noise=noise, rig_seed=seed)
        cap = sim.capture
        cap.meta = dict(cap.meta or {}, simulated=True, noise_scale=float(noise_scale),
                        labels={"file": "labels.npy", "names": dict(LABELS)})
        folder = save_capture(cap, out / f"capture_{i:03d}", units=units)
        labels = np.asarray(sim.scan.labels, dtype=np.int8)
        if len(labels) != len(cap.points_cam):
            raise RuntimeError("simulator labels and points disagree in length")
        np.save(folder / "labels.npy", labels)
        written.append((folder, len(cap.points_cam)))
    return written


def check_same_rig(captures, tol_deg=0.05, tol_mm=0.5) -> None:
    """Several captures are combined as views of ONE camera mounting; when they carry
    ground truth, it must agree (ValueError otherwise: they come from different rigs)."""
    from ..transforms import transform_errors

    gts = [(c, next(iter(c.ground_truth.values()))) for c in captures if c.ground_truth]
    if len(gts) < 2:
        return
    c0, X0 = gts[0]
    for c, X in gts[1:]:
        e = transform_errors(X, X0)
        if e["rotation_deg"] > tol_deg or e["translation_mm"] > tol_mm:
            name = next(iter(c.ground_truth))
            raise ValueError(
                f"captures {c0.source} and {c.source} have different ground-truth {name} "
                f"({e['rotation_deg']:.2f} deg / {e['translation_mm']:.1f} mm apart): they do "
                "not come from one camera mounting, so they cannot be combined; calibrate "
                "them one at a time")


def demo_rows(root, seed: int, count: int, config: CalibrationConfig | None = None, *,
              progress=None) -> tuple[list, list]:
    """The demo: per mode, simulate ``count`` captures into ``root/<mode>``, reload and
    calibrate each on its own. Returns (rows, notes); a row is (mode, n, n_trusted,
    n_wrong, rotation errors, translation errors, calibration s/capture, simulation
    s/capture); notes name the untrusted and the wrong ones."""
    rows, notes = [], []
    for mode in ("eye-in-hand", "eye-to-hand"):
        t0 = time.perf_counter()
        written = simulate_capture_folders("ur5e", mode, Path(root) / mode, seed, count,
                                           progress=progress if count > 1 else None)
        t_sim = time.perf_counter() - t0
        n_ok = n_wrong = 0
        rot, tr, t_cal = [], [], 0.0
        for folder, _ in _it(progress if count > 1 else None, written, f"calibrating {mode}"):
            t0 = time.perf_counter()
            res = calibrate(load_captures([folder]), config)
            t_cal += time.perf_counter() - t0
            err = res.error or {}
            r_deg, t_mm = err.get("rotation_deg"), err.get("translation_mm")
            if res.ok:
                n_ok += 1
                rot.append(r_deg)
                tr.append(t_mm)
                if r_deg is None or r_deg > DEMO_TOL_DEG or t_mm > DEMO_TOL_MM:
                    n_wrong += 1
                    notes.append(f"WRONG ({mode}, {folder.name}): trusted but "
                                 f"{r_deg:.3f} deg / {t_mm:.2f} mm off")
            else:
                notes.append(f"UNTRUSTED ({mode}, {folder.name}): {res.quality.get('reason')}")
        n = len(written)
        rows.append((mode, n, n_ok, n_wrong, rot, tr, t_cal / n, t_sim / n))
    return rows, notes
