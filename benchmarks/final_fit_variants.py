"""Could a different final fit make X more accurate? (SIMULATED; a measurement, nothing here
is used by the pipeline.)

Each clean eye-to-hand capture is calibrated as usual (``calibrate_capture``); the points of
its final fit (the base ROI, the forearm and the mounting surface, camera frame) are taken
from the run, and two other estimators are started from its answer:

* **noise-aware**: each point is matched to the first hit of its own ray on the posed model
  (where its depth noise moves it), and weighted by its noise, ``1 / ((n . u)^2 s(z)^2 +
  floor^2)``: depth noise moves a point along its ray ``u``, so a point on a surface seen
  edge-on (``n . u`` small) keeps its place whatever the depth error. ``s(z) = s0 (z / 0.5
  m)^2``, ``s0`` read from the residuals of the points seen face-on; Tukey at 3 sigma.
* **field nodes**: the same, with the camera's low-frequency depth error as a nuisance: a
  depth shift on a grid of nodes every ``--node-deg`` degrees of viewing angle
  (interpolated bilinearly, growing like z^2), each node Gaussian with 1-sigma
  ``--prior-mm`` at 0.5 m, solved jointly with the pose (a ridge on the nodes).

Prints the X translation error (mm) of the three by the base's range: median / p95 / max.

    python benchmarks/final_fit_variants.py [--seeds 250] [--seed0 1000] [--white MM]
        [--prior-mm 0.3] [--out F]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import lrbo_lib.calibration as calibration
from lrbo_lib.registration.icp import point_plane_jacobian, se3_left_update
from lrbo_lib.sim.cell import NoiseModel, simulate_capture
from lrbo_lib.transforms import invert_transform, translation_error_mm

RANGES = ((0.0, 0.9), (0.9, 1.0), (1.0, 1.1), (1.1, 1.3))


def _bilinear(tan, node):
    """(N, K) bilinear weights of each viewing direction (x/z, y/z) on a node grid."""
    g = tan / node
    i0 = np.floor(g).astype(np.int64)
    f = g - i0
    keys: dict = {}
    cols, vals = [], []
    for di in (0, 1):
        for dj in (0, 1):
            cols.append([keys.setdefault((a + di, b + dj), len(keys)) for a, b in i0])
            vals.append((f[:, 0] if di else 1 - f[:, 0]) * (f[:, 1] if dj else 1 - f[:, 1]))
    B = np.zeros((len(tan), len(keys)))
    for c, v in zip(cols, vals):
        np.add.at(B, (np.arange(len(tan)), np.asarray(c)), v)
    return B


def ray_fit(points_cam, rays, T_cam_base, *, prior_m=None, node_deg=5.0, k=3.0,
            floor_m=0.0007, iters=30):
    """T_cam_base of the noise-aware fit (module docstring); with ``prior_m`` the field
    nodes join it."""
    P = np.asarray(points_cam, dtype=np.float64)
    T = invert_transform(T_cam_base)
    g = (P[:, 2] / 0.5) ** 2
    B = _bilinear(P[:, :2] / P[:, 2:3], np.tan(np.radians(node_deg))) if prior_m else None
    s0 = None
    for it in range(iters):
        o = T[:3, 3]
        p = P @ T[:3, :3].T + o
        L = np.linalg.norm(p - o, axis=1)
        u = (p - o) / L[:, None]
        t, n = rays.cast(o, u)
        hit = np.isfinite(t)
        along = L - np.where(hit, t, 0.0)
        un = np.einsum("ij,ij->i", u, n)
        if it < 3:
            face = hit & (np.abs(un) > 0.7) & (np.abs(along) < 0.05)
            s0 = 1.4826 * np.median(np.abs(along[face]) / g[face])
        s = np.sqrt((un * s0 * g) ** 2 + floor_m ** 2)
        r = along * un
        ok = hit & (np.abs(r) < k * s) & (np.abs(along) < 3 * k * s0 * g + 0.01)
        w = np.where(ok, (1 - (r / (k * s)) ** 2) ** 2, 0.0) / s ** 2
        A = point_plane_jacobian(p, n)
        if B is not None:  # a depth shift dz moves the residual by (n . u) dz L / z
            A = np.hstack([A, -(un * L / P[:, 2] * g)[:, None] * B])
        H = (A * w[:, None]).T @ A
        if B is not None:
            H[6:, 6:] += np.eye(B.shape[1]) / prior_m ** 2
        x = -np.linalg.solve(H + 1e-12 * np.eye(len(H)), (A * w[:, None]).T @ r)[:6]
        T = se3_left_update(x) @ T
        if np.abs(x).max() < 1e-7:
            break
    return invert_transform(T)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=250, help="how many seeds (default 250)")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--white", type=float, default=None,
                    help="random depth noise, mm at 0.5 m (default: the default camera's)")
    ap.add_argument("--prior-mm", type=float, default=0.3,
                    help="the field nodes' 1-sigma at 0.5 m (default 0.3, the simulated one)")
    ap.add_argument("--node-deg", type=float, default=5.0)
    ap.add_argument("--out", default="benchmarks/results/final_fit_variants.json")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    noise = NoiseModel() if args.white is None else NoiseModel(sigma_mm_at_0p5=args.white)
    grab = {}
    correct_depth = calibration.correct_depth

    def spy(fit, ref, cfg):  # the final fit's points and reference, as the run had them
        grab["P"], grab["ref"] = np.vstack([fit.fine, fit.forearm, fit.table]), ref
        return correct_depth(fit, ref, cfg)

    calibration.correct_depth = spy
    rows, t0 = [], time.perf_counter()
    for seed in tqdm(range(args.seed0, args.seed0 + args.seeds), desc="captures",
                     file=sys.stderr):
        try:
            cap = simulate_capture("ur5e", "eye-to-hand", seed, noise=noise).capture
        except RuntimeError:
            continue
        grab.clear()
        res = calibration.calibrate_capture(cap)
        if (cap.meta.get("base_visible_fraction") or 0) < 0.5 or res.error is None \
                or "P" not in grab or not res.error["translation_mm"] < 1e3:
            continue
        X_true = invert_transform(cap.T_cam_base_gt())
        rays = grab["ref"].raycaster()
        row = {"seed": seed, "ok": res.ok,
               "range_m": float(np.linalg.norm(cap.T_cam_base_gt()[:3, 3])),
               "as is": res.error["translation_mm"]}
        for name, prior in (("noise-aware", None), ("field nodes", args.prior_mm / 1000)):
            T = ray_fit(grab["P"], rays, res.T_cam_base, prior_m=prior, node_deg=args.node_deg)
            row[name] = translation_error_mm(invert_transform(T), X_true)
        rows.append(row)
    calibration.correct_depth = correct_depth
    names = ("as is", "noise-aware", "field nodes")
    white = "default" if args.white is None else f"{args.white:g} mm"
    print(f"SIMULATED clean eye-to-hand captures, seeds {args.seed0}-{args.seed0 + args.seeds - 1}"
          f" with >= 50% of the base in view; random depth noise {white}, field prior "
          f"{args.prior_mm:g} mm; X translation error (mm), median / p95 / max")
    print(f"{'base range m':>12s} {'N':>4s}  " + "  ".join(f"{n:>18s}" for n in names))
    for lo, hi in (*RANGES, (0.0, 9.0)):
        R = [r for r in rows if lo < r["range_m"] <= hi]
        if not R:
            continue
        cells = []
        for n in names:
            v = np.array([r[n] for r in R])
            cells.append(f"{np.median(v):5.2f} /{np.percentile(v, 95):5.2f} /{v.max():5.2f}")
        label = "all" if hi == 9.0 else f"{lo:.1f}-{hi:.1f}"
        print(f"{label:>12s} {len(R):4d}  " + "  ".join(f"{c:>18s}" for c in cells))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated": True, "argv": sys.argv[1:],
                               "wall_s": time.perf_counter() - t0, "rows": rows}, indent=1))
    print(f"wrote {out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
