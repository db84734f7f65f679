"""Wrong camera intrinsics: how far a lateral scale error goes before lrbo sees it (SIMULATED).

A cloud deprojected with focal lengths 1/k of the true ones has x and y k times too large
and z right (``lrbo_lib.evaluation.faults.wrong_intrinsics``). At one range the base then
looks k times wider at the right depth, which the depth model z' = s z + o fits as an
offset of about (k - 1) x the range. This script counts the outcomes (refused, flagged,
corrected = ok and within 1 deg / 5 mm, WRONG but ok) for k = 0.97-1.03 and 1.10 on the
default cell, seeds 2000.., both modes, and prints the fitted offset beside the error.

    python benchmarks/intrinsics_faults.py [--seeds 6] [--out F]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lrbo_lib.evaluation.faults import (  # noqa: E402
    BOTH,
    evaluate_case,
    fault_set,
    wrong_intrinsics,
)
from lrbo_lib.jsonio import json_safe  # noqa: E402

SCALES = (0.97, 0.99, 1.01, 1.02, 1.03, 1.10)
TABLE = {f"lateral_{k:.2f}": (partial(wrong_intrinsics, lateral_scale=k), BOTH) for k in SCALES}


def main(argv=None):
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6, help="seeds 2000.. per mode")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"
                                         / "intrinsics_faults.json"))
    args = ap.parse_args(argv)
    t0, rows = time.perf_counter(), []
    units = [(m, s) for m in BOTH for s in range(2000, 2000 + args.seeds)]
    for mode, seed in tqdm(units, desc="mode x seed", unit="capture set"):
        try:
            cases = list(fault_set([mode], [seed], None, table=TABLE))
        except RuntimeError:
            continue
        rows += [evaluate_case(c) for c in cases]
    wall = time.perf_counter() - t0
    count = Counter((r["fault"], r["mode"], r["outcome"]) for r in rows)
    print("\nSIMULATED wrong intrinsics (x, y scaled by k, z right), default cell")
    print(f"{'fault':14s} {'mode':12s} {'N':>3s} {'refused':>8s} {'flagged':>8s} "
          f"{'corrected':>10s} {'WRONG-ok':>9s} {'median mm':>10s} {'median offset mm':>17s}")
    for name in ["clean", *TABLE]:
        for mode in BOTH:
            g = [r for r in rows if r["fault"] == name and r["mode"] == mode]
            if not g:
                continue
            n = [count[(name, mode, o)] for o in ("refused", "flagged", "corrected", "wrong")]
            tr = sorted(r["translation_mm"] for r in g if r["translation_mm"] is not None)
            off = sorted((r["quality"] or {}).get("depth_offset_mm") or 0.0 for r in g)
            med = tr[len(tr) // 2] if tr else float("nan")
            print(f"{name:14s} {mode:12s} {len(g):3d} {n[0]:8d} {n[1]:8d} {n[2]:10d} {n[3]:9d} "
                  f"{med:10.1f} {off[len(off) // 2]:17.1f}")
    wrong = sum(r["outcome"] == "wrong" for r in rows)
    print(f"\n{len(rows)} cases in {wall:.0f} s; {wrong} wrong but ok")
    Path(args.out).write_text(json.dumps(json_safe(
        {"simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
         "wall_s": wall, "faults": list(TABLE), "rows": rows}), indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
