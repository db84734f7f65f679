"""The ur_rtde client process of :class:`lrbo_lib.hardware.URRobot` (run as a script, by path).

ur_rtde's pybind constructors hold the GIL and block forever on a peer that accepts and
never answers, and its control interface's automatic reconnect was seen to crash the
process (FACTS.md). So the interfaces live here, in a child process that the parent can
time out and kill, and whose crash loses nothing but this process. This file imports
neither lrbo_lib nor anything heavy: it starts in a fraction of a second.

Protocol: one JSON object per line on stdin (``{"op": ...}``), one JSON reply per line on
the original stdout (``{"ok": true, ...}`` or ``{"ok": false, "error": kind, "message":
...}``). The C++ library's own chatter on stdout is redirected to stderr.
"""

from __future__ import annotations

import json
import os
import sys
import time

#: the receive recipe: only what a capture needs (a short recipe also avoids variables
#: that depend on the controller version)
VARIABLES = ["timestamp", "actual_q", "actual_qd", "actual_TCP_pose", "safety_mode",
             "safety_status_bits", "robot_mode", "runtime_state", "robot_status_bits"]


class Lost(Exception):
    """The RTDE connection is gone (ur_rtde raises nothing: isConnected() turns false)."""


def _state(recv) -> dict:
    if not recv.isConnected():
        raise Lost("the RTDE connection to the controller is lost")
    s = {"timestamp": recv.getTimestamp(), "q": list(recv.getActualQ()),
         "qd": list(recv.getActualQd()), "tcp_pose": list(recv.getActualTCPPose()),
         "safety_mode": int(recv.getSafetyMode()),
         "safety_status_bits": int(recv.getSafetyStatusBits()),
         "robot_mode": int(recv.getRobotMode()), "runtime_state": int(recv.getRuntimeState())}
    if not recv.isConnected():  # the getters return stale values after a drop
        raise Lost("the RTDE connection to the controller was lost while reading the state")
    return s


def _settled_state(recv, state: dict, wait_s: float = 2.0) -> dict:
    """The state after a move that did not complete, read again until it shows why.

    The control interface sees a protective stop on its own connection; this receive
    interface's cached packet can lag behind it on a loaded machine, and would then report
    a normal safety mode for a robot that is stopped. Poll for up to ``wait_s`` seconds
    until the safety mode is no longer normal (1) or reduced (2).
    """
    end = time.monotonic() + wait_s
    while state["safety_mode"] in (1, 2) and time.monotonic() < end:
        time.sleep(0.02)
        state = _state(recv)
    return state


def serve(inp, out) -> None:
    recv = ctrl = None
    for line in inp:
        req = json.loads(line)
        op = req.get("op")
        try:
            if op == "connect":
                import rtde_receive

                recv = rtde_receive.RTDEReceiveInterface(req["host"], -1.0, VARIABLES)
                if req.get("control"):
                    import rtde_control

                    ctrl = rtde_control.RTDEControlInterface(req["host"])
                reply = {"state": _state(recv)}
            elif op == "state":
                reply = {"state": _state(recv)}
            elif op == "tcp_offset":
                if ctrl is None:
                    raise RuntimeError("no control interface")
                _state(recv)
                offset = list(ctrl.getTCPOffset())
                if not ctrl.isConnected():
                    raise Lost("the control connection was lost while reading the TCP offset")
                reply = {"tcp_offset": offset, "state": _state(recv)}
            elif op == "movej":
                if ctrl is None:
                    raise RuntimeError("no control interface")
                _state(recv)
                done = bool(ctrl.moveJ(req["q"], req["speed"], req["acc"]))
                state = _state(recv)
                if not done:
                    state = _settled_state(recv, state)
                reply = {"done": done, "state": state}
            elif op == "close":
                for iface in (ctrl, recv):
                    if iface is not None and iface.isConnected():
                        iface.disconnect()
                out.write(json.dumps({"ok": True}) + "\n")
                out.flush()
                return
            else:
                raise RuntimeError(f"unknown op {op!r}")
            out.write(json.dumps({"ok": True, **reply}) + "\n")
        except Lost as exc:
            out.write(json.dumps({"ok": False, "error": "lost", "message": str(exc)}) + "\n")
        except Exception as exc:  # noqa: BLE001 - every failure goes back as one reply
            out.write(json.dumps({"ok": False, "error": type(exc).__name__,
                                  "message": " ".join(str(exc).split())}) + "\n")
        out.flush()


def main() -> None:
    out = os.fdopen(os.dup(1), "w")  # the protocol channel
    os.dup2(2, 1)  # ur_rtde's std::cout goes to stderr from now on
    sys.stdout = sys.stderr
    serve(sys.stdin, out)


if __name__ == "__main__":
    main()
