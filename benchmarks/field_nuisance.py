"""How much of the far eye-to-hand error is the low-frequency depth field, and can one
capture remove it? (SIMULATED; a measurement, nothing here is used by the pipeline.)

For each seed of the default cell, eye-to-hand:

1. the clean capture is calibrated as usual (``calibrate_capture``), its correlated depth
   noise drawn from its own generator (``NoiseModel(correlated_seed=10**6 + seed)``, so
   that the other draws do not depend on it);
2. the same capture without that noise (``correlated_sigma_mm=0``: the same viewpoint,
   random noise and dropouts) is calibrated: the error the field adds, and whether the
   predicted error sees it;
3. on the capture of 1, one Gauss-Newton step treats the field as a nuisance: a depth
   shift per cell of the depth fit's field model (the same cells and correlation as
   ``registration.depth.correlated_field_covariance``, its fitted variance as the prior),
   solved jointly with the pose at the depth fit's residuals. The step's pose part, less
   the same step without the field, is applied to X.

    python benchmarks/field_nuisance.py [--seeds 20] [--seed0 2000]

Prints one row per seed and the medians (all distances are base-frame origin to camera).
"""

from __future__ import annotations

import argparse

import numpy as np

import lrbo_lib.registration.depth as depth
from lrbo_lib import calibrate_capture
from lrbo_lib.registration.icp import se3_left_update
from lrbo_lib.sim.cell import NoiseModel, simulate_capture
from lrbo_lib.transforms import translation_error_mm

_SEEN: dict = {}
_FIELD_COVARIANCE = depth.correlated_field_covariance


def _recording(J, r, c, P, window, **kw):
    """correlated_field_covariance, keeping its inputs: the residuals of the depth-model fit
    (the pose's field share; not the per-axis check's ``full`` call for the rays' turn)."""
    out = _FIELD_COVARIANCE(J, r, c, P, window, **kw)
    if not kw.get("full"):
        _SEEN.update(J=J, r=r, c=c, P=P, window=window, kw=kw, sigma_f_mm=out[1])
    return out


def nuisance_step(seen) -> np.ndarray | None:
    """The pose update (6,) a joint (pose, per-cell depth shift) step adds to the plain
    weighted step at the same residuals; None when the field was not estimable."""
    if seen.get("sigma_f_mm") is None:
        return None
    J, r, c, P, window = (seen[k] for k in ("J", "r", "c", "P", "window"))
    cell_rad = seen["kw"].get("cell_rad", depth.FIELD_CELL_RAD)
    scale_rad = seen["kw"].get("scale_rad", depth.FIELD_SCALE_RAD)
    u2 = (r / window) ** 2
    w = np.where(u2 < 1.0, (1.0 - u2) ** 2, 0.0)
    tan = P[:, :2] / P[:, 2:3]
    _, cell, counts = np.unique(np.floor(tan / cell_rad).astype(np.int64), axis=0,
                                return_inverse=True, return_counts=True)
    cell = cell.ravel()
    K = len(counts)
    centre = np.column_stack([np.bincount(cell, tan[:, i], K) for i in (0, 1)]) / counts[:, None]
    d2 = np.sum((centre[:, None] - centre[None]) ** 2, axis=2)
    grow = (np.bincount(cell, P[:, 2], K) / counts / 0.5) ** 2
    prior = (np.exp(-1.5 * d2 / scale_rad ** 2) * np.outer(grow, grow)
             * (seen["sigma_f_mm"] / 1000.0) ** 2 + 1e-14 * np.eye(K))
    zf = (P[:, 2] / 0.5) ** 2  # the white noise grows like z^2 too
    s0 = 1.4826 * np.median(np.abs(r[w > 0] / zf[w > 0]))
    wt = w / (s0 * zf) ** 2
    C = np.zeros((len(r), K))
    C[np.arange(len(r)), cell] = c
    A = np.hstack([J, C])
    H = (A * wt[:, None]).T @ A
    n = J.shape[1]
    H[n:, n:] += np.linalg.inv(prior)
    x = -np.linalg.solve(H, (A * wt[:, None]).T @ r)[:n]
    x0 = -np.linalg.solve((J * wt[:, None]).T @ J, (J * wt[:, None]).T @ r)
    return (x - x0)[:6]


def _predicted_mm(result) -> float:
    value = (result.quality.get("predicted_error") or {}).get("translation_mm")
    return float("nan") if value is None else float(value)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=2000)
    args = ap.parse_args(argv)
    depth.correlated_field_covariance = _recording
    rows = []
    print("SIMULATED, default cell, eye-to-hand; X translation error (mm), predicted 1-sigma")
    print(f"{'seed':>5s} {'dist m':>6s} {'as is':>6s} {'pred':>5s} {'no field':>8s} {'pred':>5s} "
          f"{'nuisance step':>13s}")
    for seed in range(args.seed0, args.seed0 + args.seeds):
        field_seed = 10 ** 6 + seed
        sim = simulate_capture("ur5e", "eye-to-hand", seed,
                               noise=NoiseModel(correlated_seed=field_seed))
        _SEEN.clear()
        res = calibrate_capture(sim.capture)
        step = nuisance_step(_SEEN) if np.all(np.isfinite(res.X)) else None
        sim0 = simulate_capture("ur5e", "eye-to-hand", seed,
                                noise=NoiseModel(correlated_sigma_mm=0.0,
                                                 correlated_seed=field_seed))
        if not np.allclose(sim0.T_base_cam, sim.T_base_cam):
            print(f"{seed:5d}  skipped (the viewpoint differs without the field)")
            continue
        res0 = calibrate_capture(sim0.capture)
        if step is None or not np.all(np.isfinite(res0.X)):
            print(f"{seed:5d}  skipped (no fit, or no field estimate)")
            continue
        row = (seed, res.quality["base_distance_m"],
               translation_error_mm(res.X, sim.T_base_cam),
               _predicted_mm(res),
               translation_error_mm(res0.X, sim0.T_base_cam),
               _predicted_mm(res0),
               translation_error_mm(se3_left_update(step) @ res.X, sim.T_base_cam))
        rows.append(row)
        print(f"{row[0]:5d} {row[1]:6.2f} {row[2]:6.2f} {row[3]:5.2f} {row[4]:8.2f} {row[5]:5.2f} "
              f"{row[6]:13.2f}")
    depth.correlated_field_covariance = _FIELD_COVARIANCE
    R = np.array(rows, dtype=float)
    far = R[:, 1] > 0.95
    for name, sel in (("all", slice(None)), ("beyond 0.95 m", far)):
        med = np.nanmedian(R[sel], axis=0)
        print(f"median, {name} ({int(np.sum(np.ones(len(R))[sel]))}): as is {med[2]:.2f} mm "
              f"(pred {med[3]:.2f}), without the field {med[4]:.2f} (pred {med[5]:.2f}), "
              f"nuisance step {med[6]:.2f}; the step better on {int(np.sum(R[sel, 6] < R[sel, 2]))}")


if __name__ == "__main__":
    main()
