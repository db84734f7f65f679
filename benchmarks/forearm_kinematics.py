"""Eye-to-hand with joint zeros that are not the nominal ones, with and without the forearm
in the fit (all numbers SIMULATED).

Each capture's claimed θ2, θ3 and θ4 are moved by N(0, ``--sigma-deg``) each (seeded per
capture), as a controller's calibrated joint zeros against the nominal kinematics; the
cloud is unchanged. Every capture is calibrated with ``fit_forearm`` on (the default) and
off. Prints median / p90 X error, trusted, wrong but ok, the largest true/predicted error
of a trusted answer and the largest ``forearm_move_mm``.

    python benchmarks/forearm_kinematics.py --sigma-deg 0.1 --n 50
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig
from lrbo_lib.sim.cell import simulate_capture


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sigma-deg", type=float, default=0.1)
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--n", type=int, default=50)
    args = ap.parse_args(argv)
    from tqdm import tqdm

    configs = {"forearm": CalibrationConfig(),
               "base only": CalibrationConfig().replace(fit_forearm=False)}
    rows = {k: [] for k in configs}
    for seed in tqdm(range(args.seed0, args.seed0 + args.n), file=sys.stderr, unit="capture"):
        sim = simulate_capture("ur5e", "eye-to-hand", seed)
        dq = np.zeros(6)
        dq[1:4] = np.radians(np.random.default_rng([seed, 99]).normal(0.0, args.sigma_deg, 3))
        cap = dataclasses.replace(sim.capture, joints_rad=sim.capture.joints_rad + dq)
        for name, cfg in configs.items():
            r = calibrate_capture(cap, cfg)
            e = r.error or {"rotation_deg": np.nan, "translation_mm": np.nan}
            rows[name].append((r.ok, e["rotation_deg"], e["translation_mm"],
                               r.quality.get("predicted_error", {}).get("translation_mm"),
                               r.quality.get("forearm_move_mm")))
    print(f"SIMULATED eye-to-hand, seeds {args.seed0}-{args.seed0 + args.n - 1}, θ2-θ4 claimed "
          f"off by N(0, {args.sigma_deg:g} deg) each\n")
    print(f"{'fit':10s} {'med mm':>7s} {'p90 mm':>7s} {'trusted':>8s} {'wrong+ok':>9s} "
          f"{'max true/pred':>14s} {'max forearm_move mm':>20s}")
    for name, rs in rows.items():
        tr = np.array([t for _, _, t, _, _ in rs])
        ok = [r for r in rs if r[0]]
        wrong = sum(1 for r in ok if r[1] > 1.0 or r[2] > 5.0)
        ratio = max((r[2] / r[3] for r in ok if r[3]), default=float("nan"))
        moves = [r[4] for r in rs if r[4] is not None]
        print(f"{name:10s} {np.median(tr):7.2f} {np.percentile(tr, 90):7.2f} {len(ok):8d} "
              f"{wrong:9d} {ratio:14.2f} {max(moves) if moves else float('nan'):20.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
