"""Detection scene dataset (SIMULATED): full-frame clouds with the robot-base box label.

Each scene is one 640×480 ray-cast depth frame of the simulated cell
(:mod:`lrbo_lib.simulation`): the UR arm at a joint configuration, a table, clutter, and
for the harder scenes extra distractors. Scene kinds, drawn per scene from the seed:

* ``"cell"`` (default clutter: boxes and cylinders, some of base-like size, sometimes a wall);
* ``"distractors"``: the cell plus 2-4 base-like decoys: a spare robot base housing (base
  link only, no arm), a cable drum (a large cylinder, upright or lying), a base-sized
  cylinder next to the robot;
* ``"paper6"``: the robot at one of six fixed configurations in the style of the paper's
  six-configuration captures;
* ``"empty"``: the cell and decoys with **no robot** (``has_robot = False``, no box): a
  detector must answer "base not found" on these.

Viewpoints are eye-in-hand (a camera on the flange, the arm posed by forward sampling so
the camera looks at the base region) or eye-to-hand (a fixed camera 0.5-1.2 m away),
half each (``paper6`` scenes are eye-to-hand), with the L215u-like noise. Labels per scene: the oriented base box in the
camera frame (:func:`lrbo_lib.boxes.base_box`), the ground-truth ``T_cam_base``, the
joints, the support-plane normal in the camera frame, and a per-pixel label image
(``simulation.LABELS``; 1 = base/shoulder, -1 = no return).

Layout::

    DIR/manifest.json        parameters, seed, split, counts, one record per scene
    DIR/scenes/000123.npz    depth (H, W) uint16 in units of DEPTH_UNIT_M (0 = no return),
                             labels (H, W) int8

The split is 60/40 by scene, seeded. :func:`export_kitti` writes the labels in KITTI's
layout for users who train OpenPCDet themselves.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..boxes import OrientedBox, base_box, kitti_rectification, to_kitti_line
from ..transforms import invert_transform, make_transform

__all__ = ["DEPTH_UNIT_M", "SCENE_KINDS", "PAPER6_Q_RAD", "DetectionScene",
           "generate_detection_dataset", "load_detection_dataset", "export_kitti"]

DEPTH_UNIT_M = 5e-5  # depth images are stored as uint16 in units of 0.05 mm (max 3.27 m)
SCENE_KINDS = ("cell", "distractors", "paper6", "empty")
_KIND_P = (0.35, 0.35, 0.15, 0.15)
#: six configurations in the style of the paper's captures (θ1 varied, arm raised)
PAPER6_Q_RAD = np.radians([[0, -90, 0, -90, 0, 0], [45, -90, 30, -120, -90, 0],
                           [90, -75, 45, -60, 90, 0], [-45, -100, 60, -90, -90, 0],
                           [-90, -60, -30, -90, 0, 0], [135, -110, 80, -150, 90, 0]])


@dataclass
class DetectionScene:
    """One scene. ``points_cam`` (N, 3) m; ``labels`` (N,); ``box`` None without a robot."""

    index: int
    split: str
    kind: str
    mode: str
    has_robot: bool
    points_cam: np.ndarray
    labels: np.ndarray
    box: OrientedBox | None
    T_cam_base: np.ndarray | None
    joints_rad: np.ndarray
    up_cam: np.ndarray
    n_base_points: int
    meta: dict


def _decoys(scene, rng, robot, n):
    """Base-like decoys at 0.3-0.8 m from the robot axis."""
    from .cell import cylinder_mesh

    for _ in range(n):
        r = rng.uniform(0.3, 0.8)
        phi = rng.uniform(0, 2 * np.pi)
        xy = np.array([r * np.cos(phi), r * np.sin(phi)])
        what = rng.choice(["spare_base", "drum", "cylinder"])
        if what == "spare_base":
            yaw = rng.uniform(0, 2 * np.pi)
            T = make_transform([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                                [0, 0, 1]], [*xy, 0.0])
            for part in robot.posed_meshes(np.zeros(6), links=["base"]):
                V = part.vertices_base @ T[:3, :3].T + T[:3, 3]
                scene.add(V, part.faces, 4, part.is_black, "spare_base")
        elif what == "drum":
            rad, h = rng.uniform(0.1, 0.22), rng.uniform(0.1, 0.3)
            if rng.random() < 0.5:
                scene.add(*cylinder_mesh(rad, h, make_transform(t=[*xy, h / 2])), 4,
                          black=rng.random() < 0.3, name="drum")
            else:  # lying on its side
                yaw = rng.uniform(0, 2 * np.pi)
                Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                               [0, 0, 1]])
                Rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
                scene.add(*cylinder_mesh(rad, h, make_transform(Rz @ Rx, [*xy, rad])), 4,
                          black=rng.random() < 0.3, name="drum")
        else:
            rad, h = rng.uniform(0.06, 0.09), rng.uniform(0.08, 0.3)
            scene.add(*cylinder_mesh(rad, h, make_transform(t=[*xy, h / 2])), 4,
                      black=rng.random() < 0.3, name="cylinder")


def _eye_in_hand_forward(robot, rng, T_flange_cam, max_tries=20000):
    """Arm pose whose flange camera looks at the base region (forward rejection sampling)."""
    from .poses import arm_clear, random_arm_q

    target = np.array([0.0, 0.0, 0.12])
    for _ in range(max_tries):
        q = random_arm_q(rng)
        T = robot.fk(q) @ T_flange_cam
        v = invert_transform(T)[:3, :3] @ target + invert_transform(T)[:3, 3]
        if not 0.35 < v[2] < 1.0:
            continue
        if abs(v[0] / v[2]) > 0.6 or abs(v[1] / v[2]) > 0.38:  # within ~62° x 41° of the axis
            continue
        if arm_clear(robot, q):
            return q, T
    raise RuntimeError("no eye-in-hand pose looking at the base found")


def _render_scene(robot, rng, kind, mode, tries=40):
    from .cell import (
        LABELS,
        Scene,
        build_scene,
        near_mask,
        random_flange_camera_mount,
        render,
        sample_eye_to_hand,
    )

    for _ in range(tries):
        if mode == "eye-in-hand":
            q, T_base_cam = _eye_in_hand_forward(robot, rng, random_flange_camera_mount(rng))
        else:
            q, T_base_cam = sample_eye_to_hand(robot, rng)
        if kind == "paper6":  # a fixed camera watching the arm at one of six poses
            q = PAPER6_Q_RAD[rng.integers(0, 6)].copy()
        full = build_scene(robot, q, rng, clutter=True)
        if kind in ("distractors", "empty"):
            _decoys(full, rng, robot, int(rng.integers(2, 5)))
        scene = full
        if kind == "empty":
            keep = [i for i, lab in enumerate(full.labels) if lab not in (1, 2, 3)]
            scene = Scene()
            for i in keep:
                scene.add(full.vertices[i], full.faces[i], full.labels[i], full.black[i],
                          full.names[i])
        too_close = np.mean(near_mask(scene, T_base_cam, None))
        if too_close > 0.03:
            continue
        scan = render(scene, T_base_cam, None, None, rng)
        n_base = int(np.sum(scan.labels == LABELS["base"]))
        if len(scan.points_cam) < 5000:
            continue
        if kind != "empty" and n_base < 50:
            continue
        return q, T_base_cam, scan, n_base, [n for n in scene.names if n]
    raise RuntimeError(f"no usable {kind} {mode} viewpoint in {tries} tries")


def _make_scene(job):
    """Render and write scene ``i``; return its manifest record (a pool worker's task)."""
    from ..robots import get_robot

    robot_name, seed, i, train, kinds, p, out = job
    model = get_robot(robot_name)
    out = Path(out)
    rng = np.random.default_rng([seed, 0, i])
    kind = str(rng.choice(list(kinds), p=np.asarray(p)))
    mode = "eye-in-hand" if i % 2 == 0 and kind != "paper6" else "eye-to-hand"
    try:
        q, T_base_cam, scan, n_base, names = _render_scene(model, rng, kind, mode)
    except RuntimeError:  # a rare unusable draw (e.g. a fixed pose hiding the base)
        kind = "cell"
        q, T_base_cam, scan, n_base, names = _render_scene(model, rng, kind, mode)
    T_cam_base = invert_transform(T_base_cam)
    has_robot = kind != "empty"
    labels_img = np.full(scan.depth_m.shape, -1, np.int8)
    labels_img[scan.pixels[:, 0], scan.pixels[:, 1]] = scan.labels
    depth = np.round(scan.depth_m / DEPTH_UNIT_M)
    np.savez_compressed(out / "scenes" / f"{i:06d}.npz",
                        depth=np.clip(depth, 0, 65535).astype(np.uint16), labels=labels_img)
    box = base_box(model, q, T_cam_base) if has_robot else None
    return {"index": i, "split": "train" if train else "test", "kind": kind,
            "mode": mode, "has_robot": has_robot, "joints_rad": q.tolist(),
            "T_cam_base": T_cam_base.tolist(), "up_cam": T_cam_base[:3, 2].tolist(),
            "box": box.to_dict() if box else None, "n_points": int(len(scan.labels)),
            "n_base_points": n_base, "objects": names}


def generate_detection_dataset(out_dir, n_scenes: int = 1170, *, robot: str = "ur5e",
                               train_fraction: float = 0.6, seed: int = 0,
                               kinds=SCENE_KINDS, progress=None, workers: int = 1) -> dict:
    """Write a detection scene dataset (see the module docstring); return its manifest.

    ``progress``: optional callable like ``tqdm``; the library never prints.
    ``workers`` > 1 renders scenes in that many processes; every scene has its own seed,
    so the files do not depend on ``workers``.
    """
    from ..robots import get_robot
    from .cell import CameraModel, NoiseModel

    if n_scenes < 2:
        raise ValueError(f"n_scenes must be >= 2, got {n_scenes}")
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction}")
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    bad = [k for k in kinds if k not in SCENE_KINDS]
    if bad or not kinds:
        raise ValueError(f"kinds must be a non-empty subset of {SCENE_KINDS}, got {kinds!r}")
    model = get_robot(robot)
    if not model.has_meshes:
        raise ValueError(f"robot {robot!r} has no meshes; load them with load_robot_yaml()")
    out = Path(out_dir)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    p = np.array([_KIND_P[SCENE_KINDS.index(k)] for k in kinds])
    split_rng = np.random.default_rng([seed, 1])
    n_train = max(1, min(n_scenes - 1, int(round(train_fraction * n_scenes))))
    is_train = np.zeros(n_scenes, bool)
    is_train[split_rng.permutation(n_scenes)[:n_train]] = True
    jobs = [(model.name, int(seed), i, bool(is_train[i]), tuple(kinds), tuple(p / p.sum()),
             str(out)) for i in range(n_scenes)]
    if workers > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers)
        it = pool.imap(_make_scene, jobs, chunksize=4)  # ordered: identical to workers=1
    else:
        pool, it = None, map(_make_scene, jobs)
    it = progress(it, total=n_scenes, desc="detection scenes") if progress else it
    try:
        records = list(it)
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    cam = CameraModel()
    manifest = {"kind": "detection", "simulated": True, "seed": int(seed), "robot": model.name,
                "n_scenes": n_scenes, "train_fraction": train_fraction, "kinds": list(kinds),
                "depth_unit_m": DEPTH_UNIT_M, "camera": cam.__dict__,
                "noise": NoiseModel().__dict__,
                "box_definition": "base + shoulder meshes, tightest box in the base frame "
                                  "yawed by theta1; z = base axis (lrbo_lib.boxes)",
                "counts": {s: int(sum(r["split"] == s for r in records)) for s in ("train", "test")},
                "scenes": records}
    from ..version import __version__

    manifest["lrbo_version"] = __version__
    (out / "manifest.json").write_text(json.dumps(manifest))
    return manifest


class DetectionSplit:
    """The scenes of one split (sequence of :class:`DetectionScene`)."""

    def __init__(self, folder: Path, doc: dict, split: str | None):
        from .cell import CameraModel

        self.folder, self.doc = folder, doc
        self.records = [r for r in doc["scenes"] if split is None or r["split"] == split]
        self.split = split
        cam = doc["camera"]
        self._rays = CameraModel(**cam).ray_directions_cam()

    def __len__(self):
        return len(self.records)

    def __getitem__(self, i) -> DetectionScene:
        r = self.records[i]
        f = self.folder / "scenes" / f"{r['index']:06d}.npz"
        if not f.is_file():
            raise FileNotFoundError(f"{f}: missing scene file; regenerate the dataset")
        with np.load(f) as d:
            depth = d["depth"].astype(np.float64) * self.doc["depth_unit_m"]
            lab = d["labels"]
        rows, cols = np.nonzero(depth > 0)
        pts = self._rays[rows, cols] * depth[rows, cols, None]
        box = OrientedBox.from_dict(r["box"]) if r["box"] else None
        return DetectionScene(r["index"], r["split"], r["kind"], r["mode"], r["has_robot"], pts,
                              lab[rows, cols].astype(np.int8), box,
                              np.asarray(r["T_cam_base"]) if r["has_robot"] else None,
                              np.asarray(r["joints_rad"]), np.asarray(r["up_cam"]),
                              int(r["n_base_points"]),
                              {"objects": r["objects"], "n_points": r["n_points"]})

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def load_detection_dataset(folder, split: str | None = "test") -> DetectionSplit:
    """Open one split (``"train"``, ``"test"`` or None for all) of a detection dataset."""
    folder = Path(folder)
    if split not in ("train", "test", None):
        raise ValueError(f"split must be 'train', 'test' or None, got {split!r}")
    man = folder / "manifest.json"
    if not man.is_file():
        raise FileNotFoundError(f"{man}: not a detection dataset folder (no manifest.json); "
                                "generate one with 'lrbo dataset detection --out DIR'")
    doc = json.loads(man.read_text())
    if doc.get("kind") != "detection":
        raise ValueError(f"{man}: kind is {doc.get('kind')!r}, not 'detection'")
    return DetectionSplit(folder, doc, split)


def export_kitti(data_dir, out_dir, progress=None) -> dict:
    """Write a detection dataset in KITTI's object layout (for OpenPCDet and similar).

    ``out_dir/training/{velodyne,label_2,calib,image_2}`` and ``ImageSets/{train,val}.txt``:

    * ``velodyne/NNNNNN.bin``: float32 (x, y, z, 1.0) in a levelled "LiDAR" frame
      (x forward, y left, z up = the support-plane normal), as KITTI's loaders expect;
    * ``calib/NNNNNN.txt``: ``P2`` the camera intrinsics, ``R0_rect`` the levelling of the
      camera frame (:func:`lrbo_lib.boxes.kitti_rectification`), ``Tr_velo_to_cam`` the
      LiDAR frame into the (unrectified) camera frame;
    * ``label_2/NNNNNN.txt``: one ``RobotBase`` line in the rectified frame (empty for
      robot-free scenes; exact, because the box is upright in that frame);
    * ``image_2/NNNNNN.png``: the depth image (8-bit, for loaders that read image sizes).

    Returns counts. Units stay metres.
    """
    import matplotlib.image

    data = load_detection_dataset(data_dir, None)
    out = Path(out_dir)
    sub = {k: out / "training" / k for k in ("velodyne", "label_2", "calib", "image_2")}
    for d in sub.values():
        d.mkdir(parents=True, exist_ok=True)
    (out / "ImageSets").mkdir(parents=True, exist_ok=True)
    cam = data.doc["camera"]
    from .cell import CameraModel

    cm = CameraModel(**cam)
    P2 = np.array([[cm.fx, 0, cm.cx, 0], [0, cm.fy, cm.cy, 0], [0, 0, 1, 0]])
    # rectified camera (x right, y down, z forward) -> LiDAR-style (x fwd, y left, z up)
    R_velo_rect = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    ids = {"train": [], "test": []}
    it = range(len(data))
    it = progress(it, total=len(data), desc="KITTI export") if progress else it
    n_boxes = 0
    for k in it:
        s = data[k]
        name = f"{s.index:06d}"
        R_rect = kitti_rectification(s.up_cam)
        R_velo_cam = R_velo_rect @ R_rect
        pts = s.points_cam @ R_velo_cam.T
        np.hstack([pts, np.ones((len(pts), 1))]).astype(np.float32).tofile(
            sub["velodyne"] / f"{name}.bin")
        Tr = R_velo_cam.T  # LiDAR -> camera (rotation only, same origin)
        fmt = lambda M: " ".join(f"{v:.9e}" for v in np.asarray(M).ravel())  # noqa: E731
        (sub["calib"] / f"{name}.txt").write_text(
            "\n".join([f"P0: {fmt(P2)}", f"P1: {fmt(P2)}", f"P2: {fmt(P2)}", f"P3: {fmt(P2)}",
                       f"R0_rect: {fmt(R_rect)}", f"Tr_velo_to_cam: {fmt(np.hstack([Tr, np.zeros((3, 1))]))}",
                       f"Tr_imu_to_velo: {fmt(np.hstack([np.eye(3), np.zeros((3, 1))]))}"]) + "\n")
        line = to_kitti_line(s.box, R_rect) + "\n" if s.box is not None else ""
        n_boxes += bool(line)
        (sub["label_2"] / f"{name}.txt").write_text(line)
        img = np.zeros((cm.height, cm.width))
        u = np.round(cm.fx * s.points_cam[:, 0] / s.points_cam[:, 2] + cm.cx).astype(int)
        v = np.round(cm.fy * s.points_cam[:, 1] / s.points_cam[:, 2] + cm.cy).astype(int)
        ok = (u >= 0) & (u < cm.width) & (v >= 0) & (v < cm.height)
        img[v[ok], u[ok]] = s.points_cam[ok, 2]
        matplotlib.image.imsave(sub["image_2"] / f"{name}.png", img, cmap="gray",
                                vmin=0.0, vmax=cm.max_range_m)
        ids["train" if s.split == "train" else "test"].append(name)
    (out / "ImageSets" / "train.txt").write_text("\n".join(ids["train"]) + "\n")
    (out / "ImageSets" / "val.txt").write_text("\n".join(ids["test"]) + "\n")
    return {"scenes": len(data), "boxes": n_boxes, "train": len(ids["train"]),
            "val": len(ids["test"])}
