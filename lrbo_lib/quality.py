"""Trust gates of a calibration: each one a function returning its reason ('' = passed).

A calibration is reported ``ok`` only when every gate passes; the reasons of the failed
ones are joined into ``quality["reason"]``. The thresholds are the fields of
:class:`lrbo_lib.config.GateConfig`.
"""

from __future__ import annotations

import re

import numpy as np

from .config import GateConfig
from .conventions import tool_frame_answer
from .intrinsics import gate_lateral_scale, gate_principal_point, lateral_limit
from .transforms import rotation_error_deg

__all__ = ["gate_roi_points", "gate_fitness", "gate_overlap", "gate_inlier_rmse",
           "gate_base_distance", "gate_yaw_margin", "gate_support_plane", "gate_cross_check",
           "gate_spread", "gate_robust_mean", "gate_mirror", "gate_parts", "gate_standing", "gate_free_space", "gate_camera_pose", "gate_tcp_pose",
           "gate_predicted_error", "gate_forearm", "theta1_resolution", "theta3_resolution", "lateral_limit", "gate_lateral_scale", "gate_principal_point",
           "verdict", "refusal_summary", "depth_model_verdict", "depth_model_margin", "APPLY", "IMPLAUSIBLE",
           "WITHIN_VERDICTS", "AMBIGUOUS_VERDICTS", "CANCEL", "UNCLEAR_OFFSET", "TOO_FAR", "FAR_RANGE_M"]


def gate_roi_points(n_points: int, cfg: GateConfig) -> str:
    if n_points < cfg.min_roi_points:
        return f"too few base points ({n_points} < {cfg.min_roi_points})"
    return ""


def gate_fitness(fitness: float, cfg: GateConfig) -> str:
    if not fitness >= cfg.min_fitness:
        return f"low fitness {fitness:.2f} < {cfg.min_fitness}"
    return ""


def gate_overlap(overlap: float, cfg: GateConfig) -> str:
    if not overlap >= cfg.min_overlap:
        return f"low overlap {overlap:.2f} < {cfg.min_overlap}"
    return ""


def gate_inlier_rmse(rmse_m: float, cfg: GateConfig) -> str:
    if not rmse_m <= cfg.max_inlier_rmse_m:
        return f"high inlier RMSE {1000 * rmse_m:.2f} mm"
    return ""


def gate_base_distance(distance_m: float, cfg: GateConfig) -> str:
    """Depth noise grows with z^2; beyond ``max_base_distance_m`` a rotation error of a few
    tenths of a degree moves the camera position in the base frame by more than 5 mm."""
    if distance_m > cfg.max_base_distance_m:
        return (f"base {distance_m:.2f} m from the camera (> {cfg.max_base_distance_m} m): "
                "expected camera-position error above 5 mm, move the camera closer")
    return ""


def gate_yaw_margin(margin: float, cfg: GateConfig) -> str:
    """The axis-constrained search: the runner-up yaw must score clearly lower."""
    if not margin >= cfg.min_yaw_margin:
        return f"ambiguous yaw (margin {margin:.3f} < {cfg.min_yaw_margin})"
    return ""


def gate_support_plane(T_cam_base, centre_cam, normal_cam, cfg: GateConfig):
    """Methods without the axis constraint can fit the model upside down or on other
    geometry: the registered base must stand on the detected support plane.
    Returns (reason, axis tilt in degrees, height offset in metres)."""
    n = np.asarray(normal_cam, dtype=np.float64)
    tilt = float(np.degrees(np.arccos(np.clip(T_cam_base[:3, 2] @ n, -1.0, 1.0))))
    offset = float((T_cam_base[:3, 3] - np.asarray(centre_cam)) @ n)
    if tilt > cfg.max_axis_tilt_deg or abs(offset) > cfg.max_plane_offset_m:
        return (f"registered base does not stand on the detected support plane "
                f"(axis tilt {tilt:.1f} deg, height offset {1000 * offset:.0f} mm)"), tilt, offset
    return "", tilt, offset


def gate_standing(tilt_deg: float, offset_m: float, cfg: GateConfig) -> str:
    """Every method: the final pose must stand on the surface the base was detected on.
    A joint state from another moment (θ2 off) can pull the whole model off its axis, and
    then the mounting surface no longer lies at base z = 0."""
    if tilt_deg > cfg.max_standing_tilt_deg or abs(offset_m) > cfg.max_standing_offset_m:
        return (f"the fitted base leans {tilt_deg:.1f} deg off the surface it was found on "
                f"(height offset {1000 * offset_m:.0f} mm, limits {cfg.max_standing_tilt_deg} "
                f"deg / {1000 * cfg.max_standing_offset_m:.0f} mm): the joint state (θ2) does "
                "not belong to this cloud, or the base is not on that surface?")
    return ""


def gate_free_space(free: dict, cfg: GateConfig) -> str:
    """The forearm and wrists, posed by the capture's joints on the fitted base, must not
    stand where the sensor saw through them (:func:`lrbo_lib.consistency.free_space_check`)."""
    n, frac = free.get("violations", 0), free.get("fraction", 0.0)
    if n >= cfg.min_free_space_violations and frac >= cfg.max_free_space_fraction:
        return (f"the camera sees through where joints_rad put the forearm and wrists ({n} "
                f"surface points, {100 * frac:.0f}% of those in view): the joint state does "
                "not belong to this cloud?")
    return ""


def gate_cross_check(T_cam_base, T_cam_base_check, cfg: GateConfig):
    """An independent answer (the axis-constrained search on the same detections) must
    agree. Returns (reason, rotation difference deg, translation difference m)."""
    d_rot = float(rotation_error_deg(T_cam_base_check, T_cam_base))
    d_t = float(np.linalg.norm(T_cam_base_check[:3, 3] - T_cam_base[:3, 3]))
    if d_rot > cfg.cross_check_max_deg or d_t > cfg.cross_check_max_m:
        return (f"the axis-constrained search on the same detections disagrees "
                f"({d_rot:.1f} deg, {1000 * d_t:.0f} mm): ambiguous fit"), d_rot, d_t
    return "", d_rot, d_t


def gate_spread(spread_deg: float, spread_mm: float, cfg: GateConfig) -> str:
    """Several captures of one mounting must agree."""
    if spread_deg > cfg.max_spread_deg or spread_mm > cfg.max_spread_mm:
        return (f"captures disagree (median spread {spread_deg:.2f} deg / {spread_mm:.1f} mm):"
                " same camera mounting?")
    return ""


def gate_robust_mean(weights, n_good: int) -> str:
    """The robust SE(3) mean must keep most of the trusted captures."""
    if np.sum(np.asarray(weights) > 0.5) < max(1, n_good // 2 + (n_good > 1)):
        return "robust mean rejected most captures"
    return ""


def gate_mirror(model_score: float, mirror_score: float, pixel_order_reversed: float,
                cfg: GateConfig) -> str:
    """A mirrored (left-handed) cloud: an organised cloud's pixel order runs the wrong way
    (see :func:`lrbo_lib.consistency.pixel_order_handedness`), or the mirror image of the
    model fits about as well or better.

    In a mirror-symmetric pose (a UR with θ2 near -90°, the upper arm upright over the
    base) the mirror image fits as well as the model whatever the cloud's handedness.
    There, and only while the mirror image fits no more than ``mirror_ambiguous_ratio``
    times better, a pixel order that is clearly right-handed (at most
    ``max_righthanded_order`` reversed) decides; without one the answer is refused."""
    if pixel_order_reversed > cfg.max_reversed_order:  # NaN (not organised) never trips
        return (f"the cloud looks mirrored (left-handed): its pixel order runs the wrong way "
                f"for {100 * pixel_order_reversed:.0f}% of neighbours; lrbo expects the OpenCV "
                "convention (x right, y down, z forward)")
    if mirror_score < cfg.mirror_score_ratio * model_score:
        return ""
    if (mirror_score <= cfg.mirror_ambiguous_ratio * model_score
            and pixel_order_reversed <= cfg.max_righthanded_order):
        return ""  # a symmetric pose; the organised cloud's pixel order is right-handed
    if mirror_score <= cfg.mirror_ambiguous_ratio * model_score:
        return (f"the cloud's handedness cannot be checked: the mirror image of the robot fits "
                f"as well ({mirror_score:.2f} vs {model_score:.2f}), as it does in a "
                "mirror-symmetric pose (θ2 near -90°). Capture with the upper arm tilted about "
                "20° from upright, or keep the cloud organised (points in pixel order) so "
                "that its pixel order shows the handedness")
    return (f"the cloud may be mirrored (left-handed): the mirror image of the robot fits "
            f"better ({mirror_score:.2f} vs {model_score:.2f}); check the camera's axes")


def _base_yaw_limit(sigma_deg: float, cfg: GateConfig) -> float:
    """The fine base yaw's limit (deg): the larger of the floor and base_yaw_sigmas x 1-sigma."""
    return max(cfg.max_base_yaw_fine_deg, cfg.base_yaw_sigmas * sigma_deg)


def theta1_resolution(parts: dict, X, cfg: GateConfig, mode: str) -> dict:
    """Eye-to-hand: how finely the cloud checked θ1 in ``joints_rad``, and what an error
    just under that would do to X (``T_base_cam``). The base link's fine yaw flags θ1 off
    by more than its limit (:func:`gate_parts`); an error under the limit passes every gate
    and turns X about the base axis by as much, which moves the camera by the angle times
    its distance from the axis. ``{"theta1_checked_to_deg", "theta1_unseen_move_mm"}``
    (None when the base link was too hidden to measure); empty for eye-in-hand, where θ1
    turns the flange and the fitted base together and X does not depend on it."""
    if mode != "eye-to-hand":
        return {}
    sig = parts.get("base_yaw_sigma_deg", np.nan)
    if not np.isfinite(sig):
        return {"theta1_checked_to_deg": None, "theta1_unseen_move_mm": None}
    limit = _base_yaw_limit(sig, cfg)
    lever_m = float(np.hypot(X[0, 3], X[1, 3]))  # the camera's distance from the base axis
    return {"theta1_checked_to_deg": round(limit, 2),
            "theta1_unseen_move_mm": round(1000 * np.radians(limit) * lever_m, 1)}


def _elbow_limit(bend: dict, cfg: GateConfig) -> float:
    return max(cfg.max_elbow_bend_deg, cfg.elbow_bend_sigmas * bend["elbow_bend_sigma_deg"])


def theta3_resolution(bend: dict, cfg: GateConfig) -> dict:
    """Where the forearm is in the fit: how finely the cloud checked θ3 in ``joints_rad``
    (the elbow-bend gate's limit, :func:`gate_forearm`) and how far an error just under it
    moves X (the limit times ``elbow_move_mm_per_deg``). ``{"theta3_checked_to_deg",
    "theta3_unseen_move_mm"}``: None where θ3 was not read (only the elbow's round housing
    in view: X then follows a θ3 error by ``elbow_move_mm_per_deg``); empty without a
    forearm in the fit, where X does not depend on θ3."""
    if not np.isfinite(bend.get("elbow_move_mm_per_deg", np.nan)):
        return {}
    if not np.isfinite(bend.get("elbow_bend_deg", np.nan)):
        return {"theta3_checked_to_deg": None, "theta3_unseen_move_mm": None}
    limit = _elbow_limit(bend, cfg)
    return {"theta3_checked_to_deg": round(limit, 2),
            "theta3_unseen_move_mm": round(limit * bend["elbow_move_mm_per_deg"], 1)}


def gate_parts(parts: dict, cfg: GateConfig, mode: str = "eye-to-hand") -> list:
    """The base alone and the upper arm alone must agree with the whole model's pose (posed
    with the capture's θ1, θ2). See :func:`lrbo_lib.consistency.part_consistency`.

    The base link's fine yaw gates eye-to-hand only: there a θ1 off by a few degrees turns
    X = T_base_cam by as much. Eye-in-hand, the same θ1 turns the flange pose (from the
    joints or a consistent ``tcp_pose``) and the fitted base together, and X is right."""
    out = []
    yaw, gain = parts.get("base_yaw_deg", np.nan), parts.get("base_yaw_gain", np.nan)
    if abs(yaw) >= cfg.max_base_yaw_deg and gain >= cfg.base_yaw_min_gain:
        out.append(f"the base's own features fit {yaw:+.0f} deg about its axis away from the "
                   "pose the joints give: θ1 in joints_rad does not belong to this cloud?")
    fine, sig = parts.get("base_yaw_fine_deg", np.nan), parts.get("base_yaw_sigma_deg", np.nan)
    limit = _base_yaw_limit(sig, cfg)
    if mode == "eye-to-hand" and not out and np.isfinite(fine) and abs(fine) > limit:
        out.append(f"the base link alone fits {fine:+.2f} deg about its axis (1 sigma "
                   f"{sig:.2f} deg; limit {limit:.2f}) away from the pose the joints give "
                   "the shoulder: θ1 in joints_rad does not belong to this cloud, or the "
                   "robot's joint-1 zero is off")
    if mode == "eye-to-hand" and not np.isfinite(fine) and cfg.require_base_yaw_check:
        out.append("the base link is too hidden for its own yaw to be measured, so θ1 in "
                   "joints_rad cannot be checked against the cloud (X turns with any θ1 "
                   "error); capture with more of the base in view, or set gates: "
                   "{require_base_yaw_check: false} to trust the joint state")
    for key, part in (("arm_rotation_deg", "upper arm"), ("base_rotation_deg",
                                                         "base and shoulder")):
        rot = parts.get(key, np.nan)
        if rot > cfg.max_part_rotation_deg:
            out.append(f"the {part} alone fits {rot:.0f} deg away from the whole model: the "
                       "joint state (θ1, θ2) does not belong to this cloud?")
    return out


def gate_forearm(move_mm: float, cfg: GateConfig, bend: dict | None = None) -> str:
    """The forearm joined the fit (``fit_forearm``): alone, it must stay where the joint
    state puts it (:func:`lrbo_lib.consistency.forearm_move`, NaN: not fitted), and θ3
    read from the cloud (``bend``: :func:`lrbo_lib.consistency.elbow_bend`, NaN: not read)
    must agree with the joints within max(``max_elbow_bend_deg``, ``elbow_bend_sigmas`` x
    its 1-sigma)."""
    fix = ("(set registration: {fit_forearm: false} to fit without the forearm)")
    if np.isfinite(move_mm) and move_mm > cfg.max_forearm_move_mm:
        return (f"the forearm alone fits its points {move_mm:.1f} mm (RMS) better than where "
                f"the joint state puts it (limit {cfg.max_forearm_move_mm:g} mm): θ2/θ3 in joints_rad "
                f"do not belong to this cloud, or the kinematics are not the nominal ones {fix}")
    turn = (bend or {}).get("elbow_bend_deg", np.nan)
    if np.isfinite(turn) and abs(turn) > _elbow_limit(bend, cfg):
        return (f"the forearm fits turned {turn:+.2f} deg about the elbow from where θ3 in "
                f"joints_rad puts it (1 sigma {bend['elbow_bend_sigma_deg']:.2f} deg; limit "
                f"{_elbow_limit(bend, cfg):.2f}): θ3 does not belong to this cloud, and it "
                f"pulls the fit {fix}")
    return ""


def gate_tcp_pose(mode: str, has_tcp_pose: bool, cfg: GateConfig) -> str:
    """Eye-to-hand without ``tcp_pose``: the cloud checks θ1 only modulo the base's
    symmetry. The UR5e base link is 4-fold symmetric and the arm turns with θ1, so a θ1
    off by 90° or 180° turns X = T_base_cam by as much and fits as well. Only a
    ``tcp_pose`` read in the same sample as the joints (checked at load) rules it out.
    Eye-in-hand is immune: the flange pose and the fitted base turn together."""
    if mode != "eye-to-hand" or has_tcp_pose or not cfg.require_tcp_pose:
        return ""
    return ("no tcp_pose: θ1 in joints_rad can be checked against the cloud only modulo "
            "90 deg (the base is 4-fold symmetric, so a θ1 off by 90 or 180 deg turns X by as "
            "much unseen); record tcp_pose in the same sample as the joints (lrbo capture "
            "does), or set gates: {require_tcp_pose: false} to trust joints_rad")


def gate_camera_pose(mode: str, X, cfg: GateConfig) -> str:
    """A plausible camera: eye-in-hand, near the flange; eye-to-hand, on the robot's side of
    its mounting surface, outside the base, within the scanner's range."""
    t = np.asarray(X, dtype=np.float64)[:3, 3]
    if mode == "eye-in-hand":
        d = float(np.linalg.norm(t))
        if d > cfg.max_flange_cam_m:
            return (f"camera {d:.2f} m from the flange (> {cfg.max_flange_cam_m} m): not a "
                    "plausible eye-in-hand mounting")
        if d < cfg.min_flange_cam_m:  # X about the identity: a silent "no calibration"
            return (f"camera {1000 * d:.1f} mm from the flange's centre (< "
                    f"{1000 * cfg.min_flange_cam_m:g} mm), where no camera fits: the cloud is "
                    "likely in the flange's frame already (a hand-eye transform applied by "
                    "the camera's SDK or driver), not in the camera's optical frame")
        return tool_frame_answer(X, cfg.tool_frame_max_deg, cfg.tool_frame_max_off_axis_m)
    if t[2] <= 0:
        return (f"camera {-t[2]:.2f} m below the robot's mounting surface: it could not see "
                "the base from there")
    if np.hypot(t[0], t[1]) < 0.1 and t[2] < 0.25:
        return "camera inside the robot's base: implausible"
    if np.linalg.norm(t) > cfg.max_camera_range_m:
        return (f"camera {np.linalg.norm(t):.1f} m from the base (> {cfg.max_camera_range_m} "
                "m): beyond a 3D camera's range")
    return ""


#: beyond this range (m) a too-large predicted error names the range and several captures
FAR_RANGE_M = 0.9


#: how the predicted-error gate's reason starts, and its clause giving the links' share:
#: benchmarks that re-judge stored results read these, never a copy of the wording
PREDICTED_ERROR_REASON = "predicted error of X too large"
PREDICTED_ERROR_LINKS_CLAUSE = "of it, the links' placement"


def gate_predicted_error(predicted: dict, cfg: GateConfig, corrected: bool = False,
                         range_m: float | None = None, kinematic: dict | None = None) -> str:
    """The final fit's own 1-sigma error prediction for X (from its covariance) must stay
    below ``max_predicted_rotation_deg`` / ``max_predicted_translation_mm``, or
    the smaller of that and ``max_predicted_translation_corrected_mm`` when the fit's depth
    correction was applied (``corrected``): there the prediction is less sure of itself.
    ``range_m``: the camera-to-base distance; beyond :data:`FAR_RANGE_M` the reason says
    to capture from closer. ``kinematic``: the links' placement term when ``predicted``
    took it in (:mod:`lrbo_lib.kinematic_doubt`); the reason says its share."""
    r, t = predicted.get("rotation_deg", np.inf), predicted.get("translation_mm", np.inf)
    t_max = cfg.max_predicted_translation_mm  # a corrected result never gets a looser limit
    if corrected:
        t_max = min(t_max, cfg.max_predicted_translation_corrected_mm)
    if not (r <= cfg.max_predicted_rotation_deg and t <= t_max):
        what = " with the depth correction applied" if corrected else ""
        far = ""
        if range_m is not None and range_m > FAR_RANGE_M:
            far = (f": the base is {range_m:.2f} m from the camera and the depth noise grows "
                   f"with the square of the range, so capture from closer (within "
                   f"{FAR_RANGE_M:g} m), or, where the camera cannot move, combine several "
                   "captures with the arm in a different pose in each (lrbo calibrate DIR1 "
                   "DIR2 ...)")
        kin = ""
        if kinematic:
            kin = (f"; {PREDICTED_ERROR_LINKS_CLAUSE} against the nominal model "
                   f"{kinematic['rotation_deg']:.2f} deg / {kinematic['translation_mm']:.1f} mm "
                   "(mostly a rotation times the camera's lever arm: a camera closer to the base "
                   "shortens it)")
        return (f"{PREDICTED_ERROR_REASON} ({r:.2f} deg / {t:.1f} mm, 1 sigma; limits "
                f"{cfg.max_predicted_rotation_deg} deg / {t_max} mm{what}){far}{kin}")
    return ""


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def _first_clause(reason: str) -> str:
    """A gate reason's first clause without its parenthesised details: "predicted error of
    X too large (0.20 deg / 3.5 mm, ...): the base is ..." -> "predicted error of X too
    large"."""
    text, prev = reason, None
    while prev != text:  # innermost parentheses first
        prev, text = text, re.sub(r"\s*\([^()]*\)", "", text)
    return text.split(";")[0].split(":")[0].strip()


def _span(members: list) -> str:
    """One text for clauses that differ only in their numbers: each number that varies
    as its range ("fits +2.8 to +3.2 deg")."""
    if len(set(members)) == 1:
        return members[0]
    parts = _NUMBER.split(members[0])
    cols = zip(*(_NUMBER.findall(m) for m in members))
    text = parts[0]
    for col, part in zip(cols, parts[1:]):
        lo, hi = min(col, key=float), max(col, key=float)
        text += (lo if float(lo) == float(hi) else f"{lo} to {hi}") + part
    return text


def refusal_summary(reasons) -> str:
    """Why several results were refused: each reason's first clause with its count, most
    common first ("3 x predicted error of X too large; 1 x base not found"). Clauses that
    differ only in their numbers count together, the numbers given as ranges ("2 x the base
    link alone fits +2.8 to +3.1 deg about its axis")."""
    groups: dict = {}
    for r in reasons:
        clause = _first_clause(r) or "untrusted"
        groups.setdefault(_NUMBER.sub("#", clause), []).append(clause)
    ranked = sorted(groups.values(), key=lambda m: -len(m))  # stable: ties keep their order
    return "; ".join(f"{len(m)} x {_span(m)}" for m in ranked)


def verdict(reasons) -> tuple[bool, str]:
    """(ok, joined reason) from gate reasons; empty reasons are passes."""
    failed = [r for r in reasons if r]
    return not failed, "; ".join(failed)


#: the verdicts of :func:`depth_model_verdict` that callers act on (compared by these names,
#: never by their wording): correct the cloud; a model beyond max_depth_* (flagged) ...
APPLY = "apply"
IMPLAUSIBLE = "implausible"
#: ... and "no model beyond the fit's uncertainty" (scale; scale and offset): a held model passes
WITHIN_SCALE = "within its uncertainty of 1"
WITHIN_SCALE_OFFSET = "within its uncertainty of 1 / 0 mm"
WITHIN_VERDICTS = frozenset({WITHIN_SCALE, WITHIN_SCALE_OFFSET})
#: a model one capture cannot pin down: flagged, saying how far applying it would move X
CANCEL = "scale and offset cancel at the base"
UNCLEAR_OFFSET = "offset not clear of its uncertainty"
TOO_FAR = "too far to correct"
AMBIGUOUS_VERDICTS = frozenset({CANCEL, UNCLEAR_OFFSET, TOO_FAR})


def depth_model_verdict(scale: float, scale_sigma: float, offset_m: float,
                        offset_sigma_m: float, range_m: float, rc, *,
                        scale_only: bool = False) -> tuple[str, str]:
    """Whether the depth model fitted against the base (``z' = scale z + offset``) should
    correct the cloud: ("apply", ""), or (why not, a gate reason or "").

    The uncertainty is the fit's 1-sigma, but at least the floors of ``rc``
    (:class:`lrbo_lib.config.RegistrationConfig`), which grow with (range /
    ``depth_floor_range_m``)^2 beyond that range (the spread seen on clean simulated
    captures grows so). Beyond ``max_depth_*`` the model is implausible (flagged).

    ``scale_only`` (the offset was not significant and the scale was refitted alone): the
    scale applies when it differs from 1 by more than max(1-sigma, ``depth_scale_only_floor``
    x max(1, range / ``depth_floor_range_m``)). Otherwise (scale and offset): either must differ by more than 2 x its floored
    1-sigma, and a scale that moves the base's depth by more than ``depth_cancel_mm`` while
    the offset cancels over half of it is ambiguous: scale and offset trade off at one
    range, so the split is not trusted (flagged; a clean simulated capture at 1.02 m fitted
    1.0083 / -8.7 mm and its correction gave an 8.6 mm answer), unless both are at least
    ``depth_offset_confident_sigma`` of their floored 1-sigma. So is an offset that the
    model selection kept (above ``depth_offset_select_sigma``) but that stays below
    ``depth_offset_confident_sigma`` of its floored 1-sigma. A correction that would apply
    to a base beyond ``max_depth_correction_range_m`` is flagged instead."""
    if abs(scale - 1.0) > rc.max_depth_scale_error or abs(offset_m) > rc.max_depth_offset_m:
        return IMPLAUSIBLE, (f"implausible depth model (scale {scale:.3f}, offset "
                             f"{1000 * offset_m:.0f} mm): the joint state or the camera is "
                             "not what the capture says")
    verdict, reason = _depth_model_verdict(scale, scale_sigma, offset_m, offset_sigma_m,
                                           range_m, rc, scale_only)
    if verdict == APPLY and range_m > rc.max_depth_correction_range_m:
        return TOO_FAR, (
            f"the depth model (scale {scale:.4f}, offset {1000 * offset_m:.1f} mm) differs "
            f"from the camera's, but the base is {range_m:.2f} m away (> "
            f"{rc.max_depth_correction_range_m:g} m), too far for one capture to correct it "
            "safely; capture closer, or give the camera's depth model (--depth-scale)")
    return verdict, reason


def _depth_model_verdict(scale, scale_sigma, offset_m, offset_sigma_m, range_m, rc,
                         scale_only):
    margin = depth_model_margin(scale, scale_sigma, offset_m, offset_sigma_m, range_m, rc,
                                scale_only=scale_only)
    if scale_only:
        return (APPLY, "") if margin > 1.0 else (WITHIN_SCALE, "")
    if not margin > 1.0:
        return WITHIN_SCALE_OFFSET, ""
    s_sig, o_sig = _floored_sigmas(scale_sigma, offset_sigma_m, range_m, rc)
    tilt_mm = 1000 * (scale - 1.0) * range_m  # the scale's share of the depth change there
    # ... unless both stand clear of their floored 1-sigma: a camera with 1% / -9 mm (fault
    # depth_scale_1.01_offset_-9mm) fitted 5-12 sigma each at 0.6-0.9 m, and applied, 40 of
    # 40 such answers were right (0.1-3.0 mm, simulated); the clean capture that split
    # 1.0083 / -8.7 mm at 1.02 m was 3 sigma
    confident = min(abs(scale - 1.0) / s_sig, abs(offset_m) / o_sig) >= \
        rc.depth_offset_confident_sigma
    if abs(tilt_mm) > rc.depth_cancel_mm and abs(tilt_mm + 1000 * offset_m) < 0.5 * abs(tilt_mm) \
            and not confident:
        return CANCEL, (
            f"ambiguous depth model: scale {scale:.4f} and offset {1000 * offset_m:.1f} mm "
            "nearly cancel at the base's range, which one capture cannot separate; capture "
            "closer, or give the camera's depth model (--depth-scale)")
    ratio = abs(offset_m) / o_sig
    if rc.fit_depth_offset and rc.depth_offset_select_sigma < ratio < \
            rc.depth_offset_confident_sigma:
        # kept by the model selection, but close enough to it that the split between scale
        # and offset may be wrong: the two models' answers differ by several mm there
        return UNCLEAR_OFFSET, (
            f"ambiguous depth model: offset {1000 * offset_m:.1f} mm is {ratio:.1f} sigma "
            f"(< {rc.depth_offset_confident_sigma:g}) at {range_m:.2f} m, where scale "
            f"{scale:.4f} and offset trade off; capture closer, or give the camera's depth "
            "model (--depth-scale)")
    return APPLY, ""


def depth_model_margin(scale, scale_sigma, offset_m, offset_sigma_m, range_m, rc, *,
                       scale_only: bool = False) -> float:
    """How many times its own apply threshold (:func:`depth_model_verdict`) the fitted
    model exceeds: below 1 it is within its uncertainty; just above 1 the decision to apply
    it is a weak one (the larger of the scale's and the offset's ratios)."""
    if scale_only:  # its spread grows about linearly with range (RegistrationConfig)
        lin = max(1.0, range_m / rc.depth_floor_range_m)
        return float(abs(scale - 1.0) / max(scale_sigma, rc.depth_scale_only_floor * lin))
    s_sig, o_sig = _floored_sigmas(scale_sigma, offset_sigma_m, range_m, rc)
    ratio = abs(scale - 1.0) / (2 * s_sig)
    if rc.fit_depth_offset:
        ratio = max(ratio, abs(offset_m) / (2 * o_sig))
    return float(ratio)


def _floored_sigmas(scale_sigma, offset_sigma_m, range_m, rc):
    """The scale's and the offset's 1-sigma, at least their floors, which grow with
    (range / depth_floor_range_m)^2 beyond that range."""
    grow = max(1.0, (range_m / rc.depth_floor_range_m) ** 2)
    return (max(scale_sigma, rc.depth_scale_floor * grow),
            max(offset_sigma_m, rc.depth_offset_floor_m * grow))


def offset_is_significant(offset_m: float, offset_sigma_m: float, range_m: float, rc) -> bool:
    """Model selection for the depth fit: keep the fitted offset only when it exceeds
    ``depth_offset_select_sigma`` of its floored 1-sigma (see RegistrationConfig)."""
    _, sig = _floored_sigmas(0.0, offset_sigma_m, range_m, rc)
    return abs(offset_m) > rc.depth_offset_select_sigma * sig

