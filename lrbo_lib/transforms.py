"""Rigid transforms: validation, construction, conversions and errors.

Conventions (see CONVENTIONS.md):

* A transform is a ``(4, 4)`` float64 array, column-vector convention.
* ``T_a_b`` maps points expressed in frame ``b`` into frame ``a``:
  ``p_a = T_a_b @ p_b`` and ``T_a_c = T_a_b @ T_b_c``.
* Metres and radians everywhere inside the library.
* UR poses ``[x, y, z, rx, ry, rz]`` (metres, rotation vector) and quaternions
  are converted here, at the edge, and nowhere else.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "check_transform",
    "check_points",
    "make_transform",
    "invert_transform",
    "transform_points",
    "transform_from_ur_pose",
    "ur_pose_from_transform",
    "transform_from_quaternion",
    "rotation_z",
    "rotation_error_deg",
    "translation_error_mm",
    "transform_errors",
    "project_to_so3",
    "random_transform",
    "mean_transform",
]


def check_transform(T, name: str = "T", *, atol: float = 1e-6) -> np.ndarray:
    """Return ``T`` as a (4, 4) float64 copy after checking it is a rigid transform.

    Raises
    ------
    ValueError
        If the shape is wrong, entries are not finite, the rotation block is not
        orthonormal with det +1, or the last row is not ``[0, 0, 0, 1]``.
    """
    try:
        T = np.array(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a (4, 4) numeric array: {exc}") from None
    if T.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} contains NaN or inf")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=atol):
        raise ValueError(f"{name} last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=max(atol, 1e-5)):
        raise ValueError(f"{name} rotation block is not orthonormal (scaled or sheared?)")
    if np.linalg.det(R) < 0:
        raise ValueError(f"{name} rotation block has det -1 (a reflection, not a rotation)")
    return T


def check_points(points, name: str = "points", *, min_points: int = 1) -> np.ndarray:
    """Return ``points`` as an (N, 3) float64 array, raising ``ValueError`` on bad input."""
    try:
        P = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 3) numeric array: {exc}") from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name} contains NaN or inf values")
    if P.shape[0] < min_points:
        raise ValueError(f"{name} has {P.shape[0]} points, at least {min_points} needed")
    return P


def make_transform(R=None, t=None) -> np.ndarray:
    """Build a (4, 4) transform from a (3, 3) rotation and a (3,) translation in metres."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = np.asarray(R, dtype=np.float64).reshape(3, 3)
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert_transform(T) -> np.ndarray:
    """Closed-form inverse of a rigid transform: ``inv(T_a_b) = T_b_a``."""
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def transform_points(T_a_b, points_b) -> np.ndarray:
    """Map (N, 3) points from frame b into frame a. Returns a new array."""
    T = np.asarray(T_a_b, dtype=np.float64)
    P = np.asarray(points_b, dtype=np.float64)
    return P @ T[:3, :3].T + T[:3, 3]


def transform_from_ur_pose(pose) -> np.ndarray:
    """UR controller pose ``[x, y, z, rx, ry, rz]`` (m, rotation vector in rad) to T."""
    pose = np.asarray(pose, dtype=np.float64).reshape(-1)
    if pose.shape != (6,):
        raise ValueError(f"a UR pose has 6 values [x, y, z, rx, ry, rz], got {pose.shape[0]}")
    if not np.all(np.isfinite(pose)):
        raise ValueError("UR pose contains NaN or inf")
    return make_transform(Rotation.from_rotvec(pose[3:]).as_matrix(), pose[:3])


def ur_pose_from_transform(T) -> np.ndarray:
    """Inverse of :func:`transform_from_ur_pose`: T to ``[x, y, z, rx, ry, rz]``."""
    T = check_transform(T)
    return np.concatenate([T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_rotvec()])


def transform_from_quaternion(q_xyzw, t=None) -> np.ndarray:
    """Quaternion in scipy/ROS order (x, y, z, w) plus translation to T."""
    return make_transform(Rotation.from_quat(np.asarray(q_xyzw, float)).as_matrix(), t)


def rotation_z(theta: float) -> np.ndarray:
    """(4, 4) rotation about +z by ``theta`` radians."""
    c, s = np.cos(theta), np.sin(theta)
    return make_transform([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def project_to_so3(M) -> np.ndarray:
    """Nearest rotation matrix (Frobenius) to a 3x3 matrix, via SVD with det +1."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rotation_error_deg(T_est, T_gt) -> float:
    """Geodesic angle between the rotation blocks, in degrees."""
    R = np.asarray(T_est)[:3, :3].T @ np.asarray(T_gt)[:3, :3]
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def translation_error_mm(T_est, T_gt) -> float:
    """Euclidean distance between the translations, in millimetres."""
    return float(1000.0 * np.linalg.norm(np.asarray(T_est)[:3, 3] - np.asarray(T_gt)[:3, 3]))


def transform_errors(T_est, T_gt) -> dict:
    """``{"rotation_deg": ..., "translation_mm": ...}`` between an estimate and the truth."""
    return {
        "rotation_deg": rotation_error_deg(T_est, T_gt),
        "translation_mm": translation_error_mm(T_est, T_gt),
    }


def random_transform(rng: np.random.Generator, max_angle_rad: float = np.pi,
                     max_translation_m: float = 1.0) -> np.ndarray:
    """A random rigid transform: uniform axis, angle in [0, max_angle], translation in a cube."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, max_angle_rad)
    t = rng.uniform(-max_translation_m, max_translation_m, size=3)
    return make_transform(Rotation.from_rotvec(axis * angle).as_matrix(), t)


def mean_transform(transforms, *, max_iter: int = 20, huber_deg: float = 0.5,
                   huber_mm: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Robust mean of several transforms on SE(3).

    Rotation: iteratively reweighted chordal mean (Huber weights on the geodesic
    residual); translation: iteratively reweighted (Huber) mean; then inputs further
    than 5 x the Huber width (and 3 x the median residual) are dropped (weight 0).
    Returns the mean transform and the final per-input weights in [0, 1], so that
    outliers are visible.
    """
    Ts = [check_transform(T, f"transforms[{i}]") for i, T in enumerate(transforms)]
    if not Ts:
        raise ValueError("mean_transform needs at least one transform")
    Rs = np.stack([T[:3, :3] for T in Ts])
    ts = np.stack([T[:3, 3] for T in Ts])
    w = np.ones(len(Ts))
    R = project_to_so3(np.median(Rs, axis=0))
    t = np.median(ts, axis=0)
    for _ in range(max_iter):
        ang = np.array([np.degrees(Rotation.from_matrix(R.T @ Ri).magnitude()) for Ri in Rs])
        dist = 1000.0 * np.linalg.norm(ts - t, axis=1)
        w_r = np.minimum(1.0, huber_deg / np.maximum(ang, 1e-12))
        w_t = np.minimum(1.0, huber_mm / np.maximum(dist, 1e-12))
        w_new = np.minimum(w_r, w_t)
        R = project_to_so3(np.einsum("i,ijk->jk", w_new, Rs))
        t = (w_new[:, None] * ts).sum(0) / w_new.sum()
        if np.allclose(w_new, w):
            break
        w = w_new
    # Huber influence is bounded but never zero: finish by dropping gross outliers
    ang = np.array([np.degrees(Rotation.from_matrix(R.T @ Ri).magnitude()) for Ri in Rs])
    dist = 1000.0 * np.linalg.norm(ts - t, axis=1)
    keep = (ang < max(5 * huber_deg, 3 * np.median(ang))) & \
        (dist < max(5 * huber_mm, 3 * np.median(dist)))
    if keep.any() and not keep.all():
        w = np.where(keep, w, 0.0)
        R = project_to_so3(np.einsum("i,ijk->jk", w, Rs))
        t = (w[:, None] * ts).sum(0) / w.sum()
    return make_transform(R, t), w
