"""Crash-safe capture sessions: a folder of capture folders plus a manifest of progress.

Layout of a session folder::

    session.json            the manifest: mode, robot, settings, one entry per configuration
                            (joints, status "pending" | "done" | "failed", folder, error)
    capture_000/ ...        finished captures (cloud.ply + capture.json, lrbo's capture format)
    capture_003.partial/    only after a crash: a capture that was being written

Each capture is written under ``<name>.partial`` (files flushed and fsync'ed) and renamed
to ``<name>`` only when complete, and the manifest is replaced atomically after every
capture. Killing the process at any moment therefore leaves every finished capture
readable and nothing half-written under a final name; :func:`lrbo_lib.load_capture` refuses
``*.partial`` folders, and :meth:`CaptureSession.open` discards them and marks their entry
pending again, so a resumed session (``lrbo capture --resume``) finishes the rest.

Configurations: :func:`suggest_configurations` proposes the paper's (the base in the
camera's range and the first two joints in view; eye-to-hand with theta2 = -90 deg as in
the reference model) and :func:`view_check` reports why one is or is not suitable.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from .capture import Capture, save_capture
from .transforms import invert_transform, transform_points, ur_pose_from_transform

__all__ = ["CaptureSession", "write_capture_atomic", "load_configs", "suggest_configurations",
           "view_check", "MANIFEST", "PARTIAL_SUFFIX", "SessionError"]

MANIFEST = "session.json"
PARTIAL_SUFFIX = ".partial"
AT_CONFIG_RAD = 0.01
SHOULDER_OFFSET_M = 0.138  # UR5e: joint 2's housing sits this far along its axis  # without moves, the robot must stand this close to the planned joints


class SessionError(ValueError):
    """A session folder or plan is unusable; the message says why and what to do."""


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_json_atomic(path: Path, doc: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(doc, indent=2) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def write_capture_atomic(capture: Capture, folder, *, units: str = "m") -> Path:
    """:func:`save_capture` into ``<folder>.partial``, fsync, then rename to ``folder``.

    ``folder`` must not exist yet. A crash leaves either no folder or a ``.partial`` one,
    never a half-written capture under the final name.
    """
    final = Path(folder)
    if final.exists():
        raise SessionError(f"{final} exists already; a session never overwrites a capture")
    tmp = final.with_name(final.name + PARTIAL_SUFFIX)
    if tmp.exists():
        shutil.rmtree(tmp)
    save_capture(capture, tmp, units=units)
    for name in ("cloud.ply", "capture.json"):
        with open(tmp / name, "rb+") as fh:
            os.fsync(fh.fileno())
    _fsync_dir(tmp)
    os.rename(tmp, final)
    _fsync_dir(final.parent)
    return final


def load_configs(path) -> list[np.ndarray]:
    """Joint configurations from a JSON or YAML file: a list of 6 radians each, or
    ``{"joints_rad": [...]}`` (``{"joints_deg": [...]}`` is converted)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--configs {path}: no such file")
    text = path.read_text(encoding="utf-8")
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        doc = yaml.safe_load(text)
    else:
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SessionError(f"{path} is not valid JSON ({exc.msg}, line {exc.lineno})") from None
    deg = isinstance(doc, dict) and "joints_deg" in doc
    rows = doc.get("joints_deg" if deg else "joints_rad") if isinstance(doc, dict) else doc
    if not isinstance(rows, list) or not rows:
        raise SessionError(f"{path}: expected a list of joint configurations (6 values each), "
                           "or {\"joints_rad\": [[...], ...]}")
    out = []
    for i, row in enumerate(rows):
        q = np.asarray(row, dtype=np.float64).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SessionError(f"{path}: configuration {i} must be 6 finite numbers, got {row}")
        q = np.radians(q) if deg else q
        if np.any(np.abs(q) > 2 * np.pi):
            raise SessionError(f"{path}: configuration {i} exceeds 2*pi: degrees? use "
                               "\"joints_deg\" for degrees")
        out.append(q)
    return out


def view_check(robot, q, T_base_cam, camera=None) -> dict:
    """Is the base in range and are the first two joints in the camera's view at ``q``?

    Checks the base foot, joint 1 at shoulder height and the joint-2 housing (the shoulder,
    :data:`SHOULDER_OFFSET_M` along its axis) against the camera's field of view and range (sim ``CameraModel``: 74 x 50 deg,
    0.3-1.5 m by default). Returns ``{"ok", "base_range_m", "in_view": [3 bools]}``.
    """
    from .robots import get_robot
    from .sim.cell import CameraModel

    camera = camera or CameraModel()
    model = get_robot(robot) if isinstance(robot, str) else robot
    frames = model.fk_frames(q)
    o1, z1 = frames[1][:3, 3], frames[1][:3, 2]  # joint 2 turns about z1 at the shoulder
    pts_base = np.array([[0.0, 0.0, 0.0], o1, o1 + SHOULDER_OFFSET_M * z1])
    P = transform_points(invert_transform(T_base_cam), pts_base)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * P[:, 0] / P[:, 2] + camera.cx
        v = camera.fy * P[:, 1] / P[:, 2] + camera.cy
    rng = np.linalg.norm(P, axis=1)
    inside = ((P[:, 2] > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
              & (rng >= camera.min_range_m) & (rng <= camera.max_range_m))
    return {"ok": bool(inside.all()), "base_range_m": float(rng[0]),
            "in_view": [bool(b) for b in inside]}


def suggest_configurations(mode: str, n: int = 6, *, robot="ur5e", T_base_cam=None,
                           T_flange_cam=None, seed: int = 0) -> list[np.ndarray]:
    """The paper's kind of calibration configurations (joints, radians).

    eye-to-hand: the paper's theta2 = -90 deg (upper arm upright), tilted by about +-20 deg,
    the forearm up and theta1 spread over +-60 deg; with ``T_base_cam`` only those passing
    :func:`view_check` are kept. Exactly -90 deg is avoided: there base, shoulder and upper
    arm are mirror-symmetric, and lrbo's mirrored-cloud check cannot decide (every such
    simulated capture was flagged untrusted; at -69 and -109 deg they passed). eye-in-hand (``T_flange_cam`` needed, a rough mounting is
    enough): flange poses that put the camera 0.5-0.7 m from the base, 35-65 deg above it,
    looking at it from spread azimuths, solved by IK and checked the same way.
    """
    from .robots import get_robot
    from .sim.poses import arm_clear, look_at, solve_ik

    model = get_robot(robot) if isinstance(robot, str) else robot
    out = []
    if mode == "eye-to-hand":
        for k, t1 in enumerate(np.radians(np.linspace(-60, 60, max(int(n), 1) * 2))):
            t2, t3 = ((-1.2, 0.9), (-1.9, -0.6))[(k // 2) % 2]  # upper arm ~20 deg off upright
            q = np.array([t1, t2, t3, -1.2, -np.pi / 2, 0.0])
            if T_base_cam is None or view_check(model, q, T_base_cam)["ok"]:
                out.append(q)
        step = max(1, len(out) // max(int(n), 1))
        return out[::step][:n]
    if mode != "eye-in-hand":
        raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")
    if T_flange_cam is None:
        raise ValueError("eye-in-hand suggestions need T_flange_cam (a rough mounting will do)")
    rng = np.random.default_rng(seed)
    T_cam_flange = invert_transform(np.asarray(T_flange_cam, dtype=np.float64))
    for k in range(8 * int(n)):
        if len(out) >= n:
            break
        az = np.radians(-150 + 300 * (k % n) / max(n - 1, 1)) + rng.normal(scale=0.1)
        el, d = np.radians(rng.uniform(35, 65)), rng.uniform(0.5, 0.7)
        target = np.array([0.0, 0.0, 0.2])
        eye = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        T_bc = look_at(eye, target)
        q = solve_ik(model, T_bc @ T_cam_flange, rng, n_starts=6)
        if q is not None and arm_clear(model, q) and view_check(model, q, T_bc)["ok"]:
            out.append(q)
    return out


class CaptureSession:
    """A session folder and its manifest (see the module docstring).

    Create with :meth:`create`, continue with :meth:`open`; :meth:`run` captures every
    pending configuration, :meth:`capture_here` adds one at the robot's current pose.
    """

    def __init__(self, folder: Path, doc: dict):
        self.folder, self.doc = Path(folder), doc
        self.discarded: list[str] = []

    # -- files --------------------------------------------------------------------------
    @classmethod
    def create(cls, folder, *, mode: str, robot: str = "ur5e", configs=None,
               clouds_per_pose: int = 1, settings: dict | None = None) -> CaptureSession:
        folder = Path(folder)
        if (folder / MANIFEST).exists():
            raise SessionError(f"{folder} already holds a capture session; continue it with "
                               "--resume (CaptureSession.open) or choose another folder")
        if mode not in ("eye-in-hand", "eye-to-hand"):
            raise SessionError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")
        folder.mkdir(parents=True, exist_ok=True)
        doc = {"lrbo_session": 1, "mode": mode, "robot": robot,
               "clouds_per_pose": int(clouds_per_pose), "settings": dict(settings or {}),
               "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "captures": []}
        s = cls(folder, doc)
        for q in configs or ():
            s._add(q)
        s.save()
        return s

    @classmethod
    def open(cls, folder) -> CaptureSession:
        """Continue a session: leftover ``.partial`` folders are deleted and their entries
        set pending; a ``done`` entry whose folder is missing is an error."""
        folder = Path(folder)
        path = folder / MANIFEST
        if not path.is_file():
            raise FileNotFoundError(f"{folder} holds no {MANIFEST}: not a capture session "
                                    "(start one without --resume)")
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise SessionError(f"{path} is not valid JSON ({exc.msg})") from None
        s = cls(folder, doc)
        for p in sorted(folder.glob("*" + PARTIAL_SUFFIX)):
            shutil.rmtree(p)
            s.discarded.append(p.name)
        for e in doc["captures"]:
            final = folder / e["folder"]
            if e["status"] == "done" and not (final / "capture.json").is_file():
                raise SessionError(f"{path} lists {e['folder']} as done, but {final} is "
                                   "missing or incomplete; restore it or set its status to "
                                   "pending")
            if e["status"] != "done":
                if final.exists():  # renamed, but the manifest was not updated before the crash
                    e.update(status="done", error=None)
                else:
                    e.update(status="pending")
        s.save()
        return s

    def save(self) -> None:
        _write_json_atomic(self.folder / MANIFEST, self.doc)

    def _add(self, q=None) -> dict:
        i = len(self.doc["captures"])
        e = {"index": i, "folder": f"capture_{i:03d}", "status": "pending",
             "joints_rad": None if q is None else np.asarray(q, float).reshape(6).tolist()}
        self.doc["captures"].append(e)
        return e

    # -- state --------------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self.doc["mode"]

    def pending(self) -> list[dict]:
        return [e for e in self.doc["captures"] if e["status"] != "done"]

    def done_folders(self) -> list[Path]:
        return [self.folder / e["folder"] for e in self.doc["captures"] if e["status"] == "done"]

    @property
    def complete(self) -> bool:
        return not self.pending()

    # -- capturing ----------------------------------------------------------------------
    def _capture_entry(self, e: dict, robot, camera, *, confirm_moves: bool, speed, acc,
                       progress=None) -> Path:
        from .cameras import capture_fused

        if e["joints_rad"] is not None:
            if confirm_moves:
                robot.move_joints(e["joints_rad"], speed, acc, confirm=True)
            else:
                gap = float(np.max(np.abs(robot.joints() - np.asarray(e["joints_rad"]))))
                if gap > AT_CONFIG_RAD:
                    raise SessionError(
                        f"the robot is not at configuration {e['index']} (largest joint gap "
                        f"{gap:.3f} rad); move it there on the pendant, or let lrbo move it "
                        "(confirm_moves=True, lrbo capture --confirm-moves)")
        n_clouds = int(e.get("clouds") or self.doc["clouds_per_pose"])
        before = robot.snapshot()
        points = capture_fused(camera, n_clouds, progress=progress)
        after = robot.snapshot()
        if np.max(np.abs(before.joints_rad - after.joints_rad)) > 1e-3:
            raise SessionError(f"the robot moved while configuration {e['index']} was being "
                               "captured; nothing was saved for it")
        sim = bool(after.meta.get("simulated")) or type(camera).__name__ == "SimCamera"
        meta = {**after.meta, "session": self.folder.name, "session_index": e["index"],
                "n_clouds_fused": n_clouds, "simulated": sim,
                "camera_source": type(camera).__name__}
        gt = camera.ground_truth() if hasattr(camera, "ground_truth") else None
        cap = Capture(points, self.doc["robot"], self.mode, after.joints_rad,
                      tcp_pose=ur_pose_from_transform(after.T_base_flange), ground_truth=gt,
                      meta=meta, source=str(self.folder / e["folder"]))
        return write_capture_atomic(cap, self.folder / e["folder"])

    def run(self, robot, camera, *, confirm_moves: bool = False, speed: float = 0.25,
            acc: float = 0.5, progress=None, cloud_progress=None) -> list[Path]:
        """Capture every pending configuration in order; returns the new capture folders.

        A failure (robot fault, camera error, ...) marks the entry ``failed`` with its
        message in the manifest and is raised; captures already written stay.
        ``progress(done, total)`` is called after each capture.
        """
        return self._run(self.pending(), robot, camera, confirm_moves, speed, acc, progress,
                         cloud_progress)

    def _run(self, todo, robot, camera, confirm_moves, speed, acc, progress, cloud_progress):
        written = []
        for k, e in enumerate(todo):
            try:
                written.append(self._capture_entry(e, robot, camera, confirm_moves=confirm_moves,
                                                   speed=speed, acc=acc,
                                                   progress=cloud_progress))
            except BaseException as exc:
                e.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:500])
                self.save()
                raise
            e.update(status="done", error=None)
            self.save()
            if progress is not None:
                progress(k + 1, len(todo))
        return written

    def capture_here(self, robot, camera, *, n_clouds: int | None = None, progress=None) -> Path:
        """Add a configuration at the robot's current joints and capture it (no motion);
        ``n_clouds`` shots are fused (default: the session's ``clouds_per_pose``)."""
        e = self._add(None)
        if n_clouds is not None:
            e["clouds"] = int(n_clouds)
        self.save()
        return self._run([e], robot, camera, False, 0.0, 0.0, None, progress)[-1]
