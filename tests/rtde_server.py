"""A small UR controller stand-in for the ur_rtde loopback tests (run in its OWN process).

    python tests/rtde_server.py --host 127.0.0.2 [--silent] [--remote false]
                                [--tcp-offset x,y,z,rx,ry,rz] [--q q1,...,q6]

It speaks enough of three controller services for the real ur_rtde 1.6.5 client:

* RTDE on 30004: 'V' (protocol version: accepted), 'v' (controller version), 'O' (output
  recipe: a recipe id plus the type of every variable, NOT_FOUND for unknown ones), 'I'
  (input recipes, numbered 1, 2, ... in order), 'S' (start: then 'U' state packets at
  STREAM_HZ, big-endian, in the client's type layout), 'P' (pause) and 'U' from the client
  (the control script's command registers). Nothing is sent unsolicited before 'S'.
* the dashboard on 29999 (welcome line, PolyscopeVersion, serial number, remote control, ...);
* the script port on 30003: a received script "runs" (runtime state PLAYING), and the
  emulated control script answers commands through output_int_register_0 (1 ready for a
  command, 2 done) as rtde_control.script does.

``--silent`` accepts connections and never answers (the hang the client cannot time out);
``--hang-up`` accepts and closes them at once.
Commands on stdin, one per line: ``protective_stop``, ``clear_stop``, ``drop`` (close every
connection and stop listening), ``quit``. Events go to stdout as JSON lines: ``ready``,
``script``, ``movej`` (with q, speed, acc), ``command`` (other command numbers), ``dropped``.
All sockets use SO_REUSEADDR, so tests on distinct loopback addresses (127.0.0.2, ...) can
run side by side on the fixed ports.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import threading
import time

import numpy as np

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT = 30004, 29999, 30003
STREAM_HZ = 100.0
VECTOR3 = {"actual_tool_accelerometer", "payload_cog", "elbow_position", "elbow_velocity"}
DOUBLES = {"timestamp", "actual_execution_time", "speed_scaling", "target_speed_fraction",
           "actual_momentum", "actual_main_voltage", "actual_robot_voltage",
           "actual_robot_current", "standard_analog_input0", "standard_analog_input1",
           "standard_analog_output0", "standard_analog_output1", "payload"}
VECTOR6 = {"target_q", "target_qd", "target_qdd", "target_current", "target_moment",
           "actual_q", "actual_qd", "actual_qdd", "actual_current", "actual_moment",
           "joint_control_output", "actual_TCP_pose", "actual_TCP_speed", "actual_TCP_force",
           "target_TCP_pose", "target_TCP_speed", "joint_temperatures", "actual_joint_voltage",
           "ft_raw_wrench", "payload_inertia", "external_force_torque"}
INT32 = {"robot_mode", "safety_mode"}
UINT32 = {"runtime_state", "robot_status_bits", "safety_status_bits",
          "output_bit_registers0_to_31", "output_bit_registers32_to_63"}
UINT64 = {"actual_digital_input_bits", "actual_digital_output_bits"}
FMT = {"DOUBLE": ">d", "VECTOR3D": ">3d", "VECTOR6D": ">6d", "INT32": ">i", "UINT32": ">I",
       "UINT64": ">Q", "VECTOR6INT32": ">6i", "UINT8": ">B"}


def var_type(name: str) -> str | None:
    """The RTDE type of a variable, as the controller names it (None: NOT_FOUND)."""
    if name in VECTOR3:
        return "VECTOR3D"
    if name in VECTOR6:
        return "VECTOR6D"
    if name in DOUBLES or "double_register" in name:
        return "DOUBLE"
    if name in INT32 or "int_register" in name:
        return "INT32"
    if name in UINT32:
        return "UINT32"
    if name in UINT64:
        return "UINT64"
    if name == "joint_mode":
        return "VECTOR6INT32"
    if name.startswith("standard_") or name.startswith("configurable_") or "_mask" in name:
        return "UINT8"
    return None


def emit(**event) -> None:
    sys.stdout.write(json.dumps(event) + "\n")
    sys.stdout.flush()


class Robot:
    """The emulated controller state, shared by every connection."""

    def __init__(self, q, tcp_offset):
        from lrbo_lib.robots import get_robot

        self.model = get_robot("ur5e")
        self.lock = threading.Lock()
        self.q = np.asarray(q, dtype=float)
        self.tcp_offset = np.asarray(tcp_offset, dtype=float)
        self.safety_mode = 1  # NORMAL
        self.runtime_state = 1  # STOPPED until a script arrives
        self.reg_int = {i: 0 for i in range(48)}
        self.reg_double = {i: 0.0 for i in range(48)}
        self.t0 = time.monotonic()
        self.move_time_s = 0.0

    def tcp_pose(self):
        from lrbo_lib.transforms import transform_from_ur_pose, ur_pose_from_transform

        return ur_pose_from_transform(self.model.fk(self.q)
                                      @ transform_from_ur_pose(self.tcp_offset))

    def value(self, name):
        stopped = self.safety_mode == 3
        if name == "timestamp":
            return time.monotonic() - self.t0
        if name in ("actual_q", "target_q"):
            return self.q
        if name in ("actual_TCP_pose", "target_TCP_pose"):
            return self.tcp_pose()
        if name == "safety_mode":
            return self.safety_mode
        if name == "safety_status_bits":
            return (1 << 2) if stopped else 1  # bit 2: protective stop, bit 0: normal
        if name == "robot_mode":
            return 7  # RUNNING
        if name == "runtime_state":
            return self.runtime_state
        if name == "robot_status_bits":
            return 1 | (2 if self.runtime_state == 2 else 0)  # power on, program running
        if name.startswith("output_int_register_"):
            return self.reg_int[int(name.rsplit("_", 1)[1]) % 48]
        if name.startswith("output_double_register_"):
            return self.reg_double[int(name.rsplit("_", 1)[1]) % 48]
        t = var_type(name)
        return {"VECTOR3D": np.zeros(3), "VECTOR6D": np.zeros(6),
                "VECTOR6INT32": [0] * 6}.get(t, 0)

    def _finish_move(self, q):
        end = time.monotonic() + self.move_time_s
        while time.monotonic() < end:
            time.sleep(0.01)
            with self.lock:
                if self.safety_mode == 3:
                    emit(event="move_interrupted")
                    return
        with self.lock:
            self.q = np.asarray(q, dtype=float)
            self.reg_int[0] = 2

    def command(self, fields: dict) -> None:
        """One command of the emulated control script (input registers from the client)."""
        cmd = int(fields.get("input_int_register_0", 0))
        d = [fields.get(f"input_double_register_{i}", 0.0) for i in range(8)]
        with self.lock:
            if cmd == 0:  # NO_CMD: the client clears the command; ready for the next one
                if self.runtime_state == 2 and self.reg_int[0] == 2:
                    self.reg_int[0] = 1
                return
            if cmd == 255:  # STOP_SCRIPT
                self.runtime_state, self.reg_int[0] = 1, 0
                emit(event="command", cmd=cmd)
                return
            if self.runtime_state != 2 or self.reg_int[0] != 1:
                return  # not ready: the real script ignores it too
            if cmd == 1:  # MOVEJ
                emit(event="movej", q=[float(v) for v in d[:6]], speed=float(d[6]),
                     acc=float(d[7]), protective_stop=self.safety_mode == 3)
                if self.safety_mode == 3:
                    return  # no motion; the client sees the protective stop and gives up
                if self.move_time_s > 0:  # the move takes time: a stop can interrupt it
                    threading.Thread(target=self._finish_move, args=(d[:6],),
                                     daemon=True).start()
                    return
                self.q = np.asarray(d[:6], dtype=float)
            elif cmd == 40:  # GET_TCP_OFFSET
                for i, v in enumerate(self.tcp_offset):
                    self.reg_double[i] = float(v)
            else:
                emit(event="command", cmd=cmd)
            self.reg_int[0] = 2  # done with the command


class Server:
    def __init__(self, host, robot, silent, version, remote):
        self.host, self.robot, self.silent = host, robot, silent
        self.version, self.remote = version, remote
        self.conns: list[socket.socket] = []
        self.close_at_once = False
        self.listeners: list[socket.socket] = []
        self.stopped = threading.Event()

    # ---------------------------------------------------------------- plumbing
    def listen(self, port, handler):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, port))
        s.listen(8)
        self.listeners.append(s)

        def accept_loop():
            while not self.stopped.is_set():
                try:
                    c, _ = s.accept()
                except OSError:
                    return
                c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.conns.append(c)
                if self.close_at_once:  # accept, then hang up at once
                    c.close()
                    continue
                target = (lambda c=c: self.hold(c)) if self.silent else (lambda c=c: handler(c))
                threading.Thread(target=target, daemon=True).start()

        threading.Thread(target=accept_loop, daemon=True).start()

    def hold(self, c):  # --silent: accept, never answer
        try:
            while c.recv(4096):
                pass
        except OSError:
            pass

    def drop(self):
        self.stopped.set()
        for s in self.listeners + self.conns:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()
        emit(event="dropped")

    @staticmethod
    def recv_exact(c, n) -> bytes:
        buf = b""
        while len(buf) < n:
            part = c.recv(n - len(buf))
            if not part:
                raise ConnectionError("closed")
            buf += part
        return buf

    # ---------------------------------------------------------------- RTDE
    def rtde(self, c):
        wlock = threading.Lock()
        outputs: list[str] = []
        inputs: dict[int, list[str]] = {}
        streaming = threading.Event()

        def send(cmd, payload=b""):
            with wlock:
                c.sendall(struct.pack(">HB", 3 + len(payload), cmd) + payload)

        def stream():
            period = 1.0 / STREAM_HZ
            while streaming.is_set() and not self.stopped.is_set():
                with self.robot.lock:
                    parts = [struct.pack(">B", 1)]
                    for name in outputs:
                        v = self.robot.value(name)
                        fmt = FMT[var_type(name)]
                        parts.append(struct.pack(fmt, *np.atleast_1d(v).tolist()))
                try:
                    send(ord("U"), b"".join(parts))
                except OSError:
                    return
                time.sleep(period)

        try:
            while True:
                size, cmd = struct.unpack(">HB", self.recv_exact(c, 3))
                body = self.recv_exact(c, size - 3)
                if cmd == ord("V"):
                    send(cmd, b"\x01")
                elif cmd == ord("v"):
                    send(cmd, struct.pack(">IIII", *self.version))
                elif cmd == ord("O"):
                    outputs[:] = [n for n in body[8:].decode().split(",") if n]
                    types = [var_type(n) or "NOT_FOUND" for n in outputs]
                    send(cmd, b"\x01" + ",".join(types).encode())
                elif cmd == ord("I"):
                    names = [n for n in body.decode().split(",") if n]
                    rid = len(inputs) + 1
                    inputs[rid] = names
                    types = [var_type(n) or "NOT_FOUND" for n in names]
                    send(cmd, struct.pack(">B", rid) + ",".join(types).encode())
                elif cmd == ord("S"):
                    send(cmd, b"\x01")
                    streaming.set()
                    threading.Thread(target=stream, daemon=True).start()
                elif cmd == ord("P"):
                    streaming.clear()
                    send(cmd, b"\x01")
                elif cmd == ord("U"):
                    names = inputs.get(body[0], [])
                    off, fields = 1, {}
                    for n in names:
                        fmt = FMT[var_type(n) or "DOUBLE"]
                        k = struct.calcsize(fmt)
                        if off + k > len(body):
                            break
                        vals = struct.unpack(fmt, body[off:off + k])
                        fields[n] = vals[0] if len(vals) == 1 else vals
                        off += k
                    self.robot.command(fields)
        except (ConnectionError, OSError, struct.error):
            streaming.clear()
            c.close()

    # ---------------------------------------------------------------- dashboard
    def dashboard(self, c):
        version = ".".join(str(v) for v in self.version)
        answers = {"PolyscopeVersion": f"URSoftware {version} (Dec 01 2026)",
                   "get serial number": "20235500001",
                   "is in remote control": "true" if self.remote else "false",
                   "stop": "Stopped", "robotmode": "Robotmode: RUNNING",
                   "programState": "PLAYING rtde_control",
                   "unlock protective stop": "Protective stop releasing"}
        try:
            c.sendall(b"Connected: Universal Robots Dashboard Server\n")
            buf = b""
            while True:
                part = c.recv(4096)
                if not part:
                    break
                buf += part
                while b"\n" in buf:
                    line, buf = buf.split(b"\n", 1)
                    text = line.decode().strip()
                    if text == "unlock protective stop":
                        with self.robot.lock:
                            self.robot.safety_mode = 1
                    reply = answers.get(text, f"could not understand: '{text}'")
                    if text == "safetymode":
                        reply = "Safetymode: " + ("PROTECTIVE_STOP"
                                                  if self.robot.safety_mode == 3 else "NORMAL")
                    c.sendall(reply.encode() + b"\n")
        except OSError:
            pass
        c.close()

    # ---------------------------------------------------------------- script port
    def script(self, c):
        try:
            c.settimeout(0.05)
            buf = b""
            while not self.stopped.is_set():
                try:
                    part = c.recv(65536)
                    if not part:
                        break
                    buf += part
                    continue
                except socket.timeout:
                    pass
                if buf:  # a complete write, quiet for 50 ms: the script "runs"
                    with self.robot.lock:
                        self.robot.runtime_state, self.robot.reg_int[0] = 2, 1
                    emit(event="script", bytes=len(buf))
                    buf = b""
        except OSError:
            pass
        c.close()


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--host", default="127.0.0.2")
    p.add_argument("--silent", action="store_true")
    p.add_argument("--hang-up", action="store_true", help="accept and close at once")
    p.add_argument("--remote", default="true", choices=("true", "false"))
    p.add_argument("--version", default="5.11.1.108318")
    p.add_argument("--q", default="0.3,-1.4,1.2,-1.3,-1.57,0.2")
    p.add_argument("--tcp-offset", default="0,0,0,0,0,0")
    p.add_argument("--protective-stop", action="store_true")
    p.add_argument("--move-time", type=float, default=0.0, help="seconds a moveJ takes")
    a = p.parse_args(argv)
    robot = Robot([float(v) for v in a.q.split(",")], [float(v) for v in a.tcp_offset.split(",")])
    robot.move_time_s = a.move_time
    if a.protective_stop:
        robot.safety_mode = 3
    srv = Server(a.host, robot, a.silent, tuple(int(v) for v in a.version.split(".")),
                 a.remote == "true")
    srv.close_at_once = a.hang_up
    srv.listen(RTDE_PORT, srv.rtde)
    srv.listen(DASHBOARD_PORT, srv.dashboard)
    srv.listen(SCRIPT_PORT, srv.script)
    emit(event="ready", host=a.host)
    for line in sys.stdin:
        cmd = line.strip()
        with robot.lock:
            if cmd == "protective_stop":
                robot.safety_mode = 3
            elif cmd == "clear_stop":
                robot.safety_mode = 1
        if cmd == "drop":
            srv.drop()
        elif cmd == "quit":
            break
        emit(event="ack", cmd=cmd)


if __name__ == "__main__":
    main()
