"""Rerun, with the current tree, the rows of stored fault-set files that a change can have
moved, and rewrite those rows (all numbers SIMULATED).

``--where base-yaw-band`` picks the rows that ``base_yaw_sigmas`` 5 -> 4.5 can move.
``--where forearm-corrected`` picks the rows whose stored quality report has the forearm in
the fit (``n_forearm_points`` > 0) and a depth correction applied: since 2026-12-23 night
such a fit is redone without the forearm (``lrbo_lib.calibration._finalise``), so only
they can differ from the stored run. Every other row was computed by the same code path.
Each picked (mode, seed) is simulated again with the file's own cell (``cell`` of a
``benchmarks/faults.py`` file, ``CELLS`` of ``benchmarks/depth_faults_wide.py``), and only
the picked faults are calibrated.

    python benchmarks/faults_patch.py benchmarks/results/faults.json \\
        benchmarks/results/faults_cell_b.json --where forearm-corrected
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import depth_faults_wide as wide  # noqa: E402
import faults as fb  # noqa: E402

from lrbo_lib.evaluation.faults import FAULTS, evaluate_case, fault_set  # noqa: E402
from lrbo_lib.jsonio import json_safe  # noqa: E402


def _yaw_band(q) -> bool:
    """The base link's fine yaw between 4.5 and 5 sigma, above the 1.5 deg floor: the rows
    that base_yaw_sigmas 5 -> 4.5 can move."""
    a, s = (q or {}).get("base_yaw_fine_deg"), (q or {}).get("base_yaw_sigma_deg")
    return a is not None and bool(s) and abs(a) > 1.5 and 4.5 * s < abs(a) <= 5.0 * s


WHERE = {"forearm-corrected": lambda q: bool(q and q.get("depth_correction_applied")
                                            and (q.get("n_forearm_points") or 0) > 0),
         "base-yaw-band": _yaw_band}


def _cell_options(doc, row):
    """(fault table, simulator options) of the cell a row came from."""
    if "cell" in row and isinstance(row["cell"], str):  # depth_faults_wide.py
        return wide.TABLE, wide.CELLS[row["cell"]][1]
    c = doc.get("cell") or {}
    return FAULTS, fb.cell_options(c.get("camera", "default"), float(c.get("noise_scale", 1.0)),
                                   c.get("mount", "table"), float(c.get("links", 0.0)),
                                   bool(c.get("cable", False)))


def patch(path: Path, where) -> tuple[int, int]:
    doc = json.loads(path.read_text())
    rows = doc["rows"]
    picked = defaultdict(list)  # (cell key, mode, seed) -> row indices
    for i, r in enumerate(rows):
        if where(r.get("quality")):
            picked[(r.get("cell") if isinstance(r.get("cell"), str) else None, r["mode"],
                    r["seed"])].append(i)
    changed = 0
    for (_, mode, seed), idx in picked.items():
        table, opts = _cell_options(doc, rows[idx[0]])
        names = [rows[i]["fault"] for i in idx]
        cases = {c.name: c for c in fault_set([mode], [seed], [n for n in names if n != "clean"],
                                              table=table, **opts)}
        for i in idx:
            old = rows[i]
            new = evaluate_case(cases[old["fault"]])
            for k in ("cell", "base_distance_m", "base_visible_fraction"):
                if k in old:
                    new[k] = old[k]
            changed += new["outcome"] != old["outcome"]
            rows[i] = new
    if "summary" in doc and isinstance(doc["summary"], list) and not any(
            isinstance(r.get("cell"), str) for r in rows):
        summary = fb.summarise(rows)
        doc["summary"] = [{"fault": f, "mode": m, **s} for (f, m), s in summary.items()]
    doc["patched"] = {"date": time.strftime("%Y-%m-%d %H:%M"), "rows": int(sum(
        len(v) for v in picked.values())), "outcomes_changed": int(changed),
        "argv": sys.argv[1:]}
    path.write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    return sum(len(v) for v in picked.values()), changed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--where", choices=sorted(WHERE), default="forearm-corrected")
    args = ap.parse_args(argv)
    for f in args.files:
        t = time.perf_counter()
        n, changed = patch(f, WHERE[args.where])
        print(f"{f}: {n} rows rerun, {changed} outcomes changed ({time.perf_counter() - t:.0f} s)")
        rows = json.loads(f.read_text())["rows"]
        wrong = [r for r in rows if r.get("outcome") == "wrong"]
        by = defaultdict(int)
        for r in wrong:
            by[r["fault"]] += 1
        print(f"  wrong but ok now: {len(wrong)} {dict(by)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
