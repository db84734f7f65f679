"""Eye-in-hand with a wrong joint state (simulated): what one capture can and cannot show.

For each eye-in-hand seed, three mistakes, each with a ``tcp_pose`` consistent with the
wrong joints (both read at another moment than the cloud):

* ``theta1_+90deg``: θ1 off by 90°. The flange pose and the fitted base turn together,
  so X = T_flange_cam should stay right.
* ``wrist_other_moment``: θ4-θ6 each moved by up to ±0.5 rad, θ1-θ3 kept. The base,
  shoulder and upper arm still fit, so one capture cannot show it (a known limitation).
* ``joints_other_moment``: the whole joint state from a random arm pose; the part checks
  should flag it.

Then, for ``--rigs`` fixed camera mountings (``rig_seed``), five captures of which the
first has its wrist from another moment, combined by ``lrbo_lib.calibrate``: the robust
mean should give that capture no weight.

    python benchmarks/eye_in_hand_joint_state.py [--seeds 10] [--rigs 3]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import lrbo_lib  # noqa: E402
from lrbo_lib.evaluation.faults import ROT_TOL_DEG, TRANS_TOL_MM  # noqa: E402
from lrbo_lib.jsonio import json_safe  # noqa: E402
from lrbo_lib.robots import get_robot  # noqa: E402
from lrbo_lib.sim.cell import simulate_capture  # noqa: E402
from lrbo_lib.sim.poses import random_clear_arm_q  # noqa: E402
from lrbo_lib.transforms import ur_pose_from_transform  # noqa: E402


def with_joints(capture, q):
    """The capture with joints ``q`` and the tcp_pose their DH FK gives."""
    robot = get_robot(capture.robot)
    return replace(capture, joints_rad=q, tcp_pose=ur_pose_from_transform(robot.fk(q)))


def wrong_joints(capture, kind, rng):
    q = capture.joints_rad.copy()
    if kind == "theta1_+90deg":
        q[0] += np.pi / 2
    elif kind == "wrist_other_moment":
        q[3:] += rng.uniform(-0.5, 0.5, 3)
    else:
        robot = get_robot(capture.robot)
        q = random_clear_arm_q(robot, rng)
    return with_joints(capture, q)


def outcome(result):
    e = result.error
    right = e["rotation_deg"] <= ROT_TOL_DEG and e["translation_mm"] <= TRANS_TOL_MM
    return ("corrected" if right else "WRONG but ok") if result.ok else "flagged"


KINDS = ("theta1_+90deg", "wrist_other_moment", "joints_other_moment")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="eye-in-hand seeds 1000..")
    ap.add_argument("--rigs", type=int, default=3, help="fixed mountings for the multi-capture part")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"
                                         / "eye_in_hand_joint_state.json"))
    args = ap.parse_args(argv)
    from tqdm import tqdm

    t0, rows = time.perf_counter(), []
    for seed in tqdm(range(1000, 1000 + args.seeds), desc="seeds", file=sys.stderr):
        cap = simulate_capture("ur5e", "eye-in-hand", seed).capture
        for k, kind in enumerate(KINDS):
            r = lrbo_lib.calibrate_capture(wrong_joints(cap, kind, np.random.default_rng([seed, k])))
            rows.append({"kind": kind, "seed": seed, "ok": r.ok, "outcome": outcome(r),
                         **r.error, "reason": r.quality.get("reason")})
    multi = []
    for rig in tqdm(range(7, 7 + args.rigs), desc="rigs", file=sys.stderr):
        caps = [simulate_capture("ur5e", "eye-in-hand", s, rig_seed=rig).capture
                for s in range(6000, 6005)]
        caps[0] = wrong_joints(caps[0], "wrist_other_moment", np.random.default_rng(rig))
        r = lrbo_lib.calibrate(caps)
        multi.append({"rig_seed": rig, "ok": r.ok, "outcome": outcome(r), **r.error,
                      "weights": r.quality.get("weights"),
                      "bad_capture_alone": {k: r.extra["per_capture"][0][k] for k in ("ok", "error")}})
    wall = time.perf_counter() - t0
    print("SIMULATED eye-in-hand, tcp_pose consistent with the wrong joints "
          f"(seeds 1000-{999 + args.seeds})")
    print(f"{'mistake':22s} {'N':>3s} {'flagged':>8s} {'corrected':>10s} {'WRONG-ok':>9s} "
          f"{'rot deg':>14s} {'trans mm':>14s}")
    for kind in KINDS:
        rs = [r for r in rows if r["kind"] == kind]
        n = {o: sum(r["outcome"] == o for r in rs) for o in ("flagged", "corrected", "WRONG but ok")}
        rot = [r["rotation_deg"] for r in rs]
        tr = [r["translation_mm"] for r in rs]
        print(f"{kind:22s} {len(rs):3d} {n['flagged']:8d} {n['corrected']:10d} "
              f"{n['WRONG but ok']:9d} {min(rot):6.2f}-{max(rot):<7.2f} {min(tr):6.1f}-{max(tr):<7.1f}")
    print("\nfive captures per rig, the first with its wrist from another moment:")
    for m in multi:
        b = m["bad_capture_alone"]
        print(f"  rig {m['rig_seed']}: {m['outcome']}, X {m['rotation_deg']:.3f} deg / "
              f"{m['translation_mm']:.2f} mm, weights {m['weights']}; the bad capture alone: "
              f"ok={b['ok']}, {b['error']['translation_mm']:.1f} mm")
    print(f"\n{len(rows)} + {len(multi)} calibrations in {wall:.0f} s")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"simulated": True, "argv": sys.argv[1:], "date": time.strftime("%Y-%m-%d %H:%M"),
           "wall_s": wall, "rows": rows, "multi": multi}
    out.write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
