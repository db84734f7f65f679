"""The registration result type and the alignment measures every method reports."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..pointcloud import kdtree
from ..transforms import invert_transform, transform_points

__all__ = ["RegistrationResult", "alignment_quality", "coverage_score", "judge_fitness",
           "MIN_PAIR_FITNESS"]

#: a registration whose share of scan points within 5 mm of the aligned model is below
#: this is reported as failed by the methods that have no stronger test of their own (on
#: the simulated registration test split correct alignments score about 0.95-1.0, wrong
#: ones 0.6 or less; see benchmarks/registration.py)
MIN_PAIR_FITNESS = 0.8


@dataclass
class RegistrationResult:
    """Outcome of one registration. Every method sets ``ok`` and ``reason``.

    T_cam_base : (4, 4) maps base-frame points into the camera (scan) frame
    fitness : fraction of ROI points within ``inlier_m`` of the model
    overlap : fraction of camera-facing model points matched by a scan point
    inlier_rmse_m : RMS distance of the inliers, metres
    n_inliers : scan points within ``inlier_m``
    ok, reason : False with the reason when the method itself distrusts the answer
    yaw_margin : yaw search only: 1 - (runner-up score / best score) over distinct yaws
    candidate : yaw search only: which detection candidate won
    """

    T_cam_base: np.ndarray
    fitness: float
    overlap: float
    inlier_rmse_m: float
    n_inliers: int
    ok: bool
    reason: str
    yaw_margin: float = float("nan")
    method: str = ""
    time_s: float = 0.0
    hypotheses: list = field(default_factory=list)
    candidate: int = 0


def judge_fitness(fitness: float, min_fitness: float = MIN_PAIR_FITNESS) -> tuple[bool, str]:
    """(ok, reason) of a fitness against ``min_fitness``."""
    if not np.isfinite(fitness) or fitness < min_fitness:
        return False, (f"low fitness {fitness:.2f} < {min_fitness} (share of scan points "
                       "within 5 mm of the model)")
    return True, ""


def alignment_quality(points_roi_cam, model_base, normals_base, T_cam_base, *,
                      inlier_m: float = 0.005, tree: cKDTree | None = None) -> dict:
    """Fitness, inlier RMSE and overlap of an alignment (see RegistrationResult)."""
    T_base_cam = invert_transform(T_cam_base)
    src = transform_points(T_base_cam, points_roi_cam)
    tree = tree or kdtree(model_base)
    d, _ = tree.query(src, distance_upper_bound=inlier_m)
    inl = np.isfinite(d)
    cam_base = T_base_cam[:3, 3]
    facing = np.einsum("ij,ij->i", normals_base, cam_base - model_base) > 0
    if facing.any() and len(src):
        dm, _ = kdtree(src).query(model_base[facing], distance_upper_bound=inlier_m)
        overlap = float(np.mean(np.isfinite(dm)))
    else:
        overlap = 0.0
    return {"fitness": float(inl.mean()) if len(src) else 0.0,
            "inlier_rmse_m": float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else np.inf,
            "n_inliers": int(inl.sum()), "overlap": overlap}


def coverage_score(src_base, model_c, normals_c, cam_base, tree_model, tol):
    """(fitness x coverage, fitness, coverage): both directions must agree, so clutter and
    gaps both cost.

    ``src_base``: scan points in the base frame; ``cam_base``: the camera centre there.
    (The yaw search scores many poses of one scan at once with its batched copy,
    ``registration.yaw_search._coverage_scores``, tested equal to this.)
    """
    d1, _ = tree_model.query(src_base, distance_upper_bound=tol)
    fit = float(np.mean(np.isfinite(d1)))
    facing = np.einsum("ij,ij->i", normals_c, cam_base - model_c) > 0
    if not facing.any():
        return 0.0, fit, 0.0
    d2, _ = kdtree(src_base).query(model_c[facing], distance_upper_bound=tol)
    cov = float(np.mean(np.isfinite(d2)))
    return fit * cov, fit, cov
