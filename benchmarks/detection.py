"""Robot-base detection benchmark on the detection test split (all numbers are SIMULATED).

Compares the learned detector (:func:`lrbo_lib.detection.detect_base_learned`)
with the geometric circle detector whose best circle gets the same model box fit and a
coverage gate (:func:`lrbo_lib.detection.detect_box_geometric`), so that both
answer with an oriented box or "base not found".

Reports the paper's detection table (predicted score and 3D IoU: mean, SD, N) on scenes
with a visible base, recall (IoU > 0.5), false detections on robot-free scenes, the
distractor-heavy subset, and the median time per full 640x480 cloud. Each detector runs
in its own pass over the scenes (a detector timed right after the other one inherits its
busy NumPy/torch worker threads: measured here, +60% on the learned detector). Writes
benchmarks/results/detection.{txt,json} and figures/detection.png.

Usage::

    python benchmarks/detection.py --data data/datasets/detection
    python benchmarks/detection.py --data data/datasets/detection --limit 40   # quick look
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from lrbo_lib.detection import detect_base_learned, detect_box_geometric
from lrbo_lib.evaluation import harness
from lrbo_lib.sim.scenes import load_detection_dataset

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    from tqdm import tqdm

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT / "data" / "datasets" / "detection"))
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=0, help="first N scenes only")
    ap.add_argument("--detectors", default="learned,geometric")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "detection.json"))
    args = ap.parse_args(argv)
    data = load_detection_dataset(args.data, args.split)
    if args.limit:
        data.records = data.records[: args.limit]
    detectors = tuple(args.detectors.split(","))
    detect_base_learned(data[0].points_cam)  # warm the weights and template caches
    detect_box_geometric(data[0].points_cam, data[0].joints_rad)

    def progress(it, total, desc):
        return tqdm(it, total=total, desc=desc, unit="scene", file=sys.stderr)

    rows = harness.evaluate_detection(data, detectors, progress=progress)
    subsets = {"all": rows, "distractors": rows[rows["kind"] == "distractors"],
               "eye-in-hand": rows[rows["mode"] == "eye-in-hand"],
               "eye-to-hand": rows[rows["mode"] == "eye-to-hand"]}
    tables = {k: harness.summarise_detection(v) for k, v in subsets.items()}
    lines = [f"Robot-base detection, SIMULATED scenes ({args.split} split, {len(data)} clouds; "
             f"IoU/score/recall over scenes with >= {harness.VISIBLE_BASE_POINTS} base points "
             "rendered; false detections over robot-free scenes)", ""]
    hdr = (f"{'detector':10s} {'subset':12s} {'score mean':>10s} {'SD':>5s} {'IoU mean':>8s} "
           f"{'SD':>5s} {'N':>4s} {'recall@.5':>9s} {'N empty':>7s} {'false det':>9s} "
           f"{'med t(s)':>8s}")
    lines += [hdr, "-" * len(hdr)]
    for sub, t in tables.items():
        for name, s in t.iterrows():
            lines.append(f"{name:10s} {sub:12s} {s['score mean']:10.3f} {s['score SD']:5.2f} "
                         f"{s['IoU mean']:8.3f} {s['IoU SD']:5.2f} {int(s['N']):4d} "
                         f"{100 * s['recall@0.5']:8.1f}% {int(s['N no robot']):7d} "
                         f"{100 * s['false detections']:8.1f}% {s['median t (s)']:8.3f}")
    if set(detectors) == {"learned", "geometric"}:
        a, b = tables["distractors"].loc["learned"], tables["distractors"].loc["geometric"]
        ta, tb = tables["all"].loc["learned"], tables["all"].loc["geometric"]
        lines += ["", f"distractor-heavy scenes: IoU learned {a['IoU mean']:.3f} vs geometric "
                  f"{b['IoU mean']:.3f}, recall {100 * a['recall@0.5']:.1f}% vs "
                  f"{100 * b['recall@0.5']:.1f}%; false detections (all robot-free scenes) "
                  f"{100 * ta['false detections']:.1f}% vs {100 * tb['false detections']:.1f}%; "
                  f"median time ratio geometric/learned "
                  f"{tb['median t (s)'] / ta['median t (s)']:.2f}x"]
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".txt").write_text(text + "\n")
    out.write_text(json.dumps({"simulated": True, "argv": sys.argv[1:],
                               "tables": {k: v.to_dict(orient="index") for k, v in tables.items()},
                               "rows": rows.to_dict(orient="records"),
                               "date": time.strftime("%Y-%m-%d %H:%M")}, indent=1, default=float))
    from lrbo_lib import viz

    viz.detection_summary_figure(rows).savefig(ROOT / "figures" / "detection.png", dpi=110)


if __name__ == "__main__":
    main()
