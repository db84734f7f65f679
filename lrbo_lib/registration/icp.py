"""lrbo's point-to-plane ICP and the support-plane (mounting surface) helpers.

ICP is Gauss-Newton point-to-plane with a Tukey kernel on a KD-tree of the model built
once, coarse to fine. It reports failure (``ok`` False with the reason) when a stage
finds too few correspondences, instead of stopping quietly. Late iterations move the
points by far less than the model's sample spacing, so :class:`NearestWithin` asks the
tree again only for the points whose nearest sample may have changed: the same
correspondences as a query of every point, at a fraction of the cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..pointcloud import kdtree, stride_subsample
from ..transforms import invert_transform, transform_points

__all__ = ["IcpResult", "refine_icp", "NearestWithin", "support_plane_points", "support_plane_model",
           "SUPPORT_MARGIN_M",
           "point_plane_jacobian", "gauss_newton_step", "se3_left_update", "MIN_ICP_MATCHES"]

#: fewer correspondences than this in an ICP iteration (6 unknowns) is a failure
MIN_ICP_MATCHES = 6
#: metres: a distance within this of a decision line is left to the KD-tree to decide
_EXACT_M = 1e-9


class NearestWithin:
    """The nearest model sample within ``bound_m`` of each point, over calls whose points
    move a little: the same answer as ``tree.query(p, distance_upper_bound=bound_m)``,
    without asking the tree again for most points.

    Each point's last query (at ``wide`` times the bound, two neighbours) gives its
    nearest distance d1 and second distance d2. A point that has since moved by m keeps its
    nearest sample while d1 + 2 m < d2 (the triangle inequality), and its distance to that
    sample then decides whether it is within the bound. A point with nothing within the
    wide bound stays unmatched while it has moved by less than the margin. Every other
    point, and every decision within 1 nm of its line, is asked of the tree. Call it with
    the same number of points each time (the same scan points, moved).
    """

    def __init__(self, tree, model, bound_m: float, wide: float = 2.0):
        self.tree, self.model = tree, model
        self.bound, self.wide = float(bound_m), float(wide) * float(bound_m)
        self.at = None
        self.n_asked = 0  # points asked of the tree, over all calls

    def __call__(self, p) -> tuple[np.ndarray, np.ndarray]:
        """(within the bound (N,) bool, index of the nearest sample (N,); only meaningful
        where within) for the points ``p`` (N, 3), in the model's frame."""
        n = len(p)
        if self.at is None or len(self.at) != n:
            self.at, self.d1, self.d2 = np.empty((n, 3)), np.empty(n), np.empty(n)
            self.j = np.empty(n, dtype=np.int64)
            ok, ask = np.zeros(n, dtype=bool), np.arange(n)
        else:
            dp = p - self.at
            moved = np.sqrt(np.einsum("ij,ij->i", dp, dp))
            has = np.isfinite(self.d1)
            second = np.where(np.isfinite(self.d2), self.d2, self.wide)
            same = has & (self.d1 + 2.0 * moved < second - _EXACT_M)
            none = ~has & (self.wide - moved > self.bound + _EXACT_M)
            r = np.full(n, np.inf)
            diff = p[same] - self.model[self.j[same]]
            r[same] = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            ok = r < self.bound - _EXACT_M
            ask = np.flatnonzero(~(none | ok | (same & (r > self.bound + _EXACT_M))))
        if len(ask):
            self.n_asked += len(ask)
            d, j = self.tree.query(p[ask], k=2, distance_upper_bound=self.wide)
            self.at[ask], self.d1[ask], self.d2[ask], self.j[ask] = p[ask], d[:, 0], d[:, 1], j[:, 0]
            ok[ask] = d[:, 0] < self.bound
            edge = ask[np.abs(d[:, 0] - self.bound) <= _EXACT_M]
            if len(edge):  # at the line: the tree's own comparison decides
                ok[edge] = np.isfinite(self.tree.query(p[edge], distance_upper_bound=self.bound)[0])
        return ok, self.j


@dataclass
class IcpResult:
    """T_cam_base after ICP; ``ok`` False (with ``reason``) when a stage ran out of
    correspondences, in which case ``T_cam_base`` is the last estimate before it."""

    T_cam_base: np.ndarray
    ok: bool
    reason: str
    n_matches: int
    iterations: int


def refine_icp(points_roi_cam, model_base, normals_base, T_cam_base_init, *,
               schedule=((0.02, 20), (0.008, 20), (0.004, 30)),
               tree: cKDTree | None = None, max_points: int = 3000,
               tol: float = 1e-5, stage_tol: float | None = 1e-4) -> IcpResult:
    """Coarse-to-fine point-to-plane ICP with a Tukey kernel.

    ``schedule`` lists (max correspondence distance in metres, iterations); the Tukey
    width equals the distance of each stage. Pass a prebuilt ``tree`` of
    ``model_base`` to reuse it across calls. At most ``max_points`` scan points are
    used (an even stride over the input). The last stage ends early once an update is
    below ``tol`` (norm of [rotation rad, translation m]: 10 um / 10 urad), every earlier
    stage, which a finer one refines, below ``stage_tol`` (None: ``tol``).
    """
    src = np.asarray(points_roi_cam, dtype=np.float64)
    if len(src) > max_points:  # deterministic stride subsample
        src = src[stride_subsample(len(src), max_points)]
    tree = tree or kdtree(model_base)
    T = invert_transform(T_cam_base_init)  # T_base_cam, estimated directly
    n_match, its = 0, 0
    last = len(schedule) - 1
    for stage, (dist, iters) in enumerate(schedule):
        step_tol = tol if stage == last or stage_tol is None else stage_tol
        nearest = NearestWithin(tree, model_base, dist)
        for _ in range(iters):
            p = transform_points(T, src)
            ok, j = nearest(p)
            n_match = int(ok.sum())
            if n_match < MIN_ICP_MATCHES:
                return IcpResult(invert_transform(T), False,
                                 f"ICP: only {n_match} scan points within {1000 * dist:.0f} mm "
                                 f"of the model (< {MIN_ICP_MATCHES})", n_match, its)
            its += 1
            jj = j[ok]
            p, n = p[ok], normals_base[jj]
            r = np.einsum("ij,ij->i", p - model_base[jj], n)
            w = (1.0 - np.minimum((r / dist) ** 2, 1.0)) ** 2  # Tukey biweight
            x = gauss_newton_step(point_plane_jacobian(p, n), r, w)
            T = se3_left_update(x) @ T
            if np.sqrt(x @ x) < step_tol:
                break
    return IcpResult(invert_transform(T), True, "", n_match, its)


def point_plane_jacobian(p, n, extra: int = 0) -> np.ndarray:
    """(N, 6 + extra) derivatives of point-to-plane residuals ``n . (p - q)`` with respect
    to a left update [rotation vector, translation] of the pose that maps to ``p``:
    [p x n, n]; ``extra`` trailing columns are left for the caller to fill."""
    J = np.empty((len(p), 6 + extra))
    J[:, 0] = p[:, 1] * n[:, 2] - p[:, 2] * n[:, 1]
    J[:, 1] = p[:, 2] * n[:, 0] - p[:, 0] * n[:, 2]
    J[:, 2] = p[:, 0] * n[:, 1] - p[:, 1] * n[:, 0]
    J[:, 3:6] = n
    return J


def gauss_newton_step(J, r, w, damping: float = 1e-9) -> np.ndarray:
    """The weighted Gauss-Newton update ``-(J^T W J + damping I)^-1 J^T W r``."""
    Jw = J * w[:, None]
    H = Jw.T @ J
    H.flat[:: H.shape[0] + 1] += damping
    return -np.linalg.solve(H, Jw.T @ r)


def se3_left_update(x) -> np.ndarray:
    """(4, 4) transform of an update ``x`` = [rotation vector (rad), translation (m), ...]
    (entries after the sixth are ignored): Rodrigues' formula, no scipy object."""
    w = np.asarray(x[:3], dtype=np.float64)
    T = np.eye(4)
    theta = float(np.sqrt(w @ w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        T[:3, :3] += K
    else:
        T[:3, :3] += np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / theta ** 2 * (K @ K)
    T[:3, 3] = x[3:6]
    return T


def support_plane_points(points_cam, planes_cam, T_cam_base, *, radius_m=(0.10, 0.35),
                         tol_m: float = 0.015, max_tilt_deg: float = 3.0,
                         max_offset_m: float = 0.01):
    """Scan points on the surface the base stands on, in an annulus around the base axis.

    A detected plane (``[n, d]``, camera frame, n.p + d = 0) is used only if it *is* the
    base's mounting surface under the current estimate ``T_cam_base``: its normal within
    ``max_tilt_deg`` of the base z axis and the base origin within ``max_offset_m`` of it.
    Returns (index into ``points_cam`` (K,), plane (4,)) or (empty, None).
    """
    P = np.asarray(points_cam, dtype=np.float64)
    z_axis, origin = T_cam_base[:3, 2], T_cam_base[:3, 3]
    for pl in planes_cam:
        if pl is None:
            continue
        n, d = np.asarray(pl[:3], dtype=np.float64), float(pl[3])
        if abs(n @ z_axis) < np.cos(np.radians(max_tilt_deg)) or abs(n @ origin + d) > max_offset_m:
            continue
        on = np.flatnonzero(np.abs(P @ n + d) < tol_m)  # on the plane, then in the annulus
        rel = P[on] - origin
        h = rel @ z_axis
        r = np.linalg.norm(rel - h[:, None] * z_axis, axis=1)
        return on[(r > radius_m[0]) & (r < radius_m[1])], np.concatenate([n, [d]])
    return np.zeros(0, dtype=np.int64), None


SUPPORT_MARGIN_M = 0.02  # the support-plane model reaches this far past the annulus's radii


def support_plane_model(radius_m=(0.10, 0.35), spacing_m: float = 0.005):
    """Grid points (base frame, z = 0) of the mounting surface annulus, widened by
    ``SUPPORT_MARGIN_M`` on both sides, and their normals (+z)."""
    reach = radius_m[1] + SUPPORT_MARGIN_M  # the square grid covers the widened outer edge
    g = np.arange(-reach, reach + spacing_m / 2, spacing_m)
    x, y = np.meshgrid(g, g)
    r = np.hypot(x, y)
    m = (r >= radius_m[0] - SUPPORT_MARGIN_M) & (r <= radius_m[1] + SUPPORT_MARGIN_M)
    pts = np.column_stack([x[m], y[m], np.zeros(m.sum())])
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1))
