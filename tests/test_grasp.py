"""Cube grasping: detection accuracy, the success criterion's edges, the no-cube error and
the move boundary (execute_grasp). Scenes are SIMULATED."""

from __future__ import annotations

import numpy as np
import pytest

from lrbo_lib.grasp import (
    ROBOTIQ_2F85,
    CubeNotFoundError,
    detect_cube,
    execute_grasp,
    grasp_outcome,
    plan_grasp,
    wrap_cube_yaw,
)
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.cell import Scene, cylinder_mesh, render
from lrbo_lib.sim.poses import random_flange_camera_mount
from lrbo_lib.sim.tabletop import (
    build_tabletop,
    perturb_calibration,
    run_trial,
    simulate_trials,
)
from lrbo_lib.transforms import make_transform, rotation_z, transform_points

X_TRUE = random_flange_camera_mount(np.random.default_rng(7))


@pytest.fixture(scope="module")
def trials():
    return simulate_trials(X_TRUE, sizes_m=(0.02, 0.04), n_per_size=2, seed=11)


def _cube_yaw_err_deg(a, b):
    return abs(np.degrees(float(wrap_cube_yaw(a - b))))


def test_detect_cube_centre_yaw_size_against_truth(trials):
    for t in trials:
        P = transform_points(t.T_base_cam, t.points_cam)
        P_in = P.copy()
        cube = detect_cube(P, np.random.default_rng(0))
        assert np.array_equal(P, P_in)  # input untouched
        assert np.linalg.norm(cube.centre_base[:2] - t.cube_centre_base[:2]) < 1.5e-3
        assert abs(cube.centre_base[2] - t.cube_centre_base[2]) < 1.5e-3
        # 20 mm tops are ~15 px wide: yaw to a few degrees (the pads tolerate 15)
        assert _cube_yaw_err_deg(cube.yaw_rad, t.cube_yaw_rad) < 5.0
        assert abs(cube.size_m - t.size_m) < 2.5e-3
        assert -np.pi / 4 <= cube.yaw_rad < np.pi / 4


def test_true_calibration_grasps_and_a_wrong_one_misses(trials):
    t = trials[0]  # a 20 mm cube
    assert run_trial(t, X_TRUE)["success"]
    X_bad = X_TRUE.copy()
    X_bad[:3, 3] += X_TRUE[:3, :3] @ [0.012, 0.0, 0.0]  # 12 mm sideways in the camera frame
    row = run_trial(t, X_bad)
    assert not row["success"] and row["centre_error_mm"] > 8


def _tcp(x=0.0, y=0.0, tip_mm=5.0, yaw_deg=0.0, size=0.02):
    R = rotation_z(np.radians(yaw_deg))[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    z = tip_mm / 1e3 + ROBOTIQ_2F85.pad_length_m / 2
    return make_transform(R, [x, y, z])


@pytest.mark.parametrize("kw, ok, why", [
    ({}, True, ""),
    ({"y": 0.0079}, True, ""),
    ({"y": -0.0081}, False, "lateral"),
    ({"yaw_deg": 14.9}, True, ""),
    ({"yaw_deg": 15.1}, False, "yaw"),
    ({"yaw_deg": 90.0 - 3.0}, True, ""),        # 90-degree symmetry of a cube
    ({"yaw_deg": 45.0}, False, "yaw"),
    ({"x": 0.0099}, True, ""),                   # opening 40 mm for 20 mm: 10 mm a side
    ({"x": 0.0101}, False, "lands on the cube"),
    ({"tip_mm": -0.1}, False, "into the table"),
    ({"tip_mm": 0.0}, True, ""),
    ({"tip_mm": 10.0}, True, ""),                # window top: min(20 - 8, 20 / 2)
    ({"tip_mm": 10.2}, False, "too shallow"),
])
def test_success_criterion_edges(kw, ok, why):
    out = grasp_outcome(_tcp(**kw), ROBOTIQ_2F85.opening_for(0.02), [0, 0, 0.01], 0.0, 0.02)
    assert out.success is ok
    if why:
        assert any(why in r for r in out.reasons), out.reasons


def test_yaw_error_shrinks_the_landing_clearance():
    # 40 mm cube, 60 mm opening: 10 mm clearance at 0 deg, 20 * (cos + sin - 1) = 3.2 mm less at 10 deg
    o = ROBOTIQ_2F85.opening_for(0.04)
    assert grasp_outcome(_tcp(x=0.0075), o, [0, 0, 0.02], 0.0, 0.04).success
    assert not grasp_outcome(_tcp(x=0.0075, yaw_deg=10), o, [0, 0, 0.02], 0.0, 0.04).success
    with pytest.raises(ValueError, match="stroke"):
        grasp_outcome(_tcp(), o, [0, 0, 0.05], 0.0, 0.09)


def _render_only(scene, rng):
    from lrbo_lib.sim.poses import look_at

    T = look_at([0.5, 0.05, 0.45], [0.5, 0.0, 0.0])
    return transform_points(T, render(scene, T, rng=rng).points_cam)


def test_no_cube_is_a_clear_error():
    rng = np.random.default_rng(3)
    scene, _, _ = build_tabletop(rng, 0.03)
    keep = [i for i, n in enumerate(scene.names) if n != "cube"]
    sc = Scene([scene.vertices[i] for i in keep], [scene.faces[i] for i in keep],
               [scene.labels[i] for i in keep], [scene.black[i] for i in keep],
               [scene.names[i] for i in keep])
    # a cylinder as tall as it is wide has a square bounding box: still no cube
    sc.add(*cylinder_mesh(0.015, 0.03, make_transform(t=[0.5, 0.0, 0.015])), 4, name="can")
    with pytest.raises(CubeNotFoundError, match="no cube found"):
        detect_cube(_render_only(sc, rng), rng)
    with pytest.raises(ValueError, match="points_base"):
        detect_cube(np.zeros((10, 2)), rng)


class FakeRobot:
    def __init__(self):
        self.calls = []

    def move_joints(self, q, speed, acc):
        self.calls.append((np.array(q), speed, acc))


class FakeGripper:
    def __init__(self):
        self.calls = []

    def open(self, width_m):
        self.calls.append(("open", width_m))

    def close(self):
        self.calls.append(("close",))


def test_execute_grasp_needs_confirmation(trials):
    t = trials[1]
    rng = np.random.default_rng(0)
    cube = detect_cube(transform_points(t.T_base_cam, t.points_cam), rng)
    plan = plan_grasp(cube, get_robot("ur5e"), rng=rng, q_seed=t.q_scan)
    assert plan.reachable
    robot, grip = FakeRobot(), FakeGripper()
    with pytest.raises(ValueError, match="confirm=True"):
        execute_grasp(robot, plan)
    with pytest.raises(ValueError, match="confirm=True"):
        execute_grasp(robot, plan, confirm="yes")
    assert robot.calls == [] and grip.calls == []
    log = execute_grasp(robot, plan, confirm=True, gripper=grip)
    assert [c[0] for c in log] == ["move_joints", "open", "move_joints", "close", "move_joints"]
    assert np.allclose(robot.calls[1][0], plan.q_grasp) and np.allclose(robot.calls[2][0],
                                                                         plan.q_pre)
    assert grip.calls[0] == ("open", plan.opening_m)
    tcp = get_robot("ur5e").fk(plan.q_grasp) @ ROBOTIQ_2F85.T_flange_tcp
    assert np.allclose(tcp, plan.T_base_tcp, atol=1e-6)
    plan.q_grasp = None
    with pytest.raises(ValueError, match="no IK solution"):
        execute_grasp(FakeRobot(), plan, confirm=True)
    with pytest.raises(ValueError, match="move_joints"):
        execute_grasp(object(), plan, confirm=True)


def test_perturbation_has_the_requested_size():
    from lrbo_lib.transforms import transform_errors

    rng = np.random.default_rng(5)
    e = transform_errors(perturb_calibration(X_TRUE, rng, rotation_deg=1.0), X_TRUE)
    assert abs(e["rotation_deg"] - 1.0) < 1e-9
    e = transform_errors(perturb_calibration(X_TRUE, rng, translation_mm=3.0), X_TRUE)
    assert abs(e["translation_mm"] - 3.0) < 1e-9 and e["rotation_deg"] < 1e-5


def test_clearance_sweep_rejudges_the_same_grasp(trials):
    """A 4 mm error along the camera's x: fine at the default 10 mm a side, a miss once the
    fingers open to only 1-2 mm a side; the true calibration holds down to 1 mm."""
    from lrbo_lib.sim.tabletop import summarise_grasps

    t = trials[0]
    good = run_trial(t, X_TRUE)
    assert good["success_by_clearance"]["10"] == good["success"]
    assert all(good["success_by_clearance"].values())
    rows = [{"calibration": "true", **good}]
    for d in (0.004, -0.004):
        X_bad = X_TRUE.copy()
        X_bad[:3, 3] += X_TRUE[:3, :3] @ [d, 0.0, 0.0]
        rows.append({"calibration": "off", **run_trial(t, X_bad)})
    for r in rows[1:]:
        c = r["success_by_clearance"]
        assert c["10"] and r["success"]
        flags = [c[k] for k in sorted(c, key=float)]
        assert flags == sorted(flags)          # more clearance never turns a hit into a miss
    s = summarise_grasps(rows)
    assert s["true"]["min_clearance_mm"] == 1.0
    assert s["off"]["min_clearance_mm"] is not None and s["off"]["min_clearance_mm"] > 1.0
    with pytest.raises(ValueError, match="clearance"):
        ROBOTIQ_2F85.opening_for(0.02, -0.001)
