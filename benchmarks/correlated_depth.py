"""Cameras whose depth error is mostly low-frequency: is the predicted error still honest?

The final fit's sandwich covariance treats the depth noise as independent from point to
point. A camera whose error is mostly a smooth wobble (structured-light fringes, ToF
multipath) moves whole regions of the base together: that does not average over the
points, and the sandwich, scaled for the default camera's mix of the two, under-states it.
The predicted-error gate then passes answers that are several mm off. Since 2026-12-22 the
depth fit also reads the smooth error's amplitude from its own residuals and the gate takes
the larger of the two predictions (``GateConfig.depth_field_error``).

This script simulates clean captures (no fault) of both modes with seven depth-noise models
on seeds no gate was chosen on (default 9000-9019) and calibrates each twice, with the
field term (the default) and without it (``depth_field_error: false``, the gate before),
side by side in one run. It counts per model: right and trusted, wrong but ok, and the
ratio of the true translation error to each prediction. All numbers are SIMULATED.

    python benchmarks/correlated_depth.py [--seeds 20] [--seed0 9000] [--jobs 2] [--out F]
    python benchmarks/correlated_depth.py --only "white 0," --seeds 60 --out F  # one model
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lrbo_lib.calibration import calibrate_capture  # noqa: E402
from lrbo_lib.config import CalibrationConfig  # noqa: E402
from lrbo_lib.evaluation.harness import ROT_OK_DEG, TRANS_OK_MM  # noqa: E402
from lrbo_lib.jsonio import json_safe  # noqa: E402
from lrbo_lib.sim.cell import NoiseModel, simulate_capture  # noqa: E402

MODES = ("eye-in-hand", "eye-to-hand")
_N = NoiseModel()
#: name -> depth noise: the default camera, and cameras with 0.3x its random noise and
#: 1-3x its smooth field (plus the default camera with a 2x field, and a coarser field)
NOISES = {
    "default (white 1.0, field 0.3 mm)": _N,
    "white 0.3, field 0.3 mm": replace(_N, sigma_mm_at_0p5=0.3),
    "white 0.3, field 0.6 mm": replace(_N, sigma_mm_at_0p5=0.3, correlated_sigma_mm=0.6),
    "white 0.3, field 0.9 mm": replace(_N, sigma_mm_at_0p5=0.3, correlated_sigma_mm=0.9),
    "white 1.0, field 0.6 mm": replace(_N, correlated_sigma_mm=0.6),
    # no random noise at all, the default field: a camera whose SDK smooths the depth map
    # (or a cloud fused from many shots of a static wobble), added 2026-12-24
    "white 0, field 0.3 mm": replace(_N, sigma_mm_at_0p5=0.0),
    # a wobble far coarser than the field term assumes (nodes about 25 deg apart, against
    # its 5 deg): mostly absorbed by the pose, so the residuals under-show it (README)
    "white 0.3, coarse field 0.6 mm": replace(_N, sigma_mm_at_0p5=0.3, correlated_sigma_mm=0.6,
                                               correlated_grid=(3, 4)),
}
GATES = {"after": True, "before": False}


def run_unit(noise_name, mode, seed):
    try:
        sim = simulate_capture("ur5e", mode, seed, noise=NOISES[noise_name])
    except RuntimeError as exc:
        return {"skipped": True, "noise": noise_name, "mode": mode, "seed": seed,
                "message": str(exc)}
    base = CalibrationConfig()
    row = {"noise": noise_name, "mode": mode, "seed": seed,
           "base_distance_m": float(np.linalg.norm(sim.capture.T_cam_base_gt()[:3, 3])),
           "base_visible_fraction": sim.capture.meta.get("base_visible_fraction")}
    for tag, on in GATES.items():
        cfg = base.replace(depth_field_error=on)
        res = calibrate_capture(sim.capture, cfg)
        e = res.error or {}
        rot, tr = e.get("rotation_deg", np.nan), e.get("translation_mm", np.nan)
        q = res.quality
        row[tag] = {"ok": bool(res.ok), "rotation_deg": rot, "translation_mm": tr,
                    "right": bool(np.isfinite(rot) and rot < ROT_OK_DEG and tr < TRANS_OK_MM),
                    "reason": q.get("reason", ""),
                    "predicted_error": q.get("predicted_error"),
                    "predicted_error_field": q.get("predicted_error_field"),
                    "field_sigma_mm_at_0p5": q.get("depth_field_sigma_mm_at_0p5"),
                    "field_cells": q.get("depth_field_cells"),
                    "principal_shift_deg": q.get("principal_shift_deg"),
                    "principal_shift_sigma_deg": q.get("principal_shift_sigma_deg"),
                    "principal_field_share": q.get("principal_field_share"),
                    "time_s": res.timing_s.get("total")}
    return row


def _ratio(rows, tag, key):
    """true / predicted translation error of run ``tag`` (rows with both), as (median,
    p90, max)."""
    v = [r[tag]["translation_mm"] / r[tag][key]["translation_mm"] for r in rows
         if r[tag].get(key) and r[tag][key]["translation_mm"] > 0
         and np.isfinite(r[tag]["translation_mm"])]
    if not v:
        return (np.nan,) * 3
    return float(np.median(v)), float(np.percentile(v, 90)), float(np.max(v))


def summary(rows):
    out = []
    for noise in NOISES:
        for mode in MODES:
            R = [r for r in rows if r["noise"] == noise and r["mode"] == mode]
            if not R:
                continue
            s = {"noise": noise, "mode": mode, "n": len(R),
                 "right": sum(r["after"]["right"] for r in R)}
            for tag in GATES:
                s[f"trusted_right_{tag}"] = sum(r[tag]["ok"] and r[tag]["right"] for r in R)
                s[f"wrong_ok_{tag}"] = sum(r[tag]["ok"] and not r[tag]["right"] for r in R)
            # "before" gates on the sandwich's prediction alone
            s["true_over_sandwich"] = _ratio(R, "before", "predicted_error")
            s["true_over_field"] = _ratio(R, "after", "predicted_error_field")
            s["true_over_gated"] = _ratio(R, "after", "predicted_error")
            out.append(s)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=9000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "correlated_depth.json"))
    ap.add_argument("--only", default="", help="run the noise models whose name contains "
                    "this text (default: all)")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    names = [n for n in NOISES if args.only in n]
    if not names:
        ap.error(f"no noise model matches --only {args.only!r}; the models: {', '.join(NOISES)}")
    units = [(n, m, s) for n in names for m in MODES
             for s in range(args.seed0, args.seed0 + args.seeds)]
    t0, rows = time.perf_counter(), []
    with ProcessPoolExecutor(args.jobs) as ex:
        futs = [ex.submit(run_unit, *u) for u in units]
        for fut in tqdm(as_completed(futs), total=len(futs), desc="noise x mode x seed",
                        file=sys.stderr):
            rows.append(fut.result())
    wall = time.perf_counter() - t0
    skipped = [r for r in rows if r.get("skipped")]
    rows = sorted((r for r in rows if not r.get("skipped")),
                  key=lambda r: (list(NOISES).index(r["noise"]), r["mode"], r["seed"]))
    summ = summary(rows)
    print("SIMULATED clean captures, depth noise mostly low-frequency; before = the "
          "sandwich's predicted error alone, after = the larger of it and the field's")
    print(f"{'depth noise (at 0.5 m)':34s} {'mode':12s} {'N':>3s} {'right':>5s} "
          f"{'trusted b/a':>11s} {'WRONG-ok b/a':>12s}  true/pred med, p90, max: "
          "sandwich | field | gated")
    for s in summ:
        f = lambda t: "/".join(f"{v:.2f}" for v in t)  # noqa: E731
        print(f"{s['noise']:34s} {s['mode']:12s} {s['n']:3d} {s['right']:5d} "
              f"{s['trusted_right_before']:5d}/{s['trusted_right_after']:<5d} "
              f"{s['wrong_ok_before']:6d}/{s['wrong_ok_after']:<5d}  "
              f"{f(s['true_over_sandwich'])} | {f(s['true_over_field'])} | "
              f"{f(s['true_over_gated'])}")
    for r in rows:
        for tag in GATES:
            if r[tag]["ok"] and not r[tag]["right"]:
                pe = r[tag]["predicted_error"] or {}
                print(f"  WRONG but ok ({tag}): {r['noise']}, {r['mode']} seed {r['seed']} at "
                      f"{r['base_distance_m']:.2f} m: {r[tag]['rotation_deg']:.2f} deg / "
                      f"{r[tag]['translation_mm']:.1f} mm off, predicted "
                      f"{pe.get('translation_mm')} mm")
    t_b = [r["before"]["time_s"] for r in rows]
    t_a = [r["after"]["time_s"] for r in rows]
    print(f"\nmedian time per capture: before {np.median(t_b):.3f} s, after {np.median(t_a):.3f} "
          f"s (ratio {np.median(t_a) / np.median(t_b):.3f}; both compute the field, only the "
          "gate differs)")
    print(f"{len(rows)} captures ({len(skipped)} skipped) in {wall:.0f} s wall, {args.jobs} "
          f"job(s)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
           "wall_s": wall, "noises": {k: v.__dict__ for k, v in NOISES.items()},
           "summary": summ, "skipped": skipped, "rows": rows}
    out.write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
