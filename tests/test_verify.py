"""lrbo_lib.verify and ``lrbo verify`` on simulated captures of the hemisphere and the
cuboid (SIMULATED): a good calibration passes, a perturbed one is flagged, bad input is
refused with a clear message."""

import json

import numpy as np
import pytest

from lrbo_lib import save_capture
from lrbo_lib.accuracy import extract_object
from lrbo_lib.cli import main
from lrbo_lib.evaluation.reconstruction_accuracy import perturb
from lrbo_lib.sim import objects
from lrbo_lib.sim.poses import random_flange_camera_mount
from lrbo_lib.verify import load_calibration, parse_object, verify_captures

X_TRUE = random_flange_camera_mount(np.random.default_rng(11))


def _captures(spec, n, seed):
    rig = objects.object_rig(spec, X_TRUE)
    rng = np.random.default_rng(seed)
    qs = objects.plan_views(rig, n, rng)
    return [objects.object_capture(rig, objects.scan_view(rig, q, rng)[0]) for q in qs]


@pytest.fixture(scope="module")
def spheres():
    caps = _captures(objects.HEMISPHERE, 5, 21)
    return caps, [extract_object(c.points_cam, "sphere") for c in caps]


@pytest.fixture(scope="module")
def planes():
    caps = _captures(objects.CUBOID, 5, 22)
    return caps, [extract_object(c.points_cam, "plane") for c in caps]


def test_sphere_good_passes_perturbed_flagged_with_the_error_estimated(spheres):
    caps, idx = spheres
    good = verify_captures(caps, X_TRUE, "eye-in-hand", "sphere", radius_m=0.075)
    assert good.ok and good.frame == "base" and len(good.per_capture) == 5
    assert good.spread["dc_max_mm"] < 1.0 and abs(good.spread["radius_mean_mm"] - 75) < 1
    assert good.implied["error_at_object_mm_at_least"] == 0.0
    bad = verify_captures(caps, perturb(X_TRUE, "trans_3mm_x"), "eye-in-hand", "sphere",
                          object_index=idx)
    assert not bad.ok and "CALIBRATION ERROR LIKELY" in bad.verdict
    assert bad.implied["error_at_object_mm_estimate"] == pytest.approx(3.0, abs=0.6)
    assert bad.implied["error_at_object_mm_at_least"] > 0.3
    rot = verify_captures(caps, perturb(X_TRUE, "rot_1deg_y"), "eye-in-hand", "sphere",
                          object_index=idx)
    assert not rot.ok and rot.spread["dc_rms_mm"] > 3.0


def test_plane_sees_tilt_not_translation_along_its_normal_alone(planes):
    caps, idx = planes
    good = verify_captures(caps, X_TRUE, "eye-in-hand", "plane", object_index=idx)
    assert good.ok and good.spread["normal_spread_deg"] < 0.4
    bad = verify_captures(caps, perturb(X_TRUE, "rot_1deg_x"), "eye-in-hand", "plane",
                          object_index=idx)
    assert not bad.ok, bad.verdict
    assert bad.spread != good.spread
    assert bad.implied["rotation_error_deg_estimate"] == pytest.approx(1.0, abs=0.35)
    assert "yaw" in bad.implied["note"]


def test_static_captures_are_reported_as_noise_only(spheres):
    caps, idx = spheres
    same = [caps[0]] * 3
    r = verify_captures(same, X_TRUE, "eye-in-hand", "sphere", object_index=[idx[0]] * 3)
    assert r.ok and any("one robot pose" in n for n in r.notes)


def test_refusals(spheres):
    caps, idx = spheres
    with pytest.raises(ValueError, match="at least 3 captures"):
        verify_captures(caps[:2], X_TRUE, "eye-in-hand", "sphere")
    with pytest.raises(ValueError, match="captures are eye-in-hand but the calibration is "
                                         "eye-to-hand"):
        verify_captures(caps, X_TRUE, "eye-to-hand", "sphere", object_index=idx)
    scaled = X_TRUE.copy()
    scaled[:3, :3] *= 1.02
    with pytest.raises(ValueError, match="rotation block"):
        verify_captures(caps, scaled, "eye-in-hand", "sphere", object_index=idx)
    with pytest.raises(ValueError, match="sphere:RADIUS_M"):
        parse_object("cube")
    with pytest.raises(ValueError, match="in metres"):
        parse_object("sphere:75")
    assert parse_object("Sphere:0.075") == ("sphere", 0.075) and parse_object("plane")[0] == "plane"


def test_load_calibration_refusals(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_calibration(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a JSON result"):
        load_calibration(tmp_path / "bad.json")
    (tmp_path / "nomode.json").write_text(json.dumps({"T_flange_cam": np.eye(4).tolist()}))
    with pytest.raises(ValueError, match="no valid 'mode'"):
        load_calibration(tmp_path / "nomode.json")
    (tmp_path / "failed.json").write_text(json.dumps({"mode": "eye-in-hand",
                                                      "T_flange_cam": None}))
    with pytest.raises(ValueError, match="calibration failed"):
        load_calibration(tmp_path / "failed.json")


def _folders(caps, root):
    return [str(save_capture(c, root / f"cap_{i}")) for i, c in enumerate(caps)]


def _result(path, X, mode="eye-in-hand", **extra):
    key = "T_flange_cam" if mode == "eye-in-hand" else "T_base_cam"
    path.write_text(json.dumps({"mode": mode, key: np.asarray(X).tolist(),
                                "quality": {"ok": True}, **extra}))
    return str(path)


def test_cli_verify_good_and_perturbed(spheres, tmp_path, capsys):
    caps, _ = spheres
    folders = _folders(caps[:4], tmp_path)
    good = _result(tmp_path / "good.json", X_TRUE)
    out_json = tmp_path / "report" / "verify.json"
    assert main(["verify", *folders, "--calibration", good, "--object", "sphere:0.075",
                 "--json", str(out_json)]) == 0
    text = capsys.readouterr().out
    assert "consistent" in text and "SIMULATED" in text and "dc_max_mm" in text
    rep = json.loads(out_json.read_text())
    assert rep["ok"] is True and rep["simulated"] is True and len(rep["per_capture"]) == 4
    bad = _result(tmp_path / "bad.json", perturb(X_TRUE, "trans_3mm_y"))
    assert main(["verify", *folders, "--calibration", bad, "--object", "sphere:0.075"]) == 3
    assert "FLAGGED" in capsys.readouterr().out


def test_cli_verify_refuses_mismatches(spheres, tmp_path, capsys):
    caps, _ = spheres
    folders = _folders(caps[:3], tmp_path)
    cases = [
        (_result(tmp_path / "e2h.json", X_TRUE, mode="eye-to-hand"), "sphere:0.075",
         "is eye-to-hand but the captures are eye-in-hand"),
        (_result(tmp_path / "ur3e.json", X_TRUE, robot="ur3e"), "sphere:0.075",
         "for robot 'ur3e'"),
        (_result(tmp_path / "ok.json", X_TRUE), "cube", "--object must be"),
    ]
    for cal, obj, msg in cases:
        assert main(["verify", *folders, "--calibration", cal, "--object", obj]) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("\n") == 1
    assert main(["verify", *folders, "--calibration", str(tmp_path / "ok.json"), "--object",
                 "plane", "--crop", "1,2,3"]) == 2
    assert "--crop needs 6 numbers" in capsys.readouterr().err


def _flange_sphere_captures(X_base_cam, n=5, seed=3, radius=0.075):
    """Eye-to-hand: a sphere 12 cm out on the flange seen by a fixed camera; the visible
    cap of its surface with 0.3 mm noise (synthetic clouds, SIMULATED)."""
    from lrbo_lib.capture import Capture
    from lrbo_lib.robots import get_robot
    from lrbo_lib.transforms import invert_transform, transform_points

    rng = np.random.default_rng(seed)
    robot = get_robot("ur5e")
    eye = X_base_cam[:3, 3]
    caps = []
    for _ in range(n):
        q = np.radians([0, -100, 80, -70, -90, 0]) + rng.uniform(-0.35, 0.35, 6)
        c = transform_points(robot.fk(q), np.array([[0.0, 0.0, 0.12]]))[0]
        d = rng.normal(size=(6000, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d = d[d @ (eye - c) / np.linalg.norm(eye - c) > 0.3]
        P = transform_points(invert_transform(X_base_cam), c + radius * d)
        caps.append(Capture(P + rng.normal(scale=3e-4, size=P.shape), "ur5e", "eye-to-hand",
                            q, meta={"simulated": True}))
    return caps


def test_eye_to_hand_verify_passes_the_true_camera_and_flags_a_moved_one():
    from lrbo_lib.sim.poses import look_at

    X = look_at([0.9, 0.6, 0.7], [0.35, 0.0, 0.35])  # T_base_cam
    caps = _flange_sphere_captures(X)
    idx = [np.arange(len(c.points_cam)) for c in caps]
    good = verify_captures(caps, X, "eye-to-hand", "sphere", radius_m=0.075, object_index=idx)
    assert good.ok and good.frame == "flange"
    assert good.to_dict()["object"] == "sphere" and len(good.per_capture) == 5
    moved = X.copy()
    moved[:3, 3] += [0.004, -0.003, 0.0]  # 5 mm
    bad = verify_captures(caps, moved, "eye-to-hand", "sphere", radius_m=0.075,
                          object_index=idx)
    assert not bad.ok, bad.verdict
    assert bad.spread != good.spread
