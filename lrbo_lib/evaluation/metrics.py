"""Registration metrics as the paper defines them (RMSE[R], RMSE[T], RRE, RTE, RE, OR).

All functions take (4, 4) float64 transforms ``T_est`` and ``T_gt`` of the same kind
(e.g. ``T_src_base``: model/base frame -> source frame). Angles in degrees, lengths in
metres unless the name says ``_mm``.

- **RMSE[R]**, **RMSE[T]**: root mean square of the element-wise differences of the
  rotation matrices (9 elements) and of the translations (3 elements, metres).
- **RRE**: geodesic rotation error, arccos((trace(R_est^T R_gt) - 1) / 2), degrees.
- **RTE**: Euclidean distance between the translations, metres.
- **RE**: Euclidean norm of the difference of the Euler-angle vectors (β, α, γ) in
  degrees, each difference wrapped to (-180°, 180°]. The paper's printed γ formula repeats
  R21; the standard Z-Y-X form γ = atan2(R32, R33) is used here.
- **OR**: overlap ratio. Both clouds are voxel filtered (``voxel_m``, paper: 0.015 m);
  a source point is matched when its nearest reference point is closer than
  τ = 1.5 × the reference's mean nearest-neighbour spacing; OR = N_matched / N_ref.
  (Paper: ground-truth OR ≈ 0.42 at 0.015 m voxels on its real scans.)
- **Success**: RRE < 5° and RTE < 5 cm (``"loose"``); strict: RRE < 1° and RTE < 5 mm.
"""

from __future__ import annotations

import numpy as np

from ..pointcloud import voxel_down
from ..transforms import check_transform, rotation_error_deg, transform_points

__all__ = ["rmse_rotation", "rmse_translation", "rre_deg", "rte_m", "euler_zyx_deg",
           "re_deg", "overlap_ratio", "registration_metrics", "SUCCESS_LOOSE",
           "SUCCESS_STRICT", "is_success"]

#: (max RRE degrees, max RTE metres)
SUCCESS_LOOSE = (5.0, 0.05)
SUCCESS_STRICT = (1.0, 0.005)


def _pair(T_est, T_gt):
    return (check_transform(T_est, "T_est"), check_transform(T_gt, "T_gt"))


def rmse_rotation(T_est, T_gt) -> float:
    a, b = _pair(T_est, T_gt)
    return float(np.sqrt(np.mean((a[:3, :3] - b[:3, :3]) ** 2)))


def rmse_translation(T_est, T_gt) -> float:
    a, b = _pair(T_est, T_gt)
    return float(np.sqrt(np.mean((a[:3, 3] - b[:3, 3]) ** 2)))


def rre_deg(T_est, T_gt) -> float:
    a, b = _pair(T_est, T_gt)
    return float(rotation_error_deg(a, b))


def rte_m(T_est, T_gt) -> float:
    a, b = _pair(T_est, T_gt)
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


def euler_zyx_deg(R) -> np.ndarray:
    """(β, α, γ) in degrees: β = pitch about y, α = yaw about z, γ = roll about x."""
    R = np.asarray(R, dtype=np.float64)
    beta = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    alpha = np.arctan2(R[1, 0], R[0, 0])
    gamma = np.arctan2(R[2, 1], R[2, 2])
    return np.degrees([beta, alpha, gamma])


def re_deg(T_est, T_gt) -> float:
    a, b = _pair(T_est, T_gt)
    d = euler_zyx_deg(a[:3, :3]) - euler_zyx_deg(b[:3, :3])
    d = (d + 180.0) % 360.0 - 180.0
    return float(np.linalg.norm(d))


def overlap_ratio(source_points, reference_points, T_src_ref, *, voxel_m: float = 0.015,
                  tau_factor: float = 1.5) -> float:
    """OR of ``source_points`` (source frame) aligned by ``T_src_ref`` to the reference."""
    from scipy.spatial import cKDTree

    T = check_transform(T_src_ref, "T_src_ref")
    S = np.asarray(source_points, dtype=np.float64)
    Q = np.asarray(reference_points, dtype=np.float64)
    if S.ndim != 2 or S.shape[1] != 3 or Q.ndim != 2 or Q.shape[1] != 3:
        raise ValueError(f"points must be (N, 3); got {S.shape} and {Q.shape}")
    if len(S) == 0 or len(Q) < 2:
        return 0.0
    Ti = np.linalg.inv(T)
    S = transform_points(Ti, S)
    if voxel_m:
        S, _ = voxel_down(S, voxel_m)
        Q, _ = voxel_down(Q, voxel_m)
    tree = cKDTree(Q)
    spacing = float(np.mean(tree.query(Q, k=2)[0][:, 1]))
    d, _ = tree.query(S, distance_upper_bound=tau_factor * spacing)
    return float(np.sum(np.isfinite(d)) / len(Q))


def is_success(rre: float, rte: float, strict: bool = False) -> bool:
    r, t = SUCCESS_STRICT if strict else SUCCESS_LOOSE
    return bool(np.isfinite(rre) and rre < r and rte < t)


def registration_metrics(T_est, T_gt, source_points=None, reference_points=None,
                         **or_kwargs) -> dict:
    """All metrics of one pair; OR only when both point sets are given.

    A non-finite ``T_est`` (a failed method) gives NaN errors and no success.
    """
    T_gt = check_transform(T_gt, "T_gt")
    T_est = np.asarray(T_est, dtype=np.float64)
    if T_est.shape != (4, 4) or not np.all(np.isfinite(T_est)):
        nan = float("nan")
        out = {"rmse_r": nan, "rmse_t": nan, "rre_deg": nan, "rte_m": nan, "re_deg": nan,
               "success": False, "success_strict": False}
        if source_points is not None and reference_points is not None:
            out["or"] = nan
        return out
    rre, rte = rre_deg(T_est, T_gt), rte_m(T_est, T_gt)
    out = {"rmse_r": rmse_rotation(T_est, T_gt), "rmse_t": rmse_translation(T_est, T_gt),
           "rre_deg": rre, "rte_m": rte, "re_deg": re_deg(T_est, T_gt),
           "success": is_success(rre, rte), "success_strict": is_success(rre, rte, True)}
    if source_points is not None and reference_points is not None:
        out["or"] = overlap_ratio(source_points, reference_points, T_est, **or_kwargs)
    return out
