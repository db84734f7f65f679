"""θ1 a few degrees off, eye-to-hand: how many wrong answers are reported ok, with and
without the base link's fine-yaw gate, side by side on the same captures (SIMULATED).

A joint state whose θ1 is off by a few degrees (``tcp_pose`` consistent with it: both read
at another moment, or a joint-1 zero that is off) turns the shoulder and arm with it, so
the whole model fits with the base turned by the same angle: X is 15-100 mm off at 1 m.
Only the base link's own features see it (``GateConfig.max_base_yaw_fine_deg``,
``lrbo_lib.consistency.base_link_yaw``). "gate off" is the same pipeline with that gate's
limit set to infinity (what lrbo did before it); the clean row shows what the gate costs
in right answers flagged.

Usage::

    python benchmarks/theta1_sweep.py                      # seeds 2000-2019, default cell
    python benchmarks/theta1_sweep.py --seeds 12 --seed0 3000 --camera 424x240@87x58 \\
        --noise-scale 1.5 --out benchmarks/results/theta1_sweep_cell_b.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from lrbo_lib.config import CalibrationConfig
from lrbo_lib.evaluation.faults import FaultCase, evaluate_case, joint_offset
from lrbo_lib.evaluation.harness import add_depth_association_option
from lrbo_lib.jsonio import json_safe
from lrbo_lib.sim.cell import NoiseModel, simulate_capture

sys.path.insert(0, str(Path(__file__).resolve().parent))
from faults import camera_from_spec  # noqa: E402  (the same --camera syntax)

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"gate on": {}, "gate off": {"max_base_yaw_fine_deg": float("inf"),
                                     "require_base_yaw_check": False}}


def run_seed(seed, offsets, cell, association):
    """Rows for one seed: the clean capture and each θ1 offset, under both configs."""
    cap = simulate_capture("ur5e", "eye-to-hand", seed, **cell).capture
    rows = []
    for off in [0.0, *offsets]:
        fault = cap if off == 0 else joint_offset(cap, None, joint=0, offset_deg=off)
        for name, change in CONFIGS.items():
            cfg = CalibrationConfig().replace(depth_association=association, **change)
            row = evaluate_case(FaultCase(f"theta1_{off:+g}deg", "eye-to-hand", seed, fault),
                                cfg, roundtrip=False)
            q = row.get("quality") or {}
            rows.append({"offset_deg": off, "config": name, "seed": seed,
                         "outcome": row["outcome"], "translation_mm": row["translation_mm"],
                         "rotation_deg": row["rotation_deg"],
                         "base_yaw_fine_deg": q.get("base_yaw_fine_deg"),
                         "base_yaw_sigma_deg": q.get("base_yaw_sigma_deg"),
                         "reason": q.get("reason", row.get("message", ""))})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=2000)
    ap.add_argument("--offsets", default="1,1.5,2,3,5,7,-2,-3,-5",
                    help="θ1 offsets in degrees, comma separated")
    ap.add_argument("--camera", default="default")
    ap.add_argument("--noise-scale", type=float, default=1.0)
    ap.add_argument("--jobs", type=int, default=2)
    add_depth_association_option(ap)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "theta1_sweep.json"))
    args = ap.parse_args(argv)
    offsets = [float(v) for v in args.offsets.split(",")]
    cell = {"camera": camera_from_spec(args.camera),
            "noise": NoiseModel().scaled(args.noise_scale) if args.noise_scale != 1.0 else None}
    seeds = range(args.seed0, args.seed0 + args.seeds)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as ex:
        rows = [r for rs in ex.map(run_seed, seeds, [offsets] * len(seeds),
                                   [cell] * len(seeds), [args.depth_association] * len(seeds))
                for r in rs]
    wall = time.perf_counter() - t0

    print(f"\nθ1 offset, eye-to-hand, SIMULATED ({args.camera} camera, depth noise "
          f"x{args.noise_scale:g}; seeds {args.seed0}-{args.seed0 + args.seeds - 1})\n")
    hdr = (f"{'θ1 offset':>9s} {'N':>3s} | {'WRONG-ok off':>12s} {'WRONG-ok on':>11s} | "
           f"{'flagged on':>10s} {'right&ok on':>11s} | {'median X err mm':>15s} "
           f"{'median fine yaw':>15s}")
    print(hdr + "\n" + "-" * len(hdr))
    table = []
    for off in [0.0, *offsets]:
        sel = {c: [r for r in rows if r["offset_deg"] == off and r["config"] == c]
               for c in CONFIGS}
        on, offr = sel["gate on"], sel["gate off"]
        wrong = {c: sum(r["outcome"] == "wrong" for r in v) for c, v in sel.items()}
        right_ok = sum(r["outcome"] == "corrected" for r in on)
        flagged = sum(r["outcome"] == "flagged" for r in on)
        err = np.nanmedian([np.nan if r["translation_mm"] is None else r["translation_mm"]
                            for r in on])
        yaw = np.nanmedian([np.nan if r["base_yaw_fine_deg"] is None else r["base_yaw_fine_deg"]
                            for r in on])
        label = "clean" if off == 0 else f"{off:+g}°"
        print(f"{label:>9s} {len(on):3d} | {wrong['gate off']:12d} {wrong['gate on']:11d} | "
              f"{flagged:10d} {right_ok:11d} | {err:15.1f} {yaw:+15.2f}")
        table.append({"offset_deg": off, "n": len(on), "wrong_ok_gate_off": wrong["gate off"],
                      "wrong_ok_gate_on": wrong["gate on"], "flagged_gate_on": flagged,
                      "right_ok_gate_on": right_ok,
                      "right_ok_gate_off": sum(r["outcome"] == "corrected" for r in offr),
                      "median_translation_mm": err, "median_base_yaw_fine_deg": yaw})
    print("\n(WRONG-ok = reported ok but off by more than 1 deg / 5 mm; 'off' = the fine-yaw "
          "gate disabled, as before it; clean: 'right&ok' is what the gate costs)")
    print(f"{len(rows)} calibrations in {wall:.0f} s wall ({args.jobs} jobs)")
    write_sweep(args.out, wall, table, rows)


def write_sweep(path, wall, table, rows) -> None:
    """Write a sweep's table and rows as JSON (marked simulated, with the command line)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json_safe({
        "simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
        "wall_s": wall, "table": table, "rows": rows}), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
