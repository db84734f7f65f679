"""The simulated grasping table (SIMULATED): cubes among clutter, eye-in-hand scans, and the
grasp experiment of :mod:`lrbo_lib.grasp` run against the true cube poses.

Scene: a table whose top is the base frame's z = 0, one cube (edge 20-40 mm, random
position 0.40-0.60 m from the base axis within +-40 deg of +x, random yaw) and 4-6
clutter objects 0.10-0.30 m from it (tall or flat cylinders, long boxes: nothing
cube-like). The robot's own meshes and the gripper are not rendered (the camera looks
down, away from the arm), which keeps a scan to one ray cast of a dozen meshes.

Scan: the robot moves (IK on the DH chain) so that its flange camera looks down at the
cube from 0.38-0.48 m, the eye up to 8 cm off the vertical, with a random roll about the
optical axis; the scan is rendered from the TRUE camera pose ``fk(q) @ T_flange_cam``.

A scan does not depend on the calibration: every calibration of a run plans from the
same scans (a paired comparison). Only the step ``points_base = fk(q) @ X @ points_cam``
and everything after it change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..grasp import (
    ROBOTIQ_2F85,
    CubeNotFoundError,
    detect_cube,
    execute_grasp,
    grasp_outcome,
    plan_grasp,
    wrap_cube_yaw,
)
from ..robots import get_robot
from ..transforms import invert_transform, make_transform, rotation_z, transform_points
from .cell import CameraModel, NoiseModel, Scene, cylinder_mesh, render
from .poses import arm_clear, look_at, solve_ik

__all__ = ["CUBE_LABEL", "TabletopTrial", "build_tabletop", "simulate_trials",
           "perturb_calibration", "workbench_calibration", "run_trial", "run_grasp_experiment",
           "summarise_grasps", "KinematicArm", "nominal_camera_mount", "box_mesh"]

CUBE_LABEL = 6
SIZES_M = (0.020, 0.025, 0.030, 0.040)
#: finger clearances (mm a side) at which every executed grasp is re-judged
CLEARANCES_MM = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)


def box_mesh(extents, T):
    """(vertices, faces) of a box of ``extents`` (m) posed by ``T`` (4, 4), for Scene.add."""
    import trimesh

    m = trimesh.creation.box(extents=extents, transform=np.asarray(T, dtype=np.float64))
    return m.vertices, m.faces


@dataclass
class TabletopTrial:
    """One simulated scan of one cube (all poses in the base frame, ground truth)."""

    size_m: float
    cube_centre_base: np.ndarray
    cube_yaw_rad: float
    q_scan: np.ndarray
    T_base_cam: np.ndarray
    points_cam: np.ndarray
    labels: np.ndarray
    scene: Scene
    seed: tuple


def build_tabletop(rng: np.random.Generator, size_m: float, *, n_clutter: int | None = None):
    """(scene, cube centre (3,), cube yaw) for a cube of edge ``size_m`` among clutter."""
    scene = Scene()
    scene.add(*box_mesh([1.6, 1.6, 0.05], make_transform(t=[0.4, 0.0, -0.025])), 0, name="table")
    r, phi = rng.uniform(0.40, 0.60), rng.uniform(-0.7, 0.7)
    centre = np.array([r * np.cos(phi), r * np.sin(phi), size_m / 2])
    yaw = float(rng.uniform(-np.pi, np.pi))
    scene.add(*box_mesh([size_m] * 3, make_transform(rotation_z(yaw)[:3, :3], centre)), CUBE_LABEL,
              name="cube")
    n = int(rng.integers(4, 7)) if n_clutter is None else int(n_clutter)
    for _ in range(n):
        d, a = rng.uniform(0.10, 0.30), rng.uniform(0, 2 * np.pi)
        xy = centre[:2] + d * np.array([np.cos(a), np.sin(a)])
        kind = rng.integers(3)
        if kind == 0:    # tall cylinder (can, bottle)
            rad, h = rng.uniform(0.015, 0.035), rng.uniform(0.08, 0.14)
            scene.add(*cylinder_mesh(rad, h, make_transform(t=[*xy, h / 2])), 4, name="can")
        elif kind == 1:  # flat disc
            rad, h = rng.uniform(0.025, 0.05), rng.uniform(0.008, 0.02)
            scene.add(*cylinder_mesh(rad, h, make_transform(t=[*xy, h / 2])), 4, name="disc")
        else:            # long box (bar, book)
            ext = [rng.uniform(0.08, 0.16), rng.uniform(0.02, 0.05), rng.uniform(0.015, 0.05)]
            T = make_transform(rotation_z(rng.uniform(0, np.pi))[:3, :3], [*xy, ext[2] / 2])
            scene.add(*box_mesh(ext, T), 4, name="bar")
    return scene, centre, yaw


def nominal_camera_mount() -> np.ndarray:
    """A CAD-style guess of T_flange_cam: 6 cm off the flange axis, 4 cm along it, looking
    along flange z, no rotation. The "uncalibrated" mount of the demonstrations."""
    return make_transform(t=[0.0, 0.06, 0.04])


def _scan_pose(robot, rng, target, T_flange_cam, max_tries=30):
    T_cam_flange = invert_transform(T_flange_cam)
    for _ in range(max_tries):
        off = rng.uniform(0, 0.08) * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)),
                                               np.sin(a), 0.0])
        eye = target + off + [0.0, 0.0, rng.uniform(0.38, 0.48)]
        aim = target + np.r_[rng.normal(scale=0.02, size=2), 0.0]
        T_cam = look_at(eye, aim, roll_rad=rng.uniform(-np.pi, np.pi))
        q = solve_ik(robot, T_cam @ T_cam_flange, rng, n_starts=6)
        if q is not None and arm_clear(robot, q):
            return q
    raise RuntimeError("no reachable scan pose above the cube")


def simulate_trials(T_flange_cam, sizes_m=SIZES_M, n_per_size: int = 20, seed: int = 0, *,
                    robot: str = "ur5e", camera: CameraModel | None = None,
                    noise: NoiseModel | None = None, progress=None) -> list:
    """Seeded SIMULATED scans: ``n_per_size`` trials per cube edge in ``sizes_m``.

    ``progress``: optional wrapper ``progress(iterable, total, desc)`` (e.g. tqdm).
    """
    model = get_robot(robot)
    jobs = [(i, k, s) for i, s in enumerate(sizes_m) for k in range(n_per_size)]
    it = progress(jobs, len(jobs), "scanning") if progress else jobs
    out = []
    for i, k, s in it:
        rng = np.random.default_rng([seed, i, k])
        scene, centre, yaw = build_tabletop(rng, s)
        q = _scan_pose(model, rng, centre, T_flange_cam)
        T_base_cam = model.fk(q) @ T_flange_cam
        scan = render(scene, T_base_cam, camera, noise, rng)
        out.append(TabletopTrial(float(s), centre, yaw, q, T_base_cam, scan.points_cam,
                                 scan.labels, scene, (seed, i, k)))
    return out


def perturb_calibration(X, rng: np.random.Generator, *, rotation_deg: float = 0.0,
                        translation_mm: float = 0.0) -> np.ndarray:
    """``X`` (T_flange_cam) with an error of the given size in a random direction.

    The rotation turns the camera about its own optical centre (``X @ dR``), about a
    uniformly random axis; the translation moves it by ``translation_mm`` in a uniformly
    random direction of the flange frame.
    """
    from scipy.spatial.transform import Rotation

    X = np.asarray(X, dtype=np.float64)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    dR = Rotation.from_rotvec(np.radians(rotation_deg) * axis).as_matrix()
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    out = X @ make_transform(dR)
    out[:3, 3] += 1e-3 * translation_mm * d
    return out


def workbench_calibration(rig_seed: int = 7, seeds=(3000, 3001, 3002), config=None) -> dict:
    """The workbench's own eye-in-hand calibration of one simulated rig.

    Simulates one capture per seed with the same camera mount (``rig_seed``) and
    combines them with :func:`lrbo_lib.calibration.calibrate`. Returns ``{"X": estimate,
    "X_true": the rig's T_flange_cam, "ok", "reason", "error": rotation_deg /
    translation_mm against the truth}``.
    """
    from ..calibration import calibrate
    from .cell import simulate_capture

    caps = [simulate_capture("ur5e", "eye-in-hand", s, rig_seed=rig_seed).capture for s in seeds]
    res = calibrate(caps, config)
    return {"X": res.X, "X_true": np.asarray(caps[0].ground_truth["T_flange_cam"], float),
            "ok": res.ok, "reason": res.quality.get("reason", ""), "error": res.error,
            "n_captures": len(caps)}


class KinematicArm:
    """A robot that goes exactly where it is told (DH forward kinematics); for the sim."""

    def __init__(self, robot="ur5e"):
        self.model = get_robot(robot) if isinstance(robot, str) else robot
        self.q = None
        self.moves = 0

    def move_joints(self, q, speed, acc):
        self.q = np.asarray(q, dtype=np.float64).copy()
        self.moves += 1


def run_trial(trial: TabletopTrial, X, *, robot: str = "ur5e", gripper=ROBOTIQ_2F85,
              seed: int = 0, clearances_mm=CLEARANCES_MM) -> dict:
    """Detect, plan and execute one grasp with calibration ``X``; judged against the truth.

    Returns a row: success, reasons, the criterion's errors, the detection's centre and
    yaw errors (mm, deg) against the true cube pose, and ``success_by_clearance``: the
    same executed pose judged with the fingers opened to the estimated edge plus each of
    ``clearances_mm`` a side (keys are str(mm); the plan's own opening gives ``success``).
    """
    model = get_robot(robot)
    rng = np.random.default_rng([seed, *trial.seed])
    T_base_cam = model.fk(trial.q_scan) @ np.asarray(X, dtype=np.float64)
    points_base = transform_points(T_base_cam, trial.points_cam)
    row = {"size_mm": round(trial.size_m * 1e3, 1), "trial": int(trial.seed[2])}
    try:
        cube = detect_cube(points_base, rng)
    except (CubeNotFoundError, ValueError) as e:
        return {**row, "success": False, "stage": "detection", "reasons": [str(e)]}
    row.update(centre_error_mm=float(1e3 * np.linalg.norm(cube.centre_base - trial.cube_centre_base)),
               yaw_error_deg=float(np.degrees(abs(wrap_cube_yaw(
                   cube.yaw_rad - trial.cube_yaw_rad)))),
               size_error_mm=float(1e3 * (cube.size_m - trial.size_m)))
    plan = plan_grasp(cube, model, rng=rng, q_seed=trial.q_scan, gripper=gripper)
    if not plan.reachable:
        return {**row, "success": False, "stage": "ik", "reasons": ["no IK solution"]}
    arm = KinematicArm(model)
    execute_grasp(arm, plan, confirm=True)
    T_exec = model.fk(plan.q_grasp) @ gripper.T_flange_tcp
    out = grasp_outcome(T_exec, plan.opening_m, trial.cube_centre_base, trial.cube_yaw_rad,
                        trial.size_m, gripper=gripper)
    by_clearance = {}
    for c in clearances_mm:
        o = gripper.opening_for(cube.size_m, c / 1e3)
        by_clearance[f"{float(c):g}"] = grasp_outcome(
            T_exec, o, trial.cube_centre_base, trial.cube_yaw_rad, trial.size_m,
            gripper=gripper).success
    return {**row, "success": out.success, "stage": "grasp", "reasons": out.reasons,
            "success_by_clearance": by_clearance,
            "e_close_mm": out.e_close_mm, "e_lat_mm": out.e_lat_mm,
            "tip_height_mm": out.tip_height_mm, "tip_window_mm": list(out.tip_window_mm),
            "grasp_yaw_error_deg": out.yaw_error_deg, "opening_mm": plan.opening_m * 1e3,
            "T_base_tcp": T_exec.tolist()}


def run_grasp_experiment(trials, calibrations: dict, X_true, *, seed: int = 0,
                         progress=None) -> list:
    """Every trial under every calibration. ``calibrations`` maps a name to a (4, 4)
    T_flange_cam, or to ``{"rotation_deg": a, "translation_mm": t}``: then each trial gets
    :func:`perturb_calibration` of ``X_true`` with its own seeded random direction, so the
    success rate averages over directions of an error of that size."""
    jobs = [(name, t) for name in calibrations for t in trials]
    it = progress(jobs, len(jobs), "grasping") if progress else jobs
    rows = []
    for name, t in it:
        spec = calibrations[name]
        if isinstance(spec, dict):
            X = perturb_calibration(X_true, np.random.default_rng([seed, 99, *t.seed[1:]]), **spec)
        else:
            X = spec
        rows.append({"calibration": name, **run_trial(t, X, seed=seed)})
    return rows


def summarise_grasps(rows, threshold: float = 0.95) -> dict:
    """{calibration: {"success_by_size": {size_mm: rate}, "n_by_size", "breaks_down_at_mm":
    the largest size whose success rate is below ``threshold`` (None: none is), the median
    detection errors, "success_by_clearance": {mm a side: rate over every trial (a failed
    detection or IK counts as a miss)}, and "min_clearance_mm": the smallest clearance from
    which on every larger one the rate stays >= ``threshold`` (None: not even the widest)}}."""
    out = {}
    for name in dict.fromkeys(r["calibration"] for r in rows):
        rs = [r for r in rows if r["calibration"] == name]
        sizes = sorted({r["size_mm"] for r in rs})
        rate = {str(s): float(np.mean([r["success"] for r in rs if r["size_mm"] == s]))
                for s in sizes}
        below = [s for s in sizes if rate[str(s)] < threshold]
        ce = [r["centre_error_mm"] for r in rs if "centre_error_mm" in r]
        ye = [r["yaw_error_deg"] for r in rs if "yaw_error_deg" in r]
        out[name] = {"success_by_size": rate,
                     "n_by_size": {str(s): sum(r["size_mm"] == s for r in rs) for s in sizes},
                     "breaks_down_at_mm": max(below) if below else None,
                     "median_centre_error_mm": float(np.median(ce)) if ce else None,
                     "median_yaw_error_deg": float(np.median(ye)) if ye else None,
                     "detection_failures": sum(r["stage"] == "detection" for r in rs),
                     "ik_failures": sum(r["stage"] == "ik" for r in rs)}
        keys = sorted({k for r in rs for k in r.get("success_by_clearance", {})}, key=float)
        if keys:
            by_c = {k: float(np.mean([bool(r.get("success_by_clearance", {}).get(k, False))
                                      for r in rs])) for k in keys}
            ok_from = None
            for k in reversed(keys):  # widest first: the last clearance of an unbroken run
                if by_c[k] < threshold:
                    break
                ok_from = float(k)
            out[name].update(success_by_clearance=by_c, min_clearance_mm=ok_from)
    return out
