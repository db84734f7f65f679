"""Geometric robot-base detection: support plane, base-cylinder candidates, ROI.

The base of a UR arm is a vertical cylinder (r = 75.5 mm for the UR5e) standing on its
support plane. The detector

1. voxel-filters the cloud (5 mm),
2. finds up to three large planes by RANSAC and keeps those the camera sees from above,
3. cuts a band of points 1-22 cm above each plane, projects it on the plane and
   finds circles of the base's known silhouette radius r(h) by RANSAC (pairs of points define
   candidate centres; inliers must lie on the arc that faces the camera),
4. returns the candidates ranked by how well the circle fits, each with its ROI: the
   points above the plane inside a cylinder that contains the posed reference model
   (base + shoulder + upper arm at the capture's θ1, θ2) whatever the unknown yaw.

Which candidate is really the robot is decided by registration (a clutter cylinder
has no shoulder and upper arm to match). All inputs and outputs are in metres, in
the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .transforms import check_points

__all__ = ["BaseCandidate", "DetectionResult", "detect_base_geometric", "detect_rois",
           "shape_signature_score", "voxel_down",
           "radius_profile", "UR5E_RADIUS_PROFILE"]


@dataclass
class BaseCandidate:
    """One hypothesis for the robot base.

    centre_cam : (3,) base origin (axis foot on the support plane), camera frame, m
    normal_cam : (3,) support-plane normal pointing up (towards the camera side)
    roi_index : (M,) int indices into the input cloud of the ROI points
    score : number of band points on the fitted circle arc (higher is better)
    """

    centre_cam: np.ndarray
    normal_cam: np.ndarray
    roi_index: np.ndarray
    score: float
    n_band_points: int


@dataclass
class DetectionResult:
    ok: bool
    reason: str
    candidates: list = field(default_factory=list)
    planes: list = field(default_factory=list)  # (4,) [n, d] with n.p + d = 0, d > 0
    time_s: float = 0.0


def voxel_down(points, voxel_m: float):
    """Voxel-grid filter; returns (points (K, 3), index of one input point per voxel (K,))."""
    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0:
        return P.copy(), np.zeros(0, dtype=np.int64)
    ijk = np.floor(P / voxel_m).astype(np.int64)
    ijk -= ijk.min(0)
    dims = ijk.max(0) + 1
    keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, idx = np.unique(keys, return_index=True)
    return P[idx], idx


def _fit_plane_ransac(P, rng, dist, n_iter=400, n_eval=3000):
    """Deterministic (seeded) RANSAC plane: returns the inlier index of the best plane."""
    n = len(P)
    ev = P if n <= n_eval else P[rng.choice(n, n_eval, replace=False)]
    tri = P[rng.integers(0, n, size=(n_iter, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-9
    normals, tri = normals[good] / norm[good, None], tri[good]
    if len(normals) == 0:
        return np.zeros(0, dtype=np.int64)
    d = -np.einsum("ij,ij->i", normals, tri[:, 0])
    counts = (np.abs(ev @ normals.T + d) < dist).sum(0)
    best = int(np.argmax(counts))
    nrm, off = normals[best], d[best]
    for _ in range(2):  # least-squares polish on all inliers
        inl = np.flatnonzero(np.abs(P @ nrm + off) < dist)
        if len(inl) < 3:
            break
        c = P[inl].mean(0)
        nrm = np.linalg.svd(P[inl] - c, full_matrices=False)[2][2]
        off = -nrm @ c
    return np.flatnonzero(np.abs(P @ nrm + off) < dist)


def _planes(P, rng, max_planes=3, dist=0.006, min_frac=0.05):
    out = []
    remaining = np.arange(len(P))
    for _ in range(max_planes):
        if len(remaining) < 500:
            break
        inl = _fit_plane_ransac(P[remaining], rng, dist)
        if len(inl) < max(150, min_frac * len(P)):
            break
        Q = P[remaining[inl]]
        c = Q.mean(0)
        n = np.linalg.svd(Q - c, full_matrices=False)[2][2]
        d = -n @ c
        if d < 0:  # orient so that the camera (origin) is on the positive side
            n, d = -n, -d
        dup = any(abs(n @ o[:3]) > np.cos(np.radians(4)) and abs(d - o[3]) < 0.04 for o in out)
        if not dup:
            out.append(np.concatenate([n, [d]]))
        remaining = np.delete(remaining, inl)
    return out


def _refine_circle(xy, r, c0):
    from scipy.optimize import least_squares

    sol = least_squares(lambda c: np.linalg.norm(xy - c, axis=1) - r, c0, loss="soft_l1",
                        f_scale=0.003)
    return sol.x


def _ransac_circles(xy, radii, cam_xy, rng, *, n_iter=150, tol=0.005, max_circles=8,
                    min_inliers=25):
    """Circles through 2D points whose expected distance to the axis is ``radii`` (per point).

    The base is a solid of revolution, so a point at height h lies at a known distance
    r(h) from the axis. Pairs of points 3-14 cm apart give two candidate centres (the
    intersections of their circles); only the one on the far side from the camera is
    kept, since the camera sees the near side. Inliers must lie on the camera-facing
    arc, and points well inside r(h) count against a circle (the camera cannot see
    into a solid base). Returns [(score, centre (2,)), ...] with
    score = inliers - 2 x inside points.
    """
    tree = cKDTree(xy)
    alive = np.ones(len(xy), bool)
    out = []
    rmax = float(np.max(radii))
    for _ in range(max_circles):
        ids = np.nonzero(alive)[0]
        if len(ids) < min_inliers:
            break
        first = rng.choice(ids, size=n_iter)
        nbs = tree.query_ball_point(xy[first], 1.9 * rmax)
        centres = []
        for i, nb in zip(first, nbs):
            if len(nb) < 2:
                continue
            j = nb[rng.integers(len(nb))]
            if not alive[j]:
                continue
            chord = xy[j] - xy[i]
            L = np.linalg.norm(chord)
            if L < 0.03:
                continue
            ri, rj = radii[i], radii[j]
            a = (ri * ri - rj * rj + L * L) / (2 * L)
            h2 = ri * ri - a * a
            if h2 < 0:
                continue
            u = chord / L
            m = xy[i] + a * u
            perp = np.array([-u[1], u[0]]) * np.sqrt(h2)
            c1, c2 = m + perp, m - perp
            centres.append(c1 if np.linalg.norm(c1 - cam_xy) > np.linalg.norm(c2 - cam_xy)
                           else c2)
        if not centres:
            break
        C = np.asarray(centres)
        pts, rr = xy[ids], radii[ids]
        D = np.linalg.norm(pts[None, :, :] - C[:, None, :], axis=2)
        to_cam = cam_xy - C
        to_cam /= np.linalg.norm(to_cam, axis=1, keepdims=True)
        front = np.einsum("kij,kj->ki", pts[None] - C[:, None], to_cam) > -0.3 * rr
        good = (np.abs(D - rr) < tol) & front
        # a solid of revolution hides its inside: points well inside r(h) refute it
        inside = D < rr - 2.5 * tol
        counts = good.sum(1) - 2 * inside.sum(1)
        k = int(np.argmax(counts))
        if good[k].sum() < min_inliers:
            break
        inl = ids[good[k]]
        c = _refine_circle(xy[inl], radii[inl], C[k])
        dist = np.linalg.norm(xy[ids] - c, axis=1)
        n_inl = int(np.sum(np.abs(dist - radii[ids]) < tol))
        n_in = int(np.sum(dist < radii[ids] - 2.5 * tol))
        out.append((n_inl - 2 * n_in, c))
        alive[np.linalg.norm(xy - c, axis=1) < rmax + 0.03] = False
    return out


#: UR5e base + shoulder silhouette radius (m) against height above the mount (m).
UR5E_RADIUS_PROFILE = (np.array([0.005, 0.025, 0.045, 0.065, 0.085, 0.2]),
                       np.array([0.0755, 0.074, 0.068, 0.062, 0.058, 0.058]))


def radius_profile(model_base, h_max=0.22, bin_m=0.01):
    """Silhouette radius of a base model against height: (heights, radii) arrays."""
    z = model_base[:, 2]
    r = np.linalg.norm(model_base[:, :2], axis=1)
    hs, rs = [], []
    for lo in np.arange(0.0, h_max, bin_m):
        sel = (z >= lo) & (z < lo + bin_m)
        if sel.sum() > 20:
            hs.append(lo + bin_m / 2)
            rs.append(np.percentile(r[sel], 70))
    from scipy.ndimage import median_filter

    return np.asarray(hs), median_filter(np.asarray(rs), size=3, mode="nearest")


def detect_base_geometric(points_cam, *, radius_profile_m=UR5E_RADIUS_PROFILE,
                          roi_radius_m: float = 0.3, roi_height_m: float = 0.75,
                          max_candidates: int = 4, voxel_m: float = 0.005,
                          min_height_m: float = 0.01,
                          rng: np.random.Generator | None = None) -> DetectionResult:
    """Find robot-base candidates in a raw cloud.

    Parameters
    ----------
    points_cam : (N, 3) float64, metres, camera frame
    radius_profile_m : (heights, radii) of the base silhouette against height above
        the support plane, metres (see :func:`radius_profile`)
    roi_radius_m, roi_height_m : size of the ROI cylinder around the base axis; the
        pipeline sets them from the posed reference model.
    min_height_m : ROI points must be this far above the support plane (drops the
        noisy table surface).
    rng : randomness for RANSAC (default: seeded 0, so results are repeatable)

    Returns
    -------
    DetectionResult with candidates sorted best first; ``ok`` is False with a reason
    when no support plane or no base-like cylinder is found.
    """
    import time

    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    rng = rng if rng is not None else np.random.default_rng(0)
    Pd, idx_d = voxel_down(P, voxel_m)
    planes = _planes(voxel_down(Pd, 2 * voxel_m)[0], rng)
    if not planes:
        return DetectionResult(False, "no support plane found: is the base's table in view?",
                               time_s=time.perf_counter() - t0)
    cands = []
    for pl in planes:
        n, d = pl[:3], pl[3]
        h = Pd @ n + d
        hp, rp = radius_profile_m
        band = (h > 0.01) & (h < hp[-1])
        if band.sum() < 30:
            continue
        bidx = np.nonzero(band)[0]
        if len(bidx) > 4000:
            bidx = np.sort(rng.choice(bidx, 4000, replace=False))
        band = np.zeros(len(Pd), bool)
        band[bidx] = True
        radii = np.interp(h[band], hp, rp)
        a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        xy = np.stack([Pd[band] @ a, Pd[band] @ b], 1)
        cam_xy = np.zeros(2)  # the camera (origin) projects to (0, 0)
        for n_inl, c in _ransac_circles(xy, radii, cam_xy, rng):
            centre = c[0] * a + c[1] * b - d * n  # on the plane
            cands.append((n_inl, centre, n, d, n_inl))
    if not cands:
        return DetectionResult(False, "base not visible: no base-sized cylinder on any "
                               "support plane", planes=planes, time_s=time.perf_counter() - t0)
    cands = [c for c in cands if c[0] > 0]
    if not cands:
        return DetectionResult(False, "base not visible: no base-like solid of revolution on "
                               "any support plane", planes=planes, time_s=time.perf_counter() - t0)
    cands.sort(key=lambda c: -c[0])
    out = [BaseCandidate(centre, n, np.zeros(0, int), float(score), nb)
           for score, centre, n, d, nb in cands[:max_candidates]]
    for c, roi in zip(out, detect_rois(P, out, roi_radius_m, roi_height_m, min_height_m)):
        c.roi_index = roi
    return DetectionResult(True, "", out, planes, time.perf_counter() - t0)


def shape_signature_score(points_cam, candidate, roi_index, model_base, *, cell_m=0.02,
                          roi_radius_m=0.3, roi_height_m=0.75) -> float:
    """Yaw-invariant check that a candidate's ROI looks like the posed reference model.

    Points are binned by (height above the plane, distance from the axis); the score
    is (fraction of ROI points in cells the model occupies) x (fraction of model cells
    that hold ROI points). A clutter cylinder has no shoulder or upper arm and scores low.
    """
    nh, nr = int(np.ceil(roi_height_m / cell_m)), int(np.ceil(roi_radius_m / cell_m))
    mh = np.clip((model_base[:, 2] / cell_m).astype(int), 0, nh - 1)
    mr = np.clip((np.linalg.norm(model_base[:, :2], axis=1) / cell_m).astype(int), 0, nr - 1)
    occ = np.zeros((nh, nr), bool)
    occ[mh, mr] = True
    from scipy.ndimage import binary_dilation

    occ_d = binary_dilation(occ)
    rel = np.asarray(points_cam)[roi_index] - candidate.centre_cam
    h = rel @ candidate.normal_cam
    r = np.linalg.norm(rel - h[:, None] * candidate.normal_cam, axis=1)
    ih = np.clip((h / cell_m).astype(int), 0, nh - 1)
    ir = np.clip((r / cell_m).astype(int), 0, nr - 1)
    if len(ih) == 0:
        return 0.0
    fit = float(np.mean(occ_d[ih, ir]))
    hit = np.zeros((nh, nr), bool)
    hit[ih, ir] = True
    cov = float(np.sum(hit & occ) / max(occ.sum(), 1))
    return fit * cov


def detect_rois(points_cam, candidates, roi_radius_m, roi_height_m, min_height_m=0.01):
    """ROI indices per candidate: points above its plane inside a cylinder about its axis."""
    P = np.asarray(points_cam, dtype=np.float64)
    out = []
    for c in candidates:
        rel = P - c.centre_cam
        h = rel @ c.normal_cam
        radial = np.linalg.norm(rel - h[:, None] * c.normal_cam, axis=1)
        out.append(np.nonzero((h > min_height_m) & (h < roi_height_m) &
                              (radial < roi_radius_m))[0])
    return out
