"""The geometric base detector (lrbo_lib.detection.geometric) on simulated captures: it must
put a candidate on the true base origin and support-plane normal, also after a seeded
camera motion, and say why when there is nothing to find. All data here is simulated."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib.boxes import base_box, box_iou_3d
from lrbo_lib.config import DetectionConfig
from lrbo_lib.detection import (
    detect_base,
    detect_base_geometric,
    detect_box_geometric,
    detect_rois,
    radius_profile,
    roi_size,
    shape_signature_score,
)
from lrbo_lib.robots import get_robot, reference_cloud
from lrbo_lib.sim.cell import LABELS, simulate_capture
from lrbo_lib.transforms import make_transform, transform_points

MAX_CENTRE_M = 0.02   # the axis foot, from circles fitted to a noisy 5 mm voxel cloud
MAX_NORMAL_DEG = 2.0  # the support plane, from thousands of table points
ROBOT = get_robot("ur5e")


def _detect(points_cam, joints_rad, **kw):
    model, _ = reference_cloud(ROBOT, joints_rad)
    base, _ = reference_cloud(ROBOT, joints_rad, links=ROBOT.reference_links[:2])
    rr, hh = roi_size(model)
    return detect_base_geometric(points_cam, radius_profile_m=radius_profile(base),
                                 roi_radius_m=rr, roi_height_m=hh, max_candidates=8, **kw)


def _angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def _base_candidate(det, T_cam_base):
    """The candidate nearest the true base origin, its distance and normal error."""
    d = [np.linalg.norm(c.centre_cam - T_cam_base[:3, 3]) for c in det.candidates]
    c = det.candidates[int(np.argmin(d))]
    return c, float(min(d)), _angle_deg(c.normal_cam, T_cam_base[:3, 2])


def test_a_candidate_sits_on_the_true_base(eye_to_hand_sim):
    sim = eye_to_hand_sim
    cap = sim.capture
    T = cap.T_cam_base_gt()
    det = _detect(cap.points_cam, cap.joints_rad)
    assert det.ok and det.reason == "" and det.detector == "geometric"
    c, dist, ang = _base_candidate(det, T)
    assert dist < MAX_CENTRE_M, dist
    assert ang < MAX_NORMAL_DEG, ang
    # its plane is the mounting surface: the true base origin lies on it
    assert abs(c.plane[:3] @ T[:3, 3] + c.plane[3]) < 0.005
    assert np.allclose(c.plane[:3], c.normal_cam)
    # the ROI cylinder holds the labelled base points (minus the table-level rim)
    base = np.flatnonzero(sim.scan.labels == LABELS["base"])
    assert np.isin(base, c.roi_index).mean() > 0.9
    # candidates come best circle score first
    scores = [k.score for k in det.candidates]
    assert scores == sorted(scores, reverse=True)


@pytest.fixture(scope="module")
def clutter_free_sim():
    return simulate_capture(mode="eye-in-hand", seed=3, clutter=False)


def test_without_clutter_the_best_candidate_is_the_base(clutter_free_sim):
    sim = clutter_free_sim
    T = sim.capture.T_cam_base_gt()
    det = _detect(sim.capture.points_cam, sim.capture.joints_rad)
    assert det.ok
    assert np.linalg.norm(det.best.centre_cam - T[:3, 3]) < MAX_CENTRE_M
    assert _angle_deg(det.best.normal_cam, T[:3, 2]) < MAX_NORMAL_DEG


def test_follows_a_seeded_camera_motion(eye_to_hand_sim):
    """Move the camera by a seeded rigid transform (up to 15 deg, 5 cm): the base is found
    where that transform puts it."""
    cap = eye_to_hand_sim.capture
    rng = np.random.default_rng(7)
    rv = rng.normal(size=3)
    rv *= np.radians(rng.uniform(8, 15)) / np.linalg.norm(rv)
    T_new_cam = make_transform(Rotation.from_rotvec(rv).as_matrix(), rng.uniform(-0.05, 0.05, 3))
    T = T_new_cam @ cap.T_cam_base_gt()
    det = _detect(transform_points(T_new_cam, cap.points_cam), cap.joints_rad)
    assert det.ok
    _, dist, ang = _base_candidate(det, T)
    assert dist < MAX_CENTRE_M and ang < MAX_NORMAL_DEG, (dist, ang)


def test_shape_signature_prefers_the_base(eye_to_hand_sim):
    """The yaw-invariant signature scores the base's ROI above a clutter candidate's."""
    cap = eye_to_hand_sim.capture
    T = cap.T_cam_base_gt()
    model, _ = reference_cloud(ROBOT, cap.joints_rad)
    rr, hh = roi_size(model)
    det = _detect(cap.points_cam, cap.joints_rad)
    base, _, _ = _base_candidate(det, T)
    others = [c for c in det.candidates
              if np.linalg.norm(c.centre_cam - T[:3, 3]) > 0.3]
    assert others
    sig = [shape_signature_score(cap.points_cam, c, c.roi_index, model, roi_radius_m=rr,
                                 roi_height_m=hh) for c in [base] + others]
    assert sig[0] > 0.5 and sig[0] > max(sig[1:]), sig


def test_detect_rois_is_a_cylinder_above_the_plane():
    from lrbo_lib.detection import BaseCandidate

    P = np.array([[0.0, 0.0, 0.05],    # on the axis, 5 cm up: in
                  [0.09, 0.0, 0.3],    # 9 cm from the axis: in
                  [0.11, 0.0, 0.3],    # 11 cm: out
                  [0.0, 0.0, 0.005],   # below min height: out
                  [0.0, 0.0, -0.1],    # under the plane: out
                  [0.0, 0.05, 0.79]])  # above the cylinder: out
    c = BaseCandidate(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros(0, int), 1.0)
    (roi,) = detect_rois(P, [c], 0.1, 0.75, 0.01)
    assert roi.tolist() == [0, 1]


def test_radius_profile_of_the_ur5e_base():
    base, _ = reference_cloud(ROBOT, np.zeros(6), links=ROBOT.reference_links[:2])
    h, r = radius_profile(base)
    assert np.all(np.diff(h) > 0) and h[0] < 0.02
    assert r[0] == pytest.approx(0.0755, abs=0.004)  # the base cylinder's radius
    assert np.all(r > 0.05) and np.all(r < 0.08)


def test_nothing_to_find_says_why():
    rng = np.random.default_rng(0)
    scatter = rng.uniform(-0.5, 0.5, (3000, 3)) + [0, 0, 1.0]  # no plane holds 150 points
    det = detect_base_geometric(scatter)
    assert not det.ok and "no support plane" in det.reason and det.best is None
    n = 20000
    patch = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n),
                             0.8 + 0.001 * rng.normal(size=n)])
    det = detect_base_geometric(patch)
    assert not det.ok and "base not visible" in det.reason and len(det.planes) >= 1
    with pytest.raises(ValueError, match="points_cam"):
        detect_base_geometric(np.zeros((10, 2)))


def test_detect_base_routes_to_the_geometric_detector(eye_to_hand_sim):
    cap = eye_to_hand_sim.capture
    det = detect_base(cap.points_cam, "ur5e", cap.joints_rad,
                      DetectionConfig(detector="geometric"))
    assert det.ok and det.detector == "geometric" and det.note == ""
    _, dist, ang = _base_candidate(det, cap.T_cam_base_gt())
    assert dist < MAX_CENTRE_M and ang < MAX_NORMAL_DEG


def test_box_baseline_boxes_the_base(clutter_free_sim):
    """The baseline boxes the highest-scoring circle (on cluttered scenes that can be a
    clutter cylinder: benchmarks/detection.py); without clutter that is the base."""
    cap = clutter_free_sim.capture
    T = cap.T_cam_base_gt()
    det = detect_box_geometric(cap.points_cam, cap.joints_rad)
    assert det.ok and det.detector == "geometric-box", det.reason
    c = det.best
    assert box_iou_3d(c.box, base_box(ROBOT, cap.joints_rad, T)) > 0.8
    assert c.score == pytest.approx(min(1.0, c.coverage / 0.5))
    assert np.linalg.norm(c.centre_cam - T[:3, 3]) < MAX_CENTRE_M
