"""Choose the predicted-error gate on the labelled fault set, as a classifier (SIMULATED).

Reads benchmarks/results/faults.json (python benchmarks/faults.py), recomputes each
non-refused row's verdict with the predicted-error limit (and the overlap gate) swept,
then the limit for results whose depth correction was applied (the rest at 3.0 mm),
then the base-distance, standing and free-space gates (each alone, the others at
their defaults), and prints right answers
accepted against wrong answers accepted. theta1 +90 deg faults
with a consistent tcp_pose, and the wrong-intrinsics fault, are left out (README).

    python benchmarks/gate_sweep.py [--faults benchmarks/results/faults.json [more.json ...]]

Several files are pooled (e.g. the four cells and benchmarks/results/depth_faults_wide.json).
"""

from __future__ import annotations

import argparse
import json
import re

import numpy as np

#: reason parts recomputed here: predicted error ("limits" ends its reason), overlap, the
#: base distance ("base 1.20 m from the camera"), the standing gate
SWEPT = re.compile(r"^(predicted error|low overlap|limits |base \d|the fitted base leans|"
                   r"the camera sees through)")


#: faults left out of the sweep (README): theta1 + 90 deg with a consistent tcp_pose, which
#: no gate sees in one capture, and focal lengths 3% off, which pass as a depth offset on
#: the base alone: since 2026-12-24 the mounting surface's offset flags most of them, and
#: those it misses are wrong at any predicted-error limit (counted in the README instead)
UNSEEN = ("theta1_+90deg", "intrinsics_lateral_1.03")


def _corrected(q):
    """Was the fit's depth correction applied? (rows from before the flag: its wording)"""
    return bool(q.get("depth_correction_applied",
                      str(q.get("depth_correction", "")).startswith("applied")))


def _accepted(row, limit_mm, min_overlap, max_rot_deg=0.3, max_distance_m=1.25,
              max_tilt_deg=2.5, max_offset_mm=10.0, max_free_fraction=0.5,
              min_free_violations=30, corrected_limit_mm=2.5):
    q = row["quality"]
    if _corrected(q):
        limit_mm = corrected_limit_mm
    others = [p.strip() for p in q.get("reason", "").split(";")
              if p.strip() and not SWEPT.match(p.strip())]
    pe = q.get("predicted_error") or {}
    inf = np.inf  # an infinite predicted error is written as null
    return (not others and (pe.get("translation_mm") or inf) <= limit_mm
            and (pe.get("rotation_deg") or inf) <= max_rot_deg
            and q.get("overlap", 0.0) >= min_overlap
            and q.get("base_distance_m", np.inf) <= max_distance_m
            and q.get("standing_tilt_deg", 0.0) <= max_tilt_deg
            and abs(q.get("standing_offset_mm", 0.0)) <= max_offset_mm
            and not (q.get("free_space_violations", 0) >= min_free_violations
                     and q.get("free_space_fraction", 0.0) >= max_free_fraction))


def _right(row):
    return row["rotation_deg"] is not None and row["rotation_deg"] < 1.0 and \
        row["translation_mm"] < 5.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faults", nargs="+", default=["benchmarks/results/faults.json"])
    args = ap.parse_args(argv)
    rows = [r for path in args.faults for r in json.load(open(path))["rows"]
            if r.get("quality") and r["outcome"] != "refused" and r["fault"] not in UNSEEN]
    n_right = sum(_right(r) for r in rows)
    print(f"SIMULATED labelled faults: {len(rows)} non-refused rows, {n_right} right answers")
    print("one limit for every result:")
    print(f"{'limit mm':>8s} {'min overlap':>11s} {'right accepted':>15s} {'wrong accepted':>14s}")
    for min_ov in (0.25, 0.1):
        for limit in (1.5, 1.8, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0):
            acc = [_accepted(r, limit, min_ov, corrected_limit_mm=limit) for r in rows]
            ra = sum(a and _right(r) for a, r in zip(acc, rows))
            wa = sum(a and not _right(r) for a, r in zip(acc, rows))
            print(f"{limit:8.2f} {min_ov:11.2f} {ra:6d} ({100 * ra / n_right:5.1f}%) {wa:14d}")
    n_corr = sum(_corrected(r["quality"]) for r in rows)
    _sweep(rows, n_right, f"corrected limit mm ({n_corr} rows)", "corrected_limit_mm",
           (1.5, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5))
    _sweep(rows, n_right, "max base distance m", "max_distance_m", (1.15, 1.2, 1.25, 1.5, 3.0))
    _sweep(rows, n_right, "max standing tilt deg", "max_tilt_deg",
           (0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 90.0))
    _sweep(rows, n_right, "max standing offset mm", "max_offset_mm", (3, 5, 10, 20, 1000))
    _sweep(rows, n_right, "max free-space fraction", "max_free_fraction",
           (0.1, 0.25, 0.5, 0.75, 0.9, 1.01))
    _clean_acceptance(args.faults)


def _clean_acceptance(paths):
    """The clean captures of each file at the stored verdicts: right and ok of those whose
    calibration ran (the base visible), per mode, and what flagged the right ones."""
    print("\nclean captures at the defaults (stored verdicts): right and ok / base visible")
    for path in paths:
        clean = [r for r in json.load(open(path))["rows"]
                 if r["fault"] == "clean" and r.get("quality")]
        for mode in ("eye-in-hand", "eye-to-hand"):
            rows = [r for r in clean if r["mode"] == mode]
            if not rows:
                continue
            ok = sum(bool(r["quality"].get("ok")) and _right(r) for r in rows)
            wrong = sum(bool(r["quality"].get("ok")) and not _right(r) for r in rows)
            flags = [r["quality"].get("reason", "").split(" (")[0].split(":")[0][:40]
                     for r in rows if not r["quality"].get("ok") and _right(r)]
            print(f"{path:48s} {mode:12s} {ok:3d} / {len(rows):3d} ({100 * ok / len(rows):5.1f}%)"
                  f"  wrong and ok {wrong}  right but flagged by: {'; '.join(flags) or '-'}")


def _sweep(rows, n_right, title, key, values):
    """One gate swept, the others at their defaults (predicted error 3.0 mm, 2.5 mm where
    the depth correction was applied, overlap 0.25)."""
    print(f"\n{title:>22s} {'right accepted':>15s} {'wrong accepted':>14s}")
    for v in values:
        acc = [_accepted(r, 3.0, 0.25, **{key: v}) for r in rows]
        ra = sum(a and _right(r) for a, r in zip(acc, rows))
        wa = sum(a and not _right(r) for a, r in zip(acc, rows))
        print(f"{v:22g} {ra:6d} ({100 * ra / n_right:5.1f}%) {wa:14d}")


if __name__ == "__main__":
    main()
