"""The depth-model step of a single-shot calibration (``depth_scale`` auto / fixed / given).

With ``fit_depth_offset`` the scale and offset are fitted together first; the offset is
kept only when it is significant (:func:`lrbo_lib.quality.offset_is_significant`),
otherwise the scale is refitted alone, which is 2-4x better conditioned at one range
(scale and offset trade off there). The pose covariance reported for the predicted-error
gate stays the two-parameter fit's (the conservative one, on which the gate was chosen).
"""

from __future__ import annotations

import numpy as np

from . import quality as gates
from .registration import apply_depth_model, refine_icp_depth

__all__ = ["correct_depth"]


def correct_depth(fit, table, ref, cfg):
    """``depth_scale="auto"``: fit the depth scale (and offset) with the pose on the ROI and
    the mounting surface; correct when the estimate differs from 1 (0 mm) by more than its
    1-sigma. The quality report says what was estimated and whether it was applied."""
    rc = cfg.registration
    if rc.depth_scale == "fixed":
        fit.depth = {"depth_correction": "none (depth_scale fixed)"}
        return fit
    if rc.depth_scale != "auto":  # applied to the cloud before detection
        fit.depth_model = (float(rc.depth_scale), rc.depth_offset_m)
        fit.depth = {"depth_correction": f"given: scale {float(rc.depth_scale):g}, offset "
                                         f"{1000 * rc.depth_offset_m:g} mm"}
        return fit
    M, N, tree = ref.with_plane() if len(table) else (ref.model, ref.normals, ref.tree)
    P = np.vstack([fit.fine, table])
    range_m = float(np.linalg.norm(fit.T_cam_base[:3, 3]))
    # the depth noise grows with range^2: widen the correspondence windows with it
    grow = min(max(1.0, (range_m / rc.depth_window_range_m) ** 2), rc.depth_window_max_grow)
    schedule = tuple((dist * grow, n) for dist, n in rc.depth_schedule)
    dfit = refine_icp_depth(P, M, N, fit.T_cam_base, tree=tree, fit_offset=rc.fit_depth_offset,
                            schedule=schedule, max_points=rc.depth_max_points)
    fit.pose_covariance = dfit.pose_covariance  # the two-parameter fit's: the conservative one
    fit.depth = _depth_report(dfit)
    if not dfit.ok:
        fit.depth["depth_correction"] = f"not applied ({dfit.reason})"
        return fit
    scale_only = not rc.fit_depth_offset
    if rc.fit_depth_offset and not (
            gates.depth_model_verdict(dfit.scale, dfit.scale_sigma, dfit.offset_m,
                                      dfit.offset_sigma_m, range_m, rc)[0] == "implausible"
            or gates.offset_is_significant(dfit.offset_m, dfit.offset_sigma_m, range_m, rc)):
        # start at the two-parameter fit (its pose, its model's scale at the base's range)
        sfit = refine_icp_depth(P, M, N, dfit.T_cam_base, tree=tree, fit_offset=False,
                                schedule=schedule[-1:], max_points=rc.depth_max_points,
                                scale_init=dfit.scale + dfit.offset_m / range_m)
        if sfit.ok:
            fit.depth = {**_depth_report(sfit), "depth_model_fitted": "scale (offset not "
                         f"significant: {1000 * dfit.offset_m:.1f} mm)"}
            dfit, scale_only = sfit, True
            fit.pose_covariance_selected = sfit.pose_covariance
    fit.depth.setdefault("depth_model_fitted", "scale only" if scale_only else
                         "scale and offset")
    verdict, reason = gates.depth_model_verdict(
        dfit.scale, dfit.scale_sigma, dfit.offset_m, dfit.offset_sigma_m, range_m, rc,
        scale_only=scale_only)
    if verdict != "apply":
        fit.depth["depth_correction"] = f"not applied ({verdict})"
        fit.icp_reason = "; ".join(r for r in (fit.icp_reason, reason) if r)
        return fit
    fit.depth["depth_correction"] = (f"applied: scale {dfit.scale:.4f}, offset "
                                     f"{1000 * dfit.offset_m:.1f} mm")
    fit.T_cam_base = dfit.T_cam_base
    fit.fine = apply_depth_model(fit.fine, dfit.scale, dfit.offset_m)
    fit.depth_model = (dfit.scale, dfit.offset_m)
    return fit


def _depth_report(dfit) -> dict:
    return {"depth_scale": round(dfit.scale, 5), "depth_scale_sigma": round(dfit.scale_sigma, 5),
            "depth_offset_mm": round(1000 * dfit.offset_m, 2),
            "depth_offset_sigma_mm": round(1000 * dfit.offset_sigma_m, 2)}
