"""One capture on disk: a camera point cloud plus the robot state it was taken at.

A capture folder holds two files:

``cloud.ply``
    The camera's point cloud, camera frame, in the units named by ``capture.json``
    (``"m"`` or ``"mm"``). ASCII and binary PLY are read; :func:`save_capture` writes
    binary little-endian float32 ``x, y, z`` vertices.
``capture.json``
    ``{"robot": "ur5e", "mode": "eye-in-hand" | "eye-to-hand", "joints_rad": [6],
    "tcp_pose": [6] | null, "units": "m" | "mm",
    "ground_truth": {"T_flange_cam": 4x4} | {"T_base_cam": 4x4}, "meta": {...}}``.
    ``tcp_pose`` (``[x, y, z, rx, ry, rz]``, metres + rotation vector, flange in the base
    frame, zero TCP offset) and the ground truth are **always in metres**; ``units``
    describes ``cloud.ply`` only. ``tcp_pose``, ``ground_truth`` and ``meta`` are optional,
    and free-form fields belong under ``meta``.

In memory every cloud is (N, 3) float64 in metres (see :class:`Capture`).

Checks beyond the format (README, *Capture format*): :func:`check_tcp_pose` (the DH FK of
``joints_rad``), :func:`check_camera_convention` (OpenCV), and the input limits
(``$LRBO_MAX_POINTS``, :data:`NONPHYSICAL_M`; beyond :data:`MAX_RANGE_M`: dropped, counted).
"""

from __future__ import annotations

import copy
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import robots, transforms
from .conventions import camera_convention_problem
from .plyio import PlyError, PlyTooLargeError, read_ply_xyz

__all__ = ["CaptureError", "Capture", "save_capture", "load_capture", "load_captures",
           "check_tcp_pose", "check_camera_convention"]

MODES = ("eye-in-hand", "eye-to-hand")
UNITS = {"m": 1.0, "mm": 1e-3}
GT_KEY = {"eye-in-hand": "T_flange_cam", "eye-to-hand": "T_base_cam"}
REQUIRED = ("robot", "mode", "joints_rad", "units")
ALLOWED = REQUIRED + ("tcp_pose", "ground_truth", "meta")
MIN_POINTS = 100
MM_THRESHOLD = 20.0  # median range from the camera; metres of range are 0.3-3, millimetres 300-3000
#: tcp_pose against the DH forward kinematics of joints_rad: a real controller's calibrated
#: kinematics differ from the nominal DH table by a few mm and a fraction of a degree
TCP_TOL_MM = 10.0
TCP_TOL_DEG = 0.5
MAX_TOOL_OFFSET_M = 0.5  # a position gap up to this, with the rotation agreeing, reads as a TCP offset
MAX_RANGE_M = 20.0  # points farther from the camera are flying pixels: dropped and counted
NONPHYSICAL_M = 1e3  # a cloud mostly farther than this (after units) is refused
DEFAULT_MAX_POINTS = 20_000_000  # PLY vertex cap, checked from the header
MAX_POINTS_ENV = "LRBO_MAX_POINTS"
MAX_JSON_BYTES = 64 << 20  # capture.json holds a few numbers and meta, never this much


class CaptureError(ValueError):
    """A capture folder or :class:`Capture` is unusable; the message names the problem and file."""


@dataclass
class Capture:
    """A point cloud and the robot state at the moment it was taken.

    Attributes
    ----------
    points_cam : (N, 3) float64, metres, camera frame (OpenCV: most points at z > 0)
    robot : str, a name known to :func:`lrbo_lib.robots.get_robot`, e.g. ``"ur5e"``
    mode : str, ``"eye-in-hand"`` (camera on the flange) or ``"eye-to-hand"`` (camera fixed)
    joints_rad : (6,) float64, radians
    tcp_pose : (6,) float64 or None
        ``[x, y, z, rx, ry, rz]`` (metres, rotation vector): the flange pose in the base
        frame as the UR controller reports it with zero TCP offset. Authoritative over FK,
        and checked against it on construction (:func:`check_tcp_pose`).
    ground_truth : dict or None
        ``{"T_flange_cam": (4, 4)}`` (eye-in-hand) or ``{"T_base_cam": (4, 4)}``
        (eye-to-hand), float64, metres.
    meta : dict
        Free-form information (seed, simulator, labels, ...).
    source : str or None
        Folder the capture was loaded from.
    """

    points_cam: np.ndarray
    robot: str
    mode: str
    joints_rad: np.ndarray
    tcp_pose: np.ndarray | None = None
    ground_truth: dict | None = None
    meta: dict = field(default_factory=dict)
    source: str | None = None

    def __post_init__(self):
        self.points_cam = np.asarray(self.points_cam, dtype=np.float64)
        if self.points_cam.ndim != 2 or self.points_cam.shape[1] != 3:
            raise CaptureError(f"points_cam must have shape (N, 3), got {self.points_cam.shape}")
        if self.mode not in MODES:
            raise CaptureError(f"mode must be one of {MODES}, got {self.mode!r}")
        self.joints_rad = np.asarray(self.joints_rad, dtype=np.float64).reshape(-1)
        if self.joints_rad.shape != (6,):
            raise CaptureError(f"joints_rad must have 6 values, got {self.joints_rad.shape[0]}")
        if self.tcp_pose is not None:
            self.tcp_pose = np.asarray(self.tcp_pose, dtype=np.float64).reshape(-1)
            if self.tcp_pose.shape != (6,) or not np.all(np.isfinite(self.tcp_pose)):
                raise CaptureError(f"tcp_pose must be 6 finite values, got {self.tcp_pose}")
        if self.ground_truth is not None:
            if set(self.ground_truth) != {GT_KEY[self.mode]}:
                raise CaptureError(f"ground_truth for {self.mode} must hold exactly "
                                   f"{GT_KEY[self.mode]!r}, got {sorted(self.ground_truth)}")
            self.ground_truth = {k: np.asarray(v, dtype=np.float64)
                                 for k, v in self.ground_truth.items()}
        where = self.source or "capture"
        if self.tcp_pose is not None:
            check_tcp_pose(self.robot, self.joints_rad, self.tcp_pose, where)
        check_camera_convention(self.points_cam, where)

    def T_base_flange(self) -> np.ndarray:
        """(4, 4) flange pose in the base frame: from ``tcp_pose`` if present, else DH FK."""
        if self.tcp_pose is not None:
            return transforms.transform_from_ur_pose(self.tcp_pose)
        return robots.get_robot(self.robot).fk(self.joints_rad)

    def T_cam_base_gt(self) -> np.ndarray | None:
        """(4, 4) ground-truth transform mapping base-frame points to the camera, or None."""
        if not self.ground_truth:
            return None
        if self.mode == "eye-in-hand":
            return transforms.invert_transform(
                self.T_base_flange() @ self.ground_truth["T_flange_cam"])
        return transforms.invert_transform(self.ground_truth["T_base_cam"])

    def with_points(self, points_cam) -> Capture:
        """A deep copy of this capture with ``points_cam`` ((N, 3), metres, camera frame)."""
        others = copy.deepcopy({k: v for k, v in vars(self).items() if k != "points_cam"})
        return Capture(points_cam=np.array(points_cam, dtype=np.float64), **others)


# ------------------------------------------------------------- consistency checks
def _rot_gap_deg(R_a, R_b) -> float:
    return float(np.degrees(Rotation.from_matrix(R_a.T @ R_b).magnitude()))


def _tcp_cause(R_fk, p_fk, p, rv) -> str:
    """The most likely reason why tcp_pose (p, rv) disagrees with the FK (R_fk, p_fk)."""
    def pos_ok(pp):
        return 1000.0 * np.linalg.norm(pp - p_fk) <= TCP_TOL_MM

    def rot_ok(R):
        return _rot_gap_deg(R_fk, R.as_matrix()) <= TCP_TOL_DEG

    rot = "ok" if rot_ok(Rotation.from_rotvec(rv)) else None
    for name, R in (("degrees", lambda: Rotation.from_rotvec(np.radians(rv))),
                    ("rpy", lambda: Rotation.from_euler("xyz", rv)),
                    ("rpy in degrees", lambda: Rotation.from_euler("xyz", rv, degrees=True))):
        if rot is None and rot_ok(R()):
            rot = name
    pos = "ok" if pos_ok(p) else ("mm" if pos_ok(p / 1000.0) else None)
    rot_text = {"degrees": "its rotation looks like degrees (the same numbers in radians "
                           "match); rx, ry, rz must be a rotation vector in radians",
                "rpy": "its rotation looks like roll-pitch-yaw angles (the pendant's RPY "
                       "view); rx, ry, rz must be a rotation vector (axis x angle, radians)",
                "rpy in degrees": "its rotation looks like roll-pitch-yaw angles in degrees; "
                                  "rx, ry, rz must be a rotation vector in radians"}
    if rot is not None and pos is not None:
        parts = (["its position looks like millimetres (x, y, z / 1000 match); x, y, z must "
                  "be in metres"] if pos == "mm" else []) + ([rot_text[rot]] if rot != "ok" else [])
        return "; ".join(parts)
    flip = np.diag([-1.0, -1.0, 1.0])  # ROS's base_link: the base frame turned 180° about z
    if pos_ok(flip @ p) and rot_ok(Rotation.from_matrix(flip @ Rotation.from_rotvec(rv).as_matrix())):
        return ("it looks like a pose in ROS's base_link frame (the controller's base frame, "
                "which lrbo uses, turned 180 deg about z); give the controller's pose instead")
    offset_mm = 1000.0 * R_fk.T @ (p - p_fk)
    if rot == "ok" and np.linalg.norm(offset_mm) <= 1000.0 * MAX_TOOL_OFFSET_M:
        o = ", ".join(f"{round(v, 1) + 0.0:.1f}" for v in offset_mm)  # no "-0.0"
        return (f"a TCP offset of [{o}] mm in the flange frame is set on the controller (the "
                "rotation agrees, the position is off by that offset along the flange axes); "
                "set it to zero or give the flange pose (if no TCP offset is set, tcp_pose "
                "and joints_rad were not read at the same moment)")
    return ("tcp_pose and joints_rad were not read at the same moment (or not from this "
            "robot); read both from the controller together, while the robot stands still")


def check_tcp_pose(robot, joints_rad, tcp_pose, where="capture") -> None:
    """Raise :class:`CaptureError` unless the DH FK of ``joints_rad`` agrees with ``tcp_pose``.

    The tolerance is :data:`TCP_TOL_MM` (10 mm) in position and :data:`TCP_TOL_DEG`
    (0.5 deg) in rotation, which admits a real controller's calibrated kinematics against
    the nominal DH table (the simulator's Menagerie chain differs from it by ~1 mm, but
    simulated ``tcp_pose`` comes from the same DH FK). The message names the likely cause
    by testing hypotheses: position in millimetres, rotation in degrees or roll-pitch-yaw,
    a TCP offset set on the controller, or state read at another moment.
    """
    try:
        T_fk = robots.get_robot(robot).fk(joints_rad)
    except ValueError as exc:
        raise CaptureError(f"{where}: {exc}") from None
    pose = np.asarray(tcp_pose, dtype=np.float64).reshape(-1)
    T = transforms.transform_from_ur_pose(pose)
    dp_mm = 1000.0 * float(np.linalg.norm(T[:3, 3] - T_fk[:3, 3]))
    dr_deg = _rot_gap_deg(T_fk[:3, :3], T[:3, :3])
    if dp_mm <= TCP_TOL_MM and dr_deg <= TCP_TOL_DEG:
        return
    cause = _tcp_cause(T_fk[:3, :3], T_fk[:3, 3], pose[:3], pose[3:])
    raise CaptureError(f"{where}: tcp_pose disagrees with the forward kinematics of joints_rad "
                       f"by {dp_mm:.1f} mm / {dr_deg:.2f} deg (tolerance {TCP_TOL_MM:g} mm / "
                       f"{TCP_TOL_DEG:g} deg): {cause}")


def check_camera_convention(points_cam, where="capture") -> None:
    """Raise :class:`CaptureError` when more than 1% of the finite, non-zero points are at
    z <= 0: the cloud is not in the camera's optical frame in the OpenCV convention (+z
    forward, x right, y down). The message says which frame it looks like (OpenGL, a body
    frame such as ROS's camera_link, the robot base): :mod:`lrbo_lib.conventions`."""
    problem = camera_convention_problem(points_cam)
    if problem:
        raise CaptureError(f"{where}: {problem}")


# ------------------------------------------------------------------------ saving
def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"meta value of type {type(obj).__name__} is not JSON-serialisable")


def save_capture(capture: Capture, folder, *, units: str = "m") -> Path:
    """Write ``capture`` to ``folder`` as ``cloud.ply`` + ``capture.json``.

    Parameters
    ----------
    capture : Capture
        Not modified.
    folder : str or Path
        Created if missing; existing files are overwritten.
    units : {"m", "mm"}
        Units of ``cloud.ply`` only (the points are multiplied by 1000 for ``"mm"``).
        ``tcp_pose`` and the ground truth are always written in metres.

    Returns
    -------
    Path
        The folder.
    """
    if units not in UNITS:
        raise CaptureError(f"units must be 'm' or 'mm', got {units!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pts = (np.asarray(capture.points_cam, dtype=np.float64) / UNITS[units]).astype("<f4")
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"comment lrbo capture, units {units}, camera frame\n"
              f"element vertex {len(pts)}\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode("ascii") + pts.tobytes())
    doc = {"robot": capture.robot, "mode": capture.mode,
           "joints_rad": np.asarray(capture.joints_rad, dtype=float).tolist(),
           "tcp_pose": None if capture.tcp_pose is None
           else np.asarray(capture.tcp_pose, dtype=float).tolist(),
           "units": units}
    if capture.ground_truth:
        doc["ground_truth"] = {k: np.asarray(v, dtype=float).tolist()
                               for k, v in capture.ground_truth.items()}
    if capture.meta:
        doc["meta"] = capture.meta
    (folder / "capture.json").write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")
    return folder


# ----------------------------------------------------------------------- loading
def _numbers(doc, key, n, where, *, allow_null=False):
    val = doc.get(key)
    if val is None and allow_null:
        return None
    ok = (isinstance(val, list) and len(val) == n
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in val))
    if ok:
        try:
            arr = np.array([float(x) for x in val], dtype=np.float64)
        except OverflowError:  # an integer too large for a float
            ok = False
    if not ok or not np.all(np.isfinite(arr)):
        raise CaptureError(f"{where}: {key} must be {n} finite numbers"
                           f"{' or null' if allow_null else ''}, got {str(val)[:200]}")
    return arr


def _point_cap(max_points) -> int:
    """The PLY vertex cap: ``max_points``, else $LRBO_MAX_POINTS, else DEFAULT_MAX_POINTS."""
    if max_points is None:
        env = os.environ.get(MAX_POINTS_ENV, "").strip()
        if not env:
            return DEFAULT_MAX_POINTS
        try:
            max_points = int(float(env))
        except ValueError:
            raise CaptureError(f"{MAX_POINTS_ENV}={env!r} must be a positive number of "
                               "points") from None
    if isinstance(max_points, bool) or int(max_points) < 1:
        raise CaptureError(f"max_points must be a positive number of points, got {max_points!r}")
    return int(max_points)


def _read_json(jpath: Path) -> dict:
    size = jpath.stat().st_size
    if size > MAX_JSON_BYTES:
        raise CaptureError(f"{jpath} is {size} bytes, more than {MAX_JSON_BYTES} for a "
                           "capture.json (keep bulk data out of meta)")
    try:
        text = jpath.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CaptureError(f"{jpath} is not UTF-8 text (byte {exc.start}: {exc.reason}); "
                           "save capture.json as UTF-8") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CaptureError(f"{jpath} is not valid JSON: {exc.msg} at line {exc.lineno} "
                           f"column {exc.colno}") from None
    except RecursionError:
        raise CaptureError(f"{jpath} is nested too deeply to be a capture.json") from None
    if not isinstance(doc, dict):
        raise CaptureError(f"{jpath} must hold a JSON object, got {type(doc).__name__}")
    return doc


def _read_fields(jpath: Path) -> dict:
    """capture.json validated: robot, mode, units, joints_rad, tcp_pose, meta, ground_truth."""
    doc = _read_json(jpath)
    unknown = sorted(set(doc) - set(ALLOWED))
    if unknown:
        raise CaptureError(f"{jpath}: unknown field(s) {unknown}; allowed: {list(ALLOWED)} "
                           "(put free-form data under 'meta')")
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise CaptureError(f"{jpath}: missing required field(s) {missing}")
    if not isinstance(doc["mode"], str) or doc["mode"] not in MODES:
        raise CaptureError(f"{jpath}: mode must be one of {list(MODES)}, got {doc['mode']!r}"[:300])
    if not isinstance(doc["units"], str) or doc["units"] not in UNITS:
        raise CaptureError(f"{jpath}: units must be 'm' or 'mm', got {doc['units']!r}"[:300])
    if not isinstance(doc["robot"], str):
        raise CaptureError(f"{jpath}: robot must be a name such as 'ur5e', got {doc['robot']!r}"[:300])
    try:
        robots.get_robot(doc["robot"])
    except ValueError as exc:
        raise CaptureError(f"{jpath}: {exc}") from None
    q = _numbers(doc, "joints_rad", 6, jpath)
    if np.any(np.abs(q) > 2 * np.pi):
        raise CaptureError(f"{jpath}: joints_rad {np.round(q, 3).tolist()} exceed 2*pi "
                           "(degrees?); joints_rad must be in radians")
    tcp_pose = _numbers(doc, "tcp_pose", 6, jpath, allow_null=True)
    if tcp_pose is not None:
        check_tcp_pose(doc["robot"], q, tcp_pose, jpath)
    meta = doc.get("meta") or {}
    if not isinstance(meta, dict):
        raise CaptureError(f"{jpath}: meta must be a JSON object, got {type(meta).__name__}")
    gt = doc.get("ground_truth")
    if gt is not None:
        key = GT_KEY[doc["mode"]]
        if not isinstance(gt, dict) or set(gt) != {key}:
            got = sorted(gt) if isinstance(gt, dict) else type(gt).__name__
            raise CaptureError(f"{jpath}: ground_truth for mode {doc['mode']!r} must be "
                               f"{{{key!r}: 4x4}}, got {got}")
        try:
            gt = {key: transforms.check_transform(gt[key], f"ground_truth.{key}")}
        except (ValueError, TypeError) as exc:
            raise CaptureError(f"{jpath}: {exc}") from None
    return dict(robot=doc["robot"], mode=doc["mode"], units=doc["units"], joints_rad=q,
                tcp_pose=tcp_pose, ground_truth=gt, meta=meta)


def _read_cloud(ppath: Path, units: str, max_points: int) -> tuple[np.ndarray, dict]:
    """cloud.ply in metres, with the dropped points counted ({meta key: count > 0})."""
    if ppath.stat().st_size == 0:
        raise CaptureError(f"{ppath}: cloud.ply is empty (0 bytes); it holds no points")
    try:
        points = read_ply_xyz(ppath, max_points=max_points)
    except PlyTooLargeError as exc:
        raise CaptureError(
            f"{ppath}: cloud.ply holds {exc.count} points (from its header), more than the "
            f"limit of {exc.limit}; downsample the cloud (a 2-3 mm voxel grid is plenty), or "
            f"raise the limit with {MAX_POINTS_ENV}={exc.count} or "
            "load_capture(..., max_points=...) if the memory allows") from None
    except (PlyError, OSError) as exc:
        raise CaptureError(f"{ppath}: cloud.ply is not a readable PLY point cloud "
                           f"({' '.join(str(exc).split())})") from None
    n = len(points)
    if n == 0:
        raise CaptureError(f"{ppath}: cloud.ply holds no points")
    dropped = {}
    finite = np.all(np.isfinite(points), axis=1)
    if (n - finite.sum()) > 0.5 * n:
        raise CaptureError(f"{ppath}: cloud.ply is mostly NaN ({n - finite.sum()} of {n} "
                           "points are NaN/inf)")
    keep = finite & np.any(points != 0.0, axis=1)  # (0, 0, 0): "no return" of depth cameras
    dropped["dropped_non_finite"] = int(n - finite.sum())
    dropped["dropped_zero"] = int(finite.sum() - keep.sum())
    if not keep.all():
        points = points[keep]
    if len(points) == 0:
        raise CaptureError(f"{ppath}: cloud.ply holds no points other than (0, 0, 0)")
    # ranges without overflow for absurd coordinates (1e300)
    rng = np.hypot(np.hypot(points[:, 0], points[:, 1]), points[:, 2])
    # (a units check: an even stride of at most 200 000 points gives the same median range)
    median = float(np.median(rng[::max(1, len(rng) // 200_000)]))
    plausible_mm = median * UNITS["mm"] <= NONPHYSICAL_M
    if units == "m" and median > MM_THRESHOLD and plausible_mm:
        raise CaptureError(f"{ppath}: cloud.ply extent is ~{median:.3g}, which looks like "
                           "millimetres but capture.json says units 'm'; set \"units\": \"mm\"")
    if units == "mm" and median < MM_THRESHOLD:
        raise CaptureError(f"{ppath}: cloud.ply extent is ~{median:.3g}, which looks like "
                           "metres but capture.json says units 'mm'; set \"units\": \"m\"")
    rng = rng * UNITS[units]
    far = int(np.sum(rng > NONPHYSICAL_M))
    if far > 0.5 * len(rng):
        raise CaptureError(f"{ppath}: cloud.ply coordinates are not physical: {far} of "
                           f"{len(rng)} points lie beyond {NONPHYSICAL_M:g} m of the camera "
                           f"(median {median * UNITS[units]:.3g} m; units {units!r}); check "
                           "the exporter and the units")
    in_range = rng <= MAX_RANGE_M
    dropped["dropped_out_of_range"] = int(len(rng) - in_range.sum())
    if not in_range.all():
        points = points[in_range]
    if len(points) < MIN_POINTS:
        beyond = dropped["dropped_out_of_range"]
        raise CaptureError(f"{ppath}: cloud.ply has only {len(points)} finite points"
                           + (f" within {MAX_RANGE_M:g} m of the camera ({beyond} farther "
                              "were dropped)" if beyond else "")
                           + f", at least {MIN_POINTS} needed")
    points = points * UNITS[units]
    check_camera_convention(points, ppath)
    return points, {k: v for k, v in dropped.items() if v}


def load_capture(folder, *, max_points: int | None = None) -> Capture:
    """Read and validate a capture folder (see the module docstring for the format).

    Non-finite points, points at (0, 0, 0) and points beyond :data:`MAX_RANGE_M` of the
    camera are dropped, and counted in ``meta`` (``"dropped_non_finite"``,
    ``"dropped_zero"``, ``"dropped_out_of_range"``, each only when non-zero); ``"mm"``
    clouds are converted to metres.

    Parameters
    ----------
    folder : str or Path
    max_points : int or None
        Refuse a cloud.ply whose header declares more points, before reading its body.
        None: ``$LRBO_MAX_POINTS`` if set, else :data:`DEFAULT_MAX_POINTS` (20 M).

    Returns
    -------
    Capture
        ``points_cam`` (N, 3) float64, metres, camera frame; ``source = str(folder)``.

    Raises
    ------
    CaptureError
        For any missing file, malformed or inconsistent field, unknown robot, joints that
        look like degrees, a ``tcp_pose`` that disagrees with the joints, a non-UTF-8 or
        too deeply nested capture.json, an unreadable, empty, too large, non-physical or
        header-inconsistent cloud, a cloud behind the camera (not the OpenCV convention),
        or units that contradict the cloud. The message is one line and names the file.
    """
    folder = Path(folder)
    cap = _point_cap(max_points)
    if not folder.exists():
        raise CaptureError(f"capture folder {folder} does not exist")
    if folder.name.endswith(".partial"):  # lrbo_lib.session writes captures under this name
        raise CaptureError(f"{folder} is an incomplete capture left by an interrupted capture "
                           "session (a temporary folder); finish the session with 'lrbo "
                           "capture --resume --out SESSION_DIR' or delete it")
    if not folder.is_dir():
        raise CaptureError(f"capture folder {folder} is not a folder")
    jpath, ppath = folder / "capture.json", folder / "cloud.ply"
    for p in (jpath, ppath):
        if not p.is_file():
            raise CaptureError(f"{p.name} missing in capture folder {folder}")
    f = _read_fields(jpath)
    points, dropped = _read_cloud(ppath, f["units"], cap)
    meta = {**f["meta"], **dropped}
    return Capture(points, str(f["robot"]), f["mode"], f["joints_rad"], f["tcp_pose"],
                   f["ground_truth"], meta, source=str(folder))


def load_captures(folders, *, max_points: int | None = None) -> list[Capture]:
    """:func:`load_capture` for each folder in ``folders``, in order."""
    return [load_capture(f, max_points=max_points) for f in folders]
