"""Tests for lrbo_lib.capture: round trips, kinematics sources and every validation path."""

import json
import re

import numpy as np
import pytest

from lrbo_lib import robots, transforms
from lrbo_lib.capture import Capture, CaptureError, load_capture, load_captures, save_capture

F32 = dict(rtol=0, atol=1e-6)  # float32 storage of ~1 m coordinates


def _points(rng, n=500):
    """Points in a box 0.5-1.0 m in front of the camera (camera frame, metres)."""
    return np.column_stack([rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n),
                            rng.uniform(0.5, 1.0, n)])


def _capture(mode="eye-in-hand", seed=0, tcp=True):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, 6)
    gt = transforms.random_transform(rng, max_translation_m=0.5)
    key = "T_flange_cam" if mode == "eye-in-hand" else "T_base_cam"
    tcp_pose = transforms.ur_pose_from_transform(robots.get_robot("ur5e").fk(q)) if tcp else None
    return Capture(_points(rng), "ur5e", mode, q, tcp_pose, {key: gt},
                   meta={"seed": seed, "label": "synthetic"})


@pytest.fixture
def folder(tmp_path):
    """A valid saved capture folder (metres)."""
    return save_capture(_capture(), tmp_path / "cap")


_DROP = object()


def _edit(folder, **changes):
    doc = json.loads((folder / "capture.json").read_text())
    for k, v in changes.items():
        if v is _DROP:
            doc.pop(k)
        else:
            doc[k] = v
    (folder / "capture.json").write_text(json.dumps(doc))


def _write_cloud(folder, points):
    pts = np.asarray(points, dtype="<f4")
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(pts)}\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + pts.tobytes())


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("units", ["m", "mm"])
@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_round_trip(tmp_path, units, mode):
    cap = _capture(mode)
    before = cap.points_cam.copy()
    out = save_capture(cap, tmp_path / "c", units=units)
    np.testing.assert_array_equal(cap.points_cam, before)  # not mutated
    assert json.loads((out / "capture.json").read_text())["units"] == units
    back = load_capture(out)
    np.testing.assert_allclose(back.points_cam, cap.points_cam, **F32)
    assert back.points_cam.dtype == np.float64
    np.testing.assert_allclose(back.T_base_flange(), cap.T_base_flange(), atol=1e-12)
    np.testing.assert_allclose(back.joints_rad, cap.joints_rad, atol=0)
    assert back.ground_truth.keys() == cap.ground_truth.keys()
    for k in cap.ground_truth:
        np.testing.assert_allclose(back.ground_truth[k], cap.ground_truth[k], atol=1e-12)
    assert (back.robot, back.mode, back.meta) == (cap.robot, cap.mode, cap.meta)
    assert back.source == str(out)


def test_mm_file_holds_millimetres(tmp_path):
    cap = _capture()
    out = save_capture(cap, tmp_path / "c", units="mm")
    body = (out / "cloud.ply").read_bytes().split(b"end_header\n", 1)[1]
    raw = np.frombuffer(body, dtype="<f4").reshape(-1, 3)
    np.testing.assert_allclose(raw, cap.points_cam * 1000, rtol=1e-6)
    doc = json.loads((out / "capture.json").read_text())
    np.testing.assert_allclose(doc["tcp_pose"], cap.tcp_pose)  # always metres


def test_reads_open3d_ply_and_drops_nan(tmp_path):
    import open3d as o3d

    cap = _capture(tcp=False)
    out = save_capture(cap, tmp_path / "c")
    pts = cap.points_cam.copy()
    pts[:10] = np.nan
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    o3d.io.write_point_cloud(str(out / "cloud.ply"), pcd, write_ascii=True)
    back = load_capture(out)
    assert back.points_cam.shape == (len(pts) - 10, 3)
    np.testing.assert_allclose(back.points_cam, cap.points_cam[10:], atol=1e-6)


def test_load_captures(tmp_path):
    folders = [save_capture(_capture(seed=s), tmp_path / f"c{s}") for s in range(3)]
    caps = load_captures(folders)
    assert [c.meta["seed"] for c in caps] == [0, 1, 2]


def test_with_points_is_a_copy():
    cap = _capture()
    new = cap.with_points(np.zeros((5, 3)))
    assert new.points_cam.shape == (5, 3) and cap.points_cam.shape == (500, 3)
    new.joints_rad[0] = 99.0
    new.meta["label"] = "changed"
    assert cap.joints_rad[0] != 99.0 and cap.meta["label"] == "synthetic"


# ---------------------------------------------------------------- kinematics / GT
def test_tcp_pose_matches_fk():
    with_tcp, without = _capture(tcp=True), _capture(tcp=False)
    np.testing.assert_allclose(with_tcp.T_base_flange(), without.T_base_flange(), atol=1e-9)


def test_tcp_pose_is_authoritative():
    cap = _capture()
    cap.tcp_pose = cap.tcp_pose + np.array([0.001, 0, 0, 0, 0, 0])
    fk = robots.get_robot("ur5e").fk(cap.joints_rad)
    np.testing.assert_allclose(cap.T_base_flange()[:3, 3] - fk[:3, 3], [0.001, 0, 0], atol=1e-9)


def test_T_cam_base_gt_eye_in_hand():
    cap = _capture("eye-in-hand")
    T = cap.T_cam_base_gt()
    np.testing.assert_allclose(
        cap.T_base_flange() @ cap.ground_truth["T_flange_cam"] @ T, np.eye(4), atol=1e-12)


def test_T_cam_base_gt_eye_to_hand():
    cap = _capture("eye-to-hand")
    np.testing.assert_allclose(cap.ground_truth["T_base_cam"] @ cap.T_cam_base_gt(),
                               np.eye(4), atol=1e-12)


def test_T_cam_base_gt_none_without_ground_truth():
    cap = _capture()
    cap.ground_truth = None
    assert cap.T_cam_base_gt() is None


# ------------------------------------------------------------------- error paths
def test_folder_missing(tmp_path):
    with pytest.raises(CaptureError, match="does not exist"):
        load_capture(tmp_path / "nope")


def test_folder_is_a_file(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(CaptureError, match="is not a folder"):
        load_capture(tmp_path / "f")


@pytest.mark.parametrize("name", ["cloud.ply", "capture.json"])
def test_file_missing(folder, name):
    (folder / name).unlink()
    with pytest.raises(CaptureError, match=f"{name} missing"):
        load_capture(folder)


def test_invalid_json(folder):
    (folder / "capture.json").write_text('{"robot": "ur5e",\n  "mode": }')
    with pytest.raises(CaptureError, match=r"not valid JSON.*line 2 column"):
        load_capture(folder)


def test_json_not_object(folder):
    (folder / "capture.json").write_text("[1, 2]")
    with pytest.raises(CaptureError, match="must hold a JSON object, got list"):
        load_capture(folder)


def test_unknown_field(folder):
    _edit(folder, seed=3)
    with pytest.raises(CaptureError, match=r"unknown field\(s\) \['seed'\]; allowed: .*meta"):
        load_capture(folder)


def test_unknown_fields_under_meta_are_fine(folder):
    _edit(folder, meta={"anything": {"nested": [1, 2]}})
    assert load_capture(folder).meta == {"anything": {"nested": [1, 2]}}


@pytest.mark.parametrize("key", ["robot", "mode", "joints_rad", "units"])
def test_missing_required(folder, key):
    _edit(folder, **{key: _DROP})
    with pytest.raises(CaptureError, match=rf"missing required field\(s\) \['{key}'\]"):
        load_capture(folder)


@pytest.mark.parametrize("bad", [[0.0] * 5, [0, 0, 0, 0, 0, "x"], [0, 0, 0, 0, 0, None],
                                 "0 0 0 0 0 0", [0, 0, 0, 0, 0, True]])
def test_bad_joints(folder, bad):
    _edit(folder, joints_rad=bad)
    with pytest.raises(CaptureError, match="joints_rad must be 6 finite numbers"):
        load_capture(folder)


def test_nan_joints(folder):
    _edit(folder, joints_rad=[float("nan"), 0, 0, 0, 0, 0])  # json writes a bare NaN
    with pytest.raises(CaptureError, match="joints_rad must be 6 finite numbers"):
        load_capture(folder)


def test_bad_tcp_pose(folder):
    _edit(folder, tcp_pose=[0.1, 0.2])
    with pytest.raises(CaptureError, match="tcp_pose must be 6 finite numbers or null"):
        load_capture(folder)


def test_null_tcp_pose_uses_fk(folder):
    _edit(folder, tcp_pose=None)
    cap = load_capture(folder)
    assert cap.tcp_pose is None
    np.testing.assert_allclose(cap.T_base_flange(), robots.get_robot("ur5e").fk(cap.joints_rad))


def test_bad_units(folder):
    _edit(folder, units="cm")
    with pytest.raises(CaptureError, match="units must be 'm' or 'mm', got 'cm'"):
        load_capture(folder)


def test_bad_mode(folder):
    _edit(folder, mode="eye_in_hand")
    with pytest.raises(CaptureError, match="mode must be one of"):
        load_capture(folder)


def test_ground_truth_key_must_match_mode(folder):
    _edit(folder, ground_truth={"T_base_cam": np.eye(4).tolist()})
    with pytest.raises(CaptureError, match="ground_truth for mode 'eye-in-hand' must be"):
        load_capture(folder)


def test_ground_truth_not_rigid(folder):
    _edit(folder, ground_truth={"T_flange_cam": (2 * np.eye(4)).tolist()})
    with pytest.raises(CaptureError, match="ground_truth.T_flange_cam"):
        load_capture(folder)


def test_unknown_robot(folder):
    _edit(folder, robot="kuka_kr6")
    with pytest.raises(CaptureError, match="unknown robot 'kuka_kr6'; known robots: .*ur5e"):
        load_capture(folder)


def test_joints_in_degrees(folder):
    _edit(folder, joints_rad=[0, -90, 90, -90, -90, 0])
    with pytest.raises(CaptureError, match=r"degrees\?"):
        load_capture(folder)


def test_garbage_ply(folder):
    (folder / "cloud.ply").write_bytes(np.random.default_rng(1).bytes(4000))
    with pytest.raises(CaptureError, match="cloud.ply is not a readable PLY point cloud"):
        load_capture(folder)


def test_truncated_ply(folder):
    data = (folder / "cloud.ply").read_bytes()
    (folder / "cloud.ply").write_bytes(data[: len(data) // 2])
    with pytest.raises(CaptureError, match="cloud.ply is not a readable PLY point cloud"):
        load_capture(folder)


def test_empty_cloud(folder):
    _write_cloud(folder, np.zeros((0, 3)))
    with pytest.raises(CaptureError, match="cloud.ply holds no points"):
        load_capture(folder)


def test_mostly_nan(folder):
    pts = _points(np.random.default_rng(2), 400)
    pts[:300] = np.nan
    pts[300:310, 0] = np.inf
    _write_cloud(folder, pts)
    with pytest.raises(CaptureError, match=r"cloud.ply is mostly NaN \(310 of 400 points"):
        load_capture(folder)


def test_too_few_points(folder):
    _write_cloud(folder, _points(np.random.default_rng(3), 50))
    with pytest.raises(CaptureError, match="only 50 finite points, at least 100"):
        load_capture(folder)


def test_mm_cloud_labelled_m(folder):
    _write_cloud(folder, _points(np.random.default_rng(4)) * 1000)
    with pytest.raises(CaptureError, match=r"looks like millimetres.*units 'm'; set \"units\": \"mm\""):
        load_capture(folder)


def test_m_cloud_labelled_mm(folder):
    _edit(folder, units="mm")
    with pytest.raises(CaptureError, match=r"looks like metres.*units 'mm'; set \"units\": \"m\""):
        load_capture(folder)


def test_save_rejects_bad_units(tmp_path):
    with pytest.raises(CaptureError, match="units must be 'm' or 'mm'"):
        save_capture(_capture(), tmp_path / "c", units="cm")


def test_capture_rejects_bad_shapes():
    with pytest.raises(CaptureError, match=r"points_cam must have shape \(N, 3\)"):
        Capture(np.zeros((5, 2)), "ur5e", "eye-in-hand", np.zeros(6))
    with pytest.raises(CaptureError, match="joints_rad must have 6 values"):
        Capture(np.zeros((5, 3)), "ur5e", "eye-in-hand", np.zeros(5))


# ------------------------------------------------- kinematic consistency (issue 11, item 2)
@pytest.fixture(scope="module")
def sim_capture():
    """A simulated eye-in-hand capture: tcp_pose written by the simulator from the DH FK."""
    from lrbo_lib.sim import cell

    return cell.simulate_capture("ur5e", "eye-in-hand", 5).capture


@pytest.fixture
def sim_folder(sim_capture, tmp_path):
    return save_capture(sim_capture, tmp_path / "sim")


def _flange_pose(cap):
    return robots.get_robot("ur5e").fk(cap.joints_rad)


def test_simulated_capture_passes_the_kinematic_check(sim_capture, sim_folder):
    back = load_capture(sim_folder)
    np.testing.assert_allclose(back.T_base_flange(), _flange_pose(sim_capture), atol=1e-9)
    assert "dropped_out_of_range" not in back.meta  # the simulator's range is 0.3-1.5 m


def _tool_offset(cap):
    T = _flange_pose(cap) @ transforms.make_transform(None, [0.0, 0.0, 0.15])
    return transforms.ur_pose_from_transform(T)


def _other_moment(cap):
    q = np.random.default_rng(99).uniform(-np.pi, np.pi, 6)
    return transforms.ur_pose_from_transform(robots.get_robot("ur5e").fk(q))


def _scaled(pos=1.0, rot_deg=False):
    def make(cap):
        pose = transforms.ur_pose_from_transform(_flange_pose(cap))
        pose[:3] *= pos
        if rot_deg:
            pose[3:] = np.degrees(pose[3:])
        return pose
    return make


def _rpy(cap):
    from scipy.spatial.transform import Rotation

    T = _flange_pose(cap)
    return np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_euler("xyz")]


def _ros_base_link(cap):
    """The flange pose as ROS's tf gives it: base_link is the controller's base frame
    turned 180 deg about z."""
    return transforms.ur_pose_from_transform(np.diag([-1.0, -1.0, 1.0, 1.0])
                                             @ _flange_pose(cap))


@pytest.mark.parametrize("make, cause", [
    (_scaled(pos=1000.0), r"position looks like millimetres.*must be in metres"),
    (_scaled(rot_deg=True), r"rotation looks like degrees.*rotation vector in radians"),
    (_scaled(pos=1000.0, rot_deg=True), r"millimetres.*; its rotation looks like degrees"),
    (_tool_offset, r"a TCP offset of \[0\.0, 0\.0, 150\.0\] mm in the flange frame is set on "
                   r"the controller .*; set it to zero or give the flange pose"),
    (_other_moment, r"tcp_pose and joints_rad were not read at the same moment"),
    (_rpy, r"roll-pitch-yaw"),
    (_ros_base_link, r"ROS's base_link frame \(the controller's base frame, which lrbo "
                     r"uses, turned 180 deg about z\)"),
], ids=["mm", "degrees", "mm+degrees", "tool-15cm", "other-moment", "rpy", "ros-base-link"])
def test_inconsistent_tcp_pose_names_the_cause(sim_capture, sim_folder, make, cause):
    bad = make(sim_capture)
    _edit(sim_folder, tcp_pose=bad.tolist())
    with pytest.raises(CaptureError, match="capture.json: tcp_pose disagrees with the forward "
                                           "kinematics of joints_rad") as exc:
        load_capture(sim_folder)
    msg = str(exc.value)
    assert re.search(cause, msg), msg
    assert "\n" not in msg
    others = {"millimetres", "degrees", "TCP offset", "same moment", "roll-pitch-yaw",
              "base_link"}
    named = {w for w in others if w in msg}
    assert len(named) >= 1
    if "TCP offset" not in cause:  # the TCP-offset message also mentions the other moment
        assert "TCP offset" not in msg
    # an in-memory Capture is checked the same way
    with pytest.raises(CaptureError, match=cause):
        Capture(sim_capture.points_cam, "ur5e", "eye-in-hand", sim_capture.joints_rad, bad)


@pytest.mark.parametrize("dp_mm, dr_deg", [(1.0, 0.05), (2.0, 0.1), (4.5, 0.4)])
def test_real_controller_discrepancy_is_accepted(sim_capture, sim_folder, dp_mm, dr_deg):
    """A calibrated controller differs from the nominal DH by a few mm / a fraction of a deg."""
    from scipy.spatial.transform import Rotation

    T = _flange_pose(sim_capture).copy()
    T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(np.radians([dr_deg, 0, 0])).as_matrix()
    T[:3, 3] += dp_mm / 1000.0 * np.array([0.6, -0.8, 0.0])
    _edit(sim_folder, tcp_pose=transforms.ur_pose_from_transform(T).tolist())
    back = load_capture(sim_folder)
    np.testing.assert_allclose(back.T_base_flange(), T, atol=1e-9)  # tcp_pose stays authoritative


def test_just_beyond_the_tolerance_is_refused(sim_capture, sim_folder):
    from lrbo_lib import capture as capture_module

    T = _flange_pose(sim_capture).copy()
    T[:3, 3] += (capture_module.TCP_TOL_MM + 1.0) / 1000.0 * np.array([1.0, 0, 0])
    _edit(sim_folder, tcp_pose=transforms.ur_pose_from_transform(T).tolist())
    tol = f"{capture_module.TCP_TOL_MM:g}"
    with pytest.raises(CaptureError, match=rf"by {capture_module.TCP_TOL_MM + 1:.1f} mm / 0\.00 deg "
                                           rf"\(tolerance {tol} mm / 0\.5 deg\)"):
        load_capture(sim_folder)


def test_no_tcp_pose_no_kinematic_check(sim_folder):
    _edit(sim_folder, tcp_pose=None)
    assert load_capture(sim_folder).tcp_pose is None


# ------------------------------------------------------ camera convention (item 3)
def test_opengl_cloud_is_refused(folder):
    pts = load_capture(folder).points_cam * np.array([1.0, -1.0, -1.0])  # OpenCV -> OpenGL
    _write_cloud(folder, pts)
    with pytest.raises(CaptureError, match=r"cloud.ply: 500 of 500 points are at z <= 0") as exc:
        load_capture(folder)
    msg = str(exc.value)
    assert "OpenCV convention (+z forward, x right, y down)" in msg and "OpenGL" in msg
    with pytest.raises(CaptureError, match="OpenGL"):
        Capture(pts, "ur5e", "eye-to-hand", np.zeros(6))


def test_a_few_points_behind_the_camera_are_fine(folder):
    pts = load_capture(folder).points_cam
    pts[:5, 2] *= -1.0  # 1 %: stray points, let through
    _write_cloud(folder, pts)
    assert len(load_capture(folder).points_cam) == 500
    pts[:6, 2] = -np.abs(pts[:6, 2])  # 1.2 %: refused
    _write_cloud(folder, pts)
    with pytest.raises(CaptureError, match=r"6 of 500 points are at z <= 0"):
        load_capture(folder)


@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_clouds_in_other_frames_are_refused_with_the_frame_named(mode):
    """A cloud in a camera body frame is a proper rotation of the right one, so it would
    register, but its depth model and pixel order would be meaningless; with a minority of
    its points behind the camera it was let through and then flagged with an unexplained
    infinite predicted error (simulated, eye-to-hand 1001: 11% behind, z down). Each frame
    is refused and named."""
    from lrbo_lib.evaluation.faults import OPTICAL_TO_BODY
    from lrbo_lib.sim import simulate_capture

    sim = simulate_capture("ur5e", mode, 1001)
    P, X = sim.capture.points_cam, next(iter(sim.capture.ground_truth.values()))
    body = P @ OPTICAL_TO_BODY.T  # x forward, y left, z up, as ROS's camera_link
    z_down = body * np.array([1.0, -1.0, -1.0])  # x forward, y right, z down
    if mode == "eye-in-hand":  # T_base_cam = T_base_flange @ T_flange_cam
        X = robots.get_robot("ur5e").fk(sim.capture.joints_rad) @ X
    base = P @ X[:3, :3].T + X[:3, 3]  # the robot base's frame
    for cloud, words in ((body, "ROS's camera_link"), (z_down, "x forward"),
                         (base, "points on both sides of every axis")):
        with pytest.raises(CaptureError, match="OpenCV convention") as exc:
            Capture(cloud, "ur5e", mode, sim.capture.joints_rad)
        assert words in str(exc.value), str(exc.value)
    assert np.mean(z_down[:, 2] <= 0) < 0.5 or np.mean(body[:, 2] <= 0) < 0.5  # not "most"


# ------------------------------------------------------------- input limits (item 7)
def _write_ascii_cloud(folder, points, count=None, extra_rows=()):
    rows = [" ".join(repr(float(v)) for v in p) for p in points] + list(extra_rows)
    header = ("ply\nformat ascii 1.0\n"
              f"element vertex {len(points) if count is None else count}\n"
              "property double x\nproperty double y\nproperty double z\nend_header\n")
    (folder / "cloud.ply").write_text(header + "\n".join(rows) + "\n")


def _write_double_cloud(folder, points):
    pts = np.asarray(points, dtype="<f8")
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(pts)}\n"
              "property double x\nproperty double y\nproperty double z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + pts.tobytes())


@pytest.mark.parametrize("units", ["m", "mm"])
def test_non_physical_coordinates_are_refused(folder, units):
    _edit(folder, units=units)
    _write_double_cloud(folder, np.full((500, 3), 1e300))
    with pytest.raises(CaptureError, match=r"cloud.ply coordinates are not physical: 500 of "
                                           r"500 points lie beyond 1000 m"):
        load_capture(folder)


def test_ascii_1e300_is_refused(folder):
    _write_ascii_cloud(folder, np.full((200, 3), 1e300))
    with pytest.raises(CaptureError, match="not physical"):
        load_capture(folder)


def test_flying_pixels_are_dropped_and_counted(folder):
    pts = _points(np.random.default_rng(5), 1000)
    pts[:40] = 1e20  # flying pixels
    pts[40:70] = [0.0, 0.0, 25.0]  # beyond the scanner's range
    pts[70:80] = 0.0  # "no return"
    pts[80:90] = np.nan
    _write_cloud(folder, pts)
    cap = load_capture(folder)
    assert len(cap.points_cam) == 910
    assert cap.meta["dropped_out_of_range"] == 70
    assert cap.meta["dropped_zero"] == 10 and cap.meta["dropped_non_finite"] == 10
    assert np.linalg.norm(cap.points_cam, axis=1).max() < 2.0
    assert cap.meta["label"] == "synthetic"  # the capture's own meta is kept


def test_too_few_points_in_range(folder):
    pts = np.full((140, 3), 30.0)
    pts[:90] = _points(np.random.default_rng(6), 90)
    _write_cloud(folder, pts)
    with pytest.raises(CaptureError, match=r"only 90 finite points within 20 m of the camera "
                                           r"\(50 farther were dropped\), at least 100"):
        load_capture(folder)


@pytest.mark.parametrize("units", [["m"], 1, None, {"m": 1}])
def test_units_of_another_type(folder, units):
    _edit(folder, units=units)
    with pytest.raises(CaptureError, match=r"capture.json: units must be 'm' or 'mm', got"):
        load_capture(folder)


def test_robot_of_another_type(folder):
    _edit(folder, robot=["ur5e"])
    with pytest.raises(CaptureError, match="robot must be a name such as 'ur5e'"):
        load_capture(folder)


def test_mode_of_another_type(folder):
    _edit(folder, mode=["eye-in-hand"])
    with pytest.raises(CaptureError, match="mode must be one of"):
        load_capture(folder)


def test_huge_integer_joint(folder):
    doc = (folder / "capture.json").read_text()
    doc = re.sub(r'"joints_rad": \[[^\]]*\]', '"joints_rad": [' + "9" * 400 + ", 0, 0, 0, 0, 0]",
                 doc)
    (folder / "capture.json").write_text(doc)
    with pytest.raises(CaptureError, match="joints_rad must be 6 finite numbers"):
        load_capture(folder)


def test_deeply_nested_json(folder):
    depth = 100_000
    (folder / "capture.json").write_text('{"meta": ' + "[" * depth + "]" * depth + "}")
    with pytest.raises(CaptureError, match="capture.json is nested too deeply"):
        load_capture(folder)


def test_non_utf8_json(folder):
    text = (folder / "capture.json").read_text().replace('"synthetic"', '"caf\u00e9"')
    (folder / "capture.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(CaptureError, match=r"capture.json is not UTF-8 text \(byte \d+"):
        load_capture(folder)


def test_utf8_bom_json_is_read(folder):
    (folder / "capture.json").write_bytes(b"\xef\xbb\xbf" + (folder / "capture.json").read_bytes())
    assert load_capture(folder).robot == "ur5e"


def test_point_cap_from_the_header_before_the_body(folder):
    """A header declaring 30 M points is refused by the cap, not read (the body is tiny)."""
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 30000000\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + b"\0" * 120)
    with pytest.raises(CaptureError, match=r"cloud.ply holds 30000000 points \(from its "
                                           r"header\), more than the limit of 20000000") as exc:
        load_capture(folder)
    assert "LRBO_MAX_POINTS=30000000" in str(exc.value) and "max_points" in str(exc.value)


def test_point_cap_keyword_and_env(folder, monkeypatch):
    assert len(load_capture(folder).points_cam) == 500
    with pytest.raises(CaptureError, match="more than the limit of 499; .*LRBO_MAX_POINTS"):
        load_capture(folder, max_points=499)
    with pytest.raises(CaptureError, match="limit of 100"):
        load_captures([folder], max_points=100)
    monkeypatch.setenv("LRBO_MAX_POINTS", "400")
    with pytest.raises(CaptureError, match="limit of 400"):
        load_capture(folder)
    assert len(load_capture(folder, max_points=500).points_cam) == 500  # keyword wins
    monkeypatch.setenv("LRBO_MAX_POINTS", "lots")
    with pytest.raises(CaptureError, match="LRBO_MAX_POINTS='lots' must be a positive number"):
        load_capture(folder)


def _binary_parts(folder):
    data = (folder / "cloud.ply").read_bytes()
    head, body = data.split(b"end_header\n", 1)
    return head + b"end_header\n", body


@pytest.mark.parametrize("change, what", [
    (lambda b: b + b"\0" * 12, r"12 more than the header declares .*vertex count in the "
                               r"header is wrong"),
    (lambda b: b + b"\0" * 5, "more than the header declares"),
    (lambda b: b[:-12], r"header declares 500 vertices of 12 bytes \(truncated file\?\)"),
])
def test_binary_body_length_must_match_the_header(folder, change, what):
    head, body = _binary_parts(folder)
    (folder / "cloud.ply").write_bytes(head + change(body))
    with pytest.raises(CaptureError, match="cloud.ply is not a readable PLY point cloud") as exc:
        load_capture(folder)
    assert re.search(what, str(exc.value)), str(exc.value)


def test_ascii_body_rows_must_match_the_header(folder):
    pts = _points(np.random.default_rng(7), 300)
    _write_ascii_cloud(folder, pts)
    assert len(load_capture(folder).points_cam) == 300
    _write_ascii_cloud(folder, pts, count=200)
    with pytest.raises(CaptureError, match=r"300 rows but the header declares 200 \(the vertex "
                                           r"count in the header is wrong\)"):
        load_capture(folder)
    _write_ascii_cloud(folder, pts, count=400)
    with pytest.raises(CaptureError, match=r"300 rows but the header declares 400 \(truncated"):
        load_capture(folder)
    _write_ascii_cloud(folder, pts[:-1], count=300, extra_rows=["0.1 0.2"])
    with pytest.raises(CaptureError, match="has 2 values, 3 properties declared"):
        load_capture(folder)


def test_ply_with_faces_after_the_vertices(folder):
    """A mesh PLY (faces with list properties after the vertices) is read for its vertices."""
    pts = _points(np.random.default_rng(8), 200).astype("<f4")
    face = np.array([3], "u1").tobytes() + np.array([0, 1, 2], "<i4").tobytes()
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 200\n"
              "property float x\nproperty float y\nproperty float z\nelement face 1\n"
              "property list uchar int vertex_indices\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + pts.tobytes() + face)
    np.testing.assert_allclose(load_capture(folder).points_cam, pts, atol=0)
