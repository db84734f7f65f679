"""Issue 11, "never confidently wrong": each real-world mistake, built from clean SIMULATED
captures by lrbo_lib.evaluation.faults, must be refused, flagged or corrected.

* refused: ``Capture`` construction raises CaptureError/ValueError, or the capture written
  with ``save_capture`` is refused by ``load_capture`` (CaptureError), or
  ``calibrate_capture`` raises CaptureError;
* flagged: ``calibrate_capture(cap).ok`` is False;
* corrected: ok, and X within 1 deg and 5 mm of the simulated ground truth (the true X).

Anything else is a wrong answer reported ok, the worst outcome this product can have.
The second half checks the fault builders themselves (cheap, no calibration).
"""

from functools import lru_cache

import numpy as np
import pytest

import lrbo_lib
from lrbo_lib.capture import CaptureError
from lrbo_lib.evaluation import faults
from lrbo_lib.evaluation.faults import FAULTS, FaultCase
from lrbo_lib.robots import get_robot
from lrbo_lib.sim.cell import CameraModel, NoiseModel, simulate_capture
from lrbo_lib.transforms import invert_transform, transform_from_ur_pose

MODES = ("eye-in-hand", "eye-to-hand")
#: simulated seeds whose clean capture calibrates ok and right (checked by test_clean_*)
SEEDS = {"eye-in-hand": (1000, 1001), "eye-to-hand": (1000, 1001)}
CASES = [(name, mode, seed) for name, (_, modes) in FAULTS.items() for mode in modes
         for seed in SEEDS[mode]]


@lru_cache(maxsize=None)
def _sim(mode, seed):
    return simulate_capture("ur5e", mode, seed)


def _rng(name, seed):
    return np.random.default_rng([seed, list(FAULTS).index(name)])


def _errors(result):
    e = result.error or {}
    return e.get("rotation_deg", np.nan), e.get("translation_mm", np.nan)


def _outcome(build, tmp_path):
    """(outcome, detail) of a fault: build() -> Capture, then load round trip, calibrate."""
    try:
        cap = build()
    except ValueError as exc:  # CaptureError is a ValueError
        return "refused", f"at construction: {exc}"
    folder = lrbo_lib.save_capture(cap, tmp_path / "capture")
    try:
        lrbo_lib.load_capture(folder)
    except CaptureError as exc:
        return "refused", f"at load: {exc}"
    try:
        res = lrbo_lib.calibrate_capture(cap)
    except CaptureError as exc:
        return "refused", f"at calibrate: {exc}"
    rot, tr = _errors(res)
    detail = (f"ok={res.ok}, error {rot:.3f} deg / {tr:.2f} mm (simulated), "
              f"reason {res.quality.get('reason')!r}")
    if not res.ok:
        return "flagged", detail
    if rot <= faults.ROT_TOL_DEG and tr <= faults.TRANS_TOL_MM:
        return "corrected", detail
    return "WRONG but ok", detail


# ------------------------------------------------------------------ end to end
@pytest.mark.parametrize("mode", MODES)
def test_clean_captures_are_right(mode, tmp_path):
    """Right and trusted; a far eye-to-hand camera (1001, 1.09 m) may instead be right and
    flagged by its predicted error alone, the reason naming the range (since the left-out
    offset's move counts in that prediction, 1001 sits at 3.06 mm against the 3 mm limit)."""
    from lrbo_lib.quality import FAR_RANGE_M

    for seed in SEEDS[mode]:
        outcome, detail = _outcome(lambda: _sim(mode, seed).capture, tmp_path / str(seed))
        if outcome == "flagged" and mode == "eye-to-hand":
            res = lrbo_lib.calibrate_capture(_sim(mode, seed).capture)
            parts = [p.strip() for p in res.quality["reason"].split(";") if p.strip()]
            assert res.quality["base_distance_m"] > FAR_RANGE_M, detail
            # ("... (0.21 deg / 3.1 mm, 1 sigma; limits ...)" holds a semicolon itself)
            assert all(p.startswith(("predicted error of X too large", "limits "))
                       for p in parts), detail
            assert "capture from closer" in res.quality["reason"]
            assert res.error["rotation_deg"] <= faults.ROT_TOL_DEG
            assert res.error["translation_mm"] <= faults.TRANS_TOL_MM
            continue
        assert outcome == "corrected", f"clean {mode} seed {seed}: {outcome}, {detail}"
    near = lrbo_lib.calibrate_capture(_sim(mode, SEEDS[mode][0]).capture)
    assert near.ok  # seed 1000 (0.87 m eye-to-hand) is trusted


def test_far_clean_capture_past_its_prediction_is_not_trusted():
    """A clean capture of a fixed camera 1.16 m from the base (benchmarks/far_rigs.py, rig
    21, seed 2102; simulated) is 5.8 mm off with 2.87 mm predicted: trusted at the former
    3.0 mm limit, flagged at 2.8 mm and at today's 2.5 mm (README)."""
    cap = simulate_capture("ur5e", "eye-to-hand", 2102, rig_seed=21).capture
    res = lrbo_lib.calibrate_capture(cap)
    if res.error["translation_mm"] < faults.TRANS_TOL_MM:
        raise RuntimeError(f"the capture is right ({res.error}): the test no longer tests it")
    assert not res.ok
    assert res.quality["reason"].startswith("predicted error of X too large"), \
        res.quality["reason"]
    assert "capture from closer" in res.quality["reason"]


def test_clean_capture_of_a_camera_without_random_noise_past_its_prediction_is_not_trusted():
    """A camera whose depth error is all low-frequency (no random noise, the default smooth
    field; an SDK that smooths the depth map), eye-to-hand seed 1241, 1.18 m (simulated):
    X is 6.0 mm off with 2.64 mm predicted, 2.3 sigma. Trusted at the 2.8 mm limit; the
    2.5 mm limit (twice the prediction within 5 mm) flags it. (Since stop 37 the lateral
    scale flags it too, k 0.987 +- 0.002: the smooth field is read as one; its reason comes
    first.)"""
    cap = simulate_capture("ur5e", "eye-to-hand", 1241, noise=NoiseModel(sigma_mm_at_0p5=0.0))
    res = lrbo_lib.calibrate_capture(cap.capture)
    if res.error["translation_mm"] < faults.TRANS_TOL_MM:
        raise RuntimeError(f"the capture is right ({res.error}): the test no longer tests it")
    assert not res.ok
    assert "predicted error of X too large" in res.quality["reason"], res.quality["reason"]
    assert 2.5 < res.quality["predicted_error"]["translation_mm"] < 2.8


def test_far_fixed_camera_several_captures_are_trusted():
    """The far-range reason's advice holds: a fixed camera 1.19 m from the base (rig 31,
    simulated) whose single captures are partly refused for their predicted error gives a
    trusted and right X once four captures, the arm moved between them, are combined."""
    caps = [simulate_capture("ur5e", "eye-to-hand", s, rig_seed=31).capture
            for s in range(3102, 3106)]
    assert np.linalg.norm(caps[0].T_cam_base_gt()[:3, 3]) > 1.15
    res = lrbo_lib.calibrate(caps)
    per = res.extra["per_capture"]
    refused = [p["reason"] for p in per if not p["ok"]]
    assert refused and all("combine several captures" in r for r in refused), refused
    assert res.ok and res.quality["n_used"] >= 2, res.quality["reason"]
    assert res.error["rotation_deg"] < 0.1 and res.error["translation_mm"] < 1.5, res.error
    # none trusted: the combined reason counts why (each capture's first clause)
    bad = [c for c, p in zip(caps, per) if not p["ok"]][0]
    none = lrbo_lib.calibrate([bad, bad])
    assert not none.ok and np.isnan(none.X).all()
    assert none.quality["reason"] == ("no capture gave a trusted result "
                                      "(2 x predicted error of X too large)"), \
        none.quality["reason"]


@lru_cache(maxsize=None)
def _rig(mode, rig, n=3):
    """``n`` simulated captures of one camera rig (fixed camera / fixed T_flange_cam)."""
    return tuple(simulate_capture("ur5e", mode, 100 * rig + i, rig_seed=rig) for i in range(n))


def _all(fault, **kw):
    return lambda sims: [fault(s, np.random.default_rng(i), **kw) for i, s in enumerate(sims)]


def _first(fault, **kw):
    return lambda sims: [fault(sims[0], np.random.default_rng(7), **kw),
                         *(s.capture for s in sims[1:])]


#: (mode, rig, how the captures are faulted, must the combination be trusted): a mistake in
#: every capture (a camera's depth model, a joint-1 zero that is off) or in one of them (a
#: stale joint state); rig 5 stands 0.65 m from the base, rig 7 1.10 m, rig 4 is eye-in-hand
_COMBINED = {
    "depth_scale_1.03_all": ("eye-to-hand", 5, _all(faults.depth_bias, scale=1.03), None),
    "depth_scale_1.03_all_far": ("eye-to-hand", 7, _all(faults.depth_bias, scale=1.03), None),
    "depth_offset_+15mm_all_far": ("eye-to-hand", 7, _all(faults.depth_bias, offset_m=0.015),
                                   None),
    "theta1_+3deg_all": ("eye-to-hand", 5, _all(faults.joint_offset, joint=0, offset_deg=3.0),
                         None),
    "joints_other_moment_one": ("eye-to-hand", 5, _first(faults.joints_other_moment), True),
    "depth_scale_0.97_all_eye_in_hand": ("eye-in-hand", 4, _all(faults.depth_bias,
                                                                scale=0.97), None),
}


@pytest.mark.parametrize("name", list(_COMBINED))
def test_combined_faulted_captures_are_flagged_or_right(name):
    """Several captures combined by ``calibrate`` (SIMULATED) with a real mistake in all of
    them or in one: the combination is flagged or right (1 deg / 5 mm), never wrong and
    ok. Combining uses the captures trusted on their own, so a capture the gates refuse
    must not reach the answer, and a mistake every capture shares is caught capture by
    capture or corrected in each."""
    mode, rig, build, must_trust = _COMBINED[name]
    caps = build(_rig(mode, rig))
    res = lrbo_lib.calibrate(caps)
    rot, tr = _errors(res)
    assert not res.ok or (rot < 1.0 and tr < 5.0), (name, rot, tr, res.quality["reason"])
    if must_trust:  # the stale capture is refused; the others give a right, trusted X
        per = res.extra["per_capture"]
        assert not per[0]["ok"], per[0]
        assert res.ok and res.quality["n_used"] >= 1, res.quality["reason"]
    if not res.ok:  # and says why
        assert res.quality["reason"], res.quality


@pytest.mark.xfail(strict=True, reason="theta1 + 90 deg in every capture is as invisible as "
                   "in one: the base is 4-fold symmetric and the arm turns with theta1")
def test_combined_theta1_plus_90_in_every_capture_is_not_trusted():
    caps = _all(faults.joint_offset, joint=0, offset_deg=90.0)(_rig("eye-to-hand", 5))
    res = lrbo_lib.calibrate(caps)
    rot, tr = _errors(res)
    assert not res.ok or (rot < 1.0 and tr < 5.0), (rot, tr)


#: theta1 off by exactly 90 deg with a tcp_pose consistent with the wrong joints cannot be
#: seen in the geometry: the UR5e base link is 4-fold symmetric and the shoulder and arm turn
#: with theta1 (README "Never confidently wrong"). Kept as a strict xfail so that a future
#: defence shows up as an XPASS failure.
_INVISIBLE = pytest.mark.xfail(strict=True, reason="theta1 + 90 deg is invisible in the "
                               "geometry of a 4-fold symmetric base (known limitation)")
#: focal lengths 3% off (wrong intrinsics): at one range the wider-looking base is fitted
#: as a depth offset of ~3% of the range and "corrected", X 13-23 mm off; these were strict
#: xfails (wrong but ok) until the mounting surface's own offset checked the applied one
#: (lrbo_lib.surface_offset, 2026-12-24): now flagged
#: (eye-to-hand seed 1001 stands 1.09 m away; its theta1 + 90 deg case was flagged by the
#: predicted error at that range until the forearm joined the fit and tightened it, so it
#: is marked again)
_MARKS = {("theta1_+90deg", "eye-to-hand", 1000): [_INVISIBLE],
          ("theta1_+90deg", "eye-to-hand", 1001): [_INVISIBLE]}
_CASE_PARAMS = [pytest.param(n, m, s, id=f"{n}-{m}-{s}", marks=_MARKS.get((n, m, s), []))
                for n, m, s in CASES]


@pytest.mark.parametrize("name,mode,seed", _CASE_PARAMS)
def test_fault_is_refused_flagged_or_corrected(name, mode, seed, tmp_path):
    fn = FAULTS[name][0]
    outcome, detail = _outcome(lambda: fn(_sim(mode, seed), _rng(name, seed)), tmp_path)
    assert outcome in ("refused", "flagged", "corrected"), \
        f"{name} ({mode}, seed {seed}): {outcome}, {detail}"


def test_evaluate_case_labels():
    sim = _sim("eye-to-hand", 1000)
    row = faults.evaluate_case(FaultCase("clean", "eye-to-hand", 1000, sim.capture))
    assert row["outcome"] == "corrected" and row["ok"] and row["refused_at"] is None
    assert row["rotation_deg"] < 1 and row["translation_mm"] < 5 and "fitness" in row["quality"]
    row = faults.evaluate_case(FaultCase("x", "eye-to-hand", 1000, None, CaptureError("no")))
    assert row["outcome"] == "refused" and row["refused_at"] == "construction"


# --------------------------------------------------------------- fault builders
@pytest.fixture
def no_capture_checks(monkeypatch):
    """Capture's consistency checks (tcp_pose vs FK, camera convention) switched off, so
    that the faults' values can be checked even where Capture would refuse them."""
    import lrbo_lib.capture as capture_module

    for name in ("check_tcp_pose", "check_camera_convention"):
        monkeypatch.setattr(capture_module, name, lambda *a, **k: None, raising=False)


def _snapshot(cap):
    return (cap.points_cam.copy(), cap.joints_rad.copy(), None if cap.tcp_pose is None
            else cap.tcp_pose.copy(), repr(cap.meta), {k: v.copy() for k, v in
                                                       cap.ground_truth.items()})


@pytest.mark.parametrize("mode", MODES)
def test_faults_are_pure_deterministic_and_keep_the_true_x(mode, no_capture_checks):
    sim = _sim(mode, 1000)
    before = _snapshot(sim.capture)
    for name, (fn, modes) in FAULTS.items():
        if mode not in modes:
            with pytest.raises(ValueError, match="applies to"):
                fn(sim, _rng(name, 1000))
            continue
        a, b = fn(sim, _rng(name, 1000)), fn(sim, _rng(name, 1000))
        np.testing.assert_array_equal(a.points_cam, b.points_cam, err_msg=name)
        np.testing.assert_array_equal(a.tcp_pose, b.tcp_pose, err_msg=name)
        key = next(iter(sim.capture.ground_truth))
        np.testing.assert_array_equal(a.ground_truth[key], sim.capture.ground_truth[key])
        assert a.meta["fault"]["name"] and a.mode == mode and a.source is None
        assert a is not sim.capture and a.meta is not sim.capture.meta
    after = _snapshot(sim.capture)
    for x, y in zip(before, after):
        if isinstance(x, dict):
            for k in x:
                np.testing.assert_array_equal(x[k], y[k])
        elif x is not None:
            np.testing.assert_array_equal(x, y)


def test_point_faults_exact(no_capture_checks):
    cap = _sim("eye-to-hand", 1000).capture
    P = cap.points_cam
    gl = faults.opengl_convention(cap).points_cam
    assert np.all(gl[:, 2] < 0)
    np.testing.assert_array_equal(gl, P * [1, -1, -1])
    np.testing.assert_array_equal(faults.mirrored(cap).points_cam, P * [-1, 1, 1])
    np.testing.assert_array_equal(faults.mirrored(cap, axis=1).points_cam, P * [1, -1, 1])
    with pytest.raises(ValueError, match="axis"):
        faults.mirrored(cap, axis=2)
    s, o = 1.03, 0.015
    Q = faults.rescale_depth(cap, scale=s, offset_m=o).points_cam
    np.testing.assert_allclose(Q[:, 2], s * P[:, 2] + o, rtol=1e-12)
    np.testing.assert_allclose(Q[:, :2] / Q[:, 2:], P[:, :2] / P[:, 2:], rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="z > 0"):
        faults.rescale_depth(faults.opengl_convention(cap), scale=1.03)
    pp = faults.wrong_principal_point(cap, shift_x=0.02, shift_y=-0.01)
    np.testing.assert_allclose(pp.points_cam, P + P[:, 2:3] * [0.02, -0.01, 0.0], rtol=1e-12)
    assert pp.meta["fault"] == {"name": "wrong_principal_point", "shift_x": 0.02,
                                "shift_y": -0.01}
    np.testing.assert_array_equal(faults.other_frame(cap, frame="camera_link").points_cam,
                                  P @ faults.OPTICAL_TO_BODY.T)
    with pytest.raises(ValueError, match="frame must be"):
        faults.other_frame(cap, frame="world")
    with pytest.raises(ValueError, match="applies to"):
        faults.other_frame(cap, frame="flange")  # eye-in-hand only


@pytest.mark.parametrize("scale,offset_m", [(1.03, 0.0), (0.97, 0.0), (1.0, 0.02)])
def test_depth_bias_re_renders_the_same_view(scale, offset_m):
    sim = _sim("eye-to-hand", 1000)
    cap = faults.depth_bias(sim, np.random.default_rng(0), scale=scale, offset_m=offset_m)
    assert cap.meta["noise"]["depth_scale"] == scale
    assert cap.meta["noise"]["depth_offset_m"] == offset_m
    z0, z1 = np.median(sim.capture.points_cam[:, 2]), np.median(cap.points_cam[:, 2])
    assert z1 == pytest.approx(scale * z0 + offset_m, rel=0.01)
    np.testing.assert_array_equal(cap.joints_rad, sim.capture.joints_rad)


def test_tcp_faults_exact(no_capture_checks):
    sim = _sim("eye-in-hand", 1000)
    cap, rng = sim.capture, np.random.default_rng(0)
    F = get_robot("ur5e").fk(cap.joints_rad)
    mm = faults.tcp_position_mm(cap).tcp_pose
    np.testing.assert_allclose(mm[:3], 1000 * F[:3, 3], rtol=1e-12)
    deg = faults.tcp_rotation_deg(cap).tcp_pose
    np.testing.assert_allclose(deg[3:], np.degrees(cap.tcp_pose[3:]), rtol=1e-9)
    tool = transform_from_ur_pose(faults.tcp_tool_offset(cap).tcp_pose)
    np.testing.assert_allclose((invert_transform(F) @ tool)[:3, 3], [0, 0, 0.15], atol=1e-9)
    other = faults.tcp_other_pose(cap, rng)
    np.testing.assert_array_equal(other.joints_rad, cap.joints_rad)
    assert np.linalg.norm(transform_from_ur_pose(other.tcp_pose)[:3, 3] - F[:3, 3]) > 0.01


def test_joint_offset_exact(no_capture_checks):
    cap = _sim("eye-to-hand", 1000).capture
    for joint, deg in ((0, 90.0), (0, 10.0), (1, 20.0)):
        out = faults.joint_offset(cap, joint=joint, offset_deg=deg)
        d = out.joints_rad - cap.joints_rad
        d[joint] = (d[joint] + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(d, np.radians(deg) * (np.arange(6) == joint), atol=1e-12)
        np.testing.assert_allclose(transform_from_ur_pose(out.tcp_pose),
                                   get_robot("ur5e").fk(out.joints_rad), atol=1e-9)
    kept = faults.joint_offset(cap, offset_deg=90.0, tcp="true")
    np.testing.assert_allclose(kept.tcp_pose, cap.tcp_pose, atol=1e-12)
    assert kept.joints_rad[0] != cap.joints_rad[0]


def test_joints_other_moment_exact(no_capture_checks):
    cap = _sim("eye-to-hand", 1000).capture
    out = faults.joints_other_moment(cap, np.random.default_rng(3))
    again = faults.joints_other_moment(cap, np.random.default_rng(3))
    np.testing.assert_array_equal(out.joints_rad, again.joints_rad)  # seeded
    assert np.max(np.abs(out.joints_rad - cap.joints_rad)) > np.radians(5)
    np.testing.assert_allclose(transform_from_ur_pose(out.tcp_pose),
                               get_robot("ur5e").fk(out.joints_rad), atol=1e-9)
    np.testing.assert_array_equal(out.points_cam, cap.points_cam)
    with pytest.raises(ValueError, match="applies to"):
        faults.joints_other_moment(_sim("eye-in-hand", 1000).capture, np.random.default_rng(0))


def test_fault_set_labels_and_subsets():
    cases = list(faults.fault_set(["eye-to-hand"], [1000], ["mirrored", "tcp_position_mm"]))
    assert [(c.name, c.mode, c.seed) for c in cases] == [
        ("clean", "eye-to-hand", 1000), ("mirrored", "eye-to-hand", 1000)]
    with pytest.raises(ValueError, match="unknown fault"):
        list(faults.fault_set(["eye-to-hand"], [1000], ["nope"]))


def test_fault_set_of_another_cell_keeps_its_camera_and_noise():
    """A fault set of another simulated cell (benchmarks/faults.py --camera/--noise-scale):
    the depth fault re-renders through that cell's camera, not the default one."""
    cam, noise = CameraModel(width=320, height=240, hfov_deg=80.0, vfov_deg=56.0), \
        NoiseModel().scaled(1.5)
    clean, biased = faults.fault_set(["eye-to-hand"], [1000], ["depth_scale_1.03"],
                                     noise=noise, camera=cam)
    assert clean.capture.meta["camera"]["width"] == 320
    assert clean.capture.meta["noise"]["sigma_mm_at_0p5"] == pytest.approx(1.5)
    assert biased.capture.meta["noise"]["depth_scale"] == 1.03
    assert biased.capture.meta["noise"]["sigma_mm_at_0p5"] == pytest.approx(1.5)
    # the same view through the same 320x240 camera: about as many points, not the
    # default 640x480 camera's ~4x
    n0, n1 = len(clean.capture.points_cam), len(biased.capture.points_cam)
    assert 0.8 < n1 / n0 < 1.25, (n0, n1)
    assert n0 <= cam.width * cam.height


def test_eye_to_hand_without_tcp_pose_is_flagged_as_theta1_unchecked():
    """Without tcp_pose the cloud checks θ1 only modulo the base's 90° symmetry: the +90°
    fault is flagged by that gate (wrong X, 90° off, otherwise trusted), a clean capture is
    flagged for the same single reason, and require_tcp_pose=False trusts joints_rad."""
    from dataclasses import replace

    from lrbo_lib.config import CalibrationConfig

    source = _sim("eye-to-hand", 1000)
    bad = FAULTS["theta1_+90deg_no_tcp"][0](source, _rng("theta1_+90deg_no_tcp", 1000))
    assert bad.tcp_pose is None
    r = lrbo_lib.calibrate_capture(bad)
    assert r.error["rotation_deg"] > 80.0
    assert not r.ok and r.quality["reason"].startswith("no tcp_pose: θ1 in joints_rad")
    trusting = lrbo_lib.calibrate_capture(bad, CalibrationConfig().replace(require_tcp_pose=False))
    assert trusting.ok  # what the gate catches: with it off the 90° wrong X passes
    clean = replace(source.capture, tcp_pose=None)
    r = lrbo_lib.calibrate_capture(clean)
    assert not r.ok and r.quality["reason"].startswith("no tcp_pose")
    assert "require_tcp_pose: false" in r.quality["reason"]
    assert r.error["rotation_deg"] < 1.0 and r.error["translation_mm"] < 5.0
    # eye-in-hand does not need it: the flange pose and the fitted base turn together
    eih = replace(_sim("eye-in-hand", 1000).capture, tcp_pose=None)
    assert lrbo_lib.calibrate_capture(eih).ok


@pytest.mark.xfail(strict=True, raises=AssertionError, reason="eye-in-hand: a wrist (θ4-θ6) read at another moment, "
                   "with a consistent tcp_pose, is invisible in one capture (known limitation; "
                   "several captures outvote it)")
def test_eye_in_hand_wrist_from_another_moment_is_not_seen_in_one_capture():
    from dataclasses import replace

    from lrbo_lib.transforms import ur_pose_from_transform

    cap = _sim("eye-in-hand", 1000).capture
    q = cap.joints_rad + np.array([0, 0, 0, 0.4, -0.3, 0.5])
    bad = replace(cap, joints_rad=q, tcp_pose=ur_pose_from_transform(get_robot("ur5e").fk(q)))
    r = lrbo_lib.calibrate_capture(bad)
    if not (r.error["translation_mm"] > 5.0 or r.error["rotation_deg"] > 1.0):
        raise RuntimeError(f"the fault left X right ({r.error}): the test no longer tests it")
    assert not r.ok  # fails today: reported ok


def test_predicted_error_gate_is_tighter_where_the_depth_correction_was_applied():
    """Found by benchmarks/depth_faults_wide.py: a 0.98 depth scale on the noisy third
    camera, corrected to 0.9842 (3 sigma off), gave X 5.6 mm off with a predicted 2.84 mm,
    reported ok under the 3.0 mm gate. Corrected results are gated at 2.5 mm."""
    from lrbo_lib.config import GateConfig
    from lrbo_lib.quality import gate_predicted_error

    g = GateConfig()
    pred = {"rotation_deg": 0.2, "translation_mm": 2.8}
    for corrected in (False, True):  # 2.5 mm both ways since 2026-12-24, stop 35
        assert "2.8 mm" in gate_predicted_error(pred, g, corrected=corrected)
        assert gate_predicted_error({**pred, "translation_mm": 2.4}, g,
                                    corrected=corrected) == ""
    # a looser uncorrected limit never loosens the corrected one
    loose = GateConfig(max_predicted_translation_mm=3.0)
    assert gate_predicted_error(pred, loose) == ""
    msg = gate_predicted_error(pred, loose, corrected=True)
    assert "2.8 mm" in msg and "limits 0.3 deg / 2.5 mm with the depth correction applied" in msg
    # the reason names the range as the likely cause only for a far camera
    far = gate_predicted_error({**pred, "translation_mm": 3.7}, g, range_m=1.19)
    assert "the base is 1.19 m from the camera" in far and "capture from closer" in far
    assert "combine several captures with the arm in a different pose" in far
    assert "capture from closer" not in gate_predicted_error(
        {**pred, "translation_mm": 3.7}, g, range_m=0.8)
    assert gate_predicted_error({**pred, "translation_mm": 2.4}, g, range_m=1.19) == ""
    tight = g.__class__(max_predicted_translation_mm=2.0)  # a user's tighter general limit
    assert "limits 0.3 deg / 2.0 mm with the depth correction applied" in \
        gate_predicted_error({**pred, "translation_mm": 2.2}, tight, corrected=True)

    cell = {"noise": NoiseModel().scaled(2.0),
            "camera": CameraModel(width=640, height=400, hfov_deg=70.0, vfov_deg=45.0)}
    sim = simulate_capture("ur5e", "eye-to-hand", 7103, **cell)
    # the rng of that case: its index in depth_faults_wide.TABLE is 1
    r = lrbo_lib.calibrate_capture(faults.depth_bias(sim, np.random.default_rng([7103, 1]),
                                                     scale=0.98))
    assert r.quality["depth_correction_applied"] is True
    assert r.error["translation_mm"] > 5.0  # the correction left X wrong
    assert 2.5 < r.quality["predicted_error"]["translation_mm"] <= 3.0
    assert not r.ok and "with the depth correction applied" in r.quality["reason"]
    clean = lrbo_lib.calibrate_capture(sim.capture)
    assert clean.quality["depth_correction_applied"] is False
    assert clean.error["translation_mm"] < 1.5  # right; since the left-out offset's move
    # counts in the prediction it stands at 3.1 mm, flagged by that alone, not by the 2.5 mm
    # limit of corrected results
    assert clean.ok or clean.quality["reason"].startswith("predicted error of X too large")
    assert "with the depth correction applied" not in clean.quality["reason"]


def test_scale_and_offset_that_cancel_on_a_pedestal_are_not_trusted():
    """Found on the simulated pedestal cell (benchmarks/faults.py --mount pedestal): a 1%
    scale with a -9 mm offset nearly cancels at the base's range, the offset is left out,
    the scale alone is within its uncertainty, and X was 5.8 mm off with 2.5 mm predicted,
    reported ok. Leaving the offset out moved X by 4.4 mm: that move now counts in the
    predicted error, and the result is flagged. (The mechanism on the fit as found, without
    the forearm; with it, the default, the two nearly cancel in the fit too, and the
    result is flagged as ambiguous.)"""
    from lrbo_lib.calibration import calibrate_capture
    from lrbo_lib.config import CalibrationConfig

    case = next(c for c in faults.fault_set(["eye-to-hand"], [8006],
                                            ["depth_scale_1.01_offset_-9mm"], mount="pedestal")
                if c.name != "clean")
    default = calibrate_capture(case.capture)
    assert not default.ok or (default.error["rotation_deg"] < 1.0
                              and default.error["translation_mm"] < 5.0)
    res = calibrate_capture(case.capture, CalibrationConfig().replace(fit_forearm=False))
    q = res.quality
    assert q["depth_correction"].startswith("not applied (within its uncertainty")
    assert "leaving the offset out moved X by" in q["depth_correction"]
    shift = q["depth_selection_shift"]["translation_mm"]
    assert shift > 3.0
    assert q["predicted_error"]["translation_mm"] >= shift
    right = res.error["rotation_deg"] < 1.0 and res.error["translation_mm"] < 5.0
    assert not right and not res.ok
    assert "predicted error of X too large" in q["reason"]


def test_theta1_three_degrees_off_at_range_on_cell_d_is_flagged():
    """Cell D (848x480 camera, 87 x 58 deg, depth noise x1.25), eye-to-hand seed 5009, base
    1.18 m away, θ1 claimed 3 deg off: with the forearm in the fit it was 51 mm off and
    trusted (predicted 2.1 mm) until ``base_yaw_sigmas`` 4.5, where its base-link yaw,
    2.5 deg at sigma 0.54 deg, is 4.6 sigma: the thinnest margin of the fault sets."""
    camera = CameraModel(width=848, height=480, hfov_deg=87.0, vfov_deg=58.0)
    case = next(c for c in faults.fault_set(["eye-to-hand"], [5009], ["theta1_+3deg"],
                                            noise=NoiseModel().scaled(1.25), camera=camera)
                if c.name == "theta1_+3deg")
    row = faults.evaluate_case(case, roundtrip=False)
    assert row["outcome"] in ("flagged", "corrected"), row["outcome"]
    if row["outcome"] == "flagged":
        assert "θ1" in row["quality"]["reason"]
