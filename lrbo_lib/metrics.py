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

from .transforms import check_transform, rotation_error_deg

__all__ = ["rmse_rotation", "rmse_translation", "rre_deg", "rte_m", "euler_zyx_deg",
           "re_deg", "overlap_ratio", "registration_metrics", "SUCCESS_LOOSE",
           "SUCCESS_STRICT", "is_success", "evaluate_registration", "summarise_registration",
           "evaluate_detection", "summarise_detection", "VISIBLE_BASE_POINTS"]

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

    from .detection import voxel_down

    T = check_transform(T_src_ref, "T_src_ref")
    S = np.asarray(source_points, dtype=np.float64)
    Q = np.asarray(reference_points, dtype=np.float64)
    if S.ndim != 2 or S.shape[1] != 3 or Q.ndim != 2 or Q.shape[1] != 3:
        raise ValueError(f"points must be (N, 3); got {S.shape} and {Q.shape}")
    if len(S) == 0 or len(Q) < 2:
        return 0.0
    Ti = np.linalg.inv(T)
    S = S @ Ti[:3, :3].T + Ti[:3, 3]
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


def evaluate_registration(split, methods=None, *, max_pairs: int = 0, progress=None):
    """Run pair-registration methods on a dataset split; one row per (method, pair).

    Parameters
    ----------
    split : :class:`lrbo_lib.datasets.RegistrationSplit`
    methods : iterable of names in :data:`lrbo_lib.registration.PAIR_METHODS` (default all)
    max_pairs : evenly spread subset of the split (0: all pairs)
    progress : optional ``tqdm``-like callable

    Returns a pandas DataFrame with the metrics, SPS/TPS, time_s, and the estimate.
    """
    import time

    import pandas as pd

    from .registration import PAIR_METHODS

    names = list(methods or PAIR_METHODS)
    unknown = [n for n in names if n not in PAIR_METHODS]
    if unknown:
        raise ValueError(f"unknown methods {unknown}; choose from {list(PAIR_METHODS)}")
    idx = np.arange(len(split))
    if max_pairs and max_pairs < len(idx):
        idx = np.unique(np.linspace(0, len(idx) - 1, max_pairs).astype(int))
    M, N = split.reference_points, split.reference_normals
    rows = []
    for name in names:
        it = progress(idx, total=len(idx), desc=name) if progress else idx
        for i in it:
            pair = split[int(i)]
            t0 = time.perf_counter()
            res = PAIR_METHODS[name](pair.source_points, M, N, pair.sensor_origin)
            dt = time.perf_counter() - t0
            m = registration_metrics(res.T_cam_base, pair.T_src_base, pair.source_points, M)
            rows.append({"method": name, "pair": int(i), **m, "sps": len(pair.source_points),
                         "tps": len(M), "time_s": dt, "T_est": res.T_cam_base})
    return pd.DataFrame(rows)


def summarise_registration(rows):
    """The paper's registration table (means) plus medians and success rates, per method."""
    g = rows.groupby("method", sort=False)
    table = g[["rmse_r", "rmse_t", "rre_deg", "rte_m", "re_deg", "or", "sps", "tps",
               "time_s"]].mean()
    table.columns = ["RMSE[R]", "RMSE[T]", "RRE (deg)", "RTE (m)", "RE (deg)", "OR",
                     "SPS", "TPS", "T (s)"]
    table["median RRE (deg)"] = g["rre_deg"].median()
    table["median RTE (mm)"] = 1000 * g["rte_m"].median()
    table["success (5 deg, 5 cm)"] = g["success"].mean()
    table["strict success (1 deg, 5 mm)"] = g["success_strict"].mean()
    table["N"] = g.size()
    return table


#: a detection scene "shows the base" when at least this many base/shoulder points were
#: rendered (the recall and IoU statistics are stated on these scenes)
VISIBLE_BASE_POINTS = 500


def evaluate_detection(scenes, detectors=("learned", "geometric"), *, progress=None):
    """Run base detectors on detection scenes; one row per (scene, detector), a DataFrame.

    ``scenes``: a :class:`lrbo_lib.scenes.DetectionSplit` (or any sequence of
    :class:`~lrbo_lib.scenes.DetectionScene`). Columns: scene, kind, mode, has_robot,
    visible (>= VISIBLE_BASE_POINTS base points), detector, ok, score, iou (exact 3D IoU
    with the label box; 0 when nothing was detected), time_s, reason.
    """
    import pandas as pd

    from .boxes import box_iou_3d
    from .learned_detection import detect_base_learned, detect_box_geometric

    run = {"learned": lambda s: detect_base_learned(s.points_cam),
           "geometric": lambda s: detect_box_geometric(s.points_cam, s.joints_rad)}
    bad = [d for d in detectors if d not in run]
    if bad:
        raise ValueError(f"unknown detector(s) {bad}; choose from {list(run)}")
    rows = []
    for name in detectors:  # one pass per detector: neither runs in the other's wake
        it = progress(range(len(scenes)), total=len(scenes), desc=f"{name} detector") \
            if progress else range(len(scenes))
        for i in it:
            s = scenes[i]
            r = run[name](s)
            best = r.best
            iou = box_iou_3d(best.box, s.box) if (r.ok and s.box is not None) else 0.0
            rows.append({"scene": s.index, "kind": s.kind, "mode": s.mode,
                         "has_robot": s.has_robot,
                         "visible": bool(s.has_robot and s.n_base_points >= VISIBLE_BASE_POINTS),
                         "detector": name, "ok": bool(r.ok),
                         "score": float(best.score) if best is not None else 0.0,
                         "iou": float(iou), "time_s": float(r.time_s), "reason": r.reason})
    return pd.DataFrame(rows)


def summarise_detection(rows):
    """The paper's detection table per detector: score and 3D IoU (mean, SD, N) on scenes
    with a visible base, recall (IoU > 0.5), false detections on robot-free scenes, time."""
    import pandas as pd

    out = {}
    for name, g in rows.groupby("detector", sort=False):
        vis, empty = g[g["visible"]], g[~g["has_robot"]]
        out[name] = {"score mean": vis["score"].mean(), "score SD": vis["score"].std(ddof=0),
                     "IoU mean": vis["iou"].mean(), "IoU SD": vis["iou"].std(ddof=0),
                     "N": len(vis), "recall@0.5": (vis["iou"] > 0.5).mean(),
                     "N no robot": len(empty),
                     "false detections": (empty["ok"].mean() if len(empty) else float("nan")),
                     "median t (s)": g["time_s"].median()}
    return pd.DataFrame(out).T
