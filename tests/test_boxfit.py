"""The model box fit (lrbo_lib.detection.boxfit), shared by the learned detector and the
geometric box baseline: it must place the base template where the simulator put the base,
and return ok=False with the reason when it cannot. All data here is simulated."""

import numpy as np

from lrbo_lib.boxes import base_box, box_iou_3d
from lrbo_lib.detection.boxfit import (
    MAX_POINTS,
    BoxFit,
    fit_base_box,
    lift_axis_distance,
    plane_near,
)
from lrbo_lib.pointcloud import stride_subsample
from lrbo_lib.robots import get_robot
from lrbo_lib.transforms import make_transform, rotation_z

ROBOT = get_robot("ur5e")


def _sub(P):
    return P[stride_subsample(len(P), MAX_POINTS)]


def _yaw_error_deg(T_a, T_b):
    """Angle between the x axes of two upright boxes, modulo 90 deg (the UR5e label box
    is square in x and y, 0.151 m)."""
    c = np.clip(T_a[:3, 0] @ T_b[:3, 0], -1.0, 1.0)
    ang = np.degrees(np.arccos(c))
    return min(ang % 90.0, 90.0 - ang % 90.0)


def test_fit_near_the_true_base(eye_to_hand_sim):
    cap = eye_to_hand_sim.capture
    T = cap.T_cam_base_gt()
    truth = base_box(ROBOT, cap.joints_rad, T)
    # a guess 5 cm up the axis and 3 cm off it, as a proposal's centroid would be
    guess = T[:3, 3] + 0.05 * T[:3, 2] + 0.03 * T[:3, 0]
    fit = fit_base_box(_sub(cap.points_cam), guess, "ur5e")
    assert isinstance(fit, BoxFit) and fit.ok and fit.reason == ""
    c = fit.candidate
    assert box_iou_3d(c.box, truth) > 0.8
    assert np.linalg.norm(c.centre_cam - T[:3, 3]) < 0.01  # axis foot on the table
    assert np.degrees(np.arccos(np.clip(c.normal_cam @ T[:3, 2], -1, 1))) < 1.0
    assert np.degrees(np.arccos(np.clip(c.box.T_cam_box[:3, 2] @ T[:3, 2], -1, 1))) < 1.0
    assert 0.5 < c.coverage <= 1.0 and c.quality["explained"] > 0.5
    assert np.isnan(c.score) and len(c.roi_index) == 0  # for the caller to fill in


def test_fit_follows_a_seeded_yaw_of_the_base(eye_to_hand_sim):
    """The same fit, with the true box yawed about the base axis by a seeded angle: the
    template must follow the base (the shoulder breaks the cylinder's symmetry)."""
    cap = eye_to_hand_sim.capture
    T = cap.T_cam_base_gt()
    fit = fit_base_box(_sub(cap.points_cam), T[:3, 3] + 0.05 * T[:3, 2], "ur5e")
    truth = base_box(ROBOT, cap.joints_rad, T)
    assert fit.ok
    # a box yawed 30 deg away from the truth overlaps it clearly less than the fit
    wrong = base_box(ROBOT, cap.joints_rad, T @ rotation_z(np.radians(30)))
    assert box_iou_3d(fit.candidate.box, truth) > box_iou_3d(wrong, truth) + 0.05
    assert _yaw_error_deg(fit.candidate.box.T_cam_box, truth.T_cam_box) < 5.0


def test_given_plane_skips_the_plane_search(eye_to_hand_sim):
    cap = eye_to_hand_sim.capture
    T = cap.T_cam_base_gt()
    n = T[:3, 2]
    plane = np.concatenate([n, [-n @ T[:3, 3]]])
    fit = fit_base_box(_sub(cap.points_cam), T[:3, 3] + 0.05 * n, "ur5e", plane=plane)
    assert fit.ok
    np.testing.assert_array_equal(fit.candidate.plane, plane)
    assert box_iou_3d(fit.candidate.box, base_box(ROBOT, cap.joints_rad, T)) > 0.8


def test_plane_near_finds_the_mounting_surface(eye_to_hand_sim):
    cap = eye_to_hand_sim.capture
    T = cap.T_cam_base_gt()
    pl = plane_near(_sub(cap.points_cam), T[:3, 3] + 0.05 * T[:3, 2],
                    np.random.default_rng(0))
    assert pl is not None
    assert np.degrees(np.arccos(np.clip(pl[:3] @ T[:3, 2], -1, 1))) < 1.0
    assert abs(pl[:3] @ T[:3, 3] + pl[3]) < 0.004
    assert pl[3] > 0  # the camera (origin) on the positive side


def test_no_plane_is_reported_not_guessed():
    rng = np.random.default_rng(1)
    # sparse enough that no 12 mm slab around the guess holds the 40 points of a plane
    scatter = rng.uniform(-0.5, 0.5, (3000, 3)) + [0, 0, 1.0]
    fit = fit_base_box(scatter, np.array([0.0, 0.0, 1.0]), "ur5e")
    assert not fit.ok and fit.candidate is None
    assert fit.reason == "no support plane under the guess"


def test_a_bare_plane_has_too_few_points_above_it():
    rng = np.random.default_rng(2)
    n = 20000
    # y points down: a bare table 0.3 m below the lens
    table = np.column_stack([rng.uniform(-0.5, 0.5, n), 0.3 + 0.0005 * rng.normal(size=n),
                             rng.uniform(0.5, 1.5, n)])
    plane = np.array([0.0, -1.0, 0.0, 0.3])  # n . p + d = 0, camera on the positive side
    fit = fit_base_box(table, np.array([0.0, 0.25, 1.0]), "ur5e", plane=plane)
    assert not fit.ok and "points above the support plane" in fit.reason


def test_fit_on_detection_scenes_from_offset_guesses(detection_scenes):
    """A proposal's centre is often 5-10 cm off the axis (toward the arm or the camera):
    the fit must still land on the base, not half a radius away or flipped onto the
    upper-arm housing."""
    _, data = detection_scenes
    s = max((s for s in data if s.box is not None), key=lambda s: s.n_base_points)
    P = _sub(s.points_cam)
    base = s.points_cam[s.labels == 1]
    arm = s.points_cam[s.labels == 2]
    ious = []
    for off in ([0.06, 0, 0], [-0.06, 0, 0], [0, 0.06, 0], [0, -0.06, 0]):
        fit = fit_base_box(P, base.mean(0) + off, seed_points_cam=base + off)
        ious.append(box_iou_3d(fit.candidate.box, s.box) if fit.ok else 0.0)
    # a seed set that mixes the base with the upper arm (a merged proposal)
    mixed = np.vstack([base[::4], arm[np.linalg.norm(arm - base.mean(0), axis=1) < 0.3][::4]])
    fit = fit_base_box(P, mixed.mean(0), seed_points_cam=mixed)
    ious.append(box_iou_3d(fit.candidate.box, s.box) if fit.ok else 0.0)
    assert min(ious) > 0.7 and np.median(ious) > 0.9, ious


def test_fit_recovers_the_label_boxes(detection_scenes):
    _, data = detection_scenes
    ious = []
    for s in data:
        if s.box is None or s.n_base_points < 1000:
            continue
        # a rough guess: the base points' centroid shifted by 3 cm
        fit = fit_base_box(_sub(s.points_cam), s.points_cam[s.labels == 1].mean(0) + [0.03, 0, 0])
        assert fit.ok, fit.reason
        ious.append(box_iou_3d(fit.candidate.box, s.box))
        # the plane is the table: the box stands on it, upright
        up = fit.candidate.box.T_cam_box[:3, 2]
        assert np.degrees(np.arccos(np.clip(up @ s.up_cam, -1, 1))) < 1.0
    assert len(ious) >= 3 and np.median(ious) > 0.9, ious


def test_lift_axis_distance():
    T_link = make_transform(None, [1.0, 2.0, 3.0])  # the lift axis: the link's y axis
    P = np.array([[1.0, 5.0, 3.0], [1.3, 2.0, 3.4], [1.0, -7.0, 3.2]])
    np.testing.assert_allclose(lift_axis_distance(P, T_link), [0.0, 0.5, 0.2], atol=1e-12)
