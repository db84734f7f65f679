"""Write the tiny committed sample captures under data/samples/ (SIMULATED).

    .venv/bin/python scripts/make_samples.py

One eye-in-hand and one eye-to-hand capture of the simulated UR5e cell, cropped to the
points within 0.45 m of the base axis foot and stride-subsampled to at most 20 000
points (about 240 kB each), with their simulated ground truth in capture.json. The
script checks that each one still calibrates within 1 deg / 5 mm and says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lrbo_lib import calibrate_capture, load_capture, save_capture, simulate_capture

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = {"eye_in_hand": ("eye-in-hand", 1003), "eye_to_hand": ("eye-to-hand", 1002)}


def main() -> None:
    for name, (mode, seed) in SAMPLES.items():
        cap = simulate_capture("ur5e", mode, seed).capture
        P = cap.points_cam
        foot = cap.T_cam_base_gt()[:3, 3]
        keep = np.flatnonzero(np.linalg.norm(P - foot, axis=1) < 0.45)
        keep = keep[:: max(1, int(np.ceil(len(keep) / 20000)))]
        small = cap.with_points(P[keep])
        small.meta = dict(small.meta, sample=f"cropped to 0.45 m around the base, {len(keep)} "
                          f"of {len(P)} points (scripts/make_samples.py)")
        folder = save_capture(small, ROOT / "data" / "samples" / name)
        r = calibrate_capture(load_capture(folder))
        e = r.error
        print(f"{folder}: {len(keep)} points, ok {r.ok}, error {e['rotation_deg']:.3f} deg / "
              f"{e['translation_mm']:.2f} mm (simulated ground truth), "
              f"{(folder / 'cloud.ply').stat().st_size / 1e3:.0f} kB")
        if not (r.ok and e["rotation_deg"] < 1.0 and e["translation_mm"] < 5.0):
            raise SystemExit(f"{name}: the sample no longer calibrates; pick another seed")


if __name__ == "__main__":
    main()
