"""Far eye-to-hand cameras: one capture against several (all numbers are SIMULATED).

Beyond about 1 m from the base a single capture's predicted error of X often exceeds the
3 mm gate (the depth noise grows with the square of the range, and the base's yaw, times the
camera's lever arm, is most of X's error there). The gate's reason tells the user to capture
from closer. A camera bolted to a ceiling cannot move, so this measures the other way out:
several captures of the same fixed camera, the arm in a different pose each time, combined
by ``lrbo_lib.calibrate`` (the robust mean of the captures each trusted on its own).

Rigs: the rig seeds in ``--scan`` whose fixed camera is more than ``--min-range`` m from the
base (found by simulating one capture of each); ``--n`` captures per rig (seeds
``100 * rig + i``, the arm pose drawn from each).

    python benchmarks/far_rigs.py                 # rig seeds 13-59 beyond 1.05 m, 6 captures
    python benchmarks/far_rigs.py --n 4 --out benchmarks/results/far_rigs_n4.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lrbo_lib.calibration import calibrate
from lrbo_lib.evaluation.faults import ROT_TOL_DEG, TRANS_TOL_MM
from lrbo_lib.sim import simulate_capture


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr)


def far_rigs(scan: range, min_range_m: float) -> list[tuple[int, float]]:
    """(rig seed, camera-to-base range in m) for the rigs of ``scan`` beyond ``min_range_m``."""
    out = []
    for rig in _progress(scan, len(scan), "scanning rigs"):
        cap = simulate_capture("ur5e", "eye-to-hand", 100 * rig, rig_seed=rig).capture
        d = float(np.linalg.norm(cap.T_cam_base_gt()[:3, 3]))
        if d > min_range_m:
            out.append((rig, d))
    return out


def _right(err) -> bool:
    return bool(err and err["rotation_deg"] < ROT_TOL_DEG and err["translation_mm"] < TRANS_TOL_MM)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scan", default="13-59", help="rig seeds to scan, A-B (default 13-59)")
    ap.add_argument("--min-range", type=float, default=1.05, help="m (default 1.05)")
    ap.add_argument("--n", type=int, default=6, help="captures per rig (default 6)")
    ap.add_argument("--out", default="benchmarks/results/far_rigs.json")
    args = ap.parse_args(argv)
    a, b = (int(v) for v in args.scan.split("-"))
    rigs = far_rigs(range(a, b + 1), args.min_range)
    rows = []
    for rig, rng_m in _progress(rigs, len(rigs), f"rigs ({args.n} captures each)"):
        caps = [simulate_capture("ur5e", "eye-to-hand", 100 * rig + i, rig_seed=rig).capture
                for i in range(args.n)]
        res = calibrate(caps)
        per = res.extra["per_capture"]
        rows.append({
            "rig": rig, "range_m": round(rng_m, 3), "n": args.n,
            "single_trusted": sum(p["ok"] for p in per),
            "single_right_trusted": sum(p["ok"] and _right(p["error"]) for p in per),
            "single_wrong_trusted": sum(p["ok"] and not _right(p["error"]) for p in per),
            "single_errors_mm": [None if not p["error"] else round(p["error"]["translation_mm"], 2)
                                 for p in per],
            "single_rotations_deg": [None if not p["error"] else round(p["error"]["rotation_deg"], 4)
                                     for p in per],
            "single_ok": [bool(p["ok"]) for p in per],
            "single_corrected": [bool(r.quality.get("depth_correction_applied"))
                                 for r in res.extra["per_capture_results"]],
            "single_predicted_mm": [(r.quality.get("predicted_error") or {}).get("translation_mm")
                                    for r in res.extra["per_capture_results"]],
            "single_predicted_deg": [(r.quality.get("predicted_error") or {}).get("rotation_deg")
                                     for r in res.extra["per_capture_results"]],
            "single_reasons": [p["reason"] for p in per],
            "combined_ok": bool(res.ok), "combined_right": _right(res.error),
            "combined_rotation_deg": None if not res.error else round(res.error["rotation_deg"], 4),
            "combined_translation_mm": (None if not res.error
                                        else round(res.error["translation_mm"], 2)),
            "combined_n_used": res.quality.get("n_used"),
            "combined_reason": res.quality.get("reason", ""),
            "combined_sigma_translation_mm": (res.quality.get("uncertainty") or {}).get(
                "sigma_translation_mm")})

    print(f"\nFar eye-to-hand cameras, SIMULATED (rig seeds {args.scan} beyond "
          f"{args.min_range} m; {args.n} captures each, the arm moved between them)\n")
    hdr = (f"{'rig':>4s} {'range m':>8s} {'single trusted':>15s} {'single errors (mm)':>40s} "
           f"{'combined':>10s} {'used':>5s} {'X err mm':>9s} {'X err deg':>10s}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        errs = " ".join("-" if e is None else f"{e:.1f}" for e in r["single_errors_mm"])
        verdict = ("trusted" if r["combined_ok"] else "UNTRUSTED") + ("" if r["combined_right"]
                                                                      else " WRONG")
        print(f"{r['rig']:4d} {r['range_m']:8.2f} {r['single_trusted']:>8d} / {r['n']:<4d} "
              f"{errs:>40s} {verdict:>10s} {r['combined_n_used'] or 0:5d} "
              f"{r['combined_translation_mm'] if r['combined_translation_mm'] is not None else '-':>9} "
              f"{r['combined_rotation_deg'] if r['combined_rotation_deg'] is not None else '-':>10}")
    n_caps = sum(r["n"] for r in rows)
    single = sum(r["single_right_trusted"] for r in rows)
    comb = sum(r["combined_ok"] and r["combined_right"] for r in rows)
    wrong = (sum(r["single_wrong_trusted"] for r in rows),
             sum(r["combined_ok"] and not r["combined_right"] for r in rows))
    print(f"\nright and trusted: single captures {single} / {n_caps} "
          f"({100 * single / max(n_caps, 1):.1f}%), combined rigs {comb} / {len(rows)}; "
          f"wrong and trusted: {wrong[0]} single, {wrong[1]} combined (simulated)")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"simulated": True, "argv": sys.argv[1:],
                                          "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
