"""Oriented 3D boxes: the robot-base box label and exact 3D IoU.

Box definition (the detection label)
------------------------------------
The robot-base box is the tightest box around the **base and shoulder links** posed at
the robot's joints, in a frame that

* has its origin on the base axis, z along the base z axis (up, away from the mount),
* is yawed about that axis by θ1, so its x axis follows the shoulder,

so it is gravity-aligned in the base frame but not in the camera frame: an eye-in-hand
camera looks at it from any direction. A box is stored as ``T_cam_box`` (the box centre
and axes, camera frame) and ``size_m`` (length along the box x, width along y, height
along z, metres). In KITTI terms (see :func:`to_kitti_line`) the height axis is the
base axis, in a camera frame levelled by :func:`kitti_rectification`.

3D IoU
------
:func:`box_iou_3d` is exact for any two oriented boxes: the intersection of two convex
boxes is a convex polyhedron whose vertices are the corners of each box inside the
other and the points where an edge of one crosses a face of the other; its volume is
that of their convex hull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .transforms import (
    check_transform,
    invert_transform,
    make_transform,
    rotation_z,
    transform_points,
)

__all__ = ["OrientedBox", "box_corners", "box_iou_3d", "points_in_box", "base_box",
           "kitti_rectification", "to_kitti_line", "from_kitti_line"]

# corner signs, and the 12 edges as corner-index pairs
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                  dtype=np.float64)
BOX_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                   if np.sum(_SIGNS[i] != _SIGNS[j]) == 1])


@dataclass(frozen=True)
class OrientedBox:
    """An oriented box: ``T_cam_box`` (4, 4) centre + axes, ``size_m`` (3,) full extents."""

    T_cam_box: np.ndarray
    size_m: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "T_cam_box", check_transform(self.T_cam_box, "T_cam_box"))
        size = np.asarray(self.size_m, dtype=np.float64)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise ValueError(f"size_m must be 3 positive lengths in metres, got {self.size_m!r}")
        object.__setattr__(self, "size_m", size)

    @property
    def centre(self) -> np.ndarray:
        return self.T_cam_box[:3, 3].copy()

    @property
    def volume(self) -> float:
        return float(np.prod(self.size_m))

    def transformed(self, T_new_cam) -> "OrientedBox":
        """The same box expressed in another frame (``T_new_cam`` maps cam into it)."""
        return OrientedBox(check_transform(T_new_cam, "T_new_cam") @ self.T_cam_box, self.size_m)

    def to_dict(self) -> dict:
        return {"T_cam_box": self.T_cam_box.tolist(), "size_m": self.size_m.tolist()}

    @classmethod
    def from_dict(cls, d) -> "OrientedBox":
        return cls(np.asarray(d["T_cam_box"], dtype=np.float64), np.asarray(d["size_m"]))


def box_corners(box: OrientedBox) -> np.ndarray:
    """(8, 3) corners in the box's parent frame."""
    local = 0.5 * _SIGNS * box.size_m
    return local @ box.T_cam_box[:3, :3].T + box.T_cam_box[:3, 3]


def points_in_box(points, box: OrientedBox, margin_m: float = 0.0) -> np.ndarray:
    """Boolean mask of the (N, 3) points inside ``box`` (grown by ``margin_m``)."""
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    half = 0.5 * box.size_m + margin_m
    R, c = box.T_cam_box[:3, :3], box.T_cam_box[:3, 3]
    L = P @ R  # box-axis coordinates, offset by o = c @ R; one axis at a time is faster
    o = c @ R
    idx = np.flatnonzero(np.abs(L[:, 0] - o[0]) <= half[0])
    L = L[idx]
    keep = (np.abs(L[:, 1] - o[1]) <= half[1]) & (np.abs(L[:, 2] - o[2]) <= half[2])
    mask = np.zeros(len(P), bool)
    mask[idx[keep]] = True
    return mask


def _clip_vertices(a: OrientedBox, b: OrientedBox) -> list:
    """Vertices of a ∩ b that come from a: a's corners in b, a's edges through b's faces."""
    ca = box_corners(a)
    Tb = invert_transform(b.T_cam_box)
    la = ca @ Tb[:3, :3].T + Tb[:3, 3]  # a's corners in b's frame
    h = 0.5 * b.size_m
    eps = 1e-9 * max(1.0, float(h.max()))
    out = [la[np.all(np.abs(la) <= h + eps, axis=1)]]
    p, q = la[BOX_EDGES[:, 0]], la[BOX_EDGES[:, 1]]
    d = q - p
    for axis in range(3):
        for s in (-1.0, 1.0):
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (s * h[axis] - p[:, axis]) / d[:, axis]
            ok = np.isfinite(t) & (t >= 0.0) & (t <= 1.0)
            x = p[ok] + t[ok, None] * d[ok]
            out.append(x[np.all(np.abs(x) <= h + eps, axis=1)])
    pts = np.vstack(out)
    return pts @ b.T_cam_box[:3, :3].T + b.T_cam_box[:3, 3]  # back to the parent frame


def box_iou_3d(a: OrientedBox, b: OrientedBox) -> float:
    """Exact intersection-over-union of two oriented 3D boxes given in the same frame."""
    from scipy.spatial import ConvexHull, QhullError

    if np.linalg.norm(a.centre - b.centre) > 0.5 * (np.linalg.norm(a.size_m)
                                                    + np.linalg.norm(b.size_m)):
        return 0.0
    pts = np.vstack([_clip_vertices(a, b), _clip_vertices(b, a)])
    if len(pts) < 4:
        return 0.0
    try:
        inter = ConvexHull(pts).volume
    except QhullError:  # flat or degenerate: touching boxes
        return 0.0
    return float(inter / (a.volume + b.volume - inter))


def link_hull(robot, link: str) -> np.ndarray:
    """Convex-hull vertices (K, 3) of ``link``'s meshes in the link frame (cached on disk)."""
    from scipy.spatial import ConvexHull

    from .surfaces import cached_array

    def hull():
        parts = robot.posed_meshes(np.zeros(6), links=(link,))
        if not parts:
            raise ValueError(f"robot {robot.name!r} has no {link} mesh for a box label")
        V = transform_points(invert_transform(robot.link_transforms(np.zeros(6))[link]),
                             np.vstack([p.vertices_base for p in parts]))
        return V[ConvexHull(V).vertices]

    return cached_array(robot, "hull", (link,), hull)


def base_box(robot, q, T_cam_base=None) -> OrientedBox:
    """The robot-base box label (see the module docstring) at joints ``q``.

    Returned in the camera frame when ``T_cam_base`` is given, else in the base frame.
    """
    from .robots import get_robot

    robot = get_robot(robot) if isinstance(robot, str) else robot
    q = np.asarray(q, dtype=np.float64)
    R = rotation_z(q[0])[:3, :3]
    Ts = robot.link_transforms(q)
    # the box spans the base + shoulder vertices in the θ1-yawed frame; the extremes of a
    # posed mesh along any axis lie on its convex hull, cached per link in its own frame
    V = np.vstack([transform_points(Ts[link], link_hull(robot, link))
                   for link in ("base", "shoulder_link")]) @ R
    lo, hi = V.min(0), V.max(0)
    T_base_box = make_transform(R, R @ (0.5 * (lo + hi)))
    T = T_base_box if T_cam_base is None else check_transform(T_cam_base, "T_cam_base") @ T_base_box
    return OrientedBox(T, hi - lo)


def kitti_rectification(up_cam) -> np.ndarray:
    """(3, 3) rotation ``R_rect_cam`` from lrbo's camera frame to a levelled KITTI frame.

    KITTI labels live in a rectified camera frame (x right, y down, z forward) whose
    boxes only rotate about y. lrbo's cameras are not level, so the rectified frame here
    is the camera frame turned until its y axis points along −``up_cam`` (the support-plane
    normal, e.g. the base z axis seen from the camera), with z the optical axis made
    horizontal. KITTI's ``R0_rect`` is this matrix.
    """
    up = np.asarray(up_cam, dtype=np.float64)
    if up.shape != (3,) or not np.isfinite(up).all() or np.linalg.norm(up) < 1e-9:
        raise ValueError(f"up_cam must be a non-zero 3-vector, got {up_cam!r}")
    y = -up / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0]) - y[2] * y
    if np.linalg.norm(z) < 1e-6:  # looking straight down or up: keep the camera x
        z = np.cross(np.array([1.0, 0.0, 0.0]), y)
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.stack([x, y, z])  # rows: rectified axes in camera coordinates


def to_kitti_line(box: OrientedBox, R_rect_cam, cls: str = "RobotBase",
                  score: float | None = None) -> str:
    """One KITTI ``label_2`` line for a camera-frame ``box``, in the frame ``R_rect_cam``.

    With ``R_rect_cam = kitti_rectification(base z axis in the camera)`` the box is
    upright in the rectified frame and the line is exact: h along −y (the base axis),
    l along the box x axis, w along its y axis, location = bottom-face centre, and
    rotation_y the yaw of the box x axis about y. Truncation, occlusion, alpha and the 2D
    box carry KITTI's "unknown" values. Raises ``ValueError`` if the box is not upright
    in that frame (tilted by more than 1°).
    """
    R_rect = np.asarray(R_rect_cam, dtype=np.float64)
    R = R_rect @ box.T_cam_box[:3, :3]
    t = R_rect @ box.T_cam_box[:3, 3]
    if R[1, 2] > -np.cos(np.radians(1.0)):
        raise ValueError("box is not upright in the rectified frame: pass "
                         "R_rect_cam = kitti_rectification(box z axis in the camera)")
    l, w, h = box.size_m
    bottom = t + 0.5 * h * np.array([0.0, 1.0, 0.0])  # y points down
    ry = float(np.arctan2(-R[2, 0], R[0, 0]))  # heading (cos ry, 0, -sin ry)
    fields = [cls, "0.00", "0", "-10", "-1", "-1", "-1", "-1",
              f"{h:.4f}", f"{w:.4f}", f"{l:.4f}",
              f"{bottom[0]:.4f}", f"{bottom[1]:.4f}", f"{bottom[2]:.4f}", f"{ry:.4f}"]
    if score is not None:
        fields.append(f"{score:.4f}")
    return " ".join(fields)


def from_kitti_line(line: str, R_rect_cam) -> OrientedBox:
    """Inverse of :func:`to_kitti_line`: the camera-frame box of one label line."""
    f = line.split()
    if len(f) < 15:
        raise ValueError(f"a KITTI label line has at least 15 fields, got {len(f)}: {line!r}")
    h, w, l = map(float, f[8:11])
    bottom = np.array(list(map(float, f[11:14])))
    ry = float(f[14])
    c, s = np.cos(ry), np.sin(ry)
    x, z = np.array([c, 0.0, -s]), np.array([0.0, -1.0, 0.0])  # heading; up is -y
    R_rect_box = np.stack([x, np.cross(z, x), z], axis=1)
    centre = bottom - 0.5 * h * np.array([0.0, 1.0, 0.0])
    R_cam_rect = np.asarray(R_rect_cam, dtype=np.float64).T
    return OrientedBox(make_transform(R_cam_rect @ R_rect_box, R_cam_rect @ centre), [l, w, h])
