"""Model box fit: place the base + shoulder + upper-arm-housing template on a cloud.

Shared by the learned detector's proposals and the geometric detector's box baseline.
The support plane is found by RANSAC around a guess (or given); in that plane's frame a
3-DOF (x, y, yaw) ICP of the template, from 12 yaws x 9 start positions (batched; the
coarse stage looks nearest points up on a voxel grid), places the model; the box is the
label box of :mod:`lrbo_lib.boxes` at that pose. All inputs and outputs are metres,
camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..boxes import OrientedBox, base_box
from ..pointcloud import axis_frame, fit_plane_ransac, kdtree, voxel_down
from ..transforms import make_transform, rotation_z
from .result import BaseCandidate

__all__ = ["BoxFit", "fit_base_box", "plane_near", "lift_axis_distance", "MAX_POINTS", "MAX_FIT_POINTS"]

#: clouds are stride-subsampled to at most this many points before the fit
MAX_POINTS = 30000
#: points the (x, y, yaw) fit uses at most
MAX_FIT_POINTS = 3000


@dataclass
class BoxFit:
    """Outcome of :func:`fit_base_box`: ``ok`` with the fitted candidate, or the reason."""

    ok: bool
    reason: str
    candidate: BaseCandidate | None = None


def lift_axis_distance(points, T_link):
    """Distance of ``points`` from the shoulder-lift axis (the y axis of the upper-arm
    link's frame ``T_link``, in the points' frame)."""
    d = points - T_link[:3, 3]
    d -= np.outer(d @ T_link[:3, 1], T_link[:3, 1])
    return np.linalg.norm(d, axis=1)


@lru_cache(maxsize=4)
def _template(robot_name: str):
    """Base + shoulder + upper-arm housing in the θ1-yawed base frame (θ1 = 0).

    The housing is the part of the upper arm within 6.2 cm of the shoulder-lift axis: a
    cylinder about that axis, the same for every θ2. Returns fine (5 mm) points and
    normals, coarse (1.5 cm) points, the label box at θ1 = 0, the fine points' part
    (0 base, 1 shoulder, 2 housing) and the indices of a 1 cm subset of the fine points.
    """
    from ..robots import get_robot, reference_cloud

    robot = get_robot(robot_name)
    q = np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0])
    P, N, part = [], [], []
    for k, link in enumerate(("base", "shoulder_link", "upper_arm_link")):
        p, n = reference_cloud(robot, q, spacing_m=0.005, links=(link,))
        if link == "upper_arm_link":  # the housing: within 6.2 cm of the lift axis
            keep = lift_axis_distance(p, robot.link_transforms(robot.reference_q(q))[link]) < 0.062
            p, n = p[keep], n[keep]
        P.append(p)
        N.append(n)
        part.append(np.full(len(p), k, np.int8))
    P, N, part = np.vstack(P), np.vstack(N), np.concatenate(part)
    coarse, _ = voxel_down(P, 0.015)
    _, cov_idx = voxel_down(P, 0.01)  # the points the coverage measures are taken on
    return P, N, coarse, base_box(robot, q), part, np.sort(cov_idx)


def plane_near(P, centre, rng, r_in=0.09, r_out=0.45):
    """Support plane around ``centre``: RANSAC on the surrounding points below it."""
    d = np.linalg.norm(P - centre, axis=1)
    ring = np.flatnonzero((d > r_in) & (d < r_out))
    if len(ring) < 60:
        return None
    Q = P[ring]
    best = None
    rest = np.arange(len(Q))
    for _ in range(3):  # the table, or failing that a wall: keep the plane under the base
        if len(rest) < 60:
            break
        inl = fit_plane_ransac(Q[rest], rng, 0.006, n_iter=200, n_eval=1500)
        if len(inl) < 40:
            break
        X = Q[rest[inl]]
        c = X.mean(0)
        n = np.linalg.svd(X - c, full_matrices=False)[2][2]
        if n @ (-c) < 0:
            n = -n
        h = (centre - c) @ n
        # the proposal (a point on the base) stands 1-25 cm above its support plane
        if 0.0 < h < 0.25 and (best is None or len(inl) > best[0]):
            best = (len(inl), n, -n @ c)
        rest = np.delete(rest, inl)
    return None if best is None else np.concatenate([best[1], [best[2]]])


def _rot2(yaw):
    return rotation_z(yaw)[:2, :2]


def _coverage(tmpl, tnrm, Rz, t, cam, obs_tree, tol=0.012, part=None):
    """Fraction of the camera-facing template surface with an observed point within tol.

    With ``part`` (template part ids) also returns the fraction per part (NaN for a part
    that does not face the camera).
    """
    R3 = np.eye(3)
    R3[:2, :2] = Rz
    tm = tmpl @ R3.T + np.array([t[0], t[1], 0.0])
    facing = np.einsum("ij,ij->i", tnrm @ R3.T, cam - tm) > 0
    if not facing.any():
        return 0.0 if part is None else (0.0, np.full(3, np.nan))
    hit = np.isfinite(obs_tree.query(tm[facing], distance_upper_bound=tol)[0])
    if part is None:
        return float(hit.mean())
    pf = part[facing]
    per = np.array([hit[pf == k].mean() if (pf == k).sum() >= 10 else np.nan for k in range(3)])
    return float(hit.mean()), per


def _yaw_angle(A, B, w):
    """Per batch, the 2D rotation angle and translation with B ~ R A + t (weights w).

    A, B : (Y, M, 2), w : (Y, M) 0/1; returns (Y,) angles, (Y, 2) translations.
    """
    sw = np.maximum(w.sum(1), 1e-9)[:, None]
    ca = np.einsum("ym,ymi->yi", w, A) / sw
    cb = np.einsum("ym,ymi->yi", w, B) / sw
    a, b = A - ca[:, None], B - cb[:, None]
    c = np.einsum("ym,ym->y", w, a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1])
    s = np.einsum("ym,ym->y", w, a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    ang = np.arctan2(s, c)
    R = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1),
                  np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
    return ang, cb - np.einsum("yij,yj->yi", R, ca)


def _to_template(obs, yaw, t):
    """Observed plane-frame points (M, 3) into the template frame for each (yaw, t): (Y, M, 3)."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    dx, dy = obs[None, :, 0] - t[:, None, 0], obs[None, :, 1] - t[:, None, 1]
    # R^T (o - t) with R = [[c, -s], [s, c]]
    return np.stack([c * dx + s * dy, -s * dx + c * dy,
                     np.broadcast_to(obs[None, :, 2], dx.shape)], -1)


STEP_M = 0.05


class _NearestGrid:
    """Nearest-template-point lookup on a voxel grid (a fast stand-in for a k-d tree in the
    coarse ICP stage). ``query`` returns (distance, index) like ``cKDTree.query``: the
    exact distance to the template point nearest the cell centre (an overestimate of the
    true nearest distance by at most ``res_m`` x sqrt(3)), inf and len(points) beyond
    ``margin_m`` or ``distance_upper_bound``."""

    def __init__(self, points, res_m=0.005, margin_m=0.06):
        self.points = np.asarray(points, dtype=np.float64)
        self.lo = self.points.min(0) - margin_m
        self.shape = np.ceil((self.points.max(0) + margin_m - self.lo) / res_m).astype(int) + 1
        self.res = res_m
        ijk = np.stack(np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij"), -1)
        centres = self.lo + (ijk.reshape(-1, 3) + 0.5) * res_m
        _, j = kdtree(self.points).query(centres, distance_upper_bound=margin_m)
        self.flat = j.astype(np.int64)  # len(points) where no template point is near
        self.padded = np.vstack([self.points, np.full((1, 3), np.inf)])

    def query(self, q, distance_upper_bound=np.inf):
        ijk = ((q - self.lo) * (1.0 / self.res)).astype(np.int64)  # q >= lo inside the grid
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=1) & np.all(q >= self.lo, axis=1)
        flat = (ijk[:, 0] * self.shape[1] + ijk[:, 1]) * self.shape[2] + ijk[:, 2]
        j = np.where(inside, self.flat[np.where(inside, flat, 0)], len(self.points))
        pts = self.padded[j]
        dist = np.sqrt(((q - pts) ** 2).sum(1))
        far = ~(dist <= distance_upper_bound)
        dist[far] = np.inf
        j[far] = len(self.points)
        return dist, j


@lru_cache(maxsize=4)
def _coarse_grid(robot_name: str):
    return _NearestGrid(_template(robot_name)[2])


@lru_cache(maxsize=4)
def _fine_tree(robot_name: str):
    return kdtree(_template(robot_name)[0])


def _fit_yaw_xy(obs, cam, robot, n_yaw=12, n_iter=8, n_fine=3):
    """(x, y, yaw) of the template on the observed plane-frame points ``obs``.

    Stage 1: point-to-point ICP on the coarse template from ``n_yaw`` starting yaws, all
    starts in one batch. Stage 2: point-to-plane ICP on the fine template from the best
    ``n_fine`` distinct starts, batched. The winner maximises (observed points explained)
    x (camera-facing model surface seen). Returns yaw, t (2,), rmse, coverage, frac.
    """
    tmpl, tnrm, coarse, _, part, cov_idx = _template(robot)
    oc = obs[:: max(1, len(obs) // 120)]
    tree_c = _coarse_grid(robot)
    # starts: n_yaw yaws x the guess, four points 5 cm and four 9 cm (diagonally) around it
    # (a guess several cm off the axis otherwise settles with the model half a radius away,
    # or on the housing)
    a, b = STEP_M, 0.9 * STEP_M * 2 / np.sqrt(2)
    off = np.array([[0.0, 0.0], [a, 0.0], [-a, 0.0], [0.0, a], [0.0, -a],
                    [b, b], [b, -b], [-b, b], [-b, -b]])
    yaw = np.repeat(np.linspace(0, 2 * np.pi, n_yaw, endpoint=False), len(off))
    t = np.tile(off, (n_yaw, 1))
    n_yaw = len(yaw)
    for tol in (0.05, 0.04, 0.03, 0.02, 0.02):
        o = _to_template(oc, yaw, t)
        dist, j = tree_c.query(o.reshape(-1, 3), distance_upper_bound=tol)
        w = np.isfinite(dist).reshape(n_yaw, -1).astype(np.float64)
        j = np.minimum(j, len(coarse) - 1).reshape(n_yaw, -1)
        new_yaw, new_t = _yaw_angle(coarse[j, :2], np.broadcast_to(oc[None, :, :2], o[..., :2].shape), w)
        keep = w.sum(1) >= 10
        yaw, t = np.where(keep, new_yaw, yaw), np.where(keep[:, None], new_t, t)
    dist = tree_c.query(_to_template(oc, yaw, t).reshape(-1, 3), distance_upper_bound=0.012)[0]
    frac0 = np.isfinite(dist).reshape(n_yaw, -1).mean(1)
    order = np.argsort(-frac0)
    pick = []
    for k in order:  # distinct starts only
        if all(abs((yaw[k] - yaw[m] + np.pi) % (2 * np.pi) - np.pi) > np.radians(20)
               or np.linalg.norm(t[k] - t[m]) > 0.02 for m in pick):
            pick.append(k)
        if len(pick) == n_fine:
            break
    yaw, t = yaw[pick].copy(), t[pick].copy()
    tree = _fine_tree(robot)
    of = obs[:: max(1, len(obs) // 700)]
    Y = len(pick)
    for tol in (0.02, 0.015, 0.01, 0.01, 0.008, 0.008)[:max(1, n_iter - 2)]:
        o = _to_template(of, yaw, t)
        dist, j = tree.query(o.reshape(-1, 3), distance_upper_bound=tol)
        w = np.isfinite(dist).reshape(Y, -1).astype(np.float64)
        j = np.minimum(j, len(tmpl) - 1).reshape(Y, -1)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        tx, ty = tmpl[j, 0], tmpl[j, 1]
        mx, my = c * tx - s * ty + t[:, None, 0], s * tx + c * ty + t[:, None, 1]
        nx = c * tnrm[j, 0] - s * tnrm[j, 1]
        ny = s * tnrm[j, 0] + c * tnrm[j, 1]
        nz = tnrm[j, 2]
        r = nx * (mx - of[None, :, 0]) + ny * (my - of[None, :, 1]) + nz * (tmpl[j, 2] - of[None, :, 2])
        J = np.stack([nx, ny, ny * (mx - t[:, None, 0]) - nx * (my - t[:, None, 1])], -1)
        Jw = J * w[..., None]
        H = Jw.transpose(0, 2, 1) @ J + 1e-9 * np.eye(3)
        g = np.einsum("ymi,ym->yi", Jw, r)
        good = (w.sum(1) >= 10) & (np.linalg.cond(H) < 1e8)
        dx = -np.linalg.solve(H, g[..., None])[..., 0]
        dx[~good] = 0.0
        t, yaw = t + dx[:, :2], yaw + dx[:, 2]
    obs_tree = kdtree(obs)
    ob = obs[:: max(1, len(obs) // 800)]
    dist = tree.query(_to_template(ob, yaw, t).reshape(-1, 3), distance_upper_bound=0.01)[0]
    dist = dist.reshape(Y, -1)
    frac = np.isfinite(dist).mean(1)
    ct, cn, cp = tmpl[cov_idx], tnrm[cov_idx], part[cov_idx]
    cov = np.array([_coverage(ct, cn, _rot2(yaw[k]), t[k], cam, obs_tree) for k in range(Y)])
    k = int(np.argmax(frac * cov))
    inl = dist[k][np.isfinite(dist[k])]
    rmse = float(np.sqrt(np.mean(inl ** 2))) if len(inl) else np.inf
    per_part = _coverage(ct, cn, _rot2(yaw[k]), t[k], cam, obs_tree, part=cp)[1]
    return float(yaw[k]), t[k].copy(), rmse, float(cov[k]), float(frac[k]), per_part


def fit_base_box(points_cam, centre_guess_cam, robot: str = "ur5e", *, plane=None,
                 rng=None, n_yaw: int = 12, n_iter: int = 8, seed_points_cam=None):
    """Fit the base box near ``centre_guess_cam`` (a point on or near the base).

    ``seed_points_cam`` (K, 3), optional: points believed to be on the base (a proposal);
    once the support plane is known, the start is taken from the lowest of them.

    Returns a :class:`BoxFit`: ``ok`` with a :class:`BaseCandidate` (box, plane, quality;
    ``score`` NaN and ``roi_index`` empty, for the caller to fill in), or ``ok`` False with
    the reason (no support plane under the guess, too few points above it).
    ``plane`` (4,) skips the plane search.
    """
    P = np.asarray(points_cam, dtype=np.float64)
    rng = rng if rng is not None else np.random.default_rng(0)
    g = np.asarray(centre_guess_cam, dtype=np.float64)
    if plane is None:
        plane = plane_near(P, g, rng)
        if plane is None:
            return BoxFit(False, "no support plane under the guess")
    n, d = plane[:3], plane[3]
    if seed_points_cam is not None:
        # the base's lowest 9 cm lie on the base cylinder: their centroid, moved back from
        # the camera by about the visible half-cylinder's centroid depth, is near the axis
        S = np.asarray(seed_points_cam, dtype=np.float64)
        h = S @ n + d
        low = S[(h > 0.005) & (h < 0.09)]
        if len(low) >= 5:
            g = low.mean(0)
            v = g - (g @ n) * n
            g = g + 0.045 * v / max(np.linalg.norm(v), 1e-9)
    foot = g - (g @ n + d) * n
    R = axis_frame(n)  # columns: plane x, y, up in the camera frame
    rel = (P - foot) @ R
    sel = (rel[:, 2] > 0.008) & (rel[:, 2] < 0.25) & (np.hypot(rel[:, 0], rel[:, 1]) < 0.26)
    obs = rel[sel]
    obs = obs[:: max(1, len(obs) // MAX_FIT_POINTS)]  # close views: plenty of points
    cam = -foot @ R  # camera centre in the plane frame
    box0 = _template(robot)[3]
    if len(obs) < 20:
        return BoxFit(False, f"only {len(obs)} points above the support plane near the guess "
                      "(< 20)")
    yaw, t, rmse, coverage, frac, per_part = _fit_yaw_xy(obs, cam, robot, n_yaw, n_iter)
    o = _to_template(obs, np.array([yaw]), t[None])[0]
    inside = (np.abs(o[:, 0]) < 0.085) & (np.abs(o[:, 1]) < 0.085) & (o[:, 2] < 0.245)
    near_t = np.isfinite(_fine_tree(robot).query(o[inside], distance_upper_bound=0.01)[0])
    quality = {"coverage": coverage, "coverage_base": per_part[0],
               "coverage_shoulder": per_part[1], "coverage_housing": per_part[2],
               "explained": frac, "box_explained": float(near_t.mean()) if len(near_t) else 0.0,
               "box_points": int(inside.sum()), "rmse_m": rmse,
               "range_m": float(np.linalg.norm(foot)),
               "view_cos": float(abs(n @ foot) / max(np.linalg.norm(foot), 1e-9))}
    T_cam_plane = make_transform(R, foot)
    T_plane_base = rotation_z(yaw)
    T_plane_base[:2, 3] = t
    box = OrientedBox(T_cam_plane @ T_plane_base @ box0.T_cam_box, box0.size_m)
    centre = foot + R[:, :2] @ t
    return BoxFit(True, "", BaseCandidate(centre, n.copy(), np.zeros(0, np.int64), float("nan"),
                                          np.asarray(plane, dtype=np.float64), box, quality))

