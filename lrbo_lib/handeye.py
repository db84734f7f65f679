"""Classical hand-eye calibration with a target: AX = XB, written to be read.

Frames follow CONVENTIONS.md (``T_a_b`` maps frame-b points into frame a; metres).
The inputs are, per robot pose i:

* ``F_i = T_base_flange`` from the robot controller (forward kinematics), and
* ``C_i = T_cam_target`` from the camera (a checkerboard / ChArUco pose, ``solvePnP``).

**Eye-in-hand** (camera on the flange, target fixed in the cell). The target does not
move, so ``T_base_target = F_i · X · C_i`` for every i, with ``X = T_flange_cam``.
Two poses i, j give ``F_i X C_i = F_j X C_j``, hence

    A X = X B   with   A = inv(F_j) · F_i   (the flange's motion)
                       B = C_j · inv(C_i)   (the camera's motion).

**Eye-to-hand** (camera fixed, the target rides on the flange, as in OpenCV). Now
``T_flange_target = inv(F_i) · X · C_i`` is constant with ``X = T_base_cam``, which is
the same equation with ``F_i`` replaced by ``inv(F_i)``: ``A = F_j · inv(F_i)``.

The rotation part ``R_A R_X = R_X R_B`` says that ``R_A`` and ``R_B`` are the same
rotation seen from two frames: same angle, axes related by ``axis_A = R_X axis_B``.
One motion pins ``R_X`` only up to a rotation about that axis, so at least two motions
with **non-parallel** axes (three poses) are needed; :func:`check_motions` refuses
anything less. The translation part ``(R_A - I) t_X = R_X t_B - t_A`` follows once
``R_X`` is known (``R_A - I`` is singular along the axis, hence again two axes).

Solvers (every motion pair i < j is used, as in OpenCV):

* ``tsai``  (Tsai & Lenz 1989): axes as modified Rodrigues vectors, a linear solve for
  ``tan(θ/2)·axis`` of ``R_X``, then translation by least squares.
* ``park``  (Park & Martin 1994): rotation logarithms ``α = R_X β``; ``R_X`` is the
  orthogonal polar factor of ``Σ α βᵀ``.
* ``horaud`` (Horaud & Dornaika 1995): ``q_A ⊗ q_X = q_X ⊗ q_B`` is linear in the unit
  quaternion ``q_X``: the eigenvector of the smallest eigenvalue.
* ``andreff`` (Andreff, Horaud, Espiau 1999): ``R_A R_X R_Bᵀ = R_X`` in Kronecker form,
  ``(I₉ - R_B ⊗ R_A) vec(R_X) = 0``, solved together with the translation rows
  ``(R_A - I) t_X = (t_Bᵀ ⊗ I₃) vec(R_X) - t_A``; R_X projected onto SO(3).
* ``daniilidis`` (Daniilidis 1999): rotation and translation at once with dual
  quaternions (the AX = YB robot-world solvers are in :mod:`lrbo_lib.handeye_dual`).

Where this differs from OpenCV 5.1 ``cv2.calibrateHandEye`` (measured in
tests/test_handeye.py and the README):

* Motions near 180°. A half turn has no sign for its axis (quaternion w = 0, rotation
  vector ±π·axis), and A and B are converted independently. With relative motions within
  1e-9 rad of a half turn, OpenCV's Tsai, Park and Daniilidis miss X by 0.1-1.7 (in
  matrix entries), Park already at 1e-4 rad; Horaud and Andreff are unaffected. Here every
  quaternion has w >= 0 and, near 180°, its sign is aligned with a first Kronecker
  (``andreff``, with the translation rows) estimate of ``R_X``, which has no sign to
  choose. That estimate also settles a true ambiguity of the rotations alone: two half
  turns about different axes fit ``R_X`` and ``R_X`` turned by 180° about the normal of
  the two axes equally well; only the translations tell them apart.
* Tsai's ``tan(θ/2)`` parameter is infinite when ``R_X`` itself turns by 180° (a camera
  looking back at the flange, or an eye-to-hand camera looking down). When the first
  estimate of ``R_X`` exceeds 90°, lrbo solves for ``X·Q⁻¹`` instead (``Q`` that
  estimate, ``B`` conjugated by it) and turns the answer back: exact for any ``R_X``.
* Daniilidis. OpenCV solves the quadratic ``a s² + b s + c = 0`` of the null-space
  coefficients by dividing by ``a``; here the 2x2 quadratic form is diagonalised, which
  has no division (and no NaN when noise leaves no exact root).
* Tsai. OpenCV 5.1 drops motion pairs turning by less than 17.2° (|2 sin(θ/2)| < 0.3)
  and, when too few remain, logs "Not enough informative motions" and returns the
  **identity** with no exception. lrbo keeps every pair above ``MIN_ROTATION_DEG`` and
  raises ``ValueError`` for truly degenerate motions.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .transforms import check_transform, invert_transform, make_transform, project_to_so3

__all__ = ["AX_XB_METHODS", "MODES", "MIN_ROTATION_DEG", "MIN_AXIS_ANGLE_DEG",
           "MAX_TRANSLATION_M", "check_pose_lists", "relative_motions", "check_motions",
           "solve_ax_xb", "loop_residuals", "solve_tsai", "solve_park", "solve_horaud",
           "solve_andreff", "solve_daniilidis", "dual_quaternion", "solve_translation",
           "quaternion", "aligned_quaternions", "skew"]

AX_XB_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
MODES = ("eye-in-hand", "eye-to-hand")
#: a relative rotation smaller than this has no usable axis (noise dominates it)
MIN_ROTATION_DEG = 1.0
#: solve_ax_xb refuses an answer whose worst motion leaves R_A R_X = R_X R_B off by more
#: than this (deg): noise of 0.1 deg per target pose gives well under 1 deg
MAX_RESIDUAL_DEG = 3.0

#: the largest angle between two motion axes must reach this (else "parallel axes")
MIN_AXIS_ANGLE_DEG = 2.0
#: a translation longer than this is taken for millimetres (a robot cell is metres)
MAX_TRANSLATION_M = 10.0


# ------------------------------------------------------------------ input checks
def check_pose_lists(T_base_flange_list, T_cam_target_list, *, min_poses: int = 3):
    """Validate the two pose lists; return them as two lists of (4, 4) float64 copies.

    Raises ``ValueError`` naming the problem: not a list of 4x4 rigid transforms, lists
    of unequal length, fewer than ``min_poses`` poses, or translations in millimetres.
    """
    out = []
    for name, seq in (("T_base_flange_list", T_base_flange_list),
                      ("T_cam_target_list", T_cam_target_list)):
        if isinstance(seq, np.ndarray) and seq.ndim == 2:
            raise ValueError(f"{name} must be a list of (4, 4) transforms (one per robot "
                             f"pose), got a single array of shape {seq.shape}")
        try:
            items = list(seq)
        except TypeError:
            raise ValueError(f"{name} must be a list of (4, 4) transforms") from None
        Ts = [check_transform(T, f"{name}[{i}]") for i, T in enumerate(items)]
        for i, T in enumerate(Ts):
            d = float(np.linalg.norm(T[:3, 3]))
            if d > MAX_TRANSLATION_M:
                raise ValueError(
                    f"{name}[{i}] has a translation of {d:.1f}, more than "
                    f"{MAX_TRANSLATION_M:.0f} m: are the translations in millimetres? "
                    "Pass metres (divide by 1000)")
        out.append(Ts)
    F, C = out
    if len(F) != len(C):
        raise ValueError(f"T_base_flange_list has {len(F)} poses but T_cam_target_list has "
                         f"{len(C)}: give one camera observation per robot pose")
    if len(F) < min_poses:
        raise ValueError(f"{len(F)} poses given, at least {min_poses} are needed: one robot "
                         "motion (two poses) leaves the rotation about its axis unknown")
    return F, C


def _check_mode(mode):
    if mode not in MODES:
        raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")


def relative_motions(T_base_flange_list, T_cam_target_list, mode: str = "eye-in-hand"):
    """The motion pairs (A_ij, B_ij) of every pose pair i < j, with A X = X B.

    eye-in-hand: ``A = inv(F_j) F_i``, ``B = C_j inv(C_i)``; eye-to-hand: ``A = F_j inv(F_i)``.
    Returns two lists of (4, 4) arrays (inputs are validated first).
    """
    _check_mode(mode)
    F, C = check_pose_lists(T_base_flange_list, T_cam_target_list)
    if mode == "eye-to-hand":
        F = [invert_transform(T) for T in F]
    A, B = [], []
    for i in range(len(F)):
        for j in range(i + 1, len(F)):
            A.append(invert_transform(F[j]) @ F[i])
            B.append(C[j] @ invert_transform(C[i]))
    return A, B


def _angle_deg(R) -> float:
    return float(np.degrees(Rotation.from_matrix(R).magnitude()))


def check_motions(A_list, B_list=None, *, min_rotation_deg: float = MIN_ROTATION_DEG,
                  min_axis_angle_deg: float = MIN_AXIS_ANGLE_DEG) -> dict:
    """Refuse motions that cannot determine X; return a small report when they can.

    ``ValueError`` when every relative rotation is below ``min_rotation_deg`` (pure
    translations, or tiny turns: their axes are noise), when all the usable rotation
    axes are parallel within ``min_axis_angle_deg`` (the rotation about that axis, and
    the translation along it, stay unknown), or, with ``B_list``, when the robot's and
    the camera's rotation angles disagree (the same motion must turn both by the same
    angle: a mismatched pose order, or T_target_cam given instead of T_cam_target).
    """
    ang = np.array([_angle_deg(A[:3, :3]) for A in A_list])
    big = ang >= min_rotation_deg
    if not big.any():
        raise ValueError(
            f"degenerate motion: every relative rotation is below {min_rotation_deg} deg "
            f"(largest {ang.max():.3g} deg). Rotating motions are needed: the rotation "
            "axis of a pure translation, or of a tiny turn, is undefined or pure noise")
    axes = np.array([Rotation.from_matrix(A_list[k][:3, :3]).as_rotvec()
                     for k in np.flatnonzero(big)])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    cos = np.clip(np.abs(axes @ axes.T), 0.0, 1.0)
    spread = float(np.degrees(np.arccos(cos.min())))
    if spread < min_axis_angle_deg:
        raise ValueError(
            f"degenerate motion: all {len(axes)} relative rotations turn about parallel "
            f"axes (largest angle between axes {spread:.3g} deg < {min_axis_angle_deg} "
            "deg). A X = X B then leaves the rotation of X about that axis, and its "
            "translation along it, unknown: rotate the flange about at least two "
            "non-parallel axes")
    report = {"n_motions": len(A_list), "n_rotating": int(big.sum()),
              "max_rotation_deg": float(ang.max()), "axis_spread_deg": spread}
    if B_list is not None:
        bng = np.array([_angle_deg(B[:3, :3]) for B in B_list])
        gap = float(np.median(np.abs(ang - bng)))
        if gap > max(1.0, 0.05 * float(np.median(ang))):
            raise ValueError(
                f"the robot and camera motions disagree: their rotation angles differ by "
                f"{gap:.2f} deg (median over motion pairs), while one rigid motion turns "
                "both by the same angle. Are the lists in the same order, and is the "
                "camera list T_cam_target (target to camera), not T_target_cam?")
        report["angle_gap_deg"] = gap
    return report


# ------------------------------------------------------------------ small helpers
def skew(v) -> np.ndarray:
    """The (3, 3) cross-product matrix: ``skew(a) @ b == cross(a, b)``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quaternion(R) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, with w >= 0 (angle in [0, π])."""
    q = Rotation.from_matrix(R).as_quat()
    return -q if q[3] < 0 else q


def aligned_quaternions(A_list, B_list, R0):
    """Quaternions of R_A and R_B (w >= 0), with q_B's sign flipped where the motion is
    near 180° and q_B's axis, turned by the estimate ``R0`` of R_X, opposes q_A's."""
    qa = np.array([quaternion(A[:3, :3]) for A in A_list])
    qb = np.array([quaternion(B[:3, :3]) for B in B_list])
    flip = (qa[:, 3] < 0.5) & (np.einsum("ij,ij->i", qa[:, :3], qb[:, :3] @ R0.T) < 0)
    qb[flip] *= -1.0
    return qa, qb


def solve_translation(A_list, B_list, R_X) -> np.ndarray:
    """Least squares for t_X in ``(R_A - I) t_X = R_X t_B - t_A`` over all motions."""
    M = np.vstack([A[:3, :3] - np.eye(3) for A in A_list])
    r = np.concatenate([R_X @ B[:3, 3] - A[:3, 3] for A, B in zip(A_list, B_list)])
    return np.linalg.lstsq(M, r, rcond=None)[0]


# ------------------------------------------------------------------ rotation solvers
def solve_andreff(A_list, B_list, *, with_translation: bool = False):
    """Andreff's linear form: ``R_A R_X R_Bᵀ = R_X`` is ``(I₉ - R_B ⊗ R_A) vec(R_X) = 0``
    (column-major vec) and ``(R_A - I) t_X - (t_Bᵀ ⊗ I₃) vec(R_X) = -t_A``.

    Rotation only (the default, used as a first estimate by the other solvers): the
    null vector of the first block, scaled to det +1, projected onto SO(3). With
    ``with_translation`` the 12 unknowns are solved together in one least-squares
    system (the translation rows carry rotation information too: median 0.014° against
    0.028° for the rotation-only form over 30 probes at 0.2 mm / 0.03° target noise),
    R_X is projected; returns
    ``(R_X, t_X)`` with t_X from that joint solve, as in the paper and in OpenCV.
    """
    K = np.zeros((9, 9))
    for A, B in zip(A_list, B_list):
        M = np.eye(9) - np.kron(B[:3, :3], A[:3, :3])
        K += M.T @ M
    R = np.linalg.eigh(K)[1][:, 0].reshape(3, 3, order="F")
    R = project_to_so3(R * np.sign(np.linalg.det(R)))
    if not with_translation:
        return R
    rows, rhs = [], []
    for A, B in zip(A_list, B_list):
        rows.append(np.hstack([np.eye(9) - np.kron(B[:3, :3], A[:3, :3]), np.zeros((9, 3))]))
        rows.append(np.hstack([-np.kron(B[:3, 3][None, :], np.eye(3)), A[:3, :3] - np.eye(3)]))
        rhs += [np.zeros(9), -A[:3, 3]]
    s = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    Rj = s[:9].reshape(3, 3, order="F")
    if np.linalg.det(Rj) > 0.1:  # the joint solve can collapse when t_B is near zero
        return project_to_so3(Rj / np.cbrt(np.linalg.det(Rj))), s[9:]
    return R, solve_translation(A_list, B_list, R)


def solve_park(A_list, B_list, R0=None) -> np.ndarray:
    """R_X from rotation logarithms: ``α_k = R_X β_k``, so R_X is the orthogonal polar
    factor of ``Σ α_k β_kᵀ`` (Park & Martin's ``(MᵀM)^(-1/2) Mᵀ``)."""
    R0 = solve_andreff(A_list, B_list, with_translation=True)[0] if R0 is None else R0
    qa, qb = aligned_quaternions(A_list, B_list, R0)
    alpha = np.array([_log(q) for q in qa])
    beta = np.array([_log(q) for q in qb])
    return project_to_so3(alpha.T @ beta)


def _log(q) -> np.ndarray:
    """Rotation vector of a quaternion (x, y, z, w) on its own branch: a sign-flipped
    q near 180° gives the angle 2π - θ about the opposite axis, aligned with its pair."""
    n = float(np.linalg.norm(q[:3]))
    if n < 1e-12:
        return 2.0 * q[:3]
    return q[:3] * (2.0 * np.arctan2(n, q[3]) / n)


def solve_horaud(A_list, B_list, R0=None) -> np.ndarray:
    """R_X from ``q_A ⊗ q_X - q_X ⊗ q_B = (L(q_A) - R(q_B)) q_X = 0``: the eigenvector of
    the smallest eigenvalue of ``Σ (L - R)ᵀ (L - R)``."""
    R0 = solve_andreff(A_list, B_list, with_translation=True)[0] if R0 is None else R0
    qa, qb = aligned_quaternions(A_list, B_list, R0)
    K = np.zeros((4, 4))
    for a, b in zip(qa, qb):
        M = _qleft(a) - _qright(b)
        K += M.T @ M
    return Rotation.from_quat(np.linalg.eigh(K)[1][:, 0]).as_matrix()


def solve_tsai(A_list, B_list, R0=None) -> np.ndarray:
    """R_X after Tsai & Lenz: with ``p = 2 sin(θ/2)·axis`` of each motion,
    ``skew(p_A + p_B) c = p_B - p_A`` gives ``c = tan(θ_X/2)·axis_X``.

    ``c`` is infinite at θ_X = 180°, so when the first estimate ``R0`` turns by more
    than 90° the problem is solved for ``X·inv(R0)`` (B conjugated by R0) and turned back.
    """
    R0 = solve_andreff(A_list, B_list, with_translation=True)[0] if R0 is None else R0
    Q = R0 if _angle_deg(R0) > 90.0 else np.eye(3)
    Bq = [make_transform(Q @ B[:3, :3] @ Q.T) for B in B_list]
    qa, qb = aligned_quaternions(A_list, Bq, R0 @ Q.T)
    pa, pb = 2.0 * qa[:, :3], 2.0 * qb[:, :3]
    M = np.vstack([skew(a + b) for a, b in zip(pa, pb)])
    c = np.linalg.lstsq(M, (pb - pa).reshape(-1), rcond=None)[0]
    p = 2.0 * c / np.sqrt(1.0 + c @ c)           # 2 sin(θ/2)·axis of R_X
    q = np.append(p / 2.0, np.sqrt(max(0.0, 1.0 - p @ p / 4.0)))
    return Rotation.from_quat(q).as_matrix() @ Q


def _qleft(p):
    """L(p) with p ⊗ q = L(p) q, quaternions (x, y, z, w)."""
    L = np.empty((4, 4))
    L[:3, :3] = p[3] * np.eye(3) + skew(p[:3])
    L[:3, 3], L[3, :3], L[3, 3] = p[:3], -p[:3], p[3]
    return L


def _qright(q):
    """R(q) with p ⊗ q = R(q) p, quaternions (x, y, z, w)."""
    R = np.empty((4, 4))
    R[:3, :3] = q[3] * np.eye(3) - skew(q[:3])
    R[:3, 3], R[3, :3], R[3, 3] = q[:3], -q[:3], q[3]
    return R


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


_ROTATION_SOLVERS = {"tsai": solve_tsai, "park": solve_park, "horaud": solve_horaud}


# ------------------------------------------------------------------ the entry point
def solve_ax_xb(T_base_flange_list, T_cam_target_list, method: str = "tsai",
                mode: str = "eye-in-hand", *, min_rotation_deg: float = MIN_ROTATION_DEG,
                min_axis_angle_deg: float = MIN_AXIS_ANGLE_DEG,
                max_residual_deg: float = MAX_RESIDUAL_DEG) -> np.ndarray:
    """Hand-eye calibration from n >= 3 robot poses and target observations.

    Parameters
    ----------
    T_base_flange_list : n x (4, 4) float64, metres: the flange pose in the robot base
        frame at each robot pose (the controller's ``tcp_pose`` with zero TCP offset)
    T_cam_target_list : n x (4, 4) float64, metres: the target pose in the camera frame
        at the same poses (``solvePnP``'s rvec/tvec), in the same order
    method : one of :data:`AX_XB_METHODS`
    mode : ``"eye-in-hand"`` (camera on the flange, target fixed) or ``"eye-to-hand"``
        (camera fixed, target on the flange), OpenCV's convention

    Returns
    -------
    (4, 4) float64: ``T_flange_cam`` (eye-in-hand) or ``T_base_cam`` (eye-to-hand).

    Raises ``ValueError`` for bad input (shapes, non-rigid matrices, unequal lengths,
    millimetres), for motions that cannot determine X (:func:`check_motions`), and when
    the answer leaves a motion's rotation equation ``R_A R_X = R_X R_B`` off by more than
    ``max_residual_deg``: no X fits the data. Inverted target poses (``T_target_cam``)
    keep every motion's angle, so only this residual shows them.
    """
    if method not in AX_XB_METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {list(AX_XB_METHODS)}")
    A, B = relative_motions(T_base_flange_list, T_cam_target_list, mode)
    check_motions(A, B, min_rotation_deg=min_rotation_deg,
                  min_axis_angle_deg=min_axis_angle_deg)
    X = _solve_motions(A, B, method)
    R = X[:3, :3]
    res = max(_angle_deg(a[:3, :3] @ R @ (R @ b[:3, :3]).T) for a, b in zip(A, B))
    if res > max_residual_deg:
        raise ValueError(
            f"no hand-eye transform fits these poses: a motion's rotation equation is off by "
            f"{res:.3g} deg (> {max_residual_deg:g}). Are the target poses T_cam_target "
            "(target in the camera frame, solvePnP's rvec/tvec) and not their inverses, the "
            f"mode right ({mode!r}), and both lists in the same order?")
    return X


def _solve_motions(A, B, method):
    """X from checked relative motions A_i X = X B_i."""
    # a first estimate of R_X that needs no sign choice; with the translation rows it is
    # unique even where the rotations alone are not (two half turns about different axes
    # also fit R_X turned by 180° about their common normal)
    R0, t0 = solve_andreff(A, B, with_translation=True)
    if method == "andreff":
        return make_transform(R0, t0)
    if method == "daniilidis":
        return solve_daniilidis(A, B, R0)
    R = _ROTATION_SOLVERS[method](A, B, R0)
    return make_transform(R, solve_translation(A, B, R))


def loop_residuals(T_base_flange_list, T_cam_target_list, X, mode: str = "eye-in-hand"):
    """How well X closes the loop: the spread of the fixed transform it implies.

    eye-in-hand: ``T_base_target = F_i X C_i`` should be one transform; eye-to-hand:
    ``T_flange_target = inv(F_i) X C_i``. Returns ``rotation_deg`` and ``translation_mm``
    (RMS of each pose's deviation from their mean), a quality figure for a result.
    """
    from .transforms import mean_transform, transform_errors

    _check_mode(mode)
    F, C = check_pose_lists(T_base_flange_list, T_cam_target_list, min_poses=1)
    X = check_transform(X, "X")
    if mode == "eye-to-hand":
        F = [invert_transform(T) for T in F]
    fixed = [Fi @ X @ Ci for Fi, Ci in zip(F, C)]
    M, _ = mean_transform(fixed, huber_deg=1e3, huber_mm=1e6)
    e = [transform_errors(T, M) for T in fixed]
    return {"rotation_deg": float(np.sqrt(np.mean([x["rotation_deg"] ** 2 for x in e]))),
            "translation_mm": float(np.sqrt(np.mean([x["translation_mm"] ** 2 for x in e])))}
