"""Accuracy against robot moves and time: one look at the robot base against a target
and n poses (all on the SIMULATED cell, errors against the simulated ground truth).

One eye-in-hand cell (one camera mounting ``T_flange_cam``, from ``seed``) is calibrated
in three ways, each repeated over seeded robot poses and noise:

* **single shot**: one robot move, one point cloud of the base,
  :func:`lrbo_lib.sim.simulate_capture` + :func:`lrbo_lib.calibrate_capture`;
* **multi-configuration**: k = 2...6 such captures at different robot poses, combined by
  the robust SE(3) mean of :func:`lrbo_lib.calibrate` (:func:`combine_results` applies
  the same mean to the per-capture results already computed, so each capture is
  calibrated once; a test checks it against ``calibrate``);
* **AX = XB with a checkerboard**: n = 3...30 robot poses of
  :func:`lrbo_lib.sim.targets.simulate_target_session` (0.2 mm / 0.035° target-pose noise
  at 0.5 m), every solver of :func:`lrbo_lib.handeye.solve_ax_xb`.

Time model (``TIME_MODEL``): each robot move takes ``MOVE_S`` = 5 s (the paper: "the
movement of the robot arm, which takes about 5 seconds"), each capture adds a camera time
(``CLOUD_CAPTURE_S`` = 0.02 s for a point cloud, from the paper's 25 clouds in about
0.5 s; ``IMAGE_CAPTURE_S`` = 0.03 s for one image frame, an assumption), and the compute
time is **measured** here: ``calibrate_capture``'s total per cloud, and per target pose
the board detection (OpenCV ``findChessboardCorners`` + ``solvePnP`` on rendered images
of the same session) plus the AX = XB solve. So
``time_s = moves · (MOVE_S + capture) + compute``.
"""

from __future__ import annotations

import time

import numpy as np

from ..calibration import calibrate_capture
from ..handeye import AX_XB_METHODS, solve_ax_xb
from ..sim.cell import simulate_capture
from ..sim.targets import detect_target_pose, render_target_image, simulate_target_session
from ..transforms import mean_transform, transform_errors

__all__ = ["MOVE_S", "CLOUD_CAPTURE_S", "IMAGE_CAPTURE_S", "TIME_MODEL", "combine_results",
           "compare_by_moves", "moves_figure", "poses_to_match"]

MOVE_S = 5.0
CLOUD_CAPTURE_S = 0.02
IMAGE_CAPTURE_S = 0.03
TIME_MODEL = {"move_s": MOVE_S, "cloud_capture_s": CLOUD_CAPTURE_S,
              "image_capture_s": IMAGE_CAPTURE_S,
              "formula": "time_s = moves * (move_s + capture_s) + measured compute_s"}
FULL = {"n_repeats": 10, "k_max": 6, "n_poses": list(range(3, 31))}
QUICK = {"n_repeats": 1, "k_max": 3, "n_poses": [3, 4, 5, 6, 8, 10, 12, 15, 20],
         "target_repeats": 2}


def _it(progress, seq, desc):
    return progress(seq, total=len(seq), desc=desc) if progress else seq


def combine_results(results):
    """The robust SE(3) mean that :func:`lrbo_lib.calibrate` takes over the trusted
    per-capture results: ``(X, n_used)``, X NaN when none is trusted."""
    good = [r.X for r in results if r.ok]
    if not good:
        return np.full((4, 4), np.nan), 0
    return mean_transform(good)[0], len(good)


def _errors(X, X_true):
    if not np.all(np.isfinite(X)):
        return np.nan, np.nan
    e = transform_errors(X, X_true)
    return e["rotation_deg"], e["translation_mm"]


def _base_runs(seed, repeats, k_max, rig_seed, progress):
    """Per repeat: k_max captures of one rig at different poses, each calibrated once."""
    rows, X_true = [], None
    jobs = [(r, j) for r in range(repeats) for j in range(k_max)]
    results = {}
    for r, j in _it(progress, jobs, "robot-base captures (simulated)"):
        s = 1000 * (seed + 1) + 10 * r + j
        cap = simulate_capture("ur5e", "eye-in-hand", s, rig_seed=rig_seed).capture
        X_true = cap.ground_truth["T_flange_cam"]
        results[(r, j)] = calibrate_capture(cap)
    for r in range(repeats):
        res = [results[(r, j)] for j in range(k_max)]
        one = res[0]
        rot, tr = _errors(one.X, X_true)
        rows.append({"method": "single-shot", "moves": 1, "repeat": r, "rotation_error_deg": rot,
                     "translation_error_mm": tr, "ok": one.ok,
                     "compute_s": one.timing_s.get("total", np.nan),
                     "time_s": MOVE_S + CLOUD_CAPTURE_S + one.timing_s.get("total", np.nan)})
        for k in range(2, k_max + 1):
            t0 = time.perf_counter()
            X, n_used = combine_results(res[:k])
            compute = sum(x.timing_s.get("total", 0.0) for x in res[:k]) + \
                time.perf_counter() - t0
            rot, tr = _errors(X, X_true)
            rows.append({"method": "multi-config", "moves": k, "repeat": r,
                         "rotation_error_deg": rot, "translation_error_mm": tr,
                         "ok": n_used == k, "compute_s": compute,
                         "time_s": k * (MOVE_S + CLOUD_CAPTURE_S) + compute})
    return rows, X_true


def _target_runs(seed, repeats, n_poses, X_true, progress):
    rows = []
    n_max = max(n_poses)
    for r in _it(progress, list(range(repeats)), "target sessions (simulated)"):
        s = simulate_target_session("eye-in-hand", n_max, seed=50_000 + 100 * seed + r,
                                    X=X_true)
        det = []
        for k, T in enumerate(s.T_cam_target_true[:5]):  # the detector's compute time
            img = render_target_image(T, s.board, rng=np.random.default_rng(k))
            t0 = time.perf_counter()
            detect_target_pose(img, s.board)
            det.append(time.perf_counter() - t0)
        det_s = float(np.median(det))
        for n in n_poses:
            for m in AX_XB_METHODS:
                t0 = time.perf_counter()
                try:
                    X = solve_ax_xb(s.T_base_flange_list[:n], s.T_cam_target_list[:n], m)
                    ok = True
                except ValueError:
                    X, ok = np.full((4, 4), np.nan), False
                compute = time.perf_counter() - t0 + n * det_s
                rot, tr = _errors(X, s.X)
                rows.append({"method": f"axxb-{m}", "moves": n, "repeat": r,
                             "rotation_error_deg": rot, "translation_error_mm": tr, "ok": ok,
                             "compute_s": compute,
                             "time_s": n * (MOVE_S + IMAGE_CAPTURE_S) + compute})
    return rows


def poses_to_match(table, single_shot) -> dict:
    """Per solver, the smallest n whose median errors are both at or below the single
    shot's median errors, or None when no n in the table reaches it."""
    out = {}
    for m in AX_XB_METHODS:
        sub = table[table["method"] == f"axxb-{m}"].sort_values("moves")
        hit = sub[(sub["rotation_error_deg"] <= single_shot["rotation_error_deg"]) &
                  (sub["translation_error_mm"] <= single_shot["translation_error_mm"])]
        out[m] = int(hit["moves"].iloc[0]) if len(hit) else None
    return out


def compare_by_moves(*, seed: int = 0, quick: bool = False, n_repeats: int | None = None,
                     progress=None) -> dict:
    """Accuracy against robot moves and against total time (SIMULATED, eye-in-hand).

    Parameters
    ----------
    seed : the cell (camera mounting) and the seeds of every repeat derive from it
    quick : 1 repeat of the robot-base runs with k = 2, 3, 2 target sessions and
        n = 3...20 (9 counts; under a minute); otherwise 10 repeats, k = 2...6, n = 3...30
    n_repeats : overrides the number of repeats (robot-base runs and target sessions)
    progress : optional ``tqdm``-like callable ``progress(seq, total=, desc=)``

    Returns
    -------
    dict with
        ``table``: pandas DataFrame, one row per (method, moves): method, moves, time_s,
        rotation_error_deg, translation_error_mm (medians over repeats), seeds (the
        number of repeats), n_untrusted, simulated (True);
        ``raw``: the per-repeat rows;
        ``axxb_poses_to_match_single_shot``: solver -> smallest n or None;
        ``single_shot``: its median errors and time;
        ``figure``: a matplotlib Figure, error against moves and against time (log x);
        ``time_model``, ``seed``, ``simulated``.
    """
    import pandas as pd

    plan = dict(QUICK if quick else FULL)
    repeats = n_repeats or plan["n_repeats"]
    t_repeats = n_repeats or plan.get("target_repeats", repeats)
    base, X_true = _base_runs(seed, repeats, plan["k_max"], 900 + seed, progress)
    raw = pd.DataFrame(base + _target_runs(seed, t_repeats, plan["n_poses"], X_true, progress))
    g = raw.groupby(["method", "moves"], sort=False)
    table = g[["time_s", "rotation_error_deg", "translation_error_mm"]].median().reset_index()
    table["seeds"] = g.size().to_numpy()
    table["n_untrusted"] = g["ok"].apply(lambda s: int((~s.astype(bool)).sum())).to_numpy()
    table["simulated"] = True
    one = table[table["method"] == "single-shot"].iloc[0]
    single = {"rotation_error_deg": float(one["rotation_error_deg"]),
              "translation_error_mm": float(one["translation_error_mm"]),
              "time_s": float(one["time_s"]), "simulated": True}
    return {"table": table, "raw": raw, "single_shot": single,
            "axxb_poses_to_match_single_shot": poses_to_match(table, single),
            "figure": moves_figure(table), "time_model": dict(TIME_MODEL), "seed": seed,
            "simulated": True}


def moves_figure(table):
    """Two panels, error against robot moves and against total time (log x), each error
    divided by the single shot's median: translation solid, rotation dashed, so the
    single shot sits at 1 and a curve below 1 in both is at least as accurate."""
    from matplotlib.figure import Figure

    one = table[table["method"] == "single-shot"].iloc[0]
    fig = Figure(figsize=(13, 4.6), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, x, lab in zip(axes, ("moves", "time_s"), ("robot moves", "total time (s)")):
        for i, (name, sub) in enumerate(table.groupby("method", sort=False)):
            sub = sub.sort_values(x)
            style = {"color": f"C{i}", "marker": "*" if name == "single-shot" else "o",
                     "ms": 12 if name == "single-shot" else 3}
            ax.plot(sub[x], sub["translation_error_mm"] / one["translation_error_mm"],
                    label=f"{name}: translation", **style)
            ax.plot(sub[x], sub["rotation_error_deg"] / one["rotation_error_deg"], ls="--",
                    lw=0.9, label=f"{name}: rotation", **style)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set(xscale="log", yscale="log", xlabel=lab,
               title=f"median error of X against {lab} (simulated)")
    axes[0].set_ylabel("error / single-shot median error\n(translation solid, rotation dashed)")
    axes[1].legend(fontsize=7, ncol=2)
    fig.suptitle(f"single shot (1 move, simulated): {one['rotation_error_deg']:.3f} deg, "
                 f"{one['translation_error_mm']:.2f} mm")
    return fig
