"""The learned detector on cameras noisier than its training cell's, with and without its
second look in a depth-averaged copy (SIMULATED).

``lrbo_lib.detection.detect_base`` runs the learned detector on the measured cloud and,
when it finds no base there, once more on a copy whose depths are averaged over
``DetectionConfig.smoothed_retry_neighbours`` nearest neighbours. This script counts, on
eye-to-hand captures with the base visible (seeds 4000..), the bases missed at 1-3x the
default depth noise on two cameras, with the second look off (0) and on (the default),
and false detections on robot-free scenes (the detection dataset's "empty" kind) at the
default and 3x noise, and prints a table.

    python benchmarks/detection_noise.py [--seeds 16] [--empty 30] [--out F]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lrbo_lib.config import DetectionConfig  # noqa: E402
from lrbo_lib.detection import detect_base  # noqa: E402
from lrbo_lib.evaluation.harness import VISIBLE_FRACTION  # noqa: E402
from lrbo_lib.jsonio import json_safe  # noqa: E402
from lrbo_lib.robots import get_robot  # noqa: E402
from lrbo_lib.sim import scenes  # noqa: E402
from lrbo_lib.sim.cell import CameraModel, NoiseModel, simulate_capture  # noqa: E402

CAMERAS = {"default": None, "640x400 @ 70x45 deg": CameraModel(640, 400, 70.0, 45.0)}
NOISE_SCALES = (1.0, 2.0, 3.0)
LOOKS = {"one look": DetectionConfig(smoothed_retry_neighbours=0),
         "second look (default)": DetectionConfig()}


def _extra_noise(points_cam, scale, rng):
    """Depth noise added along the rays so that the total is ``scale`` x the default's
    z^2-growing random part (robot-free scenes are rendered at the default noise)."""
    z = points_cam[:, 2]
    extra = NoiseModel().sigma_mm_at_0p5 * 1e-3 * np.sqrt(scale ** 2 - 1) * (z / 0.5) ** 2
    return points_cam / z[:, None] * (z + rng.normal(0.0, 1.0, len(z)) * extra)[:, None]


def main(argv=None):
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16, help="eye-to-hand seeds 4000..")
    ap.add_argument("--empty", type=int, default=30, help="robot-free scenes")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"
                                         / "detection_noise.json"))
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    rows = []
    jobs = [(c, s, seed) for c in CAMERAS for s in NOISE_SCALES
            for seed in range(4000, 4000 + args.seeds)]
    for cam_name, scale, seed in tqdm(jobs, desc="captures", unit="capture"):
        noise = NoiseModel().scaled(scale) if scale != 1.0 else None
        try:
            cap = simulate_capture("ur5e", "eye-to-hand", seed, noise=noise,
                                   camera=CAMERAS[cam_name]).capture
        except RuntimeError:
            continue
        if cap.meta.get("base_visible_fraction", 0.0) < VISIBLE_FRACTION:
            continue
        centre = cap.T_cam_base_gt()[:3, 3]
        for look, cfg in LOOKS.items():
            t0 = time.perf_counter()
            det = detect_base(cap.points_cam, "ur5e", cap.joints_rad, cfg)
            found = det.ok and np.linalg.norm(det.best.centre_cam - centre) < 0.05
            rows.append({"kind": "robot", "camera": cam_name, "noise_scale": scale,
                         "seed": seed, "look": look, "found": bool(found),
                         "detected": det.ok, "second_look": bool(det.note),
                         "time_s": time.perf_counter() - t0})
    robot = get_robot("ur5e")
    for i in tqdm(range(args.empty), desc="robot-free scenes", unit="scene"):
        rng = np.random.default_rng([77, 0, i])
        mode = "eye-in-hand" if i % 2 == 0 else "eye-to-hand"
        try:
            _, _, scan, _, _ = scenes._render_scene(robot, rng, "empty", mode)
        except RuntimeError:
            continue
        for scale in (1.0, 3.0):
            P = scan.points_cam if scale == 1.0 else _extra_noise(
                scan.points_cam, scale, np.random.default_rng(i))
            for look, cfg in LOOKS.items():
                det = detect_base(P, "ur5e", np.zeros(6), cfg)
                rows.append({"kind": "empty", "noise_scale": scale, "scene": i,
                             "look": look, "detected": det.ok})

    print("\nSIMULATED eye-to-hand captures with the base visible (seeds "
          f"4000-{3999 + args.seeds}): bases missed (no base, or the best box > 5 cm off)")
    print(f"{'camera':22s} {'noise':>6s} {'visible':>8s} " +
          " ".join(f"{k:>22s}" for k in LOOKS) + f" {'median s (2nd)':>15s}")
    table = []
    for cam_name in CAMERAS:
        for scale in NOISE_SCALES:
            g = [r for r in rows if r["kind"] == "robot" and r["camera"] == cam_name
                 and r["noise_scale"] == scale]
            n = len(g) // len(LOOKS)
            miss = {k: sum(not r["found"] for r in g if r["look"] == k) for k in LOOKS}
            t2 = float(np.median([r["time_s"] for r in g if r["look"] == "second look "
                                  "(default)"])) if g else float("nan")
            table.append({"camera": cam_name, "noise_scale": scale, "visible": n,
                          "missed": miss, "median_time_s": t2})
            print(f"{cam_name:22s} {scale:5.1f}x {n:8d} " +
                  " ".join(f"{miss[k]:22d}" for k in LOOKS) + f" {t2:15.2f}")
    print("\nrobot-free scenes: false detections")
    empty = []
    for scale in (1.0, 3.0):
        g = [r for r in rows if r["kind"] == "empty" and r["noise_scale"] == scale]
        fd = {k: sum(r["detected"] for r in g if r["look"] == k) for k in LOOKS}
        n = len(g) // len(LOOKS)
        empty.append({"noise_scale": scale, "n": n, "false_detections": fd})
        print(f"  noise {scale:.1f}x: {n} scenes, " +
              ", ".join(f"{k}: {v}" for k, v in fd.items()))
    wall = time.perf_counter() - t_start
    print(f"\n{wall:.0f} s")
    Path(args.out).write_text(json.dumps(json_safe(
        {"simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
         "wall_s": wall, "table": table, "empty": empty, "rows": rows}), indent=1))


if __name__ == "__main__":
    main()
