"""Checks of the camera's intrinsics against the base geometry: gates that return their
reason ('' = passed), as in :mod:`lrbo_lib.quality`, which re-exports them.

The depth fit (:func:`lrbo_lib.registration.refine_icp_depth`) can fit, with the pose and
the depth model, how the cloud's rays are spread (the lateral scale k: the focal lengths;
k_x and k_y apart: fx against fy) and turned (the principal point's shift, x' = x + a z,
y' = y + b z). A camera whose intrinsics are right reads k = 1 and no shift; intrinsics of
another stream, resolution, crop or a stale calibration do not, and at one range they pass
for a depth model or a camera rotation, with X several mm off. Each gate is
``max(floor, sigmas x 1-sigma)`` wide (:class:`lrbo_lib.config.GateConfig`).
"""

from __future__ import annotations

import numpy as np

from .config import GateConfig

__all__ = ["lateral_limit", "gate_lateral_scale", "principal_limit_deg",
           "gate_principal_point", "checked_to"]

_CAUSE = ("the focal lengths that turned depth into points look wrong (another stream's, "
          "another resolution's or a stale calibration's intrinsics), or the model posed "
          "by joints_rad does not fit this cloud")


def lateral_limit(sigma: float, cfg: GateConfig) -> float:
    """The largest lateral-scale error (k - 1, or k_x - k_y) that passes, at 1-sigma ``sigma``."""
    return max(cfg.max_lateral_scale_error, cfg.lateral_scale_sigmas * sigma)


def gate_lateral_scale(scale: float, sigma: float, cfg: GateConfig, axes=None,
                       aspect_sigma=None) -> str:
    """The camera's lateral scale, fitted with its depth model against the base geometry
    (``registration.refine_icp_depth(fit_lateral=True)``), must be 1: a cloud deprojected
    with wrong focal lengths is stretched across the image, not along the rays, and no
    pose or depth model makes it fit. When the one k passes, the per-axis fit's (k_x, k_y)
    (``axes``, ``lateral_per_axis``) must agree, k_x - k_y checked alike with its 1-sigma
    ``aspect_sigma``: fx and fy off apart. NaN (not fitted) passes."""
    if np.isfinite(scale) and abs(scale - 1.0) > lateral_limit(sigma, cfg):
        return (f"the cloud is {100 * (scale - 1):+.1f}% wider across the image than its depths "
                f"say (lateral scale {scale:.4f}, 1 sigma {sigma:.4f}; limit "
                f"{100 * lateral_limit(sigma, cfg):.1f}%): " + _CAUSE)
    if axes is None or aspect_sigma is None or not np.all(np.isfinite(axes)):
        return ""
    (kx, ky), lim = axes, lateral_limit(aspect_sigma, cfg)
    if abs(kx - ky) <= lim:
        return ""
    return (f"the cloud is {100 * (kx - ky):+.1f}% wider along the image's x than along its y, "
            f"against its depths (lateral scale x {kx:.4f}, y {ky:.4f}; the difference's 1 "
            f"sigma {aspect_sigma:.4f}; limit {100 * lim:.1f}%): fx and fy do not agree with "
            "each other: " + _CAUSE)


def principal_limit_deg(sigma_deg: float, cfg: GateConfig) -> float:
    """The largest principal-point shift (deg, one axis) that passes, at 1-sigma ``sigma_deg``."""
    return max(cfg.max_principal_shift_deg, cfg.principal_shift_sigmas * sigma_deg)


def gate_principal_point(shift_deg, sigma_deg, cfg: GateConfig) -> str:
    """The rays' turn across the image (``shift_deg``: atan(a), atan(b) of the principal
    point's shift, with its 1-sigma ``sigma_deg``) must be 0 on both axes: a cloud
    deprojected with the principal point off by du px has every ray turned by about
    atan(du / fx), which at one range passes for a camera rotation (simulated: 10-20 px
    gave X 4-31 mm off, 15 of 96 of them trusted). None or NaN (not fitted) passes."""
    if shift_deg is None or sigma_deg is None:
        return ""
    a, s = np.asarray(shift_deg, float), np.asarray(sigma_deg, float)
    if a.shape != (2,) or s.shape != (2,) or not (np.all(np.isfinite(a))
                                                  and np.all(np.isfinite(s))):
        return ""
    lim = np.array([principal_limit_deg(v, cfg) for v in s])
    if np.all(np.abs(a) <= lim):
        return ""
    return (f"the cloud's rays are turned by {a[0]:+.2f} deg along the image's x and "
            f"{a[1]:+.2f} deg along its y against its depths (1 sigma {s[0]:.2f} / {s[1]:.2f} "
            f"deg, limits {lim[0]:.2f} / {lim[1]:.2f} deg): the principal point (cx, cy) that "
            "turned depth into points looks off, by about fx tan(turn) px along x and fy "
            "tan(turn) along y (another resolution's or a crop's intrinsics, the image centre "
            "taken for it, or a stale calibration)")


def checked_to(depth: dict, cfg: GateConfig) -> dict:
    """How finely the cloud checked the intrinsics: the largest error of the focal lengths
    (one k) and of fx against fy (k_x - k_y) that the lateral gate lets pass, in %, and of
    the principal point's turn per axis, in deg. Errors under them pass every gate
    (simulated: about 2-6 mm of X per percent; README, *Known holes*). None where not
    fitted or the gate is off."""
    out = {}
    for key, sigma in (("focal_checked_to_pct", depth.get("lateral_scale_sigma")),
                       ("focal_aspect_checked_to_pct", depth.get("lateral_aspect_sigma"))):
        ok = sigma is not None and np.isfinite(sigma)
        lim = lateral_limit(sigma, cfg) if ok else np.nan
        out[key] = round(100 * lim, 2) if np.isfinite(lim) else None
    sig = depth.get("principal_shift_sigma_deg")
    if sig is not None:
        lims = [principal_limit_deg(v, cfg) if np.isfinite(v) else np.nan for v in sig]
        out["principal_checked_to_deg"] = (None if not np.all(np.isfinite(lims))
                                           else [round(float(v), 3) for v in lims])
    return out
