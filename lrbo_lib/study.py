"""The paper's robustness protocol as a reusable experiment (SIMULATED cell, eye-in-hand).

Li et al. (2024), *Robustness Evaluation*: a UR5e with a flange camera calibrates at six
joint configurations chosen so that 1) the base is within the camera's recommended working
distance and 2) the first and second joints (base and shoulder / upper arm) are in the scan;
the second joint is at -90 deg, as in the reference model. This runs three times (groups),
the camera re-mounted in between; at each configuration 25 clouds are taken at one pose and a
*filter module* keeps the registrations with a large overlap ratio and averages them. The
paper reports, per group and axis, the range (RV) and standard deviation (SD) of the six
results; it has no ground truth. Here every number also has its error against the simulated
ground truth.

* :data:`PAPER_CONFIGURATIONS_DEG`: six UR5e joint vectors meeting those criteria, found by
  :func:`search_configurations` (theta2 = -90 deg, the camera 0.5-0.6 m from a point 12 cm
  above the base origin, looking at it; checked by :func:`check_configuration`).
* :func:`make_tasks` expands a :class:`StudyConfig` into picklable :class:`CloudTask` s (seeds
  x configurations x groups x methods x clouds), each with explicit seeds;
  :func:`run_cloud` simulates and calibrates one cloud; :func:`run_tasks` runs them through
  any ``concurrent.futures`` executor (:func:`open_executor`: local processes, in-process, or
  a Dask cluster), so the results do not depend on who ran them.
* :mod:`lrbo_lib.study_tables`: the filter module, the RV / SD tables, the fused estimate.

All results are **simulated**.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from .calibration import calibrate_capture
from .capture import Capture
from .config import CalibrationConfig
from .robots import get_robot
from .sim.cell import LABELS, NoiseModel, build_scene, near_mask, render
from .transforms import make_transform, ur_pose_from_transform
from .uncertainty import error_vector

__all__ = ["PAPER_CONFIGURATIONS_DEG", "NOMINAL_T_FLANGE_CAM", "StudyConfig", "CloudTask",
           "group_mounts", "make_tasks", "run_cloud", "run_tasks", "open_executor",
           "check_configuration", "search_configurations", "STUDY_MIRROR_SCORE_RATIO"]

#: six UR5e configurations (deg) by the paper's criteria, from
#: ``search_configurations()`` with the nominal mount (theta2 = -90 deg in all)
PAPER_CONFIGURATIONS_DEG = (
    (60.0, -90.0, -86.7, 53.1, -100.2, -48.6),
    (-60.0, -90.0, 62.0, -24.2, -97.4, -154.7),
    (90.0, -90.0, -61.4, -157.4, 99.0, 126.7),
    (-180.0, -90.0, -84.0, -146.2, 99.7, 123.9),
    (120.0, -90.0, -64.5, -148.8, 100.1, -26.4),
    (-90.0, -90.0, -62.1, -155.4, 103.5, -149.0),
)

#: the nominal flange camera: 7 cm off the flange axis, 4 cm out, tilted about 4 deg
NOMINAL_T_FLANGE_CAM = make_transform(Rotation.from_rotvec([0.05, -0.04, 0.03]).as_matrix(),
                                      [0.0, 0.07, 0.04])

#: At theta2 = -90 deg the posed base + shoulder + upright upper arm is (nearly) mirror
#: symmetric: the mirrored model fits as well as the model (0.43 vs 0.43 on configurations
#: 4 and 6), and the mirror-fit gate of the tree before commit e7cc92f flagged every such
#: capture, so an earlier study run on that tree used this ratio (the mirror-fit test off;
#: gates change verdicts, never X). Since e7cc92f the gate accepts a right-handed organised
#: cloud in such a pose, and the study uses the default gates; pass
#: ``gates=(("mirror_score_ratio", STUDY_MIRROR_SCORE_RATIO),)`` (``--mirror-fit-off``) to
#: turn the test off.
STUDY_MIRROR_SCORE_RATIO = float("inf")

_TARGET_BASE = np.array([0.0, 0.0, 0.12])  # where the configurations' cameras look (base frame)


@dataclass(frozen=True)
class StudyConfig:
    """One robustness study: what to sweep and how to simulate it.

    configurations_deg : joint vectors (deg), default the paper's six
    n_groups : camera mountings (re-mounted between groups)
    n_clouds : clouds per configuration at one pose (independent noise draws)
    mount_sigma_mm / mount_sigma_deg : 1-sigma of each group's re-mounting (translation per
        axis, rotation-vector component) around :data:`NOMINAL_T_FLANGE_CAM`
    noise_scale : multiplies the L215u-like random depth noise (:meth:`NoiseModel.scaled`)
    keep_fraction : share of the registrations (best overlap ratio first) the filter keeps
    methods : registration methods (:data:`lrbo_lib.config.METHODS`)
    seeds : study seeds (each a different draw of mountings, clutter and noise)
    gates : ``(name, value)`` overrides of the calibration config (``CalibrationConfig.replace``)
    """

    configurations_deg: tuple = PAPER_CONFIGURATIONS_DEG
    n_groups: int = 3
    n_clouds: int = 25
    mount_sigma_mm: float = 2.0
    mount_sigma_deg: float = 0.5
    noise_scale: float = 1.0
    keep_fraction: float = 0.5
    methods: tuple = ("yaw-search",)
    seeds: tuple = (0,)
    robot: str = "ur5e"
    clutter: bool = True
    nominal_T_flange_cam: tuple = tuple(map(tuple, NOMINAL_T_FLANGE_CAM))
    gates: tuple = ()

    def __post_init__(self):
        if not self.configurations_deg or any(len(q) != 6 for q in self.configurations_deg):
            raise ValueError("configurations_deg must be a non-empty list of 6 joint angles "
                             "(degrees) each")
        for name in ("n_groups", "n_clouds"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.keep_fraction <= 1:
            raise ValueError(f"keep_fraction must be in (0, 1], got {self.keep_fraction}")
        if self.noise_scale < 0 or self.mount_sigma_mm < 0 or self.mount_sigma_deg < 0:
            raise ValueError("noise_scale and the mount sigmas must be >= 0")
        if not self.methods or not self.seeds:
            raise ValueError("methods and seeds must not be empty")

    def replace(self, **kw) -> StudyConfig:
        return replace(self, **kw)

    @property
    def n_tasks(self) -> int:
        return (len(self.seeds) * len(self.configurations_deg) * self.n_groups
                * len(self.methods) * self.n_clouds)


@dataclass(frozen=True)
class CloudTask:
    """One simulated cloud and its calibration: plain values only (picklable)."""

    seed: int
    config: int
    group: int
    cloud: int
    method: str
    joints_deg: tuple
    T_flange_cam: tuple  # the group's true mount, (4, 4) as nested tuples
    scene_seed: int
    noise_seed: int
    noise_scale: float = 1.0
    robot: str = "ur5e"
    clutter: bool = True
    gates: dict = field(default_factory=dict)  # CalibrationConfig.replace overrides


def _seed(*key) -> int:
    return int(np.random.SeedSequence([int(k) for k in key]).generate_state(1)[0])


def group_mounts(config: StudyConfig, seed: int) -> list[np.ndarray]:
    """The true ``T_flange_cam`` of each group: the nominal mount moved by a seeded
    re-mounting error (1-sigma ``mount_sigma_mm`` per axis, ``mount_sigma_deg`` per
    rotation-vector component)."""
    nominal = np.array(config.nominal_T_flange_cam, dtype=np.float64)
    out = []
    for g in range(config.n_groups):
        rng = np.random.default_rng(_seed(seed, 7919, g))
        dR = Rotation.from_rotvec(np.radians(config.mount_sigma_deg) * rng.normal(size=3))
        dt = 1e-3 * config.mount_sigma_mm * rng.normal(size=3)
        out.append(make_transform(dR.as_matrix(), dt) @ nominal)
    return out


def make_tasks(config: StudyConfig) -> list[CloudTask]:
    """Every (seed, method, group, configuration, cloud) of the study, in a fixed order."""
    gates = dict(config.gates)
    tasks = []
    for seed in config.seeds:
        mounts = group_mounts(config, seed)
        for method in config.methods:
            for g, T in enumerate(mounts):
                Tt = tuple(map(tuple, T))
                for c, q in enumerate(config.configurations_deg):
                    for k in range(config.n_clouds):
                        tasks.append(CloudTask(
                            int(seed), c, g, k, method, tuple(map(float, q)), Tt,
                            _seed(seed, 101, c, g), _seed(seed, 202, c, g, k),
                            float(config.noise_scale), config.robot, config.clutter, gates))
    return tasks


def _simulate(task: CloudTask):
    robot = get_robot(task.robot)
    q = np.radians(task.joints_deg)
    T_flange_cam = np.array(task.T_flange_cam, dtype=np.float64)
    T_base_flange = robot.fk(q)
    scene = build_scene(robot, q, np.random.default_rng(task.scene_seed), clutter=task.clutter)
    scan = render(scene, T_base_flange @ T_flange_cam, None,
                  NoiseModel().scaled(task.noise_scale), np.random.default_rng(task.noise_seed))
    meta = {"simulated": True, "study": {"seed": task.seed, "config": task.config,
                                         "group": task.group, "cloud": task.cloud}}
    return Capture(scan.points_cam, robot.name, "eye-in-hand", q,
                   ur_pose_from_transform(T_base_flange), {"T_flange_cam": T_flange_cam}, meta)


def run_cloud(task: CloudTask) -> dict:
    """Simulate one cloud of ``task`` and calibrate it; a plain dict (picklable, JSON-safe
    apart from numpy floats): the keys of the task, ``ok``, ``reason``, ``overlap``,
    ``fitness``, ``X`` (4x4 list), ``error_vector`` (6, see :mod:`lrbo_lib.uncertainty`),
    ``rotation_error_deg``, ``translation_error_mm``, ``covariance`` (6x6 list or None),
    ``time_s``. Simulated."""
    rec = {"seed": task.seed, "config": task.config, "group": task.group, "cloud": task.cloud,
           "method": task.method, "simulated": True}
    cfg = CalibrationConfig().replace(method=task.method, **task.gates)
    try:  # one unusable cloud (e.g. an empty view) must not end a sweep
        res = calibrate_capture(_simulate(task), cfg)
    except ValueError as exc:
        return {**rec, "ok": False, "reason": f"no usable cloud: {exc}", "overlap": np.nan,
                "fitness": np.nan, "time_s": np.nan, "X": None, "error_vector": None,
                "rotation_error_deg": np.nan, "translation_error_mm": np.nan,
                "covariance": None}
    rec |= {"ok": res.ok, "reason": res.quality.get("reason", ""),
            "overlap": float(res.quality.get("overlap", np.nan)),
            "fitness": float(res.quality.get("fitness", np.nan)),
            "time_s": float(res.timing_s.get("total", np.nan))}
    finite = bool(np.all(np.isfinite(res.X)))
    rec["X"] = res.X.tolist() if finite else None
    T_true = np.array(task.T_flange_cam, dtype=np.float64)
    rec["error_vector"] = error_vector(res.X, T_true).tolist() if finite else None
    rec["rotation_error_deg"] = res.error["rotation_deg"] if finite else np.nan
    rec["translation_error_mm"] = res.error["translation_mm"] if finite else np.nan
    unc = res.quality.get("uncertainty")
    rec["covariance"] = (None if unc is None else
                         [[np.inf if v is None else v for v in row] for row in unc["covariance"]])
    return rec


class _InProcess:
    """A serial stand-in for an Executor (``map`` only), for small in-notebook runs."""

    def map(self, fn, *iterables):
        return map(fn, *iterables)


@contextlib.contextmanager
def open_executor(spec: str | None = None, workers: int = 2):
    """A ``concurrent.futures``-style executor as a context manager.

    ``spec`` None or ``"local"``: a :class:`~concurrent.futures.ProcessPoolExecutor` with
    ``workers`` processes (``workers`` 0: in this process, serially);
    ``"dask://HOST:PORT"``: ``distributed.Client("tcp://HOST:PORT").get_executor()``, the
    same tasks on a Dask cluster."""
    if spec in (None, "", "local"):
        if int(workers) <= 0:
            yield _InProcess()
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=int(workers),
                                 mp_context=multiprocessing.get_context("spawn")) as ex:
            yield ex
        return
    if not spec.startswith("dask://") or ":" not in spec[7:]:
        raise ValueError(f"executor must be 'local' or 'dask://HOST:PORT', got {spec!r}")
    try:
        from distributed import Client
    except ImportError as exc:  # an optional dependency
        raise ValueError("--executor dask://... needs the 'distributed' package "
                         "(pip install distributed)") from exc
    with Client("tcp://" + spec[7:]) as client:
        yield client.get_executor()


def run_tasks(tasks, executor=None, *, progress=None) -> list[dict]:
    """Run :func:`run_cloud` on each task through ``executor`` (anything with a
    ``concurrent.futures``-style ``map``; None: in this process). Records in task order;
    ``progress``: an optional ``tqdm``-like callable ``progress(iterable, total=, desc=)``."""
    tasks = list(tasks)
    ex = executor if executor is not None else _InProcess()
    it = ex.map(run_cloud, tasks)
    if progress is not None:
        it = progress(it, total=len(tasks), desc="clouds")
    return list(it)


def check_configuration(joints_deg, T_flange_cam=None, *, robot: str = "ur5e",
                        seed: int = 0) -> dict:
    """The paper's criteria for one eye-in-hand configuration, on a clean render:
    ``theta2_deg``, ``camera_distance_m`` (to the base origin), ``base_points`` and
    ``upper_arm_points`` (joints 1 and 2 in view), ``arm_in_front`` (share of the image
    blocked by geometry nearer than the minimum range). Simulated."""
    model = get_robot(robot)
    q = np.radians(np.asarray(joints_deg, dtype=np.float64))
    Tfc = NOMINAL_T_FLANGE_CAM if T_flange_cam is None else np.asarray(T_flange_cam, float)
    T = model.fk(q) @ Tfc
    scene = build_scene(model, q, np.random.default_rng(seed), clutter=False, wall=False)
    scan = render(scene, T, None, NoiseModel.ideal(), np.random.default_rng(seed))
    return {"theta2_deg": float(np.degrees(q[1])),
            "camera_distance_m": float(np.linalg.norm(T[:3, 3])),
            "base_points": int(np.sum(scan.labels == LABELS["base"])),
            "upper_arm_points": int(np.sum(scan.labels == LABELS["upper_arm"])),
            "arm_in_front": float(np.mean((scan.depth_m == 0) & near_mask(scene, T, None)))}


def search_configurations(theta1_deg=(60, -60, 90, -180, 120, -90), *, distance_m=(0.5, 0.6),
                          T_flange_cam=None, robot: str = "ur5e", seed: int = 0,
                          n_starts: int = 6, min_points: int = 10000,
                          max_arm_in_front: float = 0.02) -> list[tuple]:
    """Configurations by the paper's criteria: theta2 = -90 deg, for each theta1 the first
    joint vector (theta3-theta6 by least squares from seeded starts) whose camera looks at a
    point 12 cm above the base origin from ``distance_m`` away with at least ``min_points``
    base and upper-arm points in a clean render and little of the arm in front of the lens.
    Returns joint vectors in degrees (rounded to 0.1)."""
    from scipy.optimize import least_squares

    model = get_robot(robot)
    Tfc = NOMINAL_T_FLANGE_CAM if T_flange_cam is None else np.asarray(T_flange_cam, float)
    rng = np.random.default_rng(seed)
    found = []
    for th1 in np.radians(theta1_deg):
        done = False
        for dist in distance_m:
            for _ in range(n_starts):
                th6 = rng.uniform(-np.pi, np.pi)

                def resid(x):
                    T = model.fk([th1, -np.pi / 2, *x, th6]) @ Tfc
                    d = _TARGET_BASE - T[:3, 3]
                    return np.concatenate([T[:3, 2] - d / np.linalg.norm(d),
                                           [np.linalg.norm(d) - dist]])

                sol = least_squares(resid, rng.uniform(-np.pi, np.pi, 3),
                                    bounds=([-np.pi] * 3, [np.pi] * 3))
                if np.linalg.norm(sol.fun) > 1e-6:
                    continue
                q = np.round(np.degrees([th1, -np.pi / 2, *sol.x, th6]), 1)
                c = check_configuration(q, Tfc, robot=robot, seed=seed)
                if (min(c["base_points"], c["upper_arm_points"]) >= min_points
                        and c["arm_in_front"] <= max_arm_in_front):
                    found.append(tuple(float(v) for v in q))
                    done = True
                    break
            if done:
                break
    return found
