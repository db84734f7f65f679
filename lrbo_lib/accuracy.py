"""Accuracy by 3D reconstruction: plane and sphere fits, the paper's metrics and tables.

The paper (Li et al. 2024, "Accuracy Evaluation") checks a hand-eye calibration
indirectly: scans of a cuboid's top plane and of a 75 mm hemisphere are put into the robot
base frame with the calibration, and the fitted surfaces of a *static* test (one pose, 40
clouds) are compared with those of a *dynamic* test (views around the object). This module
holds the pure, frame-agnostic pieces; the simulated protocols live in
:mod:`lrbo_lib.evaluation.reconstruction_accuracy` and the user's check in
:mod:`lrbo_lib.verify`.

Definitions used here (the paper's text leaves several open):

* **plane**: ``n . p = offset_m`` with the unit normal ``n`` pointing towards +z; the
  *angle* is the angle between ``n`` and the frame's z axis (0-90 deg), as in the paper.
  It senses tilt only: a rotation about the normal (yaw) leaves it unchanged.
* **RMS** (:func:`fit_plane`, :func:`fit_sphere`): root mean square of the orthogonal
  (geometric) residuals to the fitted surface, metres. The paper's formula (its Eq. RMS)
  is a different, looser quantity; :func:`paper_rms_m` implements it as written.
* **DC** ("distance of center points", undefined in the paper): for each cloud of a test,
  the distance of its fitted sphere centre to the mean centre of that test
  (:func:`centre_distances_m`). The paper's static DC (0.095 mm mean) is consistent with
  this reading.
* **|offset|**: for each item and statistic, ``|stat(dynamic) - stat(static)|``
  (:func:`offset_table`), which is how the paper's |Offset| columns follow from its other
  columns (e.g. plane angle: median 1.786 - 0.859 = 0.927 deg).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .pointcloud import fit_plane_ransac
from .transforms import check_points

__all__ = ["PlaneFit", "SphereFit", "fit_plane", "fit_sphere", "plane_angle_deg",
           "normal_angle_deg", "paper_rms_m", "centre_distances_m", "summarise",
           "offset_table", "plane_table", "hemisphere_table", "extract_object",
           "crop_points", "camera_in_frame", "STATS"]

#: rows of the paper's summaries: range of values, standard deviation, median, mean
STATS = ("RV", "SD", "Median", "Mean")
_TRIM_SIGMA = 3.5  # robust fits drop points farther than this many robust sigmas
_MAD = 1.4826  # MAD -> sigma for Gaussian noise


class PlaneFit(NamedTuple):
    """``normal`` (3,) unit, towards +z; ``offset_m``: ``normal . p = offset_m``;
    ``rms_m``: RMS orthogonal residual of the points the fit kept."""

    normal: np.ndarray
    offset_m: float
    rms_m: float


class SphereFit(NamedTuple):
    """``centre`` (3,) metres; ``radius_m``; ``rms_m``: RMS of ``|p - centre| - radius``
    over the points the fit kept."""

    centre: np.ndarray
    radius_m: float
    rms_m: float


# ------------------------------------------------------------------------- fits
def _robust_sigma(r) -> float:
    return float(_MAD * np.median(np.abs(r - np.median(r))))


def _plane_lsq(P):
    c = P.mean(0)
    _, s, vt = np.linalg.svd(P - c, full_matrices=False)
    return vt[2], c, s


def fit_plane(points, *, robust: bool = True) -> PlaneFit:
    """Least-squares plane (total least squares: orthogonal residuals) through ``points``.

    Parameters
    ----------
    points : (N, 3) float64, any frame, metres; N >= 3, finite, not all on one line
    robust : bool
        After the least-squares fit, points farther than 3.5 robust sigmas (1.4826 x the
        median absolute deviation of the residuals) are dropped and the plane is refit,
        twice. For Gaussian noise this keeps > 99.9% of the points; gross outliers
        (flying pixels, a stray edge) no longer tilt the plane.

    Returns
    -------
    PlaneFit
        ``(normal, offset_m, rms_m)``: ``normal . p = offset_m``, ``normal`` a unit vector
        with ``normal[2] >= 0`` (for a vertical plane, the first non-zero component is
        positive); ``rms_m`` is the RMS orthogonal distance of the kept points.

    Raises
    ------
    ValueError
        Wrong shape, NaN/inf, fewer than 3 points, or points on one line / one spot.
    """
    P = check_points(points, "points", min_points=3)
    n, c, s = _plane_lsq(P)
    scale = max(float(s[0]), 1e-300)
    if s[1] <= 1e-9 * scale or s[0] < 1e-12:
        raise ValueError("points are collinear (or coincide): a plane is not determined")
    keep = np.ones(len(P), bool)
    if robust and len(P) > 6:
        for _ in range(2):
            r = (P - c) @ n
            sig = _robust_sigma(r)
            k = np.abs(r - np.median(r)) <= max(_TRIM_SIGMA * sig, 1e-12 * scale)
            if k.sum() < 3 or np.array_equal(k, keep):
                break
            keep = k
            n2, c2, s2 = _plane_lsq(P[keep])
            if s2[1] <= 1e-9 * max(float(s2[0]), 1e-300):
                break
            n, c = n2, c2
    for i in (2, 0, 1):  # orientation: +z, else first non-zero component positive
        if abs(n[i]) > 1e-12:
            n = n if n[i] > 0 else -n
            break
    d = float(n @ c)
    rms = float(np.sqrt(np.mean((P[keep] @ n - d) ** 2)))
    return PlaneFit(n.copy(), d, rms)


def _sphere_algebraic(P):
    """Kasa fit on centred, scaled points: |p|^2 = 2 c . p + k (linear)."""
    c0 = P.mean(0)
    s = float(np.sqrt(np.mean(np.sum((P - c0) ** 2, 1))))
    Q = (P - c0) / s
    A = np.hstack([2 * Q, np.ones((len(Q), 1))])
    sol = np.linalg.lstsq(A, np.sum(Q**2, 1), rcond=None)[0]
    r2 = sol[3] + sol[:3] @ sol[:3]
    if not np.isfinite(r2) or r2 <= 0:
        raise ValueError("sphere fit failed: the algebraic fit has no real radius")
    return c0 + s * sol[:3], s * float(np.sqrt(r2))


def _sphere_geometric(P, c, r, loss, f_scale):
    from scipy.optimize import least_squares

    def res(x):
        return np.linalg.norm(P - x[:3], axis=1) - x[3]

    def jac(x):
        d = P - x[:3]
        nrm = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        return np.hstack([-d / nrm, -np.ones((len(P), 1))])

    sol = least_squares(res, np.r_[c, r], jac=jac, loss=loss, f_scale=f_scale,
                        method="trf" if loss != "linear" else "lm", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=200)
    return sol.x[:3], float(abs(sol.x[3]))


def fit_sphere(points, *, robust: bool = True) -> SphereFit:
    """Sphere through ``points``: algebraic (Kasa) initialisation, then geometric refinement.

    The geometric step minimises the orthogonal distances ``|p - c| - r`` (Levenberg-
    Marquardt), which removes the algebraic fit's bias on partial spheres: a cap seen from
    one side (a hemisphere on a table seen by one camera covers 30-90 deg of arc) is fit
    without a systematic radius or centre error.

    Parameters
    ----------
    points : (N, 3) float64, any frame, metres; N >= 4, finite, not all in one plane
    robust : bool
        The geometric step first runs with a soft-L1 loss scaled by the algebraic fit's
        robust residual sigma; points farther than 3.5 robust sigmas are then dropped and
        the plain least-squares refinement is run on the rest.

    Returns
    -------
    SphereFit
        ``(centre, radius_m, rms_m)``; ``rms_m`` is the RMS orthogonal residual of the
        kept points.

    Raises
    ------
    ValueError
        Wrong shape, NaN/inf, fewer than 4 points, points in one plane, on one line or at
        one spot (a sphere is not determined), or a fit that does not converge to a finite
        sphere.
    """
    P = check_points(points, "points", min_points=4)
    _, _, s = _plane_lsq(P)
    if s[0] < 1e-12 or s[2] <= 1e-9 * float(s[0]):
        raise ValueError("points are coplanar, collinear or coincide: a sphere is not "
                         "determined")
    c, r = _sphere_algebraic(P)
    keep = np.ones(len(P), bool)
    if robust and len(P) > 8:
        for _ in range(2):  # trimmed algebraic re-fits: gross outliers pull Kasa far off
            res0 = np.linalg.norm(P - c, axis=1) - r
            k = np.abs(res0 - np.median(res0)) <= _TRIM_SIGMA * max(_robust_sigma(res0),
                                                                    1e-12 * r)
            if k.sum() < 8:
                break
            c, r = _sphere_algebraic(P[k])
        res0 = np.linalg.norm(P - c, axis=1) - r
        sig = max(_robust_sigma(res0), 1e-9 * r)
        c, r = _sphere_geometric(P, c, r, "soft_l1", 2.0 * sig)
        res1 = np.linalg.norm(P - c, axis=1) - r
        sig = max(_robust_sigma(res1), 1e-12 * r)
        k = np.abs(res1 - np.median(res1)) <= _TRIM_SIGMA * sig
        if k.sum() >= 4:
            keep = k
    c, r = _sphere_geometric(P[keep], c, r, "linear", 1.0)
    extent = float(np.ptp(P[keep], axis=0).max())
    if not (np.all(np.isfinite(c)) and np.isfinite(r) and 0 < r < 1e3 * max(extent, 1e-9)):
        raise ValueError("sphere fit did not converge to a finite sphere: the points are too "
                         "flat for their noise (a cap too shallow to fix a radius)")
    rms = float(np.sqrt(np.mean((np.linalg.norm(P[keep] - c, axis=1) - r) ** 2)))
    return SphereFit(np.asarray(c, float).copy(), r, rms)


# ---------------------------------------------------------------------- metrics
def normal_angle_deg(n1, n2) -> float:
    """Angle between two directions in degrees (0-180; unit length not required)."""
    a, b = np.asarray(n1, float), np.asarray(n2, float)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        raise ValueError("normal_angle_deg needs two non-zero vectors")
    cosang = np.clip(a @ b / (na * nb), -1.0, 1.0)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)) / (na * nb), cosang)))


def plane_angle_deg(normal, axis=(0.0, 0.0, 1.0)) -> float:
    """The paper's plane metric: angle between a plane normal and the z axis, degrees.

    The sign of the normal is ignored (0-90 deg). Blind spot: it senses *tilt* only; a
    rotation about the normal (yaw) leaves it unchanged, and it compares magnitudes, so two
    planes tilted by the same angle in different directions score the same.
    """
    ang = normal_angle_deg(normal, axis)
    return min(ang, 180.0 - ang)


def paper_rms_m(points, reference_points=None, *, tau_factor: float = 1.5) -> float:
    """The paper's "RMS" (its Eq. RMS), as far as the text defines it.

    The paper writes ``RMS = 1/n sum_i ||p_i - p_j||^2  s.t. ||p_i - p_j||^2 < tau`` with
    ``tau = 1.5 x the average distance of the acquired point cloud``. Read here as: ``p_j``
    is the nearest neighbour of ``p_i`` in ``reference_points`` (or, without a reference,
    the nearest *other* point of ``points``); ``tau`` is 1.5 x the mean nearest-neighbour
    spacing of the reference; pairs with a *distance* (not its square: a squared length
    cannot be compared with a length) of ``tau`` or more are left out; and the square root
    of the mean squared distance is returned, in metres, so that it is an RMS.

    Why it is loose: every pair it counts is closer than ``tau``, so the value can never
    exceed ``tau`` (about 1.5 point spacings) however wrong the cloud is; a cloud shifted
    by centimetres gives a small "RMS" over the few pairs that still meet, and NaN when
    none do.
    """
    P = check_points(points, "points", min_points=2)
    own = reference_points is None
    R = P if own else check_points(reference_points, "reference_points", min_points=2)
    tree = cKDTree(R)
    k = 2 if own else 1
    d, _ = tree.query(P, k=k)
    d = d[:, -1] if own else d
    spacing = cKDTree(R).query(R, k=2)[0][:, 1].mean()
    keep = d < tau_factor * spacing
    return float(np.sqrt(np.mean(d[keep] ** 2))) if keep.any() else float("nan")


def centre_distances_m(centres) -> np.ndarray:
    """DC of each cloud of one test: distance of its centre to the test's mean centre (m)."""
    C = check_points(centres, "centres", min_points=1)
    return np.linalg.norm(C - C.mean(0), axis=1)


# ----------------------------------------------------------------------- tables
def summarise(values) -> "pd.DataFrame":  # noqa: F821
    """RV (max - min), SD (sample, ddof=1), median and mean of each column.

    ``values``: a DataFrame (or a dict of 1-D arrays) with one row per cloud; the column
    names carry their units (``"angle_deg"``, ``"rms_mm"``). Returns a DataFrame indexed by
    :data:`STATS` with the same columns.
    """
    import pandas as pd

    df = pd.DataFrame(values)
    if len(df) == 0:
        raise ValueError("summarise needs at least one row")
    out = pd.DataFrame({"RV": df.max() - df.min(), "SD": df.std(ddof=1) if len(df) > 1
                        else df.iloc[0] * np.nan, "Median": df.median(), "Mean": df.mean()}).T
    return out.loc[list(STATS)]


def offset_table(static, dynamic) -> "pd.DataFrame":  # noqa: F821
    """The paper's |Offset|: ``|summarise(dynamic) - summarise(static)|`` per statistic."""
    a, b = summarise(static), summarise(dynamic)
    cols = [c for c in a.columns if c in b.columns]
    return (b[cols] - a[cols]).abs()


def plane_table(static, dynamic, dynamic_icp=None) -> "pd.DataFrame":  # noqa: F821
    """tab:boxrecon's layout: rows RV / SD / Median / Mean, column groups Static test,
    Dynamic test (and Dynamic test with ICP), |Offset| (and |Offset| with ICP); columns
    ``Angle (deg)`` and ``RMS (mm)`` from per-cloud frames with ``angle_deg`` / ``rms_mm``."""
    import pandas as pd

    cols = {"angle_deg": "Angle (deg)", "rms_mm": "RMS (mm)"}

    def pick(df):
        return pd.DataFrame(df)[list(cols)].rename(columns=cols)

    parts = {"Static test": summarise(pick(static)), "Dynamic test": summarise(pick(dynamic)),
             "|Offset|": offset_table(pick(static), pick(dynamic))}
    if dynamic_icp is not None:
        parts["Dynamic test with ICP"] = summarise(pick(dynamic_icp))
        parts["|Offset| with ICP"] = offset_table(pick(static), pick(dynamic_icp))
    return pd.concat(parts, axis=1)


_HEMI_ITEMS = {"centre_x_mm": "Center point(x)", "centre_y_mm": "Center point(y)",
               "centre_z_mm": "Center point(z)", "radius_mm": "Radius", "rms_mm": "RMS",
               "dc_mm": "DC"}


def hemisphere_table(static, dynamic, dynamic_icp=None) -> "pd.DataFrame":  # noqa: F821
    """tab:hemisphererecon's layout (mm): rows (test, item), columns RV / SD / Median / Mean.

    Per-cloud frames need ``centre_x_mm, centre_y_mm, centre_z_mm, radius_mm, rms_mm,
    dc_mm``; |Offset| rows are ``|stat(dynamic) - stat(static)|``.
    """
    import pandas as pd

    def pick(df):
        return pd.DataFrame(df)[list(_HEMI_ITEMS)].rename(columns=_HEMI_ITEMS)

    tests = {"Static test": summarise(pick(static)), "Dynamic test": summarise(pick(dynamic)),
             "|Offset|": offset_table(pick(static), pick(dynamic))}
    if dynamic_icp is not None:
        tests["Dynamic test with ICP"] = summarise(pick(dynamic_icp))
        tests["|Offset| with ICP"] = offset_table(pick(static), pick(dynamic_icp))
    out = pd.concat({k: v.T for k, v in tests.items()})
    out.columns = [f"{c} (mm)" for c in out.columns]
    return out


# ------------------------------------------------------------- object extraction
def crop_points(points, box_min, box_max) -> np.ndarray:
    """Index of the points inside the axis-aligned box [box_min, box_max] (same frame)."""
    P = check_points(points, "points")
    lo, hi = np.asarray(box_min, float), np.asarray(box_max, float)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise ValueError(f"crop box must be two (3,) corners with max > min, got {lo}, {hi}")
    return np.flatnonzero(np.all((P >= lo) & (P <= hi), axis=1))


def _components(P, link_m):
    """Connected components of the points at ``link_m`` (linked on a link_m/2 voxel grid)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ijk = np.floor(P / (link_m / 2)).astype(np.int64)
    _, first, inv = np.unique(ijk, axis=0, return_index=True, return_inverse=True)
    V = P[first]
    pairs = cKDTree(V).query_pairs(link_m, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(V), len(V)))
    _, lab_v = connected_components(g, directed=False)
    return lab_v[inv.reshape(-1)]


def _planes(P, rng, dist, min_points, max_planes=3):
    """Up to ``max_planes`` planes found one after the other: [(index into P, fit)]."""
    out, rest = [], np.arange(len(P))
    for _ in range(max_planes):
        if len(rest) < min_points:
            break
        inl = fit_plane_ransac(P[rest], rng, dist, n_iter=300)
        if len(inl) < min_points:
            break
        lab = _components(P[rest[inl]], 3 * dist)
        inl = inl[lab == np.bincount(lab).argmax()]  # one connected patch
        if len(inl) < min_points:
            break
        out.append((rest[inl], fit_plane(P[rest[inl]])))
        rest = np.delete(rest, inl)
    return out


def extract_object(points, kind: str, *, crop=None, viewpoint=(0.0, 0.0, 0.0),
                   plane_dist_m: float = 0.004, link_m: float = 0.006,
                   min_points: int = 50, seed: int = 0) -> np.ndarray:
    """Index of the object's points: support-plane removal, clustering, optional crop.

    Steps: (1) ``crop`` = ``(box_min, box_max)`` keeps a manual box (same frame as
    ``points``); (2) planes are found by seeded RANSAC (``plane_dist_m``), each kept as
    one connected patch. ``kind="sphere"``: the largest plane is the support surface; it
    and everything on its far side from ``viewpoint`` (the camera: the origin of a
    camera-frame cloud) are removed, and of the four largest connected clusters
    (``link_m``) left the roundest (plane RMS / sphere RMS, so a box beside the sphere is
    not taken for it) is the object. ``kind="plane"`` (a box's top face): the support is the plane farthest
    from ``viewpoint`` among those parallel to it (5 deg), and the top face is the nearest
    parallel patch at least 1 cm above it; with a ``crop`` and a single plane in it, that
    plane is taken as the face.

    Parameters
    ----------
    points : (N, 3) float64, metres, any frame (camera frame for the default ``viewpoint``)
    kind : "plane" or "sphere"

    Raises
    ------
    ValueError
        Bad input, unknown kind, or no object found (the message says at which step).
    """
    if kind not in ("plane", "sphere"):
        raise ValueError(f"kind must be 'plane' or 'sphere', got {kind!r}")
    P = check_points(points, "points", min_points=min_points)
    idx = np.arange(len(P)) if crop is None else crop_points(P, *crop)
    if len(idx) < min_points:
        raise ValueError(f"only {len(idx)} points inside the crop box (< {min_points})")
    rng = np.random.default_rng(seed)
    vp = np.asarray(viewpoint, float)
    planes = _planes(P[idx], rng, plane_dist_m, min_points)
    if kind == "plane":
        if not planes:
            raise ValueError("no plane found: is the box's top face in view?")
        height = [abs(vp @ f.normal - f.offset_m) for _, f in planes]  # distance to viewpoint
        sup = int(np.argmax(height))
        nsup = planes[sup][1].normal
        above = [(height[sup] - height[i], i) for i, (_, f) in enumerate(planes)
                 if i != sup and normal_angle_deg(f.normal, nsup) < 5.0
                 and height[sup] - height[i] > 0.01]
        if above:
            return idx[planes[min(above)[1]][0]]
        if crop is not None and len(planes) == 1:
            return idx[planes[0][0]]
        raise ValueError("no face found above the support plane: is the box in view? "
                         "(a crop around the face alone also works)")
    if planes:
        n, d = planes[0][1].normal, planes[0][1].offset_m
        side = np.sign(vp @ n - d) or 1.0
        idx = idx[side * (P[idx] @ n - d) > plane_dist_m]
    if len(idx) < min_points:
        raise ValueError(f"only {len(idx)} points left above the support plane "
                         f"(< {min_points}): is the object in view?")
    lab = _components(P[idx], link_m)
    counts = np.bincount(lab)
    big = [k for k in np.argsort(counts)[::-1][:4] if counts[k] >= min_points]
    if not big:
        raise ValueError(f"only {counts.max()} object points found (< {min_points})")
    return idx[lab == big[int(np.argmax([_roundness(P[idx[lab == k]]) for k in big]))]]


def _roundness(P) -> float:
    """How much better a sphere fits than a plane (plane RMS / sphere RMS): ~1 for a flat
    patch (a box top, a stray board), large for a cap; 0 when no sphere fits."""
    try:
        return fit_plane(P).rms_m / max(fit_sphere(P).rms_m, 1e-12)
    except ValueError:
        return 0.0


def camera_in_frame(mode: str, X, T_base_flange) -> np.ndarray:
    """T_frame_cam of the frame in which a verification object stays put.

    eye-in-hand (camera on the flange, object on the table): the base frame,
    ``T_base_cam = T_base_flange @ X``; eye-to-hand (fixed camera, object carried by the
    flange): the flange frame, ``T_flange_cam = inv(T_base_flange) @ X``.
    """
    from .transforms import check_transform, invert_transform

    X = check_transform(X, "X")
    A = check_transform(T_base_flange, "T_base_flange")
    if mode == "eye-in-hand":
        return A @ X
    if mode == "eye-to-hand":
        return invert_transform(A) @ X
    raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")

