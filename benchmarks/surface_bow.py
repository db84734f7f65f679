"""A mounting surface that is not flat, against the surface-offset check (SIMULATED).

The check (lrbo_lib.surface_offset) reads the depth offset off the surface the base stands
on and flags a depth correction whose offset differs from it. A bowed table reads an offset
of its own. For clean simulated captures of both modes, a true +15 mm depth offset (which
should be corrected and trusted) and focal lengths 3% short (wrong intrinsics, which the
check should flag), each with the table bowed by 0, +-1 and +-3 mm at 0.5 m from the base
axis (lrbo_lib.evaluation.faults.bowed_surface). With ``--shapes bowl,step,strip`` also a
local feature instead of a bow (lrbo_lib.evaluation.faults.stepped_surface): a step of
+-2 mm at 0.2 m from the axis (a mat's edge) and a strip 0.2-0.25 m raised by 2 and 5 mm (a
cable cover). Prints one row per case and the counts; writes
benchmarks/results/surface_bow.json.

    python benchmarks/surface_bow.py [--seeds 2003,2007,2011] [--seeds-eih 2001,2003,2009]
    python benchmarks/surface_bow.py --shapes step,strip --out benchmarks/results/surface_step.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.evaluation.faults import (
    ROT_TOL_DEG,
    TRANS_TOL_MM,
    bowed_surface,
    depth_bias,
    stepped_surface,
    wrong_intrinsics,
)
from lrbo_lib.sim.cell import simulate_capture

ROOT = Path(__file__).resolve().parents[1]
SAGS_MM = (0.0, -1.0, 1.0, -3.0, 3.0)
#: (shape, height mm): the flat table first, then each shape's surfaces
SURFACES = {"bowl": [("bowl", s) for s in SAGS_MM[1:]],
            "step": [("step", 2.0), ("step", -2.0)],
            "strip": [("strip", 2.0), ("strip", 5.0)]}


def _surface(cap, shape, mm):
    if mm == 0:
        return cap
    if shape == "bowl":
        return bowed_surface(cap, sag_m=mm / 1000)
    return stepped_surface(cap, height_m=mm / 1000, width_m=0.05 if shape == "strip" else None)


def _cases(sim, seed):
    yield "offset_+15mm", depth_bias(sim, np.random.default_rng([seed, 7]), offset_m=0.015)
    yield "intrinsics_1.03", wrong_intrinsics(sim, lateral_scale=1.03)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="2003,2007,2011", help="eye-to-hand seeds")
    ap.add_argument("--seeds-eih", default="2001,2003,2009", help="eye-in-hand seeds")
    ap.add_argument("--shapes", default="bowl", help="comma list of bowl, step, strip")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "surface_bow.json"))
    args = ap.parse_args(argv)
    rows = []
    surfaces = [("flat", 0.0)] + [sf for sh in args.shapes.split(",") for sf in SURFACES[sh]]
    print("SIMULATED: a bowed mounting surface against the surface-offset check")
    print(f"{'mode':12s} {'seed':>5s} {'case':16s} {'surface mm':>9s} {'ok':>3s} {'X err mm':>8s} "
          f"{'surface mm':>14s} {'cells mm':>8s} {'x field':>7s}  surface flag")
    for mode, seeds in (("eye-to-hand", args.seeds), ("eye-in-hand", args.seeds_eih)):
        for seed in (int(s) for s in seeds.split(",") if s):
            sim = simulate_capture("ur5e", mode, seed)
            for name, cap in _cases(sim, seed):
                for shape, sag in surfaces:
                    c = _surface(cap, shape, sag)
                    res = calibrate_capture(c)
                    q = res.quality
                    field = q.get("depth_field_sigma_mm_at_0p5")
                    cells = q.get("surface_residual_mm_at_0p5")
                    row = {"mode": mode, "seed": seed, "case": name, "shape": shape, "bow_mm": sag,
                           "ok": res.ok, "right": bool(res.error["translation_mm"] <= TRANS_TOL_MM
                                                       and res.error["rotation_deg"] <= ROT_TOL_DEG),
                           "translation_mm": res.error["translation_mm"],
                           "surface_offset_mm": q.get("surface_offset_mm"),
                           "surface_offset_sigma_mm": q.get("surface_offset_sigma_mm"),
                           "surface_residual_mm_at_0p5": cells, "field_sigma_mm": field,
                           "surface_flag": "surface the base stands on" in q.get("reason", ""),
                           "not_flat_said": "may not be flat" in q.get("reason", "")}
                    rows.append(row)
                    so = ("-" if row["surface_offset_mm"] is None else
                          f"{row['surface_offset_mm']:+.1f}+-{row['surface_offset_sigma_mm']:.1f}")
                    ratio = cells / field if cells is not None and field else float("nan")
                    flag = ("yes" + (" (not flat)" if row["not_flat_said"] else "")
                            if row["surface_flag"] else "no")
                    print(f"{mode:12s} {seed:5d} {name:16s} {shape[:5]:>5s}{sag:+4.0f} {'ok' if res.ok else '--':>3s} "
                          f"{row['translation_mm']:8.1f} {so:>14s} {cells or float('nan'):8.3f} "
                          f"{ratio:7.1f}  {flag}", flush=True)
    print("\ncounts (per surface, both modes):")
    print(f"{'surface mm':>10s} {'+15 mm right & ok':>18s} {'+15 mm surface-flagged':>23s} "
          f"{'1.03 wrong & ok':>16s} {'1.03 surface-flagged':>21s}")
    for shape, sag in surfaces:
        off = [r for r in rows if (r["shape"], r["bow_mm"]) == (shape, sag)
               and r["case"] == "offset_+15mm"]
        intr = [r for r in rows if (r["shape"], r["bow_mm"]) == (shape, sag)
                and r["case"] == "intrinsics_1.03"]
        print(f"{shape:>5s} {sag:+4.0f} {sum(r['ok'] and r['right'] for r in off):11d} / {len(off):2d}"
              f" {sum(r['surface_flag'] for r in off):16d} / {len(off):2d}"
              f" {sum(r['ok'] and not r['right'] for r in intr):9d} / {len(intr):2d}"
              f" {sum(r['surface_flag'] for r in intr):14d} / {len(intr):2d}")
    Path(args.out).write_text(json.dumps({"simulated": True, "argv": sys.argv[1:],
                                          "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
