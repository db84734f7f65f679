"""The depth offset that the surface the base stands on shows, against the one the fit applied.

The depth fit against the base measures ``z' = s z + o``. Over the base alone, an offset
``o`` and focal lengths ``k`` times too short (x and y ``k`` times too large: another
stream's intrinsics, or a miscalibrated camera) look the same: both make the base look
wider at about its depth, so a focal error is "corrected" as an offset of about
``(k - 1) z`` and X comes out 10-25 mm off, reported ok (simulated,
``benchmarks/intrinsics_faults.py``). The mounting surface tells them apart. Seen over a
wide range of depths, a plane's depth map is ``z = d / (n . u)`` over its rays ``u = p / z``:
a depth offset adds a constant to it, which no other plane has, while a focal error keeps
a plane a plane (x and y scale, z does not). :func:`surface_offset` fits ``z = d / (n . u)
+ o`` to the surface around the base (weighted by the z^2-growing depth noise, from the
model's depth, not the measured one, which would bias it) and reads ``o`` with a 1-sigma
from the scatter of whole cells of view (a smooth depth error moves a cell together, so
point counts do not average it).
"""

from __future__ import annotations

import numpy as np

from .pointcloud import stride_subsample
from .registration import apply_depth_model

__all__ = ["surface_offset", "check_applied_offset"]

_NAN = {"offset_m": float("nan"), "sigma_m": float("nan"), "n_points": 0,
        "depth_span_m": float("nan"), "cell_rms_m": float("nan"),
        "trimmed_offset_m": float("nan"), "trimmed_sigma_m": float("nan"), "cells_dropped": 0}

#: cells whose mean residual is beyond this many robust sigmas of the cells' scatter are
#: left out of the trimmed estimate (a mat's edge or a cable cover covers a few cells; a
#: bow moves them all)
CELL_TRIM_SIGMAS = 3.0

#: a flagged surface whose cells scatter more than this many times the camera's own
#: low-frequency depth error (as the depth fit read it on the robot) may not be flat: the
#: reason says so. Simulated (benchmarks/surface_bow.py): flat surfaces 1.1-2.5x, a bow of
#: 3 mm over 0.5 m 2.9-5.8x (and 0.2 mm against 0.7-1.1 mm of cell scatter at 0.5 m)
NOT_FLAT_RATIO = 3.0


def _tangents(n):
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(t1) < 0.1:
        t1 = np.cross(n, [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n, t1)


def surface_offset(points_cam, T_cam_base, *, band_m: float = 0.04,
                   min_radius_m: float = 0.15, max_points: int = 40000,
                   min_points: int = 2000, cell_deg: float = 5.0, min_cell_points: int = 30,
                   iters: int = 8, ref_range_m: float = 0.5, far_limit_m=None) -> dict:
    """The depth offset (m) and its 1-sigma that the mounting surface shows.

    ``points_cam``: the cloud (camera frame, metres); its points within ``band_m`` of the
    base's z = 0 plane under ``T_cam_base`` and at least ``min_radius_m`` from the base axis
    are the surface (at most ``max_points``, an even stride). The fit is Gauss-Newton in
    (the plane's normal, 2; its distance; the offset), each point weighted by ``(z /
    ref_range_m)^-4`` of the model's depth, points beyond 4 robust sigmas left out, and so
    are rays whose model depth lies within 4 sigmas of ``far_limit_m`` (default: the
    cloud's farthest point; clipping at a camera's range keeps only the near half of the
    noise there). The 1-sigma comes from a fit to the cells' (``cell_deg`` of view, at
    least ``min_cell_points`` each) mean residuals, each cell one measurement. Returns
    ``{"offset_m", "sigma_m", "n_points", "depth_span_m", "cell_rms_m"}`` (NaN / 0 when
    fewer than ``min_points`` are on the surface or the fit is singular); ``cell_rms_m``
    is that cell fit's residual RMS, in metres of depth at ``ref_range_m``: the camera's
    smooth depth error plus whatever is not flat about the surface (a table bowed 1 mm over
    0.5 m moves ``offset_m`` by 4-7 mm, simulated; see benchmarks/surface_bow.py)."""
    P = np.asarray(points_cam, dtype=np.float64)
    T = np.asarray(T_cam_base, dtype=np.float64)
    n, c = T[:3, 2].copy(), T[:3, 3]
    h = (P - c) @ n
    radial = np.linalg.norm((P - c) - h[:, None] * n, axis=1)
    idx = np.flatnonzero((np.abs(h) < band_m) & (radial > min_radius_m) & (P[:, 2] > 0))
    if len(idx) < min_points:
        return dict(_NAN, n_points=int(len(idx)))
    Q = P[idx[stride_subsample(len(idx), max_points)]]
    U, z = Q / Q[:, 2:3], Q[:, 2]
    far = float(np.max(P[:, 2])) if far_limit_m is None else float(far_limit_m)
    d, o, s = float(n @ c), 0.0, None
    try:
        for _ in range(iters):
            t1, t2 = _tangents(n)
            nu = U @ n
            zhat = d / nu + o
            g2 = (zhat / ref_range_m) ** 2
            r = z - zhat
            if s is None:  # the noise's robust sigma at ref_range_m (at least 0.1 mm)
                s = max(1.4826 * float(np.median(np.abs(r / g2))), 1e-4)
            keep = (zhat < far - 4 * s * g2) & (np.abs(r) < 4 * s * g2)
            if keep.sum() < min_points:
                return dict(_NAN, n_points=int(keep.sum()))
            w = keep / g2 ** 2
            # d z / d(normal along t) = -d (t . u) / (n . u)^2; d z / d d = 1 / (n . u)
            J = np.column_stack([-d * (U @ t1) / nu ** 2, -d * (U @ t2) / nu ** 2, 1.0 / nu,
                                 np.ones(len(z))])
            x = np.linalg.solve((J * w[:, None]).T @ J, (J * w[:, None]).T @ r)
            n = n + x[0] * t1 + x[1] * t2
            n /= np.linalg.norm(n)
            d, o = d + x[2], o + x[3]
            s = max(1.4826 * float(np.median(np.abs((r / g2)[keep]))), 1e-4)
        Qk, rw, Jw = Q[keep], (r / g2)[keep], (J / g2[:, None])[keep]
        ij = np.floor(Qk[:, :2] / Qk[:, 2:3] / np.radians(cell_deg)).astype(np.int64)
        _, cell, counts = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
        cell, K = cell.ravel(), len(counts)
        use = counts >= min_cell_points
        if use.sum() < 8:
            return dict(_NAN, n_points=int(keep.sum()))
        Jc = np.stack([np.bincount(cell, Jw[:, k], K) for k in range(4)], 1)[use] \
            / counts[use, None]
        rc = (np.bincount(cell, rw, K) / counts)[use]
        xc = np.linalg.lstsq(Jc, rc, rcond=None)[0]
        s2 = float(np.sum((rc - Jc @ xc) ** 2)) / (len(rc) - 4)
        var_o = float(np.linalg.inv(Jc.T @ Jc)[3, 3]) * s2
        trimmed = _trimmed_cells(Jc, rc, xc, o, var_o)
    except np.linalg.LinAlgError:
        return dict(_NAN, n_points=int(len(Q)))
    if not (np.isfinite(o) and np.isfinite(var_o) and var_o >= 0):
        return dict(_NAN, n_points=int(len(Q)))
    return {"offset_m": float(o), "sigma_m": float(np.sqrt(var_o)),
            "n_points": int(keep.sum()), "depth_span_m": float(np.ptp(z[keep])),
            "cell_rms_m": float(np.sqrt(s2)), **trimmed}


def _trimmed_cells(Jc, rc, xc, o, var_o) -> dict:
    """The offset refitted on the cells (their mean residuals ``rc``, Jacobian ``Jc``)
    within :data:`CELL_TRIM_SIGMAS` robust sigmas of the cell fit ``xc``, with its 1-sigma,
    and how many cells were dropped: the point fit's offset ``o`` moved by what leaving
    the cells out moved the cell fit's (``o`` and the cell fit's variance ``var_o`` when
    none were)."""
    res = rc - Jc @ xc
    scatter = 1.4826 * float(np.median(np.abs(res)))
    inside = np.abs(res) <= CELL_TRIM_SIGMAS * scatter
    dropped = int(len(rc) - inside.sum())
    if dropped == 0 or inside.sum() < 8:
        return {"trimmed_offset_m": float(o), "cells_dropped": 0,
                "trimmed_sigma_m": float(np.sqrt(var_o))}
    J, r = Jc[inside], rc[inside]
    xt = np.linalg.lstsq(J, r, rcond=None)[0]
    s2 = float(np.sum((r - J @ xt) ** 2)) / (len(r) - 4)
    return {"trimmed_offset_m": float(o + xt[3] - xc[3]), "cells_dropped": dropped,
            "trimmed_sigma_m": float(np.sqrt(np.linalg.inv(J.T @ J)[3, 3] * s2))}


def _limit(surface_sigma_m, offset_sigma_m, gates) -> float:
    """How far (m) the applied offset and the surface's may differ: max(floor, sigmas x
    the hypot of the inflated surface sigma and the fit's offset sigma)."""
    sig = float(np.hypot(gates.surface_offset_inflation * surface_sigma_m, offset_sigma_m))
    return max(gates.surface_offset_floor_mm / 1000.0, gates.surface_offset_sigmas * sig)


def check_applied_offset(points_raw_cam, depth_model, T_cam_base, offset_sigma_m, gates,
                         field_sigma_mm=None):
    """Whether the depth model the fit applied (``depth_model`` = (scale, offset m), to the
    cloud ``points_raw_cam`` as measured; ``T_cam_base`` of the corrected cloud) has the
    offset the mounting surface shows. Returns (gate reason or "", quality entries). The
    pipeline checks the corrections that carry an offset only.

    The surface is picked in the corrected cloud (where ``T_cam_base`` puts it) and fitted
    as measured. They disagree when the offsets differ by more than
    ``gates.surface_offset_floor_mm`` and more than ``gates.surface_offset_sigmas`` x
    sqrt((``surface_offset_inflation`` x the surface's sigma)^2 + the fit's offset
    sigma^2). Off (``gates.check_surface_offset`` False), too few surface points, a
    singular fit, or a surface sigma above ``gates.surface_offset_max_sigma_mm`` (a small
    or far surface that cannot tell): no reason, and the entries say so.
    ``field_sigma_mm``: the camera's low-frequency depth error at 0.5 m as the depth fit
    read it on the robot (``depth_field_sigma_mm_at_0p5``); a flagged surface whose cells
    scatter :data:`NOT_FLAT_RATIO` times more is said in the reason to be perhaps not
    flat (the verdict is the same: a bowed surface reads an offset of its own)."""
    if not gates.check_surface_offset:
        return "", {}
    P = np.asarray(points_raw_cam, dtype=np.float64)
    scale, off = (float(v) for v in depth_model)
    res = _on_corrected(P, scale, off, np.asarray(T_cam_base, dtype=np.float64), gates)
    q = {"surface_offset_mm": None, "surface_offset_sigma_mm": None,
         "surface_offset_points": res["n_points"]}
    if not np.isfinite(res["offset_m"]):
        return "", q
    q["surface_offset_mm"] = round(1000 * res["offset_m"], 2)
    q["surface_offset_sigma_mm"] = round(1000 * res["sigma_m"], 2)
    q["surface_residual_mm_at_0p5"] = round(1000 * res["cell_rms_m"], 3)
    if 1000 * res["sigma_m"] > gates.surface_offset_max_sigma_mm:
        q["surface_offset_check"] = (f"not decided: the surface reads its offset to "
                                     f"{1000 * res['sigma_m']:.1f} mm (1 sigma) only")
        return "", q
    q["surface_cells_dropped"] = res["cells_dropped"]
    if res["cells_dropped"]:
        q["surface_offset_trimmed_mm"] = round(1000 * res["trimmed_offset_m"], 2)
        q["surface_offset_trimmed_sigma_mm"] = round(1000 * res["trimmed_sigma_m"], 2)
    diff = abs(res["offset_m"] - off)
    limit = _limit(res["sigma_m"], offset_sigma_m, gates)
    if diff <= limit:
        trimmed = _trimmed_disagrees(res, off, offset_sigma_m, gates)
        return trimmed, q
    ratio = (1000 * res["cell_rms_m"] / field_sigma_mm if field_sigma_mm else float("nan"))
    flat = (f"; its cells scatter {1000 * res['cell_rms_m']:.2f} mm (at 0.5 m), "
            f"{ratio:.1f}x the camera's own low-frequency depth error on the robot: the "
            "surface may not be flat (a bowed table reads an offset of its own)"
            if ratio >= NOT_FLAT_RATIO else "")
    return (f"the depth offset the fit applied ({1000 * off:+.1f} mm) is not the one the "
            f"surface the base stands on shows ({1000 * res['offset_m']:+.1f} +- "
            f"{1000 * res['sigma_m']:.1f} mm; limit {1000 * limit:.1f} mm){flat}: focal "
            "lengths that are off (the wrong intrinsics for this cloud) look like a depth "
            "offset on the base alone; check the intrinsics the cloud was deprojected with, "
            "or give the camera's depth model (--depth-scale); a surface that is not flat "
            "(flat to about 1 mm over 0.5 m is needed): set gates: "
            "{check_surface_offset: false}"), q


def _trimmed_disagrees(res, off, offset_sigma_m, gates) -> str:
    """The gate reason when the surface without its outlying cells (a mat's edge, a cable
    cover) disagrees with the applied offset ``off`` by the same rule as the whole
    surface; "" when it agrees or no cell was left out. It only adds a flag: simulated, a
    5 mm cable cover 5 cm wide made the whole surface agree with a focal error taken for
    an offset (benchmarks/surface_bow.py --shapes step,strip)."""
    if not res["cells_dropped"] or not np.isfinite(res["trimmed_offset_m"]):
        return ""
    diff = abs(res["trimmed_offset_m"] - off)
    # the trimmed surface moves the centre, never narrows the limit: a few cells left out by
    # their own scatter do not make the rest better measured than the whole
    sigma = max(res["trimmed_sigma_m"], res["sigma_m"])
    limit = _limit(sigma, offset_sigma_m, gates)
    if diff <= limit:
        return ""
    return (f"the depth offset the fit applied ({1000 * off:+.1f} mm) is not the one the "
            f"surface the base stands on shows once {res['cells_dropped']} of its cells "
            f"that stand out are left out ({1000 * res['trimmed_offset_m']:+.1f} +- "
            f"{1000 * sigma:.1f} mm; limit {1000 * limit:.1f} mm; all of "
            f"it: {1000 * res['offset_m']:+.1f} mm): focal lengths that are off look like "
            "a depth offset on the base alone, and something on the surface (a mat's edge, "
            "a cable cover) can hide that; check the intrinsics the cloud was deprojected "
            "with, or clear the surface around the base")


def _on_corrected(P, scale, off, T_cam_base, gates):
    """:func:`surface_offset` of the measured cloud ``P``, its surface picked where
    ``T_cam_base`` puts it in the cloud corrected by (``scale``, ``off``)."""
    corrected = apply_depth_model(P, scale, off)
    n, c = T_cam_base[:3, 2], T_cam_base[:3, 3]
    h = (corrected - c) @ n
    near = np.abs(h) < gates.surface_offset_band_m
    # the surface's own pose in the measured cloud: the corrected plane's points, as measured
    Pm = P[near]
    if len(Pm) < 3:
        return dict(_NAN, n_points=int(len(Pm)))
    T = T_cam_base.copy()
    T[:3, 3] = apply_depth_model(c[None], 1.0 / scale, -off / scale)[0]
    return surface_offset(Pm, T, band_m=np.inf, far_limit_m=float(np.max(P[:, 2])))
