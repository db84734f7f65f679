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
