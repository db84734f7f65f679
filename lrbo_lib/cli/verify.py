"""``lrbo verify CAPTURES... --calibration result.json --object sphere:0.075|plane``.

Checks a calibration on captures of a known object from several robot poses (see
:mod:`lrbo_lib.verify`). Exit codes: 0 the spread is explained by the noise, 3 it is not
(CALIBRATION ERROR LIKELY), 2 bad input (one line on stderr, from :func:`lrbo_lib.cli.main`).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_parser", "cmd_verify"]

EXIT_OK, EXIT_FLAGGED = 0, 3


def _crop(text):
    if text is None:
        return None
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6:
        raise ValueError(f"--crop needs 6 numbers xmin,ymin,zmin,xmax,ymax,zmax (metres, "
                         f"camera frame), got {text!r}")
    return v[:3], v[3:]


def cmd_verify(args) -> int:
    from ..capture import load_captures
    from ..jsonio import json_dumps, json_safe
    from ..verify import (
        FLOOR_DEG,
        FLOOR_MM,
        calibration_robot,
        load_calibration,
        parse_object,
        verify_captures,
    )

    kind, radius = parse_object(args.object)
    crop = _crop(args.crop)
    mode, X, doc = load_calibration(args.calibration)
    captures = load_captures(args.captures)
    robots = sorted({c.robot for c in captures})
    cal_robot = calibration_robot(doc)
    if cal_robot is not None and robots != [cal_robot]:
        raise ValueError(f"the calibration {args.calibration} is for robot {cal_robot!r} but "
                         f"the captures are of {', '.join(robots)}")
    modes = sorted({c.mode for c in captures})
    if modes != [mode]:
        raise ValueError(f"the calibration {args.calibration} is {mode} but the captures are "
                         f"{', '.join(modes)}: verify captures of the same camera mounting")
    floor_mm = FLOOR_MM if args.floor_mm is None else args.floor_mm
    floor_deg = FLOOR_DEG if args.floor_deg is None else args.floor_deg
    if not (floor_mm > 0 and floor_deg > 0):
        raise ValueError("--floor-mm and --floor-deg must be > 0")
    res = verify_captures(captures, X, mode, kind, radius_m=radius, crop=crop,
                          floor_mm=floor_mm, floor_deg=floor_deg)
    sim = all(bool((c.meta or {}).get("simulated")) for c in captures)
    tag = "  [SIMULATED data]" if sim else ""
    print(f"lrbo verify: {len(captures)} capture(s) of a {args.object}, mode {mode}, robot "
          f"{', '.join(robots)}; object fixed in the {res.frame} frame{tag}")
    if not (doc.get("quality") or {}).get("ok", True):
        print("note: this calibration was flagged UNTRUSTED by lrbo calibrate")
    cols = [c for c in res.per_capture.columns if c != "source"]
    print(res.per_capture.set_index("source")[cols].round(3).to_string())
    print("spread: " + ", ".join(f"{k} {v:.3f}" for k, v in res.spread.items()))
    print("implied calibration error: " + ", ".join(
        f"{k} {v:.3f}" for k, v in res.implied.items() if isinstance(v, float)))
    if kind == "plane":
        print(f"  ({res.implied['note']})")
    for n in res.notes:
        print(f"note: {n}")
    print(("" if res.ok else "FLAGGED: ") + res.verdict)
    if args.json_out:
        out = Path(args.json_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        doc_out = {**res.to_dict(), "calibration": str(args.calibration),
                   "captures": [c.source for c in captures], "simulated": sim}
        out.write_text(json_dumps(json_safe(doc_out)))
        print(f"wrote {out}")
    return EXIT_OK if res.ok else EXIT_FLAGGED


def add_parser(sub) -> None:
    p = sub.add_parser("verify", help="check a calibration on captures of a known object "
                       "(a sphere or a box's top face) from several robot poses",
                       description="Fit the object in every capture, put it into the base "
                       "frame (eye-in-hand; the flange frame for eye-to-hand, the object "
                       "carried by the robot) with the calibration, and compare the spread "
                       "with what the camera noise explains. Exit 0: consistent; 3: the "
                       "spread exceeds the noise (calibration error likely); 2: bad input.")
    p.add_argument("captures", nargs="+", help="capture folders (cloud.ply + capture.json)")
    p.add_argument("--calibration", required=True, help="result JSON of 'lrbo calibrate'")
    p.add_argument("--object", required=True, help="sphere:RADIUS_M (e.g. sphere:0.075) or plane")
    p.add_argument("--crop", default=None, help="manual object crop in the camera frame, "
                   "metres: xmin,ymin,zmin,xmax,ymax,zmax (default: automatic extraction)")
    p.add_argument("--floor-mm", type=float, default=None,
                   help="per-capture systematic noise of a centre / plane height, mm (0.25)")
    p.add_argument("--floor-deg", type=float, default=None,
                   help="per-capture systematic noise of a plane normal, deg (0.2)")
    p.add_argument("--json", dest="json_out", default=None, help="write the report as JSON")
    p.set_defaults(func=cmd_verify)
