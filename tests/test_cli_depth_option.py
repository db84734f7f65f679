"""``lrbo calibrate --depth-scale``: auto | fixed | S[,OFFSET_MM] | an earlier result.json."""

import argparse
import json

import pytest

from lrbo_lib.cli.options import config_from_args


def _args(depth_scale):
    return argparse.Namespace(config=None, method=None, detector=None, device=None,
                              depth_scale=depth_scale)


def _result(tmp_path, ok=True, depth_model=None):
    path = tmp_path / "result.json"
    doc = {"quality": {"ok": ok},
           "depth_model": depth_model or {"scale": 1.021, "offset_m": -0.004,
                                          "estimated": True}}
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("text, scale, offset_m", [
    ("auto", "auto", 0.0), ("fixed", "fixed", 0.0), ("1.012", 1.012, 0.0),
    ("0.99,-3", 0.99, -0.003)])
def test_depth_scale_values(text, scale, offset_m):
    rc = config_from_args(_args(text)).registration
    assert rc.depth_scale == scale and rc.depth_offset_m == pytest.approx(offset_m)


def test_a_trusted_result_is_reused(tmp_path):
    rc = config_from_args(_args(str(_result(tmp_path)))).registration
    assert rc.depth_scale == pytest.approx(1.021) and rc.depth_offset_m == pytest.approx(-0.004)


def test_an_untrusted_result_is_not_reused(tmp_path):
    with pytest.raises(ValueError, match="not trusted"):
        config_from_args(_args(str(_result(tmp_path, ok=False))))


@pytest.mark.parametrize("doc, words", [
    ({"quality": {"ok": True}}, "no depth_model"),
    ([1, 2], "no depth_model"),
    ({"depth_model": {"scale": 1.0, "offset_m": 0.0}}, "not trusted")])
def test_results_without_a_usable_depth_model(tmp_path, doc, words):
    path = tmp_path / "r.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=words):
        config_from_args(_args(str(path)))


@pytest.mark.parametrize("text", ["1.0,2,3", "big", "missing.json"])
def test_bad_depth_scale_text(text):
    with pytest.raises(ValueError, match="depth-scale"):
        config_from_args(_args(text))


def test_calibrate_with_a_wrong_held_depth_model_exits_untrusted(tmp_path, capsys):
    """End to end: a SIMULATED capture of a camera whose depths read 3% long, calibrated
    with ``--depth-scale fixed`` (a perfect camera assumed): exit 3 (untrusted), and the
    output says that the held model disagrees with the base; with auto it is corrected."""
    from dataclasses import replace

    from lrbo_lib.capture import save_capture
    from lrbo_lib.cli import main
    from lrbo_lib.sim import NoiseModel
    from lrbo_lib.sim.cell import simulate_capture

    cap = simulate_capture("ur5e", "eye-in-hand", 1004,
                           noise=replace(NoiseModel(), depth_scale=1.03)).capture
    folder = save_capture(cap, tmp_path / "capture")
    rc = main(["calibrate", str(folder), "--depth-scale", "fixed", "--out",
               str(tmp_path / "fixed.json")])
    out = capsys.readouterr().out
    assert rc == 3 and "disagrees with the base geometry" in out
    assert "depth model held, checked against the base: disagrees" in out
    doc = json.loads((tmp_path / "fixed.json").read_text())
    assert doc["quality"]["ok"] is False and doc["depth_model"]["scale"] == 1.0
    assert abs(doc["quality"]["depth_scale"] - 1.03) < 0.002  # the camera's, for reuse
    assert main(["calibrate", str(folder), "--out", str(tmp_path / "auto.json")]) == 0
