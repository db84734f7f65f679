"""Single-shot hand-eye calibration: detect, register, then solve I = A·X·B.

With ``A = T_base_flange`` (from the controller's ``tcp_pose`` or DH forward
kinematics), ``B = T_cam_base`` (from registration) and the unknown ``X``:

* eye-in-hand: ``X = T_flange_cam = inv(T_base_flange) @ inv(T_cam_base)``
* eye-to-hand: ``X = T_base_cam = inv(T_cam_base)``

:func:`calibrate_capture` runs named steps: reference model -> detection -> candidate
ranking -> registration -> final refinement -> gates -> hand-eye. Every result carries a
quality report and the configuration it ran with. ``quality["ok"]`` is False, with a
reason, whenever the answer should not be trusted (see :mod:`lrbo_lib.quality`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import quality as gates
from .config import DETECTORS, METHODS, CalibrationConfig
from .consistency import (
    elbow_bend,
    forearm_move,
    free_space_check,
    mirror_fit,
    part_consistency,
    pixel_order_handedness,
    predicted_error,
)
from .depth_correction import correct_depth, with_correction_doubt
from .detection import BaseCandidate, detect_base, detect_rois, shape_signature_score
from .kinematic_doubt import kinematic_error
from .pointcloud import stride_subsample, voxel_down
from .reference import reference_model
from .registration import (
    alignment_quality,
    apply_depth_model,
    refine_icp,
    register,
    register_yaw_search,
    support_plane_points,
)
from .surface_offset import check_applied_offset
from .transforms import invert_transform, mean_transform, transform_errors, transform_points
from .uncertainty import combined_uncertainty, fused_shot_covariance, single_shot_uncertainty

__all__ = ["CalibrationConfig", "CalibrationResult", "calibrate_capture", "calibrate",
           "hand_eye_from_base_pose", "METHODS", "DETECTORS"]

_PAIR_NAME = {"learned": "learned+icp", "fpfh-ransac": "fpfh-ransac+icp",
              "fgr-fpfh": "fgr-fpfh+icp", "icp": "icp"}


@dataclass
class CalibrationResult:
    """Result of one (or a combined) calibration.

    X : (4, 4) the hand-eye transform: T_flange_cam (eye-in-hand) or T_base_cam
    T_cam_base : (4, 4) registration result (for a combined result: of the first capture)
    quality : dict with ok, reason, fitness, overlap, inlier_rmse_mm, n_roi_points, ...
    timing_s : per-stage wall-clock seconds
    error : rotation_deg / translation_mm of X against ground truth, if known
    roi_index : indices into ``capture.points_cam`` of the points the final fit used
    config : the configuration it ran with (``CalibrationConfig.to_dict()``)
    """

    mode: str
    X: np.ndarray
    T_cam_base: np.ndarray
    quality: dict
    timing_s: dict
    error: dict | None = None
    roi_index: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.quality.get("ok", False))

    @property
    def x_name(self) -> str:
        return "T_flange_cam" if self.mode == "eye-in-hand" else "T_base_cam"

    def to_dict(self) -> dict:
        d = {"mode": self.mode, self.x_name: self.X.tolist(),
             "T_cam_base": self.T_cam_base.tolist(), "quality": self.quality,
             "timing_s": self.timing_s, "config": self.config}
        if self.error is not None:
            d["error_vs_ground_truth"] = dict(self.error,
                                              simulated=bool(self.extra.get("simulated", False)))
        d.update({k: v for k, v in self.extra.items() if k != "per_capture_results"})
        return d


def hand_eye_from_base_pose(mode: str, T_cam_base, T_base_flange=None) -> np.ndarray:
    """Solve I = A·X·B for X given B = T_cam_base (and A = T_base_flange for eye-in-hand)."""
    if mode == "eye-in-hand":
        if T_base_flange is None:
            raise ValueError("eye-in-hand needs T_base_flange")
        return invert_transform(T_base_flange) @ invert_transform(T_cam_base)
    if mode == "eye-to-hand":
        return invert_transform(T_cam_base)
    raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")


@dataclass
class _Fit:
    T_cam_base: np.ndarray
    roi_index: np.ndarray
    fine: np.ndarray  # the final fit's scan points (depth-corrected when a correction applied)
    n_plane: int
    icp_reason: str = ""
    depth: dict = field(default_factory=dict)  # the depth model's entries of the quality report
    depth_model: tuple = (1.0, 0.0)  # (scale, offset m) applied to the cloud
    pose_covariance: np.ndarray | None = None  # (6, 6) of the depth fit (every depth mode)
    #: (6, 6) of the scale-only refit when the offset was dropped (reported, not gated on)
    pose_covariance_selected: np.ndarray | None = None
    #: (6, 6) from the low-frequency depth error the residuals show (None: not estimable)
    pose_covariance_field: np.ndarray | None = None
    #: scan points on the forearm that joined the last ICP stage and the depth fit
    forearm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: mounting-surface points that joined the last ICP stage (camera frame, as ``fine``)
    table: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def range_m(self) -> float:
        """The base's distance from the camera centre (m), of the final pose."""
        return float(np.linalg.norm(self.T_cam_base[:3, 3]))


def _failed(capture, cfg, reason, timing, **quality):
    nan = np.full((4, 4), np.nan)
    timing = {**timing, "total": float(sum(timing.values()))}  # the stages that ran
    return CalibrationResult(capture.mode, nan, nan, {"ok": False, "reason": reason, **quality},
                             timing, config=cfg.to_dict(),
                             extra={"simulated": bool(capture.meta.get("simulated", False))})


def _rank_candidates(P, det, ref, cfg):
    """Candidates with enough ROI points, best shape signature first (at most
    ``max_candidates``; ROIs bounded to ``max_roi_points``), and the two best circles as
    shoulder-housing hypotheses."""
    reg = cfg.registration
    cands = []
    for c in det.candidates:
        if len(c.roi_index) >= cfg.gates.min_roi_points:
            roi = c.roi_index[stride_subsample(len(c.roi_index), reg.max_roi_points)]
            cands.append(BaseCandidate(c.centre_cam, c.normal_cam, roi, c.score, c.plane,
                                       c.box, c.quality))
    sig = [shape_signature_score(P, c, c.roi_index, ref.model, roi_radius_m=ref.roi_radius_m,
                                 roi_height_m=ref.roi_height_m) for c in cands]
    housing = sorted(cands, key=lambda c: -c.score)[:2]
    return [cands[i] for i in np.argsort(sig)[::-1][: reg.max_candidates]], housing


def _axis_search(P, cands, housing, ref, cfg):
    """lrbo's axis-constrained yaw search. Each circle is either the base itself or the
    shoulder-lift housing, which looks like a base-sized cylinder from many viewpoints."""
    wide = detect_rois(P, housing, ref.roi_radius_m + np.linalg.norm(ref.housing_offset),
                       ref.roi_height_m, cfg.detection.min_height_m)
    hyps = [(P[c.roi_index], c.centre_cam, c.normal_cam) for c in cands]
    hyps += [(P[w], c.centre_cam, c.normal_cam, ref.housing_offset)
             for c, w in zip(housing, wide)]
    res = register_yaw_search(hyps, ref.model, ref.normals, prepared=ref.yaw_model())
    if res.candidate < len(cands):
        return res, cands[res.candidate]
    k = res.candidate - len(cands)
    c = housing[k]
    return res, BaseCandidate(c.centre_cam, c.normal_cam, wide[k], c.score, c.plane, c.box,
                              c.quality)


def _register(P, cands, housing, ref, cfg):
    """The configured method on the ranked candidates: (RegistrationResult, candidate)."""
    method = cfg.registration.method
    if method == "yaw-search":
        return _axis_search(P, cands, housing, ref, cfg)
    pool = cands[: cfg.registration.learned_candidates] if method == "learned" else cands
    best = None
    for c in pool:  # camera-frame ROIs: the sensor is at the origin
        r = register(_PAIR_NAME[method], P[c.roi_index], ref.model, ref.normals,
                     up_src=c.normal_cam, device=cfg.registration.device)
        if best is None or r.fitness * r.overlap > best[0].fitness * best[0].overlap:
            best = (r, c)
    return best


def _finalise(P, T_init, cand, planes, ref, cfg) -> _Fit:
    """ICP on the ROI points near the aligned model, then with the mounting surface: a
    large, well-measured plane (base z = 0) that pins the two tilts and the height; then
    the depth model (see :func:`_depth_step`)."""
    rc = cfg.registration
    d, _ = ref.tree.query(transform_points(invert_transform(T_init), P[cand.roi_index]),
                          distance_upper_bound=rc.final_trim_m)
    roi_idx = cand.roi_index[np.isfinite(d)]
    fine, _ = voxel_down(P[roi_idx], rc.final_voxel_m)
    fine = fine[stride_subsample(len(fine), rc.final_max_points)]
    # an intermediate stage (the next call refines): 0.1 mm / 0.1 mrad is enough
    icp = refine_icp(fine, ref.model, ref.normals, T_init, schedule=rc.icp_final[:-1],
                     tree=ref.tree, max_points=len(fine), tol=1e-4)
    T, reasons = icp.T_cam_base, [icp.reason]
    plane_idx = np.zeros(0, np.int64)
    if rc.use_support_plane:
        plane_idx, _ = support_plane_points(P, planes, T, radius_m=rc.support_radius_m)
    table = np.zeros((0, 3))
    if len(plane_idx) >= rc.min_support_points:
        table = P[plane_idx][stride_subsample(len(plane_idx), rc.support_max_points)]
    forearm = ref.forearm_points(P, T, rc)
    if not len(forearm):  # the model without the forearm (a reference that has none)
        ref = ref.without_forearm()
    M, N, tree = ref.fit_model(plane=len(table) > 0)
    both = np.vstack([fine, forearm, table])
    icp = refine_icp(both, M, N, T, schedule=rc.icp_final[-1:], tree=tree,
                     max_points=len(both))
    reasons.append(icp.reason)
    fit = correct_depth(_Fit(icp.T_cam_base, roi_idx, fine, len(table),
                             "; ".join(r for r in reasons if r), forearm=forearm,
                             table=table), ref, cfg, redone_if_applied=bool(len(forearm)))
    if fit.depth.pop("refit", False):  # a correction applied with the forearm in the fit
        # the forearm was picked in the cloud before its depth correction, where a 1-3%
        # scale puts it millimetres off; the fit without it is the one the depth bar was met
        # on (simulated: 2.97 mm against 1.49 mm at 0.8-1.0 m with it)
        fit = _finalise(P, T_init, cand, planes, ref.without_forearm(), cfg)
        fit.depth["forearm"] = "left out: the cloud needed a depth correction"
    return fit


def _score(fit, ref, cfg):
    q = alignment_quality(fit.fine, ref.model, ref.normals, fit.T_cam_base,
                          inlier_m=cfg.registration.quality_inlier_m, tree=ref.tree)
    return q["fitness"] * q["overlap"]


def _constraint_gates(P, reg, cand, fit, det, cands, housing, ref, cfg):
    """Methods without the axis constraint: the support-plane gate, the cross-check with
    the axis-constrained search and, on failure, the better-fitting of the two answers
    (still flagged). Returns (reg, cand, fit, reasons, quality entries)."""
    g, q = cfg.gates, {}
    reason, tilt, _ = gates.gate_support_plane(fit.T_cam_base, cand.centre_cam,
                                               cand.normal_cam, g)
    q["axis_tilt_deg"] = round(tilt, 2)
    reasons, check = [reason], None
    if not reason and g.cross_check:
        check = _axis_search(P, cands, housing, ref, cfg)
        r, d_rot, _ = gates.gate_cross_check(fit.T_cam_base, check[0].T_cam_base, g)
        q["cross_check_deg"] = round(d_rot, 3)
        reasons.append(r)
    if any(reasons) and g.fallback:
        check = check or _axis_search(P, cands, housing, ref, cfg)
        alt = _finalise(P, check[0].T_cam_base, check[1], det.planes, ref, cfg)
        if _score(alt, ref, cfg) > _score(fit, ref, cfg):
            (reg, cand), fit = check, alt
            q["reported"] = "axis-constrained"
        else:
            q["reported"] = cfg.registration.method
        reasons.append(f"reporting the better-fitting answer ({q['reported']})")
    return reg, cand, fit, [r for r in reasons if r], q


def _consistency(capture, fit, X, cand, ref, cfg):
    """Evidence that the cloud or the joint state is not what the pipeline assumed: a
    mirrored cloud, parts that disagree with θ1/θ2/θ3, an implausible camera pose.
    Returns (gate reasons, quality entries)."""
    g = cfg.gates
    cloud = capture.points_cam  # as measured: the fit's depth model is applied where used
    dense = apply_depth_model(cloud[stride_subsample(len(cloud), cfg.detection.max_cloud_points)],
                              *fit.depth_model)
    parts = part_consistency(fit.fine, ref.parts, fit.T_cam_base, max_points=g.check_max_points,
                             cloud_cam=dense)
    # always: a mirrored cloud written bottom row first has a right-handed pixel order
    s_model, s_mirror = mirror_fit(fit.fine, fit.T_cam_base[:3, 3], fit.T_cam_base[:3, 2],
                                   ref.model, ref.normals, fit.T_cam_base,
                                   max_points=g.check_max_points, prepared=ref.yaw_model())
    handed, _ = pixel_order_handedness(capture.points_cam)
    raw = apply_depth_model(cloud[stride_subsample(len(cloud), g.free_space_max_points)],
                            *fit.depth_model)  # the cloud as measured, the fit's depth model
    T, (Am, An) = fit.T_cam_base, ref.arm
    free = free_space_check(raw, Am @ T[:3, :3].T + T[:3, 3], An @ T[:3, :3].T,
                            max_points=g.free_space_max_points)
    cov = fused_shot_covariance(fit.pose_covariance, capture.meta)  # depth fit's, per shot
    pred = with_correction_doubt(predicted_error(cov, X, capture.mode, capture.T_base_flange()),
                                 fit.depth)
    pred_field, cov_field = None, None
    if fit.pose_covariance_field is not None:  # not scaled for fused shots: it does not average
        pred_field = with_correction_doubt(predicted_error(
            fit.pose_covariance_field, X, capture.mode, capture.T_base_flange()), fit.depth)
        if g.depth_field_error:
            if pred_field["translation_mm"] > pred["translation_mm"]:
                cov_field = fit.pose_covariance_field
            pred = {k: max(pred[k], pred_field[k]) for k in pred}
    kin, kin_gated, cov_kin = kinematic_error(np.vstack([fit.fine, fit.forearm]), fit.table,
                                     fit.T_cam_base, ref, X, capture, g)
    if kin_gated:
        pred = {k: float(np.hypot(pred[k], kin[k])) for k in pred}
    fore = (forearm_move(fit.forearm, *ref.forearm, ref.forearm_tree(), fit.T_cam_base)
            if len(fit.forearm) else float("nan"))
    bend = elbow_bend(fit.fine, fit.forearm, fit.table, ref, fit.T_cam_base)
    q = {"model_score": round(s_model, 4), "mirror_score": round(s_mirror, 4),
         "forearm_move_mm": None if not np.isfinite(fore) else round(fore, 2),
         "pixel_order_reversed": None if not np.isfinite(handed) else round(handed, 3),
         **{k: round(v, 3) if np.isfinite(v) else None for k, v in {**parts, **bend}.items()},
         **gates.theta1_resolution(parts, X, g, capture.mode), **gates.theta3_resolution(bend, g)}
    # a wrong joint state can also fit the mirror image well, so both are reported
    centre = cand.centre_cam  # detected in the measured cloud: undo the fitted depth model
    if cfg.registration.depth_scale == "auto":
        centre = apply_depth_model(np.asarray(centre)[None], *fit.depth_model)[0]
    _, tilt, offset = gates.gate_support_plane(fit.T_cam_base, centre, cand.normal_cam, g)
    q["standing_tilt_deg"], q["standing_offset_mm"] = round(tilt, 3), round(1000 * offset, 2)
    q.update(free_space_violations=free["violations"],
             free_space_fraction=round(free["fraction"], 3))
    reasons = [*gates.gate_parts(parts, g, capture.mode), gates.gate_mirror(s_model, s_mirror, handed, g),
               gates.gate_camera_pose(capture.mode, X, g),
               gates.gate_tcp_pose(capture.mode, capture.tcp_pose is not None, g),
               gates.gate_standing(tilt, offset, g), gates.gate_free_space(free, g),
               gates.gate_forearm(fore, g, bend)]
    if fit.depth.get("depth_correction_applied") and fit.depth_model[1]:  # against the table
        sur, q_sur = check_applied_offset(capture.points_cam, fit.depth_model, fit.T_cam_base,
                                          (fit.depth.get("depth_offset_sigma_mm") or 0) / 1e3, g,
                                          fit.depth.get("depth_field_sigma_mm_at_0p5"))
        reasons, q = [*reasons, sur], {**q, **q_sur}
    q["uncertainty"] = single_shot_uncertainty(  # 6x6 covariance of X (lrbo_lib.uncertainty)
        cov, X, capture.mode, capture.T_base_flange(), n_shots=capture.meta.get("n_clouds_fused"),
        field_covariance=cov_field, link_covariance=cov_kin if kin_gated else None,
        depth_doubt=fit.depth.get("depth_correction_doubt"))
    if fit.pose_covariance_selected is not None:
        sel = predicted_error(fused_shot_covariance(fit.pose_covariance_selected, capture.meta),
                              X, capture.mode, capture.T_base_flange())
        q["predicted_error_scale_only"] = {k: round(v, 4) for k, v in sel.items()}
    if pred_field is not None:
        q["predicted_error_field"] = {k: round(v, 4) for k, v in pred_field.items()}
    q["predicted_error_kinematic"] = {k: round(v, 4) for k, v in kin.items()}
    q["kinematic_in_gate"] = kin_gated
    q["predicted_error"] = {k: round(v, 4) for k, v in pred.items()}
    corrected = bool(fit.depth.get("depth_correction_applied"))
    reasons.append(gates.gate_predicted_error(pred, g, corrected=corrected,
                                              range_m=fit.range_m,
                                              kinematic=kin if kin_gated else None))
    return reasons, q


def _quality_report(reg, cand, fit, det, ref, cfg, extra_reasons, extra_q):
    g = cfg.gates
    qa = alignment_quality(fit.fine, ref.model, ref.normals, fit.T_cam_base,
                           inlier_m=cfg.registration.quality_inlier_m, tree=ref.tree)
    dist = fit.range_m
    quality = {"fitness": round(reg.fitness, 4), "overlap": round(qa["overlap"], 4),
               "inlier_rmse_mm": round(1000 * qa["inlier_rmse_m"], 3),
               "n_roi_points": int(len(fit.roi_index)), "yaw_margin": round(reg.yaw_margin, 4),
               "n_support_plane_points": int(fit.n_plane),
               "n_forearm_points": int(len(fit.forearm)),
               "detection_score": round(cand.score, 3), "n_candidates": len(det.candidates),
               "method": cfg.registration.method, "detector": det.detector, **extra_q,
               "registration_ok": bool(reg.ok), "base_distance_m": round(dist, 3)}
    if reg.reason:
        quality["registration_reason"] = reg.reason
    if det.note:
        quality["detector_note"] = det.note
    reasons = [gates.gate_roi_points(len(fit.roi_index), g), gates.gate_fitness(reg.fitness, g),
               gates.gate_overlap(qa["overlap"], g),
               gates.gate_inlier_rmse(qa["inlier_rmse_m"], g),
               gates.gate_base_distance(dist, g), fit.icp_reason]
    if cfg.registration.method == "yaw-search":
        reasons.append(gates.gate_yaw_margin(reg.yaw_margin, g))
    quality["ok"], quality["reason"] = gates.verdict(reasons + extra_reasons)
    return quality


def calibrate_capture(capture, config: CalibrationConfig | None = None) -> CalibrationResult:
    """Calibrate from one capture (see :class:`lrbo_lib.capture.Capture`).

    Never raises for a bad scene: a result with ``quality["ok"] = False`` and NaN
    transforms is returned instead, with the reason.
    """
    cfg = config or CalibrationConfig()
    timing, t0 = {}, time.perf_counter()
    sub = stride_subsample(len(capture.points_cam), cfg.detection.max_cloud_points)
    P = capture.points_cam[sub] if len(sub) < len(capture.points_cam) else capture.points_cam
    if cfg.registration.depth_scale not in ("auto", "fixed"):  # a known depth model
        P = apply_depth_model(P, float(cfg.registration.depth_scale),
                              cfg.registration.depth_offset_m)
    ref = reference_model(capture, cfg)
    timing["model"] = time.perf_counter() - t0
    t = time.perf_counter()
    det = detect_base(P, capture.robot, capture.joints_rad, cfg.detection, model_base=ref.model)
    timing["detection"] = time.perf_counter() - t
    note = {"detector_note": det.note} if det.note else {}
    if not det.ok:
        return _failed(capture, cfg, det.reason, timing, n_roi_points=0,
                       detector=det.detector, **note)
    t = time.perf_counter()
    cands, housing = _rank_candidates(P, det, ref, cfg)
    if not cands:
        timing["registration"] = time.perf_counter() - t
        return _failed(capture, cfg, f"too few points on the base (< {cfg.gates.min_roi_points})",
                       timing, n_roi_points=int(max(len(c.roi_index) for c in det.candidates)),
                       detector=det.detector, **note)
    reg, cand = _register(P, cands, housing, ref, cfg)
    timing["registration"] = time.perf_counter() - t
    t = time.perf_counter()
    fit = _finalise(P, reg.T_cam_base, cand, det.planes, ref, cfg)
    reasons, extra_q = [], {}
    if cfg.registration.method != "yaw-search":
        reg, cand, fit, reasons, extra_q = _constraint_gates(P, reg, cand, fit, det, cands,
                                                             housing, ref, cfg)
    X = hand_eye_from_base_pose(capture.mode, fit.T_cam_base, capture.T_base_flange())
    timing["refine"] = time.perf_counter() - t
    t = time.perf_counter()
    more, more_q = _consistency(capture, fit, X, cand, ref, cfg)
    timing["checks"] = time.perf_counter() - t
    quality = _quality_report(reg, cand, fit, det, ref, cfg, reasons + more,
                              {**extra_q, **more_q})
    quality.update({"depth_correction_applied": False, **fit.depth}, n_points_used=int(len(P)))
    timing["total"] = time.perf_counter() - t0
    gt = capture.ground_truth
    error = transform_errors(X, gt[next(iter(gt))]) if gt else None
    depth = {"scale": fit.depth_model[0], "offset_m": fit.depth_model[1],
             "estimated": cfg.registration.depth_scale == "auto"}
    return CalibrationResult(capture.mode, X, fit.T_cam_base, quality, timing, error,
                             sub[fit.roi_index], config=cfg.to_dict(),
                             extra={"simulated": bool(capture.meta.get("simulated", False)),
                                    "depth_model": depth})


def _other_mode_hint(captures, results, spread_deg, spread_mm, cfg) -> str:
    """When the captures disagree but would agree under the other mode (a moving camera
    labelled eye-to-hand, or a fixed one labelled eye-in-hand), say so."""
    if not gates.gate_spread(spread_deg, spread_mm, cfg.gates):
        return ""
    mode = captures[0].mode
    other = "eye-to-hand" if mode == "eye-in-hand" else "eye-in-hand"
    alt = [hand_eye_from_base_pose(other, r.T_cam_base, c.T_base_flange())
           for c, r in zip(captures, results) if r.ok]
    if len(alt) < 2:
        return ""
    M, _ = mean_transform(alt)
    e = [transform_errors(X, M) for X in alt]
    r_alt = float(np.median([x["rotation_deg"] for x in e]))
    t_alt = float(np.median([x["translation_mm"] for x in e]))
    if gates.gate_spread(r_alt, t_alt, cfg.gates) or t_alt > spread_mm / 3:
        return ""
    return (f"the captures agree as {other} (spread {r_alt:.2f} deg / {t_alt:.1f} mm): is the "
            f"mode wrong (a {'moving' if other == 'eye-in-hand' else 'fixed'} camera "
            f"labelled {mode})?")


def calibrate(captures, config: CalibrationConfig | None = None,
              progress: bool = False) -> CalibrationResult:
    """Calibrate from one or several captures of the same mode.

    Several captures are combined by a robust mean on SE(3) of the trusted per-capture
    results (see :func:`lrbo_lib.transforms.mean_transform`). Per-capture results are
    kept in ``result.extra["per_capture"]``.
    """
    cfg = config or CalibrationConfig()
    captures = list(captures)
    if not captures:
        raise ValueError("calibrate needs at least one capture")
    modes = {c.mode for c in captures}
    if len(modes) != 1:
        raise ValueError(f"captures mix modes {sorted(modes)}; calibrate each mode separately")
    if len(captures) == 1:
        return calibrate_capture(captures[0], cfg)
    it = captures
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(captures, desc="calibrating", unit="capture")
    results = [calibrate_capture(c, cfg) for c in it]
    good = [r for r in results if r.ok]
    per = [{"source": c.source, "ok": r.ok, "reason": r.quality["reason"], "error": r.error}
           for c, r in zip(captures, results)]
    timing = {"total": float(sum(r.timing_s.get("total", 0.0) for r in results))}
    extra = {"per_capture": per, "per_capture_results": results,
             "simulated": bool(captures[0].meta.get("simulated"))}
    if not good:
        q = {"ok": False, "n_used": 0, "n_captures": len(results), "reason": "no capture gave a "
             f"trusted result ({gates.refusal_summary(r.quality['reason'] for r in results)})"}
        nan = np.full((4, 4), np.nan)
        return CalibrationResult(captures[0].mode, nan, nan, q, timing, extra=extra,
                                 config=cfg.to_dict())
    X, w = mean_transform([r.X for r in good])
    spread = [transform_errors(r.X, X) for r in good]
    spread_r, spread_t = (float(np.median([s[k] for s in spread]))
                          for k in ("rotation_deg", "translation_mm"))
    ok, reason = gates.verdict([gates.gate_spread(spread_r, spread_t, cfg.gates),
                                gates.gate_robust_mean(w, len(good)),
                                _other_mode_hint(captures, results, spread_r, spread_t, cfg)])
    q = {"ok": ok, "reason": reason, "n_used": len(good), "n_captures": len(results),
         "weights": [round(float(v), 3) for v in w],
         "spread_rotation_deg": round(spread_r, 4), "spread_translation_mm": round(spread_t, 3),
         "uncertainty": (combined_uncertainty([r.X for r in good]) if len(good) > 1
                         else good[0].quality.get("uncertainty"))}
    gt = captures[0].ground_truth
    error = transform_errors(X, next(iter(gt.values()))) if gt else None
    return CalibrationResult(captures[0].mode, X, good[0].T_cam_base, q, timing, error,
                             extra=extra, config=cfg.to_dict())
