"""Reconstruction-accuracy objects in the simulated cell (SIMULATED): a cuboid and a 75 mm
hemisphere on the table, scanned by an eye-in-hand camera from robot poses around them.

The scans reuse :func:`lrbo_lib.sim.cell.render` (same ray caster and L215u-like
:class:`~lrbo_lib.sim.cell.NoiseModel`) on a **cropped camera**: the central window of the
640x480 L215u-like camera with the same focal length, so that a scan costs a few
thousand rays instead of 307 200. The correlated-noise grid is scaled with the window so
that its cells keep their size in pixels (40 px, as the full frame's 12 x 16 grid).

Views look at the object from 0.5-0.6 m (the paper's working distance) at 35-65 deg
elevation, with the camera rolled about its optical axis by up to +-40 deg and the azimuth
spread around the object: varied orientations are what let a reconstruction see every
direction of a calibration error (see :mod:`lrbo_lib.evaluation.reconstruction_accuracy`).
Each view is reached by IK (:func:`lrbo_lib.sim.poses.solve_ik`); unreachable views are
re-drawn.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from ..robots import get_robot
from ..transforms import invert_transform, make_transform, ur_pose_from_transform
from .cell import CameraModel, NoiseModel, Scene, build_scene, render
from .poses import arm_clear, look_at, solve_ik

__all__ = ["ObjectSpec", "ObjectRig", "ObjectScan", "CUBOID", "HEMISPHERE", "object_mesh",
           "crop_camera", "object_rig", "plan_views", "scan_view", "object_capture",
           "OBJECT_LABEL"]

OBJECT_LABEL = 6  # per-point label of the accuracy object (the cell's LABELS stop at 5)


@dataclass(frozen=True)
class ObjectSpec:
    """A test object standing on the table (top at z = 0), base frame, metres.

    kind "plane": a cuboid of ``size_m`` (x, y, z), its top face the plane; kind
    "sphere": a hemisphere of ``radius_m``, flat side down, centre on the table.
    """

    kind: str
    position_xy: tuple = (0.10, -0.45)
    size_m: tuple = (0.20, 0.15, 0.10)
    radius_m: float = 0.075
    yaw_rad: float = 0.3

    @property
    def target(self) -> np.ndarray:
        """The point the views look at: the top face centre / the dome's centre."""
        z = self.size_m[2] if self.kind == "plane" else 0.4 * self.radius_m
        return np.array([*self.position_xy, z], float)

    @property
    def true_normal(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])

    @property
    def true_offset_m(self) -> float:
        return float(self.size_m[2])

    @property
    def true_centre(self) -> np.ndarray:
        return np.array([*self.position_xy, 0.0], float)


CUBOID = ObjectSpec("plane")
HEMISPHERE = ObjectSpec("sphere")


def object_mesh(spec: ObjectSpec):
    """(vertices (V, 3), faces (F, 3)) of the object in the base frame."""
    import trimesh

    if spec.kind == "plane":
        c, s = np.cos(spec.yaw_rad), np.sin(spec.yaw_rad)
        T = make_transform([[c, -s, 0], [s, c, 0], [0, 0, 1]],
                           [*spec.position_xy, spec.size_m[2] / 2])
        m = trimesh.creation.box(extents=spec.size_m, transform=T)
    elif spec.kind == "sphere":
        return _dome(spec.radius_m, tuple(spec.position_xy))
    else:
        raise ValueError(f"kind must be 'plane' or 'sphere', got {spec.kind!r}")
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


@functools.lru_cache(maxsize=8)
def _dome(radius_m: float, xy: tuple, n_lat: int = 48, n_lon: int = 192):
    """The dome (no floor: it stands on the table) as a latitude-longitude mesh; the chord
    error of its facets is below 0.05 mm at r = 75 mm."""
    th = np.linspace(0.0, np.pi / 2, n_lat + 1)[1:]
    ph = np.linspace(0.0, 2 * np.pi, n_lon, endpoint=False)
    T, F = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(F), np.sin(T) * np.sin(F), np.cos(T)], -1).reshape(-1, 3)
    V = np.vstack([[0.0, 0.0, 1.0], ring]) * radius_m + [*xy, 0.0]
    idx = 1 + np.arange(n_lat * n_lon).reshape(n_lat, n_lon)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(n_lon, np.int64), idx[0], nxt[0]], 1)]
    a, b, c, d = idx[:-1], nxt[:-1], idx[1:], nxt[1:]
    faces += [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    return V, np.vstack(faces)


def crop_camera(camera: CameraModel | None = None, width: int = 240,
                height: int = 240) -> CameraModel:
    """The central ``width`` x ``height`` window of ``camera``, same focal length."""
    cam = camera or CameraModel()
    if not (0 < width <= cam.width and 0 < height <= cam.height):
        raise ValueError(f"crop {width}x{height} must fit in {cam.width}x{cam.height}")
    hfov = 2 * np.degrees(np.arctan((width / 2) / cam.fx))
    vfov = 2 * np.degrees(np.arctan((height / 2) / cam.fy))
    return replace(cam, width=int(width), height=int(height), hfov_deg=hfov, vfov_deg=vfov)


@dataclass(frozen=True)
class ObjectRig:
    """An eye-in-hand camera (true ``T_flange_cam``) on a robot, and one test object."""

    robot: str
    spec: ObjectSpec
    T_flange_cam: np.ndarray
    camera: CameraModel
    noise: NoiseModel


def object_rig(spec: ObjectSpec, T_flange_cam, *, robot: str = "ur5e",
               noise: NoiseModel | None = None, crop_px: int = 240) -> ObjectRig:
    """Rig with a ``crop_px`` square window of the L215u-like camera; ``noise`` defaults to
    the cell's default (L215u-like) model, its correlated grid scaled to the window."""
    cam = crop_camera(CameraModel(), crop_px, crop_px)
    noise = noise or NoiseModel()
    grid = (max(2, round(cam.height / 40)), max(2, round(cam.width / 40)))
    return ObjectRig(robot, spec, np.asarray(T_flange_cam, float).copy(), cam,
                     replace(noise, correlated_grid=grid))


def plan_views(rig: ObjectRig, n: int, rng: np.random.Generator, *,
               dist_range=(0.5, 0.6), elev_range_deg=(35.0, 65.0), roll_deg: float = 40.0,
               az_exclude_deg: float = 35.0, min_object_points: int = 1500,
               max_tries: int = 400) -> list:
    """``n`` reachable joint vectors whose camera looks at the object (see module doc).

    Azimuths (about the object, from +x) are spread evenly over two arcs, the azimuths
    within ``az_exclude_deg`` of the robot's direction (the camera over the base: the arm
    folds into itself) and of the opposite one (beyond the arm's reach) left out; a UR5e
    with the object 0.46 m from its base reaches neither. A view the arm cannot
    reach (IK fails or the arm hits the table), or in which a noise-free render shows
    fewer than ``min_object_points`` object points (the top face for a plane: the arm in
    front of the object, or a view of the box's sides), is
    re-drawn at another random azimuth.
    """
    robot = get_robot(rig.robot)
    T_cam_flange = invert_transform(rig.T_flange_cam)
    target = rig.spec.target
    out, q_prev = [], None
    beta = np.degrees(np.arctan2(-target[1], -target[0]))  # towards the robot base
    width = 180.0 - 2 * az_exclude_deg
    if width <= 0:
        raise ValueError(f"az_exclude_deg must be below 90, got {az_exclude_deg}")
    u = (np.arange(n) + 0.5) / n * 2 * width  # even over both arcs
    az_even = beta + az_exclude_deg + np.where(u < width, u, u - width + 180.0)
    fails = 0
    for _ in range(max_tries):
        if len(out) == n:
            break
        if fails < 2:  # the slot's even azimuth, jittered; then anywhere on the arcs
            a = az_even[len(out)] + rng.uniform(-8, 8)
        else:
            v = rng.uniform(0, 2 * width)
            a = beta + az_exclude_deg + (v if v < width else v - width + 180.0)
        az = np.radians(a)
        fails += 1
        el = np.radians(rng.uniform(*elev_range_deg))
        dist = rng.uniform(*dist_range)
        eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                        np.sin(el)])
        T_base_cam = look_at(eye, target, roll_rad=np.radians(rng.uniform(-roll_deg, roll_deg)))
        T_target = T_base_cam @ T_cam_flange
        q = solve_ik(robot, T_target, rng, n_starts=1, q_init=q_prev) if q_prev is not None \
            else None  # from the previous view first: one solve instead of four
        q = q if q is not None else solve_ik(robot, T_target, rng, n_starts=6)
        if q is None or not arm_clear(robot, q):
            continue
        T_bc = robot.fk(q) @ rig.T_flange_cam
        clean = render(_scene(rig, q), T_bc, rig.camera, NoiseModel.ideal())
        seen = clean.labels == OBJECT_LABEL
        if rig.spec.kind == "plane":  # the top face itself, not the box's sides
            z = clean.points_cam @ T_bc[2, :3] + T_bc[2, 3]
            seen &= np.abs(z - rig.spec.size_m[2]) < 0.002
        if np.sum(seen) < min_object_points:  # the arm in the way, or a side view
            continue
        out.append(q)
        q_prev, fails = q, 0
    if len(out) < n:
        raise RuntimeError(f"only {len(out)} of {n} views reachable around the object")
    return out


@dataclass
class ObjectScan:
    """One simulated scan: camera-frame points, labels, and the robot state."""

    points_cam: np.ndarray
    labels: np.ndarray
    joints_rad: np.ndarray
    T_base_flange: np.ndarray
    T_base_cam: np.ndarray  # the true camera pose (simulated ground truth)


def _scene(rig: ObjectRig, q) -> Scene:
    robot = get_robot(rig.robot)
    scene = build_scene(robot, q, np.random.default_rng(0), clutter=False, wall=False)
    scene.add(*object_mesh(rig.spec), OBJECT_LABEL, name=f"accuracy_{rig.spec.kind}")
    return scene


def scan_view(rig: ObjectRig, q, rng: np.random.Generator, *,
              noise: NoiseModel | None = None, repeats: int = 1) -> list:
    """``repeats`` scans (independent noise) from joints ``q``: a list of ObjectScan."""
    robot = get_robot(rig.robot)
    T_bf = robot.fk(q)
    T_bc = T_bf @ rig.T_flange_cam
    scene = _scene(rig, q)
    noise = noise or rig.noise
    out = []
    for _ in range(repeats):
        s = render(scene, T_bc, rig.camera, noise, rng)
        out.append(ObjectScan(s.points_cam, s.labels, np.asarray(q, float).copy(), T_bf, T_bc))
    return out


def object_capture(rig: ObjectRig, scan: ObjectScan):
    """The scan as an eye-in-hand :class:`lrbo_lib.capture.Capture` (simulated), for
    :func:`lrbo_lib.verify.verify_captures` and ``lrbo verify``."""
    from ..capture import Capture

    return Capture(points_cam=scan.points_cam, robot=rig.robot, mode="eye-in-hand",
                   joints_rad=scan.joints_rad, tcp_pose=ur_pose_from_transform(scan.T_base_flange),
                   ground_truth={"T_flange_cam": rig.T_flange_cam},
                   meta={"simulated": True, "accuracy_object": rig.spec.kind,
                         "noise": rig.noise.__dict__})
