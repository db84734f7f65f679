"""Fault-injection benchmark (issue 11, "never confidently wrong"); all numbers SIMULATED.

For each mode and seed a clean capture is simulated, every applicable fault of
``lrbo_lib.evaluation.faults.FAULTS`` is built from it, and each case is written and read
back (``save_capture`` / ``load_capture``) and calibrated. Each case is

* refused: refused at construction, at load, or by ``calibrate_capture`` (CaptureError);
* flagged: calibrated with ``quality.ok`` False;
* corrected: ok and within 1 deg / 5 mm of the simulated ground truth (for "clean": right);
* WRONG-but-ok: ok and off by more than 1 deg or 5 mm — the outcome that must never happen;
* crashed: any other exception.

Prints a table per (fault, mode) and writes benchmarks/results/faults.json with one row
per capture (outcome, errors, the full quality report, timing), so that gate thresholds
can be fitted on it as a classifier.

Usage::

    python benchmarks/faults.py                      # both modes, seeds 2000-2009, all faults
    python benchmarks/faults.py --seeds 3 --faults mirrored,opengl_convention
    python benchmarks/faults.py --seeds 1 --seed0 2005      # one seed
    python benchmarks/faults.py --seeds 2000,2005 --modes eye-in-hand --jobs 2
    # another simulated cell: a sparser wide-angle camera, 1.5x the depth noise
    python benchmarks/faults.py --seeds 12 --seed0 3000 --camera 424x240@87x58 --noise-scale 1.5 \
        --out benchmarks/results/faults_cell_b.json
    # another simulated cell: the robot on a 0.3 m pedestal, no table around its base
    python benchmarks/faults.py --seeds 12 --seed0 8000 --mount pedestal --jobs 2 \
        --out benchmarks/results/faults_pedestal.json
    # the depth model held (a camera taken for perfect): the depth faults must be flagged
    python benchmarks/faults.py --seeds 20 --depth-scale fixed --faults depth_scale_1.03,\
depth_scale_0.97,depth_offset_+15mm,depth_offset_-15mm,depth_offset_+20mm,points_scale_1.03 \
        --out benchmarks/results/faults_depth_fixed.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from lrbo_lib.config import CalibrationConfig
from lrbo_lib.evaluation.faults import FAULTS, ROT_TOL_DEG, TRANS_TOL_MM, evaluate_case, fault_set
from lrbo_lib.evaluation.harness import add_depth_association_option
from lrbo_lib.jsonio import json_safe
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.arm_nuisance import kinematic_deltas, with_kinematic_deltas
from lrbo_lib.sim.cell import MOUNTS, CameraModel, NoiseModel

ROOT = Path(__file__).resolve().parents[1]
OUTCOMES = ("refused", "flagged", "corrected", "wrong", "crashed")


def run_unit(mode, seed, names, cell=None, config=None):
    """All cases of one (mode, seed): [row, ...] (in a worker process when --jobs > 1).
    ``cell``: {"noise": NoiseModel, "camera": CameraModel, "mount": str} of another
    simulated cell;
    ``config``: the CalibrationConfig every case is calibrated with (default: defaults)."""
    rows, t0 = [], time.perf_counter()
    cases = fault_set([mode], [seed], names, **(cell or {}))
    try:
        first = next(cases)
    except RuntimeError as exc:  # the simulator found no viewpoint that sees the base
        return [{"skipped": True, "mode": mode, "seed": seed, "message": str(exc)}]
    for case in itertools.chain([first], cases):
        t = time.perf_counter()
        row = evaluate_case(case, config)
        row["wall_s"] = time.perf_counter() - t
        if case.name == "clean" and case.capture is not None:
            row["base_distance_m"] = float(np.linalg.norm(case.capture.T_cam_base_gt()[:3, 3]))
            row["base_visible_fraction"] = case.capture.meta.get("base_visible_fraction")
        rows.append(row)
    for row in rows:  # the true base distance (a faulty tcp_pose makes T_cam_base_gt wrong)
        row.setdefault("base_distance_m", rows[0].get("base_distance_m"))
        row.setdefault("base_visible_fraction", rows[0].get("base_visible_fraction"))
    rows[0]["unit_wall_s"] = time.perf_counter() - t0
    return rows


def _seeds(text, seed0):
    """``"10"``: seeds seed0..seed0+9; ``"2000,2003-2005"``: that list (a comma or a range)."""
    if "," not in text and "-" not in text:
        return list(range(seed0, seed0 + int(text)))
    out = []
    for part in filter(None, text.split(",")):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def cell_options(camera: str = "default", noise_scale: float = 1.0, mount: str = "table",
                 links: float = 0.0, cable: bool = False):
    """The simulator options of a cell (``--camera``, ``--noise-scale``, ``--mount``,
    ``--links``, ``--cable``, as stored in a results file's ``cell``): {"noise", "camera",
    "mount", "robot", "cable"}. ``links`` > 0: one real arm whose links sit off nominal by
    ``links`` x ``UR_DELTA_SIGMAS`` (one seeded draw for the whole cell, as one arm's
    factory calibration; ``tcp_pose`` stays the nominal kinematics of the joints)."""
    if links < 0:
        raise ValueError(f"--links must be >= 0, got {links}")
    robot = "ur5e"
    if links > 0:
        base = get_robot("ur5e")
        robot = with_kinematic_deltas(base, kinematic_deltas(
            base, np.random.default_rng(0xD17A), scale=links))
    return {"noise": NoiseModel().scaled(noise_scale) if noise_scale != 1.0 else None,
            "camera": camera_from_spec(camera), "mount": mount, "robot": robot,
            "cable": bool(cable)}


def camera_from_spec(text):
    """``"640x480@74x50"`` (pixels, field of view in degrees) -> CameraModel; "default"."""
    if text == "default":
        return None
    m = re.fullmatch(r"(\d+)x(\d+)@([\d.]+)x([\d.]+)", text)
    if not m:
        raise ValueError(f"--camera must be WIDTHxHEIGHT@HFOVxVFOV (pixels, degrees), e.g. "
                         f"424x240@87x58; got {text!r}")
    w, h, hf, vf = m.groups()
    return CameraModel(width=int(w), height=int(h), hfov_deg=float(hf), vfov_deg=float(vf))


def _num(v, w, p):
    return f"{'-':>{w}s}" if v is None else f"{v:{w}.{p}f}"


def summarise(rows):
    """{(fault, mode): counts per outcome, N, median errors over calibrated cases}."""
    groups = defaultdict(list)
    for r in rows:
        groups[(r["fault"], r["mode"])].append(r)
    order = ["clean", *FAULTS]
    out = {}
    for key in sorted(groups, key=lambda k: (order.index(k[0]), k[1])):
        g = groups[key]
        rot = np.array([np.nan if r["rotation_deg"] is None else r["rotation_deg"] for r in g])
        tr = np.array([np.nan if r["translation_mm"] is None else r["translation_mm"]
                       for r in g])
        s = {"n": len(g), **{o: sum(r["outcome"] == o for r in g) for o in OUTCOMES}}
        s["median_rotation_deg"] = float(np.nanmedian(rot)) if np.isfinite(rot).any() else None
        s["median_translation_mm"] = float(np.nanmedian(tr)) if np.isfinite(tr).any() else None
        s["wrong_seeds"] = [r["seed"] for r in g if r["outcome"] == "wrong"]
        out[key] = s
    return out


def print_table(summary):
    print(f"\nFault injection, SIMULATED UR5e cell (corrected / right = quality ok and within "
          f"{ROT_TOL_DEG:g} deg / {TRANS_TOL_MM:g} mm of the simulated ground truth)\n")
    hdr = (f"{'fault':24s} {'mode':12s} {'N':>3s} {'refused':>7s} {'flagged':>7s} "
           f"{'correct':>7s} {'WRONG-ok':>8s} {'crashed':>7s} {'med rot°':>9s} {'med mm':>9s}")
    print(hdr)
    print("-" * len(hdr))
    for (fault, mode), s in summary.items():
        print(f"{fault:24s} {mode:12s} {s['n']:3d} {s['refused']:7d} {s['flagged']:7d} "
              f"{s['corrected']:7d} {s['wrong']:8d} {s['crashed']:7d} "
              f"{_num(s['median_rotation_deg'], 9, 3)} {_num(s['median_translation_mm'], 9, 2)}")
    total = sum(s["wrong"] for s in summary.values())
    print(f"\n(SIMULATED; median errors over every calibrated case, ok or not; WRONG-ok = "
          f"reported ok but wrong: {total} in all)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="10",
                    help="a count N (seeds seed0..seed0+N-1) or a list/range: 2000,2003-2005")
    ap.add_argument("--seed0", type=int, default=2000)
    ap.add_argument("--modes", default="eye-in-hand,eye-to-hand")
    ap.add_argument("--faults", default="all", help=f"comma list of {list(FAULTS)} or 'all'")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (one per mode+seed)")
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="another simulated cell: the random depth noise times this")
    ap.add_argument("--camera", default="default",
                    help="another simulated cell's camera, WIDTHxHEIGHT@HFOVxVFOV (pixels, "
                         "degrees), e.g. 424x240@87x58; default 640x480@74x50")
    ap.add_argument("--mount", default="table", choices=MOUNTS,
                    help="another simulated cell: what the robot stands on (pedestal: a "
                         "0.3 m column, no table around the base)")
    ap.add_argument("--links", type=float, default=0.0,
                    help="another simulated cell: a real arm whose links sit off nominal by "
                         "this many times a UR's factory-calibration spread (0: nominal)")
    ap.add_argument("--cable", action="store_true",
                    help="another simulated cell: a tool cable along the upper arm and forearm")
    ap.add_argument("--depth-scale", default="auto",
                    help="calibrate every case with this depth model held: fixed, or S (a "
                         "camera taken for perfect, or a stale scale); default auto")
    add_depth_association_option(ap)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "faults.json"))
    args = ap.parse_args(argv)
    try:
        held = args.depth_scale if args.depth_scale in ("auto", "fixed") else \
            float(args.depth_scale)
    except ValueError:
        ap.error(f"--depth-scale must be auto, fixed or a number, got {args.depth_scale!r}")
    config = CalibrationConfig().replace(depth_scale=held,
                                         depth_association=args.depth_association)
    if not args.noise_scale > 0:
        ap.error("--noise-scale must be > 0")
    try:
        cell = cell_options(args.camera, args.noise_scale, args.mount, args.links, args.cable)
    except ValueError as exc:
        ap.error(str(exc))
    from tqdm import tqdm

    names = list(FAULTS) if args.faults == "all" else args.faults.split(",")
    unknown = [n for n in names if n not in FAULTS]
    if unknown:
        ap.error(f"unknown fault(s) {unknown}; known: {list(FAULTS)}")
    units = [(m, s) for m in args.modes.split(",") for s in _seeds(args.seeds, args.seed0)]
    t0, rows = time.perf_counter(), []
    bar = tqdm(total=len(units), desc="mode x seed", unit="capture set", file=sys.stderr)
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            futs = [ex.submit(run_unit, m, s, names, cell, config) for m, s in units]
            for fut in as_completed(futs):
                rows += fut.result()
                bar.update()
    else:
        for m, s in units:
            rows += run_unit(m, s, names, cell, config)
            bar.update()
    bar.close()
    wall = time.perf_counter() - t0
    skipped = [r for r in rows if r.get("skipped")]
    rows = [r for r in rows if not r.get("skipped")]
    for r in skipped:
        print(f"skipped {r['mode']} seed {r['seed']}: {r['message']}", file=sys.stderr)
    rows.sort(key=lambda r: (r["mode"], r["seed"], (["clean", *FAULTS]).index(r["fault"])))
    summary = summarise(rows)
    print_table(summary)
    if (args.noise_scale != 1.0 or args.camera != "default" or args.mount != "table"
            or args.links or args.cable):
        print(f"(another SIMULATED cell: camera {args.camera}, depth noise x{args.noise_scale:g}, "
              f"robot on a {args.mount}, links off nominal x{args.links:g}, "
              f"{'a' if args.cable else 'no'} tool cable)")
    if held != "auto":
        print(f"(every case calibrated with --depth-scale {held}: the depth model held)")
    if skipped:
        print(f"({len(skipped)} mode x seed skipped: the simulator found no view of the base)")
    print(f"\n{len(rows)} cases in {wall:.0f} s wall ({args.jobs} job(s)); median calibration "
          f"{np.median([r['timing_s']['total'] for r in rows if (r['timing_s'] or {}).get('total')]):.2f} s")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
           "cell": {"noise_scale": args.noise_scale, "camera": args.camera,
                    "mount": args.mount, "links": args.links, "cable": args.cable},
           "depth_scale": held,
           "wall_s": wall, "tolerance": {"rotation_deg": ROT_TOL_DEG, "translation_mm":
                                         TRANS_TOL_MM},
           "summary": [{"fault": f, "mode": m, **s} for (f, m), s in summary.items()],
           "skipped": skipped, "rows": rows}
    out.write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
