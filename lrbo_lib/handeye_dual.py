"""Robot-world / hand-eye calibration ``A_i X = Y B_i`` in Kronecker form (the AX = XB
solvers are in :mod:`lrbo_lib.handeye`): the method of Shah (2013), ``"shah"``, and the
joint linear system of Li, Wang and Wu (2010), ``"li"``, as OpenCV's
``calibrateRobotWorldHandEye`` names them. Unlike AX = XB, both unknowns come out: the
camera on the robot and the target in the cell (or the other way round).

Frames of AX = YB (``F_i = T_base_flange``, ``C_i = T_cam_target``, metres):

* eye-in-hand (camera on the flange, target fixed): ``F_i · T_flange_cam = T_base_target
  · inv(C_i)``, so ``A_i = F_i``, ``B_i = T_target_cam = inv(C_i)``,
  **X = T_flange_cam** and **Y = T_base_target** (where the target stands in the base frame).
* eye-to-hand (camera fixed, target on the flange): ``F_i · T_flange_target = T_base_cam
  · C_i``, so ``A_i = F_i``, ``B_i = C_i``, **X = T_flange_target** (where the target sits
  on the flange) and **Y = T_base_cam**.

Where this differs from OpenCV 5.1:

* Li: OpenCV reads both translations from the joint 24-unknown linear solve, made
  with rotations that are not yet orthonormal; here the translations are solved again
  with the projected rotations (as for Shah).
"""

from __future__ import annotations

import numpy as np

from .handeye import MIN_AXIS_ANGLE_DEG, MIN_ROTATION_DEG, check_motions, relative_motions
from .transforms import invert_transform, make_transform, project_to_so3

__all__ = ["AX_YB_METHODS", "solve_ax_yb", "solve_shah", "solve_li"]

AX_YB_METHODS = ("shah", "li")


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
    vec(R_Y) are the top right and left singular vectors of ``Σ R_B ⊗ R_A``.

    When the top singular value is double, the rotations alone fit two answers (all
    relative motions half turns about axes in one plane, or products of them); the
    translations then decide, through :func:`solve_li`."""
    U, S, Vt = np.linalg.svd(sum(np.kron(B[:3, :3], A[:3, :3]) for A, B in zip(As, Bs)))
    if S[1] > S[0] * (1.0 - 1e-6):
        return solve_li(As, Bs)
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
