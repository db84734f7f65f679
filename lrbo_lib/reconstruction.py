"""Multi-view reconstruction in the robot base frame, and how sharp the fused cloud is.

Eye-in-hand views are fused with the calibration: ``points_base = T_base_flange_i @
T_flange_cam @ points_cam_i`` (:func:`fuse_views`). A wrong ``T_flange_cam`` moves each
view by a different amount (the error is turned by each flange pose), so planar surfaces
seen from several poses thicken. :func:`plane_thickness` measures that.

What the sharpness numbers can and cannot tell (think before trusting them)
---------------------------------------------------------------------------
* **Sensor noise floor.** The fused RMS to a plane includes each view's own depth noise
  (about 1 mm at 0.5 m, 4 mm at 1 m for the L215u-like camera), which no calibration
  removes. ``excess_mm = sqrt(rms^2 - floor^2)`` subtracts the floor (the mean of each
  view's RMS to its own plane), and ``view_offset_spread_mm`` (the RMS across views of
  each view's mean offset from the fused plane) measures the misalignment directly.
* **Only across views.** One view, or several views from the same flange orientation,
  fuse sharply under ANY translation error of the mount: the error is then the same
  rigid offset for every view. Sharpness needs views whose flange orientations differ.
* **Blind to a common offset.** A fused cloud can be sharp and still misplaced in the
  base frame; only a reference (the simulator's true wall planes,
  ``placement_error_mm`` in :mod:`lrbo_lib.sim.room`) shows that.
* Flying pixels at edges are trimmed (beyond 4 robust sigma of the residuals) before
  the RMS; the count left out is reported.
"""

from __future__ import annotations

import numpy as np

from .pointcloud import axis_frame
from .transforms import check_points, check_transform, transform_points

__all__ = ["fuse_views", "voxel_fuse", "fit_plane_lsq", "plane_thickness", "surface_sharpness"]


def fuse_views(points_cam_list, T_base_flange_list, T_flange_cam):
    """Map every eye-in-hand view into the base frame through the calibration.

    Parameters
    ----------
    points_cam_list : list of (N_i, 3) float64, metres, camera frame of view i
    T_base_flange_list : list of (4, 4), the flange pose of view i (forward kinematics)
    T_flange_cam : (4, 4), the calibration (eye-in-hand X)

    Returns
    -------
    points_base : (sum N_i, 3) float64, base frame; view_index : (sum N_i,) int
    """
    X = check_transform(T_flange_cam, "T_flange_cam")
    if len(points_cam_list) != len(T_base_flange_list):
        raise ValueError(f"{len(points_cam_list)} views but {len(T_base_flange_list)} "
                         "flange poses")
    if not points_cam_list:
        raise ValueError("fuse_views needs at least one view")
    out, idx = [], []
    for i, (P, A) in enumerate(zip(points_cam_list, T_base_flange_list)):
        P = check_points(P, f"points_cam_list[{i}]", min_points=0)
        A = check_transform(A, f"T_base_flange_list[{i}]")
        out.append(transform_points(A @ X, P))
        idx.append(np.full(len(P), i))
    return np.vstack(out), np.concatenate(idx)


def voxel_fuse(points_base, voxel_m: float = 0.005):
    """Voxel fusion: the centroid of the points in each occupied voxel, (K, 3).

    Averages the views' noise where they overlap; a misaligned view still doubles a
    surface when the misalignment exceeds the voxel.
    """
    P = check_points(points_base, "points_base")
    if voxel_m <= 0:
        raise ValueError(f"voxel_m must be positive, got {voxel_m}")
    ijk = np.floor(P / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(ijk, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inv, P)
    return sums / counts[:, None]


def fit_plane_lsq(points) -> tuple[np.ndarray, float]:
    """Least-squares plane of (N, 3) points: unit normal n (3,) and d, n . p + d = 0."""
    P = check_points(points, "points", min_points=3)
    c = P.mean(0)
    n = np.linalg.svd(P - c, full_matrices=False)[2][2]
    return n, float(-n @ c)


def _robust_fit(P, trim_sigma, iters=3):
    keep = np.ones(len(P), bool)
    for _ in range(iters):
        n, d = fit_plane_lsq(P[keep])
        r = P @ n + d
        mad = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep])))
        new = np.abs(r) < trim_sigma * max(mad, 1e-5)
        if new.sum() < 3 or np.array_equal(new, keep):
            break
        keep = new
    n, d = fit_plane_lsq(P[keep])
    return n, d, keep


def plane_thickness(points_base, view_index, *, trim_sigma: float = 4.0,
                    min_points_per_view: int = 200, denoise_cell_m: float = 0.01) -> dict:
    """Thickness of one planar surface in a fused cloud.

    Parameters
    ----------
    points_base : (N, 3) float64, metres: the surface's points from every view, fused
    view_index : (N,) int, the view each point came from
    trim_sigma : residuals beyond this many robust sigmas (1.4826 MAD) are flying pixels
    denoise_cell_m : cell of the per-view averaging behind ``rms_denoised_mm``

    Returns
    -------
    dict with ``rms_mm`` (fused RMS to the least-squares plane), ``floor_mm`` (each
    view's RMS to its own plane, point-weighted RMS over views: sensor noise),
    ``excess_mm`` (sqrt(rms^2 - floor^2), 0 if negative), ``rms_denoised_mm`` (the
    fused RMS of each view's residuals averaged in ``denoise_cell_m`` squares on the
    plane (cells of 3+ points), which averages a view's uncorrelated noise but never
    mixes two views), ``view_offset_spread_mm`` (RMS over views of each view's
    mean offset from the fused plane, point-weighted), ``normal_spread_deg`` (RMS angle
    of each view's own normal to the fused one), ``n_views``, ``n_points``,
    ``n_trimmed`` and ``plane`` ([n, d] of the fused fit). Views with fewer than
    ``min_points_per_view`` points are left out; ValueError when fewer than 2 remain.
    """
    P = check_points(points_base, "points_base", min_points=3)
    v = np.asarray(view_index).reshape(-1)
    if v.shape[0] != P.shape[0]:
        raise ValueError(f"view_index has {v.shape[0]} entries for {P.shape[0]} points")
    views, counts = np.unique(v, return_counts=True)
    views = views[counts >= min_points_per_view]
    if len(views) < 2:
        raise ValueError(f"plane_thickness needs the surface in at least 2 views with "
                         f"{min_points_per_view}+ points; got {len(views)}: a single view "
                         "cannot show a calibration error")
    sel = np.isin(v, views)
    P, v = P[sel], v[sel]
    n, d, keep = _robust_fit(P, trim_sigma)
    r = P @ n + d
    rms = float(np.sqrt(np.mean(r[keep] ** 2)))
    floors, offsets, weights, angles = [], [], [], []
    for k in views:
        m = keep & (v == k)
        if m.sum() < 3:
            continue
        nk, dk, kk = _robust_fit(P[m], trim_sigma)
        rk = P[m][kk] @ nk + dk
        floors.append(np.sqrt(np.mean(rk ** 2)))
        offsets.append(np.mean(r[m]))
        weights.append(m.sum())
        angles.append(np.degrees(np.arccos(min(1.0, abs(float(nk @ n))))))
    w = np.asarray(weights, float)
    floor = float(np.sqrt(np.sum(w * np.square(floors)) / w.sum()))
    # per-view averaging in square cells ON the plane: a 3D voxel grid would split a wall
    # lying on a voxel boundary by the sign of its noise and average nothing
    uv = (P @ axis_frame(n))[:, :2]
    cell_means, cell_w = [], []
    for k in views:
        m = keep & (v == k)
        ij = np.floor(uv[m] / denoise_cell_m).astype(np.int64)
        _, inv, cnt = np.unique(ij, axis=0, return_inverse=True, return_counts=True)
        sums = np.bincount(inv.reshape(-1), weights=r[m])
        good = cnt >= 3
        cell_means.append(sums[good] / cnt[good])
        cell_w.append(cnt[good])
    cm, cw = np.concatenate(cell_means), np.concatenate(cell_w).astype(float)
    rms_den = float(np.sqrt(np.sum(cw * cm ** 2) / cw.sum()))
    return {"rms_mm": 1e3 * rms, "floor_mm": 1e3 * floor,
            "excess_mm": 1e3 * float(np.sqrt(max(rms ** 2 - floor ** 2, 0.0))),
            "rms_denoised_mm": 1e3 * rms_den,
            "view_offset_spread_mm": 1e3 * float(np.sqrt(np.sum(w * np.square(offsets))
                                                         / w.sum())),
            "normal_spread_deg": float(np.sqrt(np.mean(np.square(angles)))),
            "n_views": len(floors), "n_points": int(keep.sum()),
            "n_trimmed": int((~keep).sum()), "plane": np.concatenate([n, [d]]).tolist()}


def surface_sharpness(points_base, view_index, surface_index, surfaces: dict, **kwargs) -> dict:
    """:func:`plane_thickness` of each named planar surface, and their point-weighted mean.

    surface_index : (N,) int, which surface each point belongs to (a segmentation made
    without the calibration, e.g. per-pixel labels or per-view plane fits)
    surfaces : {name: surface id}
    Returns ``{name: thickness dict, ..., "mean": {rms_mm, floor_mm, excess_mm,
    rms_denoised_mm, view_offset_spread_mm}}``.
    """
    P = check_points(points_base, "points_base")
    s = np.asarray(surface_index).reshape(-1)
    v = np.asarray(view_index).reshape(-1)
    out = {name: plane_thickness(P[s == sid], v[s == sid], **kwargs)
           for name, sid in surfaces.items()}
    w = np.array([out[k]["n_points"] for k in surfaces], float)
    out["mean"] = {key: float(np.sum(w * [out[k][key] for k in surfaces]) / w.sum())
                   for key in ("rms_mm", "floor_mm", "excess_mm", "rms_denoised_mm",
                               "view_offset_spread_mm")}
    return out
