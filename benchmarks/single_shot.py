"""Single-shot calibration benchmark on the simulated cell (all numbers are SIMULATED).

For each mode, N seeded captures (varied viewpoints, clutter, L215u-like noise, no
systematic bias) are simulated and calibrated with lrbo's pipeline and with a plain
Open3D FPFH + RANSAC + ICP baseline on the same ROI candidates. Prints a table, the
per-stage timing breakdown and the speed ratio, writes figures/single_shot.png and
benchmarks/results/single_shot.json.

Usage::

    python benchmarks/single_shot.py --n 50            # both modes, 50 captures each
    python benchmarks/single_shot.py --n 5 --no-baseline   # quick look
    python benchmarks/single_shot.py --method learned  # the learned registration
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from lrbo_lib.config import CalibrationConfig
from lrbo_lib.evaluation.harness import (
    ROT_OK_DEG,
    TRANS_OK_MM,
    VISIBLE_FRACTION,
    add_depth_association_option,
    calibrate_capture,
    mm_roundtrip,
    run_single_shot,
    simulate_captures,
    summarise_single_shot,
)

ROOT = Path(__file__).resolve().parents[1]


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, unit="capture", file=sys.stderr)


def figure(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for (mode, method), rows in results.items():
        rot = np.array([r["rotation_deg"] for r in rows], float)
        tr = np.array([r["translation_mm"] for r in rows], float)
        ok = np.array([r["ok"] for r in rows])
        lab = f"{mode} / {method}"
        m = ok & np.isfinite(rot)
        axes[0].scatter(rot[m], tr[m], s=12, label=lab + " (accepted)")
        axes[0].scatter(rot[~ok & np.isfinite(rot)], tr[~ok & np.isfinite(rot)], s=18,
                        marker="x", label=lab + " (flagged)")
        axes[1].hist(np.clip(tr[m], 0, 10), bins=30, histtype="step", label=lab)
        tot = [r["timing_s"].get("total", np.nan) for r in rows]
        axes[2].hist(np.clip(tot, 0, 5), bins=30, histtype="step", label=lab)
    axes[0].set(xscale="log", yscale="log", xlabel="rotation error (deg)",
                ylabel="translation error (mm)", title="X error per capture (simulated)")
    axes[0].axvline(ROT_OK_DEG, color="k", lw=0.8, ls="--")
    axes[0].axhline(TRANS_OK_MM, color="k", lw=0.8, ls="--")
    axes[1].set(xlabel="translation error of accepted results (mm, clipped at 10)",
                ylabel="captures", title="accepted results (simulated)")
    axes[2].set(xlabel="time raw cloud -> X (s, clipped at 5)", ylabel="captures",
                title="runtime on this CPU")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="captures per mode")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--modes", default="eye-in-hand,eye-to-hand")
    ap.add_argument("--method", default="yaw-search")
    ap.add_argument("--detector", default="learned", help="learned (the default of lrbo calibrate) or geometric")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--mm-check", type=int, default=5, help="captures re-read from mm files")
    add_depth_association_option(ap)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "single_shot.json"))
    args = ap.parse_args(argv)

    results, summary = {}, {}
    for mode in args.modes.split(","):
        caps = simulate_captures(mode, args.n, args.seed0, progress=_progress)
        calibrate_capture(caps[0][1])  # warm the reference-model cache
        methods = [args.method] + ([] if args.no_baseline else ["fpfh-ransac"])
        for method in methods:
            det = args.detector if method == args.method else "geometric"
            label = method if det == "geometric" else f"{method} + {det} detector"
            cfg = CalibrationConfig().replace(method=method, detector=det,
                                              depth_association=args.depth_association)
            rows = run_single_shot(caps, cfg, progress=_progress, desc=f"{mode} {label}")
            results[(mode, label)] = rows
            summary[f"{mode} / {label}"] = summarise_single_shot(rows)
        if args.mm_check:
            summary[f"{mode} / mm-files"] = [list(map(lambda v: v if not isinstance(v, float)
                                                      else round(v, 4), d))
                                             for d in mm_roundtrip(caps, args.mm_check)]

    print("\nSingle-shot calibration, SIMULATED UR5e cell "
          f"(success = rotation < {ROT_OK_DEG} deg and translation < {TRANS_OK_MM} mm)\n")
    hdr = (f"{'mode / method':44s} {'N':>4s} {'success':>8s} {'N vis':>5s} {'succ vis':>8s} "
           f"{'trusted vis':>11s} {'unflagged':>9s} "
           f"{'flag-ok':>7s} {'med rot°':>9s} {'med mm':>7s} {'p90 rot°':>9s} {'p90 mm':>7s} "
           f"{'med t(s)':>8s}")
    print(hdr)
    print("-" * len(hdr))
    for key, s in summary.items():
        if not isinstance(s, dict):
            continue
        print(f"{key:44s} {s['n']:4d} {100 * s['success_rate']:7.1f}% {s['n_visible']:5d} "
              f"{100 * s['success_rate_visible']:7.1f}% "
              f"{100 * s['trusted_right_rate_visible']:10.1f}% {s['unflagged_failures']:9d} "
              f"{s['flagged_but_correct']:7d} {s['median_rot_deg_accepted']:9.3f} "
              f"{s['median_trans_mm_accepted']:7.2f} {s['p90_rot_deg_accepted']:9.3f} "
              f"{s['p90_trans_mm_accepted']:7.2f} {s['median_time_s']:8.2f}")
    print(f"\n('vis' = captures with >= {100 * VISIBLE_FRACTION:.0f}% of the base's image footprint "
          "unoccluded; 'success' = the answer is right, trusted or not; 'trusted vis' = right "
          "AND reported ok, of the visible ones (the issue's acceptance bar); median/p90 errors "
          "over accepted results, i.e. quality ok; 'unflagged' = wrong answers reported as ok; "
          "'flag-ok' = correct answers flagged as untrusted)")
    print("\nMedian per-stage time (s):")
    for key, s in summary.items():
        if isinstance(s, dict):
            st = s["median_stage_s"]
            print(f"  {key:44s} " + "  ".join(f"{k} {v:.3f}" for k, v in st.items()))
    if not args.no_baseline:
        print("\nSpeed and success vs the plain FPFH + RANSAC + ICP baseline (same captures):")
        for mode in args.modes.split(","):
            main_label = (args.method if args.detector == "geometric"
                          else f"{args.method} + {args.detector} detector")
            a, b = summary[f"{mode} / {main_label}"], summary[f"{mode} / fpfh-ransac"]
            print(f"  {mode:12s} time ratio baseline/lrbo = "
                  f"{b['median_time_s'] / a['median_time_s']:.2f}x, success "
                  f"{100 * a['success_rate']:.1f}% vs {100 * b['success_rate']:.1f}%")
    for mode in args.modes.split(","):
        mm = summary.get(f"{mode} / mm-files")
        if mm:
            same = sum(1 for d in mm if d[0])
            print(f"  {mode}: {same}/{len(mm)} captures re-read from mm files gave the same "
                  f"verdict; max |X diff| = {np.nanmax([d[3] for d in mm]):.2e}")
    fig_name = ("single_shot.png" if args.method == "yaw-search" else
                f"single_shot_{args.method}.png")
    if args.detector != "geometric":
        fig_name = fig_name.replace(".png", f"_{args.detector}_detector.png")
    figure(results, ROOT / "figures" / fig_name)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated": True, "argv": sys.argv[1:], "summary": summary,
                               "rows": {f"{m} / {k}": v for (m, k), v in results.items()},
                               "date": time.strftime("%Y-%m-%d %H:%M")}, indent=1,
                              default=float))
    print(f"\nwrote {out} and figures/{fig_name}")


if __name__ == "__main__":
    main()
