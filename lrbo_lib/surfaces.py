"""Exterior surface samples of a robot link (ray cast), with an on-disk cache.

The reference model of the registration and the detector's template are point samples
of the link meshes' outside surfaces: orthographic rays from ``n_views`` directions hit
only the exterior, so faces hidden inside the multi-part meshes are never sampled. Ray
casting takes about 1.8 s for the UR5e reference, so the samples are cached:

1. package data ``lrbo_lib/models/surfaces/<robot>.npz`` (the shipped UR5e surfaces,
   written by ``python scripts/build_surface_cache.py``), then
2. a user cache (``$LRBO_CACHE_DIR``, else ``$XDG_CACHE_HOME/lrbo``, else
   ``~/.cache/lrbo``), written after the first computation when possible.

Each entry is keyed by a SHA-256 of the mesh files' bytes, their placement in the link
frame and scale, the spacing, the number of views and :data:`ALGORITHM_VERSION`, so an
edited mesh or another robot never reads a stale sample. ``LRBO_NO_SURFACE_CACHE=1``
turns the cache off. Samples are stored as float32 (0.1 um at 1 m).
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["link_surface", "cached_array", "surface_key", "mesh_key", "write_cache_entry",
           "PACKAGE_CACHE_DIR", "ALGORITHM_VERSION"]

ALGORITHM_VERSION = 1
PACKAGE_CACHE_DIR = Path(__file__).resolve().parent / "models" / "surfaces"
_MEMORY: dict = {}
_KEYS: dict = {}


def _user_cache_dir() -> Path:
    if os.environ.get("LRBO_CACHE_DIR"):
        return Path(os.environ["LRBO_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "lrbo" / "surfaces"


def mesh_key(robot, links, tag: str) -> str:
    h = hashlib.sha256(f"v{ALGORITHM_VERSION}|{tag}".encode())
    for link in links:
        h.update(link.encode())
        for path, T, scale in robot.mesh_sources(link):
            h.update(Path(path).read_bytes())
            h.update(np.round(np.asarray(T, np.float64), 9).tobytes())
            h.update(f"{scale:.9f}".encode())
    return h.hexdigest()[:32]


def surface_key(robot, link: str, spacing_m: float, n_views: int) -> str:
    """Hex digest identifying the surface sample of ``link`` (see the module docstring)."""
    return mesh_key(robot, (link,), f"{spacing_m:.6f}|{n_views}")


def _read(path: Path, key: str, names=("points", "normals")):
    if not path.is_file() or not zipfile.is_zipfile(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if any(f"{key}_{n}" not in z.files for n in names):
                return None
            return tuple(z[f"{key}_{n}"].astype(np.float64) for n in names)
    except (OSError, ValueError, zipfile.BadZipFile):
        return None


def write_cache_entry(path: Path, key: str, points, normals=None, *, dtype=np.float32) -> None:
    """Add (or replace) one entry in the cache file ``path`` (atomic replace). Without
    ``normals`` the entry is a single array (see :func:`cached_array`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    entries = {}
    if path.is_file() and zipfile.is_zipfile(path):
        with np.load(path, allow_pickle=False) as z:
            entries = {k: z[k] for k in z.files}
    if normals is None:
        entries[f"{key}_value"] = np.asarray(points, dtype)
    else:
        entries[f"{key}_points"] = np.asarray(points, dtype)
        entries[f"{key}_normals"] = np.asarray(normals, dtype)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **entries)
    os.replace(tmp, path)


def _ray_cast(robot, link: str, spacing_m: float, n_views: int):
    from .pointcloud import MeshRaycaster
    from .pointcloud import o3d as open3d

    o3d = open3d()
    T_link_base = np.linalg.inv(robot.link_transforms(np.zeros(6))[link])
    meshes = [(p.vertices_base @ T_link_base[:3, :3].T + T_link_base[:3, 3], p.faces)
              for p in robot.posed_meshes(np.zeros(6), links=(link,))]
    scene = MeshRaycaster(meshes)
    allv = np.vstack([v for v, _ in meshes])
    centre = 0.5 * (allv.min(0) + allv.max(0))
    radius = 0.5 * np.linalg.norm(allv.max(0) - allv.min(0)) + 0.01
    g = np.arange(-radius, radius, spacing_m)
    gu, gv = np.meshgrid(g, g)
    i = np.arange(n_views) + 0.5  # Fibonacci sphere of view directions
    phi, theta = np.arccos(1 - 2 * i / n_views), np.pi * (1 + 5 ** 0.5) * i
    dirs = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
    pts, nrm = [], []
    for d in dirs:
        a = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(d, a)
        origins = centre - 2 * radius * d + gu.reshape(-1, 1) * a + gv.reshape(-1, 1) * b
        t, n, _ = scene.cast_rays(origins, np.broadcast_to(d, origins.shape))
        hit = np.isfinite(t)
        pts.append(origins[hit] + t[hit, None] * d)
        n = n[hit]
        n *= -np.sign(n @ d)[:, None]  # face the viewer
        nrm.append(n)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.vstack(pts)))
    pc.normals = o3d.utility.Vector3dVector(np.vstack(nrm))
    pc = pc.voxel_down_sample(spacing_m)
    P, N = np.asarray(pc.points).copy(), np.asarray(pc.normals).copy()
    norm = np.linalg.norm(N, axis=1)
    good = norm > 1e-9  # a voxel whose normals cancel has no direction: drop it
    return P[good], N[good] / norm[good, None]


def link_surface(robot, link: str, spacing_m: float, n_views: int):
    """Exterior samples of ``link`` in the link frame: (points (K, 3), unit normals (K, 3)),
    both read-only float64 (float32-exact, whether computed or read from a cache).
    Cached in memory, in the package data and on disk."""
    memo = (robot.name.lower(), link, float(spacing_m), int(n_views),
            tuple(str(p) for p, _, _ in robot.mesh_sources(link)))
    if memo not in _KEYS:
        _KEYS[memo] = surface_key(robot, link, float(spacing_m), int(n_views))
    key = _KEYS[memo]
    if key not in _MEMORY:
        use_disk = os.environ.get("LRBO_NO_SURFACE_CACHE") != "1"
        name = f"{robot.name.lower()}.npz"
        got = None
        if use_disk:
            got = _read(PACKAGE_CACHE_DIR / name, key) or _read(_user_cache_dir() / name, key)
        if got is None:
            got = tuple(a.astype(np.float32) for a in _ray_cast(robot, link, spacing_m, n_views))
            if use_disk:
                try:
                    write_cache_entry(_user_cache_dir() / name, key, *got)
                except OSError:  # a read-only home: compute again next time
                    pass
        P, N = (np.ascontiguousarray(a, dtype=np.float64) for a in got)
        P.setflags(write=False)
        N.setflags(write=False)
        _MEMORY[key] = (P, N)
    return _MEMORY[key]


def cached_array(robot, tag: str, links, compute) -> np.ndarray:
    """A float64 array derived from the meshes of ``links`` by ``compute()``, cached like
    the surfaces (keyed by the mesh hash and ``tag``; stored exactly, as float64)."""
    links = tuple(links)
    memo = (robot.name.lower(), tag, links,
            tuple(str(p) for link in links for p, _, _ in robot.mesh_sources(link)))
    if memo not in _MEMORY:
        key = mesh_key(robot, links, tag)
        name = f"{robot.name.lower()}.npz"
        use_disk = os.environ.get("LRBO_NO_SURFACE_CACHE") != "1"
        got = None
        if use_disk:
            got = _read(PACKAGE_CACHE_DIR / name, key, ("value",)) or \
                _read(_user_cache_dir() / name, key, ("value",))
        if got is None:
            got = (np.asarray(compute(), np.float64),)
            if use_disk:
                try:
                    write_cache_entry(_user_cache_dir() / name, key, got[0], dtype=np.float64)
                except OSError:
                    pass
        value = np.array(got[0], dtype=np.float64)
        value.setflags(write=False)
        _MEMORY[memo] = value
    return _MEMORY[memo]
