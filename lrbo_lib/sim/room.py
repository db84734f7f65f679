"""A simulated room corner around the robot (SIMULATED), scanned eye-in-hand from several
robot poses, and the sharpness of its fusion under exact, estimated, perturbed and
uncalibrated mounts.

Geometry (base frame, metres): the robot's table top is z = 0 (x in [-0.5, 0.7],
y in [-0.6, 0.6]); the floor is z = -0.75; wall A is the plane x = 1.0 (facing -x), wall B
the plane y = 0.9 (facing -y), both up to z = 1.5; a side table (top z = -0.05) stands in
the corner, with boxes on it and on the robot's table. The robot's own meshes are not
rendered (the camera looks away from the arm).

Views: the flange camera 0.35-0.55 m from the base axis, 0.25-0.6 m above the table,
looking at a point on wall A, wall B or the corner 0.6-1.0 m away, with a random roll of
up to 60 deg, so that the flange orientations differ from view to view (needed: see
:mod:`lrbo_lib.reconstruction`). Each pose comes from IK with the TRUE mount.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reconstruction import fuse_views, surface_sharpness
from ..robots import get_robot
from ..transforms import invert_transform, make_transform, rotation_z
from .cell import CameraModel, NoiseModel, Scene, render
from .poses import arm_clear, look_at, solve_ik
from .tabletop import box_mesh, perturb_calibration

__all__ = ["ROOM_LABELS", "WALLS", "RoomViews", "build_room", "simulate_room_views",
           "room_sharpness", "run_sharpness_sweep"]

ROOM_LABELS = {"table": 0, "box": 4, "wall_a": 10, "wall_b": 11, "floor": 12}
#: true wall planes [n, d] (n . p + d = 0, n facing the robot)
WALLS = {"wall_a": np.array([-1.0, 0.0, 0.0, 1.0]), "wall_b": np.array([0.0, -1.0, 0.0, 0.9])}


def _box(extents, centre, yaw=0.0):
    return box_mesh(extents, make_transform(rotation_z(yaw)[:3, :3], centre))


def build_room() -> Scene:
    """The room corner (deterministic); labels in ``ROOM_LABELS``."""
    sc = Scene()
    L = ROOM_LABELS
    sc.add(*_box([0.05, 3.0, 2.25], [1.025, -0.45, 0.375]), L["wall_a"], name="wall_a")
    sc.add(*_box([2.5, 0.05, 2.25], [-0.25, 0.925, 0.375]), L["wall_b"], name="wall_b")
    sc.add(*_box([3.0, 3.0, 0.05], [-0.2, -0.4, -0.775]), L["floor"], name="floor")
    sc.add(*_box([1.2, 1.2, 0.05], [0.1, 0.0, -0.025]), L["table"], name="robot_table")
    sc.add(*_box([0.6, 0.5, 0.05], [0.65, 0.6, -0.075]), L["table"], name="side_table")
    for ext, c, yaw in [([0.25, 0.18, 0.2], [0.75, 0.55, 0.05], 0.3),
                        ([0.12, 0.12, 0.3], [0.5, 0.7, 0.1], -0.2),
                        ([0.3, 0.2, 0.12], [0.45, -0.35, 0.06], 0.6),
                        ([0.15, 0.3, 0.1], [-0.3, 0.45, 0.05], 0.0)]:
        sc.add(*_box(ext, c, yaw), L["box"], name="box")
    return sc


@dataclass
class RoomViews:
    """Rendered eye-in-hand views: per view its joints, flange pose and labelled points."""

    q: list
    T_base_flange: list
    points_cam: list
    labels: list
    T_flange_cam_true: np.ndarray

    def __len__(self):
        return len(self.q)


def _targets(rng):
    kind = rng.integers(3)
    if kind == 0:
        return np.array([1.0, rng.uniform(-0.9, 0.8), rng.uniform(-0.5, 0.8)])
    if kind == 1:
        return np.array([rng.uniform(-0.8, 0.9), 0.9, rng.uniform(-0.5, 0.8)])
    return np.array([1.0, 0.9, rng.uniform(-0.4, 0.6)])


def simulate_room_views(T_flange_cam, n_views: int = 8, seed: int = 0, *, robot: str = "ur5e",
                        camera: CameraModel | None = None, noise: NoiseModel | None = None,
                        min_wall_points: int = 2000) -> RoomViews:
    """``n_views`` seeded SIMULATED eye-in-hand views of the room corner.

    Each view must reach by IK (arm clear of the table) and see at least
    ``min_wall_points`` wall points; otherwise its viewpoint is re-drawn.
    """
    model = get_robot(robot)
    camera = camera or CameraModel(width=320, height=240)
    rng = np.random.default_rng(seed)
    scene = build_room()
    X = np.asarray(T_flange_cam, dtype=np.float64)
    T_cam_flange = invert_transform(X)
    out = RoomViews([], [], [], [], X)
    for _ in range(40 * n_views):
        if len(out) == n_views:
            break
        r, a = rng.uniform(0.35, 0.55), rng.uniform(-1.2, 2.8)
        eye = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(0.2, 0.65)])
        target = _targets(rng)
        if not 0.5 <= np.linalg.norm(target - eye) <= 0.95:
            continue
        T_cam = look_at(eye, target, roll_rad=rng.uniform(-np.pi / 2, np.pi / 2))
        q = solve_ik(model, T_cam @ T_cam_flange, rng, n_starts=6)
        if q is None or not arm_clear(model, q):
            continue
        A = model.fk(q)
        scan = render(scene, A @ X, camera, noise, rng)
        walls = np.isin(scan.labels, [ROOM_LABELS["wall_a"], ROOM_LABELS["wall_b"]])
        if walls.sum() < min_wall_points:
            continue
        out.q.append(q)
        out.T_base_flange.append(A)
        out.points_cam.append(scan.points_cam)
        out.labels.append(scan.labels.astype(np.int16))
    if len(out) < n_views:
        raise RuntimeError(f"only {len(out)} of {n_views} room views found")
    return out


def room_sharpness(views: RoomViews, X) -> dict:
    """Fuse ``views`` with mount ``X`` and measure each wall (see
    :func:`lrbo_lib.reconstruction.plane_thickness`), plus the walls' absolute placement:
    ``placement_error_mm``, the median signed distance of the fused wall points to the
    TRUE wall plane (a common offset that sharpness cannot see)."""
    P, v = fuse_views(views.points_cam, views.T_base_flange, X)
    lab = np.concatenate(views.labels)
    surfaces = {k: ROOM_LABELS[k] for k in WALLS}
    res = surface_sharpness(P, v, lab, surfaces)
    for k, plane in WALLS.items():
        m = lab == ROOM_LABELS[k]
        res[k]["placement_error_mm"] = float(1e3 * np.median(P[m] @ plane[:3] + plane[3]))
    res["mean"]["placement_error_mm"] = float(np.mean(
        [abs(res[k]["placement_error_mm"]) for k in WALLS]))
    return res


def run_sharpness_sweep(views: RoomViews, *, rotations_deg=(0.1, 0.25, 0.5, 1.0, 2.0),
                        translations_mm=(1.0, 3.0, 5.0, 10.0), n_directions: int = 8,
                        seed: int = 0, progress=None) -> list:
    """Mean wall sharpness against the size of a mount error (random directions).

    Returns rows {kind: "rotation"|"translation", magnitude, direction, rms_mm,
    excess_mm, view_offset_spread_mm, floor_mm, placement_error_mm}; magnitude 0 is the
    true mount. Each (kind, magnitude) uses ``n_directions`` seeded random directions.
    """
    X0 = views.T_flange_cam_true
    jobs = [("rotation", 0.0, 0)] + \
        [("rotation", m, k) for m in rotations_deg for k in range(n_directions)] + \
        [("translation", m, k) for m in translations_mm for k in range(n_directions)]
    it = progress(jobs, len(jobs), "sweep") if progress else jobs
    rows = []
    for kind, mag, k in it:
        rng = np.random.default_rng([seed, int(kind == "rotation"), int(1000 * mag), k])
        X = perturb_calibration(X0, rng, **{("rotation_deg" if kind == "rotation"
                                            else "translation_mm"): mag})
        m = room_sharpness(views, X)["mean"]
        rows.append({"kind": kind, "magnitude": mag, "direction": k, **m})
    return rows
