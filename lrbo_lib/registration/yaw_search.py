"""Axis-constrained yaw search (lrbo's default registration).

The detector gives the support-plane normal and the base axis foot, which fix five of
the six degrees of freedom up to a few millimetres. The sixth, the yaw about the
near-symmetric base axis, is searched exhaustively (every 12 degrees) with a cheap
truncated-distance score; the best few hypotheses are refined by point-to-plane ICP and
compared. The shoulder and upper arm break the cylinder's symmetry; when the runner-up
yaw scores almost as well the caller flags the answer (``yaw_margin``).
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from ..pointcloud import axis_frame, downsample_with_normals, kdtree, voxel_down
from ..transforms import (
    make_transform,
    rotation_error_deg,
    rotation_z,
    transform_points,
)
from .icp import refine_icp
from .result import RegistrationResult, alignment_quality

__all__ = ["register_yaw_search", "prepare_yaw_model", "YawModel"]


class YawModel(NamedTuple):
    """The model voxel-filtered for :func:`register_yaw_search`, with its KD-trees."""

    coarse: np.ndarray
    coarse_normals: np.ndarray
    fine: np.ndarray
    fine_normals: np.ndarray
    coarse_tree: cKDTree
    fine_tree: cKDTree


def prepare_yaw_model(model_base, normals_base, coarse_voxel_m: float = 0.02,
                      icp_voxel_m: float = 0.005) -> YawModel:
    """The model voxel-filtered at both voxel sizes of :func:`register_yaw_search`, with
    KD-trees, to reuse across calls on the same model."""
    mc, nc = downsample_with_normals(model_base, normals_base, coarse_voxel_m)
    mf, nf = downsample_with_normals(model_base, normals_base, icp_voxel_m)
    return YawModel(mc, nc, mf, nf, kdtree(mc), kdtree(mf))


def _coverage_scores(coarse_cam, poses, mc, nc, tree_c, tol):
    """fitness x coverage (:func:`coverage_score`) of every pose (R, centre) of the base in
    the camera frame, with one KD-tree query per direction for all of them (the same
    numbers as one call per pose, without its per-call overhead)."""
    if not len(coarse_cam):
        return np.zeros(len(poses))
    srcs, models, facing_n = [], [], []
    for R, centre in poses:
        srcs.append((coarse_cam - centre) @ R)  # the scan in the base frame
        facing = np.einsum("ij,ij->i", nc, -(centre @ R) - mc) > 0  # camera at -R^T c
        models.append(transform_points(make_transform(R, centre), mc[facing]))
        facing_n.append(int(facing.sum()))
    d1, _ = tree_c.query(np.vstack(srcs), distance_upper_bound=tol)
    fit = np.isfinite(d1).reshape(len(poses), len(coarse_cam)).mean(axis=1)
    n_facing = np.array(facing_n)
    hit = np.zeros(len(poses))
    if n_facing.sum():
        d2, _ = kdtree(coarse_cam).query(np.vstack(models), distance_upper_bound=tol)
        counts = np.bincount(np.repeat(np.arange(len(poses)), n_facing),
                             weights=np.isfinite(d2), minlength=len(poses))
        np.divide(counts, n_facing, out=hit, where=n_facing > 0)
    return fit * hit


def register_yaw_search(candidates, model_base, normals_base, *,
                        yaw_step_deg: float = 12.0, n_refine: int = 4,
                        coarse_voxel_m: float = 0.02, icp_voxel_m: float = 0.005,
                        inlier_m: float = 0.005, prepared=None,
                        refine_schedule=((0.03, 8), (0.012, 8), (0.006, 6)),
                        refine_max_points: int = 1200) -> RegistrationResult:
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
    ``n_refine`` distinct hypotheses are refined by ICP (``refine_schedule`` on at most
    ``refine_max_points`` scan points) and re-scored at ``inlier_m``.
    ``extra["candidate"]`` in the result says which candidate won. ``prepared``: the
    model already voxel-filtered, a :class:`YawModel` from :func:`prepare_yaw_model` (then
    the voxel sizes here are not used).
    """
    t0 = time.perf_counter()
    mc, nc, mf, nf, tree_c, tree_f = prepared or prepare_yaw_model(
        model_base, normals_base, coarse_voxel_m, icp_voxel_m)
    yaws = np.radians(np.arange(0.0, 360.0, yaw_step_deg))
    pool = []  # (score, candidate index, yaw)
    frames = [axis_frame(c[2]) for c in candidates]  # the plane frame of each candidate

    def pose(k, yaw):
        P, centre, normal, *off = candidates[k]
        R = frames[k] @ rotation_z(yaw)[:3, :3]
        return R, (np.asarray(centre) - R @ off[0]) if off else np.asarray(centre)

    for k, cand in enumerate(candidates):
        coarse, _ = voxel_down(np.asarray(cand[0], dtype=np.float64), coarse_voxel_m)
        poses = [pose(k, yaw) for yaw in yaws]
        scores = _coverage_scores(coarse, poses, mc, nc, tree_c, 0.015)
        pool.extend((sc, k, yaw) for sc, yaw in zip(scores, yaws))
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
        # hypotheses are only ranked here (the caller refines the winner): 0.1 mm is enough
        T = refine_icp(fine, mf, nf, T0, schedule=refine_schedule, tree=tree_f,
                       max_points=refine_max_points, tol=1e-4).T_cam_base
        # fitness x coverage at inlier_m (the same numbers as coverage_score), with the
        # inlier RMSE of the hypothesis that wins, without a second pass over it
        q = alignment_quality(fine, mf, nf, T, inlier_m=inlier_m, tree=tree_f)
        hyps.append((q["fitness"] * q["overlap"], T, q["fitness"], q["overlap"], k, q))
    hyps.sort(key=lambda h: -h[0])
    best, T, fit, cov, kbest, q = hyps[0]
    margin = 1.0
    for sc, T2, *_ in hyps[1:]:
        if rotation_error_deg(T, T2) > 5.0 or np.linalg.norm(T[:3, 3] - T2[:3, 3]) > 0.02:
            margin = 1.0 - sc / max(best, 1e-9)
            break
    ok, reason = True, ""
    if best <= 0.0:
        ok, reason = False, "yaw search: no hypothesis explains any scan point"
    return RegistrationResult(T, fit, cov, q["inlier_rmse_m"], q["n_inliers"], ok, reason,
                              margin, "yaw-search", time.perf_counter() - t0,
                              [(float(h[0]), h[1]) for h in hyps], kbest)
