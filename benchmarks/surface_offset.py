"""How well the mounting surface reads a depth offset, and how honest its sigma is (SIMULATED).

For each cell (the default, B, C, D of ``benchmarks/faults.py``), seeds 6000.. and three
noise realisations each (true offset 0, +15 and -15 mm, ``evaluation.faults.depth_bias``),
:func:`lrbo_lib.surface_offset.surface_offset` is run at the TRUE base pose with cells of
5, 8 and 12 deg of view, and the table gives |error / sigma| (median, p90, max: a
Gaussian's p90 is 1.64) and |error| in mm. The calibration gate
(``gates.surface_offset_*``) inflates the 5 deg sigma; this is where its factor comes from.

    python benchmarks/surface_offset.py [--modes eye-to-hand,eye-in-hand] [--seeds 6]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

CELLS = {"default": ("default", 1.0), "B": ("424x240@87x58", 1.5),
         "C": ("640x400@70x45", 2.0), "D": ("848x480@87x58", 1.25)}


def main(argv=None) -> None:
    from faults import cell_options
    from tqdm import tqdm

    from lrbo_lib.evaluation.faults import depth_bias
    from lrbo_lib.sim.cell import simulate_capture
    from lrbo_lib.surface_offset import surface_offset
    from lrbo_lib.transforms import invert_transform

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="eye-to-hand,eye-in-hand")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--seed0", type=int, default=6000)
    args = ap.parse_args(argv)
    cell_degs = (5.0, 8.0, 12.0)
    print("SIMULATED: the surface's depth offset at the true base pose; |z| = |error| / sigma")
    print(f"{'mode':12s} {'cell deg':>8s} {'n':>4s} {'|z| med':>8s} {'p90':>6s} {'max':>6s} "
          f"{'|err| mm med':>12s} {'p90':>6s} {'sigma mm med':>12s}")
    for mode in args.modes.split(","):
        out = {cd: [] for cd in cell_degs}
        jobs = [(c, s) for c in CELLS for s in range(args.seed0, args.seed0 + args.seeds)]
        for cell, seed in tqdm(jobs, desc=mode, unit="capture", file=sys.stderr):
            opt = cell_options(*CELLS[cell])
            sim = simulate_capture("ur5e", mode, seed, noise=opt["noise"], camera=opt["camera"])
            T = invert_transform(sim.T_base_cam)
            for k, o in enumerate((0.0, 0.015, -0.015)):
                cap = depth_bias(sim, np.random.default_rng([seed, k, 11]), offset_m=o)
                for cd in cell_degs:
                    r = surface_offset(cap.points_cam, T, cell_deg=cd)
                    if np.isfinite(r["offset_m"]):
                        out[cd].append((r["offset_m"] - o, r["sigma_m"]))
        for cd, v in out.items():
            e, s = (np.array([x[i] for x in v]) for i in (0, 1))
            z = np.abs(e / s)
            print(f"{mode:12s} {cd:8.0f} {len(v):4d} {np.median(z):8.2f} "
                  f"{np.percentile(z, 90):6.2f} {z.max():6.2f} "
                  f"{1000 * np.median(np.abs(e)):12.2f} {1000 * np.percentile(np.abs(e), 90):6.2f} "
                  f"{1000 * np.median(s):12.2f}")


if __name__ == "__main__":
    main()
