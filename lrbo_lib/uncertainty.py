"""Uncertainty of a hand-eye estimate X: a 6x6 covariance, its 1-sigma per axis, coverage.

The parametrisation (used everywhere in lrbo)
---------------------------------------------
An error of X is the 6-vector ``e = (dtheta, dt)``:

* ``dtheta`` (rad): the rotation vector of ``R_est @ R_true.T`` (a rotation applied on the
  left, so its axes are those of the frame X maps into: the **flange** frame for
  eye-in-hand ``X = T_flange_cam``, the **base** frame for eye-to-hand ``X = T_base_cam``);
* ``dt`` (m): ``t_est - t_true``, X's translation, in that same frame.

``covariance`` is the (6, 6) covariance of ``e`` in that order, rotation first (rad^2, rad m,
m^2). ``sigma_rotation_deg`` / ``sigma_translation_mm`` are the square roots of its diagonal
in degrees and millimetres: the 1-sigma of X's rotation-vector and translation components
that :func:`error_vector` measures against ground truth.

Sources
-------
* A single shot (:func:`single_shot_covariance`): the final fit's covariance
  of the point-to-plane residuals (the registration's sandwich covariance,
  :mod:`lrbo_lib.registration.depth`, already inflated there by its
  ``SIGMA_INFLATION`` for spatially correlated depth noise) is a left perturbation of
  ``T_base_cam`` in the base frame. It is carried through the kinematics
  ``X = inv(T_base_flange) @ T_base_cam`` (eye-in-hand) by :func:`covariance_of_x`, and
  multiplied by the mode's :data:`COVARIANCE_INFLATION` ** 2, measured on the simulated
  cell (see its comment).
  Where the low-frequency depth error seen in the fit's residuals predicts a larger error
  (:func:`lrbo_lib.registration.depth.correlated_field_covariance`), its covariance is
  reported instead, at inflation 1 (its own :data:`~lrbo_lib.registration.depth.
  FIELD_INFLATION` is applied in the fit).
* Several captures or clouds (:func:`bootstrap_covariance`): the spread of the robust SE(3)
  mean (:func:`lrbo_lib.transforms.mean_transform`) over bootstrap resamples of the inputs,
  a covariance of the *combined* estimate. It sees the noise that varies between inputs;
  an error common to all of them (the same viewpoint, the same bias) it cannot see.

:data:`COVARIANCE_INFLATION` makes the single-shot 95% intervals cover the simulated ground
truth on seeded single shots of both modes; ``benchmarks/calibration_study.py`` checks it on
held-out data (the ``coverage_95`` key of ``benchmarks/results/calibration_study.json``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .transforms import check_transform, mean_transform

__all__ = ["COVARIANCE_INFLATION", "FRAME_NOTE", "covariance_of_x", "single_shot_covariance",
           "bootstrap_covariance", "uncertainty_report", "error_vector", "coverage",
           "sigmas", "point_to_plane_covariance", "single_shot_uncertainty",
           "combined_uncertainty", "fused_shot_covariance", "fused_shot_count"]

#: single-shot multiplier on sigma, per mode, measured on the simulated cell by
#: ``benchmarks/calibration_study.py --measure-inflation 40`` (seeds 5000-5039 eye-in-hand,
#: 6000-6039 eye-to-hand; default noise): at factor 1 the 95% quantile of |error / sigma|
#: over the trusted shots' 6 components was 0.72 x 1.96 (eye-in-hand, 40 shots) and
#: 0.68 x 1.96 (eye-to-hand, 33 shots) with the depth fit's sandwich covariance (x2 in
#: lrbo_lib.registration.depth for correlated noise, and marginalised over the depth
#: scale). Rounded up. (With the earlier var(r) (J^T W J)^-1 x3 the two modes needed 0.58
#: and 0.84: that estimate did not grow with the noise of the far eye-to-hand cameras.)
COVARIANCE_INFLATION = {"eye-in-hand": 0.75, "eye-to-hand": 0.7}

#: one line stored with every covariance, so a JSON reader knows the frame and units
FRAME_NOTE = ("e = (rotation vector of R_est R_true^T [rad], t_est - t_true [m]) in the frame X "
              "maps into (flange for eye-in-hand, base for eye-to-hand); rotation first")

_Z95 = 1.959963984540054


def _skew(t) -> np.ndarray:
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]], dtype=np.float64)


def _check_cov(C, name="covariance") -> np.ndarray:
    C = np.asarray(C, dtype=np.float64)
    if C.shape != (6, 6):
        raise ValueError(f"{name} must be (6, 6), got {C.shape}")
    return C


def covariance_of_x(pose_covariance_base, X, mode: str, T_base_flange=None) -> np.ndarray:
    """(6, 6) covariance of X's error ``e`` (module docstring) from the fit's covariance.

    Parameters
    ----------
    pose_covariance_base : (6, 6) covariance of the left pose update ``(w, v)`` of
        ``T_base_cam`` in the base frame (rad, m), as the ICP / depth fit report it
    X : (4, 4) the estimate (``T_flange_cam`` or ``T_base_cam``)
    mode : ``"eye-in-hand"`` or ``"eye-to-hand"``
    T_base_flange : (4, 4) the flange pose (eye-in-hand only), treated as exact

    A left update ``exp(w, v)`` of ``T_base_cam`` turns the rotation by ``w`` and moves the
    camera position by ``w x t_base_cam + v``; for eye-in-hand both are then rotated into
    the flange frame by ``R_base_flange^T``."""
    C = _check_cov(pose_covariance_base, "pose_covariance_base")
    X = check_transform(X, "X")
    if mode == "eye-in-hand":
        if T_base_flange is None:
            raise ValueError("eye-in-hand needs T_base_flange")
        F = check_transform(T_base_flange, "T_base_flange")
    elif mode == "eye-to-hand":
        F = np.eye(4)
    else:
        raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")
    t_base_cam = (F @ X)[:3, 3]
    J = np.eye(6)
    J[3:, :3] = -_skew(t_base_cam)
    Rt = np.kron(np.eye(2), F[:3, :3].T)
    J = Rt @ J
    return J @ C @ J.T


def single_shot_covariance(pose_covariance_base, X, mode: str, T_base_flange=None,
                           inflation: float | None = None) -> np.ndarray:
    """:func:`covariance_of_x` times ``inflation ** 2`` (default: the mode's
    :data:`COVARIANCE_INFLATION`). Non-finite input gives an all-inf covariance."""
    C = _check_cov(pose_covariance_base, "pose_covariance_base")
    if not np.all(np.isfinite(C)):
        return np.full((6, 6), np.inf)
    f = COVARIANCE_INFLATION.get(mode, 1.0) if inflation is None else float(inflation)
    return covariance_of_x(C, X, mode, T_base_flange) * f ** 2


def error_vector(X_est, X_true) -> np.ndarray:
    """(6,) ``e = (dtheta rad, dt m)`` of ``X_est`` against ``X_true`` (module docstring)."""
    A, B = check_transform(X_est, "X_est"), check_transform(X_true, "X_true")
    dth = Rotation.from_matrix(A[:3, :3] @ B[:3, :3].T).as_rotvec()
    return np.concatenate([dth, A[:3, 3] - B[:3, 3]])


def bootstrap_covariance(transforms, *, n_boot: int = 200, seed: int = 0,
                         mean=mean_transform) -> np.ndarray:
    """(6, 6) bootstrap covariance of the robust SE(3) mean of ``transforms``.

    Each of ``n_boot`` resamples (with replacement, ``seed``-ed) is averaged with ``mean``
    (a callable returning ``(T, weights)``); the covariance is that of the resampled means'
    error vectors against the mean of all inputs. Needs at least 2 transforms."""
    Ts = [check_transform(T, f"transforms[{i}]") for i, T in enumerate(transforms)]
    if len(Ts) < 2:
        raise ValueError(f"bootstrap_covariance needs at least 2 transforms, got {len(Ts)}")
    M, _ = mean(Ts)
    rng = np.random.default_rng(seed)
    E = np.array([error_vector(mean([Ts[i] for i in rng.integers(0, len(Ts), len(Ts))])[0], M)
                  for _ in range(int(n_boot))])
    return np.cov(E, rowvar=False)


def sigmas(covariance) -> tuple[list, list]:
    """(1-sigma rotation components in degrees, 1-sigma translation components in mm)."""
    C = _check_cov(covariance)
    d = np.sqrt(np.clip(np.diag(C), 0, None))
    return [float(np.degrees(v)) for v in d[:3]], [float(1000 * v) for v in d[3:]]


def uncertainty_report(covariance, method: str, **extra) -> dict:
    """The JSON-safe entry of a quality report: covariance, frame note, 1-sigmas per axis.

    ``method``: how it was obtained (``"information matrix"`` or ``"bootstrap"``)."""
    C = _check_cov(covariance)
    finite = bool(np.all(np.isfinite(C)))
    s_r, s_t = sigmas(C) if finite else ([None] * 3, [None] * 3)
    return {"method": method, "frame": FRAME_NOTE,
            "covariance": [[float(v) if np.isfinite(v) else None for v in row] for row in C],
            "sigma_rotation_deg": [None if v is None else round(v, 5) for v in s_r],
            "sigma_translation_mm": [None if v is None else round(v, 4) for v in s_t],
            **extra}


def coverage(errors, covariances, level: float = 0.95) -> dict:
    """Share of error components inside their central ``level`` interval (Gaussian).

    errors : (n, 6) error vectors (:func:`error_vector`); covariances : (n, 6, 6).
    Returns ``per_component`` (6 shares), ``all`` (over the 6 n components), ``joint`` (share
    of error vectors inside the 6-D ellipsoid of that level) and ``n``."""
    from scipy.stats import chi2, norm

    E = np.asarray(errors, dtype=np.float64).reshape(-1, 6)
    C = np.asarray(covariances, dtype=np.float64).reshape(-1, 6, 6)
    if len(E) != len(C) or len(E) == 0:
        raise ValueError(f"coverage needs as many covariances as errors (> 0), got "
                         f"{len(C)} and {len(E)}")
    z = norm.ppf(0.5 + level / 2) if level != 0.95 else _Z95
    sd = np.sqrt(np.einsum("nii->ni", C))
    inside = np.abs(E) <= z * sd
    m2 = np.array([e @ np.linalg.solve(c, e) for e, c in zip(E, C)])
    return {"level": level, "n": int(len(E)),
            "per_component": [float(v) for v in inside.mean(0)],
            "all": float(inside.mean()), "joint": float(np.mean(m2 <= chi2.ppf(level, 6)))}


def point_to_plane_covariance(points_cam, model_base, normals_base, T_cam_base, *,
                              inlier_m: float = 0.003) -> np.ndarray:
    """(6, 6) covariance of the left update of ``T_base_cam`` (base frame) of a Tukey
    point-to-plane fit at ``T_cam_base``, the depth fit's sandwich with the depth model held
    (:func:`lrbo_lib.registration.depth.tukey_sandwich_covariance`, inflated by its
    ``SIGMA_INFLATION``): for fits that ran without the depth model."""
    from .pointcloud import kdtree
    from .registration.depth import SIGMA_INFLATION, tukey_sandwich_covariance
    from .transforms import invert_transform, transform_points

    p = transform_points(invert_transform(T_cam_base), np.asarray(points_cam, np.float64))
    d, j = kdtree(model_base).query(p, distance_upper_bound=3 * inlier_m)
    ok = np.isfinite(d)
    if ok.sum() < 50:
        return np.full((6, 6), np.inf)
    p, n = p[ok], np.asarray(normals_base)[j[ok]]
    r = np.einsum("ij,ij->i", p - np.asarray(model_base)[j[ok]], n)
    try:
        return tukey_sandwich_covariance(np.hstack([np.cross(p, n), n]), r,
                                         3 * inlier_m) * SIGMA_INFLATION ** 2
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)


def fused_shot_covariance(fit_covariance, meta):
    """The fit covariance of a cloud fused from ``meta["n_clouds_fused"]`` shots
    (:func:`lrbo_lib.cameras.capture_fused`), put back at one shot's: times n.

    Fusing averages the random depth noise, so the residuals, and with them the sandwich
    covariance, shrink about n-fold. A real camera's low-frequency depth error (the
    correlated noise the inflation stands for) is largely the same in every shot and does
    not average. On 22 far eye-to-hand simulated captures (0.96-1.19 m) fused from 10 shots
    with one such field, the predicted error fell about 3x while the true error stayed
    0.6-3.2 mm (its ratio to the prediction up to 4.3x). The inflation was measured on
    single shots, so a fused cloud is predicted as one: conservative (the random part did
    shrink), never more optimistic than the gates were chosen for. None passes through;
    a missing, non-numeric or < 1 count is taken as one shot."""
    if fit_covariance is None:
        return None
    return np.asarray(fit_covariance, dtype=np.float64) * float(fused_shot_count(meta))


def fused_shot_count(meta) -> int | float:
    """``meta["n_clouds_fused"]`` when it is a number >= 1, else 1 (one shot)."""
    n = (meta or {}).get("n_clouds_fused", 1)
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not np.isfinite(n) or n < 1:
        return 1
    return n


def single_shot_uncertainty(fit_covariance, X, mode: str, T_base_flange=None, *,
                            points_cam=None, model_base=None, normals_base=None,
                            T_cam_base=None, n_shots=None, field_covariance=None,
                            link_covariance=None, depth_doubt=None) -> dict:
    """The ``quality["uncertainty"]`` entry of one capture's calibration.

    ``fit_covariance``: the final depth fit's (6, 6) pose covariance (calibration passes it
    in every ``depth_scale`` mode), or None; then it is computed from the final fit's points
    (``points_cam`` at ``T_cam_base`` on the model) by :func:`point_to_plane_covariance`.
    ``n_shots``: the capture's fused shot count, recorded (the covariance passed in is
    already :func:`fused_shot_covariance`'s). ``field_covariance``: the depth fit's pose
    covariance from the low-frequency depth error its residuals show (already inflated,
    :data:`lrbo_lib.registration.depth.FIELD_INFLATION`), given where it predicts the larger
    error; it is reported instead, at inflation 1. ``link_covariance``: the pose covariance
    from the links' placement (:func:`lrbo_lib.kinematic_doubt.link_placement_covariance`,
    already inflated), added where the predicted-error gate takes it in (a real arm), so
    that the covariance carries what the gate counts. ``depth_doubt``: the depth-model
    decision's move of X (``{"rotation_deg", "translation_mm"}``), a size with no
    direction: it is not in the covariance, and the entry names it (``not_included``)."""
    extra = {}
    if depth_doubt:
        extra["not_included"] = {
            "depth_correction_doubt": {k: depth_doubt[k] for k in ("rotation_deg",
                                                                   "translation_mm")},
            "note": "a move of X without a direction, added to predicted_error only"}
    links = None
    if link_covariance is not None and np.all(np.isfinite(link_covariance)):
        links = single_shot_covariance(link_covariance, X, mode, T_base_flange, inflation=1.0)
        extra["links_included"] = True
    if field_covariance is not None and np.all(np.isfinite(field_covariance)):
        C = single_shot_covariance(field_covariance, X, mode, T_base_flange, inflation=1.0)
        src, f = ("low-frequency depth error seen in the depth fit's residuals (it predicts a "
                  "larger error than the information matrix)"), 1.0
    else:
        src, f = "information matrix (depth fit)", COVARIANCE_INFLATION.get(mode, 1.0)
        if fit_covariance is None:
            fit_covariance = point_to_plane_covariance(points_cam, model_base, normals_base,
                                                       T_cam_base)
            src, f = ("information matrix (point-to-plane at the final pose; its coverage "
                      "was not measured)"), 1.0
        C = single_shot_covariance(fit_covariance, X, mode, T_base_flange, inflation=f)
        n_shots = fused_shot_count({"n_clouds_fused": n_shots})  # as fused_shot_covariance read it
        if n_shots != 1:  # the caller passed the fit covariance through fused_shot_covariance
            extra["n_shots_fused"] = n_shots
            src += f", put back at one shot's (x{n_shots} for {n_shots} fused shots)"
    if links is not None:  # not scaled by the inflation: it has its own
        C, src = C + links, src + " + the links' placement"
    return uncertainty_report(C, src, inflation=f, **extra)


def combined_uncertainty(transforms, *, n_boot: int = 200, seed: int = 0) -> dict:
    """The ``quality["uncertainty"]`` entry of a combined (several captures) result: the
    bootstrap covariance of the robust mean (:func:`bootstrap_covariance`)."""
    C = bootstrap_covariance(transforms, n_boot=n_boot, seed=seed)
    return uncertainty_report(C, "bootstrap of the robust SE(3) mean", n_inputs=len(transforms),
                              n_boot=int(n_boot))
