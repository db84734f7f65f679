"""Choose the predicted-error gate on the labelled fault set, as a classifier (SIMULATED).

Reads benchmarks/results/faults.json (python benchmarks/faults.py), recomputes each
non-refused row's verdict with the predicted-error limit (and the overlap gate) swept,
then the limit for results without and with a depth correction applied (the other held
at its default),
then the base-distance, standing and free-space gates (each alone, the others at
their defaults), and prints right answers
accepted against wrong answers accepted. theta1 +90 deg faults
with a consistent tcp_pose, and the wrong-intrinsics fault, are left out (README).

    python benchmarks/gate_sweep.py [--faults benchmarks/results/faults.json [more.json ...]]
        [--clean benchmarks/results/single_shot_seeds1000_1249.json benchmarks/results/far_rigs.json]

``--clean`` adds clean captures (``benchmarks/single_shot.py`` and ``benchmarks/far_rigs.py``
outputs, which store each capture's predicted error and reason) to the sweep of the
predicted-error limit, the depth-corrected ones held at their own limit.

Several files are pooled (e.g. the four cells and benchmarks/results/depth_faults_wide.json).
"""

from __future__ import annotations

import argparse
import json
import re
from functools import lru_cache

import numpy as np

from lrbo_lib.config import GateConfig
from lrbo_lib.quality import (
    PREDICTED_ERROR_LINKS_CLAUSE,
    PREDICTED_ERROR_REASON,
    gate_lateral_scale,
    gate_parts,
    gate_predicted_error,
    refusal_summary,
)

#: the gates' defaults, at which each swept gate's companions are held
LIMIT_MM = GateConfig().max_predicted_translation_mm
CORRECTED_LIMIT_MM = GateConfig().max_predicted_translation_corrected_mm
MAX_ROT_DEG = GateConfig().max_predicted_rotation_deg
_DEFAULTS = GateConfig()
#: the predicted-error limit for results without a depth correction, swept
UNCORRECTED_LIMITS = (2.0, 2.2, 2.4, 2.5, 2.6, 2.7, 2.75, 2.8, 2.85, 2.9, 3.0)

#: reason parts recomputed here: predicted error ("limits" ends its reason), overlap, the
#: base distance ("base 1.20 m from the camera"), the standing gate, the base link's fine
#: yaw ("limit 1.5) ..." ends its reason; the surface offset's "; limit" follows its own
#: first part, which stays a stored reason), the lateral scale ("the cloud is +3.1% wider
#: ..."; its "limit 1.5%): ..." part as the fine yaw's)
SWEPT = re.compile(r"^(predicted error|low overlap|limits |limit \d|base \d|"
                   r"the fitted base leans|the camera sees through|the base link alone fits|"
                   r"the cloud is [+-]\d)")


#: faults left out of the sweep (README): theta1 + 90 deg with a consistent tcp_pose, which
#: no gate sees in one capture, and focal lengths 3% off, which pass as a depth offset on
#: the base alone: since 2026-12-24 the mounting surface's offset flags most of them and
#: the lateral scale (stop 37) most of the rest; those left are wrong at any
#: predicted-error limit (counted in the README instead)
UNSEEN = ("theta1_+90deg", "intrinsics_lateral_1.03")


def _corrected(q):
    """Was the fit's depth correction applied? (rows from before the flag: its wording)"""
    return bool(q.get("depth_correction_applied",
                      str(q.get("depth_correction", "")).startswith("applied")))


@lru_cache(maxsize=None)
def _gates(limit_mm, corrected_limit_mm, max_rot_deg):
    return GateConfig(max_predicted_translation_mm=limit_mm,
                      max_predicted_translation_corrected_mm=corrected_limit_mm,
                      max_predicted_rotation_deg=max_rot_deg)


def _predicted_ok(pred, corrected, limit_mm, corrected_limit_mm=CORRECTED_LIMIT_MM,
                  max_rot_deg=MAX_ROT_DEG) -> bool:
    """The library's predicted-error gate (``lrbo_lib.quality.gate_predicted_error``, so the
    corrected limit is never looser than the general one) at these limits. A missing or
    null entry (an infinite prediction is written as null) fails."""
    pe = {k: np.inf if v is None else v for k, v in (pred or {}).items()}
    return gate_predicted_error(pe, _gates(limit_mm, corrected_limit_mm, max_rot_deg),
                                corrected=corrected) == ""


def _accepted(row, limit_mm, min_overlap, max_rot_deg=MAX_ROT_DEG, max_distance_m=1.25,
              max_tilt_deg=2.5, max_offset_mm=10.0, max_free_fraction=0.5,
              min_free_violations=30, corrected_limit_mm=CORRECTED_LIMIT_MM):
    q = row["quality"]
    others = [p.strip() for p in q.get("reason", "").split(";")
              if p.strip() and not SWEPT.match(p.strip())]
    return (not others
            and _predicted_ok(q.get("predicted_error"), _corrected(q), limit_mm,
                              corrected_limit_mm, max_rot_deg)
            and q.get("overlap", 0.0) >= min_overlap
            and q.get("base_distance_m", np.inf) <= max_distance_m
            and q.get("standing_tilt_deg", 0.0) <= max_tilt_deg
            and abs(q.get("standing_offset_mm", 0.0)) <= max_offset_mm
            and not (q.get("free_space_violations", 0) >= min_free_violations
                     and q.get("free_space_fraction", 0.0) >= max_free_fraction)
            and _fine_yaw_ok(row) and _lateral_ok(row))


def _lateral_ok(row) -> bool:
    """The lateral-scale gate at today's defaults (``quality.gate_lateral_scale`` on the
    stored scale and 1-sigma, and the per-axis ones where stored). A row without them (from
    before the gate) passes here."""
    q = row["quality"]
    k, sig = q.get("lateral_scale"), q.get("lateral_scale_sigma")
    return k is None or sig is None or not gate_lateral_scale(
        k, sig, _DEFAULTS, q.get("lateral_scale_xy"), q.get("lateral_aspect_sigma"))


def _fine_yaw_ok(row) -> bool:
    """The base link's fine-yaw gate (eye-to-hand) at today's defaults, judged by the
    library's ``quality.gate_parts`` on the stored fine yaw and its 1-sigma alone (it adds
    that reason only where the coarse yaw gate passed, and that one stays a stored
    reason). A row without them passes here: its stored reasons decide."""
    q = row["quality"]
    fine, sig = q.get("base_yaw_fine_deg"), q.get("base_yaw_sigma_deg")
    if row.get("mode") != "eye-to-hand" or fine is None or sig is None:
        return True
    return not gate_parts({"base_yaw_fine_deg": fine, "base_yaw_sigma_deg": sig}, _DEFAULTS)


def _right(row):
    return row["rotation_deg"] is not None and row["rotation_deg"] < 1.0 and \
        row["translation_mm"] < 5.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faults", nargs="+", default=["benchmarks/results/faults.json"])
    ap.add_argument("--clean", nargs="*", default=[],
                    help="single_shot.py / far_rigs.py outputs with predicted errors")
    args = ap.parse_args(argv)
    rows = [r for path in args.faults for r in json.load(open(path))["rows"]
            if r.get("quality") and r["outcome"] != "refused" and r["fault"] not in UNSEEN]
    n_right = sum(_right(r) for r in rows)
    print(f"SIMULATED labelled faults: {len(rows)} non-refused rows, {n_right} right answers")
    print("one limit for every result:")
    print(f"{'limit mm':>8s} {'min overlap':>11s} {'right accepted':>15s} {'wrong accepted':>14s}")
    for min_ov in (0.25, 0.1):
        for limit in (1.5, 1.8, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0):
            acc = [_accepted(r, limit, min_ov, corrected_limit_mm=limit) for r in rows]
            ra = sum(a and _right(r) for a, r in zip(acc, rows))
            wa = sum(a and not _right(r) for a, r in zip(acc, rows))
            print(f"{limit:8.2f} {min_ov:11.2f} {ra:6d} ({100 * ra / n_right:5.1f}%) {wa:14d}")
    _sweep(rows, n_right, "uncorrected limit mm", "limit_mm", UNCORRECTED_LIMITS)
    n_corr = sum(_corrected(r["quality"]) for r in rows)
    _sweep(rows, n_right, f"corrected limit mm ({n_corr} rows)", "corrected_limit_mm",
           (1.5, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5))
    _sweep(rows, n_right, "max base distance m", "max_distance_m", (1.15, 1.2, 1.25, 1.5, 3.0))
    _sweep(rows, n_right, "max standing tilt deg", "max_tilt_deg",
           (0.5, 1.0, 1.5, 2.0, 3.0, 5.0, 90.0))
    _sweep(rows, n_right, "max standing offset mm", "max_offset_mm", (3, 5, 10, 20, 1000))
    _sweep(rows, n_right, "max free-space fraction", "max_free_fraction",
           (0.1, 0.25, 0.5, 0.75, 0.9, 1.01))
    _clean_acceptance(args.faults)
    if args.clean:
        _clean_sweep(args.clean)


def _clean_rows(paths):
    """(mode, rotation_deg, translation_mm, reason, predicted_error, corrected, source) of
    each clean capture with the base visible, from single_shot.py and far_rigs.py outputs."""
    out = []
    for path in paths:
        doc = json.load(open(path))
        rows = doc["rows"]
        if isinstance(rows, dict):  # single_shot.py: {"<mode> / <method>": [row, ...]}
            for key, rs in rows.items():
                mode = key.split(" / ")[0]
                for r in rs:
                    if "predicted_error" not in r:
                        raise SystemExit(f"{path}: rows without predicted_error (written "
                                         "before 2026-12-24); run benchmarks/single_shot.py again")
                    if (r.get("base_visible_fraction") or 0) < 0.5 or r["rotation_deg"] is None \
                            or not np.isfinite(r["rotation_deg"]):
                        continue
                    out.append((mode, r["rotation_deg"], r["translation_mm"], r["reason"],
                                r["predicted_error"], r["depth_correction_applied"],
                                f"{path}:{r['seed']}"))
        else:  # far_rigs.py: one row per rig, per-capture lists
            for r in rows:
                for i in range(r["n"]):
                    if r["single_errors_mm"][i] is None:
                        continue
                    out.append(("eye-to-hand", r["single_rotations_deg"][i],
                                r["single_errors_mm"][i], r["single_reasons"][i],
                                {"translation_mm": r["single_predicted_mm"][i],
                                 # runs before 2026-12-24, stop 36 stored the translation only
                                 "rotation_deg": (r.get("single_predicted_deg") or
                                                  [0.0] * r["n"])[i]},
                                r["single_corrected"][i],
                                f"{path}:rig {r['rig']} seed {100 * r['rig'] + i}"))
    return out


def clean_accepted(reason, pred, corrected, limit_mm):
    parts = [p.strip() for p in reason.replace("1 sigma; limits", "1 sigma, limits").split(";")]
    others = [p for p in parts if p and not p.startswith((PREDICTED_ERROR_REASON,
                                                           PREDICTED_ERROR_LINKS_CLAUSE))]
    return not others and _predicted_ok(pred, corrected, limit_mm)


def _clean_sweep(paths):
    rows = _clean_rows(paths)
    print(f"\nclean captures (base visible), the predicted-error limit swept (corrected ones "
          f"at {CORRECTED_LIMIT_MM} mm):")
    for mode in ("eye-in-hand", "eye-to-hand"):
        mr = [r for r in rows if r[0] == mode]
        if not mr:
            continue
        right = [r[1] < 1.0 and r[2] < 5.0 for r in mr]
        print(f"{mode}: {len(mr)} captures, {sum(right)} right")
        print(f"{'limit mm':>8s} {'right accepted':>15s} {'wrong accepted':>14s}  wrong ones")
        for L in UNCORRECTED_LIMITS:
            acc = [clean_accepted(r[3], r[4], r[5], L) for r in mr]
            ra = sum(a and g for a, g in zip(acc, right))
            wrong = [f"{r[6]} ({r[2]:.2f} mm, {r[4]['translation_mm']:.2f} predicted)"
                     for a, g, r in zip(acc, right, mr) if a and not g]
            print(f"{L:8.2f} {ra:6d} ({100 * ra / max(sum(right), 1):5.1f}%) {len(wrong):14d}  "
                  f"{'; '.join(wrong)}")


def _clean_acceptance(paths):
    """The clean captures of each file at the stored verdicts: right and ok of those whose
    calibration ran (the base visible), per mode, and what flagged the right ones."""
    print("\nclean captures at the defaults (stored verdicts): right and ok / base visible")
    for path in paths:
        clean = [r for r in json.load(open(path))["rows"]
                 if r["fault"] == "clean" and r.get("quality")]
        for mode in ("eye-in-hand", "eye-to-hand"):
            rows = [r for r in clean if r["mode"] == mode]
            if not rows:
                continue
            ok = sum(bool(r["quality"].get("ok")) and _right(r) for r in rows)
            wrong = sum(bool(r["quality"].get("ok")) and not _right(r) for r in rows)
            flags = refusal_summary(r["quality"].get("reason", "") for r in rows
                                    if not r["quality"].get("ok") and _right(r))
            print(f"{path:48s} {mode:12s} {ok:3d} / {len(rows):3d} ({100 * ok / len(rows):5.1f}%)"
                  f"  wrong and ok {wrong}  right but flagged by: {flags or '-'}")


def _sweep(rows, n_right, title, key, values):
    """One gate swept, the others at their defaults (predicted error LIMIT_MM, and
    CORRECTED_LIMIT_MM where the depth correction was applied; overlap 0.25)."""
    print(f"\n{title:>22s} {'right accepted':>15s} {'wrong accepted':>14s}")
    for v in values:
        acc = [_accepted(r, **{"limit_mm": LIMIT_MM, "min_overlap": 0.25, key: v}) for r in rows]
        ra = sum(a and _right(r) for a, r in zip(acc, rows))
        wa = sum(a and not _right(r) for a, r in zip(acc, rows))
        print(f"{v:22g} {ra:6d} ({100 * ra / n_right:5.1f}%) {wa:14d}")


if __name__ == "__main__":
    main()
