"""How much X moves because the real links are not placed as the nominal model says.

The final fit registers the base, the shoulder and the upper arm posed by θ1 and θ2 (and
the forearm, posed by the full joint state) as one rigid body. A real arm's links sit a
calibration's worth off their nominal placement: UR controllers store per-joint deltas of
a few tenths of a millimetre and 0.06-0.23 deg in the twists of joints 2-4. The fit then
leans on the misplaced parts, and X moves with them by more than the depth noise alone
predicts (simulated: 2.0 mm median instead of 0.4 mm at 0.6-1.2 m, eye-to-hand;
``benchmarks/arm_nuisance.py``).

:func:`link_placement_covariance` propagates an assumed 1-sigma placement error of each
moving link through the fit's linearised point-to-plane normal equations: a link moved by
``delta`` (rotation about its joint, translation; carried down the chain to the links
after it) moves its model points, and X shifts by ``-H^-1 B delta``. The covariance is
``sum_k H^-1 B_k S_k B_k^T H^-1`` in the fit's convention (left update of ``T_base_cam``,
base frame, rotation first). It is linear, so it says how much, not which way.
"""

from __future__ import annotations

import numpy as np

from .pointcloud import stride_subsample
from .robots import link_part
from .transforms import invert_transform, transform_points

__all__ = ["link_placement_covariance", "link_sigmas", "kinematic_error", "kinematics_in_gate"]


def link_sigmas(chain, first: tuple, rest: tuple) -> dict:
    """``{link: (sigma_mm, sigma_deg)}`` for the moving links of ``chain`` (the first one,
    joint 1's, is usually placed tighter: the base frame is defined by it)."""
    return {link: tuple(first if i == 0 else rest) for i, link in enumerate(chain)}


def _labelled_model(points_base, robot, links, poses, window_m):
    """For each point: the index of the nearest link within ``window_m`` (-1: none), the
    nearest model point and its normal, all in the base frame."""
    n = len(points_base)
    best = np.full(n, np.inf)
    lab = np.full(n, -1)
    m = np.zeros((n, 3))
    nn = np.zeros((n, 3))
    for k, (link, T) in enumerate(zip(links, poses)):
        pts, nrm, tree = link_part(robot, link)
        d, j = tree.query(transform_points(invert_transform(T), points_base),
                          distance_upper_bound=window_m)
        take = d < best
        if not take.any():
            continue
        best[take], lab[take] = d[take], k
        m[take] = pts[j[take]] @ T[:3, :3].T + T[:3, 3]
        nn[take] = nrm[j[take]] @ T[:3, :3].T
    return lab, m, nn


def link_placement_covariance(points_cam, T_cam_base, ref, sigmas: dict, *,
                              plane_points_cam=None, window_m: float = 0.006,
                              inflation: float = 1.0, max_points: int = 2000) -> np.ndarray:
    """(6, 6) covariance of the fit's pose update from the links' placement errors.

    Parameters
    ----------
    points_cam : (N, 3) the scan points the final fit used on the robot (camera frame,
        depth model applied)
    T_cam_base : (4, 4) the fitted pose
    ref : :class:`lrbo_lib.reference.Reference` (its robot, ``q_ref``, ``q_full`` and
        links)
    sigmas : ``{link: (sigma_mm, sigma_deg)}`` per axis, for the moving links; links not
        named are exact (the base: it defines the frame)
    plane_points_cam : (M, 3) the mounting-surface points the fit used (exact: z = 0)
    window_m : the nearest-link association window
    inflation : multiplies the sigma (a calibration of the linearisation on simulated
        arms, ``benchmarks/arm_nuisance.py``)
    max_points : the robot and plane points are thinned by one common stride fraction to
        at most this many (the move ``H^-1 B delta`` does not depend on the count)

    Returns zeros for a reference without meshes or joints, inf when the fit's normal
    matrix is singular.
    """
    robot = ref.robot
    if ref.q_ref is None or not robot.has_meshes:
        return np.zeros((6, 6))
    links = list(robot.reference_links) + list(ref.forearm_links)
    Tr = robot.link_transforms(ref.q_ref)
    Tf = robot.link_transforms(ref.q_full) if ref.forearm_links else {}
    poses = [Tf[link] if link in ref.forearm_links else Tr[link] for link in links]
    T_base_cam = invert_transform(T_cam_base)
    points_cam = np.asarray(points_cam, np.float64)
    plane_points_cam = (np.zeros((0, 3)) if plane_points_cam is None
                        else np.asarray(plane_points_cam, np.float64))
    frac = min(1.0, max_points / max(len(points_cam) + len(plane_points_cam), 1))
    points_cam = points_cam[stride_subsample(len(points_cam), int(frac * len(points_cam)))]
    plane_points_cam = plane_points_cam[stride_subsample(len(plane_points_cam),
                                                         int(frac * len(plane_points_cam)))]
    p = transform_points(T_base_cam, points_cam)
    lab, m, n = _labelled_model(p, robot, links, poses, window_m)
    keep = lab >= 0
    p, lab, m, n = p[keep], lab[keep], m[keep], n[keep]
    J = np.hstack([np.cross(p, n), n])
    H = J.T @ J
    if len(plane_points_cam):
        q = transform_points(T_base_cam, np.asarray(plane_points_cam, np.float64))
        up = np.broadcast_to([0.0, 0.0, 1.0], q.shape)
        Jp = np.hstack([np.cross(q, up), up])
        H = H + Jp.T @ Jp
    try:
        Hi = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.inf)
    if not np.all(np.isfinite(Hi)):
        return np.full((6, 6), np.inf)
    C = np.zeros((6, 6))
    for k, link in enumerate(links):
        if link not in sigmas:
            continue
        moved = lab >= k  # this link and the ones after it in the chain
        if not moved.any():
            continue
        o = poses[k][:3, 3]  # the joint: the link's frame origin
        g = np.hstack([np.cross(m[moved] - o, n[moved]), n[moved]])
        A = Hi @ (J[moved].T @ g)
        s_mm, s_deg = sigmas[link]
        S = np.diag([np.radians(inflation * s_deg) ** 2] * 3
                    + [(inflation * s_mm / 1000.0) ** 2] * 3)
        C += A @ S @ A.T
    return C


def kinematics_in_gate(capture, gates) -> bool:
    """``gates.gate_kinematic``: True / False, or "auto": in the gate unless the capture's
    links are exactly nominal (simulated, and simulated without kinematic deltas)."""
    if gates.gate_kinematic == "auto":
        meta = capture.meta or {}
        return not (meta.get("simulated") and not meta.get("kinematic_deltas"))
    return bool(gates.gate_kinematic)


def kinematic_error(points_cam, plane_points_cam, T_cam_base, ref, X, capture, gates):
    """(the 1-sigma move of X from the links' placement, ``{"rotation_deg",
    "translation_mm"}``; whether the predicted-error gate takes it in; the (6, 6) pose
    covariance it comes from, in the fit's convention) for the final fit's points, with the
    sigmas and inflation of ``gates`` (:class:`lrbo_lib.config.GateConfig`)."""
    from .consistency import predicted_error

    chain = list(ref.robot.reference_links[1:]) + list(ref.forearm_links)
    sig = link_sigmas(chain, gates.kinematic_sigma_first, gates.kinematic_sigma_links)
    C = link_placement_covariance(points_cam, T_cam_base, ref, sig,
                                  plane_points_cam=plane_points_cam,
                                  inflation=gates.kinematic_inflation)
    return (predicted_error(C, X, capture.mode, capture.T_base_flange()),
            kinematics_in_gate(capture, gates), C)
