"""Choose the predicted-error gate on the labelled fault set, as a classifier (SIMULATED).

Reads benchmarks/results/faults.json (python benchmarks/faults.py), recomputes each
non-refused row's verdict with the predicted-error limit (and the overlap gate) swept,
and prints right answers accepted against wrong answers accepted. theta1 +90 deg faults
with a consistent tcp_pose are left out: no geometric gate can see them (README).

    python benchmarks/gate_sweep.py [--faults benchmarks/results/faults.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

SWEPT = ("predicted error", "low overlap", "limits ")  # "limits" ends the predicted-error reason


def _accepted(row, limit_mm, min_overlap, max_rot_deg=0.3):
    q = row["quality"]
    others = [p.strip() for p in q.get("reason", "").split(";")
              if p.strip() and not p.strip().startswith(SWEPT)]
    pe = q.get("predicted_error") or {}
    return (not others and pe.get("translation_mm", np.inf) <= limit_mm
            and pe.get("rotation_deg", np.inf) <= max_rot_deg
            and q.get("overlap", 0.0) >= min_overlap)


def _right(row):
    return row["rotation_deg"] is not None and row["rotation_deg"] < 1.0 and \
        row["translation_mm"] < 5.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faults", default="benchmarks/results/faults.json")
    args = ap.parse_args(argv)
    rows = [r for r in json.load(open(args.faults))["rows"]
            if r.get("quality") and r["outcome"] != "refused" and r["fault"] != "theta1_+90deg"]
    n_right = sum(_right(r) for r in rows)
    print(f"SIMULATED labelled faults: {len(rows)} non-refused rows, {n_right} right answers")
    print(f"{'limit mm':>8s} {'min overlap':>11s} {'right accepted':>15s} {'wrong accepted':>14s}")
    for min_ov in (0.25, 0.1):
        for limit in (1.5, 1.8, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0):
            acc = [_accepted(r, limit, min_ov) for r in rows]
            ra = sum(a and _right(r) for a, r in zip(acc, rows))
            wa = sum(a and not _right(r) for a, r in zip(acc, rows))
            print(f"{limit:8.2f} {min_ov:11.2f} {ra:6d} ({100 * ra / n_right:5.1f}%) {wa:14d}")


if __name__ == "__main__":
    main()
