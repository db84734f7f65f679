"""JSON output of results: NumPy values and tuples to JSON types, NaN/inf to null, and
4x4 matrices written as four rows."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["json_safe", "json_dumps"]


def json_safe(obj):
    """Recursively convert numpy values and tuples to JSON types; NaN/inf become None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_dumps(obj, indent: int = 2, _level: int = 0) -> str:
    """``json.dumps`` of a :func:`json_safe` object, with flat lists of scalars on one line
    (so 4x4 matrices read as four rows). Raises ValueError on NaN/inf."""
    pad, inner = " " * (indent * _level), " " * (indent * (_level + 1))
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{inner}{json.dumps(str(k))}: {json_dumps(v, indent, _level + 1)}"
                 for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list):
        if all(not isinstance(v, (dict, list)) for v in obj):
            return json.dumps(obj, allow_nan=False)
        items = [inner + json_dumps(v, indent, _level + 1) for v in obj]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(obj, allow_nan=False)
