"""The simulated cell: a UR robot on a table with clutter, seen by a ray-cast depth camera.

Everything is seeded and deterministic. All results produced with this module are
**simulated** and are labelled so wherever they are reported.

Camera
------
A pinhole with a LIPSedge L215u-like field of view: 640x480 pixels, 74 x 50 degrees,
valid range 0.3-1.5 m. Camera frame is OpenCV-style: x right, y down, z forward.
Depth is ray-cast with Open3D's ``RaycastingScene``, so hidden surfaces are hidden.

Noise model (:class:`NoiseModel`, defaults = "L215u-like")
---------------------------------------------------------
1. **Random depth noise** on the depth z of each pixel (the point moves along its
   viewing ray, since points are rebuilt as ray direction x z), Gaussian with
   ``sigma(z) = sigma_mm_at_0p5 * (z / 0.5 m)^2`` (1.0 mm at 0.5 m, 4 mm at 1 m).
2. **Spatially correlated noise**: a smooth random field (Gaussian on a coarse
   ``correlated_grid`` upsampled bilinearly over the image), also scaled with z^2;
   ``correlated_sigma_mm`` at 0.5 m. It mimics the low-frequency wobble of
   structured-light depth maps: drawn afresh for every shot, or, with
   ``correlated_seed``, the same in every shot (a static error that fusing does not
   average).
3. **Flying pixels**: at depth discontinuities larger than ``edge_jump_m`` a pixel
   is, with probability ``flying_pixel_prob``, moved to a random depth between the
   foreground and background surfaces.
4. **Dropouts**: every pixel is lost with probability ``dropout_prob``; pixels on
   black materials (the UR base body and shoulder cap) additionally with
   ``dropout_black_prob`` plus more at oblique incidence; all surfaces viewed at
   grazing angles (``|cos(incidence)| < grazing_cos``) are lost.
5. **Systematic error** (off by default): ``z' = depth_scale * z + depth_offset_m``.

Viewpoints
----------
Eye-to-hand: a fixed camera 0.5-1.2 m from the base frame origin, 10-60 degrees above
the table, looking at the lower robot. Eye-in-hand: a camera on the flange (a random
plausible ``T_flange_cam``) with joint vectors from IK that put it 0.45-0.8 m from the
base, with the arm not hiding the lens. :func:`base_visible_fraction` reports how much
of the base is hidden by the arm or clutter (stored in ``capture.meta``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..pointcloud import MeshRaycaster
from ..robots import RobotModel, get_robot
from ..transforms import make_transform
from .poses import (
    look_at,
    random_clear_arm_q,
    random_flange_camera_mount,
    sample_eye_in_hand,
    sample_eye_to_hand,
    solve_ik,
    view_around_base,
)

__all__ = [
    "CameraModel",
    "NoiseModel",
    "Scene",
    "Scan",
    "SimulatedCapture",
    "LABELS",
    "MOUNTS",
    "build_scene",
    "render",
    "base_visible_fraction",
    "look_at",
    "solve_ik",
    "sample_eye_to_hand",
    "sample_eye_in_hand",
    "simulate_capture",
]

#: what the robot stands on in the simulated cell (:func:`build_scene`)
MOUNTS = ("table", "pedestal")
PEDESTAL_SIZE_M = 0.30
PEDESTAL_HEIGHT_M = 0.8

#: Per-point semantic labels written by the simulator.
LABELS = {"table": 0, "base": 1, "upper_arm": 2, "arm": 3, "clutter": 4, "wall": 5}
_LINK_LABEL = {"base": 1, "shoulder_link": 1, "upper_arm_link": 2}


@dataclass(frozen=True)
class CameraModel:
    """Pinhole depth camera. Angles in degrees (edge units), ranges in metres."""

    width: int = 640
    height: int = 480
    hfov_deg: float = 74.0
    vfov_deg: float = 50.0
    min_range_m: float = 0.3
    max_range_m: float = 1.5

    @property
    def fx(self) -> float:
        return (self.width / 2) / np.tan(np.radians(self.hfov_deg) / 2)

    @property
    def fy(self) -> float:
        return (self.height / 2) / np.tan(np.radians(self.vfov_deg) / 2)

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2

    def ray_directions_cam(self) -> np.ndarray:
        """(H, W, 3) ray directions with z = 1 (so depth scales them to points)."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy,
                         np.ones_like(u, dtype=float)], axis=-1)


@dataclass(frozen=True)
class NoiseModel:
    """Depth noise parameters; see the module docstring. ``NoiseModel.ideal()`` is noise-free."""

    sigma_mm_at_0p5: float = 1.0
    correlated_sigma_mm: float = 0.3
    correlated_grid: tuple = (12, 16)
    flying_pixel_prob: float = 0.3
    edge_jump_m: float = 0.02
    dropout_prob: float = 0.01
    dropout_black_prob: float = 0.3
    grazing_cos: float = 0.12
    depth_scale: float = 1.0
    depth_offset_m: float = 0.0
    #: None: a fresh correlated field (2) in every shot; a seed: the same field in every
    #: shot, as a real camera's static low-frequency error (fused shots do not average it)
    correlated_seed: int | None = None

    @classmethod
    def ideal(cls) -> "NoiseModel":
        return cls(0.0, 0.0, (12, 16), 0.0, 0.02, 0.0, 0.0, 0.0, 1.0, 0.0)

    def scaled(self, factor: float) -> "NoiseModel":
        """Same model with the random depth noise (1 and 2) multiplied by ``factor``."""
        from dataclasses import replace

        return replace(self, sigma_mm_at_0p5=self.sigma_mm_at_0p5 * factor,
                       correlated_sigma_mm=self.correlated_sigma_mm * factor)


@dataclass
class Scene:
    """Triangle meshes in the base frame, each with a semantic label and a black flag."""

    vertices: list = field(default_factory=list)   # (V, 3) float64, base frame
    faces: list = field(default_factory=list)      # (F, 3) int
    labels: list = field(default_factory=list)     # int, see LABELS
    black: list = field(default_factory=list)      # bool
    names: list = field(default_factory=list)

    def add(self, vertices, faces, label, black=False, name=""):
        self.vertices.append(np.asarray(vertices, dtype=np.float64))
        self.faces.append(np.asarray(faces, dtype=np.int64))
        self.labels.append(int(label))
        self.black.append(bool(black))
        self.names.append(name)


@dataclass
class Scan:
    """A rendered depth scan.

    points_cam : (N, 3) float64, metres, camera frame
    labels : (N,) int8, see ``LABELS``
    pixels : (N, 2) int, (row, col) of each point
    depth_m : (H, W) float64, 0 where invalid
    """

    points_cam: np.ndarray
    labels: np.ndarray
    pixels: np.ndarray
    depth_m: np.ndarray


def _box(extents, T):
    import trimesh

    m = trimesh.creation.box(extents=extents, transform=T)
    return m.vertices, m.faces


def cylinder_mesh(radius, height, T):
    import trimesh

    m = trimesh.creation.cylinder(radius=radius, height=height, sections=48, transform=T)
    return m.vertices, m.faces


def build_scene(robot: RobotModel, q, rng: np.random.Generator, *, clutter: bool = True,
                wall: bool | None = None, n_clutter: int | None = None,
                mount: str = "table", cable_rng: np.random.Generator | None = None) -> Scene:
    """Robot at joints ``q`` on its mounting surface (top at z = 0), plus random clutter.

    ``mount`` (:data:`MOUNTS`): ``"table"``, a 1.8 x 1.4 m table; ``"pedestal"``, a
    :data:`PEDESTAL_SIZE_M` square column whose top is the only surface at z = 0, the
    floor :data:`PEDESTAL_HEIGHT_M` below (the clutter stands on the floor).
    Clutter is boxes and cylinders (some of base-like size, r <= 9 cm) whose footprint
    stays at least 0.2 m from the base axis; ``wall`` adds a vertical wall (None: with probability 0.3).
    ``cable_rng`` adds a tool cable along the upper arm and forearm
    (:func:`lrbo_lib.sim.arm_nuisance.arm_cable_mesh`, drawn from that generator).
    """
    if mount not in MOUNTS:
        raise ValueError(f"mount must be one of {MOUNTS}, got {mount!r}")
    scene = Scene()
    for part in robot.posed_meshes(q):
        scene.add(part.vertices_base, part.faces, _LINK_LABEL.get(part.link, 3),
                  part.is_black, part.link)
    if cable_rng is not None:
        from .arm_nuisance import arm_cable_mesh

        black = cable_rng.random() < 0.5
        scene.add(*arm_cable_mesh(robot, q, cable_rng), 4, black=black, name="cable")
    cx, cy = rng.uniform(-0.2, 0.2, size=2)  # drawn for either mount: the same stream after
    floor_z = 0.0
    if mount == "table":
        scene.add(*_box([1.8, 1.4, 0.05], make_transform(t=[cx, cy, -0.025])), 0, name="table")
    else:
        ph, a = PEDESTAL_HEIGHT_M, PEDESTAL_SIZE_M
        scene.add(*_box([a, a, ph], make_transform(t=[0.0, 0.0, -ph / 2])), 0, name="pedestal")
        scene.add(*_box([4.0, 4.0, 0.05], make_transform(t=[0.0, 0.0, -ph - 0.025])), 0,
                  name="floor")
        floor_z = -ph
    if clutter:
        n = int(rng.integers(3, 9)) if n_clutter is None else n_clutter
        for _ in range(n):
            half = rng.uniform(0.02, 0.15)  # footprint half-size
            r = rng.uniform(0.2 + 1.42 * half, 0.8)
            phi = rng.uniform(0, 2 * np.pi)
            xy = [r * np.cos(phi), r * np.sin(phi)]
            yaw = rng.uniform(0, 2 * np.pi)
            Rz = make_transform([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                                 [0, 0, 1]])
            if rng.random() < 0.5:
                ext = np.array([2 * half, rng.uniform(0.04, 2 * half), rng.uniform(0.03, 0.3)])
                T = make_transform(t=[*xy, floor_z + ext[2] / 2]) @ Rz
                scene.add(*_box(ext, T), 4, black=rng.random() < 0.2, name="box")
            else:
                rad = min(half, 0.09) if rng.random() < 0.5 else half
                h = rng.uniform(0.05, 0.4)
                scene.add(*cylinder_mesh(rad, h, make_transform(t=[*xy, floor_z + h / 2])), 4,
                          black=rng.random() < 0.3, name="cylinder")
    if wall if wall is not None else rng.random() < 0.3:
        d = rng.uniform(0.7, 1.1)
        phi = rng.uniform(0, 2 * np.pi)
        T = make_transform([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0],
                            [0, 0, 1]], [d * np.cos(phi), d * np.sin(phi), 0.7 + floor_z / 2])
        scene.add(*_box([0.05, 3.0, 1.6 - floor_z], T), 5, name="wall")
    return scene


def _raycast(scene: Scene, T_base_cam, camera: CameraModel):
    rs = MeshRaycaster(zip(scene.vertices, scene.faces))
    dirs_cam = camera.ray_directions_cam().reshape(-1, 3)
    R, t = T_base_cam[:3, :3], T_base_cam[:3, 3]
    dirs_base = dirs_cam @ R.T
    norm = np.linalg.norm(dirs_base, axis=1, keepdims=True)
    t_hit, normals, gid = rs.cast_rays(np.broadcast_to(t, dirs_base.shape), dirs_base / norm)
    hit = np.isfinite(t_hit)
    depth = np.where(hit, t_hit / norm[:, 0], 0.0)  # z in the camera frame
    cos_inc = np.abs(np.einsum("ij,ij->i", normals, dirs_base / norm))
    shape = (camera.height, camera.width)
    gid = np.where(hit, gid, -1)
    return depth.reshape(shape), gid.reshape(shape), cos_inc.reshape(shape)


def base_visible_fraction(scene: Scene, T_base_cam, camera: CameraModel | None = None) -> float:
    """Share of the base's (base + shoulder) image footprint that no other object hides.

    Two noise-free ray casts: the whole scene, and the base alone. Pixels outside the
    camera's range are ignored. 1.0 = nothing in front of the base; 0.0 = fully hidden
    (or out of view).
    """
    camera = camera or CameraModel()
    T_base_cam = np.asarray(T_base_cam, dtype=np.float64)
    base = LABELS["base"]
    keep = [i for i, lab in enumerate(scene.labels) if lab == base]
    alone = Scene([scene.vertices[i] for i in keep], [scene.faces[i] for i in keep],
                  [base] * len(keep), [scene.black[i] for i in keep],
                  [scene.names[i] for i in keep])
    labels_geom = np.array(scene.labels + [-1])

    def footprint(sc, labs):
        depth, gid, _ = _raycast(sc, T_base_cam, camera)
        in_range = (depth >= camera.min_range_m) & (depth <= camera.max_range_m)
        return in_range & (labs[gid] == base)

    total = footprint(alone, np.array(alone.labels + [-1])).sum()
    if total == 0:
        return 0.0
    return float(footprint(scene, labels_geom).sum() / total)


def _smooth_field(rng, grid, shape):
    from scipy.ndimage import zoom

    coarse = rng.normal(size=grid)
    f = zoom(coarse, (shape[0] / grid[0], shape[1] / grid[1]), order=1)
    return f[: shape[0], : shape[1]]


def render(scene: Scene, T_base_cam, camera: CameraModel | None = None,
           noise: NoiseModel | None = None, rng: np.random.Generator | None = None) -> Scan:
    """Ray-cast ``scene`` from a camera at ``T_base_cam`` and apply the noise model."""
    camera = camera or CameraModel()
    noise = noise or NoiseModel()
    rng = rng if rng is not None else np.random.default_rng(0)
    T_base_cam = np.asarray(T_base_cam, dtype=np.float64)
    depth, gid, cos_inc = _raycast(scene, T_base_cam, camera)
    labels_geom = np.array(scene.labels + [-1])
    black_geom = np.array(scene.black + [False])
    label = labels_geom[gid]
    black = black_geom[gid]
    valid = gid >= 0
    z = depth.copy()
    # 3. flying pixels at depth discontinuities (computed on the clean depth)
    if noise.flying_pixel_prob > 0:
        zz = np.where(valid, z, np.nan)
        pad = np.pad(zz, 1, mode="edge")
        neigh = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
        zmax = np.fmax(np.fmax.reduce(neigh, axis=0), zz)
        zmin = np.fmin(np.fmin.reduce(neigh, axis=0), zz)
        with np.errstate(invalid="ignore"):
            edge = valid & ((zmax - zmin) > noise.edge_jump_m)
        fly = edge & (rng.random(z.shape) < noise.flying_pixel_prob)
        z = np.where(fly, zmin + rng.random(z.shape) * (zmax - zmin), z)
    # 1-2. random and correlated depth noise, growing with z^2
    scale = (z / 0.5) ** 2
    if noise.sigma_mm_at_0p5 > 0:
        z = z + 1e-3 * noise.sigma_mm_at_0p5 * scale * rng.normal(size=z.shape)
    if noise.correlated_sigma_mm > 0:
        frng = rng if noise.correlated_seed is None else np.random.default_rng(
            noise.correlated_seed)
        z = z + 1e-3 * noise.correlated_sigma_mm * scale * _smooth_field(
            frng, noise.correlated_grid, z.shape)
    # 5. systematic error
    z = noise.depth_scale * z + noise.depth_offset_m
    # 4. dropouts
    p_drop = np.full(z.shape, noise.dropout_prob)
    p_drop = np.where(black, p_drop + noise.dropout_black_prob * (1.5 - cos_inc), p_drop)
    keep = valid & (rng.random(z.shape) >= p_drop) & (cos_inc >= noise.grazing_cos)
    keep &= (z >= camera.min_range_m) & (z <= camera.max_range_m)
    rows, cols = np.nonzero(keep)
    dirs = camera.ray_directions_cam()[rows, cols]
    pts = dirs * z[rows, cols, None]
    depth_out = np.where(keep, z, 0.0)
    return Scan(pts, label[rows, cols].astype(np.int8), np.stack([rows, cols], 1), depth_out)


def near_mask(scene, T_base_cam, camera):
    depth, gid, _ = _raycast(scene, T_base_cam, camera or CameraModel())
    return (gid >= 0) & (depth < (camera or CameraModel()).min_range_m)


def _visible_base_points(scan: Scan) -> int:
    return int(np.sum(scan.labels == LABELS["base"]))


@dataclass
class SimulatedCapture:
    """A simulated capture plus what only the simulator knows (labels, scene, truth)."""

    capture: object  # lrbo_lib.capture.Capture
    scan: Scan
    scene: Scene
    T_base_cam: np.ndarray


def simulate_capture(robot: str | RobotModel = "ur5e", mode: str = "eye-to-hand",
                     seed: int = 0, *,
                     noise: NoiseModel | None = None, camera: CameraModel | None = None,
                     clutter: bool = True, min_base_points: int = 1500,
                     max_tries: int = 30, rig_seed: int | None = None,
                     mount: str = "table", cable: bool = False) -> SimulatedCapture:
    """Simulate one seeded capture in which the base is visible.

    Viewpoints are re-drawn (deterministically, from the same seed) until at least
    ``min_base_points`` base/shoulder points survive occlusion and dropouts, and less
    than 3% of the image is blocked by geometry closer than the minimum range (the
    robot's own arm in front of the lens).

    ``rig_seed`` fixes the camera rig across captures so that several captures can be
    combined: the same ``T_flange_cam`` (eye-in-hand) or the same fixed ``T_base_cam``
    (eye-to-hand) for every ``seed``; the robot pose still varies with ``seed``.
    ``mount``: what the robot stands on (:func:`build_scene`; stored in ``meta`` when not
    the table). ``robot`` may be a :class:`RobotModel` (e.g. with ``mesh_chain_deltas``,
    :mod:`lrbo_lib.sim.arm_nuisance`); the capture names it by ``robot.name``. ``cable``
    straps a tool cable along the upper arm and forearm (drawn from ``[seed, 0xCAB1E]``, so
    the rest of the capture is the same as without it).
    """
    from ..capture import Capture

    if mode not in ("eye-in-hand", "eye-to-hand"):
        raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")
    model = robot if isinstance(robot, RobotModel) else get_robot(robot)
    if not model.has_meshes:
        raise ValueError(f"robot {robot!r} has no meshes to simulate; load them with "
                         "load_robot_yaml()")
    rng = np.random.default_rng(seed)
    rig = np.random.default_rng(rig_seed) if rig_seed is not None else rng
    T_flange_cam = random_flange_camera_mount(rig) if mode == "eye-in-hand" else None
    fixed_cam = (view_around_base(rig, (0.55, 1.2), (10, 60), base_dist_range=(0.5, 1.2))
                 if (mode == "eye-to-hand" and rig_seed is not None) else None)
    for _ in range(max_tries):
        if fixed_cam is not None:
            q = random_clear_arm_q(model, rng)
            T_base_cam = fixed_cam
        elif mode == "eye-to-hand":
            q, T_base_cam = sample_eye_to_hand(model, rng)
        else:
            q, T_base_cam = sample_eye_in_hand(model, rng, T_flange_cam)
        scene = build_scene(model, q, rng, clutter=clutter, mount=mount,
                            cable_rng=np.random.default_rng([seed, 0xCAB1E]) if cable else None)
        scan = render(scene, T_base_cam, camera, noise, rng)
        # a real operator never calibrates with the arm right in front of the lens
        too_close = np.mean((scan.depth_m == 0) & near_mask(scene, T_base_cam, camera))
        if _visible_base_points(scan) >= min_base_points and too_close < 0.03:
            break
    else:
        raise RuntimeError(f"seed {seed}: base not visible after {max_tries} viewpoints")
    from ..transforms import ur_pose_from_transform

    gt = {"T_flange_cam": T_flange_cam} if mode == "eye-in-hand" else {"T_base_cam": T_base_cam}
    cap = Capture(points_cam=scan.points_cam, robot=model.name, mode=mode, joints_rad=q,
                  tcp_pose=ur_pose_from_transform(model.fk(q)), ground_truth=gt,
                  meta={"simulated": True, "seed": int(seed), "rig_seed": rig_seed,
                        "noise": noise.__dict__ if noise else NoiseModel().__dict__,
                        **({"camera": dict(camera.__dict__)} if camera else {}),
                        **({"mount": mount} if mount != "table" else {}),
                        **({"cable": True} if cable else {}),
                        **({"kinematic_deltas": True} if model.mesh_chain_deltas else {}),
                        "base_visible_fraction": round(base_visible_fraction(
                            scene, T_base_cam, camera), 4)})
    return SimulatedCapture(cap, scan, scene, T_base_cam)
