"""Typed, frozen configuration of the calibration pipeline, one dataclass per stage.

``CalibrationConfig`` holds a :class:`DetectionConfig`, a :class:`RegistrationConfig` and
a :class:`GateConfig` (the trust thresholds of :mod:`lrbo_lib.quality`). Every value the
pipeline uses is here; a result's JSON carries ``config.to_dict()`` so that it can be
re-run from its file (``CalibrationConfig.from_dict(doc["config"])`` or
``lrbo calibrate --config FILE.yaml``). Lengths are metres, angles degrees where the name
says ``_deg``.

Quick overrides by field name, whatever the stage::

    cfg = CalibrationConfig().replace(method="learned", min_fitness=0.3)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["DetectionConfig", "RegistrationConfig", "GateConfig", "CalibrationConfig",
           "METHODS", "DETECTORS", "DEVICES"]

#: Registration methods: lrbo's axis-constrained yaw search (default), the learned matcher,
#: and the classical baselines (FPFH + RANSAC + ICP, FGR + ICP, plain ICP).
METHODS = ("yaw-search", "fpfh-ransac", "learned", "fgr-fpfh", "icp")
#: Base detectors: the learned one (the default, the better of the two in
#: benchmarks/detection.py and benchmarks/single_shot.py) and the geometric circle detector.
DETECTORS = ("learned", "geometric")
DEPTH_ASSOCIATIONS = ("ray", "nearest")
#: Where the learned networks run: "cpu" (NumPy, no torch import), "cuda", or "auto".
DEVICES = ("cpu", "cuda", "auto")


@dataclass(frozen=True)
class DetectionConfig:
    #: clouds larger than this are stride-subsampled to it before anything else (a 7 M
    #: point cloud then costs little more than a 640 x 480 frame; quality reports the count)
    max_cloud_points: int = 1_000_000
    #: "learned" falls back to "geometric" (said in the quality report) for a robot
    #: without trained detection weights
    detector: str = "learned"
    #: geometric detector: circle candidates kept
    max_circles: int = 8
    #: learned detector: proposals fitted, score needed, early-stop score
    max_proposals: int = 4
    score_threshold: float = 0.5
    stop_score: float = 0.97
    #: learned detector: candidates scoring at least this share of the best are kept
    keep_score_ratio: float = 0.5
    #: learned detector: when it finds no base in the cloud as measured, it looks once more
    #: in a copy whose depths are averaged over this many nearest neighbours (a camera far
    #: noisier than the training cell's; the ROI is still cut from the measured cloud and
    #: the quality report says so); 0 turns the second look off. Simulated, eye-to-hand,
    #: 2x the default depth noise: 1 of 13 visible bases missed without it, 0 with it; 3x:
    #: 6 of 13 and 3 of 13; no false detection on 30 robot-free scenes either way
    smoothed_retry_neighbours: int = 16
    #: the ROI cylinder is the posed model's radius / height plus this margin
    roi_margin_m: float = 0.03
    #: ROI points must be this far above the support plane
    min_height_m: float = 0.01
    #: where the networks run (see DEVICES)
    device: str = "cpu"


@dataclass(frozen=True)
class RegistrationConfig:
    method: str = "yaw-search"
    #: detected candidates (best shape signature first) given to the registration
    max_candidates: int = 8
    #: ... of which the learned matcher tries this many
    learned_candidates: int = 3
    #: the ROI is registered on an even stride of at most this many points
    max_roi_points: int = 200_000
    #: final refinement: scan points within this distance of the aligned model
    final_trim_m: float = 0.01
    final_voxel_m: float = 0.002
    final_max_points: int = 8000
    icp_final: tuple = ((0.006, 30), (0.003, 30))
    #: the base's mounting surface joins the last ICP stage
    use_support_plane: bool = True
    support_radius_m: tuple = (0.10, 0.35)
    support_max_points: int = 4000
    min_support_points: int = 200
    #: the forearm (the first link beyond the reference), posed by the full joint state,
    #: joins the last ICP stage and the depth fit when at least min_forearm_points scan
    #: points lie within final_trim_m of it: a long lever for the yaw, which the base's
    #: near-cylinder leaves loose at range. It assumes the nominal kinematics place it to
    #: about a millimetre (simulated eye-to-hand at 0.95-1.2 m: benchmarks/FAULTS_LOG.md). When the
    #: cloud needs a depth correction the fit is redone without it (it was picked in the
    #: uncorrected cloud)
    fit_forearm: bool = True
    forearm_max_points: int = 3000
    min_forearm_points: int = 300
    #: inlier distance of the reported fitness / overlap / RMSE
    quality_inlier_m: float = 0.005
    #: the camera's depth model z' = s z + o: "auto" estimates s (and o, with
    #: fit_depth_offset) against the base geometry and corrects the cloud when the estimate
    #: differs from 1 (0 mm) by more than its 1-sigma; "fixed" assumes a perfect camera; a
    #: number is a known scale s (with depth_offset_m as o), applied before anything else
    depth_scale: str | float = "auto"
    fit_depth_offset: bool = True
    depth_offset_m: float = 0.0
    #: the depth fit's ICP (max correspondence distance m, iterations) and point budget
    depth_schedule: tuple = ((0.004, 10), (0.003, 15))
    depth_max_points: int = 8000
    #: the windows of depth_schedule grow like the depth noise, (range / depth_window_range_m)^2
    #: beyond that range, up to depth_window_max_grow (1: fixed windows; 3 mm missed the tails)
    depth_window_range_m: float = 0.8
    depth_window_max_grow: float = 2.5
    #: "ray" (the default): the first hit of each point's ray on the model's meshes (the
    #: noise kept out of the scale's regressor); "nearest": the nearest sample (biased)
    depth_association: str = "ray"
    #: the per-axis lateral fit also fits the principal point's shift (the rays' turn,
    #: quality.principal_shift_deg), checked by GateConfig.max_principal_shift_deg
    fit_principal_point: bool = True
    #: depth_scale fixed or given: the held model is flagged when the depth fit finds a
    #: further model that is significant (as auto would apply it) and moves the base's depth
    #: by more than this (mm), or is implausible
    depth_check_mm: float = 2.0
    #: the correction applies when s differs from 1 (o from 0) by more than 2 x max(its
    #: 1-sigma, this floor); beyond max_depth_* the model is implausible and flagged
    depth_scale_floor: float = 0.001
    depth_offset_floor_m: float = 0.001
    #: ... floors that hold up to this camera-to-base range and grow with its square beyond
    #: (0.3% / 3 mm at 1.04 m)
    depth_floor_range_m: float = 0.6
    #: a fitted scale that changes the base's depth by more than this (mm) while the offset
    #: cancels over half of it is ambiguous (scale and offset trade off): flagged, not applied
    depth_cancel_mm: float = 4.0
    #: model selection (fit_depth_offset): the offset is kept only when |o| exceeds this
    #: many of its floored 1-sigma; otherwise the scale alone is refitted (scale and offset
    #: trade off at one range, so the two-parameter scale is 2-4x noisier). On 12 simulated
    #: eye-to-hand seeds at 0.75-1.15 m, scale faults fitted |o| <= 7.3 mm and +-15 mm
    #: offsets >= 11.7 mm, against 2.5 sigma = 5.1 / 7.1 / 8.7 mm at 0.86 / 1.01 / 1.12 m
    depth_offset_select_sigma: float = 2.5
    #: ... and an offset kept by that selection but below this many floored 1-sigma is
    #: ambiguous (flagged, not applied): on 20 simulated eye-to-hand seeds a 3% scale at
    #: 1.01 m fitted 1.041 / -11.2 mm (4.0 sigma) and was 7.8 mm wrong, while the +-15 / +20
    #: mm offset faults fitted 2.9-21 sigma (6 of 60, at 0.92-1.12 m, fall below 5)
    depth_offset_confident_sigma: float = 5.0
    #: the scale-only model is applied when |s - 1| > max(its 1-sigma, this floor x
    #: max(1, range / depth_floor_range_m)): its spread grows about linearly with range (12
    #: simulated seeds, benchmarks/depth_scale.py: median 0.04 / 0.07 / 0.08%, max 0.16 /
    #: 0.16 / 0.20% below 0.8 / at 0.8-1.0 / at 1.0-1.2 m). 0.07% corrected 7 of 50 clean
    #: eye-in-hand captures by their noise (median error 0.208 -> 0.258 mm), 0.1% none; a
    #: range^2 growth left 0.5% at 1.12-1.15 m uncorrected (5.5 mm reported ok)
    depth_scale_only_floor: float = 0.001
    #: a correction the fit asks for is applied only up to this camera-to-base range;
    #: beyond it the result is flagged (12 simulated seeds at 1.0-1.15 m, benchmarks/
    #: depth_scale.py: scale-only estimates up to 0.37% off, and 3 of 40 answers 5.3-6.5
    #: mm off with a predicted error of 1.9-2.2 mm; up to 1.0 m: max 0.18%, 1.9 mm)
    max_depth_correction_range_m: float = 1.0
    #: a correction applied at less than this many times its threshold is a weak decision:
    #: its move of X is added to the predicted error (a 1%-scale / -9 mm-offset camera at
    #: 0.98 m, second simulated cell: a 1.0x scale-only correction moved X 2.6 mm the wrong
    #: way, 6.7 mm off with 2.9 mm predicted)
    depth_weak_margin: float = 2.0
    max_depth_scale_error: float = 0.05
    max_depth_offset_m: float = 0.03
    #: the camera's low-frequency depth error, read from the depth fit's residuals
    #: (lrbo_lib.registration.depth.correlated_field_covariance): cells of this many degrees
    #: of viewing angle, correlated over the field's scale (about a structured-light
    #: camera's wobble; the simulated cell's field has a node every 4.6 degrees)
    depth_field_cell_deg: float = 4.0
    depth_field_scale_deg: float = 5.0
    device: str = "cpu"


@dataclass(frozen=True)
class GateConfig:
    min_roi_points: int = 300
    min_fitness: float = 0.2
    min_overlap: float = 0.25
    max_inlier_rmse_m: float = 0.0032
    min_yaw_margin: float = 0.04
    #: methods without the axis constraint: the base must stand on the detected plane
    max_axis_tilt_deg: float = 5.0
    max_plane_offset_m: float = 0.02
    #: ... and agree with the axis-constrained search on the same detections
    cross_check: bool = True
    cross_check_max_deg: float = 2.0
    cross_check_max_m: float = 0.01
    #: such a method failing a gate: report the better of it and the axis search (flagged)
    fallback: bool = True
    #: beyond this the result is flagged; within it the predicted-error gate decides (the
    #: labelled fault set accepts the same answers with 1.15 m .. 3 m here; 1.25 m is the
    #: edge of the simulated cell's camera range, where that gate was chosen)
    max_base_distance_m: float = 1.25
    #: consistency checks (lrbo_lib.consistency) run on at most this many fit points
    check_max_points: int = 2000
    #: a mirrored (left-handed) cloud: the mirrored model scores at least this share of the
    #: model's score (clean simulated captures: at most 0.36; mirrored: above 1.0), or an
    #: organised cloud's pixel order runs right to left on more than max_reversed_order
    mirror_score_ratio: float = 0.8
    max_reversed_order: float = 0.9
    #: a mirror-symmetric pose (mirror within this factor of the model) is accepted only if
    #: at most max_righthanded_order of an organised cloud's pixel order is reversed (gate_mirror)
    mirror_ambiguous_ratio: float = 1.1
    max_righthanded_order: float = 0.05
    #: part consistency: the base link's bolt pattern prefers another yaw by at least this
    #: (with at least base_yaw_min_gain more of its points fitted), or the upper arm alone /
    #: the base and shoulder alone turn by more than max_part_rotation_deg
    max_base_yaw_deg: float = 6.0
    base_yaw_min_gain: float = 0.02
    #: ... or its fine estimate (point-to-plane on the base link alone) turns by more than
    #: max(this, base_yaw_sigmas x its 1-sigma): θ1 a few degrees off, which the grid above
    #: does not see (chosen on clean and θ1-faulted simulated captures: FAULTS_LOG, stop 36)
    max_base_yaw_fine_deg: float = 1.2
    base_yaw_sigmas: float = 4.5
    #: eye-to-hand: flag a result whose base link is too hidden for its own yaw to be
    #: measured (θ1 then goes unchecked: a third and a fourth simulated cell passed θ1 +3°,
    #: -5° and +10° that way); False trusts joints_rad for θ1 there
    require_base_yaw_check: bool = True
    #: eye-to-hand: flag a capture without tcp_pose (θ1 then is checked only modulo the
    #: base's 90° symmetry; lrbo_lib.quality.gate_tcp_pose); False trusts joints_rad
    require_tcp_pose: bool = True
    max_part_rotation_deg: float = 5.0
    #: the forearm in the fit (fit_forearm) fits its points alone better than where the
    #: joints put it by more than this RMS (mm; consistency.forearm_move), or θ3 read from
    #: the cloud (consistency.elbow_bend) is off by more than max(floor, sigmas x 1-sigma):
    #: θ2/θ3 do not belong to the cloud, and the forearm pulled the fit (FAULTS_LOG stop 42)
    max_forearm_move_mm: float = 1.5
    max_elbow_bend_deg: float = 1.0
    elbow_bend_sigmas: float = 4.0
    #: every method: the final base axis against the normal of the plane the base was
    #: detected on, and its height above it (lrbo_lib.quality.gate_standing)
    max_standing_tilt_deg: float = 2.5
    max_standing_offset_m: float = 0.01
    #: free space: the forearm and wrists posed by the joints; flagged when at least this
    #: many of their surface points (8 mm apart) are seen through, and this share of those
    #: in view (clean simulated captures: at most 0.07 of 57)
    min_free_space_violations: int = 30
    max_free_space_fraction: float = 0.5
    free_space_max_points: int = 80000
    #: plausible camera poses: eye-in-hand |t(T_flange_cam)| at most max_flange_cam_m and at
    #: least min_flange_cam_m (nearer, no camera fits: the cloud is in the flange's frame
    #: already); eye-to-hand: on the robot's side of its mounting surface, outside the base,
    #: within max_camera_range_m
    max_flange_cam_m: float = 0.3
    min_flange_cam_m: float = 0.01
    #: eye-in-hand: X within this of the identity's rotation (deg) and of the flange's axis
    #: (m) is a tool (TCP) frame's offset, not a camera: the cloud is in that frame (0: off)
    tool_frame_max_deg: float = 0.25
    tool_frame_max_off_axis_m: float = 0.0015
    max_camera_range_m: float = 3.0
    #: the final fit's predicted 1-sigma error of X (from its covariance; depth_scale auto),
    #: at most 2.5 mm: twice the prediction within the 5 mm a right answer may be off. The
    #: true error is about Gaussian about the prediction (true / predicted: median 0.5, and
    #: a tail to 2-2.3 in a few hundred clean captures), so a 1-sigma limit of 2.8 mm passed
    #: answers 1.8 sigma out: a clean capture from a camera whose depth error is all
    #: low-frequency (no random noise: an SDK's smoothing), 1.18 m away, 5.98 mm off with
    #: 2.64 mm predicted (eye-to-hand seed 1241; benchmarks/FAULTS_LOG.md, "2026-12-24,
    #: stop 35"). 2.8 mm from 2026-12-24 (a default-camera capture 5.83 mm off with 2.87
    #: passed 3.0), 3.0 mm before
    max_predicted_rotation_deg: float = 0.3
    max_predicted_translation_mm: float = 2.5
    #: ... and where the fit's depth correction was applied (the same limit since
    #: 2026-12-24, stop 35; it was the tighter one). There the true error runs further past
    #: the prediction (true / predicted on the labelled rows: p90 1.52, p99 2.17, against
    #: 1.07 / 1.55 uncorrected), and one such answer, 5.6 mm off with a predicted 2.84 mm,
    #: passed 3.0 mm (benchmarks/depth_faults_wide.py; benchmarks/FAULTS_LOG.md)
    max_predicted_translation_corrected_mm: float = 2.5
    #: the predicted error is the larger of the sandwich's (independent depth noise) and the
    #: one the low-frequency depth error seen in the residuals gives (a camera whose error
    #: is mostly smooth: the sandwich alone said 0.4-1.3 mm where X was 3-8 mm off,
    #: benchmarks/correlated_depth.py); False: the sandwich's alone (before 2026-12-22)
    depth_field_error: bool = True
    #: the links' placement against the nominal model (lrbo_lib.kinematic_doubt): 1-sigma
    #: per axis (mm, deg) of joint 1's link and of each later one, taken from public UR
    #: calibration files; the inflation calibrates the linear propagation on simulated arms
    #: (benchmarks/arm_nuisance.py). Reported as predicted_error_kinematic; the
    #: predicted-error gate takes it in (in quadrature) with gate_kinematic True, or "auto":
    #: unless the capture says its links are exactly the nominal ones (a simulated capture
    #: without kinematic deltas, whose meshes the simulator posed by the nominal chain)
    kinematic_sigma_first: tuple = (0.2, 0.02)
    kinematic_sigma_links: tuple = (0.3, 0.1)
    kinematic_inflation: float = 1.5
    gate_kinematic: bool | str = "auto"
    #: a depth correction that was applied with an offset must have the offset the mounting
    #: surface shows (scale-only corrections are not checked: one at 0.72 m, right, was
    #: flagged by a surface reading +11.5 +- 2.4 mm, and the check caught no wrong answer
    #: among them on the labelled sets)
    #: (lrbo_lib.surface_offset: focal lengths that are off pass for an offset on the base
    #: alone): they may differ by the floor (mm) or sigmas x their combined 1-sigma (the
    #: surface's times the inflation), whichever is larger; the surface is the band of
    #: surface_offset_band_m about the base's z = 0 plane. The inflation: the surface's
    #: cell-scatter sigma fell short by 1.5-2x on simulated cameras (a smooth depth error
    #: spans neighbouring cells); 1.5 flagged two right offset corrections (of 219 with a
    #: surface offset, cell B) and left 15 wrong answers ok where 2.0 left 20
    #: (benchmarks/FAULTS_LOG.md)
    check_surface_offset: bool = True
    #: the camera's lateral scale (focal lengths), fitted with the depth scale and offset
    #: (registration.depth, fit_lateral; lrbo_lib.intrinsics): flag when |k - 1| exceeds
    #: max(this, lateral_scale_sigmas x its 1-sigma); inf turns it off. Chosen on the labelled
    #: fault sets, the single shots, the focal sweeps and correlated_depth (stop 37; clean
    #: smooth-error cameras read k up to 1.37% off, focal lengths 2% off read 1.0148:
    #: benchmarks/FAULTS_LOG.md). The same limit holds for k_x - k_y (fx vs fy)
    max_lateral_scale_error: float = 0.014
    lateral_scale_sigmas: float = 4.0
    #: the principal point's shift (deg per axis, atan(du / fx)): flagged beyond max(this,
    #: principal_shift_sigmas x its 1-sigma); inf turns it off. 10 px at fx 425 is 1.35 deg
    #: (3 sigma: 826 right / 6 wrong accepted of 1364 rows, 4: 827 / 11; stop 40's sweep)
    max_principal_shift_deg: float = 0.5
    principal_shift_sigmas: float = 3.0
    surface_offset_floor_mm: float = 5.0
    surface_offset_sigmas: float = 3.0
    surface_offset_inflation: float = 1.5
    surface_offset_band_m: float = 0.04
    #: ... and only where the surface reads its offset to this 1-sigma (mm) or better: a
    #: pedestal's small top read +194 mm +- 20 mm and flagged two right corrections
    surface_offset_max_sigma_mm: float = 5.0
    #: several captures: the per-capture answers must agree this well
    max_spread_deg: float = 0.5
    max_spread_mm: float = 5.0


_STAGES = (("detection", DetectionConfig), ("registration", RegistrationConfig),
           ("gates", GateConfig))


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _tuple(v):
    return tuple(_tuple(x) for x in v) if isinstance(v, list) else v


def _stage_from_dict(cls, d, where):
    if not isinstance(d, dict):
        raise ValueError(f"config {where}: expected a mapping, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"config {where}: unknown key(s) {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(names))}")
    return cls(**{k: _tuple(v) for k, v in d.items()})


#: numeric fields that may be negative (a given depth offset)
_SIGNED = frozenset({"depth_offset_m"})
#: shares and scores (0-1): a value above 1 is a percentage given for a fraction
_FRACTIONS = frozenset({
    "score_threshold", "stop_score", "keep_score_ratio", "min_fitness", "min_overlap",
    "min_yaw_margin", "max_reversed_order", "max_righthanded_order", "base_yaw_min_gain",
    "max_free_space_fraction", "depth_scale_floor", "depth_scale_only_floor",
    "max_depth_scale_error", "max_lateral_scale_error"})
#: lengths that are tolerances (mm-sized, in metres): above TOLERANCE_MAX_M is a length
#: given in mm (``max_inlier_rmse_m: 3.2`` would make that gate pass every fit)
_TOLERANCES_M = frozenset({
    "roi_margin_m", "min_height_m", "final_trim_m", "final_voxel_m", "quality_inlier_m",
    "depth_offset_m", "depth_offset_floor_m", "max_depth_offset_m", "max_inlier_rmse_m",
    "max_plane_offset_m", "cross_check_max_m", "max_standing_offset_m",
    "surface_offset_band_m"})
#: (distance m, iterations) schedules: the distances are tolerances
_SCHEDULES = frozenset({"icp_final", "depth_schedule"})
TOLERANCE_MAX_M = 0.1
#: any other length (``_m``) above this is taken for millimetres; angles (``_deg``) above
#: 180 for a slip too
LENGTH_MAX_M = 20.0


def _plausible(name, x):
    """None, or why ``x`` is not a plausible value of field ``name`` (a unit slip). An
    infinite limit is a gate switched off on purpose and passes."""
    if math.isinf(x):
        return None
    if name in _FRACTIONS and x > 1:
        return f"a share from 0 to 1, not a percentage ({x:g}% is {x / 100:g})"
    tolerance = name in _TOLERANCES_M or name in _SCHEDULES
    limit = TOLERANCE_MAX_M if tolerance else LENGTH_MAX_M
    if (tolerance or name.endswith("_m")) and abs(x) > limit:
        return f"in metres, at most {limit:g} (lengths are metres: {x:g} mm is {x / 1000:g})"
    if name.endswith("_deg") and x > 180:
        return "in degrees, at most 180"
    return None


def _check_numbers(cfg) -> None:
    """Every number of every stage is a real number, and >= 0 unless in ``_SIGNED``: a NaN
    threshold would make its gate pass everything (``x < nan`` is false) or nothing. Values
    that can only be a unit slip (:func:`_plausible`) are refused as well."""
    for stage in (cfg.detection, cfg.registration, cfg.gates):
        for f in dataclasses.fields(stage):
            v = getattr(stage, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            # (value, whether it carries the field's unit): a schedule's iterations do not
            flat = [(x, f.name not in _SCHEDULES or j == 0) for e in vals
                    for j, x in enumerate(e if isinstance(e, tuple) else (e,))]
            for x, unit in flat:
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    continue
                if math.isnan(x) or (x < 0 and f.name not in _SIGNED):
                    raise ValueError(f"config {type(stage).__name__}.{f.name} must be a "
                                     f"number >= 0, got {v!r}")
                why = _plausible(f.name, x) if unit else None
                if why:
                    raise ValueError(f"config {type(stage).__name__}.{f.name} = {v!r} is not "
                                     f"plausible: it must be {why}")


@dataclass(frozen=True)
class CalibrationConfig:
    """The whole pipeline's configuration: one frozen dataclass per stage."""

    detection: DetectionConfig = field(default_factory=DetectionConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    gates: GateConfig = field(default_factory=GateConfig)

    def __post_init__(self):
        if self.registration.method not in METHODS:
            raise ValueError(f"unknown method {self.registration.method!r}; "
                             f"choose from {', '.join(METHODS)}")
        if self.detection.detector not in DETECTORS:
            raise ValueError(f"unknown detector {self.detection.detector!r}; "
                             f"choose from {', '.join(DETECTORS)}")
        ds = self.registration.depth_scale
        if not (ds in ("auto", "fixed") or (isinstance(ds, (int, float))
                                            and not isinstance(ds, bool) and 0.5 < ds < 2.0)):
            raise ValueError(f"depth_scale must be 'auto', 'fixed' or a number in (0.5, 2), "
                             f"got {ds!r}")
        if self.registration.depth_association not in DEPTH_ASSOCIATIONS:
            raise ValueError(f"unknown depth_association {self.registration.depth_association!r}"
                             f"; choose from {', '.join(DEPTH_ASSOCIATIONS)}")
        if self.gates.gate_kinematic not in (True, False, "auto"):
            raise ValueError(f"gate_kinematic must be true, false or 'auto', got "
                             f"{self.gates.gate_kinematic!r}")
        for name in ("kinematic_sigma_first", "kinematic_sigma_links"):
            v = getattr(self.gates, name)
            if not (isinstance(v, (tuple, list)) and len(v) == 2):
                raise ValueError(f"{name} must be (sigma_mm, sigma_deg), got {v!r}")
        _check_numbers(self)
        for stage in (self.detection, self.registration):
            if stage.device not in DEVICES:
                raise ValueError(f"unknown device {stage.device!r}; "
                                 f"choose from {', '.join(DEVICES)}")

    @property
    def method(self) -> str:
        return self.registration.method

    @property
    def detector(self) -> str:
        return self.detection.detector

    def replace(self, **overrides) -> CalibrationConfig:
        """A copy with fields changed by name (``method=``, ``detector=``, ``min_fitness=``,
        ...). Field names are unique across the stages except ``device``, which sets both
        network stages. Unknown names raise ValueError."""
        parts = {name: {} for name, _ in _STAGES}
        for key, value in overrides.items():
            hit = [name for name, cls in _STAGES
                   if key in {f.name for f in dataclasses.fields(cls)}]
            if key == "detector":
                hit = ["detection"]
            if key == "method":
                hit = ["registration"]
            if not hit:
                raise ValueError(f"unknown configuration field {key!r}")
            for name in hit:
                parts[name][key] = value
        return CalibrationConfig(**{name: dataclasses.replace(getattr(self, name), **parts[name])
                                    for name, _ in _STAGES})

    def to_dict(self) -> dict:
        """Nested plain dict (tuples as lists): JSON and YAML safe."""
        return {name: {k: _plain(v) for k, v in dataclasses.asdict(getattr(self, name)).items()}
                for name, _ in _STAGES}

    @classmethod
    def from_dict(cls, d: dict) -> CalibrationConfig:
        """Inverse of :meth:`to_dict`; missing keys keep their defaults, unknown ones raise."""
        if not isinstance(d, dict):
            raise ValueError(f"config: expected a mapping, got {type(d).__name__}")
        unknown = sorted(set(d) - {name for name, _ in _STAGES})
        if unknown:
            raise ValueError(f"config: unknown section(s) {', '.join(unknown)}; "
                             "known: detection, registration, gates")
        return cls(**{name: _stage_from_dict(c, d.get(name, {}), name) for name, c in _STAGES})

    @classmethod
    def from_yaml(cls, path) -> CalibrationConfig:
        """Read a YAML (or JSON) file holding :meth:`to_dict`'s layout, or a result JSON
        whose ``config`` field holds it."""
        import yaml

        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such configuration file")
        doc = yaml.safe_load(p.read_text()) or {}
        if isinstance(doc, dict) and "config" in doc and isinstance(doc["config"], dict):
            doc = doc["config"]
        try:
            return cls.from_dict(doc)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{p}: {e}") from None
