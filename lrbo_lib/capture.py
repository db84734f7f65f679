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
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import robots, transforms

__all__ = ["CaptureError", "Capture", "save_capture", "load_capture", "load_captures"]

MODES = ("eye-in-hand", "eye-to-hand")
UNITS = {"m": 1.0, "mm": 1e-3}
GT_KEY = {"eye-in-hand": "T_flange_cam", "eye-to-hand": "T_base_cam"}
REQUIRED = ("robot", "mode", "joints_rad", "units")
ALLOWED = REQUIRED + ("tcp_pose", "ground_truth", "meta")
MIN_POINTS = 100
MM_THRESHOLD = 20.0  # median range from the camera; metres of range are 0.3-3, millimetres 300-3000


class CaptureError(ValueError):
    """A capture folder or :class:`Capture` is unusable; the message names the problem and file."""


@dataclass
class Capture:
    """A point cloud and the robot state at the moment it was taken.

    Attributes
    ----------
    points_cam : (N, 3) float64, metres, camera frame
    robot : str
        Robot name known to :func:`lrbo_lib.robots.get_robot`, e.g. ``"ur5e"``.
    mode : str
        ``"eye-in-hand"`` (camera on the flange) or ``"eye-to-hand"`` (camera fixed).
    joints_rad : (6,) float64, radians
    tcp_pose : (6,) float64 or None
        ``[x, y, z, rx, ry, rz]`` (metres, rotation vector): the flange pose in the base
        frame as the UR controller reports it with zero TCP offset. Authoritative over FK.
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
            if self.tcp_pose.shape != (6,):
                raise CaptureError(f"tcp_pose must have 6 values, got {self.tcp_pose.shape[0]}")
        if self.ground_truth is not None:
            if set(self.ground_truth) != {GT_KEY[self.mode]}:
                raise CaptureError(f"ground_truth for {self.mode} must hold exactly "
                                   f"{GT_KEY[self.mode]!r}, got {sorted(self.ground_truth)}")
            self.ground_truth = {k: np.asarray(v, dtype=np.float64)
                                 for k, v in self.ground_truth.items()}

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
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
              "double": "f8", "float64": "f8"}


def _read_ply_xyz(path: Path) -> np.ndarray:
    """(N, 3) float64 vertex x, y, z of a PLY file; ValueError if it is not a readable PLY."""
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError("no PLY header")
    nl = data.find(b"\n", end)
    body_start = nl + 1 if nl >= 0 else len(data)
    lines = data[:end].decode("ascii").splitlines()
    fmt, elements = None, []  # elements: [name, count, [(prop, dtype)]]
    for line in lines[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append([tok[1], int(tok[2]), []])
        elif tok[0] == "property":
            if tok[1] == "list":
                elements[-1][2].append((tok[-1], None))
            else:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise ValueError("no vertex element")
    vi = names.index("vertex")
    _, count, props = elements[vi]
    if not {"x", "y", "z"} <= {p for p, _ in props}:
        raise ValueError("vertex element lacks x, y, z")
    if fmt == "ascii":
        rows = data[body_start:].decode("ascii").splitlines()
        skip = sum(e[1] for e in elements[:vi])
        rows = rows[skip:skip + count]
        if len(rows) < count:
            raise ValueError("truncated ASCII body")
        table = np.array([r.split()[:len(props)] for r in rows], dtype=np.float64).reshape(
            count, len(props))
        cols = [p for p, _ in props]
        return table[:, [cols.index(c) for c in "xyz"]]
    if any(dt is None for e in elements[:vi + 1] for _, dt in e[2]):
        raise ValueError("list properties before/in the vertex element are not supported")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body_start + sum(e[1] * np.dtype([(p, order + dt) for p, dt in e[2]]).itemsize
                              for e in elements[:vi])
    dtype = np.dtype([(p, order + dt) for p, dt in props])
    if len(data) < offset + count * dtype.itemsize:
        raise ValueError("truncated binary body")
    if [p for p, _ in props] == ["x", "y", "z"] and len({dt for _, dt in props}) == 1:
        flat = np.frombuffer(data, dtype=order + props[0][1], count=3 * count, offset=offset)
        return flat.reshape(count, 3).astype(np.float64)  # the common xyz-only layout, fast
    v = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    return np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)


def _numbers(doc, key, n, where, *, allow_null=False):
    val = doc.get(key)
    if val is None and allow_null:
        return None
    ok = (isinstance(val, list) and len(val) == n
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in val))
    if not ok or not np.all(np.isfinite(val)):
        raise CaptureError(f"{where}: {key} must be {n} finite numbers"
                           f"{' or null' if allow_null else ''}, got {val!r}")
    return np.array(val, dtype=np.float64)


def load_capture(folder) -> Capture:
    """Read and validate a capture folder (see the module docstring for the format).

    Non-finite points are dropped and ``"mm"`` clouds are converted to metres.

    Returns
    -------
    Capture
        ``points_cam`` (N, 3) float64, metres, camera frame; ``source = str(folder)``.

    Raises
    ------
    CaptureError
        For any missing file, malformed or inconsistent field, unknown robot, joints that
        look like degrees, unreadable or empty cloud, or units that contradict the cloud.
    """
    folder = Path(folder)
    if not folder.exists():
        raise CaptureError(f"capture folder {folder} does not exist")
    if not folder.is_dir():
        raise CaptureError(f"capture folder {folder} is not a folder")
    jpath, ppath = folder / "capture.json", folder / "cloud.ply"
    for p in (jpath, ppath):
        if not p.is_file():
            raise CaptureError(f"{p.name} missing in capture folder {folder}")

    try:
        doc = json.loads(jpath.read_text())
    except json.JSONDecodeError as exc:
        raise CaptureError(f"{jpath} is not valid JSON: {exc.msg} at line {exc.lineno} "
                           f"column {exc.colno}") from None
    if not isinstance(doc, dict):
        raise CaptureError(f"{jpath} must hold a JSON object, got {type(doc).__name__}")
    unknown = sorted(set(doc) - set(ALLOWED))
    if unknown:
        raise CaptureError(f"{jpath}: unknown field(s) {unknown}; allowed: {list(ALLOWED)} "
                           "(put free-form data under 'meta')")
    missing = [k for k in REQUIRED if k not in doc]
    if missing:
        raise CaptureError(f"{jpath}: missing required field(s) {missing}")
    if doc["mode"] not in MODES:
        raise CaptureError(f"{jpath}: mode must be one of {list(MODES)}, got {doc['mode']!r}")
    if doc["units"] not in UNITS:
        raise CaptureError(f"{jpath}: units must be 'm' or 'mm', got {doc['units']!r}")
    try:
        robots.get_robot(doc["robot"])
    except ValueError as exc:
        raise CaptureError(f"{jpath}: {exc}") from None
    q = _numbers(doc, "joints_rad", 6, jpath)
    if np.any(np.abs(q) > 2 * np.pi):
        raise CaptureError(f"{jpath}: joints_rad {np.round(q, 3).tolist()} exceed 2*pi "
                           "(degrees?); joints_rad must be in radians")
    tcp_pose = _numbers(doc, "tcp_pose", 6, jpath, allow_null=True)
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
        except ValueError as exc:
            raise CaptureError(f"{jpath}: {exc}") from None

    if ppath.stat().st_size == 0:
        raise CaptureError(f"{ppath}: cloud.ply is empty (0 bytes); it holds no points")
    try:
        points = _read_ply_xyz(ppath)
    except (ValueError, KeyError, IndexError, UnicodeDecodeError) as exc:
        raise CaptureError(f"{ppath}: cloud.ply is not a readable PLY point cloud "
                           f"({exc})") from None
    n = len(points)
    if n == 0:
        raise CaptureError(f"{ppath}: cloud.ply holds no points")
    finite = np.all(np.isfinite(points), axis=1)
    if (n - finite.sum()) > 0.5 * n:
        raise CaptureError(f"{ppath}: cloud.ply is mostly NaN ({n - finite.sum()} of {n} "
                           "points are NaN/inf)")
    if not finite.all():
        points = points[finite]
    if len(points) < MIN_POINTS:
        raise CaptureError(f"{ppath}: cloud.ply has only {len(points)} finite points, "
                           f"at least {MIN_POINTS} needed")
    # (a units check: an even stride of at most 200 000 points gives the same median range)
    median = float(np.median(np.linalg.norm(points[::max(1, len(points) // 200_000)], axis=1)))
    units = doc["units"]
    if units == "m" and median > MM_THRESHOLD:
        raise CaptureError(f"{ppath}: cloud.ply extent is ~{median:.3g}, which looks like "
                           "millimetres but capture.json says units 'm'; set \"units\": \"mm\"")
    if units == "mm" and median < MM_THRESHOLD:
        raise CaptureError(f"{ppath}: cloud.ply extent is ~{median:.3g}, which looks like "
                           "metres but capture.json says units 'mm'; set \"units\": \"m\"")
    return Capture(points * UNITS[units], str(doc["robot"]), doc["mode"], q, tcp_pose,
                   gt, meta, source=str(folder))


def load_captures(folders) -> list[Capture]:
    """:func:`load_capture` for each folder in ``folders``, in order."""
    return [load_capture(f) for f in folders]
