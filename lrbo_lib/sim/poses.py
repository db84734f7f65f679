"""Robot and camera poses of the simulated cell (SIMULATED): look-at cameras, numeric IK,
random arm configurations that keep the arm clear of the table, and the eye-to-hand /
eye-in-hand viewpoint samplers. Seeded through an explicit ``rng``."""

from __future__ import annotations

import numpy as np

from ..robots import RobotModel
from ..transforms import invert_transform, make_transform

__all__ = ["look_at", "solve_ik", "view_around_base", "random_arm_q", "arm_clear",
           "random_clear_arm_q", "sample_eye_to_hand", "random_flange_camera_mount",
           "sample_eye_in_hand"]


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll_rad: float = 0.0) -> np.ndarray:
    """T_base_cam of an OpenCV camera (z forward, y down) at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return make_transform(R, eye)


def solve_ik(robot: RobotModel, T_base_flange_target, rng: np.random.Generator, *,
             n_starts: int = 12, q_init=None):
    """Numerical IK on the DH chain. Returns q (6,) or None when no start converges.

    Solutions are kept with the elbow joint in [-pi, pi] and other joints in [-2pi, 2pi].
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    Tt = np.asarray(T_base_flange_target, dtype=np.float64)

    def resid(q):
        T = robot.fk(q)
        dr = Rotation.from_matrix(Tt[:3, :3].T @ T[:3, :3]).as_rotvec()
        return np.concatenate([T[:3, 3] - Tt[:3, 3], 0.2 * dr])

    lo = np.array([-2 * np.pi] * 6)
    hi = -lo
    lo[2], hi[2] = -np.pi, np.pi
    best = None
    for k in range(n_starts):
        q0 = np.asarray(q_init, float) if (k == 0 and q_init is not None) else \
            rng.uniform([-np.pi, -np.pi, -np.pi, -np.pi, -np.pi, -np.pi],
                        [np.pi, 0.0, np.pi, np.pi, np.pi, np.pi])
        sol = least_squares(resid, q0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12, max_nfev=200)
        if np.linalg.norm(sol.fun) < 1e-7:
            q = sol.x
            if best is None or np.abs(q).sum() < np.abs(best).sum():
                best = q
            if k >= 3:
                break
    return best


def random_arm_q(rng):
    """A random joint vector with the arm above the table (eye-to-hand scenes)."""
    return np.array([rng.uniform(-np.pi, np.pi), rng.uniform(-2.4, -0.7),
                     rng.uniform(-2.4, 2.4), rng.uniform(-np.pi, np.pi),
                     rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)])


def arm_clear(robot, q) -> bool:
    """Crude self/table collision check on the DH frame origins."""
    frames = robot.fk_frames(q)
    pts = np.array([F[:3, 3] for F in frames[2:]])
    if np.any(pts[:, 2] < 0.05):
        return False
    radial = np.linalg.norm(pts[:, :2], axis=1)
    return bool(np.all((radial > 0.16) | (pts[:, 2] > 0.75)))


def random_clear_arm_q(robot, rng):
    """:func:`random_arm_q` drawn from ``rng`` until :func:`arm_clear` passes."""
    q = random_arm_q(rng)
    while not arm_clear(robot, q):
        q = random_arm_q(rng)
    return q


def view_around_base(rng, dist_range, elev_range_deg, base_dist_range=None):
    """Camera looking at a point near the base, ``dist_range`` m from it.

    With ``base_dist_range`` the eye is also re-drawn until its distance to the base
    frame origin lies in that range.
    """
    while True:
        dist = rng.uniform(*dist_range)
        elev = np.radians(rng.uniform(*elev_range_deg))
        az = rng.uniform(0, 2 * np.pi)
        target = np.array([0.0, 0.0, 0.2]) + rng.normal(scale=[0.05, 0.05, 0.04])
        eye = target + dist * np.array([np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az),
                                        np.sin(elev)])
        roll = rng.normal(scale=0.15)
        if base_dist_range is None or (
                base_dist_range[0] <= np.linalg.norm(eye) <= base_dist_range[1]):
            return look_at(eye, target, roll_rad=roll)


def sample_eye_to_hand(robot: RobotModel, rng: np.random.Generator):
    """Joint vector and fixed camera pose T_base_cam, the camera 0.5-1.2 m from the base origin."""
    while True:
        q = random_arm_q(rng)
        if arm_clear(robot, q):
            break
    return q, view_around_base(rng, (0.55, 1.2), (10, 60), base_dist_range=(0.5, 1.2))


def random_flange_camera_mount(rng: np.random.Generator) -> np.ndarray:
    """A plausible T_flange_cam: 4-9 cm off the flange axis, looking roughly along +z_flange."""
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(rng.normal(scale=0.12, size=3)).as_matrix()
    t = [rng.uniform(-0.03, 0.03), rng.uniform(0.04, 0.09), rng.uniform(0.02, 0.06)]
    return make_transform(R, t)


def sample_eye_in_hand(robot: RobotModel, rng: np.random.Generator, T_flange_cam,
                       max_tries: int = 200):
    """Joint vector whose flange camera looks at the base; (q, T_base_cam) or raises."""
    T_cam_flange = invert_transform(T_flange_cam)
    for _ in range(max_tries):
        T_base_cam = view_around_base(rng, (0.45, 0.8), (30, 75))
        q = solve_ik(robot, T_base_cam @ T_cam_flange, rng, n_starts=6)
        if q is None or not arm_clear(robot, q):
            continue
        return q, robot.fk(q) @ T_flange_cam
    raise RuntimeError("no reachable eye-in-hand viewpoint found")
