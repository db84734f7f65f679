"""URRobot against the real ur_rtde 1.6.5 client and a UR stand-in over loopback.

The stand-in (tests/rtde_server.py) runs in its own process on its own loopback address
(127.0.0.x, fixed ports 30004/29999/30003, SO_REUSEADDR). No test can hang: URRobot puts a
deadline on every call (ur_rtde runs in its child process), the stand-in is killed at
teardown, and faulthandler ends the run with a traceback if a test ever exceeds 60 s.
"""

from __future__ import annotations

import faulthandler
import json
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rtde_receive")

from lrbo_lib.hardware import (  # noqa: E402
    MotionLimits,
    MotionRefused,
    RobotConnectionError,
    RobotConnectionLost,
    RobotRemoteControlError,
    RobotSafetyError,
    RobotTcpOffsetError,
    RobotTimeoutError,
    URRobot,
)
from lrbo_lib.robots import get_robot  # noqa: E402
from lrbo_lib.transforms import transform_errors, transform_from_ur_pose  # noqa: E402

SERVER = Path(__file__).with_name("rtde_server.py")
Q0 = [0.3, -1.4, 1.2, -1.3, -1.57, 0.2]


class Stand:
    """A running stand-in: its events (JSON lines) and a command channel."""

    def __init__(self, host, *args):
        self.host = host
        self.proc = subprocess.Popen([sys.executable, str(SERVER), "--host", host, *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, bufsize=1)
        self.events: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.wait("ready", 20)

    def _read(self):
        for line in self.proc.stdout:
            self.events.put(json.loads(line))

    def wait(self, kind, timeout=5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                ev = self.events.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                break
            if ev["event"] == kind:
                return ev
        raise AssertionError(f"stand-in sent no {kind!r} event within {timeout} s")

    def seen(self, kind) -> list:
        out = []
        while not self.events.empty():
            ev = self.events.get()
            if ev["event"] == kind:
                out.append(ev)
        return out

    def send(self, cmd):
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(5)


@pytest.fixture(autouse=True)
def no_hang():
    faulthandler.dump_traceback_later(60, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


@pytest.fixture
def stand(request):
    started = []

    def start(host, *args):
        s = Stand(host, *args)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


def test_receive_joints_and_flange_pose(stand):
    stand("127.0.0.11", "--q", ",".join(map(str, Q0)))
    with URRobot("127.0.0.11", control=False, tcp_offset=np.zeros(6)) as r:
        assert np.allclose(r.joints(), Q0, atol=1e-12)
        err = transform_errors(r.flange_pose(), get_robot("ur5e").fk(Q0))
        assert err["translation_mm"] < 1e-6 and err["rotation_deg"] < 1e-4
        snap = r.snapshot()
        assert np.allclose(snap.joints_rad, Q0) and snap.meta["safety_mode"] == "NORMAL"
    # receive only and no stated offset: the offset is unknown, so no flange pose
    with URRobot("127.0.0.11", control=False) as r:
        with pytest.raises(RobotTcpOffsetError, match="unknown in receive-only mode"):
            r.snapshot()


def test_tcp_offset_is_read_and_removed(stand):
    off = [0.01, -0.02, 0.15, 0.0, 0.0, 0.4]
    stand("127.0.0.12", "--tcp-offset", ",".join(map(str, off)), "--q", ",".join(map(str, Q0)))
    with URRobot("127.0.0.12") as r:
        assert np.allclose(r.tcp_offset(), off, atol=1e-12)
        snap = r.snapshot()
        # the controller reports the TCP; the snapshot holds the flange (offset removed)
        err = transform_errors(snap.T_base_flange, get_robot("ur5e").fk(Q0))
        assert err["translation_mm"] < 1e-6 and err["rotation_deg"] < 1e-4
        tcp = transform_from_ur_pose(snap.meta["controller_tcp_pose"])
        assert transform_errors(tcp, snap.T_base_flange)["translation_mm"] > 100
        assert snap.meta["controller_tcp_offset"] == pytest.approx(off)
    with URRobot("127.0.0.12", tcp_policy="refuse") as r:
        with pytest.raises(RobotTcpOffsetError, match="TCP offset .*set the TCP to zero"):
            r.snapshot()


def test_confirmed_move_reaches_the_server(stand):
    s = stand("127.0.0.13")
    target = [0.1, -1.2, 1.0, -1.3, -1.5, 0.1]
    with URRobot("127.0.0.13", limits=MotionLimits(0.5, 1.0)) as r:
        with pytest.raises(MotionRefused, match="confirm=True"):
            r.move_joints(target, 0.3, 0.5)
        with pytest.raises(MotionRefused, match="speed 2.0 rad/s is outside"):
            r.move_joints(target, 2.0, 0.5, confirm=True)
        with pytest.raises(MotionRefused, match="acc 5.0"):
            r.move_joints(target, 0.3, 5.0, confirm=True)
        assert s.seen("movej") == []  # nothing was sent
        q = r.move_joints(target, 0.3, 0.5, confirm=True)
        ev = s.wait("movej")
        assert ev["q"] == pytest.approx(target, abs=1e-12)
        assert (ev["speed"], ev["acc"]) == (0.3, 0.5)
        assert np.allclose(q, target) and np.allclose(r.joints(), target)


def test_protective_stop(stand):
    s = stand("127.0.0.14", "--protective-stop")
    with URRobot("127.0.0.14") as r:
        with pytest.raises(RobotSafetyError, match="PROTECTIVE_STOP .*nothing was sent"):
            r.move_joints(Q0, 0.3, 0.5, confirm=True)
        assert s.seen("movej") == []
    # a stop during a move (the stand-in's moves take 3 s): sent once the stand-in has the
    # movej, not after a fixed delay (on a loaded machine the move may not have started)
    s = stand("127.0.0.15", "--move-time", "3.0")
    with URRobot("127.0.0.15") as r:
        threading.Thread(target=lambda: (s.wait("movej", timeout=60),
                                         s.send("protective_stop")), daemon=True).start()
        with pytest.raises(RobotSafetyError, match="PROTECTIVE_STOP during the move"):
            r.move_joints(Q0, 0.3, 0.5, confirm=True)
        s.wait("move_interrupted")


def test_dropped_connection(stand):
    s = stand("127.0.0.16")
    r = URRobot("127.0.0.16", control=False, tcp_offset=np.zeros(6))
    first = r.snapshot()
    s.send("drop")
    s.wait("dropped")
    time.sleep(0.2)
    with pytest.raises(RobotConnectionLost, match="lost.*does not reconnect"):
        for _ in range(20):  # ur_rtde notices within ~20 ms; allow for a loaded machine
            r.joints()
            time.sleep(0.1)
    with pytest.raises(RobotConnectionLost, match="closed"):
        r.joints()
    assert np.allclose(first.joints_rad, [0.3, -1.4, 1.2, -1.3, -1.57, 0.2])
    r.close()


def test_silent_peer_times_out(stand):
    stand("127.0.0.17", "--silent")
    t0 = time.monotonic()
    with pytest.raises(RobotTimeoutError, match="no answer .* within 1.5 s"):
        URRobot("127.0.0.17", control=False, timeout_s=1.5)
    assert time.monotonic() - t0 < 10


def test_peer_that_hangs_up(stand):
    stand("127.0.0.22", "--hang-up")
    with pytest.raises(RobotConnectionError, match="closed the connection .*UR controller"):
        URRobot("127.0.0.22", control=False, timeout_s=3)


def test_unreachable_host():
    with pytest.raises(RobotConnectionError, match="cannot reach a UR controller at 127.0.0.19"):
        URRobot("127.0.0.19", control=False, timeout_s=3)


def test_remote_control_not_enabled(stand):
    stand("127.0.0.18", "--remote", "false")
    with pytest.raises(RobotRemoteControlError, match="remote control is not enabled"):
        URRobot("127.0.0.18")
    with URRobot("127.0.0.18", control=False, tcp_offset=np.zeros(6)) as r:  # capture only
        assert r.joints().shape == (6,)
        with pytest.raises(MotionRefused, match="control=False"):
            r.move_joints(Q0, 0.3, 0.5, confirm=True)


def _clouds(folder, n):
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(n):
        P = np.column_stack([rng.uniform(-0.3, 0.3, 400), rng.uniform(-0.2, 0.2, 400),
                             rng.uniform(0.5, 1.0, 400)])
        np.save(folder / f"cloud_{i:02d}.npy", P)
    return folder


CONFIGS = [[0.1, -1.2, 0.9, -1.2, -1.57, 0.0], [0.5, -1.9, -0.6, -1.2, -1.57, 0.0],
           [-0.3, -1.2, 0.9, -1.2, -1.57, 0.3]]


def test_lrbo_capture_over_rtde(stand, tmp_path):
    from lrbo_lib.capture import load_capture
    from lrbo_lib.cli import main

    s = stand("127.0.0.20", "--tcp-offset", "0,0,0.12,0,0,0")
    cfg = tmp_path / "configs.json"
    cfg.write_text(json.dumps(CONFIGS))
    out = tmp_path / "session"
    args = ["capture", "--out", str(out), "--robot-host", "127.0.0.20", "--camera",
            f"file:{_clouds(tmp_path / 'clouds', 3)}", "--configs", str(cfg)]
    assert main(args) == 2  # without --confirm-moves the robot is not at configuration 0
    assert s.seen("movej") == []
    assert main(["capture", "--resume", "--out", str(out), "--confirm-moves"]) == 0
    moves = s.seen("movej")
    assert np.allclose([m["q"] for m in moves], CONFIGS, atol=1e-12, rtol=0)
    for i, q in enumerate(CONFIGS):
        cap = load_capture(out / f"capture_{i:03d}")  # tcp_pose passed the FK check
        assert np.allclose(cap.joints_rad, q)
        assert cap.meta["controller_tcp_offset"] == pytest.approx([0, 0, 0.12, 0, 0, 0])
        err = transform_errors(cap.T_base_flange(), get_robot("ur5e").fk(q))
        assert err["translation_mm"] < 1e-6  # the flange, not the 12 cm TCP


def test_drop_mid_session_keeps_captures(stand, tmp_path):
    from lrbo_lib.cameras import CallableCamera, FileCamera
    from lrbo_lib.capture import load_capture
    from lrbo_lib.cli import main
    from lrbo_lib.session import CaptureSession

    s = stand("127.0.0.21")
    files = FileCamera(_clouds(tmp_path / "clouds", 3))
    calls = []

    def shot():
        calls.append(1)
        if len(calls) == 2:  # the controller goes away while the second pose is captured
            s.send("drop")
            s.wait("dropped")
            time.sleep(0.3)
        return files.capture()

    out = tmp_path / "session"
    session = CaptureSession.create(out, mode="eye-to-hand", configs=CONFIGS,
                                    settings={"robot_host": "127.0.0.21",
                                              "camera": f"file:{files.folder}", "seed": 0,
                                              "receive_only": False, "tcp_offset": None,
                                              "speed": 0.25, "acc": 0.5, "max_speed": 0.5,
                                              "max_acc": 1.0, "timeout_s": 5.0})
    robot = URRobot("127.0.0.21")
    with pytest.raises(RobotConnectionLost, match="lost"):
        session.run(robot, CallableCamera(shot), confirm_moves=True)
    robot.close()
    doc = json.loads((out / "session.json").read_text())
    assert [e["status"] for e in doc["captures"]] == ["done", "failed", "pending"]
    load_capture(out / "capture_000")  # kept and readable
    assert not (out / "capture_001").exists()
    stand("127.0.0.21")  # the controller is back
    assert main(["capture", "--resume", "--out", str(out), "--confirm-moves"]) == 0
    assert len(CaptureSession.open(out).done_folders()) == 3
