"""Registration of a base ROI to the posed reference model, giving T_cam_base.

Methods
-------
``yaw-search`` (default)
    The detector gives the support-plane normal and the base axis foot, which fix
    five of the six degrees of freedom up to a few millimetres. The sixth, the yaw
    about the near-symmetric base axis, is searched exhaustively (every 12 degrees)
    with a cheap truncated-distance score; the best few hypotheses are refined by
    point-to-plane ICP (robust Tukey kernel, coarse to fine) and compared. The
    shoulder and upper arm break the cylinder's symmetry. ICP is lrbo's own
    Gauss-Newton point-to-plane ICP with a Tukey kernel on a KD-tree built once; when the runner-up yaw
    scores almost as well the result is flagged ``ambiguous yaw``.
``fpfh-ransac``
    The plain Open3D baseline: FPFH features, RANSAC on feature matches, then the
    same ICP refinement (lrbo's own point-to-plane ICP, below). It needs no plane or axis.
``icp``
    ICP alone from a given initial guess.

All clouds are (N, 3) float64 arrays in metres; the model is in the base frame, the
ROI in the camera frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from .transforms import invert_transform, make_transform, rotation_error_deg

__all__ = ["RegistrationResult", "register_yaw_search", "downsample_model", "register_fpfh_ransac", "register_fgr_fpfh",
           "register_icp_centroid", "refine_icp",
           "support_plane_points", "support_plane_model",
           "alignment_quality"]


@dataclass
class RegistrationResult:
    """Outcome of one registration.

    T_cam_base : (4, 4) maps base-frame points into the camera frame
    fitness : fraction of ROI points within ``inlier_m`` of the model
    overlap : fraction of camera-facing model points matched by a scan point
    inlier_rmse_m : RMS distance of the inliers, metres
    yaw_margin : 1 - (runner-up score / best score) over distinct yaw hypotheses
    ok, reason : False with the reason when the method itself distrusts the answer
        (the learned matcher: fitness below its ``min_fitness``)
    """

    T_cam_base: np.ndarray
    fitness: float
    overlap: float
    inlier_rmse_m: float
    n_inliers: int
    yaw_margin: float = 1.0
    method: str = ""
    time_s: float = 0.0
    hypotheses: list = field(default_factory=list)
    candidate: int = 0
    ok: bool = True
    reason: str = ""


def _o3d_cloud(points, normals=None):
    from ._o3d import o3d as _load_o3d
    o3d = _load_o3d()

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, float))
    return pc


def refine_icp(points_roi_cam, model_base, normals_base, T_cam_base_init, *,
               schedule=((0.02, 20), (0.008, 20), (0.004, 30)),
               tree: cKDTree | None = None, max_points: int = 3000) -> np.ndarray:
    """Coarse-to-fine point-to-plane ICP with a Tukey kernel. Returns T_cam_base.

    ``schedule`` lists (max correspondence distance in metres, iterations); the Tukey
    width equals the distance of each stage. Pass a prebuilt ``tree`` of
    ``model_base`` to reuse it across calls. At most ``max_points`` scan points are
    used (an even stride over the input).
    """
    src = np.asarray(points_roi_cam, dtype=np.float64)
    if len(src) > max_points:  # deterministic stride subsample
        src = src[:: int(np.ceil(len(src) / max_points))]
    tree = tree or cKDTree(model_base)
    T = invert_transform(T_cam_base_init)  # T_base_cam, estimated directly
    for dist, iters in schedule:
        for _ in range(iters):
            p = src @ T[:3, :3].T + T[:3, 3]
            d, j = tree.query(p, distance_upper_bound=dist)
            ok = np.isfinite(d)
            if ok.sum() < 6:
                break
            p, q, n = p[ok], model_base[j[ok]], normals_base[j[ok]]
            r = np.einsum("ij,ij->i", p - q, n)
            w = (1.0 - np.minimum((r / dist) ** 2, 1.0)) ** 2  # Tukey biweight
            J = np.hstack([np.cross(p, n), n])
            H = (J * w[:, None]).T @ J + 1e-9 * np.eye(6)
            x = -np.linalg.solve(H, (J * w[:, None]).T @ r)
            dT = make_transform(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:])
            T = dT @ T
            if np.linalg.norm(x) < 1e-6:  # 1 um / 1 urad
                break
    return invert_transform(T)


def support_plane_points(points_cam, planes_cam, T_cam_base, *, radius_m=(0.10, 0.35),
                         tol_m: float = 0.015, max_tilt_deg: float = 3.0,
                         max_offset_m: float = 0.01):
    """Scan points on the surface the base stands on, in an annulus around the base axis.

    A detected plane (``[n, d]``, camera frame, n.p + d = 0) is used only if it *is* the
    base's mounting surface under the current estimate ``T_cam_base``: its normal within
    ``max_tilt_deg`` of the base z axis and the base origin within ``max_offset_m`` of it.
    Returns (index into ``points_cam`` (K,), plane (4,)) or (empty, None).
    """
    P = np.asarray(points_cam, dtype=np.float64)
    z_axis, origin = T_cam_base[:3, 2], T_cam_base[:3, 3]
    for pl in planes_cam:
        n, d = np.asarray(pl[:3], dtype=np.float64), float(pl[3])
        if abs(n @ z_axis) < np.cos(np.radians(max_tilt_deg)) or abs(n @ origin + d) > max_offset_m:
            continue
        rel = P - origin
        h = rel @ z_axis
        r = np.linalg.norm(rel - h[:, None] * z_axis, axis=1)
        idx = np.flatnonzero((np.abs(P @ n + d) < tol_m) & (r > radius_m[0]) & (r < radius_m[1]))
        return idx, np.concatenate([n, [d]])
    return np.zeros(0, dtype=np.int64), None


def support_plane_model(radius_m=(0.10, 0.35), spacing_m: float = 0.005):
    """Grid points (base frame, z = 0) of the mounting surface annulus and their normals (+z)."""
    g = np.arange(-radius_m[1], radius_m[1] + spacing_m / 2, spacing_m)
    x, y = np.meshgrid(g, g)
    r = np.hypot(x, y)
    m = (r >= radius_m[0] - 0.02) & (r <= radius_m[1] + 0.02)
    pts = np.column_stack([x[m], y[m], np.zeros(m.sum())])
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1))


def alignment_quality(points_roi_cam, model_base, normals_base, T_cam_base, *,
                      inlier_m: float = 0.005, tree: cKDTree | None = None) -> dict:
    """Fitness, inlier RMSE and overlap of an alignment (see RegistrationResult)."""
    T_base_cam = invert_transform(T_cam_base)
    src = points_roi_cam @ T_base_cam[:3, :3].T + T_base_cam[:3, 3]
    tree = tree or cKDTree(model_base)
    d, _ = tree.query(src, distance_upper_bound=inlier_m)
    inl = np.isfinite(d)
    cam_base = T_base_cam[:3, 3]
    facing = np.einsum("ij,ij->i", normals_base, cam_base - model_base) > 0
    if facing.any():
        dm, _ = cKDTree(src).query(model_base[facing], distance_upper_bound=inlier_m)
        overlap = float(np.mean(np.isfinite(dm)))
    else:
        overlap = 0.0
    return {"fitness": float(inl.mean()) if len(src) else 0.0,
            "inlier_rmse_m": float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else np.inf,
            "n_inliers": int(inl.sum()), "overlap": overlap}


def _axis_frame(normal):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    x = np.cross([0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0, 0], n)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(n, x), n], 1)


def downsample_model(model_base, normals_base, voxel_m: float):
    """Voxel-filter a model cloud together with its normals."""
    from .detection import voxel_down

    _, idx = voxel_down(model_base, voxel_m)
    return model_base[idx], normals_base[idx]


def _coverage_score(src_base, model_c, normals_c, cam_base, tree_model, tol,
                    tree_src=None, T_cam_base=None):
    """fitness x coverage: both directions must agree, so clutter and gaps both cost.

    ``tree_src`` (a KD-tree of the scan in the camera frame) with ``T_cam_base`` avoids
    rebuilding a tree of the transformed scan for every hypothesis.
    """
    d1, _ = tree_model.query(src_base, distance_upper_bound=tol)
    fit = float(np.mean(np.isfinite(d1)))
    facing = np.einsum("ij,ij->i", normals_c, cam_base - model_c) > 0
    if not facing.any():
        return 0.0, fit, 0.0
    if tree_src is None:
        d2, _ = cKDTree(src_base).query(model_c[facing], distance_upper_bound=tol)
    else:
        m = model_c[facing] @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
        d2, _ = tree_src.query(m, distance_upper_bound=tol)
    cov = float(np.mean(np.isfinite(d2)))
    return fit * cov, fit, cov


def register_yaw_search(candidates, model_base, normals_base, *,
                        yaw_step_deg: float = 12.0, n_refine: int = 4,
                        coarse_voxel_m: float = 0.02, icp_voxel_m: float = 0.005,
                        inlier_m: float = 0.005) -> RegistrationResult:
    """Axis-constrained global search over (candidate, yaw), then ICP on the best few.

    Parameters
    ----------
    candidates : list of (points_roi_cam (M, 3), centre_cam (3,), normal_cam (3,)[, offset_base (3,)])
        Base hypotheses from the detector: ROI points, base-axis foot on the support
        plane and the plane normal, all in the camera frame (metres). With
        ``offset_base`` the detected circle is taken to be a model part at that
        horizontal offset from the base axis (in the base frame, e.g. the shoulder-lift
        housing), so the base foot moves with the yaw: centre - R(yaw) @ offset.
    model_base, normals_base : (K, 3) reference model and its normals, base frame.

    Every yaw of every candidate is scored by fitness x coverage at 1.5 cm; the best
    ``n_refine`` distinct hypotheses are refined by ICP and re-scored at ``inlier_m``.
    ``extra["candidate"]`` in the result says which candidate won.
    """
    from .detection import voxel_down

    t0 = time.perf_counter()
    mc, nc = downsample_model(model_base, normals_base, coarse_voxel_m)
    mf, nf = downsample_model(model_base, normals_base, icp_voxel_m)
    tree_c, tree_f = cKDTree(mc), cKDTree(mf)
    yaws = np.radians(np.arange(0.0, 360.0, yaw_step_deg))
    pool = []  # (score, candidate index, yaw)
    def pose(k, yaw):
        P, centre, normal, *off = candidates[k]
        c, s = np.cos(yaw), np.sin(yaw)
        R = _axis_frame(normal) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return R, (np.asarray(centre) - R @ off[0]) if off else np.asarray(centre)

    for k, cand in enumerate(candidates):
        coarse, _ = voxel_down(np.asarray(cand[0], dtype=np.float64), coarse_voxel_m)
        tree_s = cKDTree(coarse)
        for yaw in yaws:
            R, centre = pose(k, yaw)
            src = (coarse - centre) @ R  # into the base frame
            sc = _coverage_score(src, mc, nc, -(centre @ R), tree_c, 0.015, tree_s,
                                 make_transform(R, centre))[0]
            pool.append((sc, k, yaw))
    pool.sort(key=lambda p: -p[0])
    picked = []
    for sc, k, yaw in pool:  # non-maximum suppression over yaw, per candidate
        if all(k != k2 or abs((yaw - y2 + np.pi) % (2 * np.pi) - np.pi) > np.radians(25)
               for _, k2, y2 in picked):
            picked.append((sc, k, yaw))
        if len(picked) == n_refine:
            break
    hyps = []
    fines = {}
    for _, k, yaw in picked:
        if k not in fines:
            fines[k] = voxel_down(np.asarray(candidates[k][0], dtype=np.float64),
                                  icp_voxel_m)[0]
        fine = fines[k]
        T0 = make_transform(*pose(k, yaw))
        T = refine_icp(fine, mf, nf, T0, schedule=((0.03, 10), (0.012, 10), (0.006, 8)),
                       tree=tree_f, max_points=1500)
        Tbc = invert_transform(T)
        src = fine @ Tbc[:3, :3].T + Tbc[:3, 3]
        sc, fit, cov = _coverage_score(src, mf, nf, Tbc[:3, 3], tree_f, inlier_m)
        hyps.append((sc, T, fit, cov, k))
    hyps.sort(key=lambda h: -h[0])
    best, T, fit, cov, kbest = hyps[0]
    margin = 1.0
    for sc, T2, *_ in hyps[1:]:
        if rotation_error_deg(T, T2) > 5.0 or np.linalg.norm(T[:3, 3] - T2[:3, 3]) > 0.02:
            margin = 1.0 - sc / max(best, 1e-9)
            break
    q = alignment_quality(fines[kbest], mf, nf, T, inlier_m=inlier_m, tree=tree_f)
    res = RegistrationResult(T, fit, cov, q["inlier_rmse_m"], q["n_inliers"], margin,
                             "yaw-search", time.perf_counter() - t0,
                             [(float(h[0]), h[1]) for h in hyps])
    res.candidate = kbest
    return res


def _fpfh_inputs(points_src, model_base, normals_base, voxel_m):
    from ._o3d import o3d as _load_o3d
    o3d = _load_o3d()

    reg = o3d.pipelines.registration
    src = _o3d_cloud(points_src).voxel_down_sample(voxel_m)
    tgt = _o3d_cloud(model_base, normals_base).voxel_down_sample(voxel_m)
    src.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel_m, max_nn=30))
    src.orient_normals_towards_camera_location(np.zeros(3))
    feat = [reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(
        radius=5 * voxel_m, max_nn=100)) for pc in (src, tgt)]
    return o3d, reg, src, tgt, feat


def _finish(points_src, model_base, normals_base, T, refine, inlier_m, method, t0):
    from .detection import voxel_down

    fine, _ = voxel_down(np.asarray(points_src, dtype=np.float64), 0.003)
    if refine:
        T = refine_icp(fine, model_base, normals_base, T)
    q = alignment_quality(fine, model_base, normals_base, T, inlier_m=inlier_m)
    return RegistrationResult(T, q["fitness"], q["overlap"], q["inlier_rmse_m"], q["n_inliers"],
                              float("nan"), method + ("+icp" if refine else ""),
                              time.perf_counter() - t0)


def register_fpfh_ransac(points_roi_cam, model_base, normals_base, *, voxel_m: float = 0.01,
                         seed: int = 0, refine: bool = True,
                         inlier_m: float = 0.005) -> RegistrationResult:
    """Plain Open3D FPFH + RANSAC (+ the same ICP refinement) baseline."""
    t0 = time.perf_counter()
    o3d, reg, src, tgt, feat = _fpfh_inputs(points_roi_cam, model_base, normals_base, voxel_m)
    o3d.utility.random.seed(seed)
    r = reg.registration_ransac_based_on_feature_matching(
        src, tgt, feat[0], feat[1], True, 1.5 * voxel_m,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel_m)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    T = invert_transform(np.asarray(r.transformation))
    res = _finish(points_roi_cam, model_base, normals_base, T, refine, inlier_m, "fpfh-ransac",
                  t0)
    res.method = "fpfh-ransac"
    return res


def register_fgr_fpfh(points_src, model_base, normals_base, *, voxel_m: float = 0.01,
                      refine: bool = False, inlier_m: float = 0.005) -> RegistrationResult:
    """Open3D Fast Global Registration on FPFH matches (optionally + lrbo's ICP)."""
    t0 = time.perf_counter()
    o3d, reg, src, tgt, feat = _fpfh_inputs(points_src, model_base, normals_base, voxel_m)
    r = reg.registration_fgr_based_on_feature_matching(
        src, tgt, feat[0], feat[1],
        reg.FastGlobalRegistrationOption(maximum_correspondence_distance=1.5 * voxel_m))
    T = invert_transform(np.asarray(r.transformation))
    return _finish(points_src, model_base, normals_base, T, refine, inlier_m, "fgr-fpfh", t0)


def register_icp_centroid(points_src, model_base, normals_base, *,
                          inlier_m: float = 0.005) -> RegistrationResult:
    """Plain point-to-plane ICP from an identity rotation with the centroids aligned.

    The local-method baseline: it has no global search, so it fails whenever the true
    rotation is far from identity.
    """
    t0 = time.perf_counter()
    P = np.asarray(points_src, dtype=np.float64)
    T = make_transform(None, P.mean(0) - np.asarray(model_base).mean(0))
    return _finish(P, model_base, normals_base, T, True, inlier_m, "icp", t0)


def _pair_learned(P, M, N, origin):
    from .learned_registration import register_learned

    return register_learned(P, M, N, sensor_origin=origin)


#: Registration methods for isolated scan/model pairs (the registration dataset):
#: name -> callable(points_src, model_base, normals_base, sensor_origin) -> RegistrationResult
PAIR_METHODS = {
    "icp": lambda P, M, N, o: register_icp_centroid(P, M, N),
    "fgr-fpfh": lambda P, M, N, o: register_fgr_fpfh(P, M, N, refine=False),
    "fgr-fpfh+icp": lambda P, M, N, o: register_fgr_fpfh(P, M, N, refine=True),
    "fpfh-ransac+icp": lambda P, M, N, o: register_fpfh_ransac(P, M, N, refine=True),
    "learned+icp": _pair_learned,
}
