"""Cold vs warm calibration time of one capture (SIMULATED cell), side by side in one run.

* cold: ``lrbo calibrate FOLDER`` as a fresh process (imports, weights, surface caches
  read from package data; an empty user cache), wall time from process start to exit;
* warm: ``calibrate_capture`` again in this process (the benchmark's per-capture time).

Two captures: a 640x480 frame (about 0.15-0.3 M points), and the same frame densified
to about 7 M points (each point repeated with 0.3 mm jitter), the size of a
high-resolution structured-light camera's cloud. Prints a table and ratios; writes
benchmarks/results/cold_start.json.

    python benchmarks/cold_start.py            # 5 cold runs and 5 warm runs per capture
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

import numpy as np

from lrbo_lib import calibrate_capture, load_capture, save_capture, simulate_capture

ROOT = Path(__file__).resolve().parents[1]


def _densify(capture, n_target, rng):
    P = capture.points_cam
    k = max(1, int(np.ceil(n_target / len(P))))
    dense = np.repeat(P, k, axis=0) + rng.normal(0, 0.0003, (len(P) * k, 3))
    capture.points_cam = dense  # Capture validates on load; we write it straight away
    return capture


def _cold(folder, env, runs):
    lrbo = Path(sys.executable).with_name("lrbo")
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        p = subprocess.run([str(lrbo), "calibrate", str(folder)], env=env,
                           capture_output=True, text=True)
        out.append(time.perf_counter() - t0)
        if p.returncode not in (0, 3):
            raise RuntimeError(f"lrbo calibrate failed: {p.stderr.strip()}")
    return out, p.stdout


def _warm(folder, runs):
    cap = load_capture(folder)
    calibrate_capture(cap)  # first call fills the in-process caches
    times, stage = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        cap = load_capture(folder)
        r = calibrate_capture(cap)
        times.append(time.perf_counter() - t0)
        stage.append(r.timing_s)
    return times, r, {k: float(np.median([s[k] for s in stage])) for k in stage[0]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=2, help="simulation seed (2: 0.24 M points, base 0.9 m away)")
    ap.add_argument("--dense-points", type=float, default=7e6)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "cold_start.json"))
    args = ap.parse_args(argv)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cap = simulate_capture("ur5e", "eye-to-hand", args.seed).capture
        small = save_capture(cap, tmp / "capture_640x480")
        big = save_capture(_densify(simulate_capture("ur5e", "eye-to-hand", args.seed).capture,
                                    int(args.dense_points), np.random.default_rng(0)),
                           tmp / "capture_dense")
        env = dict(os.environ, LRBO_CACHE_DIR=str(tmp / "empty-user-cache"))
        for name, folder in (("640x480", small), ("dense", big)):
            n = len(load_capture(folder).points_cam)
            cold, stdout = _cold(folder, env, args.runs)
            warm, res, stages = _warm(folder, args.runs)
            rows[name] = {"points": n, "cold_s": cold, "warm_s": warm, "warm_stages_s": stages,
                          "ok": res.ok, "error": res.error,
                          "cold_timing_line": next((ln for ln in stdout.splitlines()
                                                    if ln.startswith("timing:")), "")}
    t_imp = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import lrbo_lib.cli"], check=True)
        t_imp.append(time.perf_counter() - t0)
    print("Cold vs warm calibration of one SIMULATED eye-to-hand capture "
          f"({args.runs} runs each, medians; this 2-core machine)\n")
    hdr = (f"{'capture':10s} {'points':>10s} {'cold s':>7s} {'warm s':>7s} {'cold/warm':>9s} "
           f"{'ok':>3s} {'rot err°':>8s} {'trans mm':>8s}")
    print(hdr)
    print("-" * len(hdr))
    for name, r in rows.items():
        c, w = float(np.median(r["cold_s"])), float(np.median(r["warm_s"]))
        e = r["error"] or {}
        print(f"{name:10s} {r['points']:10d} {c:7.2f} {w:7.2f} {c / w:8.1f}x {str(r['ok'])[0]:>3s} "
              f"{e.get('rotation_deg', np.nan):8.3f} {e.get('translation_mm', np.nan):8.2f}")
    print(f"\n'import lrbo_lib.cli' in a fresh process: {np.median(t_imp):.2f} s (median)")
    for name, r in rows.items():
        print(f"{name}: warm stages " + ", ".join(f"{k} {v:.3f} s" for k, v in
                                                  r["warm_stages_s"].items()))
        print(f"{name}: cold run's own report: {r['cold_timing_line']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated": True, "rows": rows, "import_s": t_imp,
                               "date": time.strftime("%Y-%m-%d %H:%M")}, indent=1, default=float))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
