"""Accuracy against robot moves and time: single-shot robot-base calibration, several
captures combined, and AX = XB with a checkerboard (all numbers SIMULATED).

Runs :func:`lrbo_lib.evaluation.moves.compare_by_moves` (the full plan unless
``--quick``), prints the table, the single-shot reference and the number of target poses
each AX = XB solver needs to match it, and writes ``benchmarks/results/handeye_moves.json``
and ``figures/handeye_moves.png``.

Usage::

    python benchmarks/handeye_moves.py            # 10 repeats, k = 2..6, n = 3..30
    python benchmarks/handeye_moves.py --quick    # about a minute
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lrbo_lib.evaluation.moves import compare_by_moves

ROOT = Path(__file__).resolve().parents[1]


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=None, help="override the repeat count")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "handeye_moves.json"))
    ap.add_argument("--figure", default=str(ROOT / "figures" / "handeye_moves.png"))
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    out = compare_by_moves(seed=args.seed, quick=args.quick, n_repeats=args.repeats,
                           progress=_progress)
    wall = time.perf_counter() - t0
    table = out["table"]
    print("\nAccuracy of X against robot moves and time, SIMULATED UR5e eye-in-hand cell "
          "(medians over seeded repeats; errors against the simulated ground truth)\n")
    show = table.rename(columns={"time_s": "time (s)", "rotation_error_deg": "rot (deg)",
                                 "translation_error_mm": "trans (mm)"})
    print(show.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    s = out["single_shot"]
    print(f"\nsingle shot (simulated): {s['rotation_error_deg']:.4f} deg, "
          f"{s['translation_error_mm']:.3f} mm, {s['time_s']:.1f} s")
    print("target poses AX = XB needs to match it (both medians at or below):")
    for m, n in out["axxb_poses_to_match_single_shot"].items():
        print(f"  {m:11s} {n if n is not None else 'not reached'}")
    print(f"time model: {out['time_model']['formula']} (move {out['time_model']['move_s']} s)")
    print(f"wall time {wall:.0f} s")

    res = {"simulated": True, "seed": args.seed, "quick": args.quick, "wall_s": round(wall, 1),
           "time_model": out["time_model"], "single_shot": s,
           "axxb_poses_to_match_single_shot": out["axxb_poses_to_match_single_shot"],
           "table": json.loads(table.to_json(orient="records"))}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    out["figure"].savefig(args.figure, dpi=110)
    print(f"wrote {args.out} and {args.figure}")


if __name__ == "__main__":
    main()
