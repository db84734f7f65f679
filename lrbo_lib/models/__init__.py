"""Shipped network weights (package data) and the one checkpoint format.

A checkpoint is an uncompressed ``.npz`` file: every parameter as a named array plus
``__header__``, a JSON document (UTF-8 bytes) with

* ``format``: ``"lrbo-checkpoint"``; ``kind``: what the weights are for
  (``"detection-segmentation"``, ``"detection-score"``, ``"registration"``);
  ``version``: the layout version of that kind;
* ``hparams``: the hyper-parameters needed to rebuild the network (widths, voxel size);
* ``meta``: free-form provenance (robot, seed, epochs, training time).

Loading never unpickles: :func:`load_checkpoint` reads with ``allow_pickle=False`` and
refuses anything else, so a weights file cannot execute code. The networks are small
enough to run in NumPy (no torch import at inference); the trainers use torch and write
this format.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["MODELS_DIR", "weights_path", "save_checkpoint", "load_checkpoint",
           "CheckpointError", "torch_module", "resolve_device"]

MODELS_DIR = Path(__file__).resolve().parent
FORMAT = "lrbo-checkpoint"


class CheckpointError(ValueError):
    """A weights file that is not a valid lrbo checkpoint of the expected kind."""


def weights_path(name: str) -> Path:
    """Path of a shipped weights file, e.g. ``weights_path("detection_ur5e.npz")``."""
    return MODELS_DIR / name


def save_checkpoint(path, kind: str, arrays: dict, *, hparams: dict | None = None,
                    version: int = 1, meta: dict | None = None) -> Path:
    """Write ``arrays`` (name -> array-like) and a header to ``path`` (an ``.npz``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {"format": FORMAT, "kind": kind, "version": int(version),
              "hparams": hparams or {}, "meta": meta or {}}
    out = {k: np.asarray(v) for k, v in arrays.items()}
    if "__header__" in out:
        raise ValueError("'__header__' is reserved")
    for k, v in out.items():
        if v.dtype == object:
            raise ValueError(f"{k}: object arrays cannot be stored (no pickles)")
    out["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    with open(path, "wb") as f:
        np.savez(f, **out)
    return path


def load_checkpoint(path, kind: str, *, version: int = 1) -> tuple[dict, dict]:
    """Read a checkpoint: ``(header, arrays)``.

    Raises FileNotFoundError naming the file when it is missing, and
    :class:`CheckpointError` when it is not an lrbo checkpoint (a pickle, a torch file,
    an object array inside), is of another ``kind``, or has another layout ``version``.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such weights file")
    if not zipfile.is_zipfile(p):
        raise CheckpointError(f"{p}: not an lrbo checkpoint (.npz); pickled files "
                              "(torch .pt and the like) are refused")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except ValueError as e:  # an object array needs pickle
        raise CheckpointError(f"{p}: refused, it holds pickled data ({e})") from None
    except (OSError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"{p}: unreadable checkpoint ({e})") from None
    raw = sorted(k for k, v in arrays.items() if not isinstance(v, np.ndarray))
    if raw:  # np.load hands non-.npy zip members back as raw bytes (a pickle, say)
        raise CheckpointError(f"{p}: refused, member(s) {', '.join(raw)} are not .npy arrays")
    if "__header__" not in arrays:
        raise CheckpointError(f"{p}: no '__header__': not an lrbo checkpoint")
    try:
        header = json.loads(arrays.pop("__header__").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{p}: corrupt header ({e})") from None
    if header.get("format") != FORMAT:
        raise CheckpointError(f"{p}: format {header.get('format')!r}, expected {FORMAT!r}")
    if header.get("kind") != kind:
        raise CheckpointError(f"{p}: holds {header.get('kind')!r} weights, expected {kind!r}")
    if header.get("version") != version:
        raise CheckpointError(f"{p}: {kind} layout version {header.get('version')}, "
                              f"this lrbo reads version {version}")
    return header, arrays


def torch_module():
    """``torch``, imported on demand with a helpful message when it is missing."""
    try:
        import torch
    except ImportError as e:
        raise ImportError("this needs torch (training, or device='cuda'): "
                          "pip install torch==2.13.0") from e
    return torch


def resolve_device(device: str) -> str:
    """'cpu' or 'cuda' for a requested 'cpu' | 'cuda' | 'auto' (ValueError otherwise)."""
    if device == "cpu":
        return "cpu"
    if device not in ("cuda", "auto"):
        raise ValueError(f"device must be 'cpu', 'cuda' or 'auto', got {device!r}")
    try:
        torch = torch_module()
        has_cuda = bool(torch.cuda.is_available())
    except ImportError:
        if device == "auto":
            return "cpu"
        raise
    if device == "cuda" and not has_cuda:
        raise ValueError("device='cuda' but torch sees no CUDA device; use device='cpu'")
    return "cuda" if has_cuda else "cpu"
