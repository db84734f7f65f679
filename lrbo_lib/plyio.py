"""Reading the vertex ``x, y, z`` of a PLY file, with a point cap checked before the body.

:func:`read_ply_xyz` parses the header first, refuses a vertex count above ``max_points``
(:class:`PlyTooLargeError`) before any of the body is read, and then insists that the body
holds exactly what the header declares: a binary body shorter or longer than the declared
rows, or an ASCII body with fewer or more rows, is an error, never a silent truncation.
ASCII, binary little-endian and binary big-endian files are read. Every failure is a
:class:`PlyError` (a ``ValueError``) with a one-line message; the caller names the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["PlyError", "PlyTooLargeError", "read_ply_header", "read_ply_xyz"]

PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
             "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
             "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
             "double": "f8", "float64": "f8"}
MAX_HEADER_BYTES = 1 << 20  # a PLY header is a few hundred bytes; 1 MiB without end_header is not one


class PlyError(ValueError):
    """The file is not a readable PLY point cloud (the message says why, in one line)."""


class PlyTooLargeError(PlyError):
    """The header declares more vertices than the cap; ``count`` and ``limit`` say how many."""

    def __init__(self, count: int, limit: int):
        super().__init__(f"{count} vertices, more than the limit of {limit}")
        self.count, self.limit = count, limit


def read_ply_header(path) -> dict:
    """The parsed header of a PLY file, read without its body.

    Returns
    -------
    dict
        ``format`` ("ascii", "binary_little_endian" or "binary_big_endian"), ``elements``
        (``[name, count, [(property, numpy type code or None for a list)]]`` in file
        order), ``body_start`` (byte offset of the body) and ``vertex`` (index of the
        vertex element).
    """
    with open(path, "rb") as fh:
        head = fh.read(MAX_HEADER_BYTES)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise PlyError("no PLY header")
    nl = head.find(b"\n", end)
    body_start = nl + 1 if nl >= 0 else len(head)
    try:
        lines = head[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise PlyError("the PLY header is not ASCII text") from None
    fmt, elements = None, []
    for line in lines[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3:
            try:
                count = int(tok[2])
            except ValueError:
                raise PlyError(f"element {tok[1]!r} has a non-integer count {tok[2]!r}") from None
            if count < 0:
                raise PlyError(f"element {tok[1]!r} has a negative count {count}")
            elements.append([tok[1], count, []])
        elif tok[0] == "property" and elements and len(tok) >= 3:
            if tok[1] == "list":
                elements[-1][2].append((tok[-1], None))
            elif tok[1] in PLY_TYPES:
                elements[-1][2].append((tok[2], PLY_TYPES[tok[1]]))
            else:
                raise PlyError(f"unknown PLY property type {tok[1]!r}")
        else:
            raise PlyError(f"malformed PLY header line {line.strip()[:60]!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PlyError(f"unknown PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise PlyError("no vertex element")
    vi = names.index("vertex")
    if not {"x", "y", "z"} <= {p for p, _ in elements[vi][2]}:
        raise PlyError("vertex element lacks x, y, z")
    return {"format": fmt, "elements": elements, "body_start": body_start, "vertex": vi}


def _read_ascii(data: bytes, elements, vi) -> np.ndarray:
    _, count, props = elements[vi]
    try:
        rows = [r for r in data.decode("ascii").splitlines() if r.strip()]
    except UnicodeDecodeError:
        raise PlyError("the ASCII PLY body is not ASCII text") from None
    skip = sum(e[1] for e in elements[:vi])
    n_declared = sum(e[1] for e in elements)
    if len(rows) < n_declared:
        raise PlyError(f"the ASCII body has {len(rows)} rows but the header declares "
                       f"{n_declared} (truncated file?)")
    if len(rows) > n_declared:
        raise PlyError(f"the ASCII body has {len(rows)} rows but the header declares "
                       f"{n_declared} (the vertex count in the header is wrong)")
    table = [r.split() for r in rows[skip:skip + count]]
    if any(len(t) != len(props) for t in table):
        bad = next(i for i, t in enumerate(table) if len(t) != len(props))
        raise PlyError(f"vertex row {bad} has {len(table[bad])} values, "
                       f"{len(props)} properties declared")
    try:
        values = np.array(table, dtype=np.float64).reshape(count, len(props))
    except ValueError:
        raise PlyError("the ASCII vertex rows hold values that are not numbers") from None
    cols = [p for p, _ in props]
    return values[:, [cols.index(c) for c in "xyz"]]


def read_ply_xyz(path, *, max_points: int | None = None) -> np.ndarray:
    """(N, 3) float64 vertex x, y, z of the PLY file ``path``, in the file's units.

    Parameters
    ----------
    path : str or Path
    max_points : int or None
        Refuse (:class:`PlyTooLargeError`) a header that declares more vertices, before
        the body is read. None: no cap.

    Raises
    ------
    PlyError
        For a missing or malformed header, unsupported layout, or a body whose length
        disagrees with the header (shorter or longer).
    """
    path = Path(path)
    h = read_ply_header(path)
    fmt, elements, vi = h["format"], h["elements"], h["vertex"]
    count, props = elements[vi][1], elements[vi][2]
    if max_points is not None and count > max_points:
        raise PlyTooLargeError(count, int(max_points))
    with open(path, "rb") as fh:
        fh.seek(h["body_start"])
        if fmt == "ascii":
            return _read_ascii(fh.read(), elements, vi)
        if any(dt is None for e in elements[:vi + 1] for _, dt in e[2]):
            raise PlyError("list properties before or in the vertex element are not supported")
        order = "<" if fmt == "binary_little_endian" else ">"
        offset = sum(e[1] * np.dtype([(p, order + dt) for p, dt in e[2]]).itemsize
                     for e in elements[:vi])
        dtype = np.dtype([(p, order + dt) for p, dt in props])
        need = offset + count * dtype.itemsize
        body = path.stat().st_size - h["body_start"]
        after = elements[vi + 1:]
        fixed_after = all(dt is not None for e in after for _, dt in e[2])
        if fixed_after:
            need_all = need + sum(e[1] * np.dtype([(p, order + dt) for p, dt in e[2]]).itemsize
                                  for e in after)
        if body < need:
            raise PlyError(f"the binary body has {body} bytes but the header declares {count} "
                           f"vertices of {dtype.itemsize} bytes (truncated file?)")
        if fixed_after and body > need_all:
            raise PlyError(f"the binary body has {body} bytes, {body - need_all} more than the "
                           f"header declares ({count} vertices of {dtype.itemsize} bytes); "
                           "the vertex count in the header is wrong")
        fh.seek(h["body_start"] + offset)
        raw = fh.read(count * dtype.itemsize)
    if [p for p, _ in props] == ["x", "y", "z"] and len({dt for _, dt in props}) == 1:
        flat = np.frombuffer(raw, dtype=order + props[0][1], count=3 * count)
        return flat.reshape(count, 3).astype(np.float64)  # the common xyz-only layout, fast
    v = np.frombuffer(raw, dtype=dtype, count=count)
    return np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
