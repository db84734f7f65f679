"""Depth faults outside the standard fault set, on three simulated cells (a held-out check).

``benchmarks/faults.py`` builds the issue's mistakes (scale 0.97 / 1.03, offsets of
±15-20 mm) on the cells the gates were chosen on. This script builds other depth models
(scales 0.95-1.05, offsets -25 to +30 mm, mixed ones) on other seeds (7000-7205) and on a
third, unseen camera (1280x720 @ 90x59 deg, 1.3x noise), and counts the outcomes the same
way: refused, flagged, corrected (ok and within 1 deg / 5 mm), or WRONG but ok.

    python benchmarks/depth_faults_wide.py [--jobs 2] [--out F]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lrbo_lib.evaluation.faults import (  # noqa: E402
    BOTH,
    depth_bias,
    evaluate_case,
    fault_set,
    rescale_depth,
)
from lrbo_lib.jsonio import json_safe  # noqa: E402
from lrbo_lib.sim.cell import CameraModel, NoiseModel  # noqa: E402

TABLE = {
    "scale_0.95": (partial(depth_bias, scale=0.95), BOTH),
    "scale_0.98": (partial(depth_bias, scale=0.98), BOTH),
    "scale_1.02": (partial(depth_bias, scale=1.02), BOTH),
    "scale_1.05": (partial(depth_bias, scale=1.05), BOTH),
    "offset_-25mm": (partial(depth_bias, offset_m=-0.025), BOTH),
    "offset_+10mm": (partial(depth_bias, offset_m=0.010), BOTH),
    "offset_+30mm": (partial(depth_bias, offset_m=0.030), BOTH),
    "scale_0.98_offset_+10mm": (partial(depth_bias, scale=0.98, offset_m=0.010), BOTH),
    "scale_1.02_offset_-20mm": (partial(depth_bias, scale=1.02, offset_m=-0.020), BOTH),
    "points_scale_0.97_offset_+8mm": (partial(rescale_depth, scale=0.97, offset_m=0.008), BOTH),
}
#: name -> (seeds, simulator options): the default cell, the third cell's camera and noise,
#: and a camera no gate was chosen on
CELLS = {
    "default": (range(7000, 7008), {}),
    "640x400@70x45, noise x2": (range(7100, 7106), {
        "noise": NoiseModel().scaled(2.0),
        "camera": CameraModel(width=640, height=400, hfov_deg=70.0, vfov_deg=45.0)}),
    "1280x720@90x59, noise x1.3": (range(7200, 7206), {
        "noise": NoiseModel().scaled(1.3),
        "camera": CameraModel(width=1280, height=720, hfov_deg=90.0, vfov_deg=59.0)}),
}


def run_unit(cell, mode, seed):
    try:
        cases = list(fault_set([mode], [seed], None, table=TABLE, **CELLS[cell][1]))
    except RuntimeError as exc:  # the simulator found no view of the base
        return [{"skipped": True, "cell": cell, "mode": mode, "seed": seed, "message": str(exc)}]
    return [dict(evaluate_case(c), cell=cell) for c in cases]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "depth_faults_wide.json"))
    args = ap.parse_args(argv)
    from tqdm import tqdm

    units = [(c, m, s) for c, (seeds, _) in CELLS.items() for m in BOTH for s in seeds]
    t0, rows = time.perf_counter(), []
    with ProcessPoolExecutor(args.jobs) as ex:
        for fut in tqdm(as_completed([ex.submit(run_unit, *u) for u in units]), total=len(units),
                        desc="cell x mode x seed", file=sys.stderr):
            rows += fut.result()
    wall = time.perf_counter() - t0
    skipped = [r for r in rows if r.get("skipped")]
    rows = sorted((r for r in rows if not r.get("skipped")),
                  key=lambda r: (r["cell"], r["mode"], r["seed"], r["fault"]))
    count = Counter((r["cell"], r["mode"], r["outcome"]) for r in rows)
    print("SIMULATED depth faults beyond the standard set (outcomes per cell and mode)")
    print(f"{'cell':28s} {'mode':12s} {'N':>4s} {'refused':>8s} {'flagged':>8s} "
          f"{'corrected':>10s} {'WRONG-ok':>9s}")
    for cell in CELLS:
        for mode in BOTH:
            n = [count[(cell, mode, o)] for o in ("refused", "flagged", "corrected", "wrong")]
            print(f"{cell:28s} {mode:12s} {sum(n):4d} {n[0]:8d} {n[1]:8d} {n[2]:10d} {n[3]:9d}")
    wrong = [r for r in rows if r["outcome"] == "wrong"]
    for r in wrong:
        pe = (r.get("quality") or {}).get("predicted_error") or {}
        print(f"  WRONG but ok: {r['cell']}, {r['mode']} seed {r['seed']}, {r['fault']}: "
              f"{r['rotation_deg']:.2f} deg / {r['translation_mm']:.1f} mm off, predicted "
              f"{pe.get('translation_mm')} mm")
    print(f"\n{len(rows)} cases ({len(skipped)} mode x seed skipped) in {wall:.0f} s wall, "
          f"{args.jobs} job(s); {len(wrong)} wrong but ok")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
           "wall_s": wall, "cells": {c: list(s) for c, (s, _) in CELLS.items()},
           "faults": list(TABLE), "skipped": skipped, "rows": rows}
    out.write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
