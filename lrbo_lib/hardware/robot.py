"""Robots for capture: a small :class:`Robot` protocol, the simulated cell and a UR over RTDE.

Every robot reports the joints (radians), the flange pose ``T_base_flange`` (zero TCP
offset, the frame of ``tcp_pose`` in a capture) and the controller's TCP offset, and moves
only through :meth:`Robot.move_joints` with ``confirm=True`` and within its
:class:`MotionLimits`. :class:`URRobot` runs ur_rtde in a child process
(:mod:`lrbo_lib.hardware.ur_worker`) so that a silent peer times out instead of hanging
the caller, and a crash of ur_rtde ends that process only; it never reconnects on its own.
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
import tempfile
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ..transforms import invert_transform, transform_from_ur_pose

__all__ = ["Robot", "RobotSnapshot", "MotionLimits", "SimRobot", "URRobot", "RobotError",
           "RobotConnectionError", "RobotTimeoutError", "RobotConnectionLost",
           "RobotSafetyError", "RobotRemoteControlError", "RobotTcpOffsetError",
           "MotionRefused", "check_motion", "SAFETY_MODES"]

WORKER = Path(__file__).with_name("ur_worker.py")
#: UR safety_mode values (RTDE); 1 and 2 allow motion
SAFETY_MODES = {1: "NORMAL", 2: "REDUCED", 3: "PROTECTIVE_STOP", 4: "RECOVERY",
                5: "SAFEGUARD_STOP", 6: "SYSTEM_EMERGENCY_STOP", 7: "ROBOT_EMERGENCY_STOP",
                8: "VIOLATION", 9: "FAULT", 10: "VALIDATE_JOINT_ID", 11: "UNDEFINED",
                12: "AUTOMATIC_MODE_SAFEGUARD_STOP", 13: "SYSTEM_THREE_POSITION_ENABLING_STOP"}
ROBOT_RUNNING = 7  # UR robot_mode RUNNING
STILL_RAD = 1e-3  # joints read twice for a capture must agree this well (robot standing still)
SETTLE_S = 2.0  # after a move, the joints must reach the target within this


class RobotError(RuntimeError):
    """A robot fault; the message says what happened and what to do."""


class RobotConnectionError(RobotError):
    """The controller cannot be reached (wrong address, powered off, refused)."""


class RobotTimeoutError(RobotConnectionError):
    """The peer accepted the connection but did not answer in time."""


class RobotConnectionLost(RobotConnectionError):
    """The connection dropped; captures already written are kept, nothing reconnects."""


class RobotSafetyError(RobotError):
    """The robot is in a protective stop, emergency stop or another safety state."""


class RobotRemoteControlError(RobotError):
    """The pendant is in local mode: motion over RTDE needs remote control."""


class RobotTcpOffsetError(RobotError):
    """The controller's TCP offset is non-zero (refused) or unknown."""


class MotionRefused(ValueError):
    """A move that lrbo will not send: no confirmation, over the limits, bad joints."""


@dataclass(frozen=True)
class MotionLimits:
    """Upper bounds for :meth:`Robot.move_joints` (leading joint, rad/s and rad/s^2).

    The defaults are slow on purpose (UR's own moveJ default is 1.05 rad/s, 1.4 rad/s^2).
    """

    max_speed_rad_s: float = 0.5
    max_acc_rad_s2: float = 1.0


@dataclass
class RobotSnapshot:
    """Robot state for one capture, read while the robot stands still.

    joints_rad : (6,) float64
    T_base_flange : (4, 4) float64, flange (zero TCP offset) in the base frame, metres
    meta : dict, e.g. the controller's TCP offset and safety mode
    """

    joints_rad: np.ndarray
    T_base_flange: np.ndarray
    meta: dict = field(default_factory=dict)


@runtime_checkable
class Robot(Protocol):
    """What a capture needs from a robot."""

    def joints(self) -> np.ndarray: ...  # (6,) rad

    def flange_pose(self) -> np.ndarray: ...  # T_base_flange (4, 4), metres

    def tcp_offset(self) -> np.ndarray: ...  # (6,) UR pose of the TCP in the flange frame

    def move_joints(self, q, speed, acc, *, confirm: bool = False) -> np.ndarray: ...

    def snapshot(self) -> RobotSnapshot: ...


def check_motion(q, speed, acc, limits: MotionLimits, confirm: bool) -> np.ndarray:
    """The checks before any move is sent; returns q as (6,) float64 or raises MotionRefused."""
    if confirm is not True:
        raise MotionRefused("move_joints moves the robot: check that the path is clear, then "
                            "pass confirm=True (lrbo capture: --confirm-moves)")
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise MotionRefused(f"q must be 6 finite joint angles in radians, got {q.tolist()}")
    if np.any(np.abs(q) > 2 * np.pi):
        raise MotionRefused(f"q {np.round(q, 3).tolist()} exceeds 2*pi: radians expected")
    for name, v, hi in (("speed", speed, limits.max_speed_rad_s),
                        ("acc", acc, limits.max_acc_rad_s2)):
        if not (np.isfinite(v) and 0.0 < float(v) <= hi):
            unit = "rad/s" if name == "speed" else "rad/s^2"
            raise MotionRefused(f"{name} {v} {unit} is outside (0, {hi}] (MotionLimits); "
                                "raise the limit explicitly if the cell allows it")
    return q


# ----------------------------------------------------------------------- simulation
class SimRobot:
    """The simulated cell's robot (SIMULATED): DH kinematics, instant moves.

    Parameters
    ----------
    q : (6,) radians, the start configuration
    robot : robot name (lrbo_lib.robots)
    tcp_offset : (6,) UR pose of a simulated TCP in the flange frame (default zero)
    limits : MotionLimits
    """

    def __init__(self, q=(0.0, -1.57, 1.2, -1.2, -1.57, 0.0), *, robot: str = "ur5e",
                 tcp_offset=None, limits: MotionLimits = MotionLimits()):
        from ..robots import get_robot

        self.model = get_robot(robot)
        self.robot = self.model.name
        self._q = np.array(q, dtype=np.float64).reshape(-1)
        self.model.fk(self._q)  # validates: 6 finite angles in radians
        self._tcp = np.zeros(6) if tcp_offset is None else np.asarray(tcp_offset, float)
        self.limits = limits
        self.moves: list[dict] = []

    def joints(self) -> np.ndarray:
        return self._q.copy()

    def flange_pose(self) -> np.ndarray:
        return self.model.fk(self._q)

    def tcp_offset(self) -> np.ndarray:
        return self._tcp.copy()

    def move_joints(self, q, speed, acc, *, confirm: bool = False) -> np.ndarray:
        q = check_motion(q, speed, acc, self.limits, confirm)
        self.model.fk(q)
        self.moves.append({"q": q.tolist(), "speed": float(speed), "acc": float(acc)})
        self._q = q
        return self.joints()

    def snapshot(self) -> RobotSnapshot:
        return RobotSnapshot(self.joints(), self.flange_pose(),
                             {"robot_source": "SimRobot (simulated)", "simulated": True})


# ------------------------------------------------------------------------ UR / RTDE
class _Worker:
    """The ur_worker child process: requests with a deadline, killed on timeout."""

    def __init__(self):
        self.stderr = tempfile.TemporaryFile()
        self.proc = subprocess.Popen([sys.executable, "-u", str(WORKER)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.stderr)
        self.buf = b""
        self._fin = weakref.finalize(self, _Worker._kill, self.proc, self.stderr)

    @staticmethod
    def _kill(proc, stderr):
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        stderr.close()

    def stderr_tail(self) -> str:
        self.stderr.seek(0)
        lines = self.stderr.read().decode(errors="replace").strip().splitlines()
        return " | ".join(lines[-3:])[-300:]

    def call(self, req: dict, timeout_s: float) -> dict | None:
        """The reply, or None when the deadline passed (the process is then killed)."""
        try:
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            return {"ok": False, "error": "died", "message": ""}
        deadline = time.monotonic() + timeout_s
        fd = self.proc.stdout.fileno()
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while b"\n" not in self.buf:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    self._fin()
                    return None
                chunk = os.read(fd, 65536)
                if not chunk:
                    self.proc.wait()
                    return {"ok": False, "error": "died", "message": ""}
                self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        return json.loads(line)

    def close(self):
        self._fin()


class URRobot:
    """A Universal Robots arm through ur_rtde (RTDE receive, plus control for moves).

    Parameters
    ----------
    host : str
        The controller's IP address.
    control : bool
        Also open ``RTDEControlInterface`` (needed for :meth:`move_joints` and to read the
        TCP offset; needs remote control on e-Series). False: receive only, and
        ``tcp_offset`` must be given.
    tcp_offset : (6,) or None
        The TCP offset set on the pendant, UR pose in the flange frame (receive-only mode).
    tcp_policy : {"compensate", "refuse"}
        With a non-zero TCP offset: report the flange pose (offset removed, recorded in the
        snapshot's meta), or refuse with :class:`RobotTcpOffsetError`.
    limits : MotionLimits
    timeout_s : float
        Deadline for connecting and for each state read; a silent peer raises
        :class:`RobotTimeoutError` after it.
    """

    def __init__(self, host: str, *, control: bool = True, tcp_offset=None,
                 tcp_policy: str = "compensate", limits: MotionLimits = MotionLimits(),
                 timeout_s: float = 5.0, robot: str = "ur5e"):
        if tcp_policy not in ("compensate", "refuse"):
            raise ValueError(f"tcp_policy must be 'compensate' or 'refuse', got {tcp_policy!r}")
        self.host, self.control, self.robot = str(host), bool(control), robot
        self.tcp_policy, self.limits, self.timeout_s = tcp_policy, limits, float(timeout_s)
        self._tcp = None if tcp_offset is None else np.asarray(tcp_offset, float).reshape(6)
        self._worker = _Worker()
        self._last = self._call({"op": "connect", "host": self.host, "control": self.control},
                                "connecting")["state"]
        if self.control and self._tcp is None and self._last["safety_mode"] in (1, 2):
            self.tcp_offset()  # read now; in a safety stop it is read when first needed

    # -- plumbing ----------------------------------------------------------------------
    def _call(self, req: dict, what: str, timeout_s: float | None = None) -> dict:
        if self._worker is None:
            raise RobotConnectionLost(f"the connection to {self.host} is closed; connect a new "
                                      "URRobot (captures already written are kept)")
        t = self.timeout_s if timeout_s is None else timeout_s
        reply = self._worker.call(req, t)
        if reply is None:
            self._worker = None
            raise RobotTimeoutError(
                f"no answer from the UR controller at {self.host} within {t:g} s while {what}: "
                "the host does not answer, or it accepted the connection and sent no RTDE "
                "reply (check the IP address; is it a UR controller, booted, powered on?)")
        if reply.get("ok"):
            return reply
        kind, msg = reply.get("error", ""), reply.get("message", "")
        low = msg.lower()
        if kind in ("died", "lost"):
            tail = self._worker.stderr_tail() if kind == "died" else ""
            self._worker.close()
            self._worker = None
            raise RobotConnectionLost(
                f"the connection to the UR controller at {self.host} was lost while {what}"
                + (f" ({msg})" if msg else "") + (f" [ur_rtde: {tail}]" if tail else "")
                + "; lrbo does not reconnect on its own: check the cable and the controller, "
                  "then connect again (captures already written are kept)")
        if "remote control" in low:
            raise RobotRemoteControlError(
                f"{self.host}: remote control is not enabled on the pendant; switch the "
                "pendant to Remote Control (top right) to move the robot over RTDE, or connect "
                f"with control=False to capture only ({msg})")
        if any(k in low for k in ("end of file", "reset by peer", "broken pipe")):
            self._worker.close()
            self._worker = None
            raise RobotConnectionError(
                f"{self.host} closed the connection while {what} ({msg}); is it a UR "
                "controller? (another RTDE client, a firewall or a proxy can also do this)")
        if any(k in low for k in ("could not connect", "connection refused", "timeout connecting",
                                  "no route", "unreachable", "resolve")):
            self._worker.close()
            self._worker = None
            raise RobotConnectionError(
                f"cannot reach a UR controller at {self.host} ({msg}); check the IP address, "
                "the network and that the controller is powered on")
        raise RobotError(f"{self.host}: {what} failed: {kind}: {msg}")

    def state(self) -> dict:
        """A fresh RTDE state: q, qd, tcp_pose, safety_mode, robot_mode, runtime_state, ..."""
        self._last = self._call({"op": "state"}, "reading the robot state")["state"]
        return self._last

    # -- the Robot protocol ---------------------------------------------------------------
    def joints(self) -> np.ndarray:
        return np.asarray(self.state()["q"], dtype=np.float64)

    def tcp_offset(self) -> np.ndarray:
        """(6,) the controller's TCP offset, UR pose of the TCP in the flange frame (m, rad)."""
        if self._tcp is None and self.control:
            try:
                reply = self._call({"op": "tcp_offset"}, "reading the TCP offset")
            except RobotError as exc:
                if isinstance(exc, RobotConnectionError):
                    raise
                mode = self.state()["safety_mode"]
                if mode not in (1, 2):
                    raise RobotSafetyError(
                        f"{self.host}: cannot read the TCP offset while the robot is in "
                        f"{SAFETY_MODES.get(mode, mode)}; clear it on the pendant") from None
                raise RobotTcpOffsetError(f"{self.host}: the controller did not report its "
                                          f"TCP offset ({exc})") from None
            self._tcp = np.asarray(reply["tcp_offset"], float)
        if self._tcp is None:
            raise RobotTcpOffsetError(
                f"{self.host}: the controller's TCP offset is unknown in receive-only mode; "
                "pass tcp_offset=[0, 0, 0, 0, 0, 0] if the pendant's TCP is zero (Installation "
                "> General > TCP), or connect with control=True to read it")
        return self._tcp.copy()

    def _flange(self, tcp_pose) -> tuple[np.ndarray, dict]:
        off = self.tcp_offset()
        meta = {"controller_tcp_offset": off.tolist()}
        if np.any(np.abs(off) > 1e-9):
            if self.tcp_policy == "refuse":
                mm = np.round(1000 * off[:3], 1).tolist()
                raise RobotTcpOffsetError(
                    f"{self.host}: the controller has a TCP offset ({mm} mm, rotation vector "
                    f"{np.round(off[3:], 4).tolist()} rad); set the TCP to zero on the pendant "
                    "or use tcp_policy='compensate' (the flange pose is then recorded)")
            meta["controller_tcp_pose"] = list(tcp_pose)
        T = transform_from_ur_pose(tcp_pose) @ invert_transform(transform_from_ur_pose(off))
        return T, meta

    def flange_pose(self) -> np.ndarray:
        return self._flange(self.state()["tcp_pose"])[0]

    def snapshot(self) -> RobotSnapshot:
        """Joints and flange pose from one RTDE packet, checked again for stillness."""
        a = self.state()
        b = self.state()
        if np.max(np.abs(np.subtract(a["q"], b["q"]))) > STILL_RAD:
            raise RobotError(f"{self.host}: the robot is moving; wait until it stands still "
                             "before capturing")
        T, meta = self._flange(b["tcp_pose"])
        meta.update(robot_source=f"UR over RTDE at {self.host}", rtde_timestamp_s=b["timestamp"],
                    safety_mode=SAFETY_MODES.get(b["safety_mode"], str(b["safety_mode"])))
        return RobotSnapshot(np.asarray(b["q"], float), T, meta)

    def _check_can_move(self, s: dict) -> None:
        mode = s["safety_mode"]
        if mode not in (1, 2):
            raise RobotSafetyError(
                f"{self.host}: the robot is in {SAFETY_MODES.get(mode, mode)} (safety mode "
                f"{mode}); nothing was sent. Clear it on the pendant (for a protective stop: "
                "remove the cause, then 'Enable robot') and try again")
        if s["robot_mode"] != ROBOT_RUNNING:
            raise RobotError(f"{self.host}: the robot is not running (robot mode "
                             f"{s['robot_mode']}); power it on and release the brakes")

    def move_joints(self, q, speed, acc, *, confirm: bool = False) -> np.ndarray:
        """Move to joints ``q`` (rad) with moveJ; blocks until done. Returns the joints.

        Raises MotionRefused (nothing sent) without ``confirm=True`` or beyond
        :attr:`limits`, RobotSafetyError in or into a protective stop, RobotConnectionLost
        on a drop.
        """
        q = check_motion(q, speed, acc, self.limits, confirm)
        if not self.control:
            raise MotionRefused(f"{self.host}: connected with control=False (receive only); "
                                "connect with control=True to move")
        s = self.state()
        self._check_can_move(s)
        travel_s = float(np.max(np.abs(q - np.asarray(s["q"])))) / float(speed)
        reply = self._call({"op": "movej", "q": q.tolist(), "speed": float(speed),
                            "acc": float(acc)}, "moving the robot",
                           timeout_s=self.timeout_s + 2 * travel_s + 2 * speed / acc + 10)
        s = reply["state"]
        if not reply["done"]:
            if s["safety_mode"] not in (1, 2):
                raise RobotSafetyError(
                    f"{self.host}: {SAFETY_MODES.get(s['safety_mode'], s['safety_mode'])} "
                    f"during the move; the robot stopped at {np.round(s['q'], 4).tolist()} rad. "
                    "Clear it on the pendant before moving again")
            raise RobotError(f"{self.host}: the controller did not complete the move (is the "
                             "rtde_control script running? another program started?)")
        end = time.monotonic() + SETTLE_S  # the receive stream catches up with the move
        while np.max(np.abs(np.asarray(s["q"]) - q)) > STILL_RAD:
            if time.monotonic() > end:
                raise RobotError(f"{self.host}: the move was reported done, but the joints "
                                 f"{np.round(s['q'], 4).tolist()} are not at the target "
                                 f"{np.round(q, 4).tolist()} rad")
            time.sleep(0.01)
            s = self.state()
        return np.asarray(s["q"], dtype=np.float64)

    def close(self) -> None:
        if self._worker is not None:
            self._worker.call({"op": "close"}, 5.0)
            self._worker.close()
            self._worker = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
