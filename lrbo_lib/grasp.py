"""Cube grasping with a two-finger gripper: perception, grasp planning, the success
criterion and the move boundary to a robot.

The chain (the paper's grasping demonstration, section "Robotic Grasping")::

    points_cam --T_base_cam = T_base_flange @ T_flange_cam--> points_base
      -> support plane removed (RANSAC)            detect_cube -> CubeEstimate
      -> clusters above the plane, the cube-like one   (centre, yaw mod 90 deg, size)
      -> top-face oriented box                     plan_grasp  -> GraspPlan
      -> TCP pose + pre-grasp through IK           execute_grasp(robot, plan, confirm=True)

The same code runs on the simulated tabletop (:mod:`lrbo_lib.sim.tabletop`) and, through
:func:`execute_grasp`, on any robot object with ``move_joints(q, speed, acc)``.

Gripper (:class:`GripperSpec`, defaults = Robotiq 2F-85 as in MuJoCo Menagerie's model)
---------------------------------------------------------------------------------------
stroke 85 mm; pads 22 mm wide (across the closing axis) and 37.5 mm long (along the
approach); the TCP is Menagerie's ``pinch`` site, 155.8 mm from the flange along its z,
midway between the pads at half pad length. TCP frame: x = closing axis, z = approach
(pointing down at the table), y = z x x (pad width).

Success criterion (:func:`grasp_outcome`), judged against the TRUE cube pose
----------------------------------------------------------------------------
With the executed TCP pose, the cube edge ``s``, the planned opening ``o``, and the cube
centre expressed in the TCP frame (``e_close`` along x, ``e_lat`` along y), the yaw error
``d`` wrapped into [-45, 45) deg (a cube is 90-degree symmetric) and the fingertip height
above the table ``h_tip`` (TCP height - pad length / 2), a grasp succeeds if and only if:

1. **yaw**: ``|d| <= yaw_tol_deg`` (15 deg: parallel pads square a cube that is turned by
   less than about the friction angle of the silicone pads; beyond that the pads close on
   edges and the cube slips or jams);
2. **landing clearance** (closing axis): ``|e_close| + (s/2)(|cos d| + |sin d|) <= o / 2``:
   both fingers come down outside the cube (the cube's half extent along the closing axis
   grows with the yaw error);
3. **lateral**: ``|e_lat| <= pad_width / 2 - lateral_margin`` (11 - 3 = 8 mm): the cube's
   centre of mass lies within the pads' contact width, so it does not twist out;
4. **height**: ``0 <= h_tip <= min(s - min_grip_depth, s / 2)`` (min_grip_depth 8 mm):
   the fingertips stay above the table, grip at least 8 mm of the cube's side, and the
   centre of mass lies within the pad length.

The planner opens to ``o = min(stroke, s_est + 2 * open_margin)`` (10 mm a side) and puts
the fingertips at the middle of window 4 computed with the estimated size, so the height
tolerance is +-(s/4) for cubes up to 32 mm (+-5 mm at 20 mm, +-10 mm at 40 mm).

**Finger clearance.** With 10 mm a side the fingers forgive about 10 mm of error on the
closing axis, so a 3-5 mm calibration error does not show. Tighter openings are common
(neighbouring parts, fixtures, a shorter close), and criterion 2 is the only one the
opening changes. :func:`grasp_outcome` can therefore re-judge the same executed pose at
other clearances (``opening_for(s_est, margin_m)``): the smallest clearance at which a
calibration still grasps reliably is what that calibration is worth for the task.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .pointcloud import axis_frame, fit_plane_ransac, voxel_down
from .transforms import check_points, check_transform, invert_transform, make_transform

__all__ = ["GripperSpec", "CubeEstimate", "CubeNotFoundError", "GraspPlan", "GraspOutcome",
           "detect_cube", "plan_grasp", "grasp_outcome", "execute_grasp", "wrap_cube_yaw",
           "ROBOTIQ_2F85"]


@dataclass(frozen=True)
class GripperSpec:
    """A parallel two-finger gripper; lengths in metres, see the module docstring."""

    name: str = "Robotiq 2F-85 (Menagerie geometry)"
    stroke_m: float = 0.085
    pad_width_m: float = 0.022
    pad_length_m: float = 0.0375
    pad_thickness_m: float = 0.0066
    tcp_offset_m: float = 0.1558
    open_margin_m: float = 0.010
    lateral_margin_m: float = 0.003
    min_grip_depth_m: float = 0.008
    yaw_tol_deg: float = 15.0

    @property
    def T_flange_tcp(self) -> np.ndarray:
        """(4, 4) TCP (pinch point) in the flange frame: a pure offset along flange z."""
        return make_transform(t=[0.0, 0.0, self.tcp_offset_m])

    def opening_for(self, size_m: float, margin_m: float | None = None) -> float:
        """Pre-grasp opening (m) for a cube of edge ``size_m``: the edge plus ``margin_m``
        (default ``open_margin_m``) on each side, capped at the stroke."""
        margin = self.open_margin_m if margin_m is None else float(margin_m)
        if margin < 0:
            raise ValueError(f"finger clearance {margin * 1e3:.1f} mm must be >= 0")
        return float(min(self.stroke_m, size_m + 2 * margin))

    def tip_window(self, size_m: float) -> tuple[float, float]:
        """(low, high) fingertip heights above the table (m) that grip a cube of ``size_m``."""
        return 0.0, float(min(size_m - self.min_grip_depth_m, size_m / 2))


ROBOTIQ_2F85 = GripperSpec()


class CubeNotFoundError(ValueError):
    """No cube-like cluster stands on the support plane of the scan."""


@dataclass
class CubeEstimate:
    """A cube found in a scan, in the base frame.

    centre_base : (3,) metres, the estimated centre of the cube
    yaw_rad : float, face-normal direction about base z, wrapped into [-pi/4, pi/4)
    size_m : float, estimated edge (mean of the top-face sides)
    extents_m : (3,) top-face sides a, b and the height above the plane
    plane_base : (4,) support plane [n, d], n . p + d = 0, n pointing up (base frame)
    n_points : number of points in the cube's cluster
    index : indices of the cluster's points in the input cloud
    """

    centre_base: np.ndarray
    yaw_rad: float
    size_m: float
    extents_m: np.ndarray
    plane_base: np.ndarray
    n_points: int
    index: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))


@dataclass
class GraspPlan:
    """A planned top-down grasp: poses in the base frame and the joint vectors to them.

    T_base_tcp, T_base_tcp_pre : (4, 4) grasp and pre-grasp TCP poses
    q_pre, q_grasp : (6,) joints (rad) or None where IK found no solution
    opening_m : pre-grasp finger opening
    cube : the CubeEstimate it was planned from
    """

    T_base_tcp: np.ndarray
    T_base_tcp_pre: np.ndarray
    q_pre: np.ndarray | None
    q_grasp: np.ndarray | None
    opening_m: float
    cube: CubeEstimate
    gripper: GripperSpec = ROBOTIQ_2F85

    @property
    def reachable(self) -> bool:
        return self.q_pre is not None and self.q_grasp is not None


@dataclass
class GraspOutcome:
    """The success criterion's verdict with the errors it looked at (mm, deg)."""

    success: bool
    reasons: list
    e_close_mm: float
    e_lat_mm: float
    tip_height_mm: float
    yaw_error_deg: float
    tip_window_mm: tuple


def wrap_cube_yaw(yaw_rad):
    """Yaw of a 90-degree symmetric cube, wrapped into [-pi/4, pi/4)."""
    return (np.asarray(yaw_rad, dtype=np.float64) + np.pi / 4) % (np.pi / 2) - np.pi / 4


def _min_area_square(xy):
    """Yaw (mod 90 deg), centre (2,) and sides (2,) of the min-area rectangle of xy."""
    def extents(angles):
        c, s = np.cos(angles), np.sin(angles)
        u = xy @ np.stack([c, s])          # (N, A)
        v = xy @ np.stack([-s, c])
        return u.max(0) - u.min(0), v.max(0) - v.min(0)

    coarse = np.radians(np.arange(-45.0, 45.0, 1.0))
    a, b = extents(coarse)
    best = coarse[np.argmin(a * b)]
    fine = best + np.radians(np.arange(-1.0, 1.0001, 0.05))
    a, b = extents(fine)
    yaw = float(wrap_cube_yaw(fine[np.argmin(a * b)]))
    c, s = np.cos(yaw), np.sin(yaw)
    u, v = xy @ [c, s], xy @ [-s, c]
    cu, cv = (u.max() + u.min()) / 2, (v.max() + v.min()) / 2
    centre = cu * np.array([c, s]) + cv * np.array([-s, c])
    return yaw, centre, np.array([np.ptp(u), np.ptp(v)])


def _clusters(P, radius):
    """Euclidean cluster label of each point: connected components of a radius graph
    built on a voxel-thinned copy (voxel radius / 2), every point taking its nearest
    representative's label."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rep = P[voxel_down(P, radius / 2)[1]]
    pairs = cKDTree(rep).query_pairs(radius, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(rep),) * 2)
    lab = connected_components(g, directed=False)[1]
    return lab[cKDTree(rep).query(P)[1]]


def _cube_candidate(Q_plane, size_range):
    """Cube test on one cluster in plane coordinates (z = height): estimate or reason."""
    h = Q_plane[:, 2]
    top = np.percentile(h, 95)
    band = Q_plane[h > top - 0.004]
    if len(band) < 12:
        return None, "too few top-face points"
    yaw, c2, sides = _min_area_square(band[:, :2])
    side = float(sides.mean())
    c, s = np.cos(yaw), np.sin(yaw)
    rel = band[:, :2] - c2
    u, v = rel @ [c, s], rel @ [-s, c]
    inner = (np.abs(u) < 0.3 * sides[0]) & (np.abs(v) < 0.3 * sides[1])
    height = float(np.median(band[inner, 2])) if inner.sum() >= 5 else float(top)
    if not (size_range[0] <= side <= size_range[1]):
        return None, f"top {side * 1e3:.0f} mm outside the size range"
    if abs(sides[0] - sides[1]) > max(0.005, 0.2 * side):
        return None, f"top face not square ({sides[0] * 1e3:.0f} x {sides[1] * 1e3:.0f} mm)"
    if abs(height - side) > max(0.006, 0.25 * side):
        return None, f"height {height * 1e3:.0f} mm != side {side * 1e3:.0f} mm"
    # a cylinder's top also has a square bounding box: a cube has points in every corner
    corners = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * sides / 2
    d = np.linalg.norm(np.stack([u, v], 1)[:, None, :] - corners[None], axis=2).min(0)
    if np.any(d > max(0.0025, 0.12 * side)):
        return None, "round top (no points in its corners)"
    return (yaw, c2, np.array([sides[0], sides[1], height])), ""


def detect_cube(points_base, rng: np.random.Generator, *, plane_dist_m: float = 0.004,
                cluster_radius_m: float = 0.006, size_range_m=(0.012, 0.06),
                min_cluster_points: int = 30) -> CubeEstimate:
    """Find the cube standing on the support plane of a scan.

    Parameters
    ----------
    points_base : (N, 3) float64, metres, base frame (the scan through the calibration)
    rng : numpy Generator for the plane RANSAC
    plane_dist_m : points closer to (or below) the plane than this are the table
    cluster_radius_m : neighbour distance that joins points into one cluster
    size_range_m : accepted cube edges

    Returns
    -------
    CubeEstimate; of several cube-like clusters, the squarest (no preference by place).
    Raises :class:`CubeNotFoundError` (a ValueError) naming what was
    seen when no cluster passes the cube test (square top with points in its corners,
    height equal to the side), and ValueError when no support plane is found.
    """
    P = check_points(points_base, "points_base", min_points=100)
    sub = P[voxel_down(P, 0.004)[1]]
    inl = fit_plane_ransac(sub, rng, plane_dist_m)
    if len(inl) < 0.2 * len(sub):
        raise ValueError(f"no support plane: the largest plane holds {len(inl)} of "
                         f"{len(sub)} points (need 20%)")
    Q = sub[inl]
    c = Q.mean(0)
    n = np.linalg.svd(Q - c, full_matrices=False)[2][2]
    if n[2] < 0:
        n = -n
    if n[2] < np.cos(np.radians(20)):
        raise ValueError(f"support plane tilted {np.degrees(np.arccos(n[2])):.0f} deg from "
                         "base z: is the calibration or the scan frame wrong?")
    plane = np.concatenate([n, [-n @ c]])
    R = axis_frame(n)
    local = (P - c) @ R                      # plane coordinates, z = height above plane
    above = np.flatnonzero((local[:, 2] > plane_dist_m) & (local[:, 2] < 0.12))
    if len(above) < min_cluster_points:
        raise CubeNotFoundError(f"no cube found: only {len(above)} points stand on the "
                                "support plane")
    lab = _clusters(local[above], cluster_radius_m)
    best, seen = None, []
    for k in np.unique(lab):
        idx = above[lab == k]
        if len(idx) < min_cluster_points:
            continue
        est, why = _cube_candidate(local[idx], size_range_m)
        if est is None:
            seen.append(why)
            continue
        yaw, c2, ext = est
        score = abs(ext[0] - ext[1]) + abs(ext[2] - ext[:2].mean())
        if best is None or score < best[0]:
            best = (score, idx, yaw, c2, ext)
    if best is None:
        raise CubeNotFoundError("no cube found among %d clusters on the support plane (%s)"
                                % (len(seen), "; ".join(sorted(set(seen))) or "none"))
    _, idx, yaw_local, c2, ext = best
    centre = c + R @ np.array([c2[0], c2[1], ext[2] / 2])
    x_dir = R @ np.array([np.cos(yaw_local), np.sin(yaw_local), 0.0])
    yaw = float(wrap_cube_yaw(np.arctan2(x_dir[1], x_dir[0])))
    return CubeEstimate(centre, yaw, float(ext[:2].mean()), ext, plane, len(idx), idx)


def plan_grasp(cube: CubeEstimate, robot, *, rng: np.random.Generator, q_seed=None,
               gripper: GripperSpec = ROBOTIQ_2F85, pre_height_m: float = 0.10,
               ik=None) -> GraspPlan:
    """Top-down grasp of ``cube``: TCP poses in the base frame and joints through IK.

    The closing axis is the cube's face normal, taken among the four symmetric choices
    closest to the flange x axis at ``q_seed`` (least wrist turn); the fingertips go to
    the middle of the gripper's height window (module docstring); the pre-grasp is
    ``pre_height_m`` straight above. ``robot`` is a :class:`lrbo_lib.robots.RobotModel`
    (its DH ``fk``); ``ik(robot, T_base_flange, rng, q_init)`` defaults to the numerical
    solver of the simulated cell. Joints are None where IK finds no solution.
    """
    if ik is None:
        from .sim.poses import solve_ik

        def ik(rb, T, r, q0):  # from the seed alone first (the usual case), then restarts
            q = solve_ik(rb, T, r, n_starts=1, q_init=q0) if q0 is not None else None
            return q if q is not None else solve_ik(rb, T, r, n_starts=6, q_init=q0)

    ref_x = robot.fk(q_seed)[:3, 0] if q_seed is not None else np.array([1.0, 0.0, 0.0])
    yaws = cube.yaw_rad + np.arange(4) * np.pi / 2
    yaw = yaws[np.argmax(np.cos(yaws) * ref_x[0] + np.sin(yaws) * ref_x[1])]
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    R = np.stack([x, np.cross(z, x), z], axis=1)
    table_z = -(cube.plane_base[3] + cube.plane_base[:2] @ cube.centre_base[:2]) / \
        cube.plane_base[2]
    lo, hi = gripper.tip_window(cube.size_m)
    tcp_z = table_z + (lo + hi) / 2 + gripper.pad_length_m / 2
    T_grasp = make_transform(R, [cube.centre_base[0], cube.centre_base[1], tcp_z])
    T_pre = make_transform(R, T_grasp[:3, 3] + [0.0, 0.0, pre_height_m])
    T_tcp_flange = invert_transform(gripper.T_flange_tcp)
    q_pre = ik(robot, T_pre @ T_tcp_flange, rng, q_seed)
    q_grasp = ik(robot, T_grasp @ T_tcp_flange, rng, q_pre if q_pre is not None else q_seed)
    return GraspPlan(T_grasp, T_pre, q_pre, q_grasp, gripper.opening_for(cube.size_m), cube,
                     gripper)


def grasp_outcome(T_base_tcp, opening_m: float, cube_centre_base, cube_yaw_rad: float,
                  size_m: float, *, table_z_m: float = 0.0,
                  gripper: GripperSpec = ROBOTIQ_2F85) -> GraspOutcome:
    """Judge an executed grasp against the TRUE cube pose (criterion in the module docstring).

    T_base_tcp : (4, 4) where the TCP actually went (z axis pointing down)
    cube_centre_base : (3,) true centre; cube_yaw_rad : true face-normal yaw
    size_m : true edge; table_z_m : true table height in the base frame
    """
    T = check_transform(T_base_tcp, "T_base_tcp")
    if not 0 < size_m < gripper.stroke_m:
        raise ValueError(f"cube edge {size_m * 1e3:.1f} mm does not fit the "
                         f"{gripper.stroke_m * 1e3:.0f} mm stroke")
    e = T[:3, :3].T @ (np.asarray(cube_centre_base, float) - T[:3, 3])
    x = T[:3, 0]
    d = float(wrap_cube_yaw(cube_yaw_rad - np.arctan2(x[1], x[0])))
    tip = T[2, 3] - table_z_m - gripper.pad_length_m / 2
    lo, hi = gripper.tip_window(size_m)
    half = size_m / 2 * (abs(np.cos(d)) + abs(np.sin(d)))
    reasons = []
    if abs(np.degrees(d)) > gripper.yaw_tol_deg:
        reasons.append(f"yaw off by {np.degrees(d):.1f} deg (> {gripper.yaw_tol_deg:g})")
    if abs(e[0]) + half > opening_m / 2:
        reasons.append(f"finger lands on the cube (closing-axis offset {e[0] * 1e3:.1f} mm)")
    if abs(e[1]) > gripper.pad_width_m / 2 - gripper.lateral_margin_m:
        reasons.append(f"lateral offset {e[1] * 1e3:.1f} mm: centre outside the pads")
    if tip < lo:
        reasons.append(f"fingertips {tip * 1e3:.1f} mm: into the table")
    elif tip > hi:
        reasons.append(f"fingertips {tip * 1e3:.1f} mm above the table: grip too shallow")
    return GraspOutcome(not reasons, reasons, float(e[0] * 1e3), float(e[1] * 1e3),
                        float(tip * 1e3), float(np.degrees(d)), (lo * 1e3, hi * 1e3))


def execute_grasp(robot, plan: GraspPlan, *, confirm: bool = False, gripper=None,
                  speed: float = 0.25, acc: float = 0.5, approach_speed: float = 0.05) -> list:
    """Drive a robot through a planned grasp: pre-grasp, approach, close, lift.

    The function boundary between planning and a robot. ``robot`` is any object with
    ``move_joints(q, speed, acc)`` (joints in rad, speed rad/s, acc rad/s^2), e.g. the
    workbench's robot interface or a simulator. ``gripper`` is optional: an object with
    ``open(width_m)`` and ``close()``; without one only the arm moves. Refuses to move
    (ValueError) unless ``confirm=True``, and when the plan is unreachable.

    Returns the list of commands sent, in order: ``("move_joints", q, speed, acc)``,
    ``("open", width_m)``, ``("close",)``.
    """
    if confirm is not True:
        raise ValueError("execute_grasp moves the robot: pass confirm=True once the plan has "
                         "been checked (nothing was sent)")
    if not hasattr(robot, "move_joints"):
        raise ValueError(f"robot {type(robot).__name__} has no move_joints(q, speed, acc)")
    if not plan.reachable:
        raise ValueError("the grasp plan has no IK solution for the pre-grasp or the grasp; "
                         "nothing was sent")
    log = []

    def move(q, v):
        q = np.asarray(q, dtype=np.float64).copy()
        robot.move_joints(q, v, acc)
        log.append(("move_joints", q, v, acc))

    move(plan.q_pre, speed)
    if gripper is not None:
        gripper.open(plan.opening_m)
        log.append(("open", plan.opening_m))
    move(plan.q_grasp, approach_speed)
    if gripper is not None:
        gripper.close()
        log.append(("close",))
    move(plan.q_pre, approach_speed)
    return log
