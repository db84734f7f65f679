"""The principal point a little off, both modes (SIMULATED): how often the answer is wrong
and reported ok without the principal-point check (``fit_principal_point: false``, the
default before stop 40) and with it (the default: the shift fitted and gated by
``gates.max_principal_shift_deg``), and how well the shift is read, on the same captures.

A cloud deprojected with cx, cy off by (du, dv) pixels (``wrong_principal_point``:
``x' = x + (du / fx) z``, ``y' = y + (dv / fy) z``, the depths right) has every ray turned
by about atan(du / fx): at one range that is a rotation of the camera, and the pose absorbs
most of it, moving X by millimetres. The depths tell the two apart: a rotation would also
change them. Each case is calibrated twice: without the check and with the default
configuration (each one's outcome: flagged, right and ok, wrong and ok; and the default's
reading of the shift, converted to pixels with the simulated camera's fx, fy). The gate
flags |shift| > max(floor, k sigma) on either axis (k = ``principal_shift_sigmas``, 3 since
stop 41); the table also counts what it would flag at a few other floors, on the faulted
and on the clean captures (from the 1-sigma stored: where the smooth field's share was not
needed, the sandwich's, so those counts can only be high).

Usage::

    python benchmarks/principal_point.py                 # seeds 2000-2011, default cell
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lrbo_lib.calibration import calibrate_capture
from lrbo_lib.config import CalibrationConfig, GateConfig
from lrbo_lib.evaluation.faults import ROT_TOL_DEG, TRANS_TOL_MM, wrong_principal_point
from lrbo_lib.sim.cell import CameraModel, simulate_capture

ROOT = Path(__file__).resolve().parents[1]
MODES = ("eye-in-hand", "eye-to-hand")
FLOORS_DEG = (0.25, 0.5, 0.75)
SIGMAS = GateConfig().principal_shift_sigmas


def _outcome(res) -> str:
    e = res.error or {}
    if not res.ok:
        return "flagged"
    right = e.get("rotation_deg", np.inf) < ROT_TOL_DEG and e.get("translation_mm", np.inf) < TRANS_TOL_MM
    return "right and ok" if right else "WRONG and ok"


def run(seeds, offsets) -> list[dict]:
    cam = CameraModel()
    before = CalibrationConfig().replace(fit_principal_point=False)
    rows = []
    units = [(m, s) for m in MODES for s in seeds]
    for mode, seed in tqdm(units, desc="principal point, mode x seed", unit="capture set"):
        try:
            sim = simulate_capture("ur5e", mode, seed)
        except RuntimeError:  # no view of the base
            continue
        for du, dv in offsets:
            cap = wrong_principal_point(sim, shift_x=du / cam.fx, shift_y=dv / cam.fy)
            old = calibrate_capture(cap, before)
            res = calibrate_capture(cap)
            q, e = res.quality, res.error or {}
            rows.append({"mode": mode, "seed": seed, "du_px": du, "dv_px": dv,
                         "outcome_before": _outcome(old), "outcome": _outcome(res),
                         "reason": q.get("reason", ""),
                         "rotation_deg": e.get("rotation_deg"),
                         "translation_mm": e.get("translation_mm"),
                         "shift_deg": q.get("principal_shift_deg"),
                         "shift_sigma_deg": q.get("principal_shift_sigma_deg"),
                         "shift_px": None if q.get("principal_shift_deg") is None else [
                             float(np.tan(np.radians(v)) * f) for v, f in
                             zip(q["principal_shift_deg"], (cam.fx, cam.fy))]})
    return rows


def _would_flag(row, floor_deg) -> bool:
    if row["shift_deg"] is None:
        return False
    return any(abs(v) > max(floor_deg, SIGMAS * s)
               for v, s in zip(row["shift_deg"], row["shift_sigma_deg"]))


def table(rows, offsets) -> str:
    cam = CameraModel()
    head = (f"Principal point off, SIMULATED UR5e cell (camera fx {cam.fx:.0f}, fy {cam.fy:.0f} px); "
            "outcome without / with the principal-point check, and the shift it read")
    out = [head, "", "mode          du,dv px   N  flagged    right-ok   WRONG-ok   X mm (median)  "
           "read px, median [x, y]  |z| median  " + "  ".join(
               f"would flag @{f:g}deg" for f in FLOORS_DEG)]
    for mode in MODES:
        for du, dv in offsets:
            rs = [r for r in rows if r["mode"] == mode and (r["du_px"], r["dv_px"]) == (du, dv)]
            if not rs:
                continue
            n = len(rs)
            cnt = {k: f"{sum(r['outcome_before'] == k for r in rs):>2d} / "
                      f"{sum(r['outcome'] == k for r in rs):<2d}"
                   for k in ("flagged", "right and ok", "WRONG and ok")}
            mm = np.nanmedian([r["translation_mm"] if r["translation_mm"] is not None else np.nan
                               for r in rs])
            read = [r for r in rs if r["shift_px"] is not None]
            px = np.median([r["shift_px"] for r in read], axis=0) if read else (np.nan, np.nan)
            z = np.median([max(abs(v) / s if s > 0 else 0.0 for v, s in
                               zip(r["shift_deg"], r["shift_sigma_deg"])) for r in read]) \
                if read else np.nan
            flags = "  ".join(f"{sum(_would_flag(r, f) for r in rs):>5d} / {n:<3d}       "
                              for f in FLOORS_DEG)
            out.append(f"{mode:13s} {du:>3g},{dv:<3g}  {n:>4d}  {cnt['flagged']:>7s}  "
                       f"{cnt['right and ok']:>9s}  {cnt['WRONG and ok']:>9s}  {mm:>13.1f}  "
                       f"[{px[0]:6.2f}, {px[1]:6.2f}]        {z:>10.1f}  {flags}")
    out += ["", "(SIMULATED; counts are without / with the check; X mm is the default's error; "
            f"'would flag': |shift| > max(floor, {SIGMAS:g} sigma) on either axis, the default floor "
            "being 0.5 deg; WRONG-ok = reported ok but beyond 1 deg / 5 mm)"]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--seed0", type=int, default=2000)
    ap.add_argument("--offsets", default="0,0;10,0;0,10;20,0;0,20",
                    help="du,dv pixel pairs separated by ';' (0,0: the clean captures)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/principal_point.json"))
    args = ap.parse_args(argv)
    offsets = [tuple(float(v) for v in p.split(",")) for p in args.offsets.split(";")]
    t0 = time.perf_counter()
    rows = run(range(args.seed0, args.seed0 + args.seeds), offsets)
    text = table(rows, offsets) + f"\n\n({len(rows)} cases in {time.perf_counter() - t0:.0f} s wall)"
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated": True, "argv": sys.argv[1:], "rows": rows}, indent=1,
                              default=float))
    out.with_suffix(".txt").write_text(text + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
