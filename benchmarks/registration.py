"""Registration benchmark on the generated (SIMULATED) registration dataset's test split.

Every method registers the same test pairs (partial robot-base scan, arbitrary pose) to
the base model. Prints the paper's table (method, RMSE[R], RMSE[T], RRE, RTE, RE, OR,
SPS, TPS, T(s)) plus loose (RRE < 5°, RTE < 5 cm) and strict (< 1°, < 5 mm) success, and
writes benchmarks/results/registration.json and figures/registration.png.

Usage::

    lrbo dataset registration --robots ur5e --out data/datasets/registration
    python benchmarks/registration.py --data data/datasets/registration [--max-pairs 200]

Methods: ``icp`` (point-to-plane ICP from the centroids), ``fgr-fpfh``,
``fgr-fpfh+icp``, ``fpfh-ransac+icp`` (Open3D FPFH features) and ``learned+icp``
(lrbo_lib.learned_registration, weights in data/models/). Go-ICP (py-goicp) and
TEASER++ do not install from the package registries on this machine (no wheel / build
fails), so they are reported as not run. The foundation's ``yaw-search`` needs the
support plane under the base to fix its axis; the isolated base scans of this dataset
have none, so it is not applicable here (it is compared end to end in
benchmarks/single_shot.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from lrbo_lib.evaluation.harness import evaluate_registration
from lrbo_lib.evaluation.metrics import overlap_ratio
from lrbo_lib.registration import PAIR_METHODS as METHODS
from lrbo_lib.sim.pairs import load_registration_dataset

ROOT = Path(__file__).resolve().parents[1]

NOT_RUN = {"go-icp": "py-goicp does not build here", "teaser++": "no teaserpp wheel on PyPI",
           "yaw-search": "needs the support plane; pairs are isolated base scans"}


def metrics_or(pair, reference):
    return overlap_ratio(pair.source_points, reference, pair.T_src_base)


def summarise(rows):
    keys = ("rmse_r", "rmse_t", "rre_deg", "rte_m", "re_deg", "or", "sps", "tps", "time_s")
    out = {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
    out.update({f"median_{k}": float(np.nanmedian([r[k] for r in rows]))
                for k in ("rre_deg", "rte_m", "time_s")})
    out["success"] = float(np.mean([r["success"] for r in rows]))
    out["success_strict"] = float(np.mean([r["success_strict"] for r in rows]))
    out["n"] = len(rows)
    return out


def figure(summary, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, key, lab in zip(axes, ("rre_deg", "rte_m", "or"),
                            ("RRE (deg)", "RTE (m)", "overlap ratio OR")):
        vals = [np.asarray(summary[n]["_values"][key], float) for n in names]
        mean = np.array([np.nanmean(v) for v in vals])
        sd = np.array([np.nanstd(v) for v in vals])
        low = np.minimum(sd, 0.95 * mean) if key != "or" else sd  # keep log axes positive
        ax.errorbar(range(len(names)), mean, yerr=[low, sd], fmt="o", capsize=4)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set_ylabel(lab)
        ax.set_title(f"{lab}: mean ± SD (simulated test split)", fontsize=10)
        if key != "or":
            ax.set_yscale("log")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None):
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="dataset folder (lrbo dataset registration)")
    ap.add_argument("--robot", default="ur5e")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--max-pairs", type=int, default=0, help="evenly spread subset (0: all)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "registration.json"))
    args = ap.parse_args(argv)

    test = load_registration_dataset(args.data, "test", args.robot)
    idx = np.arange(len(test))
    if args.max_pairs and args.max_pairs < len(idx):
        idx = np.unique(np.linspace(0, len(idx) - 1, args.max_pairs).astype(int))
    M = test.reference_points
    names = args.methods.split(",")
    unknown = [n for n in names if n not in METHODS]
    if unknown:
        raise SystemExit(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")

    def progress(it, total, desc):
        return tqdm(it, total=total, desc=desc, unit="pair", file=sys.stderr)

    table = evaluate_registration(test, names, max_pairs=args.max_pairs, progress=progress)
    summary = {}
    for name in names:
        rows = table[table["method"] == name].to_dict(orient="records")
        s = summarise(rows)
        s["flagged"] = float(np.mean([not r["ok"] for r in rows]))
        s["wrong_but_ok"] = float(np.mean([r["ok"] and not r["success_strict"] for r in rows]))
        s["_values"] = {k: [r[k] for r in rows] for k in ("rre_deg", "rte_m", "or")}
        summary[name] = s

    print(f"\nRegistration on the SIMULATED test split ({len(idx)} pairs, {args.robot}); "
          "errors are means as in the paper's table, plus medians and success rates\n")
    hdr = (f"{'method':18s} {'RMSE[R]':>8s} {'RMSE[T]':>8s} {'RRE°':>7s} {'RTE(m)':>7s} "
           f"{'RE°':>7s} {'OR':>6s} {'SPS':>6s} {'TPS':>6s} {'T(s)':>6s} {'medRRE°':>8s} "
           f"{'medRTE mm':>9s} {'succ':>6s} {'strict':>6s} {'flagged':>7s} {'bad-ok':>6s}")
    print(hdr)
    print("-" * len(hdr))
    for name, s in summary.items():
        print(f"{name:18s} {s['rmse_r']:8.4f} {s['rmse_t']:8.4f} {s['rre_deg']:7.2f} "
              f"{s['rte_m']:7.3f} {s['re_deg']:7.2f} {s['or']:6.3f} {s['sps']:6.0f} "
              f"{s['tps']:6.0f} {s['time_s']:6.2f} {s['median_rre_deg']:8.3f} "
              f"{1000 * s['median_rte_m']:9.2f} {100 * s['success']:5.1f}% "
              f"{100 * s['success_strict']:5.1f}% {100 * s['flagged']:6.1f}% "
              f"{100 * s['wrong_but_ok']:5.1f}%")
    gt_or = [metrics_or(test[int(i)], M) for i in idx]
    print(f"{'(ground truth)':18s} {'':8s} {'':8s} {'':7s} {'':7s} {'':7s} {np.mean(gt_or):6.3f}"
          "   <- OR of the true alignment, the best any method can reach")
    for name, why in NOT_RUN.items():
        print(f"{name:18s} not run: {why}")
    print("('flagged' = the method's own ok flag is False; 'bad-ok' = ok but not a strict "
          "success: a wrong answer the method did not flag)")
    figure(summary, ROOT / "figures" / "registration.png")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated": True, "argv": sys.argv[1:], "n_pairs": len(idx),
                               "summary": {k: {kk: vv for kk, vv in v.items() if kk != "_values"}
                                           for k, v in summary.items()},
                               "per_pair": {k: v["_values"] for k, v in summary.items()},
                               "not_run": NOT_RUN, "ground_truth_or": float(np.mean(gt_or)), "date": time.strftime("%Y-%m-%d %H:%M")},
                              indent=1))
    print(f"\nwrote {out} and figures/registration.png")


if __name__ == "__main__":
    main()
