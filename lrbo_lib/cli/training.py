"""The ``lrbo dataset ...`` and ``lrbo train ...`` commands (SIMULATED data; progress bars
on stderr). :func:`lrbo_lib.cli.build_parser` dispatches here; errors propagate to
:func:`lrbo_lib.cli.main`, which prints them as one line."""

from __future__ import annotations

import sys
import time
from pathlib import Path

__all__ = ["cmd_dataset", "cmd_dataset_detection", "cmd_train", "cmd_train_detection"]

EXIT_OK = 0


def cmd_dataset(args) -> int:
    from tqdm import tqdm

    from ..sim.pairs import generate_registration_dataset

    robots = [r.strip() for r in args.robots.split(",") if r.strip()]
    if not robots:
        raise ValueError("--robots needs at least one robot name")

    def progress(it, total, desc):
        return tqdm(it, total=total, desc=desc, unit="view", file=sys.stderr)

    t0 = time.perf_counter()
    man = generate_registration_dataset(
        args.out, robots, n_viewpoints=args.viewpoints, n_augment=args.augment, hsr=args.hsr,
        distance_m=args.distance[0] if len(args.distance) == 1 else args.distance,
        seed=args.seed, progress=progress)
    for name, info in man["robots"].items():
        print(f"{name}: {info['pairs']['train']} train / {info['pairs']['test']} test pairs "
              f"(SIMULATED; {info['skipped_views']} views skipped, too few points), "
              f"reference {info['reference_points']} points")
    print(f"wrote {args.out} in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def cmd_dataset_detection(args) -> int:
    from tqdm import tqdm

    from ..sim.scenes import SCENE_KINDS, export_kitti, generate_detection_dataset

    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    if any(k not in SCENE_KINDS for k in kinds) or not kinds:
        raise ValueError(f"--kinds must be a comma-separated subset of {','.join(SCENE_KINDS)}")

    def progress(it, total, desc):
        return tqdm(it, total=total, desc=desc, unit="scene", file=sys.stderr)

    t0 = time.perf_counter()
    if not args.kitti_only:
        man = generate_detection_dataset(args.out, args.scenes, robot=args.robot, seed=args.seed,
                                         kinds=kinds, progress=progress,
                                         workers=args.workers)
        n_empty = sum(not r["has_robot"] for r in man["scenes"])
        print(f"{man['counts']['train']} train / {man['counts']['test']} test scenes "
              f"(SIMULATED; {n_empty} without a robot) in {time.perf_counter() - t0:.1f} s")
    if args.kitti:
        c = export_kitti(args.out, args.kitti, progress=progress)
        print(f"KITTI layout: {c['scenes']} scenes, {c['boxes']} boxes -> {args.kitti}")
    print(f"wrote {args.out}")
    return EXIT_OK


# ------------------------------------------------------------------- train
def _training_io(args, kind, default_weights):
    """Progress bar, figures folder, log path, weights path and time budget (s) of a training."""
    from tqdm import tqdm

    def progress(it, total, desc):
        return tqdm(it, total=total, desc=desc, file=sys.stderr)

    figs = Path(args.figures)
    figs.mkdir(parents=True, exist_ok=True)
    budget = args.time_budget_min * 60.0 if args.time_budget_min else None
    return (progress, figs, figs / f"{kind}_training_log.jsonl",
            Path(args.out or default_weights), budget)


def cmd_train(args) -> int:
    from ..train.figures import registration_training_figure
    from ..train.registration import DEFAULT_WEIGHTS, train_registration

    progress, figs, log_path, out, budget = _training_io(args, "registration", DEFAULT_WEIGHTS)
    t0 = time.perf_counter()
    res = train_registration(args.data, out, robot=args.robot, epochs=args.epochs,
                             seed=args.seed, max_pairs=args.max_pairs, log_path=log_path,
                             progress=progress, time_budget_s=budget)
    hist = res["history"]
    registration_training_figure(hist, figs / "registration_training.png")
    last = hist[-1]
    print(f"trained {len(hist)} epochs in {time.perf_counter() - t0:.0f} s on SIMULATED data: "
          f"loss {last['loss']:.3f}, test-split correspondence recall (2 cm) "
          f"{last['val_recall_2cm']:.3f}, overlap accuracy {last['val_overlap_acc']:.3f}")
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB), {log_path} and "
          f"{figs / 'registration_training.png'}")
    return EXIT_OK


def cmd_train_detection(args) -> int:
    from ..train.detection import DEFAULT_DET_WEIGHTS, train_detection, train_detection_score
    from ..train.figures import detection_training_figure, score_training_figure

    progress, figs, log_path, out, budget = _training_io(args, "detection", DEFAULT_DET_WEIGHTS)
    t0 = time.perf_counter()
    if args.stage in ("all", "segmentation"):
        hist = train_detection(args.data, out, epochs=args.epochs, seed=args.seed,
                               max_scenes=args.max_scenes, log_path=log_path,
                               progress=progress, time_budget_s=budget)
        detection_training_figure(hist, figs / "detection_training.png")
        last = hist[-1]
        print(f"segmentation: {len(hist)} epochs in {time.perf_counter() - t0:.0f} s on "
              f"SIMULATED data: loss {last['loss']:.3f}, test-split base-point IoU "
              f"{last['val_point_iou']:.3f} (precision {last['val_precision']:.3f}, "
              f"recall {last['val_recall']:.3f})")
        print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB), {log_path} and "
              f"{figs / 'detection_training.png'}")
    if args.stage in ("all", "score"):
        t1 = time.perf_counter()
        score_log = figs / "detection_score_training.json"
        res = train_detection_score(args.data, out, seed=args.seed, log_path=score_log,
                                    progress=progress)
        last = res["history"][-1]
        print(f"scoring head: {res['proposals']} proposals ({res['positives']} on the base) "
              f"from the train split in {time.perf_counter() - t1:.0f} s (SIMULATED); "
              f"proposal accuracy {last['fit_accuracy']:.3f} fitted, "
              f"{last['holdout_accuracy']:.3f} held out; right answer on "
              f"{100 * res['holdout_scene_accuracy']:.1f}% of {res['holdout_scenes']} "
              f"held-out scenes")
        score_training_figure(res["history"], figs / "detection_score_training.png")
        print(f"wrote {res['weights']}, {score_log} and "
              f"{figs / 'detection_score_training.png'}")
    return EXIT_OK
