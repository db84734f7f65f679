"""``lrbo export result.json --format F [--out FILE]``: the hand-eye transform for robot
software (lrbo_lib.export: JSON, YAML, OpenCV FileStorage, ROS 2 static TF, URDF, UR pose).

An UNTRUSTED result is refused (exit 2) unless ``--force``."""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    from ..export import FORMATS

    p = sub.add_parser("export", help="write a result's hand-eye transform as JSON, YAML, "
                       "OpenCV YAML, a ROS 2 static TF, a URDF joint or a UR pose")
    p.add_argument("result", metavar="result.json", help="written by 'lrbo calibrate --out'")
    p.add_argument("--format", required=True, choices=FORMATS)
    p.add_argument("--out", metavar="FILE", help="write here (atomically) instead of stdout")
    p.add_argument("--units", choices=("m", "mm"), default="m",
                   help="position units of --format ur-pose (default m)")
    p.add_argument("--force", action="store_true",
                   help="export an UNTRUSTED result anyway (marked UNTRUSTED where the format "
                        "has room)")
    p.add_argument("--parent-frame", help="override the parent frame name (tool0 / base)")
    p.add_argument("--child-frame", help="override the child frame name (camera_optical_frame)")
    p.set_defaults(func=cmd_export)


def cmd_export(args) -> int:
    from ..export import export_text, load_result
    from .outfile import check_out, write_atomic

    out = check_out(args.out, [args.result]) if args.out else None
    he = load_result(args.result, force=args.force, parent_frame=args.parent_frame,
                     child_frame=args.child_frame)
    text = export_text(he, args.format, units=args.units)
    if not he.trusted:
        print(f"lrbo export: WARNING: exporting an UNTRUSTED result ({he.reason})",
              file=sys.stderr)
    if out is None:
        sys.stdout.write(text)
    else:
        write_atomic(out, text)
        print(f"{he.name} ({he.parent_frame} -> {he.child_frame}, {args.format}) written to {out}"
              + ("  [SIMULATED]" if he.simulated else ""), file=sys.stderr)
    return 0
