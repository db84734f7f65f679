"""Depth-scale and depth-offset recovery with ``--depth-scale auto`` (issue 11; SIMULATED).

For each mode and seed a clean capture is simulated and re-rendered with the simulator's
systematic depth error ``z' = s z + o`` (``lrbo_lib.evaluation.faults.depth_bias``: the
scale or offset acts before range clipping and dropouts, as in a camera) for every s in
``--scales`` and o in ``--offsets-mm``, then calibrated with the default configuration.

Prints, per mode and camera-to-base distance band, the error of the estimated scale, the
error of X against the simulated truth (translation, rotation) and the outcomes (trusted
and right, flagged, WRONG-but-ok: ok and off by more than 1 deg / 5 mm). Writes
benchmarks/results/depth_scale.json with one row per case. Usage::

    python benchmarks/depth_scale.py                        # both modes, seeds 3100-3111
    python benchmarks/depth_scale.py --modes eye-to-hand --seeds 4
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np

from lrbo_lib.config import CalibrationConfig
from lrbo_lib.evaluation import faults as F
from lrbo_lib.evaluation.harness import add_depth_association_option
from lrbo_lib.jsonio import json_safe

ROOT = Path(__file__).resolve().parents[1]
BANDS = ((0.0, 0.8), (0.8, 1.0), (1.0, 1.2), (1.2, 9.0))


def _cases(scales, offsets_mm):
    out = {f"scale_{s:g}": partial(F.depth_bias, scale=s) for s in scales}
    out.update({f"offset_{o:+g}mm": partial(F.depth_bias, offset_m=o / 1e3) for o in offsets_mm})
    return out


def run_unit(mode, seed, scales, offsets_mm, association):
    """Every depth case of one (mode, seed): [row, ...] (in a worker process)."""
    config = CalibrationConfig().replace(depth_association=association)
    table = {name: (fn, F.BOTH) for name, fn in _cases(scales, offsets_mm).items()}
    rows = []
    for case in F.fault_set([mode], [seed], table=table):
        r = F.evaluate_case(case, config, roundtrip=False)
        q = r.get("quality") or {}
        truth = (float(case.name.split("_")[1]) if case.name.startswith("scale_") else 1.0)
        rows.append({"case": case.name, "mode": mode, "seed": seed, "outcome": r["outcome"],
                     "rotation_deg": r["rotation_deg"], "translation_mm": r["translation_mm"],
                     "true_scale": truth, "depth_scale": q.get("depth_scale"),
                     "depth_offset_mm": q.get("depth_offset_mm"),
                     "depth_model_fitted": q.get("depth_model_fitted"),
                     "depth_correction": q.get("depth_correction"),
                     "predicted_error": q.get("predicted_error"), "reason": q.get("reason"),
                     "base_distance_m": (float(np.linalg.norm(case.capture.T_cam_base_gt()[:3, 3]))
                                         if case.capture is not None else None),
                     "time_s": (r["timing_s"] or {}).get("total")})
    return rows


def _f(v, p=2):
    return "-" if v is None or not np.isfinite(v) else f"{v:.{p}f}"


def summarise(rows):
    out = []
    for mode in dict.fromkeys(r["mode"] for r in rows):
        for lo, hi in BANDS:
            g = [r for r in rows if r["mode"] == mode and r["case"] != "clean"
                 and r["base_distance_m"] is not None and lo <= r["base_distance_m"] < hi]
            if not g:
                continue
            sc = [r for r in g if r["case"].startswith("scale_") and r["depth_scale"]]
            serr = [100 * abs(r["depth_scale"] - r["true_scale"]) for r in sc]
            tr = [r["translation_mm"] for r in sc if r["translation_mm"] is not None]
            otr = [r["translation_mm"] for r in g if r["case"].startswith("offset_")
                   and r["translation_mm"] is not None]
            out.append({"mode": mode, "band_m": [lo, hi], "n": len(g),
                        "scale_error_pct_median": float(np.median(serr)) if serr else None,
                        "scale_error_pct_max": float(np.max(serr)) if serr else None,
                        "scale_within_0.2pct": (float(np.mean(np.array(serr) <= 0.2))
                                                if serr else None),
                        "scale_cases_translation_mm_median": float(np.median(tr)) if tr else None,
                        "scale_cases_translation_mm_max": float(np.max(tr)) if tr else None,
                        "scale_cases_within_1.5mm": (float(np.mean(np.array(tr) <= 1.5))
                                                     if tr else None),
                        "offset_cases_translation_mm_median": (float(np.median(otr))
                                                               if otr else None),
                        **{o: sum(r["outcome"] == o for r in g)
                           for o in ("corrected", "flagged", "wrong", "refused", "crashed")}})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="eye-in-hand,eye-to-hand")
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--seed0", type=int, default=3100)
    ap.add_argument("--scales", default="0.97,0.985,0.995,1.005,1.015,1.03")
    ap.add_argument("--offsets-mm", default="-15,15")
    ap.add_argument("--jobs", type=int, default=2)
    add_depth_association_option(ap)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "depth_scale.json"))
    args = ap.parse_args(argv)
    from tqdm import tqdm

    scales = [float(s) for s in args.scales.split(",") if s]
    offsets = [float(o) for o in args.offsets_mm.split(",") if o]
    units = [(m, s) for m in args.modes.split(",") for s in
             range(args.seed0, args.seed0 + args.seeds)]
    t0, rows = time.perf_counter(), []
    with ProcessPoolExecutor(args.jobs) as ex:
        futs = [ex.submit(run_unit, m, s, scales, offsets, args.depth_association)
                for m, s in units]
        for fut in tqdm(futs, desc="mode x seed", file=sys.stderr):
            rows += fut.result()
    wall = time.perf_counter() - t0
    summary = summarise(rows)
    print(f"Depth scale / offset with --depth-scale auto ({args.depth_association} depth "
          "association), SIMULATED UR5e cell "
          f"(scales {scales}, offsets {offsets} mm; seeds {args.seed0}-"
          f"{args.seed0 + args.seeds - 1})\n")
    print(f"{'mode':12s} {'band (m)':>10s} {'N':>4s} {'scale err % med/max':>20s} "
          f"{'<=0.2%':>7s} {'X mm (scale) med/max':>21s} {'<=1.5mm':>8s} "
          f"{'X mm (offset) med':>18s} {'ok+right':>8s} {'flagged':>7s} {'WRONG-ok':>8s}")
    for s in summary:
        print(f"{s['mode']:12s} {s['band_m'][0]:4.1f}-{min(s['band_m'][1], 9):<4.1f} "
              f"{s['n']:5d} {_f(s['scale_error_pct_median'], 3):>10s}/"
              f"{_f(s['scale_error_pct_max'], 3):<9s} {_f(s['scale_within_0.2pct']):>7s} "
              f"{_f(s['scale_cases_translation_mm_median']):>11s}/"
              f"{_f(s['scale_cases_translation_mm_max']):<9s} "
              f"{_f(s['scale_cases_within_1.5mm']):>8s} "
              f"{_f(s['offset_cases_translation_mm_median']):>18s} {s['corrected']:8d} "
              f"{s['flagged']:7d} {s['wrong']:8d}")
    n_wrong = sum(r["outcome"] == "wrong" for r in rows)
    print(f"\n(SIMULATED; {len(rows)} cases incl. the clean ones in {wall:.0f} s; "
          f"WRONG-ok in all: {n_wrong})")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe({"simulated": True, "argv": sys.argv[1:],
                                         "date": time.strftime("%Y-%m-%d %H:%M"),
                                         "wall_s": wall, "summary": summary, "rows": rows}),
                              indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
