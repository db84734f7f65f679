"""Crash-safe capture sessions (SIMULATED cell): atomic capture folders, the manifest,
resume after a failure and after SIGKILL, and the refusal of leftover temporary folders."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lrbo_lib.cameras import CallableCamera, SimCamera
from lrbo_lib.capture import CaptureError, load_capture, save_capture
from lrbo_lib.cli import main
from lrbo_lib.hardware import SimRobot
from lrbo_lib.session import (
    MANIFEST,
    CaptureSession,
    SessionError,
    load_configs,
    suggest_configurations,
    view_check,
)

LRBO = [sys.executable, "-c", "import sys; from lrbo_lib.cli import main; sys.exit(main())"]
ROOT = Path(__file__).resolve().parents[1]


def _configs(n=3):
    cam = SimCamera(SimRobot(), "eye-to-hand")
    return suggest_configurations("eye-to-hand", n, T_base_cam=cam.T_base_cam)


def test_suggested_configurations_are_in_view():
    cam = SimCamera(SimRobot(), "eye-to-hand")
    qs = suggest_configurations("eye-to-hand", 4, T_base_cam=cam.T_base_cam)
    assert len(qs) == 4
    assert all(view_check("ur5e", q, cam.T_base_cam)["ok"] for q in qs)
    # a camera looking away from the robot: nothing is suggested
    away = np.linalg.inv(cam.T_base_cam) @ cam.T_base_cam
    away[:3, 3] = [0.0, 0.0, 3.0]
    assert suggest_configurations("eye-to-hand", 4, T_base_cam=away) == []
    eih = SimCamera(SimRobot(), "eye-in-hand")
    qs = suggest_configurations("eye-in-hand", 2, T_flange_cam=eih.T_flange_cam)
    assert len(qs) == 2
    for q in qs:
        robot = SimRobot(q)
        assert view_check("ur5e", q, robot.flange_pose() @ eih.T_flange_cam)["ok"]


def test_load_configs(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"joints_deg": [[0, -90, 0, -90, 0, 0]]}))
    assert np.allclose(load_configs(p)[0], np.radians([0, -90, 0, -90, 0, 0]))
    p.write_text(json.dumps([[0, -90, 0, -90, 0, 0]]))
    with pytest.raises(SessionError, match="degrees"):
        load_configs(p)
    p.write_text(json.dumps([[0, 1, 2]]))
    with pytest.raises(SessionError, match="6 finite numbers"):
        load_configs(p)
    y = tmp_path / "c.yaml"
    y.write_text("joints_rad:\n  - [0.1, -1.2, 0.9, -1.2, -1.57, 0.0]\n")
    assert np.allclose(load_configs(y)[0], [0.1, -1.2, 0.9, -1.2, -1.57, 0.0])


def test_partial_folder_is_refused(tmp_path):
    cap = SimCamera(SimRobot(), "eye-to-hand")
    from lrbo_lib.capture import Capture
    from lrbo_lib.transforms import ur_pose_from_transform

    r = SimRobot()
    c = Capture(cap.capture(), "ur5e", "eye-to-hand", r.joints(),
                ur_pose_from_transform(r.flange_pose()), meta={"simulated": True})
    save_capture(c, tmp_path / "capture_000.partial")  # complete files, temporary name
    with pytest.raises(CaptureError, match="incomplete capture .* --resume"):
        load_capture(tmp_path / "capture_000.partial")
    assert main(["calibrate", str(tmp_path / "capture_000.partial")]) == 2


def test_run_failure_and_resume(tmp_path):
    robot = SimRobot()
    sim = SimCamera(robot, "eye-to-hand", seed=2)
    calls = {"n": 0}

    def flaky():
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("camera unplugged")
        return sim.capture()

    s = CaptureSession.create(tmp_path / "s", mode="eye-to-hand", configs=_configs(3))
    with pytest.raises(SessionError, match="not at configuration 0"):
        s.run(robot, CallableCamera(flaky))  # no confirm_moves: lrbo does not move it
    calls["n"] = 0
    with pytest.raises(OSError, match="unplugged"):
        s.run(robot, CallableCamera(flaky), confirm_moves=True)
    doc = json.loads((tmp_path / "s" / MANIFEST).read_text())
    assert [e["status"] for e in doc["captures"]] == ["done", "failed", "pending"]
    assert "camera unplugged" in doc["captures"][1]["error"]
    load_capture(tmp_path / "s" / "capture_000")
    s2 = CaptureSession.open(tmp_path / "s")
    assert len(s2.pending()) == 2
    written = s2.run(robot, sim, confirm_moves=True)
    assert [p.name for p in written] == ["capture_001", "capture_002"]
    caps = [load_capture(p) for p in s2.done_folders()]
    assert len(caps) == 3 and all(c.meta["simulated"] for c in caps)
    # each capture holds the joints it was planned at; SimCamera adds the simulated truth
    for c, q in zip(caps, _configs(3)):
        assert np.allclose(c.joints_rad, q)
    assert caps[0].ground_truth is None and "T_base_cam" in caps[1].ground_truth
    assert CaptureSession.open(tmp_path / "s").complete


STALL = """
import sys, time
import lrbo_lib.session as S
orig, n = S.save_capture, [0]
def stalled(cap, folder, **kw):
    out = orig(cap, folder, **kw)
    n[0] += 1
    if n[0] == int(sys.argv[2]):
        open(sys.argv[1], "w").write(str(folder))
        time.sleep(120)  # killed here: complete files under the temporary name, not renamed
    return out
S.save_capture = stalled
from lrbo_lib.cli import main
sys.exit(main(sys.argv[3:]))
"""


def _wait_for(pred, timeout, proc):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def _check_after_kill(out: Path, n_done_min: int):
    done = sorted(p for p in out.glob("capture_???") if p.is_dir())
    assert len(done) >= n_done_min
    for p in done:  # every finished capture is readable
        load_capture(p)
    for p in out.glob("*.partial"):  # the interrupted one is not accepted
        with pytest.raises(CaptureError, match="incomplete capture"):
            load_capture(p)
    return done


def _resume(out):
    r = subprocess.run(LRBO + ["capture", "--resume", "--out", str(out), "--confirm-moves"],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not list(out.glob("*.partial"))
    s = CaptureSession.open(out)
    assert s.complete and len(s.done_folders()) == 3
    for p in s.done_folders():
        load_capture(p)
    return r.stdout


@pytest.mark.parametrize("where", ["between write and rename", "during acquisition"])
def test_sigkill_mid_session_then_resume(tmp_path, where):
    out = tmp_path / "session"
    cfg = tmp_path / "configs.json"
    cfg.write_text(json.dumps([q.tolist() for q in _configs(3)]))
    args = ["capture", "--out", str(out), "--robot-host", "sim", "--camera", "sim",
            "--configs", str(cfg), "--confirm-moves"]
    marker = tmp_path / "stalled"
    if where == "between write and rename":
        cmd = [sys.executable, "-c", STALL, str(marker), "2"] + args
        pred = marker.exists
    else:
        cmd = LRBO + args + ["--clouds-per-pose", "2"]
        pred = (out / "capture_000").is_dir
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _wait_for(pred, 120, proc), "the session never reached the kill point"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = _check_after_kill(out, 1)
    if where == "between write and rename":
        assert [p.name for p in done] == ["capture_000"]
        assert (out / "capture_001.partial" / "capture.json").is_file()  # complete-looking
        assert main(["calibrate", str(out / "capture_001.partial")]) == 2
    text = _resume(out)
    if where == "between write and rename":
        assert "discarded the incomplete capture_001.partial" in text


def test_capture_panel_confirms_moves_and_shows_faults(tmp_path):
    pytest.importorskip("ipywidgets")
    from lrbo_lib.hardware import MotionRefused
    from lrbo_lib.widgets_capture import CapturePanel

    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-0.3, 0.3, 300), rng.uniform(-0.2, 0.2, 300),
                             rng.uniform(0.5, 1.0, 300)])
    state = {"fail": False}

    def shot():
        if state["fail"]:
            raise OSError("camera unplugged")
        return cloud

    robot = SimRobot()
    panel = CapturePanel(robot, CallableCamera(shot), tmp_path / "s", clouds_per_pose=1)
    assert panel.controls["speed"].max <= robot.limits.max_speed_rad_s
    panel.suggest(2)
    panel.controls["configs"].value = 1
    start = robot.joints()
    panel.press("move")  # the box is not ticked
    assert isinstance(panel.last_error, MotionRefused) and np.allclose(robot.joints(), start)
    assert "confirm" in panel.message.value
    panel.controls["confirm"].value = True
    panel.press("move")
    assert panel.last_error is None and np.allclose(robot.joints(), panel.configs[1])
    assert panel.controls["confirm"].value is False  # one confirmation, one move
    panel.press("capture")
    assert panel.last_error is None
    load_capture(panel.written[-1])
    state["fail"] = True
    panel.press("capture")
    assert "camera unplugged" in panel.message.value
    doc = json.loads((tmp_path / "s" / MANIFEST).read_text())
    assert [e["status"] for e in doc["captures"]] == ["done", "failed"]
    load_capture(panel.written[0])  # kept


def test_crash_after_rename_before_manifest(tmp_path):
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-0.3, 0.3, 300), rng.uniform(-0.2, 0.2, 300),
                             rng.uniform(0.5, 1.0, 300)])
    robot = SimRobot()
    s = CaptureSession.create(tmp_path / "s", mode="eye-to-hand", configs=_configs(2))
    s.run(robot, CallableCamera(lambda: cloud), confirm_moves=True)
    doc = json.loads((tmp_path / "s" / MANIFEST).read_text())
    doc["captures"][1]["status"] = "pending"  # the manifest write was lost in the crash
    (tmp_path / "s" / MANIFEST).write_text(json.dumps(doc))
    s2 = CaptureSession.open(tmp_path / "s")
    assert s2.complete and len(s2.done_folders()) == 2  # the renamed folder counts as done
    (tmp_path / "s" / "capture_000" / "capture.json").unlink()
    with pytest.raises(SessionError, match="capture_000 as done, but .* missing"):
        CaptureSession.open(tmp_path / "s")
