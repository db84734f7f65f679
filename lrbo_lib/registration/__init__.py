"""Registration of a base ROI to the posed reference model, giving ``T_cam_base``.

Methods (all return :class:`RegistrationResult`, each sets ``ok`` and ``reason``):

* :func:`register_yaw_search` (:mod:`.yaw_search`), lrbo's default: the detected support
  plane and axis foot fix five degrees of freedom; the yaw is searched, then ICP;
* :func:`register_learned` (:mod:`.learned`, network in :mod:`.nets`): the learned
  FPFH-attention matcher + RANSAC + ICP;
* the classical baselines (:mod:`.baselines`): FPFH + RANSAC + ICP, FGR (+ ICP), ICP;
* :func:`refine_icp` (:mod:`.icp`), lrbo's point-to-plane ICP, and the mounting-surface
  helpers used by the final refinement;
* :func:`refine_icp_depth` (:mod:`.depth`): the same ICP with the camera's depth scale and
  offset as unknowns, against the known base geometry.

:func:`register` runs one method on an isolated scan/model pair by name
(:data:`PAIR_METHODS`; the pipeline-level names, ``yaw-search`` etc., are
:data:`lrbo_lib.config.METHODS`).
All clouds are (N, 3) float64 metres: the model in the base frame, the ROI in the camera
(scan) frame. Registration never imports detection.
"""

from __future__ import annotations

import numpy as np

from .baselines import register_fgr_fpfh, register_fpfh_ransac, register_icp_centroid
from .depth import DepthFit, apply_depth_model, refine_icp_depth
from .icp import (
    SUPPORT_MARGIN_M,
    IcpResult,
    NearestWithin,
    refine_icp,
    support_plane_model,
    support_plane_points,
)
from .learned import register_learned
from .result import RegistrationResult, alignment_quality, coverage_score
from .yaw_search import YawModel, prepare_yaw_model, register_yaw_search

__all__ = ["register", "PAIR_METHODS", "DepthFit", "apply_depth_model", "refine_icp_depth", "RegistrationResult", "IcpResult", "alignment_quality",
           "coverage_score", "refine_icp", "NearestWithin", "support_plane_points", "support_plane_model", "SUPPORT_MARGIN_M",
           "register_yaw_search", "prepare_yaw_model", "YawModel", "register_learned", "register_fpfh_ransac",
           "register_fgr_fpfh", "register_icp_centroid"]

#: Methods for isolated scan/model pairs (the registration dataset; the yaw search needs a
#: detected plane and axis and is compared end to end instead):
#: name -> callable(points_src, model_base, normals_base, sensor_origin, up_src, device)
PAIR_METHODS = {
    "icp": lambda P, M, N, o, up, dev: register_icp_centroid(P, M, N),
    "fgr-fpfh": lambda P, M, N, o, up, dev: register_fgr_fpfh(P, M, N, refine=False),
    "fgr-fpfh+icp": lambda P, M, N, o, up, dev: register_fgr_fpfh(P, M, N, refine=True),
    "fpfh-ransac+icp": lambda P, M, N, o, up, dev: register_fpfh_ransac(P, M, N, refine=True),
    "learned+icp": lambda P, M, N, o, up, dev: register_learned(P, M, N, sensor_origin=o,
                                                                up_src=up, device=dev),
}


def register(method: str, points_src, model_base, normals_base, *,
             sensor_origin=(0.0, 0.0, 0.0), up_src=None,
             device: str = "cpu") -> RegistrationResult:
    """Register ``points_src`` (scan frame) to the model with ``method``, a key of
    :data:`PAIR_METHODS`.

    ``sensor_origin``: the camera centre in the scan frame (the origin for a camera-frame
    ROI); ``up_src``: the support-plane normal in the scan frame when known (the learned
    matcher drops upside-down hypotheses with it).
    """
    if method not in PAIR_METHODS:
        raise ValueError(f"unknown registration method {method!r}; "
                         f"choose from {', '.join(PAIR_METHODS)}")
    return PAIR_METHODS[method](np.asarray(points_src, np.float64), model_base, normals_base,
                           np.asarray(sensor_origin, np.float64), up_src, device)
