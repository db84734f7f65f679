"""Choose the principal-point gate on labelled rows, as a classifier (SIMULATED).

Reads fault sets (``benchmarks/faults.py`` and ``benchmarks/principal_point.py`` outputs,
whose rows keep the reason and the shift read) and clean captures
(``benchmarks/single_shot.py`` and ``benchmarks/correlated_depth.py`` outputs, alike), all
run with ``fit_principal_point`` on, and re-judges each row with the principal-point gate
(``lrbo_lib.intrinsics.gate_principal_point``) at other floors and sigma multiples, every
other reason kept as stored. It prints, per setting, the right
answers accepted and the wrong answers accepted (ok but beyond 1 deg / 5 mm), and lists
the wrong answers the default lets through.

Since stop 41 a smooth depth error's share of the turn's 1-sigma is computed only where the
turn is flagged without it (``principal_field_share``: "not needed" rows carry the
sandwich's 1-sigma). Settings looser than the one the rows were run with are judged
exactly; tighter ones judge such rows on the smaller 1-sigma, so they can only flag more.

    python benchmarks/principal_gate_sweep.py --faults benchmarks/results/faults.json \\
        benchmarks/results/faults_cell_{b,c,d,e,f}.json benchmarks/results/faults_pedestal.json \\
        benchmarks/results/principal_point.json --clean benchmarks/results/correlated_depth.json \\
        benchmarks/results/single_shot_seeds1000_1249_eth.json \\
        benchmarks/results/single_shot_seeds1000_1249_eih.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lrbo_lib.config import GateConfig
from lrbo_lib.evaluation.faults import ROT_TOL_DEG, TRANS_TOL_MM
from lrbo_lib.intrinsics import gate_principal_point

ROOT = Path(__file__).resolve().parents[1]
#: the principal-point reason's first words (lrbo_lib.intrinsics.gate_principal_point)
#: (and, from rows of e0c5a82 only, the check of fx against fy with the turn held at 0,
#: since taken out: it flagged one right answer and caught nothing the turn did not)
CLAUSE = ("the cloud's rays are turned", "with the principal point taken as given")
FLOORS_DEG = (0.3, 0.4, 0.5, 0.6, 0.75)
SIGMAS = (2.5, 3.0, 3.5, 4.0, 4.5)
#: faults that no gate here is meant to see (README, *Known holes*)
UNSEEN = ("theta1_+90deg",)


def _rows(path: Path) -> list[dict]:
    """(source, label, mode, seed, shift, sigma, other reasons, right) of every calibrated row."""
    doc = json.loads(path.read_text())
    rows = doc["rows"]
    rows = rows if isinstance(rows, list) else [dict(r, mode=r.get("mode", m))
                                                for m, rs in rows.items() for r in rs]
    out = []
    for r in rows:
        if "after" in r:  # benchmarks/correlated_depth.py: clean, the pipeline's own gates
            r = dict(r["after"], mode=r["mode"], seed=r["seed"], fault=f"clean ({r['noise']})")
        q = r.get("quality") if "quality" in r else r
        if not q or r.get("outcome") in ("refused", "crashed") or r.get("fault") in UNSEEN:
            continue
        reason = q.get("reason") or ""
        others = [p for p in reason.split("; ") if p.strip() and not p.startswith(CLAUSE)]
        rot, tr = r.get("rotation_deg"), r.get("translation_mm")
        if rot is None or tr is None or rot != rot or tr != tr:  # not found: no answer
            continue
        if "du_px" in r:  # benchmarks/principal_point.py: (du, dv) px of the default camera
            r = dict(r, fault=f"principal point {r['du_px']:g},{r['dv_px']:g} px")
        out.append({"source": path.stem, "fault": r.get("fault", "clean"), "mode": r.get("mode"),
                    "seed": r.get("seed"),
                    "shift": q.get("principal_shift_deg", q.get("shift_deg")),
                    "sigma": q.get("principal_shift_sigma_deg", q.get("shift_sigma_deg")),
                    "others": others,
                    "right": rot <= ROT_TOL_DEG and tr <= TRANS_TOL_MM,
                    "mm": tr, "deg": rot})
    return out


def judge(rows, floor_deg: float, sigmas: float):
    g = GateConfig(max_principal_shift_deg=floor_deg, principal_shift_sigmas=sigmas)
    right = wrong = 0
    let_through = []
    for r in rows:
        ok = not (r["others"] or gate_principal_point(r["shift"], r["sigma"], g))
        if ok and r["right"]:
            right += 1
        elif ok:
            wrong += 1
            let_through.append(r)
    return right, wrong, let_through


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faults", nargs="+", default=[])
    ap.add_argument("--clean", nargs="+", default=[])
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/principal_gate_sweep.txt"))
    args = ap.parse_args(argv)
    rows = [r for p in args.faults + args.clean for r in _rows(Path(p))]
    n_fitted = sum(r["shift"] is not None for r in rows)
    d = GateConfig()
    lines = ["Principal-point gate re-judged on labelled rows, SIMULATED "
             f"({len(rows)} calibrated rows, {n_fitted} with the shift read; other reasons as "
             "stored; theta1 + 90 deg left out)", "",
             "floor deg  sigmas   right accepted   wrong accepted"]
    for floor in FLOORS_DEG:
        for k in SIGMAS:
            right, wrong, _ = judge(rows, floor, k)
            mark = "  <- default" if (floor, k) == (d.max_principal_shift_deg,
                                                     d.principal_shift_sigmas) else ""
            lines.append(f"{floor:>9.2f}  {k:>6.1f}   {right:>14d}   {wrong:>14d}{mark}")
    off_right, off_wrong, _ = judge(rows, float("inf"), 0.0)
    lines += [f"      off     -     {off_right:>14d}   {off_wrong:>14d}", "",
              "wrong answers accepted at the default (each: source, fault, mode, seed, "
              "shift deg, 1-sigma deg, X error):"]
    for r in judge(rows, d.max_principal_shift_deg, d.principal_shift_sigmas)[2]:
        lines.append(f"  {r['source']} {r['fault']} {r['mode']} {r['seed']}: {r['shift']} +- "
                     f"{r['sigma']}, {r['deg']:.2f} deg / {r['mm']:.1f} mm")
    text = "\n".join(lines)
    print(text)
    Path(args.out).write_text(text + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
