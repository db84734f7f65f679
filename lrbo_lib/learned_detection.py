"""Learned robot-base detection (PV-RCNN++'s role), small enough to train and run on a CPU.

Design ("PPF-EdgeConv segmentation + model box fit + learned proposal score")
------------------------------------------------------------------------------
1. **Sparse input.** The full cloud (e.g. 640×480) is stride-subsampled to at most 30 000
   points and voxel-filtered (2.5 cm for the shipped weights; the voxel size is stored in
   the weights file): two to four thousand points.
2. **Rotation-invariant point graph.** Each point gets its 16 nearest neighbours, a PCA
   normal (oriented toward the camera) and its eigenvalue shape ratios. Every edge
   carries point-pair features (distance, the two normal-to-edge angles, the normal-normal
   angle), which do not change when the camera turns, so an eye-in-hand camera at any
   attitude looks the same to the network.
3. **Segmentation network.** Three factorised EdgeConv layers (max over neighbours of
   ReLU(A·own feature + B·neighbour feature + C·pair features), then a node MLP; the
   third on a dilated neighbourhood) give a receptive field of about 20 cm and a
   per-point logit. Targets: base + shoulder and the upper arm's housing (the parts the
   box fit matches) are 1; everything else, the rest of the arm included, is 0.
4. **Proposals.** Points with probability > 0.5 are grouped (5 cm connectivity); a large
   group is split at its probability-mass peaks; the largest groups are proposals.
5. **Box fit** (:func:`fit_base_box`, shared with the geometric detector's candidates).
   The support plane is found by RANSAC around the proposal; the start is the centroid
   of the proposal's lowest 9 cm pushed back from the camera; in that plane's frame a
   3-DOF (x, y, yaw) ICP of the base + shoulder + upper-arm-housing template, from 12
   yaws × 5 start positions (batched), places the model; the box is the label box of
   :mod:`lrbo_lib.boxes` at that pose.
6. **Proposal score** (the second stage, like PV-RCNN++'s box confidence). A small MLP
   on the proposal's quality measures (:data:`SCORE_FEATURES`: network probabilities in
   the group and in the box, model coverage overall and per part, the share of observed
   points the model explains, fit RMSE, range, view angle) gives the probability that
   the box is the robot base (3D IoU > 0.5). It is trained by :func:`train_detection_score`
   on the proposals of the train split. A score below the threshold is "base not found",
   never a made-up box.

All inputs and outputs are metres, camera frame.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .boxes import OrientedBox, base_box
from .transforms import check_points, make_transform

__all__ = ["DetectionBox", "BoxDetection", "detect_base_learned", "detect_box_geometric",
           "fit_base_box",
           "train_detection", "train_detection_score", "DetectionNet", "ScoreHead",
           "SCORE_FEATURES", "DEFAULT_DET_WEIGHTS", "detection_weights", "prepare_points"]

def detection_weights(robot_name: str) -> Path:
    """Where the shipped segmentation weights of ``robot_name`` live (the scoring head sits
    beside them as ``<stem>_score.pt``); only the UR5e has them."""
    return Path(__file__).resolve().parents[1] / "data" / "models" / f"detection_{robot_name}.pt"


DEFAULT_DET_WEIGHTS = detection_weights("ur5e")
VOXEL_M = 0.025
MAX_POINTS = 30000
K_NBR = 16
MAX_FIT_POINTS = 3000
#: a proposal whose fitted model has less of its camera-facing surface observed than this
#: gets score 0 (chosen on the train split: it drops 1 of 628 base proposals there)
MIN_COVERAGE = 0.15
#: ... and so does one whose shoulder (above the base) was hardly seen: a base housing
#: without an arm looks like the base from below (0 of 627 train-split base proposals lower)
MIN_SHOULDER_COVERAGE = 0.1


def _gated(q):
    """Why a proposal's quality rules it out before scoring ('' when it does not)."""
    if q["coverage"] < MIN_COVERAGE:
        return (f"only {100 * q['coverage']:.0f}% of the camera-facing base model seen "
                f"(< {100 * MIN_COVERAGE:.0f}%)")
    sh = q.get("coverage_shoulder", 1.0)
    if not sh >= MIN_SHOULDER_COVERAGE:  # NaN: no shoulder surface faces the camera
        return "no shoulder seen above the base (a base housing without an arm?)"
    return ""


@dataclass
class DetectionBox:
    """One detected base: the box, its score, and what the box fit found.

    box : :class:`lrbo_lib.boxes.OrientedBox`, camera frame
    score : 0..1, the scoring head's probability that this is the robot base
    centre_cam : (3,) base-axis foot on the support plane; normal_cam : (3,) plane normal
    plane : (4,) [n, d] with n.p + d = 0 (camera on the positive side)
    roi_index : (M,) indices into the input cloud of the points inside the box (+1 cm)
    quality : the box fit's and the network's measures that the score is computed from
        (model coverage overall and per part, fraction of observed points the model
        explains, fit RMSE, range, network probabilities; see :data:`SCORE_FEATURES`),
        and ``"rejected"``: why the gates refused the proposal ('' when they did not)
    """

    box: OrientedBox
    score: float
    prob: float
    coverage: float
    centre_cam: np.ndarray
    normal_cam: np.ndarray
    plane: np.ndarray
    roi_index: np.ndarray
    fit_rmse_m: float
    quality: dict = field(default_factory=dict)


@dataclass
class BoxDetection:
    ok: bool
    reason: str
    detections: list = field(default_factory=list)  # DetectionBox, best first
    time_s: float = 0.0

    @property
    def best(self):
        return self.detections[0] if self.detections else None


def prepare_points(points_cam, max_points: int = MAX_POINTS, voxel_m: float = VOXEL_M):
    """Stride-subsample then voxel-filter; returns (points (K, 3), index into the input (K,))."""
    from .detection import voxel_down

    P = np.asarray(points_cam, dtype=np.float64)
    stride = max(1, int(np.ceil(len(P) / max_points)))
    sub = np.arange(0, len(P), stride)
    V, idx = voxel_down(P[sub], voxel_m)
    return V, sub[idx]


def _graph(V, k=K_NBR):
    """kNN (N, k), normals (N, 3) toward the camera, shape ratios (N, 3)."""
    k = min(k, len(V))
    nbr = cKDTree(V).query(V, k=min(2 * k, len(V)), workers=2)[1]
    near = nbr[:, :k]
    Q = V[near]
    Q -= Q.mean(1, keepdims=True)
    C = Q.transpose(0, 2, 1) @ Q / k
    w, U = np.linalg.eigh(C)
    n = U[:, :, 0]
    n = np.where((np.einsum("ni,ni->n", n, -V) < 0)[:, None], -n, n)
    w = np.maximum(w, 1e-12)
    s = w.sum(1, keepdims=True)
    shape = np.hstack([w / s, np.linalg.norm(V, axis=1, keepdims=True) / 1.5])
    far = nbr[:, 1::2][:, :k] if nbr.shape[1] >= 2 * k else near
    return near, far, n, shape


def _ppf(V, n, nbr):
    """Point-pair features (N, k, 4) float32: distance / 5 cm, n_i.d, n_j.d, n_i.n_j."""
    d = V[nbr] - V[:, None, :]
    dist = np.linalg.norm(d, axis=2, keepdims=True)
    dh = d / np.maximum(dist, 1e-9)
    return np.concatenate([dist / 0.05, np.einsum("ni,nki->nk", n, dh)[..., None],
                           np.einsum("nki,nki->nk", n[nbr], dh)[..., None],
                           np.einsum("ni,nki->nk", n, n[nbr])[..., None]],
                          axis=2).astype(np.float32)


def _inputs(V):
    near, far, n, shape = _graph(V)
    return (shape.astype(np.float32), near.astype(np.int64), far.astype(np.int64),
            _ppf(V, n, near), _ppf(V, n, far), n)


def _torch():
    try:
        import torch
    except ImportError as e:  # pragma: no cover - torch is in environment.txt
        raise ImportError("learned detection needs torch: pip install torch==2.13.0") from e
    return torch


def DetectionNet(dim: int = 48, hidden: int = 64):
    """Build the segmentation network (a ``torch.nn.Module``); see the module docstring."""
    torch = _torch()
    nn = torch.nn

    def mlp(sizes):
        layers = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        return nn.Sequential(*layers)

    class _Edge(nn.Module):
        """max_j ReLU(A f_i + B f_j + C ppf_ij), then a node MLP (a factorised EdgeConv)."""

        def __init__(self, d_in, hidden, d_out):
            super().__init__()
            self.a = nn.Linear(d_in, hidden)
            self.b = nn.Linear(d_in, hidden, bias=False)
            self.c = nn.Linear(4, hidden, bias=False)
            self.out = nn.Sequential(nn.Linear(hidden, d_out), nn.ReLU())

        def forward(self, f, nbr, ppf):
            pre = self.a(f)[:, None, :] + self.b(f)[nbr] + self.c(ppf)
            return self.out(torch.relu(pre).amax(1))

    class _Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.dim, self.hidden = dim, hidden
            self.pt = mlp([4, 32, dim])
            self.e1 = _Edge(dim, hidden, dim)
            self.e2 = _Edge(dim, hidden, dim)
            self.e3 = _Edge(dim, hidden, dim)
            self.head = nn.Sequential(nn.Linear(3 * dim, 64), nn.ReLU(), nn.Linear(64, 1))

        def forward(self, shape, near, far, ppf_near, ppf_far):
            f0 = self.pt(shape)
            h1 = self.e1(f0, near, ppf_near)
            h2 = self.e2(h1, near, ppf_near)
            h3 = self.e3(h2, far, ppf_far)
            return self.head(torch.cat([h1, h2, h3], 1)).squeeze(1)

    return _Net()


@lru_cache(maxsize=2)
def _load_net(path: str):
    """The segmentation network and the voxel size it was trained at (m)."""
    torch = _torch()
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no detection weights; train them with "
                                "'lrbo train detection --data DIR'")
    state = torch.load(p, map_location="cpu", weights_only=True)
    dim = int(state.pop("_dim").item()) if "_dim" in state else 48
    hidden = int(state.pop("_hidden").item()) if "_hidden" in state else 64
    voxel = float(state.pop("_voxel_m").item()) if "_voxel_m" in state else 0.02  # first weights
    net = DetectionNet(dim, hidden)
    net.load_state_dict(state)
    net.eval()
    net.voxel_m = voxel
    return net


def _lift_axis_distance(points, T_link):
    """Distance of ``points`` from the shoulder-lift axis (the y axis of the upper-arm
    link's frame ``T_link``, in the points' frame)."""
    d = points - T_link[:3, 3]
    d -= np.outer(d @ T_link[:3, 1], T_link[:3, 1])
    return np.linalg.norm(d, axis=1)


@lru_cache(maxsize=4)
def _template(robot_name: str):
    """Base + shoulder + upper-arm housing in the θ1-yawed base frame (θ1 = 0).

    The housing is the part of the upper arm within 6.2 cm of the shoulder-lift axis: a
    cylinder about that axis, the same for every θ2. Returns fine (5 mm) points and
    normals, coarse (1.5 cm) points, the label box at θ1 = 0, the fine points' part
    (0 base, 1 shoulder, 2 housing) and the indices of a 1 cm subset of the fine points.
    """
    from .detection import voxel_down
    from .robots import get_robot, reference_cloud

    robot = get_robot(robot_name)
    q = np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0])
    P, N, part = [], [], []
    for k, link in enumerate(("base", "shoulder_link", "upper_arm_link")):
        p, n = reference_cloud(robot, q, spacing_m=0.005, links=(link,))
        if link == "upper_arm_link":  # the housing: within 6.2 cm of the lift axis
            keep = _lift_axis_distance(p, robot.link_transforms(robot.reference_q(q))[link]) < 0.062
            p, n = p[keep], n[keep]
        P.append(p)
        N.append(n)
        part.append(np.full(len(p), k, np.int8))
    P, N, part = np.vstack(P), np.vstack(N), np.concatenate(part)
    coarse, _ = voxel_down(P, 0.015)
    _, cov_idx = voxel_down(P, 0.01)  # the points the coverage measures are taken on
    return P, N, coarse, base_box(robot, q), part, np.sort(cov_idx)


def _plane_near(P, centre, rng, r_in=0.09, r_out=0.45):
    """Support plane around ``centre``: RANSAC on the surrounding points below it."""
    from .detection import _fit_plane_ransac

    d = np.linalg.norm(P - centre, axis=1)
    ring = np.flatnonzero((d > r_in) & (d < r_out))
    if len(ring) < 60:
        return None
    Q = P[ring]
    best = None
    rest = np.arange(len(Q))
    for _ in range(3):  # the table, or failing that a wall: keep the plane under the base
        if len(rest) < 60:
            break
        inl = _fit_plane_ransac(Q[rest], rng, 0.006, n_iter=200, n_eval=1500)
        if len(inl) < 40:
            break
        X = Q[rest[inl]]
        c = X.mean(0)
        n = np.linalg.svd(X - c, full_matrices=False)[2][2]
        if n @ (-c) < 0:
            n = -n
        h = (centre - c) @ n
        # the proposal (a point on the base) stands 1-25 cm above its support plane
        if 0.0 < h < 0.25 and (best is None or len(inl) > best[0]):
            best = (len(inl), n, -n @ c)
        rest = np.delete(rest, inl)
    return None if best is None else np.concatenate([best[1], [best[2]]])


def _rot2(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _coverage(tmpl, tnrm, Rz, t, cam, obs_tree, tol=0.012, part=None):
    """Fraction of the camera-facing template surface with an observed point within tol.

    With ``part`` (template part ids) also returns the fraction per part (NaN for a part
    that does not face the camera).
    """
    R3 = np.eye(3)
    R3[:2, :2] = Rz
    tm = tmpl @ R3.T + np.array([t[0], t[1], 0.0])
    facing = np.einsum("ij,ij->i", tnrm @ R3.T, cam - tm) > 0
    if not facing.any():
        return 0.0 if part is None else (0.0, np.full(3, np.nan))
    hit = np.isfinite(obs_tree.query(tm[facing], distance_upper_bound=tol)[0])
    if part is None:
        return float(hit.mean())
    pf = part[facing]
    per = np.array([hit[pf == k].mean() if (pf == k).sum() >= 10 else np.nan for k in range(3)])
    return float(hit.mean()), per


def _yaw_angle(A, B, w):
    """Per batch, the 2D rotation angle and translation with B ~ R A + t (weights w).

    A, B : (Y, M, 2), w : (Y, M) 0/1; returns (Y,) angles, (Y, 2) translations.
    """
    sw = np.maximum(w.sum(1), 1e-9)[:, None]
    ca = np.einsum("ym,ymi->yi", w, A) / sw
    cb = np.einsum("ym,ymi->yi", w, B) / sw
    a, b = A - ca[:, None], B - cb[:, None]
    c = np.einsum("ym,ym->y", w, a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1])
    s = np.einsum("ym,ym->y", w, a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    ang = np.arctan2(s, c)
    R = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1),
                  np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
    return ang, cb - np.einsum("yij,yj->yi", R, ca)


def _to_template(obs, yaw, t):
    """Observed plane-frame points (M, 3) into the template frame for each (yaw, t): (Y, M, 3)."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    dx, dy = obs[None, :, 0] - t[:, None, 0], obs[None, :, 1] - t[:, None, 1]
    # R^T (o - t) with R = [[c, -s], [s, c]]
    return np.stack([c * dx + s * dy, -s * dx + c * dy,
                     np.broadcast_to(obs[None, :, 2], dx.shape)], -1)


STEP_M = 0.05


class _NearestGrid:
    """Nearest-template-point lookup on a voxel grid (a fast stand-in for a k-d tree in the
    coarse ICP stage). ``query`` returns (distance, index) like ``cKDTree.query``: the
    exact distance to the template point nearest the cell centre (an overestimate of the
    true nearest distance by at most ``res_m`` x sqrt(3)), inf and len(points) beyond
    ``margin_m`` or ``distance_upper_bound``."""

    def __init__(self, points, res_m=0.005, margin_m=0.06):
        self.points = np.asarray(points, dtype=np.float64)
        self.lo = self.points.min(0) - margin_m
        self.shape = np.ceil((self.points.max(0) + margin_m - self.lo) / res_m).astype(int) + 1
        self.res = res_m
        ijk = np.stack(np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij"), -1)
        centres = self.lo + (ijk.reshape(-1, 3) + 0.5) * res_m
        _, j = cKDTree(self.points).query(centres, distance_upper_bound=margin_m)
        self.flat = j.astype(np.int64)  # len(points) where no template point is near
        self.padded = np.vstack([self.points, np.full((1, 3), np.inf)])

    def query(self, q, distance_upper_bound=np.inf):
        ijk = ((q - self.lo) * (1.0 / self.res)).astype(np.int64)  # q >= lo inside the grid
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=1) & np.all(q >= self.lo, axis=1)
        flat = (ijk[:, 0] * self.shape[1] + ijk[:, 1]) * self.shape[2] + ijk[:, 2]
        j = np.where(inside, self.flat[np.where(inside, flat, 0)], len(self.points))
        pts = self.padded[j]
        dist = np.sqrt(((q - pts) ** 2).sum(1))
        far = ~(dist <= distance_upper_bound)
        dist[far] = np.inf
        j[far] = len(self.points)
        return dist, j


@lru_cache(maxsize=4)
def _coarse_grid(robot_name: str):
    return _NearestGrid(_template(robot_name)[2])


@lru_cache(maxsize=4)
def _fine_tree(robot_name: str):
    return cKDTree(_template(robot_name)[0])


def _fit_yaw_xy(obs, cam, robot, n_yaw=12, n_iter=8, n_fine=3):
    """(x, y, yaw) of the template on the observed plane-frame points ``obs``.

    Stage 1: point-to-point ICP on the coarse template from ``n_yaw`` starting yaws, all
    starts in one batch. Stage 2: point-to-plane ICP on the fine template from the best
    ``n_fine`` distinct starts, batched. The winner maximises (observed points explained)
    x (camera-facing model surface seen). Returns yaw, t (2,), rmse, coverage, frac.
    """
    tmpl, tnrm, coarse, _, part, cov_idx = _template(robot)
    oc = obs[:: max(1, len(obs) // 120)]
    tree_c = _coarse_grid(robot)
    # starts: n_yaw yaws x the guess, four points 5 cm and four 9 cm (diagonally) around it
    # (a guess several cm off the axis otherwise settles with the model half a radius away,
    # or on the housing)
    a, b = STEP_M, 0.9 * STEP_M * 2 / np.sqrt(2)
    off = np.array([[0.0, 0.0], [a, 0.0], [-a, 0.0], [0.0, a], [0.0, -a],
                    [b, b], [b, -b], [-b, b], [-b, -b]])
    yaw = np.repeat(np.linspace(0, 2 * np.pi, n_yaw, endpoint=False), len(off))
    t = np.tile(off, (n_yaw, 1))
    n_yaw = len(yaw)
    for tol in (0.05, 0.04, 0.03, 0.02, 0.02):
        o = _to_template(oc, yaw, t)
        dist, j = tree_c.query(o.reshape(-1, 3), distance_upper_bound=tol)
        w = np.isfinite(dist).reshape(n_yaw, -1).astype(np.float64)
        j = np.minimum(j, len(coarse) - 1).reshape(n_yaw, -1)
        new_yaw, new_t = _yaw_angle(coarse[j, :2], np.broadcast_to(oc[None, :, :2], o[..., :2].shape), w)
        keep = w.sum(1) >= 10
        yaw, t = np.where(keep, new_yaw, yaw), np.where(keep[:, None], new_t, t)
    dist = tree_c.query(_to_template(oc, yaw, t).reshape(-1, 3), distance_upper_bound=0.012)[0]
    frac0 = np.isfinite(dist).reshape(n_yaw, -1).mean(1)
    order = np.argsort(-frac0)
    pick = []
    for k in order:  # distinct starts only
        if all(abs((yaw[k] - yaw[m] + np.pi) % (2 * np.pi) - np.pi) > np.radians(20)
               or np.linalg.norm(t[k] - t[m]) > 0.02 for m in pick):
            pick.append(k)
        if len(pick) == n_fine:
            break
    yaw, t = yaw[pick].copy(), t[pick].copy()
    tree = _fine_tree(robot)
    of = obs[:: max(1, len(obs) // 700)]
    Y = len(pick)
    for tol in (0.02, 0.015, 0.01, 0.01, 0.008, 0.008)[:max(1, n_iter - 2)]:
        o = _to_template(of, yaw, t)
        dist, j = tree.query(o.reshape(-1, 3), distance_upper_bound=tol)
        w = np.isfinite(dist).reshape(Y, -1).astype(np.float64)
        j = np.minimum(j, len(tmpl) - 1).reshape(Y, -1)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        tx, ty = tmpl[j, 0], tmpl[j, 1]
        mx, my = c * tx - s * ty + t[:, None, 0], s * tx + c * ty + t[:, None, 1]
        nx = c * tnrm[j, 0] - s * tnrm[j, 1]
        ny = s * tnrm[j, 0] + c * tnrm[j, 1]
        nz = tnrm[j, 2]
        r = nx * (mx - of[None, :, 0]) + ny * (my - of[None, :, 1]) + nz * (tmpl[j, 2] - of[None, :, 2])
        J = np.stack([nx, ny, ny * (mx - t[:, None, 0]) - nx * (my - t[:, None, 1])], -1)
        Jw = J * w[..., None]
        H = Jw.transpose(0, 2, 1) @ J + 1e-9 * np.eye(3)
        g = np.einsum("ymi,ym->yi", Jw, r)
        good = (w.sum(1) >= 10) & (np.linalg.cond(H) < 1e8)
        dx = -np.linalg.solve(H, g[..., None])[..., 0]
        dx[~good] = 0.0
        t, yaw = t + dx[:, :2], yaw + dx[:, 2]
    obs_tree = cKDTree(obs)
    ob = obs[:: max(1, len(obs) // 800)]
    dist = tree.query(_to_template(ob, yaw, t).reshape(-1, 3), distance_upper_bound=0.01)[0]
    dist = dist.reshape(Y, -1)
    frac = np.isfinite(dist).mean(1)
    ct, cn, cp = tmpl[cov_idx], tnrm[cov_idx], part[cov_idx]
    cov = np.array([_coverage(ct, cn, _rot2(yaw[k]), t[k], cam, obs_tree) for k in range(Y)])
    k = int(np.argmax(frac * cov))
    inl = dist[k][np.isfinite(dist[k])]
    rmse = float(np.sqrt(np.mean(inl ** 2))) if len(inl) else np.inf
    per_part = _coverage(ct, cn, _rot2(yaw[k]), t[k], cam, obs_tree, part=cp)[1]
    return float(yaw[k]), t[k].copy(), rmse, float(cov[k]), float(frac[k]), per_part


def fit_base_box(points_cam, centre_guess_cam, robot: str = "ur5e", *, plane=None,
                 rng=None, n_yaw: int = 12, n_iter: int = 8, seed_points_cam=None):
    """Fit the base box near ``centre_guess_cam`` (a point on or near the base).

    ``seed_points_cam`` (K, 3), optional: points believed to be on the base (a proposal);
    once the support plane is known, the start is taken from the lowest of them.

    Returns a :class:`DetectionBox` (``prob`` NaN, ``roi_index`` empty) or None when no
    support plane is found under the guess. ``plane`` (4,) skips the plane search.
    """
    from .registration import _axis_frame

    P = np.asarray(points_cam, dtype=np.float64)
    rng = rng if rng is not None else np.random.default_rng(0)
    g = np.asarray(centre_guess_cam, dtype=np.float64)
    if plane is None:
        plane = _plane_near(P, g, rng)
        if plane is None:
            return None
    n, d = plane[:3], plane[3]
    if seed_points_cam is not None:
        # the base's lowest 9 cm lie on the base cylinder: their centroid, moved back from
        # the camera by about the visible half-cylinder's centroid depth, is near the axis
        S = np.asarray(seed_points_cam, dtype=np.float64)
        h = S @ n + d
        low = S[(h > 0.005) & (h < 0.09)]
        if len(low) >= 5:
            g = low.mean(0)
            v = g - (g @ n) * n
            g = g + 0.045 * v / max(np.linalg.norm(v), 1e-9)
    foot = g - (g @ n + d) * n
    R = _axis_frame(n)  # columns: plane x, y, up in the camera frame
    rel = (P - foot) @ R
    sel = (rel[:, 2] > 0.008) & (rel[:, 2] < 0.25) & (np.hypot(rel[:, 0], rel[:, 1]) < 0.26)
    obs = rel[sel]
    obs = obs[:: max(1, len(obs) // MAX_FIT_POINTS)]  # close views: plenty of points
    cam = -foot @ R  # camera centre in the plane frame
    box0 = _template(robot)[3]
    if len(obs) < 20:
        return None
    yaw, t, rmse, coverage, frac, per_part = _fit_yaw_xy(obs, cam, robot, n_yaw, n_iter)
    Rz = _rot2(yaw)
    o = _to_template(obs, np.array([yaw]), t[None])[0]
    inside = (np.abs(o[:, 0]) < 0.085) & (np.abs(o[:, 1]) < 0.085) & (o[:, 2] < 0.245)
    near_t = np.isfinite(_fine_tree(robot).query(o[inside], distance_upper_bound=0.01)[0])
    quality = {"coverage": coverage, "coverage_base": per_part[0],
               "coverage_shoulder": per_part[1], "coverage_housing": per_part[2],
               "explained": frac, "box_explained": float(near_t.mean()) if len(near_t) else 0.0,
               "box_points": int(inside.sum()), "rmse_m": rmse,
               "range_m": float(np.linalg.norm(foot)),
               "view_cos": float(abs(n @ foot) / max(np.linalg.norm(foot), 1e-9))}
    Rt3 = np.eye(3)
    Rt3[:2, :2] = Rz
    T_cam_plane = make_transform(R, foot)
    T_plane_base = make_transform(Rt3, [t[0], t[1], 0.0])
    box = OrientedBox(T_cam_plane @ T_plane_base @ box0.T_cam_box, box0.size_m)
    centre = foot + R[:, :2] @ t
    return DetectionBox(box, float("nan"), float("nan"), coverage, centre, n.copy(),
                        np.asarray(plane, dtype=np.float64), np.zeros(0, np.int64), rmse,
                        quality)


def _segment(net, V):
    torch = _torch()
    shape, near, far, pn, pf, _ = _inputs(V)
    with torch.no_grad():
        logit = net(torch.from_numpy(shape), torch.from_numpy(near), torch.from_numpy(far),
                    torch.from_numpy(pn), torch.from_numpy(pf))
    return torch.sigmoid(logit).numpy().astype(np.float64)


def _clusters(V, prob, thr=0.5, link_m=0.05, min_points=6):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pos = np.flatnonzero(prob > thr)
    if len(pos) < min_points:
        return []
    pairs = cKDTree(V[pos]).query_pairs(link_m, output_type="ndarray")
    m = len(pos)
    A = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m)) if len(
        pairs) else coo_matrix((m, m))
    k, lab = connected_components(A, directed=False)
    out = []
    for c in range(k):
        idx = pos[lab == c]
        if len(idx) >= min_points:
            out.append((float(prob[idx].sum()), idx))
    out.sort(key=lambda x: -x[0])
    return out


SCORE_FEATURES = ("p_top", "p_box", "pos_box", "log_cluster", "mass_share", "coverage",
                  "coverage_base", "coverage_shoulder", "coverage_housing", "explained",
                  "box_explained", "log_box_points", "rmse_cm", "range_m", "view_cos")


def _feature_vector(q):
    """The scoring head's input (len(SCORE_FEATURES),) from a detection's quality dict."""
    v = []
    for k in SCORE_FEATURES:
        x = float(q.get(k, np.nan))
        v.append(-1.0 if not np.isfinite(x) else x)
    return np.array(v, dtype=np.float32)


def _proposals(P, net, robot, max_proposals, seed, head=None, stop_score=None):
    """Segment, group, box-fit and score; the fitted proposals with their quality filled in.

    A proposal the gates refuse scores 0; otherwise ``head`` scores it (without a head:
    p_top x min(1, coverage / 0.5)). With a head the search stops at the first score
    >= ``stop_score``.
    """
    from .boxes import points_in_box

    V, _ = prepare_points(P, voxel_m=net.voxel_m)
    if len(V) < 32:
        return None, V
    prob = _segment(net, V)
    rng = np.random.default_rng(seed)
    stride = max(1, int(np.ceil(len(P) / MAX_POINTS)))
    Ps = P[::stride]
    clusters = _clusters(V, prob)
    total = sum(m for m, _ in clusters) or 1.0
    seeds = []
    for k, (mass, idx) in enumerate(clusters):
        if k and mass < 0.1 * clusters[0][0]:
            break  # the remaining groups are small
        for sub in _peaks(V, prob, idx):
            seeds.append((mass, idx, sub))
    dets = []
    for mass, idx, sub in seeds[:max_proposals]:
        g = V[sub].mean(0)
        plane = _plane_near(V, g, rng)  # the voxel cloud is enough for the support plane
        if plane is None:
            continue
        fit = fit_base_box(Ps, g, robot, plane=plane, seed_points_cam=V[sub])
        if fit is None:
            continue
        inb = points_in_box(V, fit.box, margin_m=0.01)
        q = fit.quality
        q["p_top"] = float(np.mean(np.sort(prob[idx])[-min(len(idx), 40):]))
        q["p_box"] = float(prob[inb].mean()) if inb.any() else 0.0
        q["pos_box"] = float((prob[inb] > 0.5).mean()) if inb.any() else 0.0
        q["log_cluster"] = float(np.log1p(len(idx)))
        q["mass_share"] = float(mass / total)
        q["log_box_points"] = float(np.log1p(q["box_points"]))
        q["rmse_cm"] = float(min(q["rmse_m"], 0.02) * 100)
        fit.prob = q["p_top"]
        q["rejected"] = _gated(q)  # too little of the model seen: no box is trusted
        fit.score = (0.0 if q["rejected"] else head(_feature_vector(q)) if head is not None
                     else float(q["p_top"] * min(1.0, fit.coverage / 0.5)))
        dets.append(fit)
        if head is not None and stop_score is not None and fit.score >= stop_score:
            break
    return dets, V


def _peaks(V, prob, idx, radius=0.1, keep=0.13, max_peaks=2, split_m=0.4):
    """Seed sets inside one group: the points near its probability-mass peaks.

    A group larger than a base with its housing (``split_m`` across) can join the base to
    a neighbouring object or the arm; the base is where the probability mass within
    ``radius`` peaks. Returns up to ``max_peaks`` index arrays (points within ``keep`` of
    each peak, peaks at least 2 x ``keep`` apart), or the whole group.
    """
    X = V[idx]
    if len(idx) < 8 or np.ptp(X, axis=0).max() < split_m:
        return [idx]
    D = np.linalg.norm(X[:, None] - X[None], axis=2)
    dens = (D < radius) @ prob[idx]
    out, taken = [], np.zeros(len(idx), bool)
    for c in np.argsort(-dens):
        if taken[c]:
            continue
        near = D[c] < keep
        out.append(idx[near])
        taken |= D[c] < 2 * keep
        if len(out) == max_peaks:
            break
    return out


@lru_cache(maxsize=1)
def _blas_controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl is in environment.txt
        return None
    import scipy.linalg  # noqa: F401  (loads SciPy's own OpenBLAS, so that it is limited too)
    import scipy.sparse.csgraph  # noqa: F401

    return ThreadpoolController()


def _single_thread_blas():
    """A context with NumPy's BLAS on one thread. Its idle worker threads otherwise spin
    after every small matrix product and take the cores from torch's threads (measured
    here: the network's median time doubled)."""
    import contextlib

    c = _blas_controller()
    return contextlib.nullcontext() if c is None else c.limit(limits=1, user_api="blas")


def detect_base_learned(points_cam, robot: str = "ur5e", *, weights=None,
                        score_threshold: float = 0.5, max_proposals: int = 4,
                        stop_score: float = 0.97, seed: int = 0) -> BoxDetection:
    """Detect the robot base in a full camera-frame cloud (N, 3), metres.

    Returns a :class:`BoxDetection`; ``ok`` is False with reason "base not found"
    when no proposal scores above ``score_threshold``. The score is the learned scoring
    head's probability that the box is the robot base (IoU > 0.5), from the proposal's
    quality measures; without scoring weights it falls back to
    p_top x min(1, coverage / 0.5). Proposals are fitted largest first, at most
    ``max_proposals``; the search stops at a score >= ``stop_score``.
    """
    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    if len(P) < 200:
        return BoxDetection(False, f"too few points in the cloud ({len(P)} < 200)",
                            time_s=time.perf_counter() - t0)
    w = Path(weights) if weights else detection_weights(robot)
    net = _load_net(str(w))
    head = _load_head(str(_head_path(w)))
    with _single_thread_blas():
        res = _detect(P, net, head, robot, score_threshold, max_proposals, stop_score, seed)
    res.time_s = time.perf_counter() - t0
    return res


def _detect(P, net, head, robot, score_threshold, max_proposals, stop_score, seed):
    from .boxes import points_in_box

    dets, V = _proposals(P, net, robot, max_proposals, seed, head=head, stop_score=stop_score)
    if dets is None:
        return BoxDetection(False, "cloud too sparse after the voxel filter")
    dets.sort(key=lambda d: -d.score)
    uniq = []  # de-duplicate proposals that fit the same base
    for d in dets:
        if all(np.linalg.norm(d.centre_cam - u.centre_cam) > 0.05 for u in uniq):
            uniq.append(d)
    for d in uniq[:1]:
        d.roi_index = np.flatnonzero(points_in_box(P, d.box, margin_m=0.01))
    ok = bool(uniq) and uniq[0].score >= score_threshold
    if ok:
        reason = ""
    elif not uniq:
        reason = "base not found: no base-like points"
    elif uniq[0].quality["rejected"]:
        reason = f"base not found: {uniq[0].quality['rejected']}"
    else:
        reason = f"base not found: best score {uniq[0].score:.2f} < {score_threshold}"
    return BoxDetection(ok, reason, uniq)


def _head_path(weights):
    """The scoring head's weights file beside the segmentation weights."""
    w = Path(weights)
    return w.with_name(w.stem + "_score.pt")


@lru_cache(maxsize=2)
def _load_head(path: str):
    """The scoring head as a callable feature vector -> probability, or None if absent."""
    torch = _torch()
    p = Path(path)
    if not p.is_file():
        return None
    state = torch.load(p, map_location="cpu", weights_only=True)
    mu, sd = state.pop("_mu").numpy(), state.pop("_sd").numpy()
    head = ScoreHead(len(mu))
    head.load_state_dict(state)
    head.eval()

    def score(x):
        with torch.no_grad():
            z = torch.from_numpy(((x - mu) / sd).astype(np.float32)[None])
            return float(torch.sigmoid(head(z))[0, 0])

    return score


def ScoreHead(n_in: int = len(SCORE_FEATURES)):
    """The proposal scoring head: a small MLP on the quality measures (a ``torch.nn.Module``)."""
    nn = _torch().nn
    return nn.Sequential(nn.Linear(n_in, 32), nn.ReLU(), nn.Linear(32, 32), nn.ReLU(),
                         nn.Linear(32, 1))


def detect_box_geometric(points_cam, joints_rad, robot: str = "ur5e", *,
                         min_coverage: float = 0.25) -> BoxDetection:
    """The geometric circle detector's best candidate with the same model box fit.

    The baseline of benchmarks/detection.py: :func:`lrbo_lib.detection.detect_base_geometric`
    (which needs the joints for the base's radius profile), its highest circle score
    becomes the box guess, and the box is accepted when the model coverage reaches
    ``min_coverage``. ``score`` = min(1, coverage / 0.5).
    """
    from .boxes import points_in_box
    from .detection import detect_base_geometric, radius_profile
    from .robots import get_robot, reference_cloud

    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    rob = get_robot(robot)
    model, _ = reference_cloud(rob, joints_rad)
    base, _ = reference_cloud(rob, joints_rad, links=rob.reference_links[:2])
    radial = np.linalg.norm(model[:, :2], axis=1)
    det = detect_base_geometric(P, radius_profile_m=radius_profile(base),
                                roi_radius_m=float(radial.max()) + 0.03,
                                roi_height_m=float(model[:, 2].max()) + 0.03, max_candidates=8)
    if not det.ok or not det.candidates:
        return BoxDetection(False, det.reason or "base not found",
                            time_s=time.perf_counter() - t0)
    c = max(det.candidates, key=lambda c: c.score)
    plane = max(det.planes, key=lambda p: abs(p[:3] @ c.normal_cam)) if det.planes else None
    stride = max(1, int(np.ceil(len(P) / MAX_POINTS)))
    fit = fit_base_box(P[::stride], c.centre_cam + 0.05 * c.normal_cam, rob.name, plane=plane)
    if fit is None:
        return BoxDetection(False, "base not found: no support plane under the best circle",
                            time_s=time.perf_counter() - t0)
    fit.score = min(1.0, fit.coverage / 0.5)
    fit.roi_index = np.flatnonzero(points_in_box(P, fit.box, margin_m=0.01))
    ok = fit.coverage >= min_coverage
    return BoxDetection(ok, "" if ok else f"base not found: model coverage "
                        f"{fit.coverage:.2f} < {min_coverage}", [fit], time.perf_counter() - t0)


# ------------------------------------------------------------------------ training
def _housing_mask(scene, robot_name, points, r=0.062):
    """Which ``points`` (camera frame) lie within ``r`` of the shoulder-lift axis: with the
    default 6.2 cm, the upper arm's housing that the box fit's template carries."""
    from .robots import get_robot

    rob = get_robot(robot_name)
    T = scene.T_cam_base @ rob.link_transforms(rob.reference_q(scene.joints_rad))["upper_arm_link"]
    return _lift_axis_distance(points, T) < r


def _scene_sample(scene, voxel_m=VOXEL_M, robot_name="ur5e"):
    """Network inputs and targets of one scene.

    Target 1: base and shoulder, plus the upper arm's housing (what the box fit matches);
    0: everything else, the rest of the arm included; the 2 cm band around the housing
    edge is left out of the loss.
    """
    V, vidx = prepare_points(scene.points_cam, voxel_m=voxel_m)
    lab = scene.labels[vidx]
    shape, near, far, pn, pf, _ = _inputs(V)
    y = (lab == 1).astype(np.float32)
    w = np.ones(len(V), np.float32)
    arm = np.flatnonzero(lab == 2)
    if len(arm) and scene.T_cam_base is not None:
        hous = _housing_mask(scene, robot_name, V[arm])
        y[arm[hous]] = 1.0
        edge = ~hous & _housing_mask(scene, robot_name, V[arm], 0.082)
        w[arm[edge]] = 0.0
    return shape, near, far, pn, pf, y, w


def train_detection(data_dir, out_path=DEFAULT_DET_WEIGHTS, *, epochs: int = 30,
                    lr: float = 2e-3, seed: int = 0, max_scenes: int = 0, log_path=None,
                    progress=None, time_budget_s: float | None = None,
                    voxel_m: float = VOXEL_M, dim: int = 32, hidden: int = 48) -> list:
    """Train the segmentation network on the dataset's train split; write the weights.

    Returns the per-epoch history (loss, validation point IoU/precision/recall on up to
    60 test scenes, for monitoring only); ``log_path`` gets it as JSON lines. With
    ``time_budget_s`` the cosine learning-rate schedule is shortened after the first epoch
    to the number of epochs that fit the budget, so the run still ends annealed.
    """
    torch = _torch()
    from .scenes import load_detection_dataset

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train = load_detection_dataset(data_dir, "train")
    test = load_detection_dataset(data_dir, "test")
    idx = np.arange(len(train)) if not max_scenes else rng.permutation(len(train))[:max_scenes]
    it = progress(idx, total=len(idx), desc="features") if progress else idx
    robot = train.doc["robot"]
    samples = [_scene_sample(train[int(i)], voxel_m, robot) for i in it]
    vi = np.linspace(0, len(test) - 1, min(len(test), 60)).astype(int)
    val = [_scene_sample(test[int(i)], voxel_m, robot) for i in vi]
    pos = sum(float(s[5].sum()) for s in samples)
    neg = sum(float(((1 - s[5]) * s[6]).sum()) for s in samples)
    pos_weight = torch.tensor(min(20.0, neg / max(pos, 1.0)))
    net = DetectionNet(dim, hidden)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    history = []
    log = open(log_path, "w") if log_path else None
    t0 = time.perf_counter()

    def T(a):
        return torch.from_numpy(a)

    planned = epochs
    ep_it = progress(range(epochs), total=epochs, desc="epochs") if progress else range(epochs)
    for ep in ep_it:
        net.train()
        losses = []
        for k in rng.permutation(len(samples)):
            shape, near, far, pn, pf, y, w = samples[k]
            logit = net(T(shape), T(near), T(far), T(pn), T(pf))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(
                logit, T(y), weight=T(w), pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        sched.step()
        net.eval()
        tp = fp = fn = 0.0
        with torch.no_grad():
            for shape, near, far, pn, pf, y, w in val:
                p = torch.sigmoid(net(T(shape), T(near), T(far), T(pn), T(pf))).numpy() > 0.5
                m = w > 0
                tp += float((p & (y > 0) & m).sum())
                fp += float((p & (y == 0) & m).sum())
                fn += float((~p & (y > 0) & m).sum())
        rec = {"epoch": ep + 1, "loss": float(np.mean(losses)),
               "val_point_iou": tp / max(tp + fp + fn, 1.0),
               "val_precision": tp / max(tp + fp, 1.0), "val_recall": tp / max(tp + fn, 1.0),
               "lr": float(sched.get_last_lr()[0]),
               "elapsed_s": round(time.perf_counter() - t0, 1)}
        history.append(rec)
        if log:
            log.write(json.dumps(rec) + "\n")
            log.flush()
        if time_budget_s and ep == 0:  # fit the cosine schedule to the epochs the budget allows
            fit = max(2, int(time_budget_s // max(time.perf_counter() - t0, 1e-3)))
            if fit < planned:
                planned = fit
                sched.T_max = fit
        if ep + 1 >= planned or (time_budget_s and time.perf_counter() - t0 > time_budget_s):
            break
    if log:
        log.close()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    state = net.state_dict()
    state["_dim"] = torch.tensor(net.dim)
    state["_hidden"] = torch.tensor(net.hidden)
    state["_voxel_m"] = torch.tensor(float(voxel_m))
    torch.save(state, out)
    _load_net.cache_clear()
    return history


def train_detection_score(data_dir, weights=DEFAULT_DET_WEIGHTS, *, seed: int = 0,
                          max_proposals: int = 6, steps: int = 600, holdout: float = 0.2,
                          log_path=None, progress=None) -> dict:
    """Train the proposal scoring head on the train split, with the segmentation weights.

    Every train scene goes through segmentation, grouping and the box fit (up to
    ``max_proposals`` proposals); a proposal is positive when its box has 3D IoU > 0.5 with
    the label box (robot-free scenes give negatives only). A seeded ``holdout`` share of
    the train scenes is kept out of the fit and reported. Writes the head beside
    ``weights`` (``<stem>_score.pt``) and returns a summary dict.
    """
    torch = _torch()
    from .boxes import box_iou_3d
    from .scenes import load_detection_dataset

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = _load_net(str(weights))
    train = load_detection_dataset(data_dir, "train")
    it = progress(range(len(train)), total=len(train), desc="proposals") if progress else \
        range(len(train))
    X, Y, G = [], [], []
    for i in it:
        s = train[i]
        dets, _ = _proposals(s.points_cam, net, train.doc["robot"], max_proposals, seed)
        for d in dets or []:
            if d.quality["rejected"]:
                continue  # scored 0 by the gates, never by the head
            X.append(_feature_vector(d.quality))
            Y.append(float(s.box is not None and box_iou_3d(d.box, s.box) > 0.5))
            G.append(i)
    if not X or len(set(Y)) < 2:
        raise ValueError(f"{data_dir}: need both base and non-base proposals to train the "
                         f"scoring head (got {len(X)} proposals)")
    X, Y, G = np.array(X), np.array(Y, np.float32), np.array(G)
    held_scenes = rng.permutation(len(train))[: int(holdout * len(train))]
    held = np.isin(G, held_scenes)
    mu, sd = X[~held].mean(0), X[~held].std(0) + 1e-6
    Xt = torch.from_numpy(((X - mu) / sd).astype(np.float32))
    Yt = torch.from_numpy(Y)
    head = ScoreHead(X.shape[1])
    opt = torch.optim.Adam(head.parameters(), lr=5e-3, weight_decay=1e-3)
    fit_i = torch.from_numpy(np.flatnonzero(~held))
    hist = []
    for step in range(steps):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(
            head(Xt[fit_i])[:, 0], Yt[fit_i])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 50 == 49 or step == steps - 1:
            with torch.no_grad():
                p = torch.sigmoid(head(Xt)[:, 0]).numpy()
            rec = {"step": step + 1, "loss": float(loss.item()),
                   "fit_accuracy": float(((p > 0.5) == (Y > 0.5))[~held].mean()),
                   "holdout_accuracy": float(((p > 0.5) == (Y > 0.5))[held].mean())
                   if held.any() else float("nan")}
            hist.append(rec)
    with torch.no_grad():
        p = torch.sigmoid(head(Xt)[:, 0]).numpy()
    # scene-level check on the holdout: the best proposal per scene
    scene_ok = []  # right answer per holdout scene: the base found, or nothing on an empty one
    for g in held_scenes:
        m = G == g
        best = int(np.argmax(p[m])) if m.any() else -1
        found = best >= 0 and p[m][best] >= 0.5
        if train.records[int(g)]["has_robot"]:
            scene_ok.append(found and Y[m][best] > 0.5)
        else:
            scene_ok.append(not found)
    out = _head_path(weights)
    state = head.state_dict()
    state["_mu"] = torch.from_numpy(mu.astype(np.float32))
    state["_sd"] = torch.from_numpy(sd.astype(np.float32))
    torch.save(state, out)
    _load_head.cache_clear()
    summary = {"proposals": int(len(X)), "positives": int(Y.sum()), "holdout_scenes":
               int(len(np.unique(G[held]))), "history": hist,
               "holdout_scene_accuracy": float(np.mean(scene_ok)) if scene_ok else float("nan"),
               "features": list(SCORE_FEATURES), "weights": str(out)}
    if log_path:
        Path(log_path).write_text(json.dumps(summary, indent=1))
    return summary
