"""Trust gates of a calibration: each one a function returning its reason ('' = passed).

A calibration is reported ``ok`` only when every gate passes; the reasons of the failed
ones are joined into ``quality["reason"]``. The thresholds are the fields of
:class:`lrbo_lib.config.GateConfig`.
"""

from __future__ import annotations

import numpy as np

from .config import GateConfig
from .transforms import rotation_error_deg

__all__ = ["gate_roi_points", "gate_fitness", "gate_overlap", "gate_inlier_rmse",
           "gate_base_distance", "gate_yaw_margin", "gate_support_plane", "gate_cross_check",
           "gate_spread", "gate_robust_mean", "verdict"]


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


def verdict(reasons) -> tuple[bool, str]:
    """(ok, joined reason) from gate reasons; empty reasons are passes."""
    failed = [r for r in reasons if r]
    return not failed, "; ".join(failed)
