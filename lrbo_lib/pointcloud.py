"""Shared helpers for (N, 3) point arrays, and the one Open3D adapter.

Everything here takes and returns NumPy arrays in the caller's frame and units (metres
inside lrbo). Open3D objects never leave this module: :func:`o3d` hands out the library
(imported lazily, its console chatter turned down) and :func:`o3d_cloud` wraps an array
for the few Open3D calls lrbo makes (FPFH, FGR/RANSAC baselines, ray casting).
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["kdtree", "voxel_down", "stride_subsample", "downsample_with_normals", "fit_plane_ransac",
           "smooth_depth_along_rays", "find_planes", "axis_frame", "o3d", "o3d_cloud",
           "MeshRaycaster", "PosedRaycaster"]


def kdtree(points):
    """A ``scipy.spatial.cKDTree`` of (N, 3) points with sliding-midpoint splits and no
    node compaction. Its queries find the same neighbours as a tree built with scipy's
    defaults: they are exact, whatever the tree's shape. It is built about twice as fast,
    and lrbo builds several per capture (simulated eye-to-hand: 73 -> 40 ms of builds per
    capture; answers identical, benchmarks/paired_timing.py)."""
    from scipy.spatial import cKDTree

    return cKDTree(np.asarray(points, dtype=np.float64), balanced_tree=False,
                   compact_nodes=False)


@functools.lru_cache(maxsize=1)
def o3d():
    """The ``open3d`` module, imported on first use, with its verbosity set to errors."""
    import open3d

    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d


def o3d_cloud(points, normals=None):
    """An ``open3d.geometry.PointCloud`` of (N, 3) points (and normals); for adapters only."""
    lib = o3d()
    pc = lib.geometry.PointCloud(lib.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        pc.normals = lib.utility.Vector3dVector(np.asarray(normals, np.float64))
    return pc


class MeshRaycaster:
    """First hits of rays on triangle meshes (one frame, metres): Open3D's ray casting.

    ``meshes`` is a sequence of ``(vertices (V, 3), faces (F, 3))``. :meth:`cast` takes one
    origin and (N, 3) unit directions and returns the hit distances (N,) (inf on a miss)
    and the hit faces' unit normals (N, 3), turned to face the rays' origin;
    :meth:`cast_rays` takes an origin per ray and also says which mesh each ray hit.
    """

    def __init__(self, meshes):
        lib = o3d()
        self._scene = lib.t.geometry.RaycastingScene()
        n, index = 0, {}
        for k, (v, f) in enumerate(meshes):
            v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
            if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
                raise ValueError(f"a mesh needs (V, 3) vertices and (F, 3) faces, got "
                                 f"{v.shape} and {f.shape}")
            if len(f):
                index[int(self._scene.add_triangles(v.astype(np.float32),
                                                    f.astype(np.uint32)))] = k
                n += len(f)
        if n == 0:
            raise ValueError("MeshRaycaster needs at least one triangle")
        self._mesh_of = np.full(max(index) + 1, -1, dtype=np.int64)  # Open3D id -> mesh
        self._mesh_of[list(index)] = list(index.values())
        self._tensor = lib.core.Tensor

    def cast_rays(self, origins, directions):
        """(t (N,), normals (N, 3), mesh (N,)) of the first hits along ``origins + t *
        directions`` (both (N, 3)): the faces' normals as stored (not turned), and the index
        of the mesh hit in the order given (-1 and t = inf on a miss)."""
        O, D = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
        ans = self._scene.cast_rays(self._tensor(np.hstack([O, D]).astype(np.float32)))
        t = ans["t_hit"].numpy().astype(np.float64)
        hit = np.isfinite(t)
        gid = np.where(hit, ans["geometry_ids"].numpy().astype(np.int64), 0)  # miss: INVALID_ID
        mesh = np.where(hit, self._mesh_of[gid], -1)
        return t, ans["primitive_normals"].numpy().astype(np.float64), mesh

    def cast(self, origin, directions):
        """(t (N,), normals (N, 3)) of the first hits along ``origin + t * directions``."""
        D = np.asarray(directions, dtype=np.float64)
        t, nrm, _ = self.cast_rays(np.broadcast_to(np.asarray(origin, np.float64), D.shape), D)
        flip = np.einsum("ij,ij->i", nrm, D) > 0
        nrm[flip] *= -1.0
        return t, nrm


class PosedRaycaster:
    """First hits of rays on rigid parts, each a :class:`MeshRaycaster` in its own frame
    placed by ``T_frame_part`` (4, 4): the same answers as one raycaster of the posed
    meshes, but each part's search structure (built on its first cast, which costs several
    times a cast) is reused across poses. ``parts``: [(MeshRaycaster, T_frame_part)]."""

    def __init__(self, parts):
        self._parts = [(rc, np.asarray(T, dtype=np.float64)) for rc, T in parts]
        if not self._parts:
            raise ValueError("PosedRaycaster needs at least one part")

    def cast(self, origin, directions):
        """(t (N,), normals (N, 3) in the frame) of the first hits, as :meth:`MeshRaycaster.cast`."""
        D = np.asarray(directions, dtype=np.float64)
        o = np.asarray(origin, dtype=np.float64)
        t_best = np.full(len(D), np.inf)
        n_best = np.zeros((len(D), 3))
        for rc, T in self._parts:
            R = T[:3, :3]
            t, n = rc.cast((o - T[:3, 3]) @ R, D @ R)  # the rays in the part's frame
            closer = t < t_best
            t_best[closer] = t[closer]
            n_best[closer] = n[closer] @ R.T
        return t_best, n_best


def voxel_down(points, voxel_m: float):
    """Voxel-grid filter; returns (points (K, 3), index of one input point per voxel (K,))."""
    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0:
        return P.copy(), np.zeros(0, dtype=np.int64)
    ijk = np.floor(P / voxel_m)
    if np.abs(ijk).max() < _KEY_HALF:  # 21 bits per axis: one key without min / max passes
        ijk = ijk.astype(np.int64) + _KEY_HALF
        keys = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
    else:  # the same (i, j, k) order with keys from the extent
        ijk = ijk.astype(np.int64)
        ijk -= ijk.min(0)
        dims = ijk.max(0) + 1
        keys = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    _, idx = np.unique(keys, return_index=True)  # first point of each voxel, (i, j, k) order
    return P[idx], idx


_KEY_HALF = 1 << 20  # voxel indices within +-2^20 of 0 pack into 63 bits


def stride_subsample(n: int, max_points: int) -> np.ndarray:
    """Indices of an even, deterministic stride over ``n`` items, at most ``max_points``
    (about; the stride is ceil(n / max_points))."""
    stride = max(1, int(np.ceil(n / max(int(max_points), 1))))
    return np.arange(0, n, stride)


def smooth_depth_along_rays(points_cam, k: int = 16):
    """A copy of a camera-frame cloud (N, 3) whose every point keeps its ray and takes the
    mean depth (z) of its ``k`` nearest neighbours (itself included): the depth noise of a
    noisy camera shrinks (up to sqrt(k)-fold; less where the noise is as large as the
    point spacing, since the neighbours are found in 3D), and edges blur over the
    neighbours' reach. Points with z <= 0 are an error (the OpenCV convention is expected)."""
    from scipy.spatial import cKDTree

    P = np.asarray(points_cam, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_cam must be (N, 3), got {P.shape}")
    if len(P) == 0:
        return P.copy()
    if np.any(P[:, 2] <= 0):
        raise ValueError("points_cam has points at z <= 0: expected the OpenCV camera "
                         "convention (+z forward)")
    k = int(min(max(k, 1), len(P)))
    if k == 1:
        return P.copy()
    _, idx = cKDTree(P).query(P, k=k, workers=-1)
    return P * (P[idx, 2].mean(axis=1) / P[:, 2])[:, None]


def downsample_with_normals(points, normals, voxel_m: float):
    """Voxel-filter a cloud together with its normals: (points (K, 3), normals (K, 3))."""
    _, idx = voxel_down(points, voxel_m)
    return np.asarray(points)[idx], np.asarray(normals)[idx]


def fit_plane_ransac(P, rng: np.random.Generator, dist: float, n_iter: int = 400,
                     n_eval: int = 3000) -> np.ndarray:
    """Seeded RANSAC plane with a least-squares polish: the inlier index of the best plane.

    ``dist``: inlier distance (m). Returns an empty index when no three points span a plane.
    """
    P = np.asarray(P, dtype=np.float64)
    n = len(P)
    if n < 3:
        return np.zeros(0, dtype=np.int64)
    ev = P if n <= n_eval else P[rng.choice(n, n_eval, replace=False)]
    tri = P[rng.integers(0, n, size=(n_iter, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-9
    normals, tri = normals[good] / norm[good, None], tri[good]
    if len(normals) == 0:
        return np.zeros(0, dtype=np.int64)
    d = -np.einsum("ij,ij->i", normals, tri[:, 0])
    counts = (np.abs(ev @ normals.T + d) < dist).sum(0)
    best = int(np.argmax(counts))
    nrm, off = normals[best], d[best]
    for _ in range(2):  # least-squares polish on all inliers
        inl = np.flatnonzero(np.abs(P @ nrm + off) < dist)
        if len(inl) < 3:
            break
        c = P[inl].mean(0)
        nrm = np.linalg.svd(P[inl] - c, full_matrices=False)[2][2]
        off = -nrm @ c
    return np.flatnonzero(np.abs(P @ nrm + off) < dist)


def find_planes(P, rng: np.random.Generator, max_planes: int = 3, dist: float = 0.006,
                min_frac: float = 0.05) -> list:
    """Up to ``max_planes`` large planes, found one after the other by RANSAC.

    Each is (4,) ``[n, d]`` with ``n . p + d = 0`` and the camera (origin) on the positive
    side (d > 0). Near-duplicates (4 deg, 4 cm) are dropped.
    """
    P = np.asarray(P, dtype=np.float64)
    out = []
    remaining = np.arange(len(P))
    for _ in range(max_planes):
        if len(remaining) < 500:
            break
        inl = fit_plane_ransac(P[remaining], rng, dist)
        if len(inl) < max(150, min_frac * len(P)):
            break
        Q = P[remaining[inl]]
        c = Q.mean(0)
        n = np.linalg.svd(Q - c, full_matrices=False)[2][2]
        d = -n @ c
        if d < 0:  # orient so that the camera (origin) is on the positive side
            n, d = -n, -d
        dup = any(abs(n @ o[:3]) > np.cos(np.radians(4)) and abs(d - o[3]) < 0.04 for o in out)
        if not dup:
            out.append(np.concatenate([n, [d]]))
        remaining = np.delete(remaining, inl)
    return out


def axis_frame(normal) -> np.ndarray:
    """(3, 3) rotation whose columns are a plane's x, y and its unit ``normal`` (z)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    x = np.cross([0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0, 0], n)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(n, x), n], 1)
