"""The result file of ``lrbo calibrate --out``: checked before the work, written atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["check_out", "write_atomic"]


def check_out(out, inputs) -> Path:
    """``--out`` checked before any work: not a folder, not an input file nor inside an
    input capture folder, and its folder exists (or can be created) and is writable.
    Raises ValueError (exit 2) with one line; returns the path."""
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a folder; give a file name such as result.json")
    target = out.resolve()
    for given in inputs:
        src = Path(given).resolve()
        if target == src:
            raise ValueError(f"--out {out} is the input file {given}; the result would "
                             "overwrite it; write the result elsewhere")
        if src.is_dir() and src in target.parents:
            raise ValueError(f"--out {out} is inside the capture folder {given}; write the "
                             "result outside the capture folders")
    if out.exists() and not os.access(out, os.W_OK):
        raise ValueError(f"--out {out} exists and is not writable")
    parent = target.parent
    while not parent.exists():  # the nearest existing folder must let us create the rest
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"--out {out}: {parent} is not a folder, so {out.parent} cannot be "
                         "created")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out}: the folder {parent} is not writable")
    return out


def write_atomic(out: Path, text: str) -> None:
    """Write ``text`` to a temporary file next to ``out`` and rename it into place, so that
    a failed write never leaves a partial file nor corrupts an earlier result."""
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists():
        mode = out.stat().st_mode & 0o777
    else:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
