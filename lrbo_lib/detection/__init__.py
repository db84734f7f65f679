"""Robot-base detection: find the base in a raw camera-frame cloud and cut its ROI.

One entry point, :func:`detect_base`, and one result type, :class:`Detection` (candidates
as :class:`BaseCandidate`, best first). Detectors:

* ``learned`` (:mod:`.learned`): segmentation network + model box fit + learned score;
* ``geometric`` (:mod:`.geometric`): support planes + circles of the base's radius profile.

:mod:`.boxfit` places the base model on a cloud (shared by the learned detector and the
geometric box baseline :func:`detect_box_geometric`); :mod:`.nets` holds the networks.
All inputs and outputs are metres, camera frame. Detection never imports registration.
"""

from __future__ import annotations

import time

import numpy as np

from ..config import DetectionConfig
from ..pointcloud import smooth_depth_along_rays
from ..robots import get_robot, reference_cloud
from .boxfit import BoxFit, fit_base_box
from .geometric import (
    detect_base_geometric,
    detect_box_geometric,
    detect_rois,
    radius_profile,
    shape_signature_score,
)
from .learned import detect_base_learned
from .nets import detection_weights, score_weights
from .result import BaseCandidate, Detection

__all__ = ["detect_base", "Detection", "BaseCandidate", "BoxFit", "detect_base_geometric",
           "detect_base_learned", "detect_box_geometric", "fit_base_box", "detect_rois",
           "radius_profile", "shape_signature_score", "detection_weights", "score_weights",
           "roi_size"]


def roi_size(model_base, margin_m: float = 0.03) -> tuple[float, float]:
    """ROI cylinder (radius, height) in metres holding the posed model ``model_base``
    (base frame) whatever its yaw, plus ``margin_m``."""
    M = np.asarray(model_base)
    return (float(np.linalg.norm(M[:, :2], axis=1).max()) + margin_m,
            float(M[:, 2].max()) + margin_m)


def detect_base(points_cam, robot: str, joints_rad, config: DetectionConfig | None = None,
                *, model_base=None) -> Detection:
    """Base candidates with their ROIs (points inside a cylinder about each axis).

    Parameters
    ----------
    points_cam : (N, 3) metres, camera frame
    robot : robot name; joints_rad : (6,) the capture's joints (θ1, θ2 pose the model)
    config : :class:`lrbo_lib.config.DetectionConfig`
    model_base : the posed reference model (M, 3), if the caller has it already

    ``config.detector == "learned"`` on a robot without shipped detection weights runs the
    geometric detector instead; the result's ``note`` says so (and the calibration's
    quality report repeats it). A missing scoring-head file beside existing segmentation
    weights is an error naming the file.
    """
    cfg = config or DetectionConfig()
    rob = get_robot(robot)
    if model_base is None:
        model_base, _ = reference_cloud(rob, joints_rad)
    rr, hh = roi_size(model_base, cfg.roi_margin_m)
    detector, note = cfg.detector, ""
    if detector == "learned" and not detection_weights(rob.name).is_file():
        detector = "geometric"
        note = (f"no learned detection weights for {rob.name} "
                f"({detection_weights(rob.name).name}); the geometric detector ran")
    if detector == "geometric":
        base, _ = reference_cloud(rob, joints_rad, links=rob.reference_links[:2])
        det = detect_base_geometric(points_cam, radius_profile_m=radius_profile(base),
                                    roi_radius_m=rr, roi_height_m=hh,
                                    max_candidates=cfg.max_circles,
                                    min_height_m=cfg.min_height_m)
    else:
        t0 = time.perf_counter()

        def learned(points):
            return detect_base_learned(points, rob.name, score_threshold=cfg.score_threshold,
                                       max_proposals=cfg.max_proposals,
                                       stop_score=cfg.stop_score, device=cfg.device)

        det = learned(points_cam)
        P = np.asarray(points_cam, dtype=np.float64)
        if not det.ok and cfg.smoothed_retry_neighbours > 1 and len(P) and \
                np.all(P[:, 2] > 0):
            # a camera noisier than the training cell's: look again with its depth noise
            # averaged down; the ROI below is cut from the measured cloud all the same
            again = learned(smooth_depth_along_rays(P, cfg.smoothed_retry_neighbours))
            if again.ok:
                note = (f"the learned detector found no base in the cloud as measured "
                        f"({det.reason}); it found one with each point's depth averaged "
                        f"over its {cfg.smoothed_retry_neighbours} nearest neighbours (a "
                        "noisy camera?); the registration uses the measured cloud")
                again.time_s += det.time_s
                det = again
            else:
                det.time_s += again.time_s
        if det.ok:
            # the registration works on a yaw-free cylinder ROI about each kept box's axis
            keep = [c for c in det.candidates
                    if c.score >= cfg.keep_score_ratio * det.best.score]
            cands = [BaseCandidate(c.centre_cam, c.normal_cam, roi, c.score, c.plane, c.box,
                                   c.quality)
                     for c, roi in zip(keep, detect_rois(points_cam, keep, rr, hh,
                                                         cfg.min_height_m))]
            det = Detection(True, "", cands, [c.plane for c in cands],
                            time.perf_counter() - t0, "learned")
    det.note = note
    if not det.ok:  # what a user can check and the detector cannot (simulated: a cloud
        # 10% too large or small in every direction is "not found", best score 0.03-0.17)
        det.reason += (" (if the base is in view: is the cloud in metres, or in mm with "
                       "units \"mm\" in capture.json, in the camera's optical frame, and its "
                       "depth scale within a few % of the truth?)")
    return det
