"""Compare two fault runs row by row (SIMULATED): outcome changes, X errors, a clause.

The rows of ``benchmarks/faults.py`` (or ``depth_faults_wide.py`` / ``intrinsics_faults.py``)
are matched by (fault, mode, seed); prints how many have the same X errors, how many
outcomes changed and which, and how often ``--clause`` appears in the new reasons.

    python benchmarks/compare_fault_rows.py benchmarks/results/faults.json new.json.gz \\
        --clause "cells that stand out"
"""

from __future__ import annotations

import argparse
import gzip
import json
from collections import Counter


def _rows(path):
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt") as f:
        return json.load(f)["rows"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--clause", default="cells that stand out")
    args = ap.parse_args(argv)
    key = lambda r: (r["fault"], r["mode"], r["seed"])  # noqa: E731
    old = {key(r): r for r in _rows(args.old)}
    changes, same_err, fired, n, missing = Counter(), 0, 0, 0, 0
    listed = []
    for r in _rows(args.new):
        o = old.get(key(r))
        if o is None:
            missing += 1
            continue
        n += 1
        same_err += (o.get("rotation_deg"), o.get("translation_mm")) == (
            r.get("rotation_deg"), r.get("translation_mm"))
        fired += args.clause in ((r.get("quality") or {}).get("reason") or "")
        if o["outcome"] != r["outcome"]:
            changes[(o["outcome"], r["outcome"])] += 1
            listed.append((*key(r), o["outcome"], r["outcome"], r.get("translation_mm")))
    print(f"SIMULATED: {n} rows matched ({missing} new rows without an old one); "
          f"same X errors {same_err}; '{args.clause}' in {fired} reasons")
    print("outcomes changed:", {f"{a} -> {b}": c for (a, b), c in changes.items()} or "none")
    for row in listed:
        print("  ", row)


if __name__ == "__main__":
    main()
