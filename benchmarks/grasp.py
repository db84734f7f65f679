"""Cube-grasping experiment on the SIMULATED tabletop (all numbers are simulated).

Cubes of 20, 25, 30 and 40 mm among clutter, scanned eye-in-hand, grasped with a
2F-85-class gripper (criterion: lrbo_lib/grasp.py docstring), judged against the true
cube pose. Every calibration plans from the SAME scans:

* ``workbench``: lrbo's own eye-in-hand calibration of the rig (3 simulated captures);
* ``true``: the simulated ground-truth mount;
* ``rot_1deg``, ``trans_3mm``, ``trans_5mm`` (and a wider sweep with ``--sweep``):
  the true mount with an error of that size, a new random direction per trial.

Every executed grasp is also re-judged with the fingers opened to the estimated edge plus
1-10 mm a side (``success_by_clearance``; the default plan opens 10 mm a side, which
absorbs about 10 mm of error): the tightest clearance a calibration still grasps at is
what it is worth when neighbours or fixtures limit the opening.

Writes benchmarks/results/grasp.json (``success_by_size`` and ``success_by_clearance``
per calibration), figures/grasp_success.png, figures/grasp_clearance.png and figures/grasp_examples.png (the first trial of each size
with the workbench's and the 12 mm calibration; green grasped, red missed). Usage::

    python benchmarks/grasp.py            # 20 trials per size
    python benchmarks/grasp.py --n 3      # quick look
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from lrbo_lib.grasp import ROBOTIQ_2F85
from lrbo_lib.sim.tabletop import (
    run_grasp_experiment,
    simulate_trials,
    summarise_grasps,
    workbench_calibration,
)

ROOT = Path(__file__).resolve().parents[1]
PERTURBED = {"rot_1deg": {"rotation_deg": 1.0}, "trans_3mm": {"translation_mm": 3.0},
             "trans_5mm": {"translation_mm": 5.0}}
SWEEP = {"rot_0.5deg": {"rotation_deg": 0.5}, "rot_2deg": {"rotation_deg": 2.0},
         "trans_8mm": {"translation_mm": 8.0}, "trans_12mm": {"translation_mm": 12.0}}


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr)


def figure(summary, path, kind="size"):
    import matplotlib

    matplotlib.use("Agg")
    from lrbo_lib.viz_demos import clearance_figure, success_rate_figure

    fig = success_rate_figure(summary) if kind == "size" else clearance_figure(summary)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def examples_figure(trials, rows, path):
    """The first trial of each size under the workbench's and the 12 mm calibration."""
    from lrbo_lib.viz import screenshot, set_backend
    from lrbo_lib.viz_demos import grasp_plotter

    set_backend("static")
    first = [t for t in trials if t.seed[2] == 0]
    pick = [next(r for r in rows if r["calibration"] == name and r["size_mm"] ==
                 round(t.size_m * 1e3, 1) and r["trial"] == 0)
            for name in ("workbench", "trans_12mm") for t in first]
    pl = grasp_plotter(first + first, pick, ncols=len(first), window_size=(1200, 600))
    screenshot(pl, path)
    pl.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="trials per cube size")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rig-seed", type=int, default=7)
    ap.add_argument("--no-sweep", action="store_true", help="skip the wider error sweep")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/grasp.json"))
    ap.add_argument("--examples-figure-only", action="store_true",
                    help="only redraw figures/grasp_examples.png (first trial of each size)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.examples_figure_only:
        wb = workbench_calibration(args.rig_seed)
        trials = simulate_trials(wb["X_true"], n_per_size=1, seed=args.seed)
        rows = run_grasp_experiment(trials, {"workbench": wb["X"],
                                             "trans_12mm": SWEEP["trans_12mm"]},
                                    wb["X_true"], seed=args.seed)
        examples_figure(trials, rows, ROOT / "figures/grasp_examples.png")
        return 0
    wb = workbench_calibration(args.rig_seed)
    X_true = wb["X_true"]
    trials = simulate_trials(X_true, n_per_size=args.n, seed=args.seed, progress=_progress)
    cal = {"workbench": wb["X"], "true": X_true, **PERTURBED}
    if not args.no_sweep:
        cal.update(SWEEP)
    rows = run_grasp_experiment(trials, cal, X_true, seed=args.seed, progress=_progress)
    summary = summarise_grasps(rows)
    table = pd.DataFrame({name: s["success_by_size"] for name, s in summary.items()}).T
    table.columns = [f"{c} mm" for c in table.columns]
    table["breaks down at (mm)"] = [s["breaks_down_at_mm"] for s in summary.values()]
    table["median centre error (mm)"] = [s["median_centre_error_mm"] for s in summary.values()]
    print(f"grasp success by cube size (SIMULATED, {args.n} trials per size, 2F-85-class "
          "gripper)")
    print(table.round(3).to_string())
    ctab = pd.DataFrame({name: s.get("success_by_clearance", {})
                         for name, s in summary.items()}).T
    ctab.columns = [f"{c} mm" for c in ctab.columns]
    ctab["tightest reliable (mm)"] = [s.get("min_clearance_mm") for s in summary.values()]
    print("\nsuccess (all sizes) against finger clearance a side, same executed grasps "
          "(SIMULATED; tightest reliable: >= 95% from there up)")
    print(ctab.round(3).to_string())
    print(f"workbench calibration vs truth (simulated): {wb['error']}, ok={wb['ok']}")
    failures = [r for r in rows if not r["success"]]
    reasons = pd.Series([re.split(r"[-\d(:]", r["reasons"][0])[0].strip() for r in failures])
    print("\nfirst reason of each miss:\n" + reasons.value_counts().to_string())
    out = {"simulated": True, "n_per_size": args.n, "seed": args.seed,
           "rig_seed": args.rig_seed, "gripper": ROBOTIQ_2F85.__dict__,
           "criterion": "lrbo_lib.grasp module docstring (yaw <= 15 deg; landing clearance "
                        "on the closing axis; lateral <= pad width/2 - 3 mm; fingertips in "
                        "[0, min(s - 8 mm, s/2)] above the table)",
           "perturbations": {**PERTURBED, **({} if args.no_sweep else SWEEP)},
           "perturbation_note": "each trial draws its own random direction of the error",
           "workbench_calibration": {"ok": wb["ok"], "reason": wb["reason"],
                                     "error_vs_truth": wb["error"],
                                     "n_captures": wb["n_captures"]},
           "calibrations": summary,
           "success_by_size": {k: v["success_by_size"] for k, v in summary.items()},
           "success_by_clearance": {k: v.get("success_by_clearance")
                                    for k, v in summary.items()},
           "min_clearance_mm": {k: v.get("min_clearance_mm") for k, v in summary.items()},
           "rows": [{k: v for k, v in r.items() if k != "T_base_tcp"} for r in rows],
           "elapsed_s": round(time.perf_counter() - t0, 1)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    figure(summary, ROOT / "figures/grasp_success.png")
    figure(summary, ROOT / "figures/grasp_clearance.png", kind="clearance")
    if not args.no_sweep:
        examples_figure(trials, rows, ROOT / "figures/grasp_examples.png")
    print(f"\nwrote {args.out}, figures/grasp_success.png, grasp_clearance.png and "
          "grasp_examples.png "
          f"({out['elapsed_s']} s)")
    return 0


if __name__ == "__main__":
    np.set_printoptions(suppress=True)
    sys.exit(main())
