"""Hand-eye solvers in dual-quaternion and Kronecker form (see :mod:`lrbo_lib.handeye`).

* :func:`solve_daniilidis`: AX = XB, rotation and translation at once (Daniilidis 1999).
* :func:`solve_ax_yb`: robot-world / hand-eye calibration ``A_i X = Y B_i`` with the
  Kronecker method of Shah (2013), ``"shah"``, or the joint linear system of Li, Wang
  and Wu (2010), ``"li"``, as OpenCV's ``calibrateRobotWorldHandEye`` names them.

Frames of AX = YB (``F_i = T_base_flange``, ``C_i = T_cam_target``, metres):

* eye-in-hand (camera on the flange, target fixed): ``F_i · T_flange_cam = T_base_target
  · inv(C_i)``, so ``A_i = F_i``, ``B_i = T_target_cam = inv(C_i)``,
  **X = T_flange_cam** and **Y = T_base_target** (where the target stands in the base frame).
* eye-to-hand (camera fixed, target on the flange): ``F_i · T_flange_target = T_base_cam
  · C_i``, so ``A_i = F_i``, ``B_i = C_i``, **X = T_flange_target** (where the target sits
  on the flange) and **Y = T_base_cam**.

Where this differs from OpenCV 5.1:

* Daniilidis: OpenCV pairs the quaternions of A and B without aligning their signs
  (wrong past 120° of relative rotation, see :mod:`lrbo_lib.handeye`) and solves the
  quadratic ``a s² + b s + c = 0`` by dividing by ``a`` (undefined when ``a`` = 0, NaN
  when noise makes the discriminant negative). Here the 2-D null space is searched
  through the eigenvectors of the 2x2 quadratic form, which has no division.
* Li: OpenCV reads both translations from the joint 24-unknown linear solve, made
  with rotations that are not yet orthonormal; here the translations are solved again
  with the projected rotations (as for Shah).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .handeye import (
    MIN_AXIS_ANGLE_DEG,
    MIN_ROTATION_DEG,
    aligned_quaternions,
    check_motions,
    relative_motions,
    skew,
)
from .transforms import invert_transform, make_transform, project_to_so3

__all__ = ["AX_YB_METHODS", "dual_quaternion", "solve_daniilidis", "solve_ax_yb",
           "solve_shah", "solve_li"]

AX_YB_METHODS = ("shah", "li")


def _qmul(p, q):
    """Quaternion product p ⊗ q, (x, y, z, w) order."""
    v = p[3] * q[:3] + q[3] * p[:3] + np.cross(p[:3], q[:3])
    return np.append(v, p[3] * q[3] - p[:3] @ q[:3])


def dual_quaternion(q, t):
    """Dual part ``q' = ½ (t, 0) ⊗ q`` of the rigid motion with rotation q, translation t."""
    return 0.5 * _qmul(np.append(np.asarray(t, float), 0.0), q)


def solve_daniilidis(A_list, B_list, R0) -> np.ndarray:
    """X from ``Ǎ X̌ = X̌ B̌`` (dual quaternions). Per motion, the vector parts give 6
    linear equations in the 8 numbers (q, q') of X̌:

        [ skew(a + b)    a - b    0             0     ] [q ]
        [ skew(a' + b')  a' - b'  skew(a + b)   a - b ] [q'] = 0

    The solution lies in the 2-D null space (x = λ₁ v₇ + λ₂ v₈); the constraints
    ``|q| = 1`` and ``q·q' = 0`` pick (λ₁, λ₂). ``R0`` (a first estimate of R_X) only
    aligns the quaternion signs of motions near 180°.
    """
    qa, qb = aligned_quaternions(A_list, B_list, R0)
    rows = []
    for A, B, a, b in zip(A_list, B_list, qa, qb):
        da, db = dual_quaternion(a, A[:3, 3]), dual_quaternion(b, B[:3, 3])
        top = np.hstack([skew(a[:3] + b[:3]), (a[:3] - b[:3])[:, None], np.zeros((3, 4))])
        bottom = np.hstack([skew(da[:3] + db[:3]), (da[:3] - db[:3])[:, None],
                            skew(a[:3] + b[:3]), (a[:3] - b[:3])[:, None]])
        rows += [top, bottom]
    v7, v8 = np.linalg.svd(np.vstack(rows))[2][-2:]
    u1, w1, u2, w2 = v7[:4], v7[4:], v8[:4], v8[4:]
    # q·q' = 0 is the quadratic form [c s] M [c s]ᵀ = 0 on directions (c, s)
    M = np.array([[u1 @ w1, 0.5 * (u1 @ w2 + u2 @ w1)], [0.5 * (u1 @ w2 + u2 @ w1), u2 @ w2]])
    m, V = np.linalg.eigh(M)
    if m[0] < 0.0 < m[1]:
        r = np.sqrt(-m[0] / m[1])
        dirs = [V @ np.array([1.0, s * r]) for s in (1.0, -1.0)]
    else:  # noise left no exact root: the direction closest to one
        dirs = [V[:, int(np.argmin(np.abs(m)))]]
    # the spurious root has a (near) zero real part; keep the other one
    best = max(dirs, key=lambda d: np.linalg.norm(d[0] * u1 + d[1] * u2) / np.linalg.norm(d))
    x = best[0] * v7 + best[1] * v8
    x /= np.linalg.norm(x[:4])
    q, qd = x[:4], x[4:]
    t = 2.0 * _qmul(qd, q * np.array([-1.0, -1.0, -1.0, 1.0]))[:3]
    return make_transform(Rotation.from_quat(q).as_matrix(), t)


def _rotation(v) -> np.ndarray:
    """A column-major vec(R) to the nearest rotation (det made +1 before projecting)."""
    R = np.asarray(v, float).reshape(3, 3, order="F")
    return project_to_so3(R * np.sign(np.linalg.det(R)))


def _translations(As, Bs, R_Y):
    """Least squares for (t_X, t_Y) in ``R_A t_X - t_Y = R_Y t_B - t_A``."""
    M = np.vstack([np.hstack([A[:3, :3], -np.eye(3)]) for A in As])
    r = np.concatenate([R_Y @ B[:3, 3] - A[:3, 3] for A, B in zip(As, Bs)])
    s = np.linalg.lstsq(M, r, rcond=None)[0]
    return s[:3], s[3:]


def solve_shah(As, Bs):
    """Shah: ``vec(R_Y) = (R_B ⊗ R_A) vec(R_X)`` for every pose, so vec(R_X) and
    vec(R_Y) are the top right and left singular vectors of ``Σ R_B ⊗ R_A``."""
    U, _, Vt = np.linalg.svd(sum(np.kron(B[:3, :3], A[:3, :3]) for A, B in zip(As, Bs)))
    R_X, R_Y = _rotation(Vt[0]), _rotation(U[:, 0])
    t_X, t_Y = _translations(As, Bs, R_Y)
    return make_transform(R_X, t_X), make_transform(R_Y, t_Y)


def solve_li(As, Bs):
    """Li, Wang, Wu: one linear system in (vec R_X, vec R_Y, t_X, t_Y), 12 rows a pose:
    ``(I ⊗ R_A) vec R_X - (R_Bᵀ ⊗ I) vec R_Y = 0`` and
    ``R_A t_X - t_Y - (t_Bᵀ ⊗ I) vec R_Y = -t_A``; then both rotations are projected
    onto SO(3) and the translations solved again with them."""
    I3 = np.eye(3)
    rows, rhs = [], []
    for A, B in zip(As, Bs):
        rows.append(np.hstack([np.kron(I3, A[:3, :3]), -np.kron(B[:3, :3].T, I3),
                               np.zeros((9, 6))]))
        rows.append(np.hstack([np.zeros((3, 9)), -np.kron(B[:3, 3][None, :], I3),
                               A[:3, :3], -I3]))
        rhs += [np.zeros(9), -A[:3, 3]]
    s = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    R_X, R_Y = _rotation(s[:9]), _rotation(s[9:18])
    t_X, t_Y = _translations(As, Bs, R_Y)
    return make_transform(R_X, t_X), make_transform(R_Y, t_Y)


def solve_ax_yb(T_base_flange_list, T_cam_target_list, method: str = "shah",
                mode: str = "eye-in-hand", *, min_rotation_deg: float = MIN_ROTATION_DEG,
                min_axis_angle_deg: float = MIN_AXIS_ANGLE_DEG):
    """Robot-world / hand-eye calibration ``A_i X = Y B_i`` from n >= 3 poses.

    Parameters are those of :func:`lrbo_lib.handeye.solve_ax_xb`; ``method`` is
    ``"shah"`` or ``"li"``.

    Returns
    -------
    (X, Y), two (4, 4) float64 arrays, metres:

    * eye-in-hand: ``X = T_flange_cam`` (the camera on the flange), ``Y = T_base_target``
      (the fixed target in the robot base frame);
    * eye-to-hand: ``X = T_flange_target`` (the target on the flange), ``Y = T_base_cam``
      (the fixed camera in the robot base frame).

    Degenerate motions are refused as in ``solve_ax_xb`` (``ValueError``).
    """
    if method not in AX_YB_METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {list(AX_YB_METHODS)}")
    A, B = relative_motions(T_base_flange_list, T_cam_target_list, mode)
    check_motions(A, B, min_rotation_deg=min_rotation_deg,
                  min_axis_angle_deg=min_axis_angle_deg)
    Fs = [np.asarray(F, float) for F in T_base_flange_list]
    Cs = [np.asarray(C, float) for C in T_cam_target_list]
    Bs = [invert_transform(C) for C in Cs] if mode == "eye-in-hand" else Cs
    return (solve_shah if method == "shah" else solve_li)(Fs, Bs)
