"""Command-line interface: ``lrbo simulate | calibrate | demo | info | dataset | train``.

The dataset and training commands live in :mod:`lrbo_lib.cli.training`.

Exit codes
----------
0  success (for ``calibrate`` and ``demo``: every result passed its quality checks)
1  unexpected internal error (one line on stderr; ``LRBO_DEBUG=1`` shows the traceback)
2  bad input: unreadable or invalid capture, unknown robot, bad option, ...
3  the calibration ran but its quality checks failed: the result is UNTRUSTED

Errors are reported as exactly one line ``lrbo: error: <message>`` on stderr, never as a
traceback. Everything produced by ``simulate`` and ``demo`` is simulated and labelled so.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from importlib import import_module
from pathlib import Path

import numpy as np

__all__ = ["main", "build_parser", "json_safe", "json_dumps"]

from ..jsonio import json_dumps, json_safe  # noqa: E402  (re-exported)
from .options import config_from_args as _config  # noqa: E402

EXIT_OK, EXIT_INTERNAL, EXIT_BAD_INPUT, EXIT_UNTRUSTED = 0, 1, 2, 3
MODES = ("eye-in-hand", "eye-to-hand")
UNITS = ("m", "mm")


class _UsageError(Exception):
    """Raised instead of argparse's SystemExit(2) so that main() returns 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump (see --help for usage)
        raise _UsageError(f"{message} (see '{self.prog} --help')")


# ------------------------------------------------------------------ helpers
def _err(message) -> None:
    text = " ".join(str(message).split())  # exactly one line
    print(f"lrbo: error: {text}", file=sys.stderr)


def _fmt(v, nd=4) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "n/a" if not math.isfinite(f) else f"{f:.{nd}f}"


def _is_simulated(captures) -> bool:
    return bool(captures) and all(bool((c.meta or {}).get("simulated")) for c in captures)


def _progress(iterable, total, desc, enabled):
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="capture", file=sys.stderr,
                disable=not enabled, leave=False)


# ---------------------------------------------------------------- simulate
def cmd_simulate(args) -> int:
    from ..evaluation.harness import simulate_capture_folders

    bar = args.count > 1

    def progress(it, total, desc):
        return _progress(it, total, desc, bar)

    written = simulate_capture_folders(args.robot, args.mode, args.out, args.seed, args.count,
                                       args.units, args.noise_scale, progress=progress)
    for i, (folder, n) in enumerate(written):
        print(f"wrote {folder}  robot {args.robot}  mode {args.mode}  {n} points "
              f"(units {args.units}, seed {args.seed + i})  [SIMULATED]")
    print(f"{len(written)} simulated capture(s) written to {args.out} "
          "(simulated cell; ground truth in capture.json is simulated)")
    return EXIT_OK


# --------------------------------------------------------------- calibrate
def _run_calibration(folders, config):
    from ..calibration import calibrate
    from ..capture import load_captures
    from ..evaluation.harness import check_same_rig

    captures = load_captures(folders)
    check_same_rig(captures)
    result = calibrate(captures, config, progress=len(captures) > 1)
    return captures, result


def _result_document(captures, result) -> dict:
    from .. import __version__

    doc = result.to_dict()
    sim = _is_simulated(captures)
    if isinstance(doc.get("error_vs_ground_truth"), dict):
        doc["error_vs_ground_truth"]["simulated"] = sim
    doc.setdefault("captures", [c.source for c in captures])
    doc.setdefault("simulated", sim)
    doc.setdefault("lrbo_version", __version__)
    return json_safe(doc)


_QUALITY_KEYS = (("fitness", "fitness", 4), ("overlap", "overlap", 4),
                 ("inlier_rmse_mm", "inlier RMSE mm", 3), ("n_roi_points", "ROI points", 0),
                 ("yaw_margin", "yaw margin", 3), ("detection_score", "detection score", 0),
                 ("n_candidates", "base candidates", 0), ("n_used", "captures used", 0),
                 ("n_captures", "captures", 0), ("spread_rotation_deg", "spread deg", 4),
                 ("spread_translation_mm", "spread mm", 3))


def _print_summary(captures, result, method) -> None:
    from scipy.spatial.transform import Rotation

    sim = _is_simulated(captures)
    robots = sorted({c.robot for c in captures})
    print(f"lrbo calibrate: {len(captures)} capture(s), mode {result.mode}, robot "
          f"{', '.join(robots)}, method {method}" + ("  [SIMULATED data]" if sim else ""))
    for c in captures:
        tag = "  [simulated]" if (c.meta or {}).get("simulated") else ""
        print(f"  {c.source}: {len(c.points_cam)} points{tag}")
    X = np.asarray(result.X, dtype=float)
    what = ("camera pose in the flange frame" if result.mode == "eye-in-hand"
            else "camera pose in the base frame")
    if np.all(np.isfinite(X)):
        print(f"X = {result.x_name} ({what}; metres):")
        for row in X:
            print("  [" + "  ".join(f"{v: .5f}" for v in row) + "]")
        t_mm = 1000.0 * X[:3, 3]
        rv = Rotation.from_matrix(X[:3, :3]).as_rotvec(degrees=True)
        print(f"translation: [{t_mm[0]:.2f}, {t_mm[1]:.2f}, {t_mm[2]:.2f}] mm  "
              f"(|t| = {np.linalg.norm(t_mm):.2f} mm)")
        print(f"rotation vector: [{rv[0]:.4f}, {rv[1]:.4f}, {rv[2]:.4f}] deg  "
              f"(angle {np.linalg.norm(rv):.4f} deg)")
    else:
        print(f"X = {result.x_name}: not available (no alignment was found)")
    q = result.quality
    print(f"quality: {'OK' if result.ok else 'NOT OK'}"
          + (f" ({q.get('reason')})" if q.get("reason") else ""))
    nums = [f"{label} {_fmt(q[k], nd)}" for k, label, nd in _QUALITY_KEYS if k in q]
    if nums:
        print("  " + ", ".join(nums))
    pe, pk = q.get("predicted_error"), q.get("predicted_error_kinematic")
    if pe:
        line = (f"  predicted error of X (1 sigma): {_fmt(pe['rotation_deg'], 3)} deg / "
                f"{_fmt(pe['translation_mm'], 2)} mm")
        if pk:
            kin = f"{_fmt(pk['rotation_deg'], 3)} deg / {_fmt(pk['translation_mm'], 2)} mm"
            gated = q.get("kinematic_in_gate")
            line += (f", of which the links' placement against the nominal model {kin}" if gated
                     else f"; on a real arm the links' placement against the nominal model would "
                     f"add {kin} (not in the gate: this simulated arm's links are nominal)")
        print(line)
    if q.get("theta1_checked_to_deg") is not None:
        print(f"  θ1 in joints_rad checked against the cloud to {q['theta1_checked_to_deg']:.2f} "
              f"deg: an error under that would move the camera by up to "
              f"{q['theta1_unseen_move_mm']:.1f} mm unseen (finer than that, X relies on joints_rad)")
    if "theta3_checked_to_deg" in q:  # the forearm in the fit: X follows θ3 by mm per degree
        t3 = q["theta3_checked_to_deg"]
        print(("  θ3 not read from the cloud (the elbow's housing alone in view)" if t3 is None
               else f"  θ3 in joints_rad checked against the cloud to {t3:.2f} deg") + ": X "
              f"follows a θ3 error by {_fmt(q.get('elbow_move_mm_per_deg'), 1)} mm per deg")
    if "depth_scale" in q:
        print(f"  depth model z' = s z + o: s = {_fmt(q['depth_scale'], 4)} +- "
              f"{_fmt(q['depth_scale_sigma'], 4)}, o = {_fmt(q['depth_offset_mm'], 1)} +- "
              f"{_fmt(q['depth_offset_sigma_mm'], 1)} mm (1 sigma); correction "
              f"{q.get('depth_correction', '')}")
    elif q.get("depth_correction"):
        print(f"  depth model: {q['depth_correction']}")
    if q.get("depth_check"):
        print(f"  depth model held, checked against the base: {q['depth_check']}")
    if q.get("lateral_scale") is not None:
        print(f"  lateral scale (focal lengths) against the base: {q['lateral_scale']:.4f} +- "
              f"{_fmt(q.get('lateral_scale_sigma'), 4)} (1 sigma; 1 = the intrinsics fit the cloud; "
              f"checked to +-{_fmt(q.get('focal_checked_to_pct'), 2)}%)")
    if q.get("lateral_scale_xy") is not None:
        (kx, ky), (sx, sy) = q["lateral_scale_xy"], q.get("lateral_scale_xy_sigma") or (None,) * 2
        print(f"  ... along the image's x (fx) / y (fy): {kx:.4f} +- {_fmt(sx, 4)} / {ky:.4f} +- "
              f"{_fmt(sy, 4)} (fx against fy checked to "
              f"+-{_fmt(q.get('focal_aspect_checked_to_pct'), 2)}%)")
    if q.get("principal_shift_deg") is not None:
        (ax, ay), (sx, sy) = q["principal_shift_deg"], q["principal_shift_sigma_deg"]
        lx, ly = q.get("principal_checked_to_deg") or (None, None)
        print(f"  principal point: rays turned {ax:+.2f} +- {sx:.2f} / {ay:+.2f} +- {sy:.2f} deg "
              f"along x / y (checked to +-{_fmt(lx, 2)} / +-{_fmt(ly, 2)} deg)")
    if q.get("detector_note"):
        print(f"  detection: {q['detector_note']}")
    for pc in result.extra.get("per_capture", []):
        err = pc.get("error") or {}
        e = (f", error {_fmt(err.get('rotation_deg'))} deg / "
             f"{_fmt(err.get('translation_mm'), 2)} mm" if err else "")
        print(f"  - {pc.get('source')}: {'ok' if pc.get('ok') else 'NOT ok'}"
              + (f" ({pc['reason']})" if pc.get("reason") else "") + e)
    if result.timing_s:
        print("timing: " + ", ".join(f"{k} {float(v):.2f} s" for k, v in result.timing_s.items()))
    if result.error:
        label = "(simulated ground truth)" if sim else "(ground truth from capture.json)"
        print(f"error vs ground truth {label}: rotation "
              f"{_fmt(result.error.get('rotation_deg'))} deg, translation "
              f"{_fmt(result.error.get('translation_mm'), 3)} mm")


def cmd_calibrate(args) -> int:
    from .outfile import check_out, write_atomic

    inputs = [*args.captures, *([args.config] if args.config else [])]
    out = check_out(args.out, inputs) if args.out else None  # before any work
    cfg = _config(args)
    captures, result = _run_calibration(args.captures, cfg)
    _print_summary(captures, result, cfg.method)
    if out is not None:
        write_atomic(out, json_dumps(_result_document(captures, result)) + "\n")
        print(f"result written to {out}")
    if not result.ok:
        print(f"UNTRUSTED: {result.quality.get('reason') or 'quality checks failed'}")
        return EXIT_UNTRUSTED
    return EXIT_OK


# -------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    """Simulate ``count`` captures per mode, save them, reload and calibrate each one.

    Every simulated seed is a different cell (its own camera mounting): each capture is
    calibrated alone, and the table summarises them (median / max error). Exit 0 when each
    mode has a trusted result and none is beyond DEMO_TOL_DEG / DEMO_TOL_MM; 3 otherwise.
    """
    from ..evaluation.harness import DEMO_TOL_DEG, DEMO_TOL_MM, demo_rows

    if args.count < 1:
        raise ValueError(f"--count must be at least 1, got {args.count}")
    print(f"lrbo demo: SIMULATED UR5e cell, {args.count} capture(s) per mode, seeds "
          f"{args.seed}..{args.seed + args.count - 1}; each capture is calibrated on its own")

    def progress(it, total, desc):
        return _progress(it, total, desc, True)

    with tempfile.TemporaryDirectory(prefix="lrbo-demo-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        rows, notes = demo_rows(root, args.seed, args.count, progress=progress)

    def stat(v, nd):
        return "n/a" if not v else f"{_fmt(np.median(v), nd)} / {_fmt(np.max(v), nd)}"

    head = (f"{'mode':<12} {'captures':>8} {'trusted':>8} {'wrong':>6} "
            f"{'rot_err_deg med/max':>20} {'trans_err_mm med/max':>21} "
            f"{'calib_s/capture':>16} {'sim_s/capture':>14}")
    print("SIMULATED results (errors of trusted results against the simulated ground truth):")
    print(head)
    print("-" * len(head))
    for mode, n, n_ok, n_wrong, rot, tr, tc, ts in rows:
        print(f"{mode:<12} {n:>8} {f'{n_ok}/{n}':>8} {n_wrong:>6} {stat(rot, 3):>20} "
              f"{stat(tr, 2):>21} {tc:>16.2f} {ts:>14.2f}")
    for line in notes:
        print(line)
    if args.out:
        print(f"simulated captures kept in {args.out}")
    # like a combined calibration, a mode is ok when it yields a trusted result and no
    # trusted result is wrong; captures the quality checks reject are reported above
    ok = all(n_ok >= 1 and n_wrong == 0 for _, n, n_ok, n_wrong, *_ in rows)
    n_all, n_trusted = sum(r[1] for r in rows), sum(r[2] for r in rows)
    print(f"demo: {'OK' if ok else 'NOT OK'} ({n_trusted} of {n_all} simulated captures "
          f"trusted; {sum(r[3] for r in rows)} trusted result(s) off by more than "
          f"{DEMO_TOL_DEG} deg / {DEMO_TOL_MM} mm)")
    return EXIT_OK if ok else EXIT_UNTRUSTED


# -------------------------------------------------------------------- info
def _version(module_name):
    import importlib

    try:
        mod = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - report any import failure as a line
        return f"not importable ({type(exc).__name__}: {' '.join(str(exc).split())[:80]})"
    return str(getattr(mod, "__version__", "unknown version"))


def cmd_info(args) -> int:
    from .. import __version__
    from ..robots import available_robots, get_robot

    print(f"lrbo {__version__}  (python {sys.version.split()[0]}, {sys.platform})")
    for name in ("numpy", "scipy", "open3d", "torch", "pyvista", "vtk"):
        print(f"  {name:<8} {_version(name)}")
    print("known robots:")
    for name in available_robots():
        try:
            meshes = get_robot(name).has_meshes
        except Exception:  # noqa: BLE001
            meshes = False
        print(f"  {name:<8} DH kinematics" + (", meshes (can be simulated)" if meshes else ""))
    return EXIT_OK


# ------------------------------------------------------------------ parser
# Further commands, one module each in this package; each defines add_parser(sub), which
# adds its sub-parser and sets func. One line per module.
_COMMAND_MODULES: tuple[str, ...] = (
    "verify",
    "capture_cmd",
    "export_cmd",
)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__
    from .training import cmd_dataset, cmd_dataset_detection, cmd_train, cmd_train_detection

    p = _Parser(prog="lrbo", description="Marker-less hand-eye calibration from one point "
                "cloud of the robot base (simulated cell included).",
                epilog="exit codes: 0 ok, 1 internal error, 2 bad input, 3 calibration ran "
                       "but the result is UNTRUSTED (quality checks failed). "
                       "Set LRBO_DEBUG=1 to see tracebacks of internal errors.")
    p.add_argument("--version", action="version", version=f"lrbo {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser("simulate", help="write simulated capture folders (cloud.ply + "
                       "capture.json + labels.npy)")
    s.add_argument("--robot", default="ur5e", help="robot name (default ur5e)")
    s.add_argument("--mode", choices=MODES, default="eye-to-hand",
                   help="camera mounting (default eye-to-hand)")
    s.add_argument("--out", required=True, metavar="DIR",
                   help="output folder; captures go to DIR/capture_000, ...")
    s.add_argument("--seed", type=int, default=0, help="seed of the first capture (default 0)")
    s.add_argument("--count", type=int, default=1, help="number of captures (default 1)")
    s.add_argument("--units", choices=UNITS, default="m", help="units of cloud.ply (default m)")
    s.add_argument("--noise-scale", type=float, default=1.0, metavar="F",
                   help="multiply the random depth noise by F (default 1)")
    s.set_defaults(func=cmd_simulate)

    c = sub.add_parser("calibrate", help="calibrate from capture folders")
    c.add_argument("captures", nargs="+", metavar="CAPTURE_DIR",
                   help="capture folder(s), all of the same mode")
    c.add_argument("--out", metavar="result.json",
                   help="write the result as JSON (checked before the work starts, written "
                        "atomically; never an input file or inside a capture folder)")
    from ..config import DETECTORS, DEVICES, METHODS

    c.add_argument("--config", metavar="FILE.yaml",
                   help="configuration (YAML/JSON with detection / registration / gates "
                        "sections, or an earlier result.json); the options below override it")
    c.add_argument("--method", choices=METHODS, default=None,
                   help="registration method (default yaw-search)")
    c.add_argument("--detector", choices=DETECTORS, default=None,
                   help="base detector (default learned; geometric for a robot without "
                        "learned detection weights)")
    c.add_argument("--device", choices=DEVICES, default=None,
                   help="where the networks run (default cpu: NumPy, no torch import; "
                        "cuda/auto need torch)")
    c.add_argument("--depth-scale", default=None, metavar="auto|fixed|S[,OFFSET_MM]|result.json",
                   help="the camera's depth model z' = S z + offset (default auto: estimated "
                        "against the base and corrected when significant; fixed: a perfect "
                        "camera; a number, or a trusted earlier result.json's estimate from the "
                        "SAME camera, is applied as known; fixed and known models are still "
                        "checked against the base, and flagged when it disagrees)")
    c.set_defaults(func=cmd_calibrate)

    d = sub.add_parser("demo", help="simulate and calibrate both modes (SIMULATED)")
    # seed 2: the fixed camera stands 0.76 m from the base. Seed 0's (the default before
    # 2026-12-22) stands 1.07 m away, where the predicted error of its views is about 3 mm
    # and the gate flags them (README, Low-frequency depth error)
    d.add_argument("--seed", type=int, default=2, help="first seed (default 2)")
    d.add_argument("--count", type=int, default=3, help="captures per mode (default 3)")
    d.add_argument("--out", metavar="DIR", help="keep the simulated captures here "
                   "(default: a temporary folder, deleted afterwards)")
    d.set_defaults(func=cmd_demo)

    ds = sub.add_parser("dataset", help="generate training/evaluation datasets (SIMULATED)")
    dsub = ds.add_subparsers(dest="kind", metavar="KIND", parser_class=_Parser, required=True)
    r = dsub.add_parser("registration", help="partial base scans + model pairs (paper's "
                        "procedure: viewpoints, hidden-surface removal, x10 augmentation)")
    r.add_argument("--robots", default="ur5e", help="comma-separated robots (default ur5e)")
    r.add_argument("--out", required=True, metavar="DIR", help="output folder")
    r.add_argument("--viewpoints", type=int, default=90, help="viewpoints per robot (default "
                   "90: elevations 10-80 deg x azimuth every 20 deg)")
    r.add_argument("--augment", type=int, default=10,
                   help="random rigid transforms per scan (default 10)")
    r.add_argument("--hsr", choices=("zbuffer", "katz", "both"), default="zbuffer",
                   help="hidden-surface removal (default zbuffer ray casting)")
    r.add_argument("--distance", type=float, nargs="+", default=[0.5], metavar="M",
                   help="camera distance(s) to the base, metres (default 0.5, the paper's); "
                        "several values scan every viewpoint from each")
    r.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    r.set_defaults(func=cmd_dataset)
    dd = dsub.add_parser("detection", help="full-frame scenes with the robot-base box label "
                         "(eye-in-hand and eye-to-hand, distractors, robot-free scenes)")
    dd.add_argument("--out", required=True, metavar="DIR", help="output folder")
    dd.add_argument("--scenes", type=int, default=1170, help="scenes (default 1170, the "
                    "paper's count; 60/40 train/test)")
    dd.add_argument("--robot", default="ur5e")
    dd.add_argument("--kinds", default="cell,distractors,paper6,empty",
                    help="scene kinds to draw from (default all four)")
    dd.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    dd.add_argument("--workers", type=int, default=1, help="render in this many processes "
                    "(default 1; the scenes do not depend on it)")
    dd.add_argument("--kitti", metavar="DIR", help="also export the labels in KITTI's layout here")
    dd.add_argument("--kitti-only", action="store_true",
                    help="only export an existing --out dataset to --kitti")
    dd.set_defaults(func=cmd_dataset_detection)

    tr = sub.add_parser("train", help="train a learned model on a generated dataset")
    tsub = tr.add_subparsers(dest="kind", metavar="KIND", parser_class=_Parser, required=True)
    t = tsub.add_parser("registration", help="the learned base registration (CPU)")
    t.add_argument("--data", required=True, metavar="DIR", help="'lrbo dataset registration' output")
    t.add_argument("--robot", default="ur5e")
    t.add_argument("--epochs", type=int, default=20)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--max-pairs", type=int, default=0, help="use at most N training pairs")
    t.add_argument("--time-budget-min", type=float, default=0,
                   help="stop after the epoch that passes this many minutes (0: none)")
    t.add_argument("--out", metavar="FILE", help="weights file (default "
                   "data/models/registration_ur5e.pt)")
    t.add_argument("--figures", default="figures", metavar="DIR",
                   help="where the training log and curve go (default figures)")
    t.set_defaults(func=cmd_train)
    td = tsub.add_parser("detection", help="the learned base detector (CPU)")
    td.add_argument("--data", required=True, metavar="DIR", help="'lrbo dataset detection' output")
    td.add_argument("--epochs", type=int, default=30)
    td.add_argument("--seed", type=int, default=0)
    td.add_argument("--max-scenes", type=int, default=0, help="use at most N training scenes")
    td.add_argument("--stage", choices=("all", "segmentation", "score"), default="all",
                    help="train the segmentation network, then the proposal scoring head "
                         "(default all); 'score' retrains only the head on existing weights")
    td.add_argument("--time-budget-min", type=float, default=0,
                    help="segmentation: after the first epoch, shorten the learning-rate "
                         "schedule to the epochs that fit this many minutes (0: none)")
    td.add_argument("--out", metavar="FILE", help="weights file (default "
                    "data/models/detection_ur5e.pt)")
    td.add_argument("--figures", default="figures", metavar="DIR",
                    help="where the training log and curve go (default figures)")
    td.set_defaults(func=cmd_train_detection)

    i = sub.add_parser("info", help="library versions and known robots")
    i.set_defaults(func=cmd_info)
    for name in _COMMAND_MODULES:
        import_module(f".{name}", __package__).add_parser(sub)
    p.command_names = sorted(sub.choices)
    return p


def main(argv=None) -> int:
    """Run the CLI; returns the exit code (see the module docstring)."""
    from ..capture import CaptureError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _UsageError as exc:
        _err(exc)
        return EXIT_BAD_INPUT
    except SystemExit as exc:  # --help / --version
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    if getattr(args, "func", None) is None:
        _err("a command is required: " + ", ".join(parser.command_names) + " "
             "(see 'lrbo --help')")
        return EXIT_BAD_INPUT
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except (CaptureError, ValueError, FileNotFoundError, json.JSONDecodeError) as exc:
        if os.environ.get("LRBO_DEBUG") == "1":
            raise
        _err(exc)
        return EXIT_BAD_INPUT
    except OSError as exc:  # permission denied, is a directory, disk full, ...
        if os.environ.get("LRBO_DEBUG") == "1":
            raise
        _err(exc)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - one line, never a traceback
        if os.environ.get("LRBO_DEBUG") == "1":
            raise
        _err(f"unexpected {type(exc).__name__}: {exc} (set LRBO_DEBUG=1 for the traceback)")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
