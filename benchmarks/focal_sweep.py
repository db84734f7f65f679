"""Focal lengths a little off, both modes: how many wrong answers are reported ok, with and
without the lateral-scale gate, side by side on the same captures (SIMULATED).

A cloud deprojected with focal lengths 1 / k of the true ones (``wrong_intrinsics``: x and
y times k, the depths right) looks, at one range, like a depth offset of about (k - 1) x the
range, and the depth model "corrects" it: X is 2-6 mm off per percent (median). The depth fit with
the camera's lateral scale free sees it (``quality.lateral_scale``), and the calibration
flags |k - 1| > max(``GateConfig.max_lateral_scale_error``, ``lateral_scale_sigmas`` x its
1-sigma). "gate off" is the same pipeline with that limit at infinity (what lrbo did
before it; the mounting surface's check of an applied offset still runs); the clean row
shows what the gate costs in right answers flagged.

Usage::

    python benchmarks/focal_sweep.py                     # seeds 2000-2019, default cell
    python benchmarks/focal_sweep.py --seeds 12 --seed0 8000 --mount pedestal \\
        --out benchmarks/results/focal_sweep_pedestal.json
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from lrbo_lib.config import CalibrationConfig
from lrbo_lib.evaluation.faults import FaultCase, evaluate_case, wrong_intrinsics
from lrbo_lib.sim.cell import simulate_capture

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faults import MOUNTS, cell_options  # noqa: E402  (the same cell options)
from theta1_sweep import write_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"gate on": {}, "gate off": {"max_lateral_scale_error": float("inf")}}
MODES = ("eye-in-hand", "eye-to-hand")


def _parse_scale(text: str):
    """"1.03" (k for x and y) or "1.03x0.97" (k_x for x, k_y for y): the value stored as
    ``lateral_scale_true`` (a float, or the text for two) and the (k_x, k_y) pair."""
    if "x" in text:
        kx, ky = (float(v) for v in text.split("x"))
        return f"{kx:g}x{ky:g}", (kx, ky)
    return float(text), (float(text), float(text))


def _label(k) -> str:
    return k if isinstance(k, str) else f"{k:g}"


def run_unit(mode, seed, scales, cell):
    """Rows for one (mode, seed): the clean capture and each lateral scale, both configs."""
    try:
        opts = dict(cell)
        cap = simulate_capture(opts.pop("robot", "ur5e"), mode, seed, **opts).capture
    except RuntimeError:  # the simulator found no view of the base
        return []
    rows = []
    for k in [1.0, *scales]:
        kx, ky = _parse_scale(str(k))[1]
        case = cap if k == 1.0 else wrong_intrinsics(cap, lateral_scale=kx, lateral_scale_y=ky)
        for name, change in CONFIGS.items():
            row = evaluate_case(FaultCase(f"focal_{_label(k)}", mode, seed, case),
                                CalibrationConfig().replace(**change), roundtrip=False)
            q = row.get("quality") or {}
            rows.append({"lateral_scale_true": k, "config": name, "mode": mode, "seed": seed,
                         "outcome": row["outcome"], "translation_mm": row["translation_mm"],
                         "rotation_deg": row["rotation_deg"],
                         "lateral_scale": q.get("lateral_scale"),
                         "lateral_scale_sigma": q.get("lateral_scale_sigma"),
                         "lateral_scale_xy": q.get("lateral_scale_xy"),
                         "lateral_scale_xy_sigma": q.get("lateral_scale_xy_sigma"),
                         "lateral_aspect_sigma": q.get("lateral_aspect_sigma"),
                         "base_distance_m": q.get("base_distance_m"),
                         "reason": q.get("reason", row.get("message", ""))})
    return rows


def _median(rows, key):
    v = [r[key] for r in rows if r[key] is not None]
    return float(np.median(v)) if v else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=2000)
    ap.add_argument("--scales", default="0.97,0.98,0.99,1.01,1.02,1.03,1.05",
                    help="lateral scales k (focal lengths 1 / k of the true ones), or "
                    "KXxKY for fx and fy off apart (1.03x1, 1.03x0.97)")
    ap.add_argument("--camera", default="default")
    ap.add_argument("--noise-scale", type=float, default=1.0)
    ap.add_argument("--mount", default="table", choices=MOUNTS)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "focal_sweep.json"))
    args = ap.parse_args(argv)
    scales = [_parse_scale(v)[0] for v in args.scales.split(",")]
    cell = cell_options(args.camera, args.noise_scale, args.mount)
    units = [(m, s) for m in MODES for s in range(args.seed0, args.seed0 + args.seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as ex:
        rows = [r for rs in ex.map(run_unit, *zip(*units), [scales] * len(units),
                                   [cell] * len(units)) for r in rs]
    wall = time.perf_counter() - t0
    print(f"\nfocal lengths 1 / k of the true ones, SIMULATED ({args.camera} camera, depth "
          f"noise x{args.noise_scale:g}, robot on a {args.mount}; seeds {args.seed0}-"
          f"{args.seed0 + args.seeds - 1})\n")
    hdr = (f"{'mode':12s} {'k':>9s} {'N':>3s} | {'WRONG-ok off':>12s} {'WRONG-ok on':>11s} | "
           f"{'flagged on':>10s} {'right&ok on':>11s} | {'median X err mm':>15s} "
           f"{'median k fitted':>15s}")
    print(hdr + "\n" + "-" * len(hdr))
    table = []
    for mode in MODES:
        for k in [1.0, *scales]:
            sel = {c: [r for r in rows if r["mode"] == mode and r["lateral_scale_true"] == k
                       and r["config"] == c] for c in CONFIGS}
            on = sel["gate on"]
            wrong = {c: sum(r["outcome"] == "wrong" for r in v) for c, v in sel.items()}
            entry = {"mode": mode, "lateral_scale_true": k, "n": len(on),
                     "wrong_ok_gate_off": wrong["gate off"], "wrong_ok_gate_on": wrong["gate on"],
                     "flagged_gate_on": sum(r["outcome"] == "flagged" for r in on),
                     "right_ok_gate_on": sum(r["outcome"] == "corrected" for r in on),
                     "right_ok_gate_off": sum(r["outcome"] == "corrected" for r in sel["gate off"]),
                     "median_translation_mm": _median(on, "translation_mm"),
                     "median_lateral_scale": _median(on, "lateral_scale")}
            table.append(entry)
            label = "clean" if k == 1.0 else _label(k)
            print(f"{mode:12s} {label:>9s} {len(on):3d} | {wrong['gate off']:12d} "
                  f"{wrong['gate on']:11d} | {entry['flagged_gate_on']:10d} "
                  f"{entry['right_ok_gate_on']:11d} | {entry['median_translation_mm']:15.1f} "
                  f"{entry['median_lateral_scale']:15.4f}")
    print("\n(WRONG-ok = reported ok but off by more than 1 deg / 5 mm; 'off' = the lateral-"
          "scale gate disabled, as before it; clean: 'right&ok' is what the gate costs)")
    print(f"{len(rows)} calibrations in {wall:.0f} s wall ({args.jobs} jobs)")
    write_sweep(args.out, wall, table, rows)


if __name__ == "__main__":
    main()
