"""The depth-model step of a single-shot calibration (``depth_scale`` auto / fixed / given).

The camera's depth model ``z' = s z + o`` is fitted with the pose against the base and the
mounting surface in every mode. With ``fit_depth_offset`` the scale and offset are fitted
together first; the offset is kept only when it is significant
(:func:`lrbo_lib.quality.offset_is_significant`), otherwise the scale is refitted alone,
which is 2-4x better conditioned at one range (scale and offset trade off there). The pose
covariance reported for the predicted-error gate stays the two-parameter fit's (the
conservative one, on which the gate was chosen). When a correction is applied, two moves
join the predicted error in quadrature (``depth_correction_doubt``): the correction's own
when it is weak (under ``depth_weak_margin`` times its threshold), and the move from the
two-parameter fit's pose to the scale-only one when the offset was left out. That last move
counts too when the scale-only model is then within its uncertainty and not applied.

* ``auto``: the cloud is corrected when the fitted model differs from 1 (0 mm) by more than
  its uncertainty (:func:`lrbo_lib.quality.depth_model_verdict`).
* ``fixed`` or a given model: the cloud is not corrected, but the fit checks the model held:
  a stale or another camera's ``--depth-scale`` (or a camera taken for perfect that is not)
  leaves a further scale or offset that the base geometry sees, and the result is flagged.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from . import intrinsics
from . import quality as gates
from .registration import apply_depth_model, refine_icp_depth
from .transforms import invert_transform, rotation_error_deg, translation_error_mm

__all__ = ["correct_depth", "with_correction_doubt"]

def correct_depth(fit, ref, cfg, *, redone_if_applied: bool = False):
    """Fit the depth model with the pose on the ROI (``fit.fine``, ``fit.forearm``) and the
    mounting surface (``fit.table``); with ``depth_scale="auto"`` correct the cloud when the
    estimate differs from 1 (0 mm) by more than its 1-sigma, otherwise check the model held.
    The quality report says what was estimated and whether it was applied.
    ``redone_if_applied``: the caller fits again when the correction is applied (the
    forearm, picked in the uncorrected cloud, left out), so the intrinsics are then not
    checked here: the fit that is kept checks them. ``fit.depth["refit"]`` is then True,
    and the caller redoes the fit on that flag alone, so the two cannot disagree."""
    rc = cfg.registration
    dfit, range_m, scale_only, check_intrinsics = _fit_model(fit, ref, rc)
    auto = rc.depth_scale == "auto" and dfit.ok
    verdict, reason = gates.depth_model_verdict(
        dfit.scale, dfit.scale_sigma, dfit.offset_m, dfit.offset_sigma_m, range_m, rc,
        scale_only=scale_only) if auto else (None, "")
    if redone_if_applied and verdict == gates.APPLY:
        fit.depth["refit"] = True  # the caller's fit, which reads the intrinsics, is kept
    else:
        _gate_intrinsics(fit, check_intrinsics, cfg.gates)
    if rc.depth_scale != "auto":
        return _check_held_model(fit, dfit, range_m, scale_only, rc)
    if not dfit.ok:
        fit.depth["depth_correction"] = f"not applied ({dfit.reason})"
        return fit
    shift_deg, shift_mm = _shift(fit.T_cam_base, dfit.T_cam_base)
    if verdict in gates.AMBIGUOUS_VERDICTS or verdict == gates.APPLY:
        fit.depth["depth_correction_shift"] = {"rotation_deg": round(shift_deg, 4),
                                               "translation_mm": round(shift_mm, 3)}
    # the covariance is the two-parameter fit's, about its own pose; when the offset was
    # left out as not significant, the scale-only pose moved X from there, and a camera with
    # both (the offset under the significance line) is off by about that much more, whether
    # the scale is then applied or found within its uncertainty (simulated: 1% / -9 mm at
    # 0.76 m, 8.3 mm off with 2.5 mm predicted; on the pedestal cell, scale and offset nearly
    # cancelling, 5.8 and 6.8 mm off with 2.5 and 2.8 mm predicted, before this counted)
    selection = fit.depth.get("depth_selection_shift")
    doubts = [selection] if selection and (verdict == gates.APPLY
                                           or verdict in gates.WITHIN_VERDICTS) else []
    if verdict != gates.APPLY:
        fit.depth["depth_correction"] = f"not applied ({verdict})"
        if verdict in gates.AMBIGUOUS_VERDICTS:  # how much the undecided model matters
            reason += f" (applying it would move X by {shift_mm:.1f} mm / {shift_deg:.2f} deg)"
        _record_doubts(fit, doubts)
        fit.icp_reason = "; ".join(r for r in (fit.icp_reason, reason) if r)
        return fit
    fit.depth["depth_correction_applied"] = True  # read by the predicted-error gate
    fit.depth["depth_correction"] = (f"applied: scale {dfit.scale:.4f}, offset "
                                     f"{1000 * dfit.offset_m:.1f} mm (X moved "
                                     f"{shift_mm:.1f} mm / {shift_deg:.2f} deg)")
    margin = gates.depth_model_margin(dfit.scale, dfit.scale_sigma, dfit.offset_m,
                                      dfit.offset_sigma_m, range_m, rc, scale_only=scale_only)
    if margin < rc.depth_weak_margin:
        # a weak decision: the model is barely clear of its threshold, so applying it may be
        # the mistake. The predicted error of X takes the move in (with_correction_doubt)
        fit.depth["depth_correction"] += (f"; a weak correction ({margin:.1f}x its "
                                          "threshold): its move counts in the predicted error")
        doubts.append(fit.depth["depth_correction_shift"])
    _record_doubts(fit, doubts)
    fit.T_cam_base = dfit.T_cam_base
    fit.fine = apply_depth_model(fit.fine, dfit.scale, dfit.offset_m)
    fit.forearm = apply_depth_model(fit.forearm, dfit.scale, dfit.offset_m)
    fit.table = apply_depth_model(fit.table, dfit.scale, dfit.offset_m)
    fit.depth_model = (dfit.scale, dfit.offset_m)
    return fit


def _gate_intrinsics(fit, check_intrinsics, gate_cfg) -> None:
    """Read the intrinsics from the base and gate them (the reasons join ``fit.icp_reason``)."""
    check_intrinsics(gate_cfg)
    d = fit.depth
    lateral = intrinsics.gate_lateral_scale(d.get("lateral_scale", np.nan),
                                            d.get("lateral_scale_sigma", np.nan), gate_cfg,
                                            d.get("lateral_scale_xy"),
                                            d.get("lateral_aspect_sigma"))
    principal = intrinsics.gate_principal_point(d.get("principal_shift_deg"),
                                                d.get("principal_shift_sigma_deg"), gate_cfg)
    fit.icp_reason = "; ".join(r for r in (fit.icp_reason, lateral, principal) if r)
    d.update(intrinsics.checked_to(d, gate_cfg))


def _record_doubts(fit, doubts) -> None:
    """Say the offset selection's move (when it is among ``doubts``) in the report and store
    the doubts' quadrature sum as ``depth_correction_doubt`` (see with_correction_doubt)."""
    selection = fit.depth.get("depth_selection_shift")
    if selection and any(d is selection for d in doubts):
        fit.depth["depth_correction"] += (
            f"; leaving the offset out moved X by {selection['translation_mm']:.1f} mm / "
            f"{selection['rotation_deg']:.2f} deg, which counts in the predicted error")
    if doubts:
        fit.depth["depth_correction_doubt"] = {
            k: round(float(np.hypot.reduce([d[k] for d in doubts])), 4)
            for k in ("rotation_deg", "translation_mm")}


def with_correction_doubt(predicted: dict, depth: dict) -> dict:
    """The predicted 1-sigma error of X (``{"rotation_deg", "translation_mm"}``) with the
    doubt of the depth-model decision added in quadrature (``depth["depth_correction_doubt"]``:
    a weak correction's move, and the move from leaving a non-significant offset out, the
    scale then applied or not):
    whether that decision was right one capture cannot tell, so its move is part of the
    doubt."""
    doubt = depth.get("depth_correction_doubt")
    if not doubt:
        return predicted
    return {k: float(np.hypot(predicted[k], doubt[k])) for k in ("rotation_deg",
                                                                 "translation_mm")}


def _shift(T_cam_base, T_cam_base_corrected) -> tuple[float, float]:
    """How far the correction moves X: (deg, mm) between the camera poses in the base frame
    (the same for eye-in-hand, whose X adds the fixed flange pose on the base side)."""
    A, B = invert_transform(T_cam_base), invert_transform(T_cam_base_corrected)
    return rotation_error_deg(A, B), translation_error_mm(A, B)


def _fit_model(fit, ref, rc):
    """The depth fit of ``fit.fine`` (with ``fit.forearm`` and the mounting surface
    ``fit.table``): sets ``fit.depth`` and the
    covariances; returns (the selected DepthFit, range m, scale only, the intrinsics check:
    a callable of the gate config, :func:`_check_intrinsics` bound to this fit)."""
    M, N, tree = ref.fit_model(plane=len(fit.table) > 0)  # the forearm too, when fitted
    P = np.vstack([fit.fine, fit.forearm, fit.table])
    range_m = float(np.linalg.norm(fit.T_cam_base[:3, 3]))
    # the depth noise grows with range^2: widen the correspondence windows with it
    grow = min(max(1.0, (range_m / rc.depth_window_range_m) ** 2), rc.depth_window_max_grow)
    schedule = tuple((dist * grow, n) for dist, n in rc.depth_schedule)
    rays = ref.raycaster() if rc.depth_association == "ray" else None
    dfit = refine_icp_depth(P, M, N, fit.T_cam_base, tree=tree, fit_offset=rc.fit_depth_offset,
                            schedule=schedule, max_points=rc.depth_max_points, raycaster=rays,
                            field_cell_rad=float(np.radians(rc.depth_field_cell_deg)),
                            field_scale_rad=float(np.radians(rc.depth_field_scale_deg)))
    fit.pose_covariance = dfit.pose_covariance  # the two-parameter fit's: the conservative one
    fit.depth = {**_depth_report(dfit),
                 "depth_association": "ray" if rays is not None else "nearest"}
    fit.pose_covariance_field = dfit.pose_covariance_field  # the two-parameter fit's too
    fit.depth["depth_field_sigma_mm_at_0p5"] = (None if dfit.field_sigma_mm_at_0p5 is None
                                                else round(dfit.field_sigma_mm_at_0p5, 3))
    fit.depth["depth_field_cells"] = dfit.field_cells
    scale_only = not rc.fit_depth_offset
    if not dfit.ok:
        return dfit, range_m, scale_only, lambda gate_cfg: None
    check = partial(_check_intrinsics, fit, dfit, P, M, N, tree, schedule, rays, rc)
    if rc.fit_depth_offset and not (
            gates.depth_model_verdict(dfit.scale, dfit.scale_sigma, dfit.offset_m,
                                      dfit.offset_sigma_m, range_m, rc)[0] == gates.IMPLAUSIBLE
            or gates.offset_is_significant(dfit.offset_m, dfit.offset_sigma_m, range_m, rc)):
        # start at the two-parameter fit (its pose, its model's scale at the base's range)
        sfit = refine_icp_depth(P, M, N, dfit.T_cam_base, tree=tree, fit_offset=False,
                                schedule=schedule[-1:], max_points=rc.depth_max_points,
                                scale_init=dfit.scale + dfit.offset_m / range_m,
                                raycaster=rays, field=False)
        if sfit.ok:
            sel_deg, sel_mm = _shift(dfit.T_cam_base, sfit.T_cam_base)
            fit.depth.update(_depth_report(sfit), depth_model_fitted="scale (offset not "
                             f"significant: {1000 * dfit.offset_m:.1f} mm)",
                             depth_selection_shift={"rotation_deg": round(sel_deg, 4),
                                                    "translation_mm": round(sel_mm, 3)})
            dfit, scale_only = sfit, True
            fit.pose_covariance_selected = sfit.pose_covariance
    fit.depth.setdefault("depth_model_fitted", "scale only" if scale_only else
                         "scale and offset")
    return dfit, range_m, scale_only, check


def _check_intrinsics(fit, dfit, P, M, N, tree, schedule, rays, rc, gate_cfg) -> None:
    """The camera's intrinsics read from the base, from the two-parameter depth fit
    ``dfit``'s solution: the lateral scale (one k, then k_x and k_y with the principal
    point's turn); sets ``fit.depth``'s lateral and principal entries."""
    # the camera's lateral scale (focal lengths), from the depth model's solution: a check,
    # so steps under 0.1 mm / 0.1 mrad / 1e-4 end it (k within 2e-4 of the tight tolerance's
    # on 32 simulated captures, in half the time)
    lat = refine_icp_depth(P, M, N, dfit.T_cam_base, tree=tree, fit_offset=True,
                           fit_lateral=True, schedule=schedule[-1:],
                           max_points=rc.depth_max_points, scale_init=dfit.scale,
                           offset_init=dfit.offset_m, raycaster=rays, field=False, tol=1e-4)
    if np.isfinite(lat.scale_sigma):  # it ran to its covariance (an implausible one counts)
        fit.depth.update(lateral_scale=round(lat.lateral_scale, 5),
                         lateral_scale_sigma=round(lat.lateral_scale_sigma, 5))
        # x and y apart, from there: fx and fy off apart read about 1 as one k (stop 38).
        # Its k_x - k_y has a 1-sigma of 0.08-0.6% (the clean single shots) against a 1.4%
        # floor, so half the points and at most 4 steps do (it took 1-5 from the one-k
        # solution on 16 captures)
        axes = refine_icp_depth(P, M, N, lat.T_cam_base, tree=tree, fit_offset=True,
                                fit_lateral=True, lateral_per_axis=True,
                                lateral_init=float(np.clip(lat.lateral_scale, 0.81, 1.24)),
                                schedule=((schedule[-1][0], 4),),
                                max_points=rc.depth_max_points // 2,
                                scale_init=float(np.clip(lat.scale, 0.51, 1.99)),
                                offset_init=lat.offset_m, raycaster=rays, field=False, tol=1e-4,
                                fit_principal=rc.fit_principal_point)
        if np.isfinite(axes.scale_sigma):
            fit.depth.update(
                lateral_scale_xy=[round(k, 5) for k in axes.lateral_scale_xy],
                lateral_scale_xy_sigma=[round(k, 5) for k in axes.lateral_scale_xy_sigma],
                lateral_aspect_sigma=round(axes.lateral_aspect_sigma, 5))
            if rc.fit_principal_point:
                fit.depth.update(_principal_report(axes, gate_cfg))


def _check_held_model(fit, dfit, range_m, scale_only, rc):
    """``depth_scale`` fixed or given: the pose stays the held model's; the fit (on the
    cloud with that model applied) must find nothing further. The report gives the camera's
    whole model (the held one composed with the fit's) so that it can be reused."""
    s0, o0 = (1.0, 0.0) if rc.depth_scale == "fixed" else (float(rc.depth_scale),
                                                           rc.depth_offset_m)
    fit.depth_model = (s0, o0)
    held = ("none (depth_scale fixed)" if rc.depth_scale == "fixed" else
            f"given: scale {s0:g}, offset {1000 * o0:g} mm")
    if not dfit.ok:
        fit.depth = {"depth_correction": held,
                     "depth_check": f"not run ({dfit.reason})"}
        return fit
    # measured z' = s0 (s z + o) + o0 for the fit's s, o on the cloud corrected by (s0, o0)
    fit.depth.update(depth_scale=round(s0 * dfit.scale, 5),
                     depth_scale_sigma=round(s0 * dfit.scale_sigma, 5),
                     depth_offset_mm=round(1000 * (s0 * dfit.offset_m + o0), 2),
                     depth_offset_sigma_mm=round(1000 * s0 * dfit.offset_sigma_m, 2),
                     depth_correction=held)
    verdict, reason = gates.depth_model_verdict(
        dfit.scale, dfit.scale_sigma, dfit.offset_m, dfit.offset_sigma_m, range_m, rc,
        scale_only=scale_only)
    # what the further model changes where it matters, at the base's range
    change_mm = 1000 * abs((dfit.scale - 1.0) * range_m + dfit.offset_m)
    further = (f"a further scale {dfit.scale:.4f}, offset {1000 * dfit.offset_m:.1f} mm, "
               f"{change_mm:.1f} mm of depth at the base")
    if verdict in gates.WITHIN_VERDICTS or (verdict != gates.IMPLAUSIBLE
                                            and change_mm <= rc.depth_check_mm):
        fit.depth["depth_check"] = f"consistent ({further}: {verdict})"
        return fit
    verdict = "significant" if verdict == gates.APPLY else verdict
    fit.depth["depth_check"] = f"disagrees ({further}: {verdict})"
    what = ("the depth model held fixed (a perfect camera)" if rc.depth_scale == "fixed" else
            f"the given depth model (scale {s0:g}, offset {1000 * o0:g} mm)")
    msg = (f"{what} disagrees with the base geometry: {further} fits the cloud ({verdict}); "
           "the camera's depth model is not the one held (stale, or another camera's): run "
           "with --depth-scale auto")
    fit.icp_reason = "; ".join(r for r in (fit.icp_reason, msg, reason) if r)
    return fit


def _depth_report(dfit) -> dict:
    return {"depth_scale": round(dfit.scale, 5), "depth_scale_sigma": round(dfit.scale_sigma, 5),
            "depth_offset_mm": round(1000 * dfit.offset_m, 2),
            "depth_offset_sigma_mm": round(1000 * dfit.offset_sigma_m, 2)}


def _principal_report(axes, gate_cfg) -> dict:
    """The rays' turn, atan(a) and atan(b) in deg, and its 1-sigma. A smooth depth error's
    share of the 1-sigma (``axes.principal_field_share``) only widens the turn's gate and
    costs about 6% of a capture, so it joins only where the turn would be flagged without
    it: the verdict is the same as with it everywhere (``principal_field_share`` says
    whether it was "included", "not needed" or "not estimable")."""
    turn = [round(float(np.degrees(np.arctan(v))), 4) for v in axes.principal_shift]
    var, share = np.square(axes.principal_shift_sigma), "not needed"
    if intrinsics.gate_principal_point(turn, [round(float(np.degrees(v)), 4)
                                              for v in np.sqrt(var)], gate_cfg):
        C = axes.principal_field_share() if axes.principal_field_share else None
        share = "not estimable" if C is None else "included"
        var = var if C is None else var + np.diag(C)
    return {"principal_shift_deg": turn, "principal_field_share": share,
            "principal_shift_sigma_deg": [round(float(np.degrees(v)), 4) for v in np.sqrt(var)]}
