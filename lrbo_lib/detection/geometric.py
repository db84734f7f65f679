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

import time

import numpy as np
from scipy.spatial import cKDTree

from ..pointcloud import find_planes, stride_subsample, voxel_down
from ..transforms import check_points
from .boxfit import MAX_POINTS, fit_base_box
from .result import BaseCandidate, Detection

__all__ = ["detect_base_geometric", "detect_box_geometric", "detect_rois",
           "shape_signature_score", "radius_profile", "UR5E_RADIUS_PROFILE"]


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
                          rng: np.random.Generator | None = None) -> Detection:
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
    Detection with candidates sorted best first; ``ok`` is False with a reason
    when no support plane or no base-like cylinder is found.
    """
    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    rng = rng if rng is not None else np.random.default_rng(0)
    Pd, _ = voxel_down(P, voxel_m)
    planes = find_planes(voxel_down(Pd, 2 * voxel_m)[0], rng)
    if not planes:
        return Detection(False, "no support plane found: is the base's table in view?",
                         time_s=time.perf_counter() - t0, detector="geometric")
    cands = []
    hp, rp = radius_profile_m
    for pl in planes:
        n, d = pl[:3], pl[3]
        h = Pd @ n + d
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
        return Detection(False, "base not visible: no base-sized cylinder on any "
                         "support plane", planes=planes, time_s=time.perf_counter() - t0,
                         detector="geometric")
    cands = [c for c in cands if c[0] > 0]
    if not cands:
        return Detection(False, "base not visible: no base-like solid of revolution on "
                         "any support plane", planes=planes, time_s=time.perf_counter() - t0,
                         detector="geometric")
    cands.sort(key=lambda c: -c[0])
    out = [BaseCandidate(centre, n, np.zeros(0, int), float(score), np.concatenate([n, [d]]),
                         quality={"n_band_points": int(nb)})
           for score, centre, n, d, nb in cands[:max_candidates]]
    for c, roi in zip(out, detect_rois(P, out, roi_radius_m, roi_height_m, min_height_m)):
        c.roi_index = roi
    return Detection(True, "", out, planes, time.perf_counter() - t0, "geometric")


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
        centre, normal = np.asarray(c.centre_cam, float), np.asarray(c.normal_cam, float)
        # a cheap pass over the whole cloud (1 mm of slack for rounding), then the exact
        # test on the few points left: most of a cloud is the table, below min_height_m
        h0 = P @ normal - centre @ normal
        near = np.flatnonzero((h0 > min_height_m - 1e-3) & (h0 < roi_height_m + 1e-3))
        rel = P[near] - centre
        h = rel @ normal
        radial = np.linalg.norm(rel - h[:, None] * normal, axis=1)
        out.append(near[(h > min_height_m) & (h < roi_height_m) & (radial < roi_radius_m)])
    return out


def detect_box_geometric(points_cam, joints_rad, robot: str = "ur5e", *,
                         min_coverage: float = 0.25) -> Detection:
    """The geometric circle detector's best candidate with the learned detector's box fit.

    The baseline of benchmarks/detection.py: :func:`detect_base_geometric` (which needs the
    joints for the base's radius profile), its highest circle score becomes the box guess,
    and the box is accepted when the model coverage reaches ``min_coverage``.
    ``score`` = min(1, coverage / 0.5).
    """
    from ..boxes import points_in_box
    from ..robots import get_robot, reference_cloud

    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    rob = get_robot(robot)
    model, _ = reference_cloud(rob, joints_rad)
    base, _ = reference_cloud(rob, joints_rad, links=rob.reference_links[:2])
    radial = np.linalg.norm(model[:, :2], axis=1)
    det = detect_base_geometric(P, radius_profile_m=radius_profile(base),
                                roi_radius_m=float(radial.max()) + 0.03,
                                roi_height_m=float(model[:, 2].max()) + 0.03, max_candidates=8)
    if not det.ok or not det.candidates:
        return Detection(False, det.reason or "base not found", time_s=time.perf_counter() - t0,
                         detector="geometric-box")
    c = max(det.candidates, key=lambda c: c.score)
    plane = max(det.planes, key=lambda p: abs(p[:3] @ c.normal_cam)) if det.planes else None
    fit = fit_base_box(P[stride_subsample(len(P), MAX_POINTS)], c.centre_cam + 0.05 * c.normal_cam,
                       rob.name, plane=plane)
    if not fit.ok:
        return Detection(False, f"base not found: {fit.reason}", time_s=time.perf_counter() - t0,
                         detector="geometric-box")
    cand = fit.candidate
    cand.score = min(1.0, cand.coverage / 0.5)
    cand.roi_index = np.flatnonzero(points_in_box(P, cand.box, margin_m=0.01))
    ok = cand.coverage >= min_coverage
    return Detection(ok, "" if ok else f"base not found: model coverage "
                     f"{cand.coverage:.2f} < {min_coverage}", [cand], [cand.plane],
                     time.perf_counter() - t0, "geometric-box")
