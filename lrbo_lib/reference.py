"""The posed reference model of one capture: what registration and the checks fit.

The base + shoulder + upper arm posed at the capture's θ1, θ2 (surface samples, normals and
a KD-tree), the mounting-surface annulus, the parts the consistency checks refine alone,
the links beyond the reference, and (built on first use) the meshes for ray casting.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from .detection import roi_size
from .pointcloud import MeshRaycaster, PosedRaycaster, kdtree, stride_subsample, voxel_down
from .registration import SUPPORT_MARGIN_M, prepare_yaw_model, support_plane_model
from .robots import (
    arm_links,
    get_robot,
    link_part,
    link_raycaster,
    posed_link_cloud,
    reference_cloud,
)
from .transforms import invert_transform, transform_points

__all__ = ["Reference", "reference_model", "annulus_mesh"]


def annulus_mesh(r_in: float, r_out: float, *, margin_m: float = SUPPORT_MARGIN_M,
                 segments: int = 180):
    """(vertices (2S, 3), faces (2S, 3)) of the ring ``r_in - margin`` to ``r_out +
    margin`` (metres) at z = 0, the mounting surface the support-plane samples cover."""
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a), np.zeros(segments)])
    v = np.vstack([ring * max(r_in - margin_m, 0.0), ring * (r_out + margin_m)])
    i = np.arange(segments)
    j = (i + 1) % segments
    f = np.vstack([np.column_stack([i, j, segments + i]),
                   np.column_stack([j, segments + j, segments + i])])
    return v, f


@dataclass
class Reference:
    """The posed reference model of one capture and what the steps derive from it."""

    robot: object
    model: np.ndarray
    normals: np.ndarray
    tree: cKDTree
    roi_radius_m: float
    roi_height_m: float
    housing_offset: np.ndarray  # base-frame horizontal offset of the shoulder-lift housing
    plane_model: np.ndarray  # the mounting-surface annulus (base frame, z = 0) and normals
    plane_normals: np.ndarray
    parts: dict  # "base", "base_shoulder", "upper_arm_link": (points, normals), base frame
    arm: tuple  # the links beyond the reference (forearm, wrists) posed by all joints, base
    q_ref: np.ndarray | None = None  # the joints that pose the reference (θ1, θ2), radians
    support_radius_m: tuple = (0.10, 0.35)
    #: the first link beyond the reference (UR: the forearm), posed by the full joint state:
    #: (points, normals) base frame, at the reference's sampling; empty when not fitted
    forearm: tuple = (np.zeros((0, 3)), np.zeros((0, 3)))
    forearm_links: tuple = ()
    q_full: np.ndarray | None = None
    _fit_models: dict | None = None
    _forearm_tree: cKDTree | None = None
    _yaw_model: tuple | None = None
    _raycaster: PosedRaycaster | None = None

    def yaw_model(self):
        """The model voxel-filtered for the yaw search (built once; the mirror check
        reuses it)."""
        if self._yaw_model is None:
            self._yaw_model = prepare_yaw_model(self.model, self.normals)
        return self._yaw_model

    def forearm_tree(self) -> cKDTree:
        """KD-tree of the posed forearm samples (built once)."""
        if self._forearm_tree is None:
            self._forearm_tree = kdtree(self.forearm[0])
        return self._forearm_tree

    def forearm_points(self, points_cam, T_cam_base, rc) -> np.ndarray:
        """Scan points within ``rc.final_trim_m`` of the posed forearm (voxel-filtered, at
        most ``rc.forearm_max_points``); empty when it is not fitted (``rc.fit_forearm``)
        or fewer than ``rc.min_forearm_points`` are seen."""
        Fm = self.forearm[0]
        if not (rc.fit_forearm and len(Fm)):
            return np.zeros((0, 3))
        P = np.asarray(points_cam, dtype=np.float64)
        # the forearm's box in the camera frame first: only the points in it are moved
        Fc = transform_points(T_cam_base, Fm)
        lo, hi = Fc.min(axis=0) - rc.final_trim_m, Fc.max(axis=0) + rc.final_trim_m
        inside = (P[:, 2] >= lo[2]) & (P[:, 2] <= hi[2])
        for k in (0, 1):
            inside &= (P[:, k] >= lo[k]) & (P[:, k] <= hi[k])
        box = np.flatnonzero(inside)
        if not len(box):
            return np.zeros((0, 3))
        Pb = transform_points(invert_transform(T_cam_base), P[box])
        d, _ = self.forearm_tree().query(Pb, distance_upper_bound=rc.final_trim_m)
        near, _ = voxel_down(P[box[np.isfinite(d)]], rc.final_voxel_m)
        if len(near) < rc.min_forearm_points:
            return np.zeros((0, 3))
        return near[stride_subsample(len(near), rc.forearm_max_points)]

    def without_forearm(self) -> "Reference":
        """This reference with the forearm left out of the fit model and the ray casts."""
        if not len(self.forearm[0]):
            return self
        return replace(self, forearm=(np.zeros((0, 3)), np.zeros((0, 3))), forearm_links=(),
                       _fit_models=None, _raycaster=None)

    def fit_model(self, plane: bool):
        """(points, normals, KD-tree) of what the final fit registers to: the model, the
        forearm when it is fitted, and (``plane``) the mounting surface. Built once each."""
        if not plane and not len(self.forearm[0]):
            return self.model, self.normals, self.tree
        if self._fit_models is None:
            self._fit_models = {}
        if plane not in self._fit_models:
            M, N = [self.model, self.forearm[0]], [self.normals, self.forearm[1]]
            if plane:
                M, N = M + [self.plane_model], N + [self.plane_normals]
            M, N = np.vstack(M), np.vstack(N)  # an empty forearm stacks as nothing
            self._fit_models[plane] = (M, N, kdtree(M))
        return self._fit_models[plane]

    def raycaster(self) -> PosedRaycaster | None:
        """The reference links' meshes and the mounting-surface annulus, for ray casting in
        the base frame; None for a robot without meshes. Each link's raycaster is built in
        the link's own frame once per robot (and the annulus once per size), then placed
        by θ1, θ2: building one from scratch costs about five casts."""
        if self._raycaster is None and self.q_ref is not None and self.robot.has_meshes:
            Ts = self.robot.link_transforms(self.q_ref)
            parts = [(link_raycaster(self.robot, link), Ts[link])
                     for link in self.robot.reference_links]
            if self.forearm_links:  # posed by the full joint state
                Tf = self.robot.link_transforms(self.q_full)
                parts += [(link_raycaster(self.robot, link), Tf[link])
                          for link in self.forearm_links]
            parts = [(rc, T) for rc, T in parts if rc is not None]
            self._raycaster = PosedRaycaster([*parts, (_annulus_raycaster(
                *self.support_radius_m), np.eye(4))])
        return self._raycaster


_ANNULI: dict = {}


def _annulus_raycaster(r_in: float, r_out: float) -> MeshRaycaster:
    """The mounting-surface annulus's raycaster (base frame), built once per size."""
    key = (float(r_in), float(r_out))
    if key not in _ANNULI:
        _ANNULI[key] = MeshRaycaster([annulus_mesh(*key)])
    return _ANNULI[key]


def reference_model(capture, cfg) -> Reference:
    """The posed reference model of ``capture`` (its robot, θ1 and θ2) for ``cfg``."""
    robot = get_robot(capture.robot)
    model, normals = reference_cloud(robot, capture.joints_rad)
    rr, hh = roi_size(model, cfg.detection.roi_margin_m)
    links = tuple(robot.reference_links)  # base, shoulder, upper arm (the robot's own names)
    off = robot.link_transforms(robot.reference_q(capture.joints_rad))[links[-1]]
    tm, tn = support_plane_model(cfg.registration.support_radius_m)
    # the base link and the upper arm are rigid links: their surfaces and KD-trees in their
    # own frames are built once; base + shoulder depends on theta1 (built per capture)
    Ts = robot.link_transforms(robot.reference_q(capture.joints_rad))
    parts = {"base": (*link_part(robot, links[0]), Ts[links[0]])}
    if len(links) >= 3:
        parts["base_shoulder"] = reference_cloud(robot, capture.joints_rad, links=links[:2])
        parts["upper_arm_link"] = (*link_part(robot, links[2]), Ts[links[2]])
    arm = posed_link_cloud(robot, capture.joints_rad, arm_links(robot))
    forearm, fl = (np.zeros((0, 3)), np.zeros((0, 3))), ()
    if cfg.registration.fit_forearm and robot.has_meshes and arm_links(robot):
        fl = arm_links(robot)[:1]
        Tf = robot.link_transforms(capture.joints_rad)[fl[0]]
        fp, fn, _ = link_part(robot, fl[0])
        forearm = (fp @ Tf[:3, :3].T + Tf[:3, 3], fn @ Tf[:3, :3].T)
    return Reference(robot, model, normals, kdtree(model), rr, hh,
                     np.array([off[0, 3], off[1, 3], 0.0]), tm, tn, parts, arm,
                     robot.reference_q(capture.joints_rad),
                     tuple(cfg.registration.support_radius_m), forearm, fl,
                     np.asarray(capture.joints_rad, np.float64))
