"""Consistency checks of a finished fit: evidence that the cloud or the joint state is
not what the pipeline assumed. Each returns numbers; the verdicts are gates in
:mod:`lrbo_lib.quality`.

* :func:`pixel_order_handedness`: in an organised cloud (points in pixel order, as cameras
  write them) x / z grows along each image row in the OpenCV convention; a mirrored
  (left-handed) cloud reverses it.
* :func:`mirror_fit`: the mirror image of the posed model, registered like the model; a
  mirrored cloud fits the mirrored model better.
* :func:`part_consistency`: the base alone and the upper arm alone, refined from the whole
  model's pose; their disagreement means the joints (θ1, θ2) do not belong to the cloud.
* :func:`elbow_bend`: θ3 read from the cloud, the final fit with the forearm's turn about
  the elbow freed; a θ3 that does not belong to the cloud pulls the whole fit with the
  forearm, which the forearm alone hardly shows.
* :func:`free_space_check`: the links the reference model leaves out (forearm, wrists),
  posed by the full joint state: where the sensor saw through the space they would fill,
  the joints do not belong to the cloud.
* :func:`predicted_error`: the 1-sigma error of X from the final fit's covariance.

All points are metres; ``points_cam`` in the camera frame, models in the base frame.
"""

from __future__ import annotations

import numpy as np

from .pointcloud import kdtree, stride_subsample
from .registration import (
    NearestWithin,
    coverage_score,
    prepare_yaw_model,
    refine_icp,
    register_yaw_search,
)
from .transforms import invert_transform, rotation_error_deg, rotation_z, transform_points

__all__ = ["pixel_order_handedness", "mirror_fit", "part_consistency", "base_link_yaw",
           "forearm_move", "elbow_axis", "elbow_bend",
           "free_space_check", "predicted_error"]


def pixel_order_handedness(points_cam, min_pairs: int = 2000) -> tuple[float, int]:
    """(share of evidence that the cloud is mirrored, number of same-row neighbour pairs).

    An organised cloud (points in pixel order, as cameras write them, rows top to bottom)
    in the OpenCV convention has x / z growing along each row and y / z growing from one
    row to the next. Negating x reverses the first, negating y the second; negating both is
    a half turn about z, still right-handed. The result is the share of same-row pairs
    whose x / z decreases, or its complement when most row changes run upwards: near 0
    right-handed, near 1 mirrored, NaN when the cloud is not organised (fewer than
    ``min_pairs`` same-row neighbour pairs). A left-handed cloud that is also written
    bottom row first cannot be told from a right-handed one: only the shape fit
    (:func:`mirror_fit`) can see that."""
    P = np.asarray(points_cam, dtype=np.float64)
    P = P[: 400_000]  # plenty of rows
    z = np.where(P[:, 2] > 0, P[:, 2], np.nan)  # points behind the camera give no pixel
    du, dv = np.diff(P[:, 0] / z), np.diff(P[:, 1] / z)
    finite = np.isfinite(du) & np.isfinite(dv) & (du != 0)
    if finite.sum() < min_pairs:
        return float("nan"), 0
    pitch = float(np.median(np.abs(du[finite])))
    same = finite & (np.abs(dv) < 0.05 * pitch) & (np.abs(du) < 3 * pitch)
    n = int(same.sum())
    if n < min_pairs or n < 0.3 * len(du):
        return float("nan"), n
    reversed_cols = float(np.mean(du[same] < 0))
    rows = finite & (np.abs(dv) > 0.5 * pitch)  # the jump to a later row
    if rows.sum() >= 10 and np.mean(dv[rows] < 0) > 0.5:  # rows run upwards: y negated
        return 1.0 - reversed_cols, n
    return reversed_cols, n


def mirror_fit(points_cam, centre_cam, normal_cam, model_base, normals_base, T_cam_base, *,
               tol_m: float = 0.005, voxel_m: float = 0.005,
               max_points: int = 2500, prepared=None) -> tuple[float, float]:
    """(score of the model at ``T_cam_base``, best score of the mirrored model).

    The mirrored model's best fit to the cloud is the model's best fit to the mirrored
    cloud (reflect both through a plane through the camera centre: distances and which
    side faces the camera are kept, and reflection times reflection is a rotation), so the
    cloud is reflected (camera x negated) and registered like the model, by a yaw search
    about the mirrored axis. Scores are fitness x coverage at ``tol_m`` after ICP, on at
    most ``max_points`` scan points and the model voxel-filtered at ``voxel_m``.
    ``prepared``: the model as :func:`lrbo_lib.registration.prepare_yaw_model` filters it
    (its fine voxel is used instead of ``voxel_m``), reused from the registration."""
    P = np.asarray(points_cam, dtype=np.float64)
    P = P[stride_subsample(len(P), max_points)]
    if prepared is None:
        prepared = prepare_yaw_model(model_base, normals_base, icp_voxel_m=voxel_m)
    flip = np.array([-1.0, 1.0, 1.0])
    Pm = P * flip
    res = register_yaw_search([(Pm, np.asarray(centre_cam) * flip,
                                np.asarray(normal_cam) * flip)], None, None, n_refine=1,
                              prepared=prepared, refine_max_points=1000,
                              refine_schedule=((0.03, 6), (0.012, 6), (0.006, 6)))
    M, N, tree = prepared.fine, prepared.fine_normals, prepared.fine_tree

    def score(T, pts):
        Tbc = invert_transform(T)
        return coverage_score(transform_points(Tbc, pts), M, N, Tbc[:3, 3], tree, tol_m)[0]

    return score(T_cam_base, P), score(res.T_cam_base, Pm)


def _yaw_about_base(T_a, T_b) -> float:
    """Signed rotation (deg) about the base z axis from pose T_a to pose T_b."""
    R = T_a[:3, :3].T @ T_b[:3, :3]
    return float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))


def part_consistency(points_cam, parts: dict, T_cam_base, *, yaw_range_deg: float = 40.0,
                     yaw_step_deg: float = 2.0, tol_m: float = 0.006,
                     max_points: int = 2000, cloud_cam=None) -> dict:
    """How far the base alone and the upper arm alone want to move from ``T_cam_base``.

    ``parts``: {"base", "base_shoulder", "upper_arm_link"}: (points, normals) of the posed
    reference model's parts (base frame), or (points, normals, KD-tree, T_base_part) with
    the points in the part's own frame, built from the robot's ``reference_links`` (the
    first one, the first two, the third; the last two are skipped when absent). Returns ``base_yaw_deg`` (the base link's best
    yaw offset about its axis, searched within +-``yaw_range_deg``; the UR5e base repeats
    every 90 deg, so offsets of multiples of 90 deg cannot be seen), ``base_yaw_gain``
    (its fitness gain over offset 0), ``base_yaw_fine_deg`` / ``base_yaw_sigma_deg`` (that
    offset refined from 0 and the grid's best by :func:`base_link_yaw`, its 1-sigma: a few
    degrees of θ1 error, which the grid's fitness hardly sees, turn the base link by
    about as much against the shoulder), and ``arm_rotation_deg`` / ``base_rotation_deg``
    (how far an ICP of the upper arm alone / of the base and shoulder alone turns away).
    ``cloud_cam``: the whole cloud at full density (its depth model applied), from which
    the fine yaw takes every point in the base link's cylinder (default: ``points_cam``)."""
    P = np.asarray(points_cam, dtype=np.float64)
    Tbc = invert_transform(T_cam_base)
    Pb = transform_points(Tbc, P)
    bm, bnrm, tree, T_base_bm = _part(parts["base"])
    top = float(transform_points(T_base_bm, bm)[:, 2].max())
    base_pts = P[(Pb[:, 2] > 0.005) & (Pb[:, 2] < top)]
    base_pts = base_pts[stride_subsample(len(base_pts), max_points)]
    out = {"base_yaw_deg": float("nan"), "base_yaw_gain": float("nan"),
           "base_yaw_fine_deg": float("nan"), "base_yaw_sigma_deg": float("nan"),
           "arm_rotation_deg": float("nan"), "base_rotation_deg": float("nan")}
    # into the base link's own frame (its axis is the base z axis)
    T_bm_cam = invert_transform(T_base_bm) @ Tbc
    low = transform_points(T_bm_cam, base_pts)
    if len(low) >= 100:
        def fit(y):
            return float(np.mean(tree.query(transform_points(rotation_z(np.radians(-y)), low),
                                            distance_upper_bound=tol_m)[0] < np.inf))

        # every 2 steps, then the two neighbours of the best (same answer, half the queries)
        yaws = list(np.arange(-yaw_range_deg, yaw_range_deg + 1e-9, 2 * yaw_step_deg))
        scores = {float(y): fit(y) for y in yaws}
        best = max(scores, key=scores.get)
        for y in (best - yaw_step_deg, best + yaw_step_deg):
            if abs(y) <= yaw_range_deg + 1e-9:
                scores[float(y)] = fit(y)
        best = max(scores, key=scores.get)
        out["base_yaw_deg"] = float(best)
        out["base_yaw_gain"] = float(scores[best] - scores.get(0.0, fit(0.0)))
        # the fine estimate, point-to-plane on the base link alone, from 0 and the grid's
        # best, on every base point at full density: its features are a small share
        dense = transform_points(T_bm_cam, P if cloud_cam is None else cloud_cam)
        rmax = float(np.hypot(bm[:, 0], bm[:, 1]).max()) + 0.01
        inside = ((dense[:, 2] > 0.005) & (dense[:, 2] < float(bm[:, 2].max()))
                  & (np.hypot(dense[:, 0], dense[:, 1]) < rmax))
        yaw, sigma = base_link_yaw(dense[inside], bm, bnrm, tree, starts_deg=(0.0, best))
        out["base_yaw_fine_deg"], out["base_yaw_sigma_deg"] = yaw, sigma
    for key, name, sel in (("arm_rotation_deg", "upper_arm_link", Pb[:, 2] > 0.2),
                           ("base_rotation_deg", "base_shoulder", Pb[:, 2] < 0.25)):
        if name not in parts:  # a robot whose reference_links have no separate upper arm
            continue
        M, N, tree, T_base_part = _part(parts[name])
        if sel.sum() >= 100:
            T0 = T_cam_base @ T_base_part  # T_cam_part
            # gated at degrees: 0.1 mm / 0.1 mrad is plenty
            icp = refine_icp(P[sel], M, N, T0, schedule=((0.02, 12), (0.008, 12)),
                             max_points=max_points // 2, tree=tree, tol=1e-4)
            if icp.ok:
                out[key] = float(rotation_error_deg(icp.T_cam_base, T0))
    return out


def forearm_move(points_cam, model_base, normals_base, tree, T_cam_base, *,
                 window_m: float = 0.008) -> float:
    """How much better the forearm alone fits than where the joint state puts it (mm): the
    part of its scan points' RMS point-to-plane residual (truncated at ``window_m``) that an
    ICP of the forearm alone, from ``T_cam_base``, removes, sqrt(before^2 - after^2); NaN
    when too few points. Noise alone leaves a few tenths of a mm (six parameters on
    thousands of points); a θ2/θ3 that does not belong to the cloud leaves the turn times the
    forearm's length (3 deg: ~10 mm at its end). A move the data leave loose (the forearm
    sliding along its axis) removes nothing, so it does not count."""
    P = np.asarray(points_cam, dtype=np.float64)
    if len(P) < 100:
        return float("nan")
    icp = refine_icp(P, model_base, normals_base, T_cam_base,
                     schedule=((window_m, 12), (window_m / 2, 12)), tree=tree,
                     max_points=len(P), tol=1e-4)
    if not icp.ok:
        return float("nan")

    def rms(T):
        q = transform_points(invert_transform(T), P)
        _, idx = tree.query(q)
        r = np.einsum("ij,ij->i", normals_base[idx], q - model_base[idx])
        return float(np.sqrt(np.mean(np.minimum(r * r, window_m ** 2))))

    before, after = rms(T_cam_base), rms(icp.T_cam_base)
    return float(1000 * np.sqrt(max(before ** 2 - after ** 2, 0.0)))


def elbow_axis(robot, q, link: str, parent: str):
    """(axis (3,), a point on it (3,)) in the base frame of the joint that turns ``link``
    against ``parent`` at joints ``q`` (UR: the elbow, forearm against upper arm), found
    by turning each joint a little; None when no joint does."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, dtype=np.float64)
    T0 = robot.link_transforms(q)
    for j in range(len(q)):
        dq = q.copy()
        dq[j] += 1e-6
        T1 = robot.link_transforms(dq)
        if np.abs(T1[parent] - T0[parent]).max() < 1e-12 < np.abs(T1[link] - T0[link]).max():
            a = Rotation.from_matrix(T1[link][:3, :3] @ T0[link][:3, :3].T).as_rotvec()
            return a / np.linalg.norm(a), T0[link][:3, 3].copy()
    return None


def elbow_bend(fine_cam, forearm_cam, table_cam, ref, T_cam_base, *, far_m: float = 0.1,
               min_far: int = 100, max_points: int = 1000,
               schedule=((0.008, 5), (0.004, 8)), inflation: float = 2.0) -> dict:
    """θ3 as the cloud reads it: the final fit once more with one more unknown, a turn of the
    forearm about its joint's axis (:func:`elbow_axis`, base frame), on the base ROI
    (``ref.model``), the forearm (``ref.forearm``, posed by ``ref.q_full``) and the mounting
    surface (base z = 0), from ``T_cam_base``. A θ3 that does not belong to the cloud pulls
    the whole fit with the forearm, which the forearm alone may hardly show (simulated: 3 deg
    moved X 6.3 mm at 1.0 m, the forearm alone 0.44 mm RMS).

    Returns ``elbow_bend_points``, the forearm points farther than ``far_m`` from the axis;
    ``elbow_bend_deg`` (the turn, θ3 read minus the joints') and its 1-sigma
    ``elbow_bend_sigma_deg`` (the Tukey sandwich times ``inflation``) where at least
    ``min_far`` are: the elbow's housing is round about the axis, so its points alone
    read the turn loosely and unreliably (NaN: not measured); and
    ``elbow_move_mm_per_deg``, how far the camera follows a turn of the forearm in the
    fit with θ3 held (mm of X per degree, from the linearised fit): what an unchecked θ3
    error does to X. All NaN without a forearm in the fit."""
    from .registration.covariance import tukey_sandwich_covariance
    from .registration.icp import gauss_newton_step, point_plane_jacobian, se3_left_update

    out = {"elbow_bend_points": 0, "elbow_bend_deg": float("nan"),
           "elbow_bend_sigma_deg": float("nan"), "elbow_move_mm_per_deg": float("nan")}
    fore = np.asarray(forearm_cam, dtype=np.float64)
    joint = (elbow_axis(ref.robot, ref.q_full, ref.forearm_links[0],
                        ref.robot.reference_links[-1])
             if len(fore) and ref.forearm_links and ref.q_full is not None else None)
    if joint is None:
        return out
    a, c = joint
    T = invert_transform(T_cam_base)  # T_base_cam, updated on the left as in refine_icp
    cam = T[:3, 3].copy()  # the camera centre in the base frame
    lever = np.linalg.norm(np.cross(transform_points(T, fore) - c, a), axis=1)
    out["elbow_bend_points"] = n_far = int(np.sum(lever > far_m))
    measured = n_far >= min_far
    sets = [np.asarray(x, dtype=np.float64) for x in (fine_cam, fore, table_cam)]
    sets = [x[stride_subsample(len(x), max_points)] for x in sets]
    FM, FN = ref.forearm
    K = _skew(a)
    bend, J, r = 0.0, None, None
    # unmeasured: one linearisation at the fit's pose gives the move per degree
    for dist, iters in schedule if measured else ((schedule[-1][0], 1),):
        near = (NearestWithin(ref.tree, ref.model, dist),
                NearestWithin(ref.forearm_tree(), FM, dist))
        for _ in range(iters):
            # the forearm's points turned back by the bend: q = c + R(-bend) (p - c)
            R = np.eye(3) - np.sin(bend) * K + (1.0 - np.cos(bend)) * (K @ K)
            p = [transform_points(T, x) for x in sets]
            qf = (p[1] - c) @ R.T + c
            (ok0, j0), (ok1, j1) = near[0](p[0]), near[1](qf)
            ok2 = np.abs(p[2][:, 2]) < dist
            n0, n1 = ref.normals[j0[ok0]], FN[j1[ok1]]
            n2 = np.broadcast_to([0.0, 0.0, 1.0], (int(ok2.sum()), 3))
            J = np.vstack([point_plane_jacobian(p[0][ok0], n0, 1),
                           point_plane_jacobian(p[1][ok1], n1 @ R, 1),
                           point_plane_jacobian(p[2][ok2], n2, 1)])
            J[:, 6] = 0.0
            J[len(n0):len(n0) + len(n1), 6] = -np.einsum("ij,ij->i", (qf[ok1] - c) @ K.T, n1)
            r = np.concatenate([np.einsum("ij,ij->i", p[0][ok0] - ref.model[j0[ok0]], n0),
                                np.einsum("ij,ij->i", qf[ok1] - FM[j1[ok1]], n1),
                                p[2][ok2, 2]])
            if len(n1) < 20 or len(r) < 50:
                return out
            if not measured:
                break
            x = gauss_newton_step(J, r, (1.0 - np.minimum((r / dist) ** 2, 1.0)) ** 2)
            T, bend = se3_left_update(x) @ T, bend + float(x[6])
            if np.sqrt(x @ x) < 1e-5:
                break
    w = (1.0 - np.minimum((r / dist) ** 2, 1.0)) ** 2
    H = (J * w[:, None]).T @ J
    G = np.hstack([-_skew(cam), np.eye(3)])  # a left update [w, t] moves it by w x cam + t
    try:  # how far the pose follows a turn of the forearm: d pose / d turn, per radian
        follow = -np.linalg.solve(H[:6, :6], H[:6, 6])
        var = tukey_sandwich_covariance(J, r, dist)[6, 6] * inflation ** 2 if measured else 0.0
    except np.linalg.LinAlgError:
        return out
    out["elbow_move_mm_per_deg"] = float(1000 * np.linalg.norm(G @ follow) * np.pi / 180)
    if measured:
        out["elbow_bend_deg"] = float(np.degrees(bend))
        out["elbow_bend_sigma_deg"] = float(np.degrees(np.sqrt(var))) if np.isfinite(var) \
            else float("inf")
    return out


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _turned(Q, x):
    """The points turned by x[0] about z, then shifted by (x[1], x[2]) in x / y."""
    c, s = np.cos(x[0]), np.sin(x[0])
    q = Q @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    q[:, :2] += x[1:]
    return q


def _plane_residuals(q, model, normals, tree, window_m, nearest=None):
    """Point-to-plane residuals of the points within ``window_m`` of the surface, their
    normals, and which points those are. ``nearest``: a :class:`NearestWithin` of the tree
    at ``window_m``, for a search that moves the same points a little each call."""
    if nearest is None:
        d, idx = tree.query(q, distance_upper_bound=window_m)
        hit = np.isfinite(d)
    else:
        hit, idx = nearest(q)
    n = normals[idx[hit]]
    return np.einsum("ij,ij->i", n, q[hit] - model[idx[hit]]), n, hit


def base_link_yaw(points_link, model, normals, tree, *, starts_deg=(0.0,),
                  window_m: float | None = None, iters: int = 20,
                  min_points: int = 100, tol: float = 1e-5) -> tuple[float, float]:
    """(yaw offset, its 1-sigma), degrees: how far the base link alone wants to turn about
    its own axis, by point-to-plane Gauss-Newton in (yaw, x, y) from each of
    ``starts_deg``; the answer with the lowest truncated cost (every point's squared
    residual, at most the window's square) is kept.

    ``points_link``: scan points on the base link, in the base link's frame (its axis is
    z); ``model`` / ``normals`` / ``tree``: the link's surface there. The sign is that of
    ``base_yaw_deg`` in :func:`part_consistency` (the model turned by +yaw fits best). Only
    surfaces whose normal has a part along the turn (the link's features, not its
    cylinder) carry the yaw; the sigma is the residual spread through the yaw's
    information (tilt and height held at the whole fit's), which leaves out correlated
    depth noise: gate on it with a floor. ``window_m``: the correspondence window, by
    default 3x the residuals' robust spread at the first start, within 4-15 mm (the depth
    noise grows with range, and a window narrower than the noise pulls the answer towards
    the start). On a base mostly hidden the cost is flat and a start far out can stay in
    its own minimum: starting at 0 as well keeps the nearer answer unless the far one fits
    better. Each start stops once a step is below ``tol`` (rad and m: 0.0006 deg, 10 um,
    far below the sigma), and a later start as soon as it comes within 50 ``tol`` of an
    earlier start's answer (the same minimum: the earlier one is kept). NaN when fewer
    than ``min_points`` points are within the window."""
    Q = np.asarray(points_link, dtype=np.float64)
    nan = (float("nan"), float("nan"))
    starts = [-np.radians(float(y)) for y in dict.fromkeys(starts_deg)]  # point rotations
    if window_m is None:
        res, _, hit = _plane_residuals(_turned(Q, np.array([starts[0], 0.0, 0.0])), model,
                                       normals, tree, 0.02)
        if hit.sum() < min_points:
            return nan
        window_m = float(np.clip(3 * 1.4826 * np.median(np.abs(res)), 0.004, 0.015))
    best, done = None, []
    for start in starts:
        x = np.array([start, 0.0, 0.0])
        nearest = NearestWithin(tree, model, window_m)
        for _ in range(iters):
            if any(np.all(np.abs(x - x0) < 50 * tol) for x0 in done):
                break  # an earlier start's minimum
            q = _turned(Q, x)
            res, n, hit = _plane_residuals(q, model, normals, tree, window_m, nearest)
            if hit.sum() < min_points:
                break
            q = q[hit]
            # d(n . q) / d(yaw) = n . (z x q); then the x and y shifts
            J = np.stack([n[:, 1] * q[:, 0] - n[:, 0] * q[:, 1], n[:, 0], n[:, 1]], axis=1)
            H = J.T @ J
            if not np.linalg.cond(H) < 1e12:
                hit = np.zeros(0, bool)
                break
            step = -np.linalg.solve(H, J.T @ res)
            x = x + step
            if np.all(np.abs(step) < tol):
                break
        if any(np.all(np.abs(x - x0) < 50 * tol) for x0 in done) or hit.sum() < min_points:
            continue
        done.append(x)
        res, n, hit = _plane_residuals(_turned(Q, x), model, normals, tree, window_m, nearest)
        cost = (float(np.sum(res ** 2)) + (len(Q) - len(res)) * window_m ** 2) / len(Q)
        if best is None or cost < best[0]:
            var = float(np.sum(res ** 2)) / max(1, len(res) - 3)
            sigma = float(np.sqrt(var * np.linalg.inv(H)[0, 0]))
            best = (cost, float(np.degrees(-x[0])), float(np.degrees(sigma)))
    return nan if best is None else best[1:]


def _part(entry):
    """(points, normals, KD-tree, T_base_part) of a ``parts`` entry: (points, normals) in
    the base frame, or (points, normals, tree, T_base_part) with the points in the part's
    own frame (a tree built once for every capture)."""
    pts, nrm, *rest = entry
    tree = rest[0] if rest and rest[0] is not None else kdtree(pts)
    T = rest[1] if len(rest) > 1 and rest[1] is not None else np.eye(4)
    return pts, nrm, tree, np.asarray(T, dtype=np.float64)


def free_space_check(points_cam, model_cam, normals_cam, *, bin_rad: float = 0.006,
                     tol_m: float = 0.03, min_range_m: float = 0.25,
                     max_points: int = 80000) -> dict:
    """Does the cloud see through where a posed model says a surface is?

    The cloud is binned by viewing direction (x/z, y/z in ``bin_rad`` steps) with the
    nearest depth of each bin. Each camera-facing model point (camera frame, beyond
    ``min_range_m``, the sensor's near limit) falls in one bin: *seen* when the nearest
    depth there is within ``tol_m`` of it, *occluded* when something is in front, a
    *violation* when the sensor saw farther through it (free space where the model is),
    and *unknown* when the bin is empty (outside the view or no return). Returns the counts
    and ``fraction`` = violations / (violations + seen)."""
    P = np.asarray(points_cam, dtype=np.float64)
    P = P[stride_subsample(len(P), max_points)]
    P = P[P[:, 2] > 1e-3]
    M = np.asarray(model_cam, dtype=np.float64)
    facing = (np.einsum("ij,ij->i", np.asarray(normals_cam, dtype=np.float64), -M) > 0) & \
        (M[:, 2] > min_range_m)
    M = M[facing]
    out = {"violations": 0, "seen": 0, "occluded": 0, "unknown": int(len(M)),
           "fraction": 0.0}
    if not len(P) or not len(M):
        return out

    def keys(X):
        u = np.floor(X[:, 0] / X[:, 2] / bin_rad).astype(np.int64)
        v = np.floor(X[:, 1] / X[:, 2] / bin_rad).astype(np.int64)
        return (u + (1 << 20)) * (1 << 21) + (v + (1 << 20))

    k = keys(P)
    order = np.argsort(k, kind="stable")
    ks, zs = k[order], P[order, 2]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    bins, zmin = ks[first], np.minimum.reduceat(zs, first)
    km = keys(M)
    i = np.minimum(np.searchsorted(bins, km), len(bins) - 1)
    hit = bins[i] == km
    dz = zmin[i] - M[:, 2]
    vio, seen, occ = hit & (dz > tol_m), hit & (np.abs(dz) <= tol_m), hit & (dz < -tol_m)
    out.update(violations=int(vio.sum()), seen=int(seen.sum()), occluded=int(occ.sum()),
               unknown=int((~hit).sum()))
    out["fraction"] = out["violations"] / max(out["violations"] + out["seen"], 1)
    return out


def predicted_error(pose_covariance, X, mode: str, T_base_flange=None) -> dict:
    """1-sigma error of X from the covariance (6, 6) of the final pose update [rotation
    (rad), translation (m)], applied on the left of T_base_cam (the fit's convention).

    X's rotation error is the update's rotation; its translation error is the camera
    position's: dt = w x t_base_cam + v (the lever arm of the rotation)."""
    C = np.asarray(pose_covariance, dtype=np.float64)
    if not np.all(np.isfinite(C)):
        return {"rotation_deg": float("inf"), "translation_mm": float("inf")}
    T_base_cam = X if mode == "eye-to-hand" else np.asarray(T_base_flange) @ X
    t = T_base_cam[:3, 3]
    skew = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    J = np.hstack([-skew, np.eye(3)])  # dt = -[t]x w + v
    return {"rotation_deg": float(np.degrees(np.sqrt(np.trace(C[:3, :3])))),
            "translation_mm": float(1000 * np.sqrt(np.trace(J @ C @ J.T)))}
