"""Accuracy by 3D reconstruction on the simulated cell (every number is SIMULATED).

One run: single-shot eye-in-hand calibrations of one simulated rig; the paper's plane
(cuboid top, 40 static + 25 dynamic) and hemisphere (r 75 mm, 40 + 40) protocols with the
workbench's calibration, the true X and X perturbed by 1 deg about / 3 mm along each
camera axis; ``lrbo verify``'s check on 10 of the dynamic views for each; the depth-bias
study (scale 0.3-3 %, offset 1-3 mm, estimation off / auto / known). Camera: the cell's
default NoiseModel ("L215u-like": 1.0 mm at 0.5 m growing with z^2, 0.3 mm correlated,
flying pixels, dropouts), on a cropped 240 x 240 window of the 640 x 480 camera.

Writes benchmarks/results/accuracy.json, benchmarks/results/accuracy.txt and
figures/accuracy_offsets.png, figures/accuracy_depth_bias.png.

Usage::

    python benchmarks/accuracy.py            # full size (about 10 min on 2 cores)
    python benchmarks/accuracy.py --quick    # small sizes, results to *_quick.*
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from lrbo_lib.accuracy import hemisphere_table, plane_table
from lrbo_lib.evaluation.comparison import comparison_table, workbench_rows
from lrbo_lib.evaluation.reconstruction_accuracy import (
    DEPTH_BIASES,
    PERTURBATIONS,
    acquire,
    calibrate_rig,
    depth_calibrations,
    perturb,
    run_protocol,
)
from lrbo_lib.jsonio import json_safe
from lrbo_lib.sim.cell import NoiseModel
from lrbo_lib.sim.objects import CUBOID, HEMISPHERE
from lrbo_lib.verify import verify_captures

ROOT = Path(__file__).resolve().parents[1]
CAMERA = ("simulated L215u-like structured light (lrbo NoiseModel default: 1.0 mm at 0.5 m, "
          "x z^2, 0.3 mm correlated; 640x480, 74x50 deg)")


def _bar(**kw):
    return {k: (bool(v) if k == "met" else v) for k, v in kw.items()}


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr, leave=False)


def protocols(X_true, workbench, sizes, seed, out_txt):
    res = {}
    for spec in (CUBOID, HEMISPHERE):
        ns, nd = sizes[spec.kind]
        t0 = time.perf_counter()
        S = acquire(spec, X_true, n_static=ns, n_dynamic=nd, seed=seed, keep_full=True,
                    progress=_progress)
        variants = {"true": X_true, **{f"workbench_{k}": X for k, X in workbench.items()},
                    **{p: perturb(X_true, p) for p in PERTURBATIONS}}
        per, ver = {}, {}
        # lrbo verify on 10 views spread over both arcs (the views are ordered by azimuth)
        pick = np.unique(np.linspace(0, len(S.captures) - 1, min(10, len(S.captures))).round()
                         .astype(int))
        caps, obj_idx = [S.captures[i] for i in pick], [S.object_index[i] for i in pick]
        for name, X in variants.items():
            r = run_protocol(S, X, icp=True)
            per[name] = r.summary
            v = verify_captures(caps, X, "eye-in-hand", spec.kind, radius_m=0.075,
                                object_index=obj_idx)
            ver[name] = {"ok": v.ok, "chi2": v.chi2, "dof": v.dof, "p_value": v.p_value,
                         **v.spread, **{k: x for k, x in v.implied.items()
                                        if isinstance(x, float)}}
            if name == "workbench_0":
                tab = (plane_table if spec.kind == "plane" else hemisphere_table)(
                    r.static, r.dynamic, r.dynamic_icp)
                out_txt.append(f"\n{spec.kind} (simulated; workbench calibration; paper "
                               f"layout; {ns} static, {nd} dynamic):\n{tab.round(3)}")
        per["workbench"] = per["workbench_0"]
        ver["workbench"] = ver["workbench_0"]
        res[spec.kind] = {"protocol": per, "verify": ver, "n_static": ns, "n_dynamic": nd,
                          "wall_s": time.perf_counter() - t0, "views": S.views}
    return res


def depth_study(X_true, rig_seed, seeds, views, biases, sizes, seed):
    rows, proto = [], []
    for scale, offset in _progress(biases, len(biases), "depth bias"):
        r, res = depth_calibrations(scale, offset, rig_seed, seeds)
        rows += r
        noise = NoiseModel(depth_scale=scale, depth_offset_m=offset)
        S = acquire(HEMISPHERE, X_true, n_static=sizes[0], n_dynamic=sizes[1], seed=seed,
                    noise=noise, views=views[:sizes[1]])
        for variant, rs in res.items():
            dm = rs[0].extra.get("depth_model", {})
            model = (dm.get("scale", 1.0), dm.get("offset_m", 0.0))
            s = run_protocol(S, rs[0].X, icp=False, depth_model=model).summary
            proto.append({"camera_scale": scale, "camera_offset_mm": 1e3 * offset,
                          "variant": variant, "centre_offset_mm": s["centre_offset_mm"],
                          "true_centre_error_mm": s["true_centre_error_mm"],
                          "fused_radius_mm": s["fused_radius_mm"],
                          "x_translation_error_mm": s["x_translation_error_mm"]})
    return pd.DataFrame(rows), pd.DataFrame(proto)


def figure(res, depth_df, path_offsets, path_depth):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["true", "workbench"] + list(PERTURBATIONS)
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.2))
    p = res["plane"]["protocol"]
    x = np.arange(len(names))
    ax[0].bar(x - 0.27, [p[n]["normal_offset_deg"] for n in names], 0.27,
              label="normal offset (dynamic - static)")
    ax[0].bar(x, [p[n]["paper_angle_offset_deg"] for n in names], 0.27,
              label="paper: |angle to Z| offset")
    ax[0].bar(x + 0.27, [p[n]["icp_normal_offset_deg"] for n in names], 0.27,
              label="with ICP")
    ax[0].set_ylabel("deg")
    ax[0].set_title("plane (simulated)")
    h = res["sphere"]["protocol"]
    ax[1].bar(x - 0.2, [h[n]["centre_offset_mm"] for n in names], 0.4,
              label="centre offset (dynamic - static)")
    ax[1].bar(x + 0.2, [h[n]["icp_centre_offset_mm"] for n in names], 0.4, label="with ICP")
    ax[1].set_ylabel("mm")
    ax[1].set_title("hemisphere (simulated)")
    for a in ax:
        a.set_xticks(x, names, rotation=35, ha="right")
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path_offsets, dpi=110)
    fig2, a2 = plt.subplots(figsize=(7, 4))
    for v, g in depth_df.groupby("variant"):
        g = g.groupby(["camera_scale", "camera_offset_mm"])["translation_error_mm"].median()
        labels = [f"s {s:g}\no {o:g} mm" for s, o in g.index]
        a2.plot(labels, g.to_numpy(), "o-", label=f"depth {v}")
    a2.set_ylabel("X translation error (mm, median)")
    a2.set_title("depth-bias study: calibration error (simulated)")
    a2.legend()
    a2.tick_params(axis="x", labelsize=7)
    fig2.tight_layout()
    fig2.savefig(path_depth, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rig-seed", type=int, default=7)
    ap.add_argument("--cal-seeds", type=int, nargs="+", default=[100, 101, 102])
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    sizes = {"plane": (40, 25), "sphere": (40, 40)} if not args.quick else \
        {"plane": (8, 10), "sphere": (8, 12)}
    cal = calibrate_rig(args.rig_seed, args.cal_seeds)
    X_true = cal[0][2].ground_truth["T_flange_cam"]
    workbench = {k: r.X for k, (_, r, _) in enumerate(cal)}
    txt = [f"accuracy by reconstruction (SIMULATED), rig seed {args.rig_seed}, camera: {CAMERA}"]
    cal_rows = [{"seed": sd, "ok": r.ok, **r.error, "time_s": r.timing_s["total"],
                 "translation_error_xyz_mm": (1e3 * (r.X[:3, 3] - X_true[:3, 3])).tolist()}
                for sd, r, _ in cal]
    txt.append("\nworkbench single-shot calibrations (simulated ground truth):\n"
               + pd.DataFrame(cal_rows).round(4).to_string())
    res = protocols(X_true, workbench, sizes, args.seed, txt)
    biases = DEPTH_BIASES if not args.quick else ((1.005, 0.0), (1.0, 0.003), (0.966, 0.0))
    dseeds = args.cal_seeds if not args.quick else args.cal_seeds[:2]
    depth_df, depth_proto = depth_study(X_true, args.rig_seed, dseeds, res["sphere"]["views"], biases,
                                        (10, 20) if not args.quick else (5, 8), args.seed)
    txt.append("\ndepth-bias study, calibrations (simulated):\n"
               + depth_df.drop(columns="correction").round(4).to_string())
    txt.append("\ndepth-bias study, hemisphere protocol (simulated):\n"
               + depth_proto.round(3).to_string())
    p, h = res["plane"]["protocol"], res["sphere"]["protocol"]
    rot = {k: p[k]["normal_offset_deg"] for k in PERTURBATIONS if k.startswith("rot")}
    tra = {k: h[k]["centre_offset_mm"] for k in PERTURBATIONS if k.startswith("trans")}
    hrot = {k: h[k]["centre_offset_mm"] for k in PERTURBATIONS if k.startswith("rot")}
    ver = {kind: {k: res[kind]["verify"][k]["ok"] for k in res[kind]["verify"]}
           for kind in ("plane", "sphere")}
    half = depth_df[(depth_df.camera_scale == 1.005) & (depth_df.camera_offset_mm == 0)]
    by_var = half.groupby("variant")["translation_error_mm"].median().to_dict()
    seedcode = depth_df[(depth_df.camera_scale == 0.966) & (depth_df.variant == "auto")]
    est = float(seedcode["estimated_scale"].mean()) if len(seedcode) else float("nan")
    out = {
        "simulated": True, "quick": args.quick, "camera": CAMERA, "rig_seed": args.rig_seed,
        "calibration": {"per_seed": cal_rows, "rotation_error_deg": cal_rows[0]["rotation_deg"],
                        "translation_error_mm": cal_rows[0]["translation_mm"],
                        "translation_error_xyz_mm": cal_rows[0]["translation_error_xyz_mm"],
                        "median_time_s": float(np.median([r["time_s"] for r in cal_rows]))},
        "plane_offset_deg": p["workbench"]["normal_offset_deg"],
        "plane_paper_angle_offset_deg": p["workbench"]["paper_angle_offset_deg"],
        "hemisphere_offset_mm": h["workbench"]["centre_offset_mm"],
        "perturbed_1deg_plane_offset_deg": min(rot.values()),
        "perturbed_1deg_plane_offset_deg_per_axis": rot,
        "perturbed_3mm_hemisphere_offset_mm": min(tra.values()),
        "perturbed_3mm_hemisphere_offset_mm_per_axis": tra,
        "perturbed_1deg_hemisphere_offset_mm_per_axis": hrot,
        "verify_ok": ver,
        "scale_0.5pct_translation_error_mm": by_var.get("auto", float("nan")),
        "scale_0.5pct_translation_error_mm_by_variant": by_var,
        "seed_code_camera_0.966": {"estimated_scale": est, "inverse": 1 / est,
                                   "seed_code_factor": 1 / 0.96630655934641},
        "plane": {"workbench": p["workbench"], **{k: v for k, v in res["plane"].items()
                                                   if k != "views"}},
        "hemisphere": {"workbench": h["workbench"], **{k: v for k, v in res["sphere"].items()
                                                        if k != "views"}},
        "depth_bias": {"calibrations": depth_df.to_dict(orient="records"),
                       "hemisphere": depth_proto.to_dict(orient="records")},
    }
    wb = [k for k in p if k.startswith("workbench_")]
    out["bars"] = {
        "plane_offset_deg <= 0.3 (each workbench calibration)": _bar(
            value=[p[k]["normal_offset_deg"] for k in wb],
            met=all(p[k]["normal_offset_deg"] <= 0.3 for k in wb)),
        "hemisphere_offset_mm <= 0.6 (each workbench calibration)": _bar(
            value=[h[k]["centre_offset_mm"] for k in wb],
            met=all(h[k]["centre_offset_mm"] <= 0.6 for k in wb)),
        "1 deg: plane offset grows >= 0.5 deg, every axis": _bar(
            value={k: v - p["true"]["normal_offset_deg"] for k, v in rot.items()},
            met=all(v - p["true"]["normal_offset_deg"] >= 0.5 for v in rot.values())),
        "3 mm: hemisphere offset grows >= 1.5 mm, every axis": _bar(
            value={k: v - h["true"]["centre_offset_mm"] for k, v in tra.items()},
            met=all(v - h["true"]["centre_offset_mm"] >= 1.5 for v in tra.values())),
        "verify flags every perturbation (plane or hemisphere)": _bar(
            value={k: {"plane": ver["plane"][k], "sphere": ver["sphere"][k]}
                   for k in PERTURBATIONS},
            met=all(not (ver["plane"][k] and ver["sphere"][k]) for k in PERTURBATIONS)),
        "verify passes the workbench calibrations and the true X": _bar(
            value={k: ver["plane"][k] and ver["sphere"][k] for k in ["true"] + wb},
            met=all(ver["plane"][k] and ver["sphere"][k] for k in ["true"] + wb)),
        "0.5% depth scale, estimation on (auto): translation error <= 1 mm": _bar(
            value=by_var.get("auto"), met=by_var.get("auto", 99) <= 1.0),
        "0.5% depth scale, auto with floors 0.1% / 1 mm: translation error <= 1 mm": _bar(
            value=by_var.get("auto_floor_0.1pct"),
            met=by_var.get("auto_floor_0.1pct", 99) <= 1.0),
        "0.5% depth scale, estimate applied as known: translation error <= 1 mm": _bar(
            value=by_var.get("known"), met=by_var.get("known", 99) <= 1.0),
    }
    txt.append("\ncomparison (tab:comparison rows cited from the paper; lrbo rows simulated):\n"
               + comparison_table(workbench_rows(out)).round(3).to_string())
    txt.append("\nbars:\n" + json.dumps(json_safe(out["bars"]), indent=1))
    out["wall_s"] = time.perf_counter() - t0
    sfx = "_quick" if args.quick else ""
    (ROOT / "benchmarks" / "results").mkdir(parents=True, exist_ok=True)
    (ROOT / "benchmarks" / "results" / f"accuracy{sfx}.json").write_text(
        json.dumps(json_safe(out), indent=1))
    (ROOT / "benchmarks" / "results" / f"accuracy{sfx}.txt").write_text("\n".join(txt) + "\n")
    figure(res, depth_df, ROOT / "figures" / f"accuracy_offsets{sfx}.png",
           ROOT / "figures" / f"accuracy_depth_bias{sfx}.png")
    print("\n".join(txt))
    print(f"\nwall {out['wall_s']:.0f} s; wrote benchmarks/results/accuracy{sfx}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
