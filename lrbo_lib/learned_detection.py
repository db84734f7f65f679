"""Learned robot-base detection (PV-RCNN++'s role), small enough to train and run on a CPU.

Design ("PPF-EdgeConv segmentation + model box fit")
----------------------------------------------------
1. **Sparse input.** The full cloud (e.g. 640×480) is stride-subsampled to at most 30 000
   points and voxel-filtered at 2 cm: a few thousand points.
2. **Rotation-invariant point graph.** Each point gets its 16 nearest neighbours, a PCA
   normal (oriented toward the camera) and its eigenvalue shape ratios. Every edge
   carries point-pair features (distance, the two normal-to-edge angles, the normal-normal
   angle), which do not change when the camera turns, so an eye-in-hand camera at any
   attitude looks the same to the network.
3. **Segmentation network.** Three factorised EdgeConv layers (max over neighbours of
   ReLU(A·own feature + B·neighbour feature + C·pair features), then a node MLP; the
   third on a dilated neighbourhood) give a receptive field of about 15 cm, the size of the base, and a
   per-point base/not-base logit. Training labels are the simulator's per-point labels
   (base + shoulder); upper-arm points are ignored in the loss.
4. **Proposals.** Points with probability > 0.5 are grouped (5 cm connectivity); the
   groups with the largest probability mass are proposals.
5. **Box fit** (:func:`fit_base_box`, shared with the geometric detector's candidates).
   The support plane is found by RANSAC around the proposal; in that plane's frame a
   3-DOF (x, y, yaw) ICP of the base + shoulder + upper-arm-housing template, started
   from 12 yaws, places the model; the box is the label box of
   :mod:`lrbo_lib.boxes` at that pose. The model coverage of the camera-facing template
   (how much of the expected base surface was seen) and the network's mean probability
   give the score; a score below the threshold is "base not found", never a made-up box.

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
           "train_detection", "DetectionNet", "DEFAULT_DET_WEIGHTS", "prepare_points"]

DEFAULT_DET_WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "models" / "detection_ur5e.pt"
VOXEL_M = 0.02
MAX_POINTS = 30000
K_NBR = 16


@dataclass
class DetectionBox:
    """One detected base: the box, its score, and what the box fit found.

    box : :class:`lrbo_lib.boxes.OrientedBox`, camera frame
    score : 0..1 (network probability x model coverage)
    centre_cam : (3,) base-axis foot on the support plane; normal_cam : (3,) plane normal
    plane : (4,) [n, d] with n.p + d = 0 (camera on the positive side)
    roi_index : (M,) indices into the input cloud of the points inside the box (+1 cm)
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
    nbr = cKDTree(V).query(V, k=2 * k)[1] if len(V) >= 2 * k else \
        cKDTree(V).query(V, k=len(V))[1]
    near = nbr[:, :k]
    Q = V[near] - V[near].mean(1, keepdims=True)
    C = np.einsum("nki,nkj->nij", Q, Q) / k
    w, U = np.linalg.eigh(C)
    n = U[:, :, 0]
    n = np.where((np.einsum("ni,ni->n", n, -V) < 0)[:, None], -n, n)
    w = np.maximum(w, 1e-12)
    s = w.sum(1, keepdims=True)
    shape = np.hstack([w / s, np.linalg.norm(V, axis=1, keepdims=True) / 1.5])
    far = nbr[:, 1::2][:, :k] if nbr.shape[1] >= 2 * k else near
    return near, far, n, shape


def _ppf(V, n, nbr):
    d = V[nbr] - V[:, None, :]
    dist = np.linalg.norm(d, axis=2, keepdims=True)
    dh = d / np.maximum(dist, 1e-9)
    return np.concatenate([dist / 0.05, np.einsum("ni,nki->nk", n, dh)[..., None],
                           np.einsum("nki,nki->nk", n[nbr], dh)[..., None],
                           np.einsum("ni,nki->nk", n, n[nbr])[..., None]], axis=2)


def _inputs(V):
    near, far, n, shape = _graph(V)
    return (shape.astype(np.float32), near.astype(np.int64), far.astype(np.int64),
            _ppf(V, n, near).astype(np.float32), _ppf(V, n, far).astype(np.float32), n)


def _torch():
    try:
        import torch
    except ImportError as e:  # pragma: no cover - torch is in environment.txt
        raise ImportError("learned detection needs torch: pip install torch==2.13.0") from e
    return torch


def DetectionNet(dim: int = 48):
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
            self.dim = dim
            self.pt = mlp([4, 32, dim])
            self.e1 = _Edge(dim, 64, dim)
            self.e2 = _Edge(dim, 64, dim)
            self.e3 = _Edge(dim, 64, dim)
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
    torch = _torch()
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no detection weights; train them with "
                                "'lrbo train detection --data DIR'")
    state = torch.load(p, map_location="cpu", weights_only=True)
    net = DetectionNet(int(state.pop("_dim").item()) if "_dim" in state else 48)
    net.load_state_dict(state)
    net.eval()
    return net


@lru_cache(maxsize=4)
def _template(robot_name: str):
    """Base + shoulder + upper-arm housing in the θ1-yawed base frame (θ1 = 0).

    The housing is the part of the upper arm within 6.2 cm of the shoulder-lift axis: a
    cylinder about that axis, the same for every θ2. Returns fine (5 mm) points and
    normals, coarse (1.5 cm) points, and the label box at θ1 = 0.
    """
    from .detection import voxel_down
    from .robots import get_robot, reference_cloud

    robot = get_robot(robot_name)
    q = np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0])
    P, N = [], []
    for link in ("base", "shoulder_link", "upper_arm_link"):
        p, n = reference_cloud(robot, q, spacing_m=0.005, links=(link,))
        if link == "upper_arm_link":  # the housing: within 6.2 cm of the lift axis
            T = robot.link_transforms(robot.reference_q(q))[link]
            d = p - T[:3, 3]
            d -= np.outer(d @ T[:3, 1], T[:3, 1])
            keep = np.linalg.norm(d, axis=1) < 0.062
            p, n = p[keep], n[keep]
        P.append(p)
        N.append(n)
    P, N = np.vstack(P), np.vstack(N)
    coarse, _ = voxel_down(P, 0.015)
    return P, N, coarse, base_box(robot, q)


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


def _coverage(tmpl, tnrm, Rz, t, cam, obs_tree, tol=0.012):
    """Fraction of the camera-facing template surface with an observed point within tol."""
    R3 = np.eye(3)
    R3[:2, :2] = Rz
    tm = tmpl @ R3.T + np.array([t[0], t[1], 0.0])
    facing = np.einsum("ij,ij->i", tnrm @ R3.T, cam - tm) > 0
    if not facing.any():
        return 0.0
    return float(np.isfinite(obs_tree.query(tm[facing][::2], distance_upper_bound=tol)[0]).mean())


def _kabsch2(A, B):
    """2D rotation R and translation t with B ~ R A + t."""
    ca, cb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


def fit_base_box(points_cam, centre_guess_cam, robot: str = "ur5e", *, plane=None,
                 rng=None, n_yaw: int = 12, n_iter: int = 8):
    """Fit the base box near ``centre_guess_cam`` (a point on or near the base).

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
    foot = g - (g @ n + d) * n
    R = _axis_frame(n)  # columns: plane x, y, up in the camera frame
    rel = (P - foot) @ R
    sel = (rel[:, 2] > 0.008) & (rel[:, 2] < 0.25) & (np.hypot(rel[:, 0], rel[:, 1]) < 0.26)
    obs = rel[sel]
    cam = -foot @ R  # camera centre in the plane frame
    tmpl, tnrm, coarse, box0 = _template(robot)
    if len(obs) < 20:
        return None
    # stage 1: coarse point-to-point ICP in (x, y, yaw) from n_yaw starting yaws
    step_c = max(1, len(obs) // 300)
    oc = obs[::step_c]
    tree_c = cKDTree(coarse)
    starts = []
    for yaw0 in np.linspace(0, 2 * np.pi, n_yaw, endpoint=False):
        Rz, t = _rot2(yaw0), np.zeros(2)
        for tol in (0.05, 0.04, 0.03, 0.02, 0.02):
            o = oc.copy()
            o[:, :2] = (oc[:, :2] - t) @ Rz  # observed -> template frame
            dist, j = tree_c.query(o, distance_upper_bound=tol)
            ok = np.isfinite(dist)
            if ok.sum() < 10:
                break
            Rz, t = _kabsch2(coarse[j[ok], :2], oc[ok, :2])
        o = oc.copy()
        o[:, :2] = (oc[:, :2] - t) @ Rz
        frac = float(np.isfinite(tree_c.query(o, distance_upper_bound=0.012)[0]).mean())
        starts.append((frac, Rz, t))
    starts.sort(key=lambda x: -x[0])
    # stage 2: point-to-plane ICP on the fine template, best three distinct starts
    tree = cKDTree(tmpl)
    obs_tree = cKDTree(obs)
    step_f = max(1, len(obs) // 1500)
    of = obs[::step_f]
    best, tried = None, []
    for frac0, Rz, t in starts:
        yaw = np.arctan2(Rz[1, 0], Rz[0, 0])
        if any(abs((yaw - y2 + np.pi) % (2 * np.pi) - np.pi) < np.radians(20)
               and np.linalg.norm(t - t2) < 0.02 for y2, t2 in tried):
            continue
        tried.append((yaw, t))
        for tol in (0.02, 0.015, 0.01, 0.01, 0.008, 0.008):
            R3 = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                           [0, 0, 1.0]])
            o = of.copy()
            o[:, :2] = (of[:, :2] - t) @ R3[:2, :2]
            dist, j = tree.query(o, distance_upper_bound=tol)
            ok = np.isfinite(dist)
            if ok.sum() < 10:
                break
            m = tmpl[j[ok]] @ R3.T + np.array([t[0], t[1], 0.0])  # model points, plane frame
            nn = tnrm[j[ok]] @ R3.T
            r = np.einsum("ij,ij->i", nn, m - of[ok])
            J = np.stack([nn[:, 0], nn[:, 1], nn[:, 1] * (m[:, 0] - t[0])
                          - nn[:, 0] * (m[:, 1] - t[1])], 1)
            if np.linalg.matrix_rank(J.T @ J) < 3:
                break
            dx = -np.linalg.solve(J.T @ J + 1e-9 * np.eye(3), J.T @ r)
            t = t + dx[:2]
            yaw = yaw + dx[2]
        Rz = _rot2(yaw)
        o = obs.copy()
        o[:, :2] = (obs[:, :2] - t) @ Rz
        dist, _ = tree.query(o, distance_upper_bound=0.01)
        frac = float(np.isfinite(dist).mean())
        cov = _coverage(tmpl, tnrm, Rz, t, cam, obs_tree)
        # observed points explained x expected (camera-facing) model surface seen
        if best is None or frac * cov > best[0]:
            inl = dist[np.isfinite(dist)]
            best = (frac * cov, Rz.copy(), t.copy(),
                    float(np.sqrt(np.mean(inl ** 2))) if len(inl) else np.inf, cov)
        if len(tried) == 3:
            break
    _, Rz, t, rmse, coverage = best
    Rt3 = np.eye(3)
    Rt3[:2, :2] = Rz
    T_cam_plane = make_transform(R, foot)
    T_plane_base = make_transform(Rt3, [t[0], t[1], 0.0])
    box = OrientedBox(T_cam_plane @ T_plane_base @ box0.T_cam_box, box0.size_m)
    centre = foot + R[:, :2] @ t
    return DetectionBox(box, float("nan"), float("nan"), coverage, centre, n.copy(),
                        np.asarray(plane, dtype=np.float64), np.zeros(0, np.int64), rmse)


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


def detect_base_learned(points_cam, robot: str = "ur5e", *, weights=None,
                        score_threshold: float = 0.5, max_proposals: int = 3,
                        seed: int = 0) -> BoxDetection:
    """Detect the robot base in a full camera-frame cloud (N, 3), metres.

    Returns a :class:`BoxDetection`; ``ok`` is False with reason "base not found"
    when no proposal scores above ``score_threshold``.
    """
    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    if len(P) < 200:
        return BoxDetection(False, f"too few points in the cloud ({len(P)} < 200)",
                                time_s=time.perf_counter() - t0)
    net = _load_net(str(weights or DEFAULT_DET_WEIGHTS))
    V, vidx = prepare_points(P)
    if len(V) < 32:
        return BoxDetection(False, "cloud too sparse after the 2 cm voxel filter",
                                time_s=time.perf_counter() - t0)
    prob = _segment(net, V)
    rng = np.random.default_rng(seed)
    stride = max(1, int(np.ceil(len(P) / MAX_POINTS)))
    Ps = P[::stride]
    dets = []
    props = _clusters(V, prob)[:max_proposals]
    for k, (mass, idx) in enumerate(props):
        if k and mass < 0.25 * props[0][0]:
            break  # the remaining proposals are small
        if dets and max(d.score for d in dets) >= 0.8:
            break  # a confident box is in hand
        g = V[idx].mean(0)  # a point on or near the base
        fit = fit_base_box(Ps, g, robot, rng=rng)
        if fit is None:
            continue
        p_mean = float(np.mean(np.sort(prob[idx])[-min(len(idx), 40):]))
        fit.prob = p_mean
        fit.score = float(p_mean * min(1.0, fit.coverage / 0.5))
        dets.append(fit)
    dets.sort(key=lambda d: -d.score)
    # de-duplicate proposals that fit the same base
    uniq = []
    for d in dets:
        if all(np.linalg.norm(d.centre_cam - u.centre_cam) > 0.05 for u in uniq):
            uniq.append(d)
    from .boxes import points_in_box

    for d in uniq[:1]:
        d.roi_index = np.flatnonzero(points_in_box(P, d.box, margin_m=0.01))
    ok = bool(uniq) and uniq[0].score >= score_threshold
    reason = "" if ok else ("base not found: no base-like points" if not uniq else
                            f"base not found: best score {uniq[0].score:.2f} < "
                            f"{score_threshold}")
    return BoxDetection(ok, reason, uniq, time.perf_counter() - t0)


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
def _scene_sample(scene):
    V, vidx = prepare_points(scene.points_cam)
    lab = scene.labels[vidx]
    shape, near, far, pn, pf, _ = _inputs(V)
    y = (lab == 1).astype(np.float32)
    w = np.where(lab == 2, 0.0, 1.0).astype(np.float32)  # upper arm: ignored
    return shape, near, far, pn, pf, y, w


def train_detection(data_dir, out_path=DEFAULT_DET_WEIGHTS, *, epochs: int = 30,
                    lr: float = 2e-3, seed: int = 0, max_scenes: int = 0, log_path=None,
                    progress=None, time_budget_s: float | None = None) -> list:
    """Train the segmentation network on the dataset's train split; write the weights.

    Returns the per-epoch history (loss, validation point IoU/precision/recall on up to
    60 test scenes); ``log_path`` gets it as JSON lines.
    """
    torch = _torch()
    from .scenes import load_detection_dataset

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train = load_detection_dataset(data_dir, "train")
    test = load_detection_dataset(data_dir, "test")
    idx = np.arange(len(train)) if not max_scenes else rng.permutation(len(train))[:max_scenes]
    it = progress(idx, total=len(idx), desc="features") if progress else idx
    samples = [_scene_sample(train[int(i)]) for i in it]
    vi = np.linspace(0, len(test) - 1, min(len(test), 60)).astype(int)
    val = [_scene_sample(test[int(i)]) for i in vi]
    pos = sum(float(s[5].sum()) for s in samples)
    neg = sum(float(((1 - s[5]) * s[6]).sum()) for s in samples)
    pos_weight = torch.tensor(min(20.0, neg / max(pos, 1.0)))
    net = DetectionNet()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    history = []
    log = open(log_path, "w") if log_path else None
    t0 = time.perf_counter()

    def T(a):
        return torch.from_numpy(a)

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
        if time_budget_s and time.perf_counter() - t0 > time_budget_s:
            break
    if log:
        log.close()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    state = net.state_dict()
    state["_dim"] = torch.tensor(net.dim)
    torch.save(state, out)
    _load_net.cache_clear()
    return history
