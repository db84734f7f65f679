"""The paper's robustness protocol on the simulated cell (all numbers SIMULATED).

Six eye-in-hand UR5e configurations (theta2 = -90 deg, base at the working distance, base
and upper arm in view) x three camera mountings (groups) x 25 clouds per configuration;
the filter module (best overlap ratio first, robust SE(3) mean) per configuration; RV / SD
per group and axis as in the paper, with the error against ground truth beside them; the
fused multi-configuration estimate; the coverage of the single-shot 95% intervals; and part
A's comparison by robot moves (``lrbo_lib.evaluation.moves``) for the AX=XB crossover.

Writes benchmarks/results/calibration_study.json and figures/calibration_study_*.png.

Usage::

    python benchmarks/calibration_study.py --quick              # CI size (2 x 2 x 4 clouds)
    python benchmarks/calibration_study.py --workers 2          # the full run (450 clouds)
    python benchmarks/calibration_study.py --executor dask://127.0.0.1:8786
    python benchmarks/calibration_study.py --measure-inflation 40   # the covariance factor
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from lrbo_lib import uncertainty
from lrbo_lib.jsonio import json_safe
from lrbo_lib.study import STUDY_MIRROR_SCORE_RATIO, StudyConfig, open_executor
from lrbo_lib.study_tables import PAPER_AVERAGES, run_study
from lrbo_lib.viz_study import configuration_figure, mean_sd_figure

ROOT = Path(__file__).resolve().parents[1]
BARS = {"avg_sd_mm": 0.3, "avg_sd_deg": 0.08, "fused_error_mm": 0.5, "fused_error_deg": 0.1}


def _progress(it, total, desc):
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, unit="cloud", file=sys.stderr)


def measure_inflation(n: int, seed0: int) -> dict:
    """Seeded single shots (simulate_capture, both modes): the factor on the reported
    sigma that gives 95% coverage of the error components, at COVARIANCE_INFLATION = 1."""
    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.sim.cell import simulate_capture

    z, per_mode = [], {}
    for m, mode in enumerate(("eye-in-hand", "eye-to-hand")):
        zm = []
        for s in _progress(range(seed0 + 1000 * m, seed0 + 1000 * m + n), n, mode):
            cap = simulate_capture("ur5e", mode, s).capture
            r = calibrate_capture(cap)
            if not r.ok:
                continue
            C = np.array([[np.inf if v is None else v for v in row]
                          for row in r.quality["uncertainty"]["covariance"]])
            C /= r.quality["uncertainty"]["inflation"] ** 2
            e = uncertainty.error_vector(r.X, next(iter(cap.ground_truth.values())))
            zm.append(e / np.sqrt(np.diag(C)))
        zm = np.abs(np.array(zm))
        per_mode[mode] = {"n_ok": len(zm), "factor_95": float(np.quantile(zm, 0.95) / 1.96),
                          "rms_z": float(np.sqrt((zm ** 2).mean()))}
        z.append(zm)
    z = np.vstack(z)
    return {"n_per_mode": n, "seed0": seed0, "per_mode": per_mode,
            "factor_95": float(np.quantile(z, 0.95) / 1.96),
            "rms_z": float(np.sqrt((z ** 2).mean())), "simulated": True}


def _moves(args):
    try:
        from lrbo_lib.evaluation.moves import compare_by_moves
    except ImportError as exc:
        print(f"\nNOTE: lrbo_lib.evaluation.moves is not available ({exc}); "
              "axxb_poses_to_match_single_shot stays null (rerun once part A is in)")
        return None
    res = compare_by_moves(seed=args.seed, quick=args.quick, progress=_progress)
    fig = res.get("figure")
    path = None
    if fig is not None and hasattr(fig, "savefig"):
        path = ROOT / "figures" / f"calibration_study_moves{'_quick' if args.quick else ''}.png"
        fig.savefig(path, dpi=110)
    table = res.get("table")
    if hasattr(table, "reset_index"):
        print("\nComparison by robot moves (simulated):")
        print(table.to_string())
        table = table.reset_index().to_dict(orient="records")
    return {"axxb_poses_to_match_single_shot": res.get("axxb_poses_to_match_single_shot"),
            "single_shot": res.get("single_shot"), "table": table,
            "figure": None if path is None else str(path.relative_to(ROOT))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI size: 2 configurations x 2 "
                    "groups x 4 clouds")
    ap.add_argument("--workers", type=int, default=2, help="local processes (0: in-process)")
    ap.add_argument("--executor", default=None, help="'local' (default) or dask://HOST:PORT")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--clouds", type=int, default=None, help="clouds per configuration")
    ap.add_argument("--no-moves", action="store_true", help="skip the comparison by moves")
    ap.add_argument("--mirror-fit-off", action="store_true", help="turn the mirror-fit gate "
                    "off (needed at theta2 = -90 deg on trees before e7cc92f)")
    ap.add_argument("--measure-inflation", type=int, default=0, metavar="N",
                    help="only measure the covariance factor on N seeded shots per mode")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.measure_inflation:
        doc = measure_inflation(args.measure_inflation, 5000 + args.seed)
        print(json.dumps(doc, indent=1))
        out = Path(args.out or ROOT / "benchmarks" / "results" / "calibration_study.json")
        old = json.loads(out.read_text()) if out.exists() else {"simulated": True}
        old["inflation_measurement"] = {**doc, "argv": sys.argv[1:],
                                        "wall_s": time.perf_counter() - t0,
                                        "date": time.strftime("%Y-%m-%d %H:%M")}
        out.write_text(json.dumps(json_safe(old), indent=1))
        print(f"wrote the key inflation_measurement of {out}")
        return
    cfg = StudyConfig(seeds=(args.seed,))
    if args.mirror_fit_off:
        cfg = cfg.replace(gates=(("mirror_score_ratio", STUDY_MIRROR_SCORE_RATIO),))
    if args.quick:
        cfg = cfg.replace(configurations_deg=cfg.configurations_deg[:2], n_groups=2, n_clouds=4)
    if args.clouds:
        cfg = cfg.replace(n_clouds=args.clouds)
    print(f"{cfg.n_tasks} clouds ({len(cfg.configurations_deg)} configurations x "
          f"{cfg.n_groups} groups x {cfg.n_clouds} clouds), executor "
          f"{args.executor or 'local'}, workers {args.workers}", file=sys.stderr)
    with open_executor(args.executor, args.workers) as ex:
        res = run_study(cfg, ex, progress=_progress)
    wall = time.perf_counter() - t0
    import pandas as pd

    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 20)
    print("\nRV / SD per group and axis, filtered per configuration (SIMULATED; mm, deg):")
    print(res.tables.round(4).to_string())
    print("\nFused multi-configuration estimate per group (SIMULATED):")
    print(res.fused.round(4).to_string())
    print("\nThis study beside the paper (paper: real camera, no ground truth):")
    print(res.comparison().round(4).to_string())
    cov = res.coverage
    print(f"\nsingle-shot 95% coverage (simulated): {cov['all']:.3f} over {cov['n']} clouds x 6 "
          f"components (joint 6-D: {cov['joint']:.3f}; per component "
          f"{np.round(cov['per_component'], 3).tolist()}), COVARIANCE_INFLATION "
          f"{uncertainty.COVARIANCE_INFLATION}")
    n_ok = sum(r["ok"] for r in res.records)
    print(f"{n_ok}/{len(res.records)} clouds trusted; {wall:.0f} s wall, "
          f"{sum(r['time_s'] for r in res.records):.0f} s calibration CPU time")
    tag = "_quick" if args.quick else ""
    for name, fig in (("configurations", configuration_figure(res)),
                      ("mean_sd", mean_sd_figure(res))):
        fig.savefig(ROOT / "figures" / f"calibration_study_{name}{tag}.png", dpi=110)
    reasons = Counter(r["reason"].split(";")[0][:90] for r in res.records if not r["ok"])
    if reasons:
        print("\nwhy clouds were not trusted (simulated; first reason):")
        for why, n in reasons.most_common():
            print(f"  {n:4d}  {why}")
    moves = None
    if not args.no_moves:
        try:
            moves = _moves(args)
        except Exception as exc:  # part A's comparison must not cost the study's results
            print(f"\nNOTE: compare_by_moves failed ({type(exc).__name__}: {exc}); "
                  "axxb_poses_to_match_single_shot stays null")
            moves = {"error": f"{type(exc).__name__}: {exc}",
                     "axxb_poses_to_match_single_shot": None}
    s = res.summary
    doc = {"simulated": True,
           "note": "all numbers come from the simulated cell (SIMULATED), one run",
           **{k: s.get(k) for k in ("avg_sd_mm", "avg_sd_deg", "avg_rv_mm", "avg_rv_deg",
                                    "fused_error_mm", "fused_error_deg")},
           "coverage_95": cov["all"], "coverage_95_detail": cov,
           "axxb_poses_to_match_single_shot": None if moves is None
           else moves["axxb_poses_to_match_single_shot"],
           "covariance_inflation": uncertainty.COVARIANCE_INFLATION,
           "bars": {k: {"bar": v, "value": s.get(k), "met": bool(s.get(k, np.inf) <= v)}
                    for k, v in BARS.items()}
           | {"coverage_95": {"bar": [0.85, 0.99], "value": cov["all"],
                              "met": bool(0.85 <= cov["all"] <= 0.99)}},
           "paper": PAPER_AVERAGES, "summary": s, "quick": args.quick,
           "study": {"configurations_deg": cfg.configurations_deg, "n_groups": cfg.n_groups,
                     "n_clouds": cfg.n_clouds, "keep_fraction": cfg.keep_fraction,
                     "mount_sigma_mm": cfg.mount_sigma_mm,
                     "mount_sigma_deg": cfg.mount_sigma_deg, "noise_scale": cfg.noise_scale,
                     "methods": cfg.methods, "seeds": cfg.seeds, "gates": dict(cfg.gates)},
           "n_clouds_total": len(res.records), "n_trusted": int(n_ok),
           "untrusted_reasons": dict(reasons.most_common()),
           "records": [{k: r[k] for k in ("seed", "method", "group", "config", "cloud", "ok",
                                          "reason", "overlap", "rotation_error_deg",
                                          "translation_error_mm", "error_vector", "time_s")}
                       | {"sigma": None if r["covariance"] is None else
                          np.sqrt(np.diag(np.array(r["covariance"], float))).tolist()}
                       for r in res.records],
           "tables": res.tables.reset_index().to_dict(orient="records"),
           "fused": res.fused.reset_index().to_dict(orient="records"),
           "per_configuration": res.per_configuration().reset_index().to_dict(orient="records"),
           "moves": moves, "wall_s": wall, "executor": args.executor or "local",
           "workers": args.workers, "argv": sys.argv[1:],
           "date": time.strftime("%Y-%m-%d %H:%M")}
    out = Path(args.out or ROOT / "benchmarks" / "results" /
               f"calibration_study{tag}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists():
        doc["inflation_measurement"] = json.loads(out.read_text()).get("inflation_measurement")
    out.write_text(json.dumps(json_safe(doc), indent=1))
    print("\nbars (simulated): " + "; ".join(
        f"{k} {v['value']} vs {v['bar']}: {'met' if v['met'] else 'MISSED'}"
        for k, v in doc["bars"].items()))
    print(f"wrote {out} and figures/calibration_study_*{tag}.png")


if __name__ == "__main__":
    main()
