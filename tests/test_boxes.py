"""Oriented boxes: exact 3D IoU against closed forms and Monte Carlo, labels, KITTI round trip."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import get_robot, make_transform
from lrbo_lib.boxes import (
    OrientedBox,
    base_box,
    box_corners,
    box_iou_3d,
    from_kitti_line,
    kitti_rectification,
    points_in_box,
    to_kitti_line,
)


def _rz(deg):
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def test_iou_closed_forms():
    a = OrientedBox(np.eye(4), [1.0, 1.0, 1.0])
    assert box_iou_3d(a, a) == pytest.approx(1.0, abs=1e-12)
    # shifted by half a side: intersection 1/2, union 3/2
    assert box_iou_3d(a, OrientedBox(make_transform(t=[0.5, 0, 0]), [1, 1, 1])) == \
        pytest.approx(1 / 3, abs=1e-12)
    # a unit cube turned 45 deg about z: the octagon has area 2(sqrt2 - 1)
    inter = 2 * (np.sqrt(2) - 1)
    assert box_iou_3d(a, OrientedBox(make_transform(_rz(45)), [1, 1, 1])) == \
        pytest.approx(inter / (2 - inter), abs=1e-9)
    # nested boxes: IoU = volume ratio
    assert box_iou_3d(a, OrientedBox(np.eye(4), [0.5, 0.5, 0.5])) == pytest.approx(0.125)
    # disjoint and touching boxes
    assert box_iou_3d(a, OrientedBox(make_transform(t=[3, 0, 0]), [1, 1, 1])) == 0.0
    assert box_iou_3d(a, OrientedBox(make_transform(t=[1, 0, 0]), [1, 1, 1])) == \
        pytest.approx(0.0, abs=1e-9)


def test_iou_matches_monte_carlo_for_random_oriented_boxes():
    rng = np.random.default_rng(3)
    for k in range(5):
        a = OrientedBox(make_transform(Rotation.random(random_state=k).as_matrix(),
                                       rng.normal(0, 0.03, 3)), rng.uniform(0.1, 0.3, 3))
        b = OrientedBox(make_transform(Rotation.random(random_state=100 + k).as_matrix(),
                                       rng.normal(0, 0.03, 3)), rng.uniform(0.1, 0.3, 3))
        corners = np.vstack([box_corners(a), box_corners(b)])
        lo, hi = corners.min(0), corners.max(0)
        P = rng.uniform(lo, hi, size=(400_000, 3))
        ia, ib = points_in_box(P, a), points_in_box(P, b)
        mc = (ia & ib).sum() / (ia | ib).sum()
        exact = box_iou_3d(a, b)
        assert 0.0 < exact < 1.0
        assert exact == pytest.approx(mc, abs=0.01), k
        assert box_iou_3d(b, a) == pytest.approx(exact, abs=1e-9)


def test_iou_is_frame_independent():
    a = OrientedBox(make_transform(_rz(10), [0.1, 0, 0]), [0.2, 0.15, 0.3])
    b = OrientedBox(make_transform(_rz(-20), [0.12, 0.03, 0.02]), [0.18, 0.15, 0.25])
    T = make_transform(Rotation.random(random_state=7).as_matrix(), [1.0, -2.0, 0.5])
    assert box_iou_3d(a.transformed(T), b.transformed(T)) == pytest.approx(box_iou_3d(a, b),
                                                                           abs=1e-9)


def test_box_rejects_bad_sizes():
    with pytest.raises(ValueError, match="size_m"):
        OrientedBox(np.eye(4), [0.1, -0.1, 0.2])
    with pytest.raises(ValueError, match="size_m"):
        OrientedBox(np.eye(4), [0.1, 0.2])


def test_base_box_follows_theta1_and_contains_the_base():
    robot = get_robot("ur5e")
    q = np.array([0.6, -1.2, 1.0, 0.0, 0.0, 0.0])
    box = base_box(robot, q)
    # upright, yawed by theta1, standing on the mount (bottom at z = 0)
    assert np.allclose(box.T_cam_box[:3, 2], [0, 0, 1])
    assert np.degrees(np.arctan2(box.T_cam_box[1, 0], box.T_cam_box[0, 0])) == pytest.approx(
        np.degrees(0.6), abs=1e-6)
    assert box.centre[2] - box.size_m[2] / 2 == pytest.approx(0.0, abs=2e-3)
    parts = [p for p in robot.posed_meshes(q) if p.link in ("base", "shoulder_link")]
    V = np.vstack([p.vertices_base for p in parts])
    assert points_in_box(V, box, margin_m=1e-9).all()
    upper = [p for p in robot.posed_meshes(q) if p.link == "upper_arm_link"][0]
    assert not points_in_box(upper.vertices_base, box).all()
    # the label moves with the camera pose
    T = make_transform(Rotation.random(random_state=2).as_matrix(), [0.2, 0.1, 0.9])
    assert np.allclose(base_box(robot, q, T).T_cam_box, T @ box.T_cam_box)


def test_kitti_round_trip_and_upright_check():
    T_cam_base = make_transform(Rotation.random(random_state=5).as_matrix(), [0.1, 0.2, 0.8])
    box = base_box("ur5e", [1.1, -1.57, 0, 0, 0, 0], T_cam_base)
    R = kitti_rectification(T_cam_base[:3, 2])
    assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    line = to_kitti_line(box, R, score=0.9)
    f = line.split()
    assert f[0] == "RobotBase" and len(f) == 16
    assert float(f[8]) == pytest.approx(box.size_m[2], abs=1e-4)  # h is the base axis
    back = from_kitti_line(line, R)
    assert box_iou_3d(box, back) > 0.995
    assert np.abs(back.centre - box.centre).max() < 1e-4
    with pytest.raises(ValueError, match="upright"):
        to_kitti_line(box, kitti_rectification(T_cam_base[:3, 0]))
    with pytest.raises(ValueError, match="15 fields"):
        from_kitti_line("RobotBase 0 0", R)
