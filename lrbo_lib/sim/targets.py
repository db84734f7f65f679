"""Calibration targets in the simulated cell (SIMULATED): a checkerboard seen by the
camera at each robot pose, for the classical AX = XB pipeline (:mod:`lrbo_lib.handeye`).

Target frame: origin at the board centre, x along the columns of inner corners, y along
the rows, z into the board (away from the side that is seen), as the object points of
``cv2.solvePnP`` on a chessboard lie at z = 0. A camera sees the board when the board's
-z side faces it.

* eye-in-hand: the board lies on the table (``T_base_target`` fixed) and the flange camera
  looks at it from n poses (:func:`sample_eye_in_hand_views`);
* eye-to-hand: the board rides on the flange (``T_flange_target`` fixed) and the fixed
  camera sees it at n flange poses (:func:`sample_eye_to_hand_views`).

Every robot pose is reached by the UR5e's numeric IK (``sim.poses.solve_ik``), so
``T_base_flange`` is the DH forward kinematics of a real joint vector.

Pose noise (:class:`TargetNoise`): what a checkerboard + ``solvePnP`` pose gives at 0.5 m
with a good camera, ``sigma_mm_at_0p5`` = 0.2 mm (RMS length of the translation error)
and ``sigma_deg_at_0p5`` = 0.035° (RMS rotation angle). Depth from apparent size makes
the translation error grow with the square of the distance d, the rotation error
linearly: ``sigma(d) = sigma_at_0p5 · (d / 0.5)^2`` and ``· (d / 0.5)``. The rotation is
perturbed about the board centre. :func:`render_target_image` and
:func:`detect_target_pose` instead render a grey image of the board and run OpenCV's
``findChessboardCorners`` + ``cornerSubPix`` + ``solvePnP`` on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..robots import get_robot
from ..transforms import invert_transform, make_transform, transform_points
from .cell import CameraModel
from .poses import look_at, random_flange_camera_mount, solve_ik

__all__ = ["Checkerboard", "TargetNoise", "TargetSession", "camera_matrix",
           "target_visible", "sample_eye_in_hand_views", "sample_eye_to_hand_views",
           "simulate_target_session", "render_target_image", "detect_target_pose"]


@dataclass(frozen=True)
class Checkerboard:
    """A checkerboard of ``cols`` x ``rows`` inner corners, squares ``square_m`` wide.
    The default (9 x 6 inner corners, 30 mm squares, 0.30 x 0.21 m) has one odd and
    one even count, so its corner order is unambiguous for OpenCV."""

    cols: int = 9
    rows: int = 6
    square_m: float = 0.03

    def corners_target(self) -> np.ndarray:
        """(cols * rows, 3) inner corners in the target frame, OpenCV's row-major order."""
        u, v = np.meshgrid(np.arange(self.cols), np.arange(self.rows))
        x = (u.ravel() - (self.cols - 1) / 2) * self.square_m
        y = (v.ravel() - (self.rows - 1) / 2) * self.square_m
        return np.stack([x, y, np.zeros_like(x)], axis=1)


@dataclass(frozen=True)
class TargetNoise:
    """Target-pose noise at 0.5 m (see the module docstring); ``ideal()`` is noise-free."""

    sigma_mm_at_0p5: float = 0.2
    sigma_deg_at_0p5: float = 0.035

    @classmethod
    def ideal(cls) -> "TargetNoise":
        return cls(0.0, 0.0)

    def perturb(self, T_cam_target, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of ``T_cam_target``: rotation about the board centre, then a
        translation in the camera frame, both scaled with the distance."""
        T = np.asarray(T_cam_target, dtype=np.float64)
        s = float(np.linalg.norm(T[:3, 3])) / 0.5
        dr = rng.normal(size=3) * np.radians(self.sigma_deg_at_0p5) * s / np.sqrt(3)
        dt = rng.normal(size=3) * 1e-3 * self.sigma_mm_at_0p5 * s ** 2 / np.sqrt(3)
        out = T @ make_transform(Rotation.from_rotvec(dr).as_matrix())
        out[:3, 3] += dt
        return out


def camera_matrix(camera: CameraModel) -> np.ndarray:
    """The (3, 3) pinhole matrix K of a simulated camera."""
    return np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0, 0, 1.0]])


def target_visible(T_cam_target, board: Checkerboard, camera: CameraModel, *,
                   max_tilt_deg: float = 60.0, margin_px: float = 15.0) -> bool:
    """Every inner corner in the image (with a margin) and the board facing the camera
    within ``max_tilt_deg``."""
    T = np.asarray(T_cam_target, dtype=np.float64)
    P = transform_points(T, board.corners_target())
    if np.any(P[:, 2] < camera.min_range_m) or np.any(P[:, 2] > camera.max_range_m):
        return False
    u = camera.fx * P[:, 0] / P[:, 2] + camera.cx
    v = camera.fy * P[:, 1] / P[:, 2] + camera.cy
    inside = (u > margin_px) & (u < camera.width - 1 - margin_px) & \
        (v > margin_px) & (v < camera.height - 1 - margin_px)
    view = T[:3, 3] / np.linalg.norm(T[:3, 3])  # from the camera to the board centre
    cos_tilt = float(view @ T[:3, 2])  # the board's z points away from the camera
    return bool(inside.all() and cos_tilt > np.cos(np.radians(max_tilt_deg)))


def _reach(robot, T_base_flange, rng):
    q = solve_ik(robot, T_base_flange, rng, n_starts=4)
    return None if q is None else (q, robot.fk(q))


def sample_eye_in_hand_views(n: int, rng: np.random.Generator, T_flange_cam, T_base_target,
                             *, board: Checkerboard | None = None,
                             camera: CameraModel | None = None, robot="ur5e",
                             distance_m=(0.35, 0.6), max_tilt_deg: float = 35.0,
                             max_tries: int = 400):
    """n reachable joint vectors whose flange camera sees the fixed board.

    The camera sits ``distance_m`` from the board centre, within ``max_tilt_deg`` of the
    board normal, aimed at the board (± 3 cm) with a random roll. Returns
    ``(q_list, T_base_flange_list)``.
    """
    board, camera, robot = board or Checkerboard(), camera or CameraModel(), get_robot(robot)
    T_cam_flange = invert_transform(T_flange_cam)
    centre, normal = T_base_target[:3, 3], -T_base_target[:3, 2]  # the seen side
    qs, Fs = [], []
    for _ in range(max_tries):
        tilt, az = np.radians(rng.uniform(0, max_tilt_deg)), rng.uniform(0, 2 * np.pi)
        d = _unit_around(normal, tilt, az)
        eye = centre + rng.uniform(*distance_m) * d
        aim = transform_points(T_base_target, [[*rng.uniform(-0.03, 0.03, 2), 0.0]])[0]
        up = T_base_target[:3, 1] if abs(d @ T_base_target[:3, 1]) < 0.9 else T_base_target[:3, 0]
        T_base_cam = look_at(eye, aim, up=-up, roll_rad=rng.uniform(-0.6, 0.6))
        if not target_visible(invert_transform(T_base_cam) @ T_base_target, board, camera):
            continue
        hit = _reach(robot, T_base_cam @ T_cam_flange, rng)
        if hit is None or hit[1][2, 3] < 0.05:
            continue
        qs.append(hit[0])
        Fs.append(hit[1])
        if len(Fs) == n:
            return qs, Fs
    raise RuntimeError(f"only {len(Fs)} of {n} reachable eye-in-hand views of the target "
                       f"in {max_tries} tries")


def sample_eye_to_hand_views(n: int, rng: np.random.Generator, T_base_cam, T_flange_target,
                             *, board: Checkerboard | None = None,
                             camera: CameraModel | None = None, robot="ur5e",
                             distance_m=(0.45, 0.8), max_tilt_deg: float = 35.0,
                             max_tries: int = 400):
    """n reachable joint vectors that show the flange-mounted board to the fixed camera:
    the board centre within the view cone ``distance_m`` from the camera, its seen side
    turned to the camera within ``max_tilt_deg``. Returns ``(q_list, T_base_flange_list)``."""
    board, camera, robot = board or Checkerboard(), camera or CameraModel(), get_robot(robot)
    T_target_flange = invert_transform(T_flange_target)
    qs, Fs = [], []
    for _ in range(max_tries):
        dir_cam = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.15, 0.15), 1.0])
        p_cam = rng.uniform(*distance_m) * dir_cam / np.linalg.norm(dir_cam)
        # board z points away from the camera: along the view ray, tilted and rolled
        tilt, az = np.radians(rng.uniform(0, max_tilt_deg)), rng.uniform(0, 2 * np.pi)
        z = _unit_around(p_cam / np.linalg.norm(p_cam), tilt, az)
        R = look_at(np.zeros(3), z, up=(0.0, -1.0, 0.0), roll_rad=rng.uniform(-np.pi, np.pi))
        T_cam_target = make_transform(R[:3, :3], p_cam)
        if not target_visible(T_cam_target, board, camera):
            continue
        hit = _reach(robot, T_base_cam @ T_cam_target @ T_target_flange, rng)
        if hit is None or hit[1][2, 3] < 0.1:
            continue
        qs.append(hit[0])
        Fs.append(hit[1])
        if len(Fs) == n:
            return qs, Fs
    raise RuntimeError(f"only {len(Fs)} of {n} reachable eye-to-hand views of the target "
                       f"in {max_tries} tries")


def _unit_around(axis, tilt, az):
    """A unit vector ``tilt`` rad away from ``axis``, at azimuth ``az`` about it."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return np.cos(tilt) * axis + np.sin(tilt) * (np.cos(az) * e1 + np.sin(az) * e2)


@dataclass
class TargetSession:
    """One SIMULATED target calibration session.

    ``T_base_flange_list`` (FK of ``joints``) and ``T_cam_target_list`` (noisy) are the
    inputs of ``solve_ax_xb``; ``X`` is the truth it should return (``T_flange_cam`` or
    ``T_base_cam``), ``T_fixed_target`` the target's fixed pose (``T_base_target``
    eye-in-hand, ``T_flange_target`` eye-to-hand).
    """

    mode: str
    joints: list
    T_base_flange_list: list
    T_cam_target_list: list
    T_cam_target_true: list
    X: np.ndarray
    T_fixed_target: np.ndarray
    board: Checkerboard
    meta: dict = field(default_factory=dict)


def simulate_target_session(mode: str = "eye-in-hand", n: int = 10, seed: int = 0, *,
                            noise: TargetNoise | None = None, board: Checkerboard | None = None,
                            camera: CameraModel | None = None, robot: str = "ur5e",
                            X=None, rig_seed: int | None = None,
                            observe: str = "noise") -> TargetSession:
    """Simulate n robot poses and the target pose the camera measures at each.

    The rig (``T_flange_cam`` or the fixed camera, and where the board is) comes from
    ``rig_seed`` (default: ``seed``), or ``X`` gives the hand-eye transform directly;
    the poses and the noise from ``seed``. Eye-in-hand boards lie on the table 0.35-0.55
    m in front of the robot; eye-to-hand cameras stand 1.0-1.3 m from the base looking
    at the work space above the table, the board 5-8 cm in front of the flange.

    ``observe="noise"`` perturbs the true target poses with ``noise``;
    ``observe="image"`` renders each view and runs OpenCV's detector on it instead
    (views where the board is not found are dropped, and counted in ``meta``).
    """
    if observe not in ("noise", "image"):
        raise ValueError(f"observe must be 'noise' or 'image', got {observe!r}")
    if mode not in ("eye-in-hand", "eye-to-hand"):
        raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    noise = TargetNoise() if noise is None else noise
    board = board or Checkerboard()
    rng = np.random.default_rng(seed)
    rig = np.random.default_rng(seed if rig_seed is None else rig_seed + 7919)
    if mode == "eye-in-hand":
        X = random_flange_camera_mount(rig) if X is None else np.asarray(X, float)
        r, phi = rig.uniform(0.35, 0.55), rig.uniform(-0.8, 0.8)
        yaw = rig.uniform(-np.pi, np.pi)
        # the board on the table, its seen side up: target z points down
        R = Rotation.from_euler("zx", [yaw, np.pi]).as_matrix()
        fixed = make_transform(R, [r * np.cos(phi), r * np.sin(phi), 0.0])
        qs, Fs = sample_eye_in_hand_views(n, rng, X, fixed, board=board, camera=camera,
                                          robot=robot)
        true = [invert_transform(F @ X) @ fixed for F in Fs]
    else:
        if X is None:
            az, dist = rig.uniform(-1.2, 1.2), rig.uniform(1.0, 1.3)
            eye = np.array([dist * np.cos(az), dist * np.sin(az), rig.uniform(0.5, 0.9)])
            X = look_at(eye, [0.45 * np.cos(az), 0.45 * np.sin(az), 0.35],
                        roll_rad=rig.normal(scale=0.1))
        X = np.asarray(X, float)
        # the board 5-8 cm in front of the flange, its seen side facing along flange +z
        fixed = make_transform(Rotation.from_rotvec(rig.normal(scale=0.1, size=3)).as_matrix(),
                               [0.0, 0.0, rig.uniform(0.05, 0.08)])
        fixed[:3, :3] = fixed[:3, :3] @ Rotation.from_euler("x", np.pi).as_matrix()
        qs, Fs = sample_eye_to_hand_views(n, rng, X, fixed, board=board, camera=camera,
                                          robot=robot)
        true = [invert_transform(X) @ F @ fixed for F in Fs]
    if observe == "noise":
        measured = [noise.perturb(T, rng) for T in true]
    else:
        measured = [detect_target_pose(render_target_image(T, board, camera, rng), board,
                                       camera) for T in true]
    keep = [i for i, T in enumerate(measured) if T is not None]
    pick = (lambda seq: [seq[i] for i in keep])
    return TargetSession(mode, pick(qs), pick(Fs), pick(measured), pick(true), X, fixed, board,
                         meta={"simulated": True, "seed": int(seed), "rig_seed": rig_seed,
                               "observe": observe, "not_detected": len(true) - len(keep),
                               "noise": noise.__dict__ if observe == "noise" else None})


# ------------------------------------------------------------------ rendered images
def render_target_image(T_cam_target, board: Checkerboard | None = None,
                        camera: CameraModel | None = None, rng=None, *,
                        px_per_square: int = 40, blur_px: float = 0.8,
                        noise_grey: float = 3.0) -> np.ndarray:
    """A (H, W) uint8 grey image of the board: the board texture warped by the
    homography ``K [r1 r2 t]``, a slight blur and Gaussian grey-level noise."""
    import cv2

    board, camera = board or Checkerboard(), camera or CameraModel()
    rng = rng if rng is not None else np.random.default_rng(0)
    s = px_per_square
    nc, nr = board.cols + 1, board.rows + 1  # squares
    tex = ((np.add.outer(np.arange(nr * s) // s, np.arange(nc * s) // s) % 2) * 255)
    tex = np.pad(tex.astype(np.uint8), s, constant_values=255)  # a white margin
    # texture pixel centres (u, v) -> target metres (x, y): the first inner corner lies
    # on the pixel edge u = v = 2 s - 1/2 (a margin and a square before it)
    m = board.square_m / s
    to_metric = np.array([[m, 0, (0.5 - 2 * s) * m - (board.cols - 1) / 2 * board.square_m],
                          [0, m, (0.5 - 2 * s) * m - (board.rows - 1) / 2 * board.square_m],
                          [0, 0, 1.0]])
    T = np.asarray(T_cam_target, float)
    H = camera_matrix(camera) @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ to_metric
    img = cv2.warpPerspective(tex, H, (camera.width, camera.height), flags=cv2.INTER_AREA,
                              borderValue=110)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur_px)
    img += rng.normal(scale=noise_grey, size=img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def detect_target_pose(image, board: Checkerboard | None = None,
                       camera: CameraModel | None = None):
    """OpenCV's detector on an image: ``T_cam_target`` (4, 4), or None when the board is
    not found. The corners are refined with ``cornerSubPix``; the pose is ``solvePnP``
    (iterative) with no lens distortion."""
    import cv2

    board, camera = board or Checkerboard(), camera or CameraModel()
    found, corners = cv2.findChessboardCorners(image, (board.cols, board.rows))
    if not found:
        return None
    corners = cv2.cornerSubPix(image, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3))
    obj = board.corners_target()
    ok, rvec, tvec = cv2.solvePnP(obj, corners.reshape(-1, 2).astype(np.float64),
                                  camera_matrix(camera), None)
    if not ok:
        return None
    T = make_transform(Rotation.from_rotvec(rvec.ravel()).as_matrix(), tvec.ravel())
    # the detector may list the corners from the other end (the board turned by 180°)
    if T[2, 2] < 0:
        return None
    return T
