"""A real arm against the nominal model: link placements off by a calibration's worth, and a
tool cable strapped along the upper arm and forearm (all numbers SIMULATED).

Each capture is simulated with the nuisance (:mod:`lrbo_lib.sim.arm_nuisance`, seeded per
capture) and calibrated with the nominal UR5e, with ``fit_forearm`` on (the default) and
off. Per nuisance, mode and fit: median / p90 X error, trusted, wrong but ok (> 1 deg or
> 5 mm), the largest true/predicted error of a trusted answer, the largest
``forearm_move_mm``, how many were flagged by the forearm gate, and the median of the
links' placement term (``predicted_error_kinematic``; in the gate for the captures with
link deltas, gates.gate_kinematic "auto").

    python benchmarks/arm_nuisance.py --n 30 --out benchmarks/results/arm_nuisance.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.arm_nuisance import kinematic_deltas, with_kinematic_deltas
from lrbo_lib.sim.cell import simulate_capture

NUISANCES = ("none", "links", "links-2x", "cable", "cable+links")


def _simulate(nuisance: str, mode: str, seed: int):
    robot = get_robot("ur5e")
    if "links" in nuisance:
        deltas = kinematic_deltas(robot, np.random.default_rng([seed, 0xD17A]),
                                  scale=2.0 if nuisance.endswith("2x") else 1.0)
        robot = with_kinematic_deltas(robot, deltas)
    return simulate_capture(robot, mode, seed, cable="cable" in nuisance)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nuisance", nargs="+", default=list(NUISANCES), choices=NUISANCES)
    ap.add_argument("--modes", nargs="+", default=["eye-to-hand", "eye-in-hand"])
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--out", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    configs = {"forearm": CalibrationConfig(),
               "base only": CalibrationConfig().replace(fit_forearm=False)}
    rows = []
    jobs = [(nu, mode, seed) for nu in args.nuisance for mode in args.modes
            for seed in range(args.seed0, args.seed0 + args.n)]
    t0 = time.time()
    for nu, mode, seed in tqdm(jobs, file=sys.stderr, unit="capture"):
        cap = _simulate(nu, mode, seed).capture
        for name, cfg in configs.items():
            r = calibrate_capture(cap, cfg)
            e = r.error or {"rotation_deg": float("nan"), "translation_mm": float("nan")}
            q = r.quality
            rows.append({"nuisance": nu, "mode": mode, "seed": seed, "fit": name, "ok": bool(r.ok),
                         "rotation_deg": e["rotation_deg"], "translation_mm": e["translation_mm"],
                         "predicted_mm": q.get("predicted_error", {}).get("translation_mm"),
                         "forearm_move_mm": q.get("forearm_move_mm"),
                         "n_forearm_points": q.get("n_forearm_points"),
                         "kinematic_mm": q.get("predicted_error_kinematic", {}).get("translation_mm"),
                         "kinematic_in_gate": q.get("kinematic_in_gate"),
                         "reason": q.get("reason", "")})
    print(f"SIMULATED, seeds {args.seed0}-{args.seed0 + args.n - 1}; links: every link placed "
          "off nominal by UR_DELTA_SIGMAS (shoulder 0.2 mm / 0.02 deg, later links 0.3 mm / 0.1 "
          "deg per axis; 2x: doubled); cable: "
          "r 4-8 mm along the upper arm and forearm\n")
    print(f"{'nuisance':12s} {'mode':12s} {'fit':10s} {'med mm':>7s} {'p90 mm':>7s} "
          f"{'trusted':>8s} {'wrong+ok':>9s} {'max true/pred':>14s} {'max move mm':>12s} "
          f"{'forearm gate':>13s} {'kin mm':>7s}")
    for nu in args.nuisance:
        for mode in args.modes:
            for name in configs:
                rs = [r for r in rows if (r["nuisance"], r["mode"], r["fit"]) == (nu, mode, name)]
                tr = np.array([r["translation_mm"] for r in rs], dtype=float)
                ok = [r for r in rs if r["ok"]]
                wrong = sum(1 for r in ok if r["rotation_deg"] > 1.0 or r["translation_mm"] > 5.0)
                ratio = max((r["translation_mm"] / r["predicted_mm"] for r in ok
                             if r["predicted_mm"]), default=float("nan"))
                moves = [r["forearm_move_mm"] for r in rs if r["forearm_move_mm"] is not None]
                gate = sum(1 for r in rs if "forearm alone" in (r["reason"] or ""))
                kin = np.nanmedian([r["kinematic_mm"] or np.nan for r in rs])
                print(f"{nu:12s} {mode:12s} {name:10s} {np.nanmedian(tr):7.2f} "
                      f"{np.nanpercentile(tr, 90):7.2f} {len(ok):5d}/{len(rs):<2d} {wrong:9d} "
                      f"{ratio:14.2f} {max(moves) if moves else float('nan'):12.2f} {gate:13d} {kin:7.2f}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"simulated": True, "argv": sys.argv[1:], "wall_s": round(time.time() - t0),
                       "rows": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
