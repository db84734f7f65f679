"""Behaviour check of a refactor: the same benchmarks on two checkouts, side by side in one
run (all numbers SIMULATED).

Runs ``benchmarks/single_shot.py``, ``benchmarks/detection.py`` and
``benchmarks/registration.py`` of the BEFORE and the AFTER tree, each one right after the
other on the same seeds and data, with ``PYTHONPATH`` set to the tree, and prints the
success counts, wrong-but-ok counts, median errors and median times of both with their
ratios. Bars: same success counts and 0 wrong-but-ok in both; median errors within 10%;
median time per capture / cloud / pair not slower by more than 10%.

    git worktree add /tmp/before <commit>
    python benchmarks/before_after.py --before /tmp/before --after . --chunks 4 \\
        --detection-data data/datasets/detection --registration-data data/datasets/registration
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(tree: Path, script: str, args: list, out: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, str(tree / "benchmarks" / script), *args, "--out",
                        str(out)], cwd=tree, env=env, capture_output=True, text=True)
    if p.returncode:
        raise RuntimeError(f"{tree}/{script} failed:\n{p.stderr[-3000:]}")
    return time.perf_counter() - t0


def _ratio(a, b):
    return f"{b / a:6.2f}" if a else "   n/a"


def _single_shot_interleaved(trees, n, chunks, tmp):
    """benchmarks/single_shot.py of both trees on seeds 1000.. 1000+n-1, in ``chunks``
    alternating runs; rows merged and summarised again (with the AFTER tree's summary)."""
    from lrbo_lib.evaluation.harness import summarise_single_shot

    size = -(-n // chunks)
    rows = {name: {} for name in trees}
    for i, seed0 in enumerate(range(1000, 1000 + n, size)):
        order = list(trees) if i % 2 == 0 else list(trees)[::-1]
        for name in order:
            out = tmp / f"{name}_single_shot_{i}.json"
            sargs = ["--n", str(min(size, 1000 + n - seed0)), "--seed0", str(seed0),
                     "--no-baseline", "--mm-check", "0"]
            wall = _run(trees[name], "single_shot.py", sargs, out)
            print(f"[before_after] {name} single_shot.py chunk {i}: {wall:.0f} s",
                  file=sys.stderr)
            for key, rr in json.loads(out.read_text())["rows"].items():
                rows[name].setdefault(key, []).extend(rr)
    return {("single_shot.py", name): {"simulated": True, "rows": rr,
                                       "summary": {k: summarise_single_shot(v)
                                                   for k, v in rr.items()}}
            for name, rr in rows.items()}


def _line(label, a, b, fmt="{:.3f}"):
    fa, fb = fmt.format(a), fmt.format(b)
    print(f"  {label:34s} {fa:>10s} {fb:>10s} {_ratio(a, b)}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--after", default=Path("."), type=Path)
    ap.add_argument("--n", type=int, default=50, help="single-shot captures per mode")
    ap.add_argument("--detection-data", type=Path)
    ap.add_argument("--registration-data", type=Path)
    ap.add_argument("--max-pairs", type=int, default=120)
    ap.add_argument("--det-limit", type=int, default=0, help="first N detection scenes only")
    ap.add_argument("--chunks", type=int, default=1,
                    help="single shot: split the seeds into this many chunks and alternate "
                         "the trees chunk by chunk (before first, then after first), so that "
                         "a machine whose speed drifts slows both alike")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/before_after.json"))
    args = ap.parse_args(argv)
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        res.update(_single_shot_interleaved(trees, args.n, max(1, args.chunks), tmp))
        jobs = []
        if args.detection_data:
            jobs.append(("detection.py", ["--data", str(args.detection_data.resolve()),
                                          "--limit", str(args.det_limit)]))
        if args.registration_data:
            jobs.append(("registration.py", ["--data", str(args.registration_data.resolve()),
                                             "--max-pairs", str(args.max_pairs)]))
        for script, sargs in jobs:
            for name, tree in trees.items():
                out = tmp / f"{name}_{script}.json"
                wall = _run(tree, script, sargs, out)
                res[(script, name)] = json.loads(out.read_text())
                print(f"[before_after] {name} {script}: {wall:.0f} s", file=sys.stderr)
    print("Before / after, SIMULATED cell, same seeds and data, run back to back"
          f"{f' (single shot in {args.chunks} alternating chunks)' if args.chunks > 1 else ''}\n")
    print(f"  {'':34s} {'before':>10s} {'after':>10s} {'ratio':>6s}")
    s0, s1 = res[("single_shot.py", "before")], res[("single_shot.py", "after")]
    for key in s0["summary"]:
        a, b = s0["summary"][key], s1["summary"].get(key)
        if not isinstance(a, dict) or b is None:
            continue
        print(f"single shot: {key}")
        _line("success (of N)", a["success_rate"] * a["n"], b["success_rate"] * b["n"], "{:.0f}")
        _line("wrong answers reported ok", a["unflagged_failures"], b["unflagged_failures"],
              "{:.0f}")
        _line("flagged but correct", a["flagged_but_correct"], b["flagged_but_correct"], "{:.0f}")
        _line("median rotation error (deg)", a["median_rot_deg_accepted"],
              b["median_rot_deg_accepted"], "{:.4f}")
        _line("median translation error (mm)", a["median_trans_mm_accepted"],
              b["median_trans_mm_accepted"])
        _line("median time per capture (s)", a["median_time_s"], b["median_time_s"])
        for stage, t0 in a["median_stage_s"].items():
            _line(f"  median {stage} (s)", t0, b["median_stage_s"].get(stage, float("nan")))
    if ("detection.py", "before") in res:
        d0, d1 = res[("detection.py", "before")], res[("detection.py", "after")]
        for det, a in d0["tables"]["all"].items():
            b = d1["tables"]["all"][det]
            print(f"detection: {det} (all test scenes)")
            _line("3D IoU mean", a["IoU mean"], b["IoU mean"])
            _line("recall@0.5", a["recall@0.5"], b["recall@0.5"])
            _line("false detections (robot-free)", a["false detections"], b["false detections"])
            _line("median time per cloud (s)", a["median t (s)"], b["median t (s)"])
    if ("registration.py", "before") in res:
        r0, r1 = res[("registration.py", "before")], res[("registration.py", "after")]
        for m, a in r0["summary"].items():
            b = r1["summary"][m]
            print(f"registration: {m} ({a['n']} test pairs)")
            _line("strict success (1 deg, 5 mm)", a["success_strict"], b["success_strict"])
            _line("median RRE (deg)", a["median_rre_deg"], b["median_rre_deg"], "{:.4f}")
            _line("median RTE (mm)", 1000 * a["median_rte_m"], 1000 * b["median_rte_m"])
            _line("median time per pair (s)", a["median_time_s"], b["median_time_s"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"simulated": True, "trees": {k: str(v) for k, v in
                                                                trees.items()},
                                    "results": {f"{s} / {n}": v for (s, n), v in res.items()},
                                    "date": time.strftime("%Y-%m-%d %H:%M")}, indent=1,
                                   default=float))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
