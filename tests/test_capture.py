"""Tests for lrbo_lib.capture: round trips, kinematics sources and every validation path."""

import json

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
