"""Camera sources for capture: each one's ``capture()`` returns ``points_cam`` (N, 3), metres.

* :class:`SimCamera` renders the simulated cell (SIMULATED) at a :class:`~lrbo_lib.hardware.SimRobot`'s
  joints, fixed in the cell (eye-to-hand) or on the flange (eye-in-hand);
* :class:`FileCamera` replays a folder of ``.ply`` / ``.pcd`` / ``.npy`` clouds, with the
  units checked (millimetre files are found and converted, or refused when labelled wrong);
* :class:`RealSenseCamera` reads an Intel RealSense through ``pyrealsense2``, imported
  only when one is opened (it is not an lrbo dependency);
* :class:`CallableCamera` wraps any function that returns an (N, 3) array.

Clouds are in the camera's optical frame in the OpenCV convention (+z forward, x right,
y down). :func:`fuse_clouds` combines several shots of one pose (the paper takes 25) into
one cloud: per viewing ray the median depth, kept only for rays seen in most of the shots,
which averages the random depth noise and drops flying pixels. :func:`capture_fused` takes and
fuses them. Adding a vendor SDK: README, *Capture with a real cell*.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from .plyio import PlyError, read_ply_xyz
from .transforms import check_points

__all__ = ["Camera", "SimCamera", "FileCamera", "RealSenseCamera", "CallableCamera",
           "fuse_clouds", "capture_fused", "read_cloud_file", "CameraError", "CLOUD_SUFFIXES"]

CLOUD_SUFFIXES = (".ply", ".pcd", ".npy")
MM_MEDIAN_RANGE = 20.0  # a median range above this is millimetres (metres: 0.3-3)


class CameraError(ValueError):
    """A camera or cloud file is unusable; the message names the problem."""


@runtime_checkable
class Camera(Protocol):
    def capture(self) -> np.ndarray: ...  # points_cam (N, 3) float64, metres


def _clean(points, where: str) -> np.ndarray:
    """(N, 3) float64 with non-finite and (0, 0, 0) rows dropped."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim == 3 and P.shape[2] == 3:  # organised (H, W, 3)
        P = P.reshape(-1, 3)
    if P.ndim != 2 or P.shape[1] != 3:
        raise CameraError(f"{where}: a cloud must be (N, 3) or (H, W, 3), got {P.shape}")
    keep = np.all(np.isfinite(P), axis=1) & np.any(P != 0.0, axis=1)
    return P[keep]


def _to_metres(P: np.ndarray, units: str, where: str) -> np.ndarray:
    if len(P) == 0:
        raise CameraError(f"{where}: the cloud holds no valid points")
    median = float(np.median(np.linalg.norm(P, axis=1)))
    looks_mm = median > MM_MEDIAN_RANGE
    if units == "auto":
        units = "mm" if looks_mm else "m"
    if units == "m" and looks_mm:
        raise CameraError(f"{where}: median range {median:.3g} looks like millimetres, but "
                          "units='m' was given; use units='mm' (or 'auto')")
    if units == "mm" and not looks_mm:
        raise CameraError(f"{where}: median range {median:.3g} looks like metres, but "
                          "units='mm' was given; use units='m' (or 'auto')")
    if units not in ("m", "mm"):
        raise CameraError(f"units must be 'auto', 'm' or 'mm', got {units!r}")
    return P / 1000.0 if units == "mm" else P


def _read_pcd(path: Path) -> np.ndarray:
    """x, y, z of an ASCII or binary (uncompressed) PCD file."""
    raw = path.read_bytes()
    head, fields, size, typ, count, n, data = {}, [], [], [], [], None, None
    pos = 0
    while pos < len(raw):
        end = raw.find(b"\n", pos)
        end = len(raw) if end < 0 else end
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, val = line.partition(" ")
        head[key.upper()] = val.split()
        if key.upper() == "DATA":
            data = val.strip().lower()
            break
    try:
        fields, size = head["FIELDS"], [int(v) for v in head["SIZE"]]
        typ, n = head["TYPE"], int(head["POINTS"][0])
        count = [int(v) for v in head.get("COUNT", ["1"] * len(fields))]
    except (KeyError, ValueError, IndexError):
        raise CameraError(f"{path}: not a PCD file (FIELDS/SIZE/TYPE/POINTS missing)") from None
    if not {"x", "y", "z"} <= set(fields):
        raise CameraError(f"{path}: PCD fields {fields} have no x, y, z")
    if data == "ascii":
        rows = np.loadtxt(raw[pos:].decode("ascii").splitlines(), ndmin=2)
        cols = np.cumsum([0] + count)
        return np.stack([rows[:, cols[fields.index(k)]] for k in "xyz"], axis=1)[:n]
    if data != "binary":
        raise CameraError(f"{path}: PCD DATA {data!r} is not supported (ascii or binary; "
                          "save binary_compressed files uncompressed)")
    kinds = {"F": "f", "I": "i", "U": "u"}
    dtype = np.dtype([(f, f"<{kinds[t]}{s}", (c,)) if c > 1 else (f, f"<{kinds[t]}{s}")
                      for f, s, t, c in zip(fields, size, typ, count)])
    if len(raw) - pos < n * dtype.itemsize:
        raise CameraError(f"{path}: the PCD body is shorter than {n} points (truncated?)")
    rec = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
    return np.stack([rec[k].astype(np.float64) for k in "xyz"], axis=1)


def read_cloud_file(path, units: str = "auto") -> np.ndarray:
    """points_cam (N, 3) metres from a .ply, .pcd or .npy file (units checked, see module)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"cloud file {path} does not exist")
    suffix = path.suffix.lower()
    try:
        if suffix == ".ply":
            P = read_ply_xyz(path)
        elif suffix == ".pcd":
            P = _read_pcd(path)
        elif suffix == ".npy":
            P = np.load(path, allow_pickle=False)
        else:
            raise CameraError(f"{path}: unsupported cloud format {suffix!r}; use "
                              f"{', '.join(CLOUD_SUFFIXES)}")
    except PlyError as exc:
        raise CameraError(f"{path}: not a readable PLY cloud ({exc})") from None
    except ValueError as exc:
        if isinstance(exc, CameraError):
            raise
        raise CameraError(f"{path}: cannot read the cloud ({exc})") from None
    return _to_metres(_clean(P, str(path)), units, str(path))


class FileCamera:
    """Replays the cloud files of a folder in name order, one per :meth:`capture`.

    Parameters
    ----------
    folder : str or Path
    units : {"auto", "m", "mm"}
        ``"auto"`` decides per file from the median range (> 20: millimetres); an explicit
        unit that contradicts the values is refused.
    loop : bool
        Start again after the last file (default: raise once all are replayed).
    """

    def __init__(self, folder, *, units: str = "auto", loop: bool = False):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"FileCamera: folder {self.folder} does not exist")
        self.files = sorted(p for p in self.folder.iterdir()
                            if p.suffix.lower() in CLOUD_SUFFIXES and p.is_file())
        if not self.files:
            raise CameraError(f"FileCamera: {self.folder} holds no {'/'.join(CLOUD_SUFFIXES)} "
                              "files")
        self.units, self.loop, self.index = units, loop, 0

    def capture(self) -> np.ndarray:
        if self.index >= len(self.files):
            if not self.loop:
                raise CameraError(f"FileCamera: all {len(self.files)} files of {self.folder} "
                                  "were replayed")
            self.index = 0
        path = self.files[self.index]
        self.index += 1
        return read_cloud_file(path, self.units)


class CallableCamera:
    """A camera fed by any function ``fn() -> (N, 3)`` (metres, camera frame)."""

    def __init__(self, fn: Callable[[], np.ndarray], *, units: str = "m"):
        if not callable(fn):
            raise TypeError("CallableCamera needs a callable returning an (N, 3) array")
        self.fn, self.units = fn, units

    def capture(self) -> np.ndarray:
        return _to_metres(_clean(self.fn(), "CallableCamera"), self.units, "CallableCamera")


class SimCamera:
    """The simulated cell's depth camera (SIMULATED), rendering at the robot's joints.

    Parameters
    ----------
    robot : SimRobot
        Read at every :meth:`capture` (joints for the scene, flange for eye-in-hand).
    mode : {"eye-to-hand", "eye-in-hand"}
    T_base_cam : (4, 4), eye-to-hand mounting (default: 0.9 m from the base, looking at it)
    T_flange_cam : (4, 4), eye-in-hand mounting (default: 6 cm off the flange axis)
    seed : int
        Fixes the clutter (the same cell at every pose); each shot draws fresh noise.
    noise, camera : sim.cell NoiseModel / CameraModel
    """

    def __init__(self, robot, mode: str = "eye-to-hand", *, T_base_cam=None, T_flange_cam=None,
                 seed: int = 0, noise=None, camera=None, clutter: bool = True):
        from .sim.poses import look_at
        from .transforms import check_transform, make_transform

        if mode not in ("eye-to-hand", "eye-in-hand"):
            raise ValueError(f"mode must be 'eye-to-hand' or 'eye-in-hand', got {mode!r}")
        self.robot, self.mode, self.seed = robot, mode, int(seed)
        self.noise, self.camera, self.clutter = noise, camera, clutter
        if mode == "eye-to-hand":
            T = look_at([0.75, -0.45, 0.55], [0.0, 0.0, 0.2]) if T_base_cam is None else T_base_cam
            self.T_base_cam = check_transform(T, "T_base_cam")
        else:
            T = (make_transform(t=[0.0, 0.06, 0.04]) if T_flange_cam is None else T_flange_cam)
            self.T_flange_cam = check_transform(T, "T_flange_cam")
        self.shots = 0
        self.last_scan = None

    def pose(self) -> np.ndarray:
        """T_base_cam now (eye-in-hand: follows the flange)."""
        if self.mode == "eye-to-hand":
            return self.T_base_cam.copy()
        return self.robot.flange_pose() @ self.T_flange_cam

    def ground_truth(self) -> dict:
        """The capture's simulated ground truth ({"T_base_cam"} or {"T_flange_cam"})."""
        if self.mode == "eye-to-hand":
            return {"T_base_cam": self.T_base_cam.copy()}
        return {"T_flange_cam": self.T_flange_cam.copy()}

    def capture(self) -> np.ndarray:
        from .sim.cell import build_scene, render

        q = self.robot.joints()
        scene = build_scene(self.robot.model, q, np.random.default_rng(self.seed),
                            clutter=self.clutter, wall=False)
        rng = np.random.default_rng([self.seed, self.shots])
        self.shots += 1
        self.last_scan = render(scene, self.pose(), self.camera, self.noise, rng)
        return self.last_scan.points_cam.copy()


class RealSenseCamera:
    """An Intel RealSense depth camera through ``pyrealsense2`` (optional, imported here).

    The points are the SDK's deprojected depth (metres, the depth sensor's optical frame:
    x right, y down, z forward, as lrbo expects).
    """

    def __init__(self, serial: str | None = None, *, width: int = 640, height: int = 480,
                 fps: int = 30, warmup_frames: int = 15):
        try:
            import pyrealsense2 as rs
        except ImportError:
            raise ImportError(
                "RealSenseCamera needs Intel's pyrealsense2, which is not an lrbo dependency: "
                "pip install pyrealsense2 (cp311 manylinux wheel), then plug in the camera; "
                "other cameras: see README 'Capture with a real cell'") from None
        self._rs = rs
        self.pipeline = rs.pipeline()
        cfg = rs.config()
        if serial:
            cfg.enable_device(serial)
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        self.pipeline.start(cfg)
        self.pc = rs.pointcloud()
        for _ in range(int(warmup_frames)):  # auto-exposure settles
            self.pipeline.wait_for_frames()

    def capture(self) -> np.ndarray:
        frames = self.pipeline.wait_for_frames()
        depth = frames.get_depth_frame()
        if not depth:
            raise CameraError("RealSenseCamera: no depth frame")
        v = np.asanyarray(self.pc.calculate(depth).get_vertices())
        P = v.view(np.float32).reshape(-1, 3).astype(np.float64)
        return _clean(P, "RealSenseCamera")

    def close(self) -> None:
        self.pipeline.stop()


def fuse_clouds(clouds, *, ray_bin_rad: float = 0.002, min_fraction: float = 0.5) -> np.ndarray:
    """Several shots of one pose fused into one cloud (metres, camera frame).

    Points are grouped by their viewing ray (bins of ``ray_bin_rad`` in x/z and y/z, about
    one pixel of a 640-pixel, 74-degree camera). A ray is kept when at least
    ``min_fraction`` of the shots have a point on it (flying pixels and dropouts rarely
    repeat), and gives one point at the median depth of its points (random depth noise
    averages out, a stray depth does not pull it). One shot is returned unchanged (a copy).
    """
    clouds = [check_points(c, f"clouds[{i}]") for i, c in enumerate(clouds)]
    if not clouds:
        raise ValueError("fuse_clouds needs at least one cloud")
    if len(clouds) == 1:
        return clouds[0].copy()
    if not (ray_bin_rad > 0 and 0 < min_fraction <= 1):
        raise ValueError(f"ray_bin_rad must be > 0 and min_fraction in (0, 1], got "
                         f"{ray_bin_rad}, {min_fraction}")
    P = np.concatenate(clouds)
    shot = np.repeat(np.arange(len(clouds)), [len(c) for c in clouds])
    front = P[:, 2] > 0
    P, shot = P[front], shot[front]
    d = P[:, :2] / P[:, 2:3]  # the ray (x/z, y/z)
    ij = np.floor(d / ray_bin_rad).astype(np.int64)
    ij -= ij.min(0)
    key = ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]
    order = np.lexsort((P[:, 2], key))  # by ray, then depth
    key, P, shot, d = key[order], P[order], shot[order], d[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    ray = np.repeat(np.arange(len(starts)), counts)
    seen = np.bincount(np.unique(ray * len(clouds) + shot) // len(clouds),
                       minlength=len(starts))
    z = P[starts + (counts - 1) // 2, 2]  # median depth (the lower one for even counts)
    mean_d = np.stack([np.bincount(ray, weights=d[:, k]) for k in range(2)], axis=1)
    mean_d /= counts[:, None]
    fused = np.column_stack([mean_d * z[:, None], z])
    return fused[seen >= min_fraction * len(clouds)]


def capture_fused(camera: Camera, n: int = 25, *, progress=None, **fuse_kwargs) -> np.ndarray:
    """``n`` shots from ``camera`` fused by :func:`fuse_clouds`; ``progress(i, n)`` after each."""
    if int(n) < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    shots = []
    for i in range(int(n)):
        shots.append(check_points(camera.capture(), "camera.capture()"))
        if progress is not None:
            progress(i + 1, int(n))
    return fuse_clouds(shots, **fuse_kwargs)
