"""Tests for the ``lrbo`` command line (lrbo_lib.cli): simulate, calibrate, demo, info.

Most tests run ``main([...])`` in-process and read stdout/stderr with capsys; two run the
installed entry point in a subprocess to check that exit codes reach the shell.
All data here is simulated.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lrbo_lib.capture import load_capture
from lrbo_lib.cli import json_dumps, json_safe, main
from lrbo_lib.config import GateConfig

REPO = Path(__file__).resolve().parents[1]


def _lrbo_command():
    exe = Path(sys.executable).with_name("lrbo")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "lrbo_lib.cli"]


def _one_line_error(capsys, argv, code=2):
    """Run main(argv), expect ``code`` and exactly one 'lrbo: error:' line on stderr."""
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc == code, (rc, out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("lrbo: error: "), err
    assert "Traceback" not in out + err
    return lines[0]


# ----------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    """Two simulated eye-to-hand captures (metres), written by ``lrbo simulate`` (rig seed 2:
    the camera 0.76 m from the base)."""
    out = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--mode", "eye-to-hand", "--out", str(out), "--count", "2",
                 "--seed", "2"]) == 0
    return out


@pytest.fixture
def cap(sim_dir, tmp_path):
    """A private, editable copy of capture_000."""
    dst = tmp_path / "cap"
    shutil.copytree(sim_dir / "capture_000", dst)
    return dst


def _write_ply(folder, points):
    pts = np.asarray(points, dtype="<f4").reshape(-1, 3)
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(pts)}\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + pts.tobytes())


def _edit_json(folder, **changes):
    doc = json.loads((folder / "capture.json").read_text())
    doc.update(changes)
    (folder / "capture.json").write_text(json.dumps(doc))


# ----------------------------------------------------------------- simulate
def test_simulate_writes_capture_folders(sim_dir, capsys):
    for name in ("capture_000", "capture_001"):
        folder = sim_dir / name
        assert {p.name for p in folder.iterdir()} >= {"cloud.ply", "capture.json", "labels.npy"}
        capture = load_capture(folder)
        labels = np.load(folder / "labels.npy")
        assert labels.dtype == np.int8 and labels.shape == (len(capture.points_cam),)
        assert (labels == 1).sum() > 500  # base points present
        assert capture.meta["simulated"] is True
        assert capture.ground_truth and "T_base_cam" in capture.ground_truth
    # one --count run is one camera rig: same fixed camera, different robot poses
    a, b = (load_capture(sim_dir / n) for n in ("capture_000", "capture_001"))
    assert np.allclose(a.ground_truth["T_base_cam"], b.ground_truth["T_base_cam"])
    assert not np.allclose(a.joints_rad, b.joints_rad)


def test_simulate_output_is_labelled(tmp_path, capsys):
    assert main(["simulate", "--mode", "eye-to-hand", "--out", str(tmp_path), "--seed", "3",
                 "--noise-scale", "0.5"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.startswith("wrote ")]
    assert len(lines) == 1
    assert "capture_000" in lines[0] and "ur5e" in lines[0] and "eye-to-hand" in lines[0]
    assert "points" in lines[0] and "SIMULATED" in lines[0]
    assert load_capture(tmp_path / "capture_000").meta["noise_scale"] == 0.5


# ---------------------------------------------------------------- calibrate
def test_simulate_then_calibrate(sim_dir, tmp_path, capsys):
    res = tmp_path / "out" / "result.json"
    rc = main(["calibrate", str(sim_dir / "capture_000"), "--out", str(res)])
    out, err = capsys.readouterr()
    assert rc == 0, out + err
    doc = json.loads(res.read_text())
    assert doc["mode"] == "eye-to-hand"
    X = np.array(doc["T_base_cam"])
    assert X.shape == (4, 4) and np.allclose(X[3], [0, 0, 0, 1])
    assert np.array(doc["T_cam_base"]).shape == (4, 4)
    assert doc["quality"]["ok"] is True
    assert doc["error_vs_ground_truth"]["rotation_deg"] < 1.0
    assert doc["error_vs_ground_truth"]["translation_mm"] < 5.0
    assert doc["error_vs_ground_truth"]["simulated"] is True
    assert "total" in doc["timing_s"]
    # the human-readable summary
    assert "T_base_cam" in out and "mm" in out and "deg" in out
    assert "quality: OK" in out
    assert "(simulated ground truth)" in out
    assert "UNTRUSTED" not in out
    # eye-to-hand: how finely θ1 was checked, and what an error under that would do
    q = doc["quality"]
    floor = GateConfig().max_base_yaw_fine_deg
    assert q["theta1_checked_to_deg"] >= floor and q["theta1_unseen_move_mm"] > 0
    assert f"checked against the cloud to {q['theta1_checked_to_deg']:.2f} deg" in out
    # the focal lengths checked against the base's size: 1 within its limit, and said
    assert abs(q["lateral_scale"] - 1) < GateConfig().max_lateral_scale_error
    assert f"lateral scale (focal lengths) against the base: {q['lateral_scale']:.4f}" in out
    assert q["focal_checked_to_pct"] >= 100 * GateConfig().max_lateral_scale_error
    assert f"checked to +-{q['focal_checked_to_pct']:.2f}%" in out
    assert f"fx against fy checked to +-{q['focal_aspect_checked_to_pct']:.2f}%" in out
    # ... and the principal point: the rays' turn, within its limits, and said
    (ax, ay), (lx, ly) = q["principal_shift_deg"], q["principal_checked_to_deg"]
    assert abs(ax) <= lx and abs(ay) <= ly and min(lx, ly) >= GateConfig().max_principal_shift_deg
    assert f"principal point: rays turned {ax:+.2f}" in out
    assert f"(checked to +-{lx:.2f} / +-{ly:.2f} deg)" in out


def test_mm_round_trip_eye_in_hand(tmp_path, capsys):
    """``--units mm`` is written in millimetres and read back as metres."""
    assert main(["simulate", "--mode", "eye-in-hand", "--units", "mm", "--out",
                 str(tmp_path), "--seed", "1"]) == 0
    folder = tmp_path / "capture_000"
    assert json.loads((folder / "capture.json").read_text())["units"] == "mm"
    pts = load_capture(folder).points_cam
    assert 0.2 < np.median(np.linalg.norm(pts, axis=1)) < 2.0  # metres after loading
    res = tmp_path / "r.json"
    rc = main(["calibrate", str(folder), "--out", str(res)])
    out, err = capsys.readouterr()
    assert rc == 0, out + err
    doc = json.loads(res.read_text())
    assert "T_flange_cam" in doc and doc["quality"]["ok"] is True
    assert doc["error_vs_ground_truth"]["rotation_deg"] < 1.0
    assert doc["error_vs_ground_truth"]["translation_mm"] < 5.0


def test_captures_of_one_rig_combine(sim_dir, tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(["calibrate", str(sim_dir / "capture_000"), str(sim_dir / "capture_001"),
               "--out", str(out)])
    capsys.readouterr()
    doc = json.loads(out.read_text())
    assert rc == 0 and doc["quality"]["n_used"] == 2
    assert doc["error_vs_ground_truth"]["rotation_deg"] < 1.0
    assert doc["error_vs_ground_truth"]["translation_mm"] < 5.0


def test_captures_from_different_rigs_are_refused(sim_dir, tmp_path, capsys):
    other = tmp_path / "other"
    assert main(["simulate", "--mode", "eye-to-hand", "--out", str(other), "--seed", "7"]) == 0
    capsys.readouterr()
    line = _one_line_error(capsys, ["calibrate", str(sim_dir / "capture_000"),
                                    str(other / "capture_000")])
    assert "different ground-truth" in line


def test_mixed_modes_are_refused(sim_dir, cap, capsys, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(cap, other)
    doc = json.loads((other / "capture.json").read_text())
    doc["mode"] = "eye-in-hand"
    doc["ground_truth"] = {"T_flange_cam": doc["ground_truth"]["T_base_cam"]}
    (other / "capture.json").write_text(json.dumps(doc))
    line = _one_line_error(capsys, ["calibrate", str(cap), str(other)])
    assert "mode" in line


# ---------------------------------------------------------------- bad input
def test_missing_folder(tmp_path, capsys):
    line = _one_line_error(capsys, ["calibrate", str(tmp_path / "nope")])
    assert "does not exist" in line


def test_missing_cloud_file(cap, capsys):
    (cap / "cloud.ply").unlink()
    assert "cloud.ply" in _one_line_error(capsys, ["calibrate", str(cap)])


def test_corrupt_cloud(cap, capsys):
    (cap / "cloud.ply").write_bytes(np.random.default_rng(0).bytes(5000))
    line = _one_line_error(capsys, ["calibrate", str(cap)])
    assert "cloud.ply" in line and "PLY" in line


def test_empty_cloud_file(cap, capsys):
    (cap / "cloud.ply").write_bytes(b"")
    assert "empty" in _one_line_error(capsys, ["calibrate", str(cap)])


def test_cloud_without_points(cap, capsys):
    _write_ply(cap, np.zeros((0, 3)))
    assert "no points" in _one_line_error(capsys, ["calibrate", str(cap)])


def test_nan_cloud(cap, capsys):
    _write_ply(cap, np.full((1000, 3), np.nan))
    assert "NaN" in _one_line_error(capsys, ["calibrate", str(cap)])


def test_mm_cloud_labelled_metres(cap, capsys):
    pts = load_capture(cap).points_cam
    _write_ply(cap, pts * 1000.0)  # capture.json still says "m"
    line = _one_line_error(capsys, ["calibrate", str(cap)])
    assert "millimetres" in line and "units" in line


def test_unknown_robot_in_capture(cap, capsys):
    _edit_json(cap, robot="ur99")
    assert "unknown robot" in _one_line_error(capsys, ["calibrate", str(cap)])


def test_unknown_robot_simulate(tmp_path, capsys):
    assert "unknown robot" in _one_line_error(
        capsys, ["simulate", "--robot", "ur99", "--out", str(tmp_path)])


def test_wrong_json_field(cap, capsys):
    _edit_json(cap, camera_serial="1234")
    line = _one_line_error(capsys, ["calibrate", str(cap)])
    assert "unknown field" in line and "camera_serial" in line


def test_invalid_json(cap, capsys):
    (cap / "capture.json").write_text('{"robot": "ur5e", ')
    assert "not valid JSON" in _one_line_error(capsys, ["calibrate", str(cap)])


@pytest.mark.parametrize("argv", [
    ["calibrate"],
    ["calibrate", "x", "--method", "magic"],
    ["simulate", "--out", "x", "--mode", "sideways"],
    ["simulate", "--out", "x", "--count", "many"],
    ["frobnicate"],
    [],
])
def test_usage_errors_are_one_line(argv, capsys):
    _one_line_error(capsys, argv)


def test_out_is_a_folder(cap, tmp_path, capsys):
    assert "folder" in _one_line_error(capsys, ["calibrate", str(cap), "--out", str(tmp_path)])


def test_base_not_in_view_is_untrusted(cap, tmp_path, capsys):
    """A cloud that is only a flat patch 1 m in front of the camera: exit 3, not a crash."""
    rng = np.random.default_rng(0)
    n = 20000
    _write_ply(cap, np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n),
                                     np.full(n, 1.0) + rng.normal(0, 0.0005, n)]))
    res = tmp_path / "r.json"
    rc = main(["calibrate", str(cap), "--out", str(res)])
    out, err = capsys.readouterr()
    assert rc == 3, out + err
    assert "Traceback" not in out + err
    untrusted = [ln for ln in out.splitlines() if ln.startswith("UNTRUSTED: ")]
    assert len(untrusted) == 1
    assert "base" in untrusted[0] or "plane" in untrusted[0]
    doc = json.loads(res.read_text())  # written, JSON-safe: NaN transforms became null
    assert doc["quality"]["ok"] is False
    assert doc["T_base_cam"][0][0] is None


# -------------------------------------------------------------- demo / info
def test_demo_single_capture(tmp_path, capsys):
    rc = main(["demo", "--count", "1", "--out", str(tmp_path)])  # the default seed, 2
    out, err = capsys.readouterr()
    assert rc == 0, out + err
    assert "SIMULATED" in out
    rows = [ln.split() for ln in out.splitlines() if ln.startswith(("eye-in-hand", "eye-to-hand"))]
    assert [r[0] for r in rows] == ["eye-in-hand", "eye-to-hand"]
    assert (tmp_path / "eye-in-hand" / "capture_000" / "cloud.ply").is_file()
    assert (tmp_path / "eye-to-hand" / "capture_000" / "labels.npy").is_file()


def test_info(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    for name in ("numpy", "open3d", "pyvista", "vtk", "ur5e"):
        assert name in out


def test_json_safe():
    doc = json_safe({"a": np.float64("nan"), "b": (1, np.int64(2)), "c": np.eye(2),
                     "d": float("inf"), "e": [np.float32(0.5)]})
    assert doc == {"a": None, "b": [1, 2], "c": [[1.0, 0.0], [0.0, 1.0]], "d": None,
                   "e": [0.5]}
    assert json.loads(json_dumps(doc)) == doc


# ------------------------------------------------------- installed entry point
def test_entry_point_exit_codes(sim_dir, tmp_path):
    env = dict(os.environ, LRBO_DEBUG="0")
    bad = subprocess.run([*_lrbo_command(), "calibrate", str(tmp_path / "missing")],
                         capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and bad.stderr.startswith("lrbo: error: ")
    assert "Traceback" not in bad.stderr + bad.stdout

    res = tmp_path / "result.json"
    good = subprocess.run([*_lrbo_command(), "calibrate", str(sim_dir / "capture_000"),
                           "--out", str(res)],
                          capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert good.returncode == 0, good.stdout + good.stderr
    assert json.loads(res.read_text())["quality"]["ok"] is True


def test_module_entry_point_version():
    r = subprocess.run([sys.executable, "-m", "lrbo_lib.cli", "--version"],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("lrbo ")


def test_unexpected_error_is_one_line_unless_debug(monkeypatch, capsys):
    import lrbo_lib.cli as cli

    def boom(args):
        raise RuntimeError("something broke\nover two lines")

    monkeypatch.setattr(cli, "cmd_info", boom)
    monkeypatch.delenv("LRBO_DEBUG", raising=False)
    line = _one_line_error(capsys, ["info"], code=1)
    assert "RuntimeError" in line and "something broke over two lines" in line
    monkeypatch.setenv("LRBO_DEBUG", "1")
    with pytest.raises(RuntimeError):
        cli.main(["info"])


# ------------------------------------------------- issue 11: refusals at load (exit 2)
def _fk_pose(folder):
    from lrbo_lib import robots, transforms

    q = json.loads((folder / "capture.json").read_text())["joints_rad"]
    return transforms.ur_pose_from_transform(robots.get_robot("ur5e").fk(q))


def _tcp_in_mm(folder):
    pose = _fk_pose(folder)
    pose[:3] *= 1000.0
    _edit_json(folder, tcp_pose=pose.tolist())


def _tcp_with_tool(folder):
    from lrbo_lib import robots, transforms

    q = json.loads((folder / "capture.json").read_text())["joints_rad"]
    T = robots.get_robot("ur5e").fk(q) @ transforms.make_transform(None, [0, 0, 0.15])
    _edit_json(folder, tcp_pose=transforms.ur_pose_from_transform(T).tolist())


def _opengl(folder):
    _write_ply(folder, load_capture(folder).points_cam * [1.0, -1.0, -1.0])


def _camera_link(folder):  # x forward, y left, z up: a ROS body frame, not the optical one
    from lrbo_lib.evaluation.faults import OPTICAL_TO_BODY

    _write_ply(folder, load_capture(folder).points_cam @ OPTICAL_TO_BODY.T)


def _huge_coordinates(folder):
    pts = np.full((1000, 3), 1e300, dtype="<f8")
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty double x\n"
              "property double y\nproperty double z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + pts.tobytes())


def _nested(folder):
    (folder / "capture.json").write_text('{"meta": ' + "[" * 100_000 + "]" * 100_000 + "}")


def _latin1(folder):
    (folder / "capture.json").write_bytes(
        (folder / "capture.json").read_text().replace('"robot"', '"robot", "x\u00e9": 1, "robot"'
                                                      ).encode("latin-1"))


def _header_count_too_small(folder):
    data = (folder / "cloud.ply").read_bytes()
    n = int(data.split(b"element vertex ", 1)[1].split(b"\n", 1)[0])
    (folder / "cloud.ply").write_bytes(data.replace(f"element vertex {n}\n".encode(),
                                                    f"element vertex {n - 10}\n".encode(), 1))


def _too_many_points(folder):
    header = ("ply\nformat binary_little_endian 1.0\nelement vertex 25000000\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    (folder / "cloud.ply").write_bytes(header.encode() + b"\0" * 1200)


@pytest.mark.parametrize("fault, words", [
    (_tcp_in_mm, ["capture.json", "tcp_pose", "millimetres"]),
    (_tcp_with_tool, ["capture.json", "TCP offset of [0.0, 0.0, 150.0] mm"]),
    (_opengl, ["cloud.ply", "OpenCV", "+z forward", "OpenGL"]),
    (_camera_link, ["cloud.ply", "OpenCV", "ROS's camera_link", "x_opt = -y"]),
    (_huge_coordinates, ["cloud.ply", "not physical"]),
    (lambda f: _edit_json(f, units=["m"]), ["capture.json", "units must be 'm' or 'mm'"]),
    (_nested, ["capture.json", "nested too deeply"]),
    (_latin1, ["capture.json", "not UTF-8"]),
    (_header_count_too_small, ["cloud.ply", "header", "vertex count"]),
    (_too_many_points, ["cloud.ply", "25000000 points", "LRBO_MAX_POINTS"]),
], ids=["tcp-mm", "tcp-tool", "opengl", "camera-link", "1e300", "units-list", "nested-json", "non-utf8",
        "header-count", "point-cap"])
def test_faulty_input_is_exit_2_naming_the_file(cap, capsys, fault, words):
    fault(cap)
    line = _one_line_error(capsys, ["calibrate", str(cap)])
    assert str(cap) in line
    for w in words:
        assert w in line, line


def test_point_cap_raised_by_env(cap, capsys, monkeypatch):
    monkeypatch.setenv("LRBO_MAX_POINTS", "1000")
    line = _one_line_error(capsys, ["calibrate", str(cap)])
    assert "more than the limit of 1000" in line and "LRBO_MAX_POINTS=" in line


# ------------------------------------------------------ issue 11: --out (item 6)
@pytest.fixture
def no_calibration(monkeypatch):
    """Fail the test if the calibration runs: --out must be refused before the work."""
    import lrbo_lib.cli as cli

    def run(*a, **k):
        raise AssertionError("the calibration ran before --out was checked")

    monkeypatch.setattr(cli, "_run_calibration", run)


@pytest.mark.parametrize("where, words", [
    (lambda cap, tmp: cap / "result.json", ["inside the capture folder"]),
    (lambda cap, tmp: cap / "sub" / "result.json", ["inside the capture folder"]),
    (lambda cap, tmp: cap / "cloud.ply", ["inside the capture folder"]),
    (lambda cap, tmp: cap, ["is a folder"]),
    (lambda cap, tmp: tmp / "a_file" / "result.json", ["is not a folder", "cannot be created"]),
], ids=["into-capture", "below-capture", "over-cloud", "folder", "parent-is-a-file"])
def test_bad_out_is_refused_before_the_work(cap, tmp_path, capsys, no_calibration, where, words):
    (tmp_path / "a_file").write_text("x")
    before = (cap / "cloud.ply").read_bytes()
    out = where(cap, tmp_path)
    line = _one_line_error(capsys, ["calibrate", str(cap), "--out", str(out)])
    for w in words:
        assert w in line, line
    assert (cap / "cloud.ply").read_bytes() == before
    assert not (cap / "result.json").exists() and not (cap / "sub").exists()


def test_out_through_a_symlink_into_the_capture_is_refused(cap, tmp_path, capsys,
                                                            no_calibration):
    link = tmp_path / "link.json"
    link.symlink_to(cap / "capture.json")
    assert "capture folder" in _one_line_error(capsys, ["calibrate", str(cap), "--out",
                                                        str(link)])


def test_out_over_the_config_file_is_refused(cap, tmp_path, capsys, no_calibration):
    cfg = tmp_path / "config.yaml"
    cfg.write_text("method: yaw-search\n")
    line = _one_line_error(capsys, ["calibrate", str(cap), "--config", str(cfg), "--out",
                                    str(cfg)])
    assert "is the input file" in line
    assert cfg.read_text() == "method: yaw-search\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into read-only folders")
def test_out_in_a_read_only_folder_is_refused(cap, tmp_path, capsys, no_calibration):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert "not writable" in _one_line_error(capsys, ["calibrate", str(cap), "--out",
                                                          str(ro / "r.json")])
    finally:
        ro.chmod(0o755)


def test_failed_write_keeps_the_earlier_result(sim_dir, tmp_path, capsys, monkeypatch):
    """The result goes to a temporary file renamed into place: a write that fails half-way
    leaves the earlier good result untouched and no temporary file behind."""
    import lrbo_lib.cli.outfile as outfile

    res = tmp_path / "result.json"
    assert main(["calibrate", str(sim_dir / "capture_000"), "--out", str(res)]) == 0
    good = res.read_text()
    assert json.loads(good)["quality"]["ok"] is True
    capsys.readouterr()

    def disk_full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outfile.os, "fsync", disk_full)
    line = _one_line_error(capsys, ["calibrate", str(sim_dir / "capture_000"), "--out",
                                    str(res)])
    assert "No space left on device" in line
    assert res.read_text() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]


def test_write_atomic_keeps_the_file_mode(tmp_path):
    from lrbo_lib.cli.outfile import write_atomic

    out = tmp_path / "new" / "r.json"
    write_atomic(out, "{}\n")
    assert out.read_text() == "{}\n" and (out.stat().st_mode & 0o777) != 0o600
    out.chmod(0o640)
    write_atomic(out, "[]\n")
    assert out.read_text() == "[]\n" and (out.stat().st_mode & 0o777) == 0o640
    assert [p.name for p in out.parent.iterdir()] == ["r.json"]


# -------------------------------------------------- issue 11: every exit code of calibrate
def test_exit_code_1_internal_error_in_calibrate(cap, tmp_path, capsys, monkeypatch):
    import lrbo_lib.calibration as calibration

    def broken(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(calibration, "calibrate", broken)
    monkeypatch.delenv("LRBO_DEBUG", raising=False)
    res = tmp_path / "r.json"
    line = _one_line_error(capsys, ["calibrate", str(cap), "--out", str(res)], code=1)
    assert "unexpected RuntimeError: a bug" in line and "LRBO_DEBUG=1" in line
    assert not res.exists()


def test_exit_codes_are_documented():
    import lrbo_lib.cli as cli

    doc = cli.__doc__
    for code, words in ((0, "success"), (1, "internal error"), (2, "bad input"),
                        (3, "UNTRUSTED")):
        assert any(ln.startswith(f"{code}  ") and words in ln for ln in doc.splitlines()), code
    readme = (REPO / "README.md").read_text()
    for code in "0123":
        assert f"| {code} " in readme or f"| `{code}` " in readme, code
