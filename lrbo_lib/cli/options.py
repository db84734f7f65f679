"""Options of ``lrbo calibrate`` that build its configuration."""

from __future__ import annotations

import json
from pathlib import Path

from ..config import CalibrationConfig

__all__ = ["config_from_args"]


def config_from_args(args):
    """The configuration of ``calibrate``: --config FILE (YAML/JSON, or an earlier result),
    then --method / --detector / --device / --depth-scale when given on the command line."""
    cfg = CalibrationConfig.from_yaml(args.config) if args.config else CalibrationConfig()
    over = {k: v for k, v in (("method", args.method), ("detector", args.detector),
                              ("device", args.device)) if v is not None}
    if args.depth_scale is not None:
        over.update(_depth_option(args.depth_scale))
    return cfg.replace(**over) if over else cfg


def _depth_option(text: str) -> dict:
    """--depth-scale auto | fixed | S | S,OFFSET_MM | result.json (reuse its estimate)."""
    if text in ("auto", "fixed"):
        return {"depth_scale": text}
    p = Path(text)
    if p.suffix == ".json" or p.is_file():
        if not p.is_file():
            raise ValueError(f"--depth-scale {text}: no such result file")
        doc = json.loads(p.read_text())
        dm = doc.get("depth_model") if isinstance(doc, dict) else None
        if not isinstance(dm, dict) or "scale" not in dm:
            raise ValueError(f"--depth-scale {text}: the file holds no depth_model "
                             "(write one with lrbo calibrate --out)")
        quality = doc.get("quality")
        if not isinstance(quality, dict) or quality.get("ok") is not True:
            raise ValueError(f"--depth-scale {text}: that result is not trusted (quality.ok is "
                             f"{None if not isinstance(quality, dict) else quality.get('ok')}), "
                             "so its depth model is not reused; use auto, or a trusted result "
                             "of the same camera")
        return {"depth_scale": float(dm["scale"]), "depth_offset_m": float(dm["offset_m"])}
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) not in (1, 2):
        raise ValueError(f"--depth-scale must be auto, fixed, a scale such as 1.012, "
                         f"'SCALE,OFFSET_MM' or a result.json, got {text!r}")
    return {"depth_scale": parts[0], "depth_offset_m": parts[1] / 1000 if len(parts) == 2
            else 0.0}
