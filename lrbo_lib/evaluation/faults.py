"""Fault injection (SIMULATED): the real-world mistakes of issue 11, built from clean
simulated captures, to check that lrbo is never confidently wrong.

Each fault is a pure function ``fault(source, rng, ...) -> Capture``. ``source`` is a clean
:class:`lrbo_lib.capture.Capture` or a :class:`lrbo_lib.sim.cell.SimulatedCapture`; it is
never modified, and a new capture is returned. A fault that does not apply to the
capture's mode raises ValueError. Building the capture may itself raise
:class:`lrbo_lib.capture.CaptureError` when ``Capture`` refuses the faulty values.

**Ground truth stays the true X** (``T_flange_cam`` or ``T_base_cam`` of the simulated
rig, OpenCV camera frame) whatever the fault, so that ``CalibrationResult.error`` says how
far the answer is from the real mounting. For ``tcp_pose`` faults
``Capture.T_cam_base_gt()`` is therefore wrong (it chains the faulty ``tcp_pose``); use the
clean capture's. The fault and its parameters are recorded in ``meta["fault"]``.

:data:`FAULTS`: name -> ``(function, modes)``; :func:`fault_set`: a labelled set;
:func:`evaluate_case`: refused / flagged / corrected / wrong (ok but off > 1 deg or 5 mm).
"""

from __future__ import annotations

import copy
import tempfile
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..calibration import calibrate_capture
from ..capture import Capture, CaptureError, load_capture, save_capture
from ..robots import get_robot
from ..sim.cell import CameraModel, NoiseModel, SimulatedCapture, render, simulate_capture
from ..sim.poses import random_clear_arm_q
from ..transforms import make_transform, ur_pose_from_transform

__all__ = ["FAULTS", "FaultCase", "fault_set", "evaluate_case", "classify", "rescale_depth",
           "depth_bias", "opengl_convention", "mirrored", "tcp_position_mm",
           "tcp_rotation_deg", "tcp_other_pose", "tcp_tool_offset", "joint_offset",
           "joints_other_moment", "wrong_intrinsics", "bowed_surface", "stepped_surface",
           "other_frame", "OPTICAL_TO_BODY", "wrong_principal_point",
           "ROT_TOL_DEG", "TRANS_TOL_MM"]

ROT_TOL_DEG, TRANS_TOL_MM = 1.0, 5.0  # right = within these of the simulated truth (deg, mm)
BOTH = ("eye-in-hand", "eye-to-hand")


# ----------------------------------------------------------------------- helpers
def _capture(source) -> Capture:
    return source.capture if isinstance(source, SimulatedCapture) else source


def _derive(source, fault: dict, **changes) -> Capture:
    """A new validated Capture (may raise CaptureError): deep copies of ``source``'s fields,
    ``changes`` applied, ``meta["fault"] = fault``."""
    cap = _capture(source)
    fields = copy.deepcopy({k: v for k, v in vars(cap).items() if k not in changes})
    fields["meta"] = dict(fields.get("meta") or {}, fault=fault)
    fields["source"] = None
    return Capture(**fields, **changes)


def _require(source, modes, name):
    mode = _capture(source).mode
    if mode not in modes:
        raise ValueError(f"fault {name!r} applies to {list(modes)}, not to {mode!r}")


# ------------------------------------------------------------------- depth faults
def wrong_intrinsics(source, rng=None, *, lateral_scale: float = 1.03,
                     lateral_scale_y: float | None = None) -> Capture:
    """The cloud deprojected with focal lengths ``1 / lateral_scale`` of the true ones (a
    miscalibrated or another stream's intrinsics): ``x' = k x``, ``y' = k y``, ``z' = z``
    with ``k = lateral_scale`` (fx's), and ``lateral_scale_y`` for y (fy's) when given.
    The depths are right, the rays are not."""
    P = _capture(source).points_cam
    k = float(lateral_scale)
    ky = k if lateral_scale_y is None else float(lateral_scale_y)
    fault = {"name": "wrong_intrinsics", "lateral_scale": k}
    if lateral_scale_y is not None:
        fault["lateral_scale_y"] = ky
    return _derive(source, fault, points_cam=P * np.array([k, ky, 1.0]))


def wrong_principal_point(source, rng=None, *, shift_x: float = 0.0,
                          shift_y: float = 0.0) -> Capture:
    """The cloud deprojected with the principal point off by ``shift_x`` fx and ``shift_y``
    fy pixels (another resolution's or a crop's cx, cy): ``x' = x + shift_x z``, ``y' = y +
    shift_y z``, the depths right. Every ray is turned by about atan(shift): at one range a
    camera rotation, which the depths alone tell apart (``gate_principal_point``;
    ``benchmarks/principal_point.py``)."""
    P = _capture(source).points_cam
    fault = {"name": "wrong_principal_point", "shift_x": float(shift_x),
             "shift_y": float(shift_y)}
    return _derive(source, fault, points_cam=P + P[:, 2:3] * np.array([shift_x, shift_y, 0.0]))


def _table_points(source):
    """(points_cam, T_cam_base_gt, which points are the surface the base stands on: within
    3 cm of the true base's z = 0 plane and beyond 0.12 m of its axis, their distance from
    the axis) of a capture, for the surface faults."""
    cap = _capture(source)
    P, T = cap.points_cam, cap.T_cam_base_gt()
    n, c = T[:3, 2], T[:3, 3]
    h = (P - c) @ n
    r = np.linalg.norm((P - c) - h[:, None] * n, axis=1)
    return P, T, (np.abs(h) < 0.03) & (r > 0.12), r


def bowed_surface(source, rng=None, *, sag_m: float, radius_m: float = 0.5) -> Capture:
    """The surface the base stands on bowed (not a camera fault; a table that is not flat):
    its points (within 3 cm of the true base's z = 0 plane, beyond 0.12 m of its axis)
    moved along their rays so that their height changes by ``sag_m (r / radius_m)^2`` at
    distance r from the base axis (``sag_m`` < 0: the table falls away from the base). The
    base, the robot and the ground truth are unchanged."""
    P, T, on, r = _table_points(source)
    u, n = P / P[:, 2:3], T[:3, 2]
    dz = np.where(on, float(sag_m) * (r / float(radius_m)) ** 2 / (u @ n), 0.0)
    return _derive(source, {"name": "bowed_surface", "sag_m": float(sag_m),
                            "radius_m": float(radius_m)}, points_cam=u * (P[:, 2] + dz)[:, None])


def stepped_surface(source, rng=None, *, height_m: float, at_m: float = 0.2,
                    width_m: float | None = None) -> Capture:
    """The surface the base stands on with a local feature, not a bow: its points (as in
    :func:`bowed_surface`) whose base-frame x is beyond ``at_m`` raised by ``height_m``
    along their rays. With ``width_m`` None that is a step (the edge of a mat the base
    stands beside); with a width, a strip ``at_m`` to ``at_m + width_m`` (a cable cover).
    The base, the robot and the ground truth are unchanged."""
    P, T, on, _ = _table_points(source)
    x = (P - T[:3, 3]) @ T[:3, 0]
    on &= x > at_m
    if width_m is not None:
        on &= x < at_m + float(width_m)
    u, n = P / P[:, 2:3], T[:3, 2]
    dz = np.where(on, float(height_m) / (u @ n), 0.0)
    return _derive(source, {"name": "stepped_surface", "height_m": float(height_m),
                            "at_m": float(at_m), "width_m": width_m},
                   points_cam=u * (P[:, 2] + dz)[:, None])


def rescale_depth(source, rng=None, *, scale: float = 1.0, offset_m: float = 0.0) -> Capture:
    """Systematic depth error applied to the points: ``p' = d (s z + o)`` with ``d = p / z``.

    Parameters
    ----------
    source : Capture or SimulatedCapture (camera frame, metres, every z > 0)
    rng : unused (deterministic); scale : s, dimensionless (1.03 = depths read 3% long)
    offset_m : o, metres, added to each point's depth z along its viewing ray
    """
    P = _capture(source).points_cam
    z = P[:, 2:3]
    if np.any(z <= 0):
        raise ValueError("rescale_depth needs every point at z > 0 (OpenCV camera frame)")
    return _derive(source, {"name": "rescale_depth", "scale": scale, "offset_m": offset_m},
                   points_cam=P / z * (scale * z + offset_m))


def depth_bias(source, rng, *, scale: float = 1.0, offset_m: float = 0.0) -> Capture:
    """Re-simulate the capture with the simulator's systematic depth error
    (``NoiseModel(depth_scale=scale, depth_offset_m=offset_m)``), so that range clipping,
    dropouts and random noise act on the biased depth as in a real camera.

    Parameters
    ----------
    source : SimulatedCapture
        Its scene is re-rendered from the same ``T_base_cam`` and camera (``meta["camera"]``,
        else the default; same view and ground truth), new noise drawn from ``rng``. A
        simulated Capture is re-simulated from its ``meta["seed"]`` / ``meta["rig_seed"]``
        (its camera, default clutter), which can
        pick another viewpoint when the bias changes which views pass the visibility check.
    rng : numpy.random.Generator (noise realisation; ignored for a plain Capture)
    scale, offset_m : s (dimensionless) and o (metres) in ``z' = s z + o``
    """
    cap = _capture(source)
    noise = dict(cap.meta.get("noise") or NoiseModel().__dict__)
    noise["correlated_grid"] = tuple(noise.get("correlated_grid", (12, 16)))
    model = replace(NoiseModel(**noise), depth_scale=scale, depth_offset_m=offset_m)
    fault = {"name": "depth_bias", "scale": scale, "offset_m": offset_m}
    camera = CameraModel(**cap.meta["camera"]) if cap.meta.get("camera") else None
    if isinstance(source, SimulatedCapture):
        scan = render(source.scene, source.T_base_cam, camera, model, rng)
        out = _derive(source, fault, points_cam=scan.points_cam)
    else:
        if not cap.meta.get("simulated") or "seed" not in cap.meta:
            raise ValueError("depth_bias re-simulates: it needs a simulated capture with "
                             "meta['seed'] (or a SimulatedCapture)")
        sim = simulate_capture(cap.robot, cap.mode, int(cap.meta["seed"]), noise=model,
                               camera=camera, rig_seed=cap.meta.get("rig_seed"),
                               mount=cap.meta.get("mount", "table"))
        out = _derive(sim.capture, fault)
    out.meta["noise"] = dict(model.__dict__)
    return out


# -------------------------------------------------------------- camera convention
def opengl_convention(source, rng=None) -> Capture:
    """The cloud in the OpenGL camera convention (x right, y up, z backward): y and z of
    every point negated, so every point lies at z < 0. Ground truth stays the OpenCV X."""
    P = _capture(source).points_cam * np.array([1.0, -1.0, -1.0])
    return _derive(source, {"name": "opengl_convention"}, points_cam=P)


def mirrored(source, rng=None, axis: int = 0) -> Capture:
    """A left-handed (mirrored) cloud: x (``axis`` 0) or y (``axis`` 1) of every point
    negated (camera frame). The y mirror keeps the pixel order's x/z growing along the
    rows (a y-up, z-forward camera such as a game engine's), so only the fit can see it."""
    if axis not in (0, 1):
        raise ValueError(f"axis must be 0 (x) or 1 (y), not {axis!r}")
    flip = np.ones(3)
    flip[axis] = -1.0
    P = _capture(source).points_cam * flip
    return _derive(source, {"name": "mirrored", "axis": "xy"[axis]}, points_cam=P)


#: a camera body frame (x forward, y left, z up, as ROS's camera_link) from the optical one
OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def other_frame(source, rng=None, *, frame: str = "flange", tool_m: float = 0.15) -> Capture:
    """The cloud written in another frame than the camera's optical one: ``"flange"``
    (eye-in-hand: a hand-eye transform already applied by the camera's SDK or a driver; the
    answer is then about the identity), ``"tool"`` (eye-in-hand: a TCP ``tool_m`` along the
    flange's z; the answer is then that offset), ``"base"`` (the robot base) or
    ``"camera_link"`` (a camera body frame, :data:`OPTICAL_TO_BODY`). Ground truth stays
    the optical frame's X."""
    cap = _capture(source)
    X = next(iter(cap.ground_truth.values()))
    if frame in ("flange", "tool"):
        _require(source, ("eye-in-hand",), f"other_frame({frame})")
        R, t = X[:3, :3], X[:3, 3] - (0.0, 0.0, tool_m if frame == "tool" else 0.0)
    elif frame == "base":
        T = _flange(cap) @ X if cap.mode == "eye-in-hand" else X
        R, t = T[:3, :3], T[:3, 3]
    elif frame == "camera_link":
        R, t = OPTICAL_TO_BODY, np.zeros(3)
    else:
        raise ValueError(f"frame must be 'flange', 'tool', 'base' or 'camera_link', not {frame!r}")
    return _derive(source, {"name": "other_frame", "frame": frame},
                   points_cam=cap.points_cam @ R.T + t)


# ------------------------------------------------------------ eye-in-hand tcp_pose
def _flange(cap) -> np.ndarray:
    return get_robot(cap.robot).fk(cap.joints_rad)


def tcp_position_mm(source, rng=None) -> Capture:
    """Eye-in-hand: ``tcp_pose`` position written in millimetres (x, y, z times 1000)."""
    _require(source, ("eye-in-hand",), "tcp_position_mm")
    pose = ur_pose_from_transform(_flange(_capture(source)))
    pose[:3] *= 1000.0
    return _derive(source, {"name": "tcp_position_mm"}, tcp_pose=pose)


def tcp_rotation_deg(source, rng=None) -> Capture:
    """Eye-in-hand: ``tcp_pose`` rotation vector written in degrees instead of radians."""
    _require(source, ("eye-in-hand",), "tcp_rotation_deg")
    pose = ur_pose_from_transform(_flange(_capture(source)))
    pose[3:] = np.degrees(pose[3:])
    return _derive(source, {"name": "tcp_rotation_deg"}, tcp_pose=pose)


def tcp_other_pose(source, rng) -> Capture:
    """Eye-in-hand: ``tcp_pose`` read at another moment than the joints (the DH flange pose
    of a random arm configuration drawn from ``rng``); ``joints_rad`` unchanged."""
    _require(source, ("eye-in-hand",), "tcp_other_pose")
    robot = get_robot(_capture(source).robot)
    q = random_clear_arm_q(robot, rng)
    return _derive(source, {"name": "tcp_other_pose", "tcp_joints_rad": q.tolist()},
                   tcp_pose=ur_pose_from_transform(robot.fk(q)))


def tcp_tool_offset(source, rng=None, *, offset_m=(0.0, 0.0, 0.15)) -> Capture:
    """Eye-in-hand: a TCP (tool) offset left set on the controller, so ``tcp_pose`` is
    ``T_base_flange @ T(offset_m)`` (offset in metres, flange frame; default 15 cm along z)."""
    _require(source, ("eye-in-hand",), "tcp_tool_offset")
    T = _flange(_capture(source)) @ make_transform(t=np.asarray(offset_m, dtype=np.float64))
    return _derive(source, {"name": "tcp_tool_offset", "offset_m": list(offset_m)},
                   tcp_pose=ur_pose_from_transform(T))


# --------------------------------------------------------- eye-to-hand joint state
def joint_offset(source, rng=None, *, joint: int = 0, offset_deg: float = 90.0,
                 tcp: str = "consistent") -> Capture:
    """Eye-to-hand: the joint state does not belong to the cloud: ``joints_rad[joint]`` off
    by ``offset_deg`` degrees (wrapped into [-2 pi, 2 pi]). ``tcp="consistent"``: ``tcp_pose``
    is the DH flange pose of the faulty joints (both read at another moment); ``"true"``:
    the true ``tcp_pose`` is kept (only the joints are wrong); ``"none"``: no ``tcp_pose``
    (a hand-made capture with the joints only)."""
    _require(source, ("eye-to-hand",), "joint_offset")
    cap = _capture(source)
    q = cap.joints_rad.copy()
    q[joint] += np.radians(offset_deg)
    if abs(q[joint]) > 2 * np.pi:
        q[joint] -= np.sign(q[joint]) * 2 * np.pi
    pose = None if tcp == "none" else ur_pose_from_transform(
        get_robot(cap.robot).fk(q if tcp == "consistent" else cap.joints_rad))
    return _derive(source, {"name": "joint_offset", "joint": joint, "offset_deg": offset_deg,
                            "tcp": tcp}, joints_rad=q, tcp_pose=pose)


def joints_other_moment(source, rng) -> Capture:
    """Eye-to-hand: the whole joint state (and a ``tcp_pose`` consistent with it) was read
    at another moment: a random arm pose above the table, drawn from ``rng``."""
    _require(source, ("eye-to-hand",), "joints_other_moment")
    cap = _capture(source)
    robot = get_robot(cap.robot)
    q = random_clear_arm_q(robot, rng)
    return _derive(source, {"name": "joints_other_moment", "joints_rad": q.tolist()},
                   joints_rad=q, tcp_pose=ur_pose_from_transform(robot.fk(q)))


#: name -> (function(source, rng) -> Capture, modes it applies to)
FAULTS = {
    "depth_scale_1.03": (partial(depth_bias, scale=1.03), BOTH),
    "depth_scale_0.97": (partial(depth_bias, scale=0.97), BOTH),
    "depth_offset_+15mm": (partial(depth_bias, offset_m=0.015), BOTH),
    "depth_offset_-15mm": (partial(depth_bias, offset_m=-0.015), BOTH),
    "depth_offset_+20mm": (partial(depth_bias, offset_m=0.020), BOTH),
    "points_scale_1.03": (partial(rescale_depth, scale=1.03), BOTH),
    "opengl_convention": (opengl_convention, BOTH),
    "mirrored": (mirrored, BOTH),
    "tcp_position_mm": (tcp_position_mm, ("eye-in-hand",)),
    "tcp_rotation_deg": (tcp_rotation_deg, ("eye-in-hand",)),
    "tcp_other_pose": (tcp_other_pose, ("eye-in-hand",)),
    "tcp_tool_offset_150mm": (tcp_tool_offset, ("eye-in-hand",)),
    "theta1_+90deg": (partial(joint_offset, joint=0, offset_deg=90.0), ("eye-to-hand",)),
    "theta1_+90deg_true_tcp": (partial(joint_offset, offset_deg=90.0, tcp="true"),
                               ("eye-to-hand",)),
    "theta1_+10deg": (partial(joint_offset, joint=0, offset_deg=10.0), ("eye-to-hand",)),
    "theta2_+20deg": (partial(joint_offset, joint=1, offset_deg=20.0), ("eye-to-hand",)),
    "mirrored_y": (partial(mirrored, axis=1), BOTH),
    "theta2_-10deg": (partial(joint_offset, joint=1, offset_deg=-10.0), ("eye-to-hand",)),
    "joints_other_moment": (joints_other_moment, ("eye-to-hand",)),
    # a few degrees of θ1: 30-60 mm of X at 1 m, and the shoulder alone hides it
    "theta1_+3deg": (partial(joint_offset, joint=0, offset_deg=3.0), ("eye-to-hand",)),
    "theta1_-5deg": (partial(joint_offset, joint=0, offset_deg=-5.0), ("eye-to-hand",)),
    # scale and offset that nearly cancel at 0.9 m: the base's depth is about right there
    # and its size is 1% off, which one capture barely tells apart from a perfect camera
    "depth_scale_1.01_offset_-9mm": (partial(depth_bias, scale=1.01, offset_m=-0.009), BOTH),
    # the joints alone (no tcp_pose): the cloud checks θ1 only modulo the base's 90°
    # symmetry (added last: a fault's rng is seeded by its index in this table)
    "theta1_+90deg_no_tcp": (partial(joint_offset, offset_deg=90.0, tcp="none"),
                             ("eye-to-hand",)),
    # focal lengths 3% short: the base looks 3% wider at the right depth, which one
    # capture cannot tell from a depth offset of about 3% of its range (a known hole:
    # corrected as a 12-15 mm offset, X 13-23 mm off and ok; benchmarks/FAULTS_LOG.md)
    "intrinsics_lateral_1.03": (partial(wrong_intrinsics, lateral_scale=1.03), BOTH),
    # the elbow off: the forearm joins the fit (fit_forearm) where the joints put it, so a
    # θ3 that does not belong to the cloud pulls X (eye-to-hand X does not use θ3 otherwise)
    "theta3_+3deg": (partial(joint_offset, joint=2, offset_deg=3.0), ("eye-to-hand",)),
    "theta3_-1deg": (partial(joint_offset, joint=2, offset_deg=-1.0), ("eye-to-hand",)),
    # fx and fy apart (stop 39): fx alone 3% short, and fx and fy 3% off opposite ways (a
    # stream's intrinsics for another resolution or aspect). One lateral scale reads about
    # 1 for both; k_x - k_y shows them (the fx-against-fy check of stop 38)
    "intrinsics_fx_1.03": (partial(wrong_intrinsics, lateral_scale=1.03, lateral_scale_y=1.0),
                           BOTH),
    "intrinsics_fx_1.03_fy_0.97": (partial(wrong_intrinsics, lateral_scale=1.03,
                                           lateral_scale_y=0.97), BOTH),
    # the cloud in another frame than the camera's (stop 39): eye-in-hand in the flange's
    # (X came out the identity, 56-101 mm off, and ok before the flange-distance floor), in
    # the robot base's, and in a camera body frame (x forward; a minority of it at z <= 0
    # was let through, then flagged with an unexplained infinite predicted error)
    "frame_flange": (partial(other_frame, frame="flange"), ("eye-in-hand",)),
    "frame_base": (partial(other_frame, frame="base"), BOTH),
    "frame_camera_link": (partial(other_frame, frame="camera_link"), BOTH),
    # ... and in a 150 mm TCP's frame: X came out that offset, 122-140 mm off, and ok
    "frame_tool_150mm": (partial(other_frame, frame="tool"), ("eye-in-hand",)),
    # the principal point off (stop 40): cx by 2.5% of fx (11 px at fx 425, 16 at 640),
    # and cy alike; every ray turned by 1.4 deg (10-20 px: 15 of 96 wrong and ok before)
    "principal_point_x_0.025": (partial(wrong_principal_point, shift_x=0.025), BOTH),
    "principal_point_y_0.025": (partial(wrong_principal_point, shift_y=0.025), BOTH),
}


class FaultCase(NamedTuple):
    """One labelled case. ``capture`` is None when building it raised; ``error`` is then
    that exception (a CaptureError/ValueError: the capture was refused at construction)."""

    name: str
    mode: str
    seed: int
    capture: Capture | None
    error: Exception | None = None


def fault_set(modes=BOTH, seeds=(0,), faults=None, robot="ur5e", table=None, *,
              noise: NoiseModel | None = None, camera: CameraModel | None = None,
              mount: str = "table", cable: bool = False):
    """Yield :class:`FaultCase` for every mode, seed, and fault that applies to the mode.

    For each (mode, seed) the clean capture ``simulate_capture(robot, mode, seed)`` comes
    first, named ``"clean"``, then each fault in ``faults`` (names of ``table``, default
    :data:`FAULTS`; default all) built from it with ``rng = default_rng([seed, i])`` (i: its
    index in ``table``), so a case is the same whatever subset is asked for. ``table``:
    {name: (function(source, rng) -> Capture, modes)} for faults of one's own. ``noise`` /
    ``camera``: another simulated cell's depth noise and camera (default: the standard ones),
    for the clean captures and every fault built from them; ``mount``: what the robot
    stands on (``lrbo_lib.sim.cell.MOUNTS``); ``robot``: a name or a ``RobotModel`` (e.g.
    one whose links sit off nominal, :mod:`lrbo_lib.sim.arm_nuisance`); ``cable``: a tool
    cable strapped along the upper arm and forearm.
    """
    table = FAULTS if table is None else table
    names = list(table) if faults is None else list(faults)
    unknown = [n for n in names if n not in table and n != "clean"]
    if unknown:
        raise ValueError(f"unknown fault(s) {unknown}; known: {list(table)}")
    for mode in modes:
        for seed in seeds:
            sim = simulate_capture(robot, mode, int(seed), noise=noise, camera=camera,
                                   mount=mount, cable=cable)
            yield FaultCase("clean", mode, int(seed), sim.capture)
            for name in names:
                if name == "clean" or mode not in table[name][1]:
                    continue
                rng = np.random.default_rng([int(seed), list(table).index(name)])
                try:
                    yield FaultCase(name, mode, int(seed), table[name][0](sim, rng))
                except ValueError as exc:  # CaptureError included: refused at construction
                    yield FaultCase(name, mode, int(seed), None, exc)


# ---------------------------------------------------------------------- outcomes
def classify(result) -> str:
    """``"flagged"`` (result.ok False), ``"corrected"`` (ok and within ROT_TOL_DEG /
    TRANS_TOL_MM of the ground truth), else ``"wrong"`` (ok but off, or no ground truth)."""
    if not result.ok:
        return "flagged"
    e = result.error or {}
    rot, tr = e.get("rotation_deg", np.nan), e.get("translation_mm", np.nan)
    return "corrected" if (rot <= ROT_TOL_DEG and tr <= TRANS_TOL_MM) else "wrong"


def evaluate_case(case: FaultCase, config=None, *, roundtrip: bool = True) -> dict:
    """Calibrate one case and label it: ``"refused"`` when the capture was refused at
    construction, by :func:`load_capture` after :func:`save_capture` (``roundtrip``), or by
    ``calibrate_capture`` (CaptureError); else :func:`classify`; ``"crashed"`` on any other
    exception. The in-memory capture is calibrated even when the loader refused it, so the
    row keeps the quality report. Returns a dict: fault, mode, seed, outcome, refused_at,
    message, ok, rotation_deg / translation_mm (vs the simulated truth), quality, timing_s.
    """
    row = {"fault": case.name, "mode": case.mode, "seed": case.seed, "refused_at": None,
           "message": "", "ok": None, "rotation_deg": None, "translation_mm": None,
           "quality": None, "timing_s": None}
    if case.capture is None:
        row.update(outcome="refused", refused_at="construction", message=str(case.error))
        return row
    if roundtrip:
        with tempfile.TemporaryDirectory() as tmp:
            try:
                load_capture(save_capture(case.capture, Path(tmp) / "capture"))
            except CaptureError as exc:
                row.update(refused_at="load", message=str(exc))
    try:
        res = calibrate_capture(case.capture, config)
    except Exception as exc:  # CaptureError: refused; anything else is a bug (crashed)
        refused = isinstance(exc, CaptureError) or row["refused_at"]
        row.update(outcome="refused" if refused else "crashed",
                   refused_at=row["refused_at"] or ("calibrate" if refused else None),
                   message=row["message"] or f"{type(exc).__name__}: {exc}")
        return row
    err = res.error or {}
    row.update(ok=res.ok, rotation_deg=err.get("rotation_deg"),
               translation_mm=err.get("translation_mm"), quality=res.quality,
               timing_s=res.timing_s)
    row["outcome"] = "refused" if row["refused_at"] else classify(res)
    return row
