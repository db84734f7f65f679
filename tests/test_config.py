"""lrbo_lib.config: the frozen, typed pipeline configuration, its files, and the promise that
a result JSON can be re-run with the configuration it records (``lrbo calibrate --config
result.json``). Calibration runs use simulated captures."""

import dataclasses
import json

import numpy as np
import pytest

from lrbo_lib.config import (
    DETECTORS,
    DEVICES,
    METHODS,
    CalibrationConfig,
    DetectionConfig,
    GateConfig,
    RegistrationConfig,
)

#: a configuration that differs from the defaults in every stage and in a nested tuple
CUSTOM = dict(method="learned", detector="geometric", min_fitness=0.3, max_circles=5,
              icp_final=((0.01, 12), (0.004, 8)), support_radius_m=(0.12, 0.3),
              device="auto")


def test_defaults_are_the_documented_pipeline():
    cfg = CalibrationConfig()
    assert cfg.method == cfg.registration.method == "yaw-search" == METHODS[0]
    assert cfg.detector == cfg.detection.detector == "learned" == DETECTORS[0]
    assert cfg.detection.device == cfg.registration.device == "cpu" and "cpu" in DEVICES
    assert isinstance(cfg.detection, DetectionConfig)
    assert isinstance(cfg.registration, RegistrationConfig)
    assert isinstance(cfg.gates, GateConfig)


def test_configs_are_frozen():
    cfg = CalibrationConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.gates.min_fitness = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.registration = RegistrationConfig()


def test_replace_routes_flat_names_to_their_stage():
    base = CalibrationConfig()
    cfg = base.replace(**CUSTOM)
    assert cfg.registration.method == "learned" and cfg.method == "learned"
    assert cfg.detection.detector == "geometric" and cfg.detector == "geometric"
    assert cfg.gates.min_fitness == 0.3 and cfg.detection.max_circles == 5
    assert cfg.registration.icp_final == ((0.01, 12), (0.004, 8))
    assert cfg.detection.device == cfg.registration.device == "auto"  # both network stages
    # nothing else moved, and the original is untouched
    assert cfg.gates.min_overlap == base.gates.min_overlap
    assert cfg.registration.max_roi_points == base.registration.max_roi_points
    assert base.method == "yaw-search" and base.gates.min_fitness == 0.2


def test_replace_with_an_unknown_name_raises_naming_it():
    with pytest.raises(ValueError, match="unknown configuration field 'min_fitnes'"):
        CalibrationConfig().replace(min_fitnes=0.3)


@pytest.mark.parametrize("override, match", [
    ({"method": "icp-only"}, "unknown method 'icp-only'; choose from yaw-search"),
    ({"detector": "magic"}, "unknown detector 'magic'; choose from learned, geometric"),
    ({"device": "gpu"}, "unknown device 'gpu'; choose from cpu, cuda, auto"),
])
def test_invalid_choices_raise(override, match):
    with pytest.raises(ValueError, match=match):
        CalibrationConfig().replace(**override)
    stage = "registration" if "method" in override else "detection"
    with pytest.raises(ValueError, match=match.split(";")[0]):
        CalibrationConfig(**{stage: dataclasses.replace(getattr(CalibrationConfig(), stage),
                                                        **override)})


@pytest.mark.parametrize("override", [
    {"min_fitness": float("nan")},  # fitness < nan is false: the gate would pass everything
    {"max_predicted_translation_mm": float("nan")},
    {"depth_check_mm": -1.0},
    {"min_roi_points": -5},
    {"support_radius_m": (0.1, -0.3)},
    {"icp_final": ((0.006, 30), (float("nan"), 30))},
])
def test_nan_or_negative_numbers_are_refused_naming_the_field(override):
    name = next(iter(override))
    with pytest.raises(ValueError, match=rf"\.{name} must be a number >= 0"):
        CalibrationConfig().replace(**override)


@pytest.mark.parametrize("override, match", [
    # a tolerance in mm, not m: the RMSE gate would pass every fit
    ({"max_inlier_rmse_m": 3.2}, r"max_inlier_rmse_m = 3.2 is not plausible.*3.2 mm is 0.0032"),
    ({"min_fitness": 20}, r"min_fitness = 20 is not plausible.*not a percentage \(20% is 0.2\)"),
    ({"min_overlap": 25.0}, r"min_overlap = 25.0 is not plausible"),
    ({"icp_final": ((6, 30), (3, 30))}, r"icp_final = .* is not plausible.*6 mm is 0.006"),
    ({"max_flange_cam_m": 300.0}, r"max_flange_cam_m = 300.0 is not plausible.*at most 20"),
    ({"max_standing_tilt_deg": 250.0}, r"max_standing_tilt_deg = 250.0.*at most 180"),
    ({"depth_scale": 1.0, "depth_offset_m": -15.0}, r"depth_offset_m = -15.0 is not plaus"),
])
def test_a_threshold_in_the_wrong_unit_is_refused_naming_the_field(override, match):
    with pytest.raises(ValueError, match=match):
        CalibrationConfig().replace(**override)


def test_plausible_values_at_the_edges_pass():
    cfg = CalibrationConfig().replace(min_fitness=1.0, max_inlier_rmse_m=0.1,
                                      icp_final=((0.1, 300),),  # iterations carry no unit
                                      max_base_yaw_fine_deg=float("inf"),  # gate off
                                      max_camera_range_m=20.0, max_axis_tilt_deg=180.0)
    assert cfg.registration.icp_final == ((0.1, 300),)


def test_a_negative_depth_offset_and_an_infinite_limit_are_allowed():
    cfg = CalibrationConfig().replace(depth_scale=1.01, depth_offset_m=-0.005,
                                      max_camera_range_m=float("inf"))
    assert cfg.registration.depth_offset_m == -0.005
    assert cfg.gates.max_camera_range_m == float("inf")


@pytest.mark.parametrize("text, field, said", [
    ("gates:\n  min_fitness: .nan\n", "min_fitness", ""),
    ("gates:\n  max_inlier_rmse_m: 3.2\n", "max_inlier_rmse_m", "mm"),  # mm given as m
])
def test_cli_bad_threshold_in_a_config_file_is_a_one_line_error(capture_folder, tmp_path,
                                                                capsys, text, field, said):
    from lrbo_lib.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    rc = main(["calibrate", str(capture_folder), "--config", str(bad)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0 and field in err and said in err


def test_the_old_keyword_constructor_is_gone():
    with pytest.raises(TypeError):
        CalibrationConfig(method="learned")


def test_to_dict_from_dict_round_trip():
    cfg = CalibrationConfig().replace(**CUSTOM)
    d = cfg.to_dict()
    assert set(d) == {"detection", "registration", "gates"}
    assert d["registration"]["icp_final"] == [[0.01, 12], [0.004, 8]]  # lists: JSON/YAML safe
    back = CalibrationConfig.from_dict(json.loads(json.dumps(d)))
    assert back == cfg and back.registration.icp_final == ((0.01, 12), (0.004, 8))
    assert CalibrationConfig.from_dict({}) == CalibrationConfig()  # missing keys: defaults
    assert CalibrationConfig.from_dict({"gates": {"min_fitness": 0.5}}).gates.min_fitness == 0.5


@pytest.mark.parametrize("doc, match", [
    ({"detektion": {}}, "unknown section.*detektion"),
    ({"gates": {"min_fitness": 0.3, "max_speed": 2}}, "config gates: unknown key.*max_speed"),
    ({"registration": {"methd": "icp"}}, "config registration: unknown key.*methd"),
    ({"gates": [1, 2]}, "config gates: expected a mapping, got list"),
    ([1, 2], "config: expected a mapping, got list"),
])
def test_from_dict_names_unknown_keys(doc, match):
    with pytest.raises(ValueError, match=match):
        CalibrationConfig.from_dict(doc)


def test_from_yaml_reads_yaml_and_result_json(tmp_path):
    y = tmp_path / "cfg.yaml"
    y.write_text("registration:\n  method: fpfh-ransac\n  icp_final: [[0.01, 10]]\n"
                 "gates:\n  min_overlap: 0.4\n")
    cfg = CalibrationConfig.from_yaml(y)
    assert cfg.method == "fpfh-ransac" and cfg.gates.min_overlap == 0.4
    assert cfg.registration.icp_final == ((0.01, 10),)
    assert cfg.detection == DetectionConfig()
    custom = CalibrationConfig().replace(**CUSTOM)
    res = tmp_path / "result.json"
    res.write_text(json.dumps({"mode": "eye-to-hand", "quality": {"ok": True},
                               "config": custom.to_dict()}))
    assert CalibrationConfig.from_yaml(res) == custom
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert CalibrationConfig.from_yaml(empty) == CalibrationConfig()


def test_from_yaml_errors_name_the_file_and_the_key(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such configuration file"):
        CalibrationConfig.from_yaml(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("gates:\n  min_fitnes: 0.3\n")
    with pytest.raises(ValueError, match=r"bad\.yaml: config gates: unknown key\(s\) min_fitnes"):
        CalibrationConfig.from_yaml(bad)
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("registration:\n  method: magic\n")
    with pytest.raises(ValueError, match=r"wrong\.yaml: unknown method 'magic'"):
        CalibrationConfig.from_yaml(wrong)


# ------------------------------------------------------------------ through the CLI
@pytest.fixture(scope="module")
def capture_folder(tmp_path_factory):
    from lrbo_lib.evaluation.harness import simulate_capture_folders

    out = tmp_path_factory.mktemp("cfgcap")
    (folder, _), = simulate_capture_folders("ur5e", "eye-to-hand", out, seed=2, count=1)
    return folder


def test_result_json_reruns_with_its_configuration(capture_folder, tmp_path, capsys):
    """``--out`` records the configuration; ``--config that_result.json`` runs it again:
    the same configuration and the same answer."""
    from lrbo_lib.cli import main

    y = tmp_path / "cfg.yaml"  # not the defaults: the geometric detector, stricter gates
    y.write_text("detection:\n  detector: geometric\ngates:\n  min_overlap: 0.3\n")
    first, second = tmp_path / "first.json", tmp_path / "second.json"
    assert main(["calibrate", str(capture_folder), "--config", str(y), "--out",
                 str(first)]) == 0
    doc1 = json.loads(first.read_text())
    expected = CalibrationConfig().replace(detector="geometric", min_overlap=0.3).to_dict()
    assert doc1["config"] == json.loads(json.dumps(expected))
    assert doc1["quality"]["detector"] == "geometric" and doc1["quality"]["ok"] is True
    assert main(["calibrate", str(capture_folder), "--config", str(first), "--out",
                 str(second)]) == 0
    doc2 = json.loads(second.read_text())
    assert doc2["config"] == doc1["config"]
    assert doc2["quality"]["detector"] == "geometric"
    np.testing.assert_allclose(doc2["T_base_cam"], doc1["T_base_cam"], atol=1e-12)
    # a command-line flag overrides the file
    third = tmp_path / "third.json"
    main(["calibrate", str(capture_folder), "--config", str(first), "--detector", "learned",
          "--out", str(third)])
    doc3 = json.loads(third.read_text())
    assert doc3["config"]["detection"]["detector"] == "learned"
    assert doc3["config"]["gates"] == doc1["config"]["gates"]
    capsys.readouterr()


def test_cli_bad_config_is_a_one_line_error(capture_folder, tmp_path, capsys):
    from lrbo_lib.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("gates:\n  max_speed: 3\n")
    rc = main(["calibrate", str(capture_folder), "--config", str(bad)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.count("\n") == 0
    assert err.startswith("lrbo: error: ") and "max_speed" in err and "bad.yaml" in err
