"""Generated datasets: registration pairs of partial robot-base scans and the base model.

The procedure follows the paper's registration data preparation (simulated data only):

1. **Reference.** The robot's base + shoulder + upper arm posed at the paper's fixed
   θ1 = 0, θ2 = −90° (:func:`lrbo_lib.robots.reference_cloud`), in the base frame.
2. **Viewpoints.** Cameras on a sphere around the base looking at it, ``distance_m``
   (default 0.5 m) away: elevations 10, 27.5, 45, 62.5 and 80° × azimuths every 20°, which
   is the paper's 90 viewpoints. ``n_viewpoints`` below 90 takes an evenly spread subset.
   ``distance_m`` may also be a list (e.g. 0.5, 0.8, 1.1 m, the range of an eye-to-hand
   camera): every viewpoint direction is then scanned from each distance, and the depth
   noise grows accordingly.
3. **Hidden-surface removal**, one of:
   - ``"zbuffer"``: the posed meshes are ray cast by the simulated L215u-like camera
     (:func:`lrbo_lib.simulation.render`), so noise, dropouts on black parts and flying
     pixels come with it;
   - ``"katz"``: Katz et al.'s hidden point removal (Open3D) on the dense model cloud,
     then the same z²-growing depth noise along each viewing ray.
4. **Augmentation.** Each partial scan gets ``n_augment`` (default 10) arbitrary rigid
   transforms: uniform random rotation, translation up to ``max_translation_m``.
5. **Split.** Viewpoints (not pairs) are split 60/40 into train/test with a seed, so that
   the augmented copies of one view never straddle the split.

Each pair stores the source points (float32, metres, in the "sensor" frame of the pair)
and ``T_src_base`` (float64 (4, 4)): the ground truth mapping base-frame (model) points
into the source frame. Layout of a dataset folder::

    DIR/manifest.json             parameters, seed, counts, split, lrbo version
    DIR/<robot>/reference.npz     points_base, normals_base (float32), q_ref_rad
    DIR/<robot>/train.npz         points (M, 3) float32, offsets (K+1,), T_src_base (K, 4, 4),
    DIR/<robot>/test.npz          viewpoint (K,), elevation_deg, azimuth_deg, hsr (K,),
                                  sensor_origin (K, 3): the camera centre in the source frame
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..pointcloud import o3d as open3d
from ..robots import get_robot, reference_cloud
from ..transforms import invert_transform, make_transform

__all__ = ["registration_viewpoints", "generate_registration_dataset",
           "load_registration_dataset", "RegistrationPair", "RegistrationSplit",
           "PAPER_ELEVATIONS_DEG", "PAPER_AZIMUTH_STEP_DEG", "REFERENCE_Q_RAD", "HSR_METHODS"]

PAPER_ELEVATIONS_DEG = (10.0, 27.5, 45.0, 62.5, 80.0)
PAPER_AZIMUTH_STEP_DEG = 20.0
#: the paper's fixed joint pose of the reference model: θ1 = 0, θ2 = −90°
REFERENCE_Q_RAD = np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0])
HSR_METHODS = ("zbuffer", "katz")
_TARGET_BASE = np.array([0.0, -0.05, 0.25])  # roughly the centre of the reference model


def registration_viewpoints(n_viewpoints: int = 90, *, distance_m: float = 0.5,
                            elevations_deg=PAPER_ELEVATIONS_DEG,
                            azimuth_step_deg: float = PAPER_AZIMUTH_STEP_DEG):
    """Camera poses around the base: list of (elevation_deg, azimuth_deg, T_base_cam).

    The full grid (5 elevations × 18 azimuths = 90 by default) or an evenly spread
    subset of ``n_viewpoints`` of it. Cameras look at the middle of the reference model.
    """
    from .cell import look_at

    grid = [(float(e), float(a)) for e in elevations_deg
            for a in np.arange(0.0, 360.0, azimuth_step_deg)]
    if not 1 <= n_viewpoints <= len(grid):
        raise ValueError(f"n_viewpoints must be in 1..{len(grid)}, got {n_viewpoints}")
    pick = np.unique(np.round(np.linspace(0, len(grid) - 1, n_viewpoints)).astype(int))
    out = []
    for i in pick:
        e, a = np.radians(grid[i][0]), np.radians(grid[i][1])
        eye = _TARGET_BASE + distance_m * np.array([np.cos(e) * np.cos(a),
                                                    np.cos(e) * np.sin(a), np.sin(e)])
        out.append((grid[i][0], grid[i][1], look_at(eye, _TARGET_BASE)))
    return out


def _random_rigid(rng, max_translation_m):
    from scipy.spatial.transform import Rotation

    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-1.0, 1.0, 3)
    t *= rng.uniform(0.0, max_translation_m) / max(np.linalg.norm(t), 1e-9)
    return make_transform(R, t)


def _scan_zbuffer(robot, T_base_cam, noise, rng):
    from .cell import LABELS, Scene, render

    scene = Scene()
    for part in robot.posed_meshes(REFERENCE_Q_RAD, links=robot.reference_links):
        scene.add(part.vertices_base, part.faces, LABELS["base"], part.is_black, part.link)
    scan = render(scene, T_base_cam, None, noise, rng)
    return scan.points_cam


def _scan_katz(model_base, T_base_cam, noise, rng):

    o3d = open3d()
    eye = T_base_cam[:3, 3]
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_base))
    radius = 100.0 * np.linalg.norm(model_base - eye, axis=1).max()
    _, idx = pc.hidden_point_removal(eye, radius)
    T = invert_transform(T_base_cam)
    pts = model_base[np.asarray(idx, dtype=np.int64)] @ T[:3, :3].T + T[:3, 3]
    pts = pts[pts[:, 2] > 0]
    z = pts[:, 2]
    sigma = 1e-3 * noise.sigma_mm_at_0p5 * (z / 0.5) ** 2
    return pts * ((z + sigma * rng.normal(size=len(z))) / z)[:, None]  # along each ray


def generate_registration_dataset(out_dir, robots=("ur5e",), *, n_viewpoints: int = 90,
                                  n_augment: int = 10, hsr: str = "zbuffer",
                                  distance_m: float = 0.5, max_translation_m: float = 1.0,
                                  train_fraction: float = 0.6, voxel_m: float = 0.003,
                                  noise=None, seed: int = 0, min_points: int = 300,
                                  progress=None) -> dict:
    """Write a registration dataset (see the module docstring); return its manifest.

    Parameters
    ----------
    robots : names of registered robots with meshes (``ur5e`` ships with lrbo)
    hsr : ``"zbuffer"``, ``"katz"`` or ``"both"`` (each viewpoint scanned both ways)
    voxel_m : voxel filter of each partial scan before augmentation, metres (0: none)
    noise : :class:`lrbo_lib.NoiseModel`, default the L215u-like model
    progress : optional callable ``progress(iterable, total=..., desc=...)`` such as
        ``tqdm``; the library itself never prints.
    """
    from ..pointcloud import voxel_down
    from .cell import NoiseModel

    methods = HSR_METHODS if hsr == "both" else (hsr,)
    if any(m not in HSR_METHODS for m in methods):
        raise ValueError(f"hsr must be one of {HSR_METHODS + ('both',)}, got {hsr!r}")
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction}")
    if n_augment < 1:
        raise ValueError(f"n_augment must be >= 1, got {n_augment}")
    noise = noise or NoiseModel()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    dists = np.atleast_1d(np.asarray(distance_m, dtype=np.float64))
    if dists.ndim != 1 or np.any(dists <= 0.1) or np.any(dists > 3.0):
        raise ValueError(f"distance_m must be metres in (0.1, 3.0], got {distance_m!r}")
    views = registration_viewpoints(n_viewpoints, distance_m=float(dists[0]))
    n_train = max(1, min(len(views) - 1, int(round(train_fraction * len(views)))))
    manifest = {"kind": "registration", "simulated": True, "seed": int(seed),
                "robots": {}, "n_viewpoints": len(views), "n_augment": int(n_augment),
                "hsr": list(methods), "distance_m": (float(dists[0]) if len(dists) == 1
                                                     else dists.tolist()),
                "max_translation_m": max_translation_m, "train_fraction": train_fraction,
                "voxel_m": voxel_m, "noise": noise.__dict__, "split_by": "viewpoint",
                "reference_q_rad": REFERENCE_Q_RAD.tolist(), "min_points": min_points}
    for name in robots:
        robot = get_robot(name)
        if not robot.has_meshes:
            raise ValueError(f"robot {name!r} has no meshes; load them with load_robot_yaml()")
        model, normals = reference_cloud(robot, REFERENCE_Q_RAD)
        rdir = out_dir / robot.name
        rdir.mkdir(exist_ok=True)
        np.savez_compressed(rdir / "reference.npz", points_base=model.astype(np.float32),
                            normals_base=normals.astype(np.float32),
                            q_ref_rad=REFERENCE_Q_RAD)
        order = rng.permutation(len(views))
        split_of = {int(v): ("train" if k < n_train else "test") for k, v in enumerate(order)}
        rows = {"train": [], "test": []}
        jobs = [(v, m, d) for v in range(len(views)) for m in methods for d in dists]
        it = progress(jobs, total=len(jobs), desc=f"{robot.name} viewpoints") if progress else jobs
        skipped = 0
        for v, method, dist in it:
            elev, az, T_base_cam = views[v]
            if dist != dists[0]:  # same direction, another distance
                T_base_cam = T_base_cam.copy()
                T_base_cam[:3, 3] = _TARGET_BASE + (dist / dists[0]) * (T_base_cam[:3, 3]
                                                                        - _TARGET_BASE)
            pts = (_scan_zbuffer(robot, T_base_cam, noise, rng) if method == "zbuffer"
                   else _scan_katz(model, T_base_cam, noise, rng))
            if voxel_m:
                pts, _ = voxel_down(pts, voxel_m)
            if len(pts) < min_points:
                skipped += 1
                continue
            T_cam_base = invert_transform(T_base_cam)
            for _ in range(n_augment):
                T_aug = _random_rigid(rng, max_translation_m)
                src = pts @ T_aug[:3, :3].T + T_aug[:3, 3]
                rows[split_of[v]].append((src.astype(np.float32), T_aug @ T_cam_base, v,
                                          elev, az, method, T_aug[:3, 3].copy(), dist))
        counts = {}
        for split, rr in rows.items():
            offsets = np.cumsum([0] + [len(r[0]) for r in rr])
            np.savez_compressed(
                rdir / f"{split}.npz",
                points=np.concatenate([r[0] for r in rr]) if rr else np.zeros((0, 3), np.float32),
                offsets=offsets.astype(np.int64),
                T_src_base=np.array([r[1] for r in rr]).reshape(-1, 4, 4),
                viewpoint=np.array([r[2] for r in rr], dtype=np.int64),
                elevation_deg=np.array([r[3] for r in rr], dtype=np.float64),
                azimuth_deg=np.array([r[4] for r in rr], dtype=np.float64),
                hsr=np.array([r[5] for r in rr], dtype="U8"),
                sensor_origin=np.array([r[6] for r in rr], dtype=np.float64).reshape(-1, 3),
                distance_m=np.array([r[7] for r in rr], dtype=np.float64))
            counts[split] = len(rr)
        manifest["robots"][robot.name] = {"pairs": counts, "skipped_views": skipped,
                                          "reference_points": int(len(model))}
    from ..version import __version__

    manifest["lrbo_version"] = __version__
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


@dataclass
class RegistrationPair:
    """One registration pair: a partial scan and the ground truth that maps the model to it."""

    source_points: np.ndarray  # (N, 3) float64, metres, source frame
    T_src_base: np.ndarray     # (4, 4) float64, base (model) frame -> source frame
    robot: str
    viewpoint: int
    elevation_deg: float
    azimuth_deg: float
    hsr: str
    sensor_origin: np.ndarray  # (3,) camera centre in the source frame (for normal signs)


class RegistrationSplit:
    """The pairs of one split of one robot (sequence of :class:`RegistrationPair`)."""

    def __init__(self, folder: Path, robot: str, split: str):
        f = folder / robot / f"{split}.npz"
        ref = folder / robot / "reference.npz"
        for p in (f, ref):
            if not p.is_file():
                raise FileNotFoundError(f"{p}: missing; generate the dataset with "
                                        "'lrbo dataset registration --out DIR'")
        with np.load(f) as d:
            self._data = {k: d[k] for k in d.files}
        with np.load(ref) as d:
            self.reference_points = d["points_base"].astype(np.float64)
            self.reference_normals = d["normals_base"].astype(np.float64)
        self.robot, self.split = robot, split

    def __len__(self):
        return len(self._data["T_src_base"])

    def __getitem__(self, i) -> RegistrationPair:
        if not -len(self) <= i < len(self):
            raise IndexError(f"pair {i} out of range ({len(self)} pairs)")
        i %= len(self)
        d, o = self._data, self._data["offsets"]
        return RegistrationPair(d["points"][o[i]:o[i + 1]].astype(np.float64),
                                d["T_src_base"][i].astype(np.float64), self.robot,
                                int(d["viewpoint"][i]), float(d["elevation_deg"][i]),
                                float(d["azimuth_deg"][i]), str(d["hsr"][i]),
                                d["sensor_origin"][i].astype(np.float64))

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def load_registration_dataset(folder, split: str = "test", robot: str = "ur5e"):
    """Open one split (``"train"`` or ``"test"``) of a generated registration dataset."""
    folder = Path(folder)
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    man = folder / "manifest.json"
    if not man.is_file():
        raise FileNotFoundError(f"{man}: not a registration dataset folder (no manifest.json)")
    doc = json.loads(man.read_text())
    if doc.get("kind") != "registration":
        raise ValueError(f"{man}: kind is {doc.get('kind')!r}, not 'registration'")
    if robot not in doc.get("robots", {}):
        raise ValueError(f"{folder}: no robot {robot!r} (has {sorted(doc.get('robots', {}))})")
    return RegistrationSplit(folder, robot, split)
