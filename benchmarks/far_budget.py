"""Where do far eye-to-hand captures lose their trust? (SIMULATED; a measurement, nothing
here is used by the pipeline.)

A clean eye-to-hand capture 1.0-1.25 m from the base is right (within 1 deg / 5 mm) almost
always, yet a quarter of them are flagged by the predicted-error gate. This script takes the
clean captures of seeds ``--seed0`` .. (base at least half in view, at least ``--min-range``
m away) and calibrates each as the pipeline does, then again with one part of the
prediction taken away at a time, so that each part's cost in trusted answers is measured
side by side on the same captures:

* **as is**: ``calibrate_capture`` with the defaults;
* **no selection doubt**: the move from leaving a non-significant depth offset out
  (``quality.depth_correction_doubt``) taken out of the prediction, in quadrature (it was
  added in quadrature), same run;
* **field amplitude known**: the low-frequency depth error's amplitude fixed at
  ``--sigma-f`` mm (at 0.5 m) instead of read from each capture's residuals (the
  likelihood step of ``lrbo_lib.registration.depth.correlated_field_covariance`` replaced
  in this process only);
* **depth model held**: ``depth_scale="fixed"``, as a user who asserts a perfect camera.
  The held model is still checked by the same two-parameter (scale and offset) fit, whose
  covariance stays the prediction: a stale model the check cannot see must not pass;
* **held, amplitude known**: the last two together.

A capture counts as trusted under a variant when no gate other than the predicted error
refused it and the variant's prediction passes the library's gate
(``lrbo_lib.quality.gate_predicted_error``). Prints, per variant: trusted and right, wrong
and trusted, and the true / predicted translation ratio (median / p95 / max).

    python benchmarks/far_budget.py [--seeds 250] [--seed0 1000] [--min-range 1.0]
        [--sigma-f 0.14] [--jobs 2] [--out F]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from gate_sweep import clean_accepted  # noqa: E402

import lrbo_lib.registration.covariance as covariance  # noqa: E402
from lrbo_lib.calibration import calibrate_capture  # noqa: E402
from lrbo_lib.config import CalibrationConfig, GateConfig  # noqa: E402
from lrbo_lib.evaluation.harness import ROT_OK_DEG, TRANS_OK_MM  # noqa: E402
from lrbo_lib.jsonio import json_safe  # noqa: E402
from lrbo_lib.sim.cell import simulate_capture  # noqa: E402

VARIANTS = ("as is", "no selection doubt", "field amplitude known", "depth model held",
            "held, amplitude known")
LIMIT_MM = GateConfig().max_predicted_translation_mm


def _row(result, pred=None):
    q, e = result.quality, result.error or {}
    pred = pred or q.get("predicted_error") or {}
    return {"translation_mm": e.get("translation_mm"), "rotation_deg": e.get("rotation_deg"),
            "predicted": pred, "reason": q.get("reason", ""),
            "corrected": bool(q.get("depth_correction_applied")),
            "trusted": clean_accepted(q.get("reason", ""), pred,
                                      bool(q.get("depth_correction_applied")), LIMIT_MM)}


def _without_doubt(q):
    pred, doubt = q.get("predicted_error") or {}, q.get("depth_correction_doubt") or {}
    return {k: float(np.sqrt(max(pred[k] ** 2 - doubt.get(k, 0.0) ** 2, 0.0)))
            for k in ("rotation_deg", "translation_mm")} if pred else pred


def run_seed(seed, min_range, sigma_f_mm):
    sim = simulate_capture("ur5e", "eye-to-hand", seed)
    cap = sim.capture
    dist = float(np.linalg.norm(cap.T_cam_base_gt()[:3, 3]))
    vis = cap.meta.get("base_visible_fraction") or 0.0
    if vis < 0.5 or dist < min_range:
        return None
    out = {"seed": seed, "base_distance_m": dist, "base_visible_fraction": vis}
    r = calibrate_capture(cap)
    out["as is"] = _row(r)
    out["no selection doubt"] = _row(r, _without_doubt(r.quality))
    cfg = CalibrationConfig()
    held = replace(cfg, registration=replace(cfg.registration, depth_scale="fixed"))
    out["depth model held"] = _row(calibrate_capture(cap, held))
    estimate = covariance._field_variance
    covariance._field_variance = lambda a, v, S: (1e-3 * sigma_f_mm) ** 2
    try:
        out["field amplitude known"] = _row(calibrate_capture(cap))
        out["held, amplitude known"] = _row(calibrate_capture(cap, held))
    finally:
        covariance._field_variance = estimate
    return out


def _summary(rows, name):
    R = [r[name] for r in rows if r[name]["translation_mm"] is not None]
    right = [r["translation_mm"] < TRANS_OK_MM and r["rotation_deg"] < ROT_OK_DEG for r in R]
    trusted = [r["trusted"] for r in R]
    ratio = np.array([r["translation_mm"] / r["predicted"]["translation_mm"] for r in R
                      if r["predicted"].get("translation_mm")])
    return {"n": len(R), "right": int(sum(right)),
            "trusted_right": int(sum(a and b for a, b in zip(trusted, right))),
            "trusted_wrong": int(sum(a and not b for a, b in zip(trusted, right))),
            "ratio_median": float(np.median(ratio)), "ratio_p95": float(np.percentile(ratio, 95)),
            "ratio_max": float(ratio.max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=250, help="how many seeds (default 250)")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--min-range", type=float, default=1.0,
                    help="only captures whose base is at least this far (m; default 1.0)")
    ap.add_argument("--sigma-f", type=float, default=0.14,
                    help="the field amplitude of 'field amplitude known' (mm at 0.5 m; "
                         "default 0.14, the median read on the default camera's far captures, seeds 1000-1249)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/far_budget.json")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    seeds = range(args.seed0, args.seed0 + args.seeds)
    with ProcessPoolExecutor(args.jobs) as ex:
        runs = ex.map(run_seed, seeds, [args.min_range] * len(seeds), [args.sigma_f] * len(seeds))
        rows = [r for r in tqdm(runs, total=len(seeds), desc="seeds", file=sys.stderr) if r]
    print(f"SIMULATED clean eye-to-hand captures, seeds {seeds[0]}-{seeds[-1]}, base >= 50% in "
          f"view and >= {args.min_range} m away: {len(rows)}; predicted-error limit "
          f"{LIMIT_MM} mm")
    print(f"{'variant':>22s} {'right':>6s} {'trusted+right':>14s} {'trusted+wrong':>14s} "
          f"{'true/pred median / p95 / max':>29s}")
    summary = {}
    for name in VARIANTS:
        s = summary[name] = _summary(rows, name)
        print(f"{name:>22s} {s['right']:6d} {s['trusted_right']:8d} / {s['n']:<3d} "
              f"{s['trusted_wrong']:14d} {s['ratio_median']:11.2f} / {s['ratio_p95']:.2f} / "
              f"{s['ratio_max']:.2f}")
    out = ROOT / args.out
    out.write_text(json.dumps(json_safe({"simulated": True, "argv": sys.argv[1:],
                                         "summary": summary, "rows": rows}), indent=1))
    print(f"wrote {out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
