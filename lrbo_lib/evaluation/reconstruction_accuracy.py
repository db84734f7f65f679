"""The paper's reconstruction-accuracy protocols on the simulated cell (all SIMULATED).

Plane (a cuboid's top face) and hemisphere (r = 75 mm) on the table, eye-in-hand camera:

* **static test**: ``n_static`` clouds (paper: 40) from one pose;
* **dynamic test**: ``n_dynamic`` views (paper: 25 plane / 40 hemisphere) around the
  object at 0.5-0.6 m, each put into the base frame with the calibration X;
* **dynamic test with ICP**: each dynamic view's object points are then registered
  (lrbo's point-to-plane ICP) onto the first static cloud in the base frame, the
  paper's "ground truth".

Each cloud is fit on its own (:func:`lrbo_lib.accuracy.fit_plane` / ``fit_sphere``); a
fit is rigid-equivariant, so every cloud is fit once in the camera frame and the fit is
mapped into the base frame for each X tried (the workbench's calibration, the true X,
perturbed ones): cheap. The fused dynamic cloud and ICP need the points and are redone
per X.

Offsets (dynamic - static) reported beside the paper's per-statistic |Offset| table:

* plane, ``normal_offset_deg``: the angle between the mean dynamic and the mean static
  normal. The paper's ``|mean angle to Z (dynamic) - mean angle to Z (static)|``
  (``paper_angle_offset_deg``) compares magnitudes: the static cloud is put into the base
  frame with the same X, so a tilt error tilts it as much as the dynamic views and the
  paper's offset stays near zero (shown in the benchmark);
* hemisphere, ``centre_offset_mm``: ``|mean centre (dynamic) - mean centre (static)|``
  (the paper's 1.697 mm is this norm of its per-axis offsets).

What a reconstruction can see: with X' = X E (an error E in the camera frame) a point p
of the camera frame lands at ``T_base_flange X (E p)``; the error ``E p - p`` rotates with
each view. A plane's normal senses only rotations of E whose base-frame axis is not along
the normal (never yaw about it, nor any translation); a sphere centre senses ``E c - c``
at its centre c (a rotation about the optical axis through c is invisible). Views with
varied roll and elevation turn every camera-frame axis away from the vertical in some
views, so that no single error direction is hidden from both objects.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..accuracy import (
    centre_distances_m,
    extract_object,
    fit_plane,
    fit_sphere,
    normal_angle_deg,
    plane_angle_deg,
)
from ..pointcloud import stride_subsample
from ..registration.depth import apply_depth_model
from ..registration.icp import refine_icp
from ..robots import get_robot
from ..sim.objects import ObjectSpec, object_capture, object_rig, plan_views, scan_view
from ..transforms import invert_transform, make_transform, transform_errors, transform_points

__all__ = ["ScanSet", "ProtocolResult", "acquire", "run_protocol", "perturb",
           "PERTURBATIONS", "DEFAULT_COUNTS", "calibrate_rig", "offset_gains", "depth_calibrations",
           "DEPTH_BIASES"]

#: depth biases of the study (scale s, offset o in metres of z' = s z + o); 0.966 is the
#: camera the seed code's hand-tuned 1/0.966 factor was for
DEPTH_BIASES = ((1.003, 0.0), (1.005, 0.0), (1.01, 0.0), (1.03, 0.0), (1.0, 0.001),
                (1.0, 0.003), (1.01, 0.002), (0.966, 0.0))

#: the paper's counts: (static clouds, dynamic views)
DEFAULT_COUNTS = {"plane": (40, 25), "sphere": (40, 40)}
#: camera-frame perturbations of X: 1 deg about each camera axis, 3 mm along each
PERTURBATIONS = {f"rot_1deg_{a}": ("rot", i, np.radians(1.0)) for i, a in enumerate("xyz")}
PERTURBATIONS.update({f"trans_3mm_{a}": ("trans", i, 0.003) for i, a in enumerate("xyz")})
_FIT_POINTS = 4000  # object points per cloud used by a fit (even stride)


@dataclass
class ScanSet:
    """Scans of one object: camera-frame object points and flange poses per cloud."""

    spec: ObjectSpec
    T_flange_cam: np.ndarray  # the true X (simulated ground truth)
    static_points_cam: list
    static_T_base_flange: list
    dynamic_points_cam: list
    dynamic_T_base_flange: list
    fits_static: list = field(default_factory=list)   # camera-frame fits
    fits_dynamic: list = field(default_factory=list)
    captures: list = field(default_factory=list)  # dynamic scans as Captures (keep_full)
    object_index: list = field(default_factory=list)  # their object points
    views: list = field(default_factory=list)  # joint vectors of the dynamic views
    gains: np.ndarray | None = None  # offset_gains of the chosen static pose


def _fit(kind, P):
    P = P[stride_subsample(len(P), _FIT_POINTS)]
    return fit_plane(P) if kind == "plane" else fit_sphere(P)


def acquire(spec: ObjectSpec, T_flange_cam, *, n_static=None, n_dynamic=None, seed: int = 0,
            noise=None, robot: str = "ur5e", keep_full: bool = False, progress=None,
            view_kw=None, views=None) -> ScanSet:
    """Simulate the static and dynamic scans of ``spec``.

    The static pose is the dynamic view that makes the offset most sensitive in its worst
    direction (:func:`offset_gains`): an error ``d`` at the object (camera frame) moves the
    mean dynamic centre by ``mean_i R_i d`` and the static one by ``R_0 d``, so the
    hemisphere offset is ``|(mean R_i - R_0) d|``; a plane normal sees the horizontal part
    of ``(mean R_i - R_0) w`` for a rotation error ``w``. The view maximising the smallest
    singular value of that gain is chosen (from a fixed view a 3 mm error along the optical
    axis showed as 1.24-1.45 mm). ``views``: joint vectors from an earlier
    :func:`plan_views` (planning is the slow part).
    """
    ns, nd = DEFAULT_COUNTS[spec.kind]
    ns, nd = ns if n_static is None else n_static, nd if n_dynamic is None else n_dynamic
    rig = object_rig(spec, T_flange_cam, robot=robot, noise=noise)
    rng = np.random.default_rng(seed)
    views = list(views) if views is not None else plan_views(rig, nd, rng, **(view_kw or {}))
    out_views = views
    robot_model = get_robot(robot)
    R = [(robot_model.fk(q) @ rig.T_flange_cam)[:3, :3] for q in views]
    gains = [offset_gains(spec.kind, R, i) for i in range(len(R))]
    i_static = int(np.argmax([g[-1] for g in gains]))
    static = scan_view(rig, views[i_static], rng, repeats=ns)
    it = views if progress is None else progress(views, len(views), f"scanning {spec.kind}")
    dynamic = [scan_view(rig, q, rng)[0] for q in it]
    index = [extract_object(s.points_cam, spec.kind) for s in static + dynamic]
    obj = [s.points_cam[i] for s, i in zip(static + dynamic, index)]
    out = ScanSet(spec, rig.T_flange_cam, obj[:ns], [s.T_base_flange for s in static],
                  obj[ns:], [s.T_base_flange for s in dynamic])
    out.fits_static = [_fit(spec.kind, P) for P in out.static_points_cam]
    out.fits_dynamic = [_fit(spec.kind, P) for P in out.dynamic_points_cam]
    if keep_full:  # whole dynamic scans as captures (for lrbo verify) and their object index
        out.captures = [object_capture(rig, s) for s in dynamic]
        out.object_index = index[ns:]
    out.views = out_views
    out.gains = gains[i_static]
    return out


def offset_gains(kind: str, R_list, i_static: int) -> np.ndarray:
    """Singular values of the map from a camera-frame error to the dynamic - static offset.

    sphere: ``mean_i R_i - R_static`` (3 values, mm of offset per mm of error at the
    object); plane: its horizontal rows (2 values, deg of normal offset per deg of
    rotation error; the third direction of rotation is never seen by the offset)."""
    R = np.asarray(R_list, float)
    G = R.mean(0) - R[i_static]
    return np.linalg.svd(G[:2] if kind == "plane" else G, compute_uv=False)


def perturb(X, name: str) -> np.ndarray:
    """``X @ E``: X with a camera-frame error from :data:`PERTURBATIONS` (or ``"none"``)."""
    if name == "none":
        return np.asarray(X, float).copy()
    kind, axis, size = PERTURBATIONS[name]
    e = np.zeros(3)
    e[axis] = size
    E = (make_transform(Rotation.from_rotvec(e).as_matrix()) if kind == "rot"
         else make_transform(t=e))
    return np.asarray(X, float) @ E


def _map_fit(kind, fit, T_base_cam):
    """A camera-frame fit in the base frame: per-cloud metric row (units in the keys)."""
    R, t = T_base_cam[:3, :3], T_base_cam[:3, 3]
    if kind == "plane":
        n = R @ fit.normal
        d = fit.offset_m + n @ t
        n, d = (n, d) if n[2] >= 0 else (-n, -d)
        return {"angle_deg": plane_angle_deg(n), "rms_mm": 1e3 * fit.rms_m,
                "nx": n[0], "ny": n[1], "nz": n[2], "offset_mm": 1e3 * d}
    c = R @ fit.centre + t
    return {"centre_x_mm": 1e3 * c[0], "centre_y_mm": 1e3 * c[1], "centre_z_mm": 1e3 * c[2],
            "radius_mm": 1e3 * fit.radius_m, "rms_mm": 1e3 * fit.rms_m}


def _corrector(depth_model):
    """Points -> points with the depth model (scale, offset_m) undone (None: unchanged)."""
    if depth_model is None:
        return lambda P: P
    return lambda P: apply_depth_model(P, *depth_model)


def _frame(kind, fits, poses, X, depth_model=None, points=None):
    import pandas as pd

    if depth_model is not None:  # re-fit on corrected points (depth model not rigid)
        fits = [_fit(kind, _corrector(depth_model)(P)) for P in points]
    df = pd.DataFrame([_map_fit(kind, f, A @ X) for f, A in zip(fits, poses)])
    if kind == "sphere":
        df["dc_mm"] = 1e3 * centre_distances_m(df[["centre_x_mm", "centre_y_mm",
                                                   "centre_z_mm"]].to_numpy() / 1e3)
    return df


def _icp_frame(kind, scans: ScanSet, X, ref_fit_row, depth_model=None):
    """Dynamic views registered onto the first static cloud (base frame), then fit."""
    import pandas as pd

    corr = _corrector(depth_model)
    ref = transform_points(scans.static_T_base_flange[0] @ X, corr(scans.static_points_cam[0]))
    ref = ref[stride_subsample(len(ref), 6000)]
    if kind == "plane":
        nrm = np.broadcast_to(np.array([ref_fit_row["nx"], ref_fit_row["ny"],
                                        ref_fit_row["nz"]]), ref.shape).copy()
    else:
        c = 1e-3 * np.array([ref_fit_row[k] for k in ("centre_x_mm", "centre_y_mm",
                                                       "centre_z_mm")])
        nrm = (ref - c) / np.linalg.norm(ref - c, axis=1, keepdims=True)
    rows, moved = [], []
    for P, A in zip(scans.dynamic_points_cam, scans.dynamic_T_base_flange):
        Pb = transform_points(A @ X, corr(P))
        icp = refine_icp(Pb, ref, nrm, np.eye(4), schedule=((0.01, 20), (0.004, 20)),
                         max_points=3000)
        Pc = transform_points(invert_transform(icp.T_cam_base), Pb)
        moved.append(Pc)
        rows.append(_map_fit(kind, _fit(kind, Pc), np.eye(4)))
    df = pd.DataFrame(rows)
    if kind == "sphere":
        df["dc_mm"] = 1e3 * centre_distances_m(df[["centre_x_mm", "centre_y_mm",
                                                   "centre_z_mm"]].to_numpy() / 1e3)
    return df, moved


@dataclass
class ProtocolResult:
    """Per-cloud frames (units in the column names), the offsets and the true errors."""

    kind: str
    static: object
    dynamic: object
    dynamic_icp: object | None
    summary: dict
    fused_base: np.ndarray | None = None


def _mean_normal(df):
    n = df[["nx", "ny", "nz"]].to_numpy().mean(0)
    return n / np.linalg.norm(n)


def _centre(df):
    return df[["centre_x_mm", "centre_y_mm", "centre_z_mm"]].to_numpy().mean(0)


def _summary(kind, st, dy, ic, spec: ObjectSpec, fused_fit):
    out = {}
    if kind == "plane":
        ns, nd = _mean_normal(st), _mean_normal(dy)
        out["normal_offset_deg"] = normal_angle_deg(ns, nd)
        out["paper_angle_offset_deg"] = abs(dy["angle_deg"].mean() - st["angle_deg"].mean())
        out["rms_offset_mm"] = abs(dy["rms_mm"].mean() - st["rms_mm"].mean())
        out["dynamic_normal_spread_deg"] = float(np.sqrt(np.mean(
            [normal_angle_deg(r, nd) ** 2 for r in dy[["nx", "ny", "nz"]].to_numpy()])))
        out["true_normal_error_deg"] = normal_angle_deg(nd, spec.true_normal)
        out["static_true_normal_error_deg"] = normal_angle_deg(ns, spec.true_normal)
        if ic is not None:
            out["icp_normal_offset_deg"] = normal_angle_deg(ns, _mean_normal(ic))
            out["icp_paper_angle_offset_deg"] = abs(ic["angle_deg"].mean()
                                                    - st["angle_deg"].mean())
        out["fused_rms_mm"] = 1e3 * fused_fit.rms_m
        out["fused_angle_deg"] = plane_angle_deg(fused_fit.normal)
    else:
        cs, cd = _centre(st), _centre(dy)
        for a, v in zip("xyz", np.abs(cd - cs)):
            out[f"centre_offset_{a}_mm"] = float(v)
        out["centre_offset_mm"] = float(np.linalg.norm(cd - cs))
        out["dc_offset_mm"] = abs(dy["dc_mm"].mean() - st["dc_mm"].mean())
        out["radius_offset_mm"] = abs(dy["radius_mm"].mean() - st["radius_mm"].mean())
        out["rms_offset_mm"] = abs(dy["rms_mm"].mean() - st["rms_mm"].mean())
        out["dynamic_dc_mean_mm"] = float(dy["dc_mm"].mean())
        out["true_centre_error_mm"] = float(np.linalg.norm(cd - 1e3 * spec.true_centre))
        out["static_true_centre_error_mm"] = float(np.linalg.norm(cs - 1e3 * spec.true_centre))
        if ic is not None:
            out["icp_centre_offset_mm"] = float(np.linalg.norm(_centre(ic) - cs))
        out["fused_rms_mm"] = 1e3 * fused_fit.rms_m
        out["fused_radius_mm"] = 1e3 * fused_fit.radius_m
        out["fused_centre_error_mm"] = float(np.linalg.norm(fused_fit.centre
                                                            - spec.true_centre) * 1e3)
    return {k: float(v) for k, v in out.items()}


def run_protocol(scans: ScanSet, X, *, icp: bool = True, depth_model=None,
                 keep_fused: bool = False) -> ProtocolResult:
    """Static, dynamic (and dynamic + ICP) tests of ``scans`` with the calibration ``X``
    (T_flange_cam). ``depth_model`` = (scale, offset_m) corrects every cloud first (the
    depth model a calibration estimated)."""
    kind = scans.spec.kind
    X = np.asarray(X, float)
    dm = None if depth_model is None or tuple(depth_model) == (1.0, 0.0) else depth_model
    st = _frame(kind, scans.fits_static, scans.static_T_base_flange, X, dm,
                scans.static_points_cam)
    dy = _frame(kind, scans.fits_dynamic, scans.dynamic_T_base_flange, X, dm,
                scans.dynamic_points_cam)
    ic = _icp_frame(kind, scans, X, st.iloc[0], dm)[0] if icp else None
    corr = _corrector(dm)
    fused = np.vstack([transform_points(A @ X, corr(P)[stride_subsample(len(P), 1500)])
                       for P, A in zip(scans.dynamic_points_cam, scans.dynamic_T_base_flange)])
    fused_fit = fit_plane(fused) if kind == "plane" else fit_sphere(fused)
    summary = _summary(kind, st, dy, ic, scans.spec, fused_fit)
    err = transform_errors(X, scans.T_flange_cam)
    summary.update(x_rotation_error_deg=err["rotation_deg"],
                   x_translation_error_mm=err["translation_mm"])
    if scans.gains is not None:
        summary.update(offset_gain_min=float(scans.gains[-1]),
                       offset_gain_max=float(scans.gains[0]))
    return ProtocolResult(kind, st, dy, ic, summary, fused if keep_fused else None)


# ------------------------------------------------------------- calibrations of the rig
def calibrate_rig(rig_seed: int, seeds, *, noise=None, config=None, robot: str = "ur5e"):
    """Single-shot eye-in-hand calibrations of one simulated rig (one true X), one per
    seed: [(seed, CalibrationResult, Capture)]; the true X is each capture's ground truth."""
    from ..calibration import calibrate_capture
    from ..sim.cell import simulate_capture

    out = []
    for sd in seeds:
        cap = simulate_capture(robot, "eye-in-hand", int(sd), rig_seed=rig_seed,
                               noise=noise).capture
        out.append((int(sd), calibrate_capture(cap, config), cap))
    return out


def _row(res, variant, scale, offset_m):
    err = res.error or {"rotation_deg": np.nan, "translation_mm": np.nan}
    dm = res.extra.get("depth_model", {})
    return {"variant": variant, "camera_scale": scale, "camera_offset_mm": 1e3 * offset_m,
            "ok": res.ok, "rotation_error_deg": err["rotation_deg"],
            "translation_error_mm": err["translation_mm"],
            "estimated_scale": res.quality.get("depth_scale", np.nan),
            "estimated_offset_mm": res.quality.get("depth_offset_mm", np.nan),
            "applied_scale": dm.get("scale", 1.0), "applied_offset_mm": 1e3 * dm.get(
                "offset_m", 0.0), "correction": res.quality.get("depth_correction", "")}


def depth_calibrations(scale: float, offset_m: float, rig_seed: int, seeds, *,
                       progress=None) -> tuple:
    """Calibrations of a camera with the depth bias ``z' = scale z + offset_m``:

    ``off``: depth_scale "fixed" (a perfect camera assumed); ``auto``: the default
    estimation against the base (corrects only beyond 2 x max(1-sigma, 0.3% / 3 mm));
    ``auto_floor_0.1pct``: the same with floors of 0.1% / 1 mm;
    ``known``: the mean of the ``auto`` estimates over ``seeds`` applied as a known depth
    model to every capture (``lrbo calibrate --depth-scale result.json``'s workflow).
    Returns (rows (list of dicts), {variant: [CalibrationResult per seed]}).
    """
    from ..calibration import calibrate_capture
    from ..config import CalibrationConfig
    from ..sim.cell import NoiseModel, simulate_capture

    noise = NoiseModel(depth_scale=scale, depth_offset_m=offset_m)
    caps = [simulate_capture("ur5e", "eye-in-hand", int(sd), rig_seed=rig_seed,
                             noise=noise).capture for sd in seeds]
    base = CalibrationConfig()
    low = base.replace(depth_scale_floor=0.001, depth_offset_floor_m=0.001)
    res = {"off": [calibrate_capture(c, base.replace(depth_scale="fixed")) for c in caps],
           "auto": [calibrate_capture(c, base) for c in caps],
           "auto_floor_0.1pct": [calibrate_capture(c, low) for c in caps]}
    est_s = np.nanmean([r.quality.get("depth_scale", np.nan) for r in res["auto"]])
    est_o = np.nanmean([r.quality.get("depth_offset_mm", np.nan) for r in res["auto"]]) / 1e3
    known = base.replace(depth_scale=float(est_s), depth_offset_m=float(est_o))
    res["known"] = [calibrate_capture(c, known) for c in caps]
    rows = [_row(r, v, scale, offset_m) for v, rs in res.items() for r in rs]
    return rows, res
