"""lrbo export: every format reads back to the same transform (1e-9), is parsed by the
tools that consume it (cv2.FileStorage, XML, a plain p[...] parser), names its frames and
units, and refuses an untrusted result unless forced."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib.cli import main
from lrbo_lib.export import FORMATS, export_text, load_result, read_export
from lrbo_lib.transforms import make_transform, random_transform

TOL = 1e-9


def _result(tmp_path, mode="eye-to-hand", T=None, ok=True, name="result.json"):
    T = random_transform(np.random.default_rng(7)) if T is None else T
    key = "T_base_cam" if mode == "eye-to-hand" else "T_flange_cam"
    doc = {"mode": mode, key: np.asarray(T).tolist(), "T_cam_base": np.eye(4).tolist(),
           "quality": {"ok": ok, **({} if ok else {"reason": "mirror image fits as well"})},
           "simulated": True}
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p, np.asarray(T, dtype=float)


TRANSFORMS = {
    "random": random_transform(np.random.default_rng(3)),
    "identity rotation": make_transform(t=[0.1, -0.2, 0.3]),
    "near 180 deg": make_transform(Rotation.from_rotvec(
        (np.pi - 1e-9) * np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    ).as_matrix(), [0.5, 0.0, 1.2]),
    "pitch near 90 deg": make_transform(Rotation.from_euler("xyz", [0.3, np.pi / 2 - 1e-6, -0.7])
                                        .as_matrix(), [0.0, 0.06, 0.04]),
}


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("case", list(TRANSFORMS))
def test_round_trip_exact(tmp_path, fmt, mode, case):
    path, T = _result(tmp_path, mode, TRANSFORMS[case])
    he = load_result(path)
    for units in (("m", "mm") if fmt == "ur-pose" else ("m",)):
        text = export_text(he, fmt, units=units)
        back = read_export(text, fmt, units=units)
        assert np.max(np.abs(back - T)) < TOL, (fmt, units, np.max(np.abs(back - T)))


@pytest.mark.parametrize("mode,parent", [("eye-in-hand", "tool0"), ("eye-to-hand", "base")])
def test_opencv_filestorage_reads_it(tmp_path, mode, parent):
    cv2 = pytest.importorskip("cv2")
    path, T = _result(tmp_path, mode)
    out = tmp_path / "x.yaml"
    assert main(["export", str(path), "--format", "opencv-yaml", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("%YAML:1.0\n") and "!!opencv-matrix" in text and "dt: d" in text
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    name = "T_base_cam" if mode == "eye-to-hand" else "T_flange_cam"
    M = fs.getNode(name).mat()
    assert M.shape == (4, 4) and M.dtype == np.float64
    assert np.max(np.abs(M - T)) < TOL
    assert fs.getNode("parent_frame").string() == parent
    assert fs.getNode("child_frame").string() == "camera_optical_frame"
    assert fs.getNode("units").string() == "m" and int(fs.getNode("trusted").real()) == 1
    fs.release()


def test_ur_pose_string_parses_on_its_own(tmp_path):
    path, T = _result(tmp_path, "eye-in-hand")
    for units, scale in (("m", 1.0), ("mm", 1000.0)):
        text = export_text(load_result(path), "ur-pose", units=units)
        m = re.fullmatch(r"p\[([^\]]+)\]\n", text)  # one line, URScript's pose literal
        vals = [float(v) for v in m.group(1).split(",")]
        assert len(vals) == 6
        assert np.allclose(np.array(vals[:3]) / scale, T[:3, 3], atol=TOL, rtol=0)
        R = Rotation.from_rotvec(vals[3:]).as_matrix()
        assert np.max(np.abs(R - T[:3, :3])) < TOL


def test_urdf_joint_follows_the_urdf_rpy_convention(tmp_path):
    path, T = _result(tmp_path, "eye-in-hand")
    root = ET.fromstring("<robot>" + export_text(load_result(path), "urdf") + "</robot>")
    joint = root.find("joint")
    assert joint.get("type") == "fixed" and joint.find("parent").get("link") == "tool0"
    origin = joint.find("origin")
    r, p, y = (float(v) for v in origin.get("rpy").split())

    def rot(axis, a):
        c, s = np.cos(a), np.sin(a)
        return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
                "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
                "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]

    R = rot("z", y) @ rot("y", p) @ rot("x", r)  # URDF: fixed-axis roll, pitch, yaw
    assert np.max(np.abs(R - T[:3, :3])) < TOL
    assert np.allclose([float(v) for v in origin.get("xyz").split()], T[:3, 3], atol=TOL)


def test_ros2_snippet_states_frames_and_quaternion_order(tmp_path):
    path, T = _result(tmp_path, "eye-to-hand")
    text = export_text(load_result(path), "ros2-tf")
    assert "quaternion order x, y, z, w" in text
    assert "--frame-id base --child-frame-id camera_optical_frame" in text
    assert "static_transform_publisher" in text and "generate_launch_description" in text
    compile(text, "launch.py", "exec")  # a valid Python launch file
    q = [float(re.search(rf"--{k} ({'[-+0-9.e]+'})", text).group(1)) for k in
         ("qx", "qy", "qz", "qw")]
    assert np.max(np.abs(Rotation.from_quat(q).as_matrix() - T[:3, :3])) < TOL


def test_json_and_yaml_name_frames_and_units(tmp_path):
    import yaml

    path, T = _result(tmp_path, "eye-in-hand")
    he = load_result(path)
    for doc in (json.loads(export_text(he, "json")), yaml.safe_load(export_text(he, "yaml"))):
        assert doc["transform"] == "T_flange_cam" and doc["parent_frame"] == "tool0"
        assert doc["child_frame"] == "camera_optical_frame"
        assert doc["units"]["translation"] == "m" and "p_parent = T @ p_child" in doc["convention"]
        assert doc["simulated"] is True and doc["trusted"] is True
        assert np.max(np.abs(np.array(doc["translation_m"]) - T[:3, 3])) < TOL
        q = Rotation.from_quat(doc["quaternion_xyzw"]).as_matrix()
        assert np.max(np.abs(q - T[:3, :3])) < TOL


def test_untrusted_is_refused_unless_forced(tmp_path, capsys):
    path, T = _result(tmp_path, ok=False)
    with pytest.raises(ValueError, match="UNTRUSTED .*mirror image.*--force"):
        load_result(path)
    assert main(["export", str(path), "--format", "json"]) == 2
    assert "UNTRUSTED" in capsys.readouterr().err
    he = load_result(path, force=True)
    assert json.loads(export_text(he, "json"))["trusted"] is False
    assert export_text(he, "yaml").startswith("# UNTRUSTED")
    assert "trusted: 0" in export_text(he, "opencv-yaml")
    assert "UNTRUSTED" in export_text(he, "urdf") and "UNTRUSTED" in export_text(he, "ros2-tf")
    assert main(["export", str(path), "--format", "ur-pose", "--force"]) == 0
    cap = capsys.readouterr()
    assert cap.out.startswith("p[") and "WARNING" in cap.err


def test_bad_results_are_refused(tmp_path):
    p = tmp_path / "r.json"
    p.write_text(json.dumps({"mode": "eye-to-hand", "T_base_cam": None, "quality": {"ok": True}}))
    with pytest.raises(ValueError, match="missing or null"):
        load_result(p, force=True)
    p.write_text(json.dumps({"T_base_cam": np.eye(4).tolist()}))
    with pytest.raises(ValueError, match="no 'mode'"):
        load_result(p)
    scaled = np.eye(4)
    scaled[:3, :3] *= 5.0
    path, _ = _result(tmp_path, T=scaled, name="s.json")
    with pytest.raises(ValueError, match="orthonormal"):
        load_result(path)
    good, _ = _result(tmp_path, name="g.json")
    with pytest.raises(ValueError, match="ur-pose only"):
        export_text(load_result(good), "json", units="mm")
    with pytest.raises(FileNotFoundError):
        load_result(tmp_path / "missing.json")


def test_a_real_calibrate_result_exports(tmp_path):
    """The layout `lrbo calibrate --out` writes (simulated sample capture)."""
    from pathlib import Path

    sample = Path(__file__).resolve().parents[1] / "data" / "samples" / "eye_to_hand"
    res = tmp_path / "result.json"
    assert main(["calibrate", str(sample), "--out", str(res)]) == 0
    T = np.array(json.loads(res.read_text())["T_base_cam"])
    he = load_result(res)
    assert he.simulated and he.parent_frame == "base"
    for fmt in FORMATS:
        out = tmp_path / f"x.{fmt}"
        assert main(["export", str(res), "--format", fmt, "--out", str(out)]) == 0
        assert np.max(np.abs(read_export(out.read_text(), fmt) - T)) < TOL
