"""Paired timing of two checkouts, capture by capture (all numbers SIMULATED).

``before_after.py`` alternates the trees in chunks of captures, so a shared machine whose
speed drifts within a chunk can still favour one tree (on 2026-12-21 the *same* detection
code came out 20% apart). Here each tree runs in its own persistent worker process (with
``PYTHONPATH`` set to the tree), both simulate the same seeded captures up front (with
their own simulator, outside the timing), and the parent then hands capture i to one
worker and then to the other, alternating which goes first, so that both see the machine
within a second of each other. Reported: the median time per capture of each tree, the
median of the per-capture ratios after / before with a bootstrap 95% interval, and the
same per stage; plus the success counts (right and ok), and how many captures got the
same answer in both trees: X to the bit and the same quality report (a digest of both).

    git worktree add /tmp/before <commit>
    python benchmarks/paired_timing.py --before /tmp/before --after . --n 50
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("model", "detection", "registration", "refine", "checks", "total")


def worker(mode: str, n: int, seed0: int) -> None:
    """Simulate the captures, say "ready", then calibrate capture i for each line "i"."""
    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.config import CalibrationConfig
    from lrbo_lib.evaluation.harness import ROT_OK_DEG, TRANS_OK_MM, simulate_captures

    caps = simulate_captures(mode, n, seed0)
    cfg = CalibrationConfig()
    calibrate_capture(caps[0][1], cfg)  # warm-up (imports, model caches), not timed
    print("ready", flush=True)
    for line in sys.stdin:
        i = int(line)
        seed, cap = caps[i]
        t0 = time.perf_counter()
        r = calibrate_capture(cap, cfg)
        wall = time.perf_counter() - t0
        err = r.error or {}
        rot, tr = err.get("rotation_deg", np.nan), err.get("translation_mm", np.nan)
        right = bool(np.isfinite(rot) and rot < ROT_OK_DEG and tr < TRANS_OK_MM)
        digest = hashlib.sha1(np.ascontiguousarray(r.X, dtype=np.float64).tobytes()
                              + json.dumps(r.quality, sort_keys=True, default=str).encode())
        print(json.dumps({"seed": seed, "ok": bool(r.ok), "right": right, "wall_s": wall,
                          "answer": digest.hexdigest(),
                          "timing_s": {k: float(v) for k, v in r.timing_s.items()}}),
              flush=True)


def _start(tree: Path, mode: str, n: int, seed0: int) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")
    p = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker",
                          "--mode", mode, "--n", str(n), "--seed0", str(seed0)],
                         cwd=tree, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         text=True)
    return p


def _ask(p: subprocess.Popen, i: int) -> dict:
    p.stdin.write(f"{i}\n")
    p.stdin.flush()
    line = p.stdout.readline()
    if not line:
        raise RuntimeError(f"a worker stopped (exit {p.poll()}) at capture {i}")
    return json.loads(line)


def _ratio_ci(a, b, rng, n_boot=2000):
    """Median of b_i / a_i and its bootstrap 95% interval."""
    r = np.asarray(b) / np.asarray(a)
    boots = [np.median(rng.choice(r, len(r))) for _ in range(n_boot)]
    return float(np.median(r)), float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def run_mode(trees: dict, mode: str, n: int, seed0: int, progress=None) -> dict:
    procs = {name: _start(tree, mode, n, seed0) for name, tree in trees.items()}
    try:
        for name, p in procs.items():
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError(f"the {name} worker did not start (exit {p.poll()})")
        rows = {name: [] for name in trees}
        names = list(trees)
        for i in range(n):
            for name in (names if i % 2 == 0 else names[::-1]):
                rows[name].append(_ask(procs[name], i))
            if progress:
                progress.update()
    finally:
        for p in procs.values():
            p.stdin.close()
            p.wait(timeout=60)
    return rows


def summarise(rows: dict, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    a, b = rows["before"], rows["after"]
    out = {"n": len(a), "success": {k: sum(r["ok"] and r["right"] for r in v)
                                    for k, v in rows.items()},
           "wrong_ok": {k: sum(r["ok"] and not r["right"] for r in v) for k, v in rows.items()},
           "same_answer": sum(ra.get("answer") == rb.get("answer") for ra, rb in zip(a, b)),
           "stages": {}}
    for st in STAGES:
        ta = [r["timing_s"].get(st, np.nan) for r in a]
        tb = [r["timing_s"].get(st, np.nan) for r in b]
        both = np.isfinite(ta) & np.isfinite(tb)
        entry = {"median_before_s": float(np.nanmedian(ta)) if np.isfinite(ta).any() else None,
                 "median_after_s": float(np.nanmedian(tb)) if np.isfinite(tb).any() else None}
        if both.sum() >= 3:
            entry["paired_ratio"] = _ratio_ci(np.array(ta)[both], np.array(tb)[both], rng)
        out["stages"][st] = entry
    return out


def print_table(res: dict) -> None:
    print("Paired timing, SIMULATED cell: the same captures, before and after alternating "
          "capture by capture\n")
    for mode, s in res.items():
        print(f"{mode}: {s['n']} captures; right and ok before / after: "
              f"{s['success']['before']} / {s['success']['after']}; wrong but ok: "
              f"{s['wrong_ok']['before']} / {s['wrong_ok']['after']}; the same answer "
              f"(X and quality report) in both: {s['same_answer']} / {s['n']}")
        print(f"  {'stage':14s} {'before s':>9s} {'after s':>9s}  paired ratio (95% CI)")
        for st, e in s["stages"].items():
            mb, ma = e["median_before_s"], e["median_after_s"]
            fb = f"{mb:9.3f}" if mb is not None else f"{'-':>9s}"
            fa = f"{ma:9.3f}" if ma is not None else f"{'-':>9s}"
            ratio = e.get("paired_ratio")
            rs = (f"{ratio[0]:.3f} ({ratio[1]:.3f}-{ratio[2]:.3f})" if ratio else "-")
            print(f"  {st:14s} {fb} {fa}  {rs}")
        print()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path)
    ap.add_argument("--after", default=Path("."), type=Path)
    ap.add_argument("--n", type=int, default=50, help="captures per mode (seeds seed0..)")
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--modes", default="eye-in-hand,eye-to-hand")
    ap.add_argument("--out", type=Path,
                    default=ROOT / "benchmarks" / "results" / "paired_timing.json")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--mode", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args.mode, args.n, args.seed0)
    if args.before is None:
        ap.error("--before is required (a checkout of the earlier commit)")
    if args.n < 3:
        ap.error("--n must be at least 3")
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    for name, tree in trees.items():
        if not (tree / "lrbo_lib").is_dir():
            ap.error(f"--{name} {tree} is not an lrbo checkout (no lrbo_lib/)")
    from tqdm import tqdm

    modes = args.modes.split(",")
    res, raw, t0 = {}, {}, time.perf_counter()
    with tqdm(total=args.n * len(modes), desc="paired captures", unit="capture",
              file=sys.stderr) as bar:
        for mode in modes:
            raw[mode] = run_mode(trees, mode, args.n, args.seed0, bar)
            res[mode] = summarise(raw[mode])
    print_table(res)
    print(f"({time.perf_counter() - t0:.0f} s wall; SIMULATED)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"simulated": True, "date": time.strftime("%Y-%m-%d %H:%M"),
                                    "trees": {k: str(v) for k, v in trees.items()},
                                    "summary": res, "rows": raw}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
