"""Indoor multi-view reconstruction in the base frame (SIMULATED room corner).

Eye-in-hand views of two walls, tables and boxes around the robot are fused with:

* ``uncalibrated``: a CAD-style mount guess (lrbo_lib.sim.tabletop.nominal_camera_mount);
* ``workbench``: lrbo's own eye-in-hand calibration (3 simulated captures of the rig);
* ``true``: the simulated ground-truth mount;
* ``rot_1deg``, ``trans_3mm``, ``trans_5mm``: the true mount with an error of that size
  (mean over random directions), plus a sweep of error sizes for the figure.

Sharpness of the walls (lrbo_lib.reconstruction.plane_thickness): the fused RMS to a
plane (the issue's metric, carries the sensor's noise floor), the RMS of per-view cell
means (noise averaged within each view), and the spread of the views' offsets.

Writes benchmarks/results/reconstruction.json, figures/reconstruction_sharpness.png and
figures/reconstruction_fusion.png. Usage::

    python benchmarks/reconstruction.py              # 8 views, 8 directions per size
    python benchmarks/reconstruction.py --views 4 --directions 2   # quick look
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from lrbo_lib.reconstruction import fuse_views
from lrbo_lib.sim.room import room_sharpness, run_sharpness_sweep, simulate_room_views
from lrbo_lib.sim.tabletop import nominal_camera_mount, workbench_calibration
from lrbo_lib.transforms import transform_errors

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("rms_mm", "rms_denoised_mm", "view_offset_spread_mm", "floor_mm", "placement_error_mm")


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr)


def fusion_figure(views, mounts):
    from lrbo_lib.viz import screenshot, set_backend
    from lrbo_lib.viz_demos import fusion_plotter

    set_backend("static")
    fus = {name: fuse_views(views.points_cam, views.T_base_flange, mounts[name])
           for name in ("uncalibrated", "workbench")}
    panels = {"uncalibrated (CAD mount guess)": fus["uncalibrated"],
              "calibrated (workbench)": fus["workbench"]}
    for view, name in (("oblique", "reconstruction_fusion.png"),
                       ("top", "reconstruction_fusion_top.png")):
        pl = fusion_plotter(panels, window_size=(1400, 600), view=view)
        screenshot(pl, ROOT / "figures" / name)
        pl.close()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--directions", type=int, default=8, help="random error directions per size")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rig-seed", type=int, default=7)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/reconstruction.json"))
    ap.add_argument("--fusion-figure-only", action="store_true",
                    help="only redraw figures/reconstruction_fusion.png (same seeds)")
    args = ap.parse_args(argv)
    if args.fusion_figure_only:
        wb = workbench_calibration(args.rig_seed)
        views = simulate_room_views(wb["X_true"], args.views, seed=args.seed)
        fusion_figure(views, {"uncalibrated": nominal_camera_mount(), "workbench": wb["X"]})
        return 0
    t0 = time.perf_counter()
    wb = workbench_calibration(args.rig_seed)
    X_true = wb["X_true"]
    views = simulate_room_views(X_true, args.views, seed=args.seed)
    mounts = {"uncalibrated": nominal_camera_mount(), "workbench": wb["X"], "true": X_true}
    res = {name: room_sharpness(views, X) for name, X in mounts.items()}
    sweep = run_sharpness_sweep(views, rotations_deg=(0.1, 0.25, 0.5, 1.0, 2.0),
                                translations_mm=(1.0, 3.0, 5.0, 10.0),
                                n_directions=args.directions, seed=args.seed,
                                progress=_progress)
    df = pd.DataFrame(sweep)
    for name, kind, mag in (("rot_1deg", "rotation", 1.0), ("trans_3mm", "translation", 3.0),
                            ("trans_5mm", "translation", 5.0)):
        sel = df[(df.kind == kind) & (df.magnitude == mag)]
        res[name] = {"mean": {k: float(sel[k].mean()) for k in KEYS},
                     "std_over_directions": {k: float(sel[k].std()) for k in KEYS}}
    table = pd.DataFrame({n: {k: r["mean"][k] for k in KEYS} for n, r in res.items()}).T
    table.columns = ["fused RMS (mm)", "RMS per-view cells (mm)", "view offset spread (mm)",
                     "noise floor (mm)", "|placement| (mm)"]
    print(f"wall sharpness (SIMULATED room corner, {len(views)} eye-in-hand views, mean of "
          "both walls; perturbed rows: mean over random directions)")
    print(table.round(3).to_string())
    d = res["workbench"]["mean"]["rms_mm"] - res["true"]["mean"]["rms_mm"]
    print(f"\nworkbench - true fused RMS: {d:+.3f} mm; workbench X error (simulated): "
          f"{wb['error']}")
    out = {"simulated": True, "n_views": len(views), "seed": args.seed,
           "rig_seed": args.rig_seed, "n_directions": args.directions,
           "uncalibrated_mount_error_vs_truth": transform_errors(mounts["uncalibrated"], X_true),
           "workbench_calibration": {"ok": wb["ok"], "error_vs_truth": wb["error"]},
           "results": {n: {k: v for k, v in r.items()} for n, r in res.items()},
           "workbench_minus_true_rms_mm": d, "sweep": sweep,
           "notes": ["fused RMS includes each view's sensor noise (floor_mm); "
                     "rms_denoised_mm averages each view in 10 mm cells on the plane first",
                     "view_offset_spread_mm is the misalignment across views alone",
                     "placement_error_mm is against the true wall planes: a common offset of "
                     "all views that sharpness cannot see"],
           "elapsed_s": round(time.perf_counter() - t0, 1)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    import matplotlib

    matplotlib.use("Agg")
    from lrbo_lib.viz_demos import sharpness_figure

    fig = sharpness_figure(sweep, {"workbench": res["workbench"]["mean"]})
    fig.savefig(ROOT / "figures/reconstruction_sharpness.png", dpi=110)
    fusion_figure(views, mounts)
    print(f"wrote {args.out}, figures/reconstruction_sharpness.png, "
          f"figures/reconstruction_fusion.png ({out['elapsed_s']} s)")
    return 0


if __name__ == "__main__":
    np.set_printoptions(suppress=True)
    sys.exit(main())
