"""``lrbo capture``: a crash-safe capture session from the shell (lrbo_lib.session).

    lrbo capture --out DIR --robot-host HOST|sim --camera sim|file:DIR|realsense[:SERIAL]
                 --configs FILE|suggest[:N] [--mode eye-to-hand] [--confirm-moves]
    lrbo capture --resume --out DIR [--confirm-moves]

Exit codes: 0 the session is complete; 2 bad input; 4 a robot or camera fault stopped the
session (the captures written so far are kept; continue with --resume).
"""

from __future__ import annotations

import sys

import numpy as np

EXIT_FAULT = 4


def add_parser(sub) -> None:
    p = sub.add_parser("capture", help="capture a session of calibration configurations "
                       "(robot + camera; crash-safe, resumable)")
    p.add_argument("--out", required=True, metavar="DIR", help="the session folder")
    p.add_argument("--resume", action="store_true",
                   help="continue the session in --out (its settings come from session.json)")
    p.add_argument("--robot-host", metavar="HOST|sim",
                   help="the UR controller's IP address, or 'sim' for the simulated cell")
    p.add_argument("--camera", metavar="sim|file:DIR|realsense[:SERIAL]",
                   help="camera source (sim needs --robot-host sim)")
    p.add_argument("--configs", metavar="FILE|suggest[:N]",
                   help="joint configurations (JSON/YAML list of 6 radians, or "
                        "{\"joints_deg\": ...}); suggest[:N]: the paper's kind (sim cell)")
    p.add_argument("--mode", choices=("eye-to-hand", "eye-in-hand"), default="eye-to-hand")
    p.add_argument("--robot", default="ur5e", help="robot model (default ur5e)")
    p.add_argument("--clouds-per-pose", type=int, default=1, metavar="N",
                   help="shots fused into one cloud per configuration (the paper: 25)")
    p.add_argument("--confirm-moves", action="store_true",
                   help="let lrbo move the robot to each configuration (moveJ); without it "
                        "the robot must already stand at each one")
    p.add_argument("--speed", type=float, default=0.25, help="joint speed, rad/s (0.25)")
    p.add_argument("--acc", type=float, default=0.5, help="joint acceleration, rad/s^2 (0.5)")
    p.add_argument("--max-speed", type=float, default=0.5, help="refuse faster moves (0.5)")
    p.add_argument("--max-acc", type=float, default=1.0, help="refuse harder moves (1.0)")
    p.add_argument("--receive-only", action="store_true",
                   help="RTDE receive only (no moves, no remote control); give --tcp-offset")
    p.add_argument("--tcp-offset", metavar="X,Y,Z,RX,RY,RZ",
                   help="the pendant's TCP offset (m, rad) in --receive-only mode")
    p.add_argument("--timeout", type=float, default=5.0, help="robot answer deadline, s (5)")
    p.add_argument("--seed", type=int, default=0, help="simulated cell seed (default 0)")
    p.set_defaults(func=cmd_capture)


def _settings(args) -> dict:
    if not args.robot_host or not args.camera:
        raise ValueError("a new session needs --robot-host and --camera (or --resume)")
    off = None
    if args.tcp_offset:
        off = [float(v) for v in args.tcp_offset.split(",")]
        if len(off) != 6:
            raise ValueError(f"--tcp-offset needs 6 values, got {args.tcp_offset!r}")
    return {"robot_host": args.robot_host, "camera": args.camera, "seed": args.seed,
            "receive_only": args.receive_only, "tcp_offset": off, "speed": args.speed,
            "acc": args.acc, "max_speed": args.max_speed, "max_acc": args.max_acc,
            "timeout_s": args.timeout}


def _robot(st: dict, robot_name: str):
    from ..hardware import MotionLimits, SimRobot, URRobot

    limits = MotionLimits(st["max_speed"], st["max_acc"])
    if st["robot_host"] == "sim":
        return SimRobot(robot=robot_name, limits=limits)
    return URRobot(st["robot_host"], control=not st["receive_only"], tcp_offset=st["tcp_offset"],
                   limits=limits, timeout_s=st["timeout_s"], robot=robot_name)


def _camera(st: dict, robot, mode: str, skip: int):
    from ..cameras import FileCamera, RealSenseCamera, SimCamera
    from ..hardware import SimRobot

    spec = st["camera"]
    if spec == "sim":
        if not isinstance(robot, SimRobot):
            raise ValueError("--camera sim renders the simulated cell: use --robot-host sim")
        return SimCamera(robot, mode, seed=st["seed"])
    if spec.startswith("file:"):
        cam = FileCamera(spec[5:])
        cam.index = skip  # a resumed session continues with the next file
        return cam
    if spec == "realsense" or spec.startswith("realsense:"):
        return RealSenseCamera(spec.partition(":")[2] or None)
    raise ValueError(f"--camera must be sim, file:DIR or realsense[:SERIAL], got {spec!r}")


def _configs(spec, mode, robot_name, camera):
    from ..session import load_configs, suggest_configurations

    if spec is None:
        raise ValueError("a new session needs --configs FILE (or suggest[:N])")
    if spec.startswith("suggest"):
        n = int(spec.partition(":")[2] or 6)
        kw = ({"T_base_cam": camera.T_base_cam} if hasattr(camera, "T_base_cam")
              else {"T_flange_cam": getattr(camera, "T_flange_cam", None)})
        qs = suggest_configurations(mode, n, robot=robot_name, **kw)
        if not qs:
            raise ValueError("no suggested configuration passes the view check for this camera")
        return qs
    return load_configs(spec)


def cmd_capture(args) -> int:
    from tqdm import tqdm

    from ..hardware import MotionRefused, RobotError
    from ..session import CaptureSession

    if args.resume:
        session = CaptureSession.open(args.out)
        st, mode, robot_name = session.doc["settings"], session.mode, session.doc["robot"]
        for name in session.discarded:
            print(f"discarded the incomplete {name} (interrupted while being written)")
    else:
        st, mode, robot_name = _settings(args), args.mode, args.robot
    robot = _robot(st, robot_name)
    try:
        if not args.resume:
            camera = _camera(st, robot, mode, 0)
            configs = _configs(args.configs, mode, robot_name, camera)
            session = CaptureSession.create(args.out, mode=mode, robot=robot_name,
                                            configs=configs,
                                            clouds_per_pose=args.clouds_per_pose, settings=st)
        else:
            done = len(session.done_folders()) * session.doc["clouds_per_pose"]
            camera = _camera(st, robot, mode, done)
        total = len(session.doc["captures"])
        print(f"lrbo capture: {session.folder}, mode {mode}, {total} configuration(s), "
              f"{total - len(session.pending())} done"
              + ("  [SIMULATED cell]" if st["robot_host"] == "sim" else ""))
        bar = tqdm(total=len(session.pending()), desc="capture", unit="pose", file=sys.stderr)
        try:
            written = session.run(robot, camera, confirm_moves=args.confirm_moves,
                                  speed=st["speed"], acc=st["acc"],
                                  progress=lambda k, n: bar.update(1))
        finally:
            bar.close()
    except (RobotError, MotionRefused, OSError, ValueError) as exc:
        done = len(session.done_folders()) if "session" in locals() else 0
        print(f"lrbo: error: {' '.join(str(exc).split())}", file=sys.stderr)
        if "session" in locals():
            print(f"{done} of {len(session.doc['captures'])} captures are done and kept in "
                  f"{session.folder}; continue with: lrbo capture --resume --out "
                  f"{session.folder}", file=sys.stderr)
        return EXIT_FAULT if isinstance(exc, (RobotError, OSError)) else 2
    finally:
        if hasattr(robot, "close"):
            robot.close()
    for folder in written:
        print(f"wrote {folder}")
    q = np.round(np.asarray([e["joints_rad"] or [np.nan] * 6 for e in session.doc["captures"]]), 3)
    print(f"session complete: {len(session.done_folders())} capture(s) in {session.folder} "
          f"(joints of the plan, rad: {q.tolist()}); calibrate with: lrbo calibrate "
          f"{session.folder}/capture_*")
    return 0
