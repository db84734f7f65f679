"""Verify a hand-eye calibration on the user's own cell: scans of a known object.

Eye-in-hand: a sphere (or a box's top face) stands still on the table and the robot scans
it from several poses; with a correct X every scan puts the object at the same place in
the base frame. Eye-to-hand: the robot carries the object (fixed to the flange) in front
of the fixed camera; with a correct X it stays put in the flange frame. The spread of the
fitted object across captures is compared with what the camera noise explains.

Noise model of one capture's fit: the fit's own covariance (white noise, from its
residuals) plus a per-capture systematic floor (``floor_mm`` for a sphere centre per
axis, ``floor_deg`` for a plane normal per axis, ``floor_mm`` for a plane height). The
floors stand for view-dependent depth errors that a single scan cannot average away;
the defaults (0.25 mm, 0.2 deg) are about 1.5x the per-view scatter of the simulated
L215u-like camera with the TRUE X (0.15 mm, 0.13-0.19 deg). A real camera may need larger
floors: measure them with a static test (several captures from one pose give the noise
alone, ``lrbo verify`` reports that case as such).

Statistic: ``chi2 = sum_i |f_i - mean f|^2 / sigma_i^2`` over the captures (3 dof per
capture for a centre, 2 for a normal and 1 for a plane height, minus those of the mean);
the verdict flags the calibration when its p-value is below ``alpha`` (0.001).

Implied error: with X' = X E, capture i sees the object displaced by ``R_i d`` (``R_i``
the camera's rotation in the fixed frame, ``d`` the error E makes at the object, camera
frame). The centres give ``c_i = c + R_i d`` (linear least squares for ``c`` and ``d``)
and, since ``|c_i - mean c| <= 2 |d|``, the bound ``|d| >= max_i DC_i / 2``; a plane gives
``n_i = n - [n]x R_i w`` for the rotation error ``w`` (its component along the normal in
every view, yaw, is invisible) and ``|w| >= max_i angle(n_i, mean n) / 2``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .accuracy import camera_in_frame, extract_object, fit_plane, fit_sphere, normal_angle_deg
from .pointcloud import stride_subsample
from .transforms import check_transform, transform_points

__all__ = ["VerifyResult", "verify_captures", "load_calibration", "parse_object",
           "calibration_robot", "FLOOR_MM", "FLOOR_DEG", "ALPHA"]

FLOOR_MM, FLOOR_DEG, ALPHA = 0.25, 0.2, 1e-3
_FIT_POINTS = 4000


def parse_object(spec: str) -> tuple:
    """``"sphere:0.075"`` -> ("sphere", 0.075); ``"plane"`` -> ("plane", None)."""
    s = str(spec).strip().lower()
    if s == "plane":
        return "plane", None
    if s.startswith("sphere:"):
        try:
            r = float(s.split(":", 1)[1])
        except ValueError:
            r = float("nan")
        if not (np.isfinite(r) and 0.005 <= r <= 1.0):
            raise ValueError(f"--object {spec!r}: the sphere radius must be in metres, "
                             "0.005-1.0 (e.g. sphere:0.075)")
        return "sphere", r
    raise ValueError(f"--object must be 'sphere:RADIUS_M' (e.g. sphere:0.075) or 'plane', "
                     f"got {spec!r}")


def load_calibration(path) -> tuple:
    """(mode, X, document) from a ``lrbo calibrate --out`` result JSON."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"calibration file {p} does not exist")
    try:
        doc = json.loads(p.read_text(encoding="utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"calibration file {p} is not a JSON result of 'lrbo calibrate': "
                         f"{exc}") from None
    mode = doc.get("mode") if isinstance(doc, dict) else None
    key = {"eye-in-hand": "T_flange_cam", "eye-to-hand": "T_base_cam"}.get(mode)
    if key is None:
        raise ValueError(f"calibration file {p} has no valid 'mode' (eye-in-hand or "
                         "eye-to-hand): is it a result JSON of 'lrbo calibrate'?")
    if doc.get(key) is None:
        raise ValueError(f"calibration file {p} holds no {key} (the calibration failed)")
    X = check_transform(doc[key], f"{key} in {p}")
    return mode, X, doc


def calibration_robot(doc: dict):
    """The robot the calibration was made for (from the result's own capture folders)."""
    if isinstance(doc.get("robot"), str):
        return doc["robot"]
    for folder in doc.get("captures") or []:
        try:
            return json.loads((Path(str(folder)) / "capture.json").read_text())["robot"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


@dataclass
class VerifyResult:
    """Spread of the object across captures, its noise, the implied error and a verdict."""

    kind: str
    mode: str
    frame: str
    per_capture: object  # pandas DataFrame, units in the column names
    spread: dict
    implied: dict
    chi2: float
    dof: int
    p_value: float
    ok: bool
    verdict: str
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"object": self.kind, "mode": self.mode, "frame": self.frame,
                "spread": self.spread, "implied_error": self.implied, "chi2": self.chi2,
                "dof": self.dof, "p_value": self.p_value, "ok": self.ok,
                "verdict": self.verdict, "notes": self.notes,
                "per_capture": self.per_capture.to_dict(orient="records")}


def _sphere_cov(P, c, r, rms):
    d = P - c
    J = np.hstack([-d / np.linalg.norm(d, axis=1, keepdims=True), -np.ones((len(P), 1))])
    return rms**2 * np.linalg.pinv(J.T @ J)[:3, :3]


def _plane_cov(P, n, rms):
    """Covariance of the normal (3x3, in-plane directions) of a total-least-squares plane."""
    Q = P - P.mean(0)
    Q = Q - np.outer(Q @ n, n)
    return rms**2 * np.linalg.pinv(Q.T @ Q)


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _solve_error(values, R_list, design):
    """Least squares of ``values_i = a + design(R_i) e`` for a (3,) and e (3,)."""
    A = np.vstack([np.hstack([np.eye(3), design(R)]) for R in R_list])
    x, *_ = np.linalg.lstsq(A, np.concatenate(values), rcond=None)
    sv = np.linalg.svd(A, compute_uv=False)
    return x[3:], float(sv[-1] / sv[0])


def _chi2_p(chi2, dof):
    from scipy.stats import chi2 as chi2_dist

    return float(chi2_dist.sf(chi2, dof)) if dof > 0 else float("nan")


def verify_captures(captures, X, mode: str, kind: str, *, radius_m=None, crop=None,
                    floor_mm: float = FLOOR_MM, floor_deg: float = FLOOR_DEG,
                    alpha: float = ALPHA, object_index=None) -> VerifyResult:
    """Check X on captures of one object (see the module docstring).

    Parameters
    ----------
    captures : list of Capture, one robot, one mode (= ``mode``), at least 3
    X : (4, 4) T_flange_cam (eye-in-hand) or T_base_cam (eye-to-hand), metres
    kind : "sphere" or "plane"; ``radius_m`` the sphere's nominal radius (reported only)
    crop : optional ``(box_min, box_max)`` in the camera frame, metres (manual object crop)
    object_index : optional list (one per capture) of indices of the object's points, to
        skip :func:`lrbo_lib.accuracy.extract_object` (e.g. when checking several X on the
        same captures)
    """
    import pandas as pd

    X = check_transform(X, "X")
    if len(captures) < 3:
        raise ValueError(f"verify needs at least 3 captures of the object, got {len(captures)}")
    robots, modes = {c.robot for c in captures}, {c.mode for c in captures}
    if len(robots) > 1 or len(modes) > 1:
        raise ValueError(f"the captures mix robots {sorted(robots)} / modes {sorted(modes)}: "
                         "verify one camera mounting at a time")
    if modes != {mode}:
        raise ValueError(f"the captures are {next(iter(modes))} but the calibration is {mode}")
    rows, R_list, vals, sig, notes, planes = [], [], [], [], [], []
    for i, cap in enumerate(captures):
        where = cap.source or f"capture {i}"
        try:
            idx = (extract_object(cap.points_cam, kind, crop=crop) if object_index is None
                   else np.asarray(object_index[i]))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        T = camera_in_frame(mode, X, cap.T_base_flange())
        P = transform_points(T, cap.points_cam[idx][stride_subsample(len(idx), _FIT_POINTS)])
        R_list.append(T[:3, :3])
        if kind == "sphere":
            f = fit_sphere(P)
            cov = _sphere_cov(P, f.centre, f.radius_m, f.rms_m)
            vals.append(f.centre)
            sig.append(np.sqrt(np.trace(cov) / 3 + (floor_mm / 1e3) ** 2))
            rows.append({"source": where, "n_points": len(idx), "centre_x_mm": 1e3 * f.centre[0],
                         "centre_y_mm": 1e3 * f.centre[1], "centre_z_mm": 1e3 * f.centre[2],
                         "radius_mm": 1e3 * f.radius_m, "rms_mm": 1e3 * f.rms_m})
        else:
            f = fit_plane(P)
            cov = _plane_cov(P, f.normal, f.rms_m)
            vals.append(f.normal)
            planes.append((f.normal, f.offset_m, P.mean(0)))
            sig.append(np.sqrt(np.trace(cov) / 2 + np.radians(floor_deg) ** 2))
            rows.append({"source": where, "n_points": len(idx), "nx": f.normal[0],
                         "ny": f.normal[1], "nz": f.normal[2], "rms_mm": 1e3 * f.rms_m})
    df = pd.DataFrame(rows)
    V, sig = np.array(vals), np.array(sig)
    spread, implied = {}, {}
    if len({tuple(np.round(c.T_base_flange()[:3].ravel(), 6)) for c in captures}) == 1:
        notes.append("all captures are from one robot pose: the spread is camera noise only "
                     "(a static test); move the robot to check the calibration")
    if kind == "sphere":
        dc = np.linalg.norm(V - V.mean(0), axis=1)
        df["dc_mm"] = 1e3 * dc
        chi2, dof = float(np.sum(dc**2 / sig**2)), 3 * (len(V) - 1)
        spread = {"centre_sd_x_mm": 1e3 * V[:, 0].std(ddof=1),
                  "centre_sd_y_mm": 1e3 * V[:, 1].std(ddof=1),
                  "centre_sd_z_mm": 1e3 * V[:, 2].std(ddof=1),
                  "dc_rms_mm": 1e3 * np.sqrt(np.mean(dc**2)), "dc_max_mm": 1e3 * dc.max(),
                  "noise_sigma_mm": 1e3 * float(np.sqrt(np.mean(sig**2)))}
        d, cond = _solve_error(list(V), R_list, lambda R: R)
        implied = {"error_at_object_mm_at_least": 1e3 * max(0.0, float(np.max(dc - 3 * sig))) / 2,
                   "error_at_object_mm_estimate": 1e3 * float(np.linalg.norm(d)),
                   "error_at_object_cam_mm": (1e3 * d).tolist(), "conditioning": cond}
        if radius_m is not None:
            rad = df["radius_mm"].mean()
            spread["radius_mean_mm"] = float(rad)
            if abs(rad - 1e3 * radius_m) > 2.0:
                notes.append(f"fitted radius {rad:.2f} mm vs nominal {1e3 * radius_m:.2f} mm: "
                             "another object, or a depth-scale error of the camera")
    else:
        nbar = V.mean(0) / np.linalg.norm(V.mean(0))
        ang = np.radians([normal_angle_deg(v, nbar) for v in V])
        df["normal_angle_to_mean_deg"] = np.degrees(ang)
        c_ref = np.mean([c for _, _, c in planes], axis=0)  # one point for every height
        h = np.array([n @ c_ref - d for n, d, _ in planes])
        df["height_mm"] = 1e3 * (h - h.mean())
        sig_h = np.full(len(h), floor_mm / 1e3)
        chi2 = float(np.sum(ang**2 / sig**2) + np.sum((h - h.mean()) ** 2 / sig_h**2))
        dof = 3 * (len(V) - 1)
        spread = {"normal_spread_deg": float(np.degrees(np.sqrt(np.mean(ang**2)))),
                  "normal_max_deg": float(np.degrees(ang.max())),
                  "height_sd_mm": float(1e3 * h.std(ddof=1)),
                  "noise_sigma_deg": float(np.degrees(np.sqrt(np.mean(sig**2))))}
        w, cond = _solve_error(list(V), R_list, lambda R: -_skew(nbar) @ R)
        implied = {"rotation_error_deg_at_least":
                   float(np.degrees(max(0.0, float(np.max(ang - 3 * sig))) / 2)),
                   "rotation_error_deg_estimate": float(np.degrees(np.linalg.norm(w))),
                   "note": "a plane cannot see rotation about its normal (yaw) nor any "
                           "translation parallel to it", "conditioning": cond}
    p = _chi2_p(chi2, dof)
    ok = bool(p >= alpha)
    what = "centre" if kind == "sphere" else "plane"
    verdict = (f"consistent: the {what} spread is explained by the noise (p = {p:.3g})" if ok
               else f"CALIBRATION ERROR LIKELY: the {what} spread exceeds the noise "
                    f"(chi2 {chi2:.1f} on {dof} dof, p = {p:.2g})")
    return VerifyResult(kind, mode, "base" if mode == "eye-in-hand" else "flange", df,
                        {k: float(v) for k, v in spread.items()}, implied, chi2, dof, p, ok,
                        verdict, notes)
