"""Classical registration baselines (Open3D FPFH features), for comparison.

* ``fpfh-ransac``: FPFH features, RANSAC on feature matches, then lrbo's ICP;
* ``fgr-fpfh``: Open3D Fast Global Registration on FPFH matches (optionally + ICP);
* ``icp``: plain point-to-plane ICP from the centroids (no global search).

They need no plane or axis. Each result sets ``ok``/``reason``: an ICP stage that runs
out of correspondences, or a fitness below ``min_fitness``
(:data:`lrbo_lib.registration.result.MIN_PAIR_FITNESS`), is a failure.
"""

from __future__ import annotations

import time

import numpy as np

from ..pointcloud import o3d as open3d
from ..pointcloud import o3d_cloud, voxel_down
from ..transforms import invert_transform, make_transform
from .icp import refine_icp
from .result import MIN_PAIR_FITNESS, RegistrationResult, alignment_quality, judge_fitness

__all__ = ["register_fpfh_ransac", "register_fgr_fpfh", "register_icp_centroid"]


def _fpfh_inputs(points_src, model_base, normals_base, voxel_m):
    o3d = open3d()
    reg = o3d.pipelines.registration
    src = o3d_cloud(points_src).voxel_down_sample(voxel_m)
    tgt = o3d_cloud(model_base, normals_base).voxel_down_sample(voxel_m)
    src.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel_m, max_nn=30))
    src.orient_normals_towards_camera_location(np.zeros(3))
    feat = [reg.compute_fpfh_feature(pc, o3d.geometry.KDTreeSearchParamHybrid(
        radius=5 * voxel_m, max_nn=100)) for pc in (src, tgt)]
    return o3d, reg, src, tgt, feat


def _finish(points_src, model_base, normals_base, T, refine, inlier_m, method, t0,
            min_fitness=MIN_PAIR_FITNESS):
    """Optional ICP, the alignment measures, and the verdict (ICP failure or low fitness)."""
    fine, _ = voxel_down(np.asarray(points_src, dtype=np.float64), 0.003)
    icp_reason = ""
    if refine:
        icp = refine_icp(fine, model_base, normals_base, T)
        T, icp_reason = icp.T_cam_base, icp.reason
    q = alignment_quality(fine, model_base, normals_base, T, inlier_m=inlier_m)
    ok, reason = judge_fitness(q["fitness"], min_fitness)
    if icp_reason:
        ok, reason = False, "; ".join(r for r in (icp_reason, reason) if r)
    return RegistrationResult(T, q["fitness"], q["overlap"], q["inlier_rmse_m"], q["n_inliers"],
                              ok, reason, float("nan"), method + ("+icp" if refine else ""),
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
    return _finish(points_roi_cam, model_base, normals_base, T, refine, inlier_m, "fpfh-ransac",
                   t0)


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
    if len(P) == 0:
        raise ValueError("register_icp_centroid: the scan has no points")
    T = make_transform(None, P.mean(0) - np.asarray(model_base).mean(0))
    res = _finish(P, model_base, normals_base, T, True, inlier_m, "icp", t0)
    res.method = "icp"  # the method is ICP itself, not "icp" + a refining ICP
    return res
