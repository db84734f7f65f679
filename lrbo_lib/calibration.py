"""Single-shot hand-eye calibration: detect, register, then solve I = A·X·B.

With ``A = T_base_flange`` (from the controller's ``tcp_pose`` or DH forward
kinematics), ``B = T_cam_base`` (from registration) and the unknown ``X``:

* eye-in-hand: ``X = T_flange_cam = inv(T_base_flange) @ inv(T_cam_base)``
* eye-to-hand: ``X = T_base_cam = inv(T_cam_base)``

Every result carries a quality report. ``quality["ok"]`` is False, with a reason,
whenever the answer should not be trusted (base not visible, too few points, low
overlap or fitness, ambiguous yaw, high residual).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .detection import (detect_base_geometric, detect_rois, radius_profile,
                        shape_signature_score, voxel_down)
from .registration import (alignment_quality, refine_icp, support_plane_model,
                           support_plane_points,
                           register_yaw_search)
from .learned_detection import detection_weights
from .robots import get_robot, reference_cloud
from .transforms import invert_transform, mean_transform, rotation_error_deg, transform_errors

__all__ = ["CalibrationConfig", "CalibrationResult", "calibrate_capture", "calibrate",
           "hand_eye_from_base_pose", "METHODS", "DETECTORS"]

#: Registration methods :func:`calibrate_capture` accepts: lrbo's axis-constrained yaw
#: search (default), the learned matcher, and the classical baselines of
#: benchmarks/registration.py (FPFH + RANSAC + ICP, FGR + ICP, plain ICP).
METHODS = ("yaw-search", "fpfh-ransac", "learned", "fgr-fpfh", "icp")
#: Base detectors :func:`calibrate_capture` accepts: the learned one (segmentation network +
#: model box fit + learned score, :mod:`lrbo_lib.learned_detection`; the default, the better
#: of the two in benchmarks/detection.py and benchmarks/single_shot.py) and the geometric
#: circle detector (support planes + base-radius circles, :mod:`lrbo_lib.detection`).
DETECTORS = ("learned", "geometric")


@dataclass
class CalibrationConfig:
    """Tunable thresholds (metres unless the name says otherwise)."""

    method: str = "yaw-search"
    #: "learned" falls back to "geometric" (said in the quality report) for a robot without
    #: trained detection weights
    detector: str = "learned"
    min_roi_points: int = 300
    min_fitness: float = 0.2
    min_overlap: float = 0.25
    max_inlier_rmse_m: float = 0.0032
    min_yaw_margin: float = 0.04
    max_candidates: int = 8
    learned_candidates: int = 3
    max_axis_tilt_deg: float = 5.0
    max_plane_offset_m: float = 0.02
    cross_check: bool = True
    #: when a method without the axis constraint fails a gate, also refine the
    #: axis-constrained answer and report the better fit (the result stays flagged)
    fallback: bool = True
    final_trim_m: float = 0.01
    icp_final: tuple = ((0.006, 30), (0.003, 30))
    final_max_points: int = 8000
    use_support_plane: bool = True
    support_radius_m: tuple = (0.10, 0.35)
    support_max_points: int = 4000
    max_base_distance_m: float = 1.15
    max_spread_deg: float = 0.5
    max_spread_mm: float = 5.0


@dataclass
class CalibrationResult:
    """Result of one (or a combined) calibration.

    X : (4, 4) the hand-eye transform: T_flange_cam (eye-in-hand) or T_base_cam
    T_cam_base : (4, 4) registration result (for a combined result: of the first capture)
    quality : dict with ok, reason, fitness, overlap, inlier_rmse_mm, n_roi_points, ...
    timing_s : per-stage wall-clock seconds
    error : rotation_deg / translation_mm of X against ground truth, if known
    """

    mode: str
    X: np.ndarray
    T_cam_base: np.ndarray
    quality: dict
    timing_s: dict
    error: dict | None = None
    roi_index: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return bool(self.quality.get("ok", False))

    @property
    def x_name(self) -> str:
        return "T_flange_cam" if self.mode == "eye-in-hand" else "T_base_cam"

    def to_dict(self) -> dict:
        d = {"mode": self.mode, self.x_name: self.X.tolist(),
             "T_cam_base": self.T_cam_base.tolist(), "quality": self.quality,
             "timing_s": self.timing_s}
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


def _radius_profile(robot, q):
    pts, _ = reference_cloud(robot, q, links=robot.reference_links[:2])
    return radius_profile(pts)


def _failed(capture, reason, timing, **quality):
    q = {"ok": False, "reason": reason, **quality}
    nan = np.full((4, 4), np.nan)
    return CalibrationResult(capture.mode, nan, nan, q, timing)


def _detect_learned(capture, roi_radius_m, roi_height_m):
    """The learned detector's boxes as detection candidates (axis foot, plane normal, ROI)."""
    from .detection import BaseCandidate, DetectionResult
    from .learned_detection import detect_base_learned

    t0 = time.perf_counter()
    res = detect_base_learned(capture.points_cam, capture.robot)
    if not res.ok:
        return DetectionResult(False, res.reason, time_s=time.perf_counter() - t0)
    cands = [BaseCandidate(d.centre_cam, d.normal_cam, np.zeros(0, np.int64), d.score, 0)
             for d in res.detections if d.score >= 0.5 * res.best.score]
    for c, roi in zip(cands, detect_rois(capture.points_cam, cands, roi_radius_m,
                                         roi_height_m)):
        c.roi_index = roi
    return DetectionResult(True, "", cands, [d.plane for d in res.detections[:len(cands)]],
                           time.perf_counter() - t0)


def calibrate_capture(capture, config: CalibrationConfig | None = None) -> CalibrationResult:
    """Calibrate from one capture (see :class:`lrbo_lib.capture.Capture`).

    Never raises for a bad scene: a result with ``quality["ok"] = False`` and NaN
    transforms is returned instead, with the reason.
    """
    cfg = config or CalibrationConfig()
    if cfg.method not in METHODS:
        raise ValueError(f"unknown method {cfg.method!r}; choose from {', '.join(METHODS)}")
    if cfg.detector not in DETECTORS:
        raise ValueError(f"unknown detector {cfg.detector!r}; choose from {', '.join(DETECTORS)}")
    timing = {}
    t0 = time.perf_counter()
    robot = get_robot(capture.robot)
    model, normals = reference_cloud(robot, capture.joints_rad)
    radial = np.linalg.norm(model[:, :2], axis=1)
    timing["model"] = time.perf_counter() - t0
    t = time.perf_counter()
    profile = _radius_profile(robot, capture.joints_rad)
    detector, detector_note = cfg.detector, ""
    if detector == "learned" and not detection_weights(robot.name).is_file():
        detector = "geometric"
        detector_note = (f"no learned detection weights for {robot.name} "
                         f"({detection_weights(robot.name).name}); the geometric detector ran")
    if detector == "learned":
        det = _detect_learned(capture, float(radial.max()) + 0.03,
                              float(model[:, 2].max()) + 0.03)
    else:
        det = detect_base_geometric(capture.points_cam, radius_profile_m=profile,
                                    roi_radius_m=float(radial.max()) + 0.03,
                                    roi_height_m=float(model[:, 2].max()) + 0.03,
                                    max_candidates=8)
    timing["detection"] = time.perf_counter() - t
    if not det.ok:
        return _failed(capture, det.reason, timing, n_roi_points=0, detector=detector,
                       **({"detector_note": detector_note} if detector_note else {}))
    t = time.perf_counter()
    P = capture.points_cam
    cands = [c for c in det.candidates if len(c.roi_index) >= cfg.min_roi_points]
    rr, hh = float(radial.max()) + 0.03, float(model[:, 2].max()) + 0.03
    sig = [shape_signature_score(P, c, c.roi_index, model, roi_radius_m=rr, roi_height_m=hh)
           for c in cands]
    order = np.argsort(sig)[::-1]
    by_circle = sorted(range(len(cands)), key=lambda i: -cands[i].score)
    cands = [cands[i] for i in order[: cfg.max_candidates]]
    housing = [det.candidates[i] for i in by_circle[:2]] if cands else []
    if not cands:
        timing["registration"] = time.perf_counter() - t
        return _failed(capture, f"too few points on the base (< {cfg.min_roi_points})", timing,
                       n_roi_points=int(max(len(c.roi_index) for c in det.candidates)))
    def axis_search():
        # each circle is either the base itself or the shoulder-lift housing, which
        # looks like a base-sized cylinder from many viewpoints (see registration.py)
        off = robot.link_transforms(robot.reference_q(capture.joints_rad))["upper_arm_link"]
        off = np.array([off[0, 3], off[1, 3], 0.0])
        wide = detect_rois(P, housing, rr + np.linalg.norm(off), hh)
        hyps = [(P[c.roi_index], c.centre_cam, c.normal_cam) for c in cands]
        hyps += [(P[w], c.centre_cam, c.normal_cam, off) for c, w in zip(housing, wide)]
        reg = register_yaw_search(hyps, model, normals)
        if reg.candidate < len(cands):
            return reg, cands[reg.candidate]
        c = housing[reg.candidate - len(cands)]
        return reg, type(c)(c.centre_cam, c.normal_cam, wide[reg.candidate - len(cands)],
                            c.score, c.n_band_points)

    if cfg.method == "yaw-search":
        reg, cand = axis_search()
    else:
        from .registration import PAIR_METHODS

        pair_name = {"learned": "learned+icp", "fpfh-ransac": "fpfh-ransac+icp",
                     "fgr-fpfh": "fgr-fpfh+icp", "icp": "icp"}[cfg.method]

        def register(pts, c):  # camera-frame ROI: the sensor is at the origin
            if cfg.method == "learned":
                from .learned_registration import register_learned

                # the detected support plane rules out upside-down fits
                return register_learned(pts, model, normals, up_src=c.normal_cam)
            return PAIR_METHODS[pair_name](pts, model, normals, np.zeros(3))
        pool = cands[: cfg.learned_candidates] if cfg.method == "learned" else cands
        best = None
        for c in pool:
            r = register(P[c.roi_index], c)
            if best is None or r.fitness * r.overlap > best[0].fitness * best[0].overlap:
                best = (r, c)
        reg, cand = best
    timing["registration"] = time.perf_counter() - t
    # final refinement on the points that belong to the aligned model
    t = time.perf_counter()
    from scipy.spatial import cKDTree

    tree = cKDTree(model)

    def finalise(T_init, cand):
        T_base_cam = invert_transform(T_init)
        d, _ = tree.query(P[cand.roi_index] @ T_base_cam[:3, :3].T + T_base_cam[:3, 3],
                          distance_upper_bound=cfg.final_trim_m)
        roi_idx = cand.roi_index[np.isfinite(d)]
        fine, _ = voxel_down(P[roi_idx], 0.002)
        if len(fine) > cfg.final_max_points:  # deterministic stride subsample
            fine = fine[:: int(np.ceil(len(fine) / cfg.final_max_points))]
        T = refine_icp(fine, model, normals, T_init, schedule=cfg.icp_final[:-1],
                       tree=tree, max_points=len(fine))
        n_plane = 0
        if cfg.use_support_plane:
            # the base stands on its mounting surface (base z = 0): a large, well-measured
            # plane that pins the two tilt angles and the height far better than the base
            plane_idx, _ = support_plane_points(P, det.planes, T, radius_m=cfg.support_radius_m)
            if len(plane_idx) >= 200:
                table = P[plane_idx]
                if len(table) > cfg.support_max_points:
                    table = table[:: int(np.ceil(len(table) / cfg.support_max_points))]
                tm, tn = support_plane_model(cfg.support_radius_m)
                T = refine_icp(np.vstack([fine, table]), np.vstack([model, tm]),
                               np.vstack([normals, tn]), T, schedule=cfg.icp_final[-1:],
                               max_points=len(fine) + len(table))
                n_plane = len(table)
        if not n_plane:
            T = refine_icp(fine, model, normals, T, schedule=cfg.icp_final[-1:],
                           tree=tree, max_points=len(fine))
        return T, roi_idx, fine, n_plane

    T_cam_base, roi_idx, fine, n_plane = finalise(reg.T_cam_base, cand)
    gate_reasons, gate_quality = [], {}
    if cfg.method != "yaw-search":
        # methods without the axis constraint can fit the model upside down or on
        # other geometry: the registered base must stand on the detected support plane
        n = np.asarray(cand.normal_cam, dtype=np.float64)
        tilt = float(np.degrees(np.arccos(np.clip(T_cam_base[:3, 2] @ n, -1.0, 1.0))))
        offset = float((T_cam_base[:3, 3] - np.asarray(cand.centre_cam)) @ n)
        gate_quality["axis_tilt_deg"] = round(tilt, 2)
        check = None
        if tilt > cfg.max_axis_tilt_deg or abs(offset) > cfg.max_plane_offset_m:
            gate_reasons.append(f"registered base does not stand on the detected support plane "
                                f"(axis tilt {tilt:.1f} deg, height offset {1000 * offset:.0f} mm)")
        elif cfg.cross_check:
            # an independent answer: lrbo's axis-constrained search on the same detections
            check = axis_search()
            d_rot = float(rotation_error_deg(check[0].T_cam_base, T_cam_base))
            d_t = float(np.linalg.norm(check[0].T_cam_base[:3, 3] - T_cam_base[:3, 3]))
            gate_quality["cross_check_deg"] = round(d_rot, 3)
            if d_rot > 2.0 or d_t > 0.01:
                gate_reasons.append(f"the axis-constrained search on the same detections "
                                    f"disagrees ({d_rot:.1f} deg, {1000 * d_t:.0f} mm): "
                                    "ambiguous fit")
        if gate_reasons and cfg.fallback:
            # keep whichever answer fits the model better; it stays flagged
            check = check or axis_search()
            alt = finalise(check[0].T_cam_base, check[1])
            q1 = alignment_quality(fine, model, normals, T_cam_base, inlier_m=0.005, tree=tree)
            q2 = alignment_quality(alt[2], model, normals, alt[0], inlier_m=0.005, tree=tree)
            if q2["fitness"] * q2["overlap"] > q1["fitness"] * q1["overlap"]:
                T_cam_base, roi_idx, fine, n_plane = alt
                reg, cand = check
                gate_quality["reported"] = "axis-constrained"
            else:
                gate_quality["reported"] = cfg.method
            gate_reasons.append(f"reporting the better-fitting answer "
                                f"({gate_quality['reported']})")
    qa = alignment_quality(fine, model, normals, T_cam_base, inlier_m=0.005, tree=tree)
    timing["refine"] = time.perf_counter() - t
    timing["total"] = time.perf_counter() - t0
    quality = {"fitness": round(reg.fitness, 4), "overlap": round(qa["overlap"], 4),
               "inlier_rmse_mm": round(1000 * qa["inlier_rmse_m"], 3),
               "n_roi_points": int(len(roi_idx)), "yaw_margin": round(reg.yaw_margin, 4),
               "n_support_plane_points": int(n_plane),
               "detection_score": round(cand.score, 3), "n_candidates": len(det.candidates),
               "method": cfg.method, "detector": detector, **gate_quality}
    if detector_note:
        quality["detector_note"] = detector_note
    reasons = []
    if len(roi_idx) < cfg.min_roi_points:
        reasons.append(f"too few base points ({len(roi_idx)} < {cfg.min_roi_points})")
    if reg.fitness < cfg.min_fitness:
        reasons.append(f"low fitness {reg.fitness:.2f} < {cfg.min_fitness}")
    if qa["overlap"] < cfg.min_overlap:
        reasons.append(f"low overlap {qa['overlap']:.2f} < {cfg.min_overlap}")
    if qa["inlier_rmse_m"] > cfg.max_inlier_rmse_m:
        reasons.append(f"high inlier RMSE {1000 * qa['inlier_rmse_m']:.2f} mm")
    dist = float(np.linalg.norm(T_cam_base[:3, 3]))
    quality["base_distance_m"] = round(dist, 3)
    if dist > cfg.max_base_distance_m:
        # depth noise grows with z^2; a rotation error of a few tenths of a degree then
        # moves the camera position in the base frame by more than 5 mm (lever arm)
        reasons.append(f"base {dist:.2f} m from the camera (> {cfg.max_base_distance_m} m): "
                       "expected camera-position error above 5 mm, move the camera closer")
    if cfg.method == "yaw-search" and reg.yaw_margin < cfg.min_yaw_margin:
        reasons.append(f"ambiguous yaw (margin {reg.yaw_margin:.3f} < {cfg.min_yaw_margin})")
    reasons += gate_reasons
    quality["ok"] = not reasons
    quality["reason"] = "; ".join(reasons)
    X = hand_eye_from_base_pose(capture.mode, T_cam_base, capture.T_base_flange())
    error = None
    gt = capture.ground_truth
    if gt:
        error = transform_errors(X, gt["T_flange_cam" if capture.mode == "eye-in-hand"
                                     else "T_base_cam"])
    return CalibrationResult(capture.mode, X, T_cam_base, quality, timing, error, roi_idx,
                             extra={"simulated": bool(capture.meta.get("simulated", False))})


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
        return calibrate_capture(captures[0], config)
    it = captures
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(captures, desc="calibrating", unit="capture")
    results = [calibrate_capture(c, cfg) for c in it]
    good = [r for r in results if r.ok]
    per = [{"source": c.source, "ok": r.ok, "reason": r.quality["reason"], "error": r.error}
           for c, r in zip(captures, results)]
    timing = {"total": float(sum(r.timing_s.get("total", 0.0) for r in results))}
    if not good:
        q = {"ok": False, "reason": "no capture gave a trusted result", "n_used": 0,
             "n_captures": len(results)}
        nan = np.full((4, 4), np.nan)
        return CalibrationResult(captures[0].mode, nan, nan, q, timing,
                                 extra={"per_capture": per, "per_capture_results": results,
                                    "simulated": bool(captures[0].meta.get("simulated"))})
    X, w = mean_transform([r.X for r in good])
    spread = [transform_errors(r.X, X) for r in good]
    spread_r = float(np.median([s["rotation_deg"] for s in spread]))
    spread_t = float(np.median([s["translation_mm"] for s in spread]))
    reasons = []
    if spread_r > cfg.max_spread_deg or spread_t > cfg.max_spread_mm:
        reasons.append(f"captures disagree (median spread {spread_r:.2f} deg / {spread_t:.1f} mm):"
                       " same camera mounting?")
    if np.sum(w > 0.5) < max(1, len(good) // 2 + (len(good) > 1)):
        reasons.append("robust mean rejected most captures")
    q = {"ok": not reasons, "reason": "; ".join(reasons), "n_used": len(good),
         "n_captures": len(results),
         "weights": [round(float(v), 3) for v in w],
         "spread_rotation_deg": round(float(np.median([s["rotation_deg"] for s in spread])), 4),
         "spread_translation_mm": round(float(np.median([s["translation_mm"] for s in spread])), 3)}
    error = None
    gt = captures[0].ground_truth
    if gt:
        error = transform_errors(X, next(iter(gt.values())))
    return CalibrationResult(captures[0].mode, X, good[0].T_cam_base, q, timing, error,
                             extra={"per_capture": per, "per_capture_results": results,
                                    "simulated": bool(captures[0].meta.get("simulated"))})
