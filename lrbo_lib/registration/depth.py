"""Depth-scale (and depth-offset) estimation against the known base geometry.

Structured-light and stereo cameras often measure depth with a systematic error
``z' = s z + o`` (scale ``s`` 1-3% off is common in low-cost sensors). A point is measured
along its pixel's ray, ``p' = d z'`` with ``d = p / z`` (unit z), so the true point is

    p = d (z' - o) / s = alpha p' + beta d,    alpha = 1 / s,  beta = -o / s,

which is linear in (alpha, beta). The robot base is a calibration object of known size:
:func:`refine_icp_depth` runs lrbo's point-to-plane Gauss-Newton ICP with alpha (and
optionally beta) as extra unknowns next to the 6-DOF pose, on the ROI and the mounting
surface. The scale is observable through the model's size (0.65 m tall with the upper arm)
and the plane; the offset only through the depth spread across the object, so it is off
by default.

**The noise must not be a regressor.** The measured depth ``z'`` carries the camera's
noise, and the scale's column of the point-to-plane Jacobian is ``n . R p'``: the noise
enters the residual and its own regressor, so the normal equations are biased by about
``sum sigma_i^2 (n . R d_i)^2`` (errors in variables), growing with the noise squared. At
one range the scale and the offset nearly trade off, so the bias shows there. On the base
alone 1.19 m away (simulated, 4.8 mm of noise; 12 draws,
``tests/test_registration_depth.py``) the nearest-sample fit gives scale 1.013 and offset
-14.6 mm on average. With the mounting surface, clean eye-to-hand captures of the fault
benchmark fit a mean offset of -3.1 mm (-4.6 mm beyond 0.9 m).

With a ``raycaster`` (the posed model's meshes; ``RegistrationConfig.depth_association =
"ray"``) each point is matched to the first hit of its own ray, which is
where its noise moves it (projective association). The scale column of the instruments
``Z``, which replace ``J`` on the left of the normal equations, uses the hit's depth,
which that noise does not move. The same draws then fit 0.9998 and +0.2 mm, and the fault
benchmark's mean offset is -0.5 mm.

The covariance of either fit is the sandwich of the nearest-sample matches at its
solution. The ray matches' own (instrumental) sandwich overstated the estimator's
spread, and unsteadily: with the schedule's windows many of their residuals sit near the
window's edge. In ten noise draws of one far view (the second fault cell's seed 3002, 0.89
m) the ray fit's offset spread 0.97 mm, and the nearest-sample sandwich at its solution
said 0.91 mm (with the inflation); the instrumental one said 1.72 mm, and 8.7 mm on one
capture. The ray fit is the default since 2026-12-22; the nearest-sample fit, on which the
gates were first chosen, stays selectable, and the two are measured against each other in
``benchmarks/FAULTS_LOG.md`` (*The depth fit's noise bias*).

The 1-sigma of the estimate comes from the Tukey M-estimator's sandwich covariance
(:func:`tukey_sandwich_covariance`), inflated by :data:`SIGMA_INFLATION` for the spatially
correlated depth noise (which no independent-residual model sees). The sandwich replaced
``var(r) (J^T W J)^-1``, whose variance, read from the residuals inside the correspondence
window, stops growing once the noise is wider than the window: on a camera with 1.5x the
noise and a quarter of the pixels it under-stated the error 2-3x where the default cell's
was right (``benchmarks/faults.py --camera``, ``benchmarks/FAULTS_LOG.md``).

That inflation stands for the correlated noise of the default camera, as a multiple of
its random noise. A camera whose depth error is mostly smooth (little random noise, a
larger low-frequency wobble) breaks that ratio: the sandwich then says 0.4-1.3 mm where X
is 3-8 mm off. :func:`correlated_field_covariance` reads the smooth error's amplitude from
the fit's residuals, cell by cell over the image, and propagates it to the pose; the fit
returns it as ``pose_covariance_field`` and the predicted-error gate takes the larger of
the two (``GateConfig.depth_field_error``; ``benchmarks/FAULTS_LOG.md``,
*Low-frequency depth error*).

**The lateral scale.** A cloud deprojected with wrong focal lengths has its depths right
and x, y stretched by k: ``p' = (k x, k y, z)``. At one range that looks like a depth
offset of about (k - 1) z, so the two-parameter fit takes it for one. With ``fit_lateral``
the measured x and y are multiplied by a factor ``kappa = 1 / k`` fitted with the rest;
an offset moves near points relatively more than far ones, k moves every point across the
image alike, and over the base, the arm and the surface around them the two come apart
(``benchmarks/FAULTS_LOG.md``, *stop 37*). Its instrument on rays is the hit's x and y.
With ``lateral_per_axis`` x and y get a factor each (``kappa_x = 1 / k_x``, ``kappa_y``):
focal lengths off along one axis only, or in opposite directions (fx 3% long, fy 3% short),
read about 1 as one k, whose fit leans on the axis the base and arm extend along (*stop 38*).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.spatial import cKDTree

from ..pointcloud import kdtree, stride_subsample
from ..transforms import invert_transform, transform_points
from .covariance import (
    FIELD_CELL_RAD,
    FIELD_SCALE_RAD,
    correlated_field_covariance,
    tukey_sandwich_covariance,
)
from .icp import point_plane_jacobian, se3_left_update

__all__ = ["DepthFit", "refine_icp_depth", "apply_depth_model", "SIGMA_INFLATION",
           "FIELD_INFLATION", "tukey_sandwich_covariance", "correlated_field_covariance"]

#: a stage of the fit ends once no update component exceeds this (m, rad, 1/s, m)
STEP_TOL = 2e-5

#: the sandwich 1-sigma is multiplied by this (correlated depth noise; see the docstring).
#: Chosen on the labelled fault sets of two simulated cells (the default one, seeds
#: 2000-2019, and a 424x240 wide-angle camera with 1.5x the noise, seeds 3000-3011), as the
#: predicted-error gate's classifier: at 1.5 one wrong answer passed the 3 mm gate on the
#: second cell, at 1.75-3.0 none; 2.0 keeps a step of margin
SIGMA_INFLATION = 2.0

#: the field's 1-sigma is multiplied by this. Chosen on simulated captures with a camera
#: whose depth error is mostly low-frequency (white noise 0.3x the default's, field 1-3x;
#: seeds 8000-8029 eye-to-hand, 8000-8019 eye-in-hand): at 1 the true / predicted
#: translation error had median 0.6-1.0, p90 1.0-1.5; at 1.5 median 0.4-0.65, p90
#: 0.7-1.0, about the sandwich's with SIGMA_INFLATION on the default camera (0.55, 1.3). The benchmark is held out:
#: benchmarks/correlated_depth.py (seeds 9000-), benchmarks/FAULTS_LOG.md
FIELD_INFLATION = 1.5


@dataclass
class DepthFit:
    """Outcome of :func:`refine_icp_depth`: the pose for the corrected cloud and the model.

    T_cam_base : (4, 4) pose in the corrected (metric) camera frame
    scale, scale_sigma : s and its 1-sigma; offset_m, offset_sigma_m : o and its 1-sigma
        (0 and 0 when the offset was not fitted)
    ok, reason : False when the fit ran out of correspondences or is degenerate
    pose_covariance : (6, 6) covariance of the pose update [rotation (rad), translation (m)]
        in the base frame (inflated like the sigmas)
    """

    T_cam_base: np.ndarray
    scale: float
    scale_sigma: float
    offset_m: float
    offset_sigma_m: float
    ok: bool
    reason: str
    pose_covariance: np.ndarray
    n_matches: int
    #: (6, 6) the pose covariance a low-frequency depth error of the amplitude seen in the
    #: residuals would give (:func:`correlated_field_covariance`, times FIELD_INFLATION ** 2),
    #: None where not estimable
    pose_covariance_field: np.ndarray | None = None
    #: that amplitude (mm, 1-sigma of a cell's mean depth error at 0.5 m; grows with z^2), cells
    field_sigma_mm_at_0p5: float | None = None
    field_cells: int = 0
    #: the camera's lateral scale k (x' = k x, y' = k y at the right depth: focal lengths 1 / k
    #: of the true ones) and its 1-sigma, when fitted (``fit_lateral``); 1 and 0 otherwise
    lateral_scale: float = 1.0
    lateral_scale_sigma: float = 0.0
    #: with ``lateral_per_axis``: (k_x, k_y) and their 1-sigmas (k_x: the image's columns,
    #: fx); ``lateral_scale`` is then their mean. (1, 1) and (0, 0) otherwise
    lateral_scale_xy: tuple = (1.0, 1.0)
    lateral_scale_xy_sigma: tuple = (0.0, 0.0)
    #: the 1-sigma of k_x - k_y (their errors are correlated)
    lateral_aspect_sigma: float = 0.0
    #: with ``fit_principal``: (a, b) of x' = x + a z, y' = y + b z (cx, cy off by a fx, b fy
    #: px) and their 1-sigmas, the sandwich's (independent residuals)
    principal_shift: tuple = (0.0, 0.0)
    principal_shift_sigma: tuple = (0.0, 0.0)
    #: with ``fit_principal``: a callable (a partial, so the fit pickles) giving the (2, 2)
    #: covariance of (a, b) that a smooth depth error of the residuals' amplitude adds (None:
    #: not estimable), computed on demand (it costs about 6% of a capture, and only widens
    #: the turn's gate)
    principal_field_share: object = None


def apply_depth_model(points_cam, scale: float = 1.0, offset_m: float = 0.0) -> np.ndarray:
    """Undo ``z' = scale * z + offset`` on measured camera-frame points (N, 3): a new array.

    Points are moved along their rays (the camera centre stays fixed)."""
    P = np.asarray(points_cam, dtype=np.float64)
    if scale <= 0 or not np.isfinite(scale) or not np.isfinite(offset_m):
        raise ValueError(f"depth scale must be a finite number > 0 (got {scale}, offset "
                         f"{offset_m})")
    if offset_m == 0.0:
        return P / scale
    z = P[:, 2:3]
    return P * ((z - offset_m) / (scale * z))


def _jacobian(p, n, src, d, T, fit_offset) -> np.ndarray:
    """(N, P) derivatives of the point-to-plane residuals: rotation, translation (left
    update of T_base_cam), alpha = 1 / scale, and beta if fitted (module docstring)."""
    J = point_plane_jacobian(p, n, 2 if fit_offset else 1)
    J[:, 6] = np.einsum("ij,ij->i", src @ T[:3, :3].T, n)
    if fit_offset:
        J[:, 7] = np.einsum("ij,ij->i", d @ T[:3, :3].T, n)
    return J


def _associate(src, d, T, alpha, beta, dist, tree, model, normals, raycaster):
    """Correspondences of the corrected points: (index into ``src``, the matched corrected
    points in the base frame, model points, normals).

    Without a raycaster, the nearest model sample within ``dist``. With one, the first hit
    of the ray through each point on the model's mesh (projective association), kept when
    the point-to-plane residual is within ``dist`` and the point within 3 ``dist`` of the
    hit along its ray."""
    p = transform_points(T, alpha * src + beta * d)
    if raycaster is None:
        dd, j = tree.query(p, distance_upper_bound=dist)
        ok = np.isfinite(dd)
        return np.flatnonzero(ok), p[ok], model[j[ok]], normals[j[ok]]
    o = T[:3, 3]
    v = p - o
    length = np.linalg.norm(v, axis=1)
    u = v / length[:, None]
    t, n = raycaster.cast(o, u)
    hit = np.isfinite(t)
    t = np.where(hit, t, 0.0)
    along = length - t
    r = along * np.einsum("ij,ij->i", u, n)
    ok = np.flatnonzero(hit & (np.abs(r) < dist) & (np.abs(along) < 3.0 * dist))
    return ok, p[ok], o + u[ok] * t[ok, None], n[ok]


#: the image axes each lateral factor scales: one for both, or one each (x, then y)
LATERAL_AXES = {False: (np.array([1.0, 1.0, 0.0]),),
                True: (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))}


def _system(src, d, T, alpha, beta, fit_offset, idx, p, q, n, on_ray: bool,
            kappa: np.ndarray | None = None, per_axis: bool = False, principal: bool = False):
    """(J, Z, r): the residuals' Jacobian, the instruments that stand in for it on the left
    of the normal equations, and the residuals. For correspondences on the points' rays the
    scale column of Z uses the hit's depth instead of the measured one (module
    docstring); otherwise Z is J. ``kappa`` ((3,) the lateral factors of x, y and 1, when
    fitted) adds its columns last (one, or x's and y's with ``per_axis``): the corrected
    point's coordinates along them over their factor (the hit's, in Z on rays)."""
    s, dd = src[idx], d[idx]
    r = np.einsum("ij,ij->i", p - q, n)
    J = _jacobian(p, n, s, dd, T, fit_offset)
    lateral = () if kappa is None else [a / kappa for a in LATERAL_AXES[per_axis]]
    if lateral:
        p_cam = (p - T[:3, 3]) @ T[:3, :3]
        J = np.column_stack([J, *(np.einsum("ij,ij->i", (p_cam * a) @ T[:3, :3].T, n)
                                  for a in lateral)])
    shear = () if not principal else [kappa * e for e in LATERAL_AXES[True]]
    if shear:  # x = kx (x' - a z'): d p_cam / da = -kx z_cam e_x (likewise y with b)
        J = np.column_stack([J, *(-p_cam[:, 2] * np.einsum("ij,j->i", n, T[:3, :3] @ e)
                                  for e in shear)])
    if not on_ray:
        return J, J, r
    q_cam = (q - T[:3, 3]) @ T[:3, :3]  # the match in the corrected camera frame
    Z = J.copy()
    z_hit = q_cam[:, 2]  # the hit's depth in the corrected camera frame
    Z[:, 6] = np.einsum("ij,ij->i", (dd * ((z_hit - beta) / alpha)[:, None]) @ T[:3, :3].T, n)
    for j, a in enumerate(lateral):
        Z[:, J.shape[1] - len(lateral) - len(shear) + j] = np.einsum(
            "ij,ij->i", (q_cam * a) @ T[:3, :3].T, n)
    for j, e in enumerate(shear):
        Z[:, J.shape[1] - len(shear) + j] = -q_cam[:, 2] * np.einsum("ij,j->i", n, T[:3, :3] @ e)
    return J, Z, r


def _field_cov(J, r, c_depth, src, dist, cell_rad, scale_rad, full: bool):
    """The smooth depth error's covariance (FIELD_INFLATION-ed), its amplitude, its cells."""
    C, sig, n = correlated_field_covariance(J, r, c_depth, src, dist, full=full,
                                            cell_rad=cell_rad, scale_rad=scale_rad)
    return (None if C is None else C * FIELD_INFLATION ** 2), sig, n


def _given_share(C):
    """``DepthFit.principal_field_share`` where the fit computed the field's covariance."""
    return C


def _principal_share(field_args):
    """``DepthFit.principal_field_share`` on demand: the (2, 2) block of the principal
    turn in the full field covariance (None: not estimable)."""
    C = _field_cov(*field_args, True)[0]
    return None if C is None else C[-2:, -2:]


def refine_icp_depth(points_cam, model_base, normals_base, T_cam_base_init, *,
                     schedule=((0.006, 20), (0.003, 30)), fit_offset: bool = False,
                     tree: cKDTree | None = None, max_points: int = 12000,
                     scale_init: float = 1.0, raycaster=None,
                     field_cell_rad: float = FIELD_CELL_RAD,
                     field_scale_rad: float = FIELD_SCALE_RAD, field: bool = True,
                     fit_lateral: bool = False, offset_init: float = 0.0,
                     tol: float = STEP_TOL, lateral_per_axis: bool = False,
                     lateral_init=1.0, fit_principal: bool = False) -> DepthFit:
    """Point-to-plane ICP over (pose, depth scale[, depth offset][, lateral scale]).

    ``points_cam`` are the *measured* points (camera frame), ``T_cam_base_init`` a pose
    that already aligns them well once the cloud is divided by ``scale_init`` (the 6-DOF
    ICP's answer with 1, or an earlier depth fit's pose with its scale). ``raycaster``
    (a :class:`lrbo_lib.pointcloud.MeshRaycaster` of the model in the base frame) turns on
    the projective association and the instruments of the module docstring; the
    ``model_base`` samples are then only used without it. ``fit_lateral`` also fits the
    camera's lateral scale ``k`` (``x' = k x``, ``y' = k y``: the cloud deprojected with
    wrong focal lengths), which a depth scale and offset otherwise absorb at one range;
    with ``lateral_per_axis`` one for x and one for y, started at ``lateral_init`` (k, or
    (k_x, k_y)), and with ``fit_principal`` (per axis only) also the principal point's
    shift, x' = x + a z, y' = y + b z (then ``x = k_x (x' - a z')``). ``offset_init``
    starts the offset there (m); a stage ends once no update component exceeds ``tol`` (m,
    rad, 1/s, m, 1). Returns a :class:`DepthFit`.
    """
    if not (np.isfinite(scale_init) and 0.5 < scale_init < 2.0):
        raise ValueError(f"scale_init must be in (0.5, 2), got {scale_init}")
    src = np.asarray(points_cam, dtype=np.float64)
    src = src[stride_subsample(len(src), max_points)]
    if len(src) < 50 or np.any(src[:, 2] <= 0):
        return DepthFit(np.asarray(T_cam_base_init, float), 1.0, np.inf, 0.0, np.inf, False,
                        "depth fit: needs >= 50 points in front of the camera (z > 0)",
                        np.full((6, 6), np.inf), len(src))
    n_lat = (1 + bool(lateral_per_axis)) if fit_lateral else 0
    if fit_principal and not (fit_lateral and lateral_per_axis):
        raise ValueError("fit_principal needs fit_lateral and lateral_per_axis")
    shear = np.zeros(3)  # (a, b, 0): x' = x + a z, y' = y + b z (the principal point off)
    k0 = np.broadcast_to(np.asarray(lateral_init, dtype=np.float64), (2,))
    if fit_lateral and not np.all(np.isfinite(k0) & (k0 > 0.5) & (k0 < 2.0)):
        raise ValueError(f"lateral_init must be in (0.5, 2), got {lateral_init}")
    if fit_lateral and not lateral_per_axis and k0[0] != k0[1]:
        raise ValueError("one lateral scale for x and y: lateral_init must be one number")
    # the lateral factors of x and y (1 / k), and 1 for z
    src0, kappa = src, (np.array([1.0 / k0[0], 1.0 / k0[1], 1.0]) if fit_lateral else None)
    d = src / src[:, 2:3]
    tree = tree or kdtree(model_base)
    T = invert_transform(T_cam_base_init)  # T_base_cam
    alpha, beta = 1.0 / float(scale_init), -float(offset_init) / float(scale_init)
    n_par = 7 + bool(fit_offset) + n_lat + 2 * bool(fit_principal)
    il = slice(7 + bool(fit_offset), 9 + bool(fit_offset))  # (k_x, k_y)'s place, per axis
    n_match, dist = 0, schedule[-1][0]
    for dist, iters in schedule:
        for _ in range(iters):
            if fit_lateral:  # the measured points with the current lateral factors undone
                src = (src0 - shear * src0[:, 2:3] if fit_principal else src0) * kappa
                d = src / src[:, 2:3]
            m = _associate(src, d, T, alpha, beta, dist, tree, model_base, normals_base,
                           raycaster)
            n_match = len(m[0])
            if n_match < 3 * n_par:
                return DepthFit(invert_transform(T), 1.0 / alpha, np.inf, -beta / alpha, np.inf,
                                False, f"depth fit: only {n_match} matches within "
                                f"{1000 * dist:.0f} mm", np.full((6, 6), np.inf), n_match)
            J, Z, r = _system(src, d, T, alpha, beta, fit_offset, *m, raycaster is not None,
                              kappa, lateral_per_axis, fit_principal)
            w = (1.0 - np.minimum((r / dist) ** 2, 1.0)) ** 2  # Tukey biweight
            Zw = Z * w[:, None]
            H = Zw.T @ J
            H.flat[:: H.shape[0] + 1] += 1e-9
            x = -np.linalg.solve(H, Zw.T @ r)
            T = se3_left_update(x) @ T
            alpha += x[6]
            if fit_offset:
                beta += x[7]
            if fit_principal:
                shear[:2] += x[-2:]
            if fit_lateral:
                kappa[:2] += x[il] if lateral_per_axis else x[-1]
            if np.max(np.abs(x)) < tol:  # by default every update below 20 um / 20 urad / 2e-5
                break
    # covariance at the solution: the M-estimator's sandwich of the nearest-sample matches
    # (also for a ray fit, whose own sandwich overstates its spread; module docstring)
    if fit_lateral:
        src = (src0 - shear * src0[:, 2:3] if fit_principal else src0) * kappa
        d = src / src[:, 2:3]
    m = _associate(src, d, T, alpha, beta, dist, tree, model_base, normals_base, None)
    J, _, r = _system(src, d, T, alpha, beta, fit_offset, *m, False, kappa, lateral_per_axis,
                      fit_principal)
    try:
        cov = tukey_sandwich_covariance(J, r, dist) * SIGMA_INFLATION ** 2
    except np.linalg.LinAlgError:
        return DepthFit(invert_transform(T), 1.0 / alpha, np.inf, -beta / alpha, np.inf, False,
                        "depth fit: degenerate geometry", np.full((6, 6), np.inf), n_match)
    if not np.all(np.isfinite(cov)):
        return DepthFit(invert_transform(T), 1.0 / alpha, np.inf, -beta / alpha, np.inf, False,
                        "depth fit: the depth noise is far wider than the correspondence "
                        "window, its uncertainty is unknown", cov[:6, :6], n_match)
    s = 1.0 / alpha
    s_sigma = float(np.sqrt(cov[6, 6])) / alpha ** 2  # ds = -dalpha / alpha^2
    o = -beta / alpha
    o_sigma = float(np.sqrt(cov[7, 7]) / alpha) if fit_offset else 0.0
    good = np.isfinite(s_sigma) and 0.8 < s < 1.25
    k, k_sigma, kxy, kxy_sigma, d_sigma = 1.0, 0.0, (1.0, 1.0), (0.0, 0.0), 0.0
    if fit_lateral:  # x_true = kappa x': the camera's lateral scale is 1 / kappa
        kk = 1.0 / kappa[:2]
        if lateral_per_axis:  # dk = -dkappa / kappa^2, per axis
            G = np.diag(-kk ** 2)
            C = G @ cov[il, il] @ G
            kxy, kxy_sigma = tuple(map(float, kk)), tuple(map(float, np.sqrt(np.diag(C))))
            k, k_sigma = float(kk.mean()), float(np.sqrt(C.sum()) / 2.0)
            d_sigma = float(np.sqrt(max(C[0, 0] + C[1, 1] - 2.0 * C[0, 1], 0.0)))
        else:
            k, k_sigma = float(kk[0]), float(np.sqrt(cov[-1, -1])) / float(kappa[0]) ** 2
        good = good and np.isfinite(k_sigma) and bool(np.all((0.8 < kk) & (kk < 1.25)))
    c_depth = np.einsum("ij,ij->i", d[m[0]] @ T[:3, :3].T, m[3])

    field_args = (J, r, c_depth, src[m[0]], dist, field_cell_rad, field_scale_rad)
    C_f, sigma_f, cells = _field_cov(*field_args, fit_principal) if field else (None, None, 0)
    ab, ab_sigma, share = (0.0, 0.0), (0.0, 0.0), None
    if fit_principal:  # the sandwich's 1-sigma; a smooth depth error's share on demand
        ab, ab_sigma = tuple(map(float, shear[:2])), tuple(map(float, np.sqrt(np.diag(cov[-2:, -2:]))))
        # a partial of module functions, so that a DepthFit pickles
        share = (partial(_given_share, None if C_f is None else C_f[-2:, -2:]) if field
                 else partial(_principal_share, field_args))
        C_f = None if C_f is None else C_f[:6, :6]
    return DepthFit(invert_transform(T), float(s), s_sigma, float(o), o_sigma, bool(good),
                    "" if good else f"depth fit: implausible scale {s:.3f}" + (
                        f", lateral scale {k:.3f}" if fit_lateral else ""), cov[:6, :6],
                    len(r), C_f, sigma_f, cells, float(k), k_sigma, kxy, kxy_sigma,
                    d_sigma, ab, ab_sigma, share)
