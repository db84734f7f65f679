"""Learned robot-base registration (PREDATOR's role), small enough to train on a CPU.

Architecture ("FPFH-attention matcher")
---------------------------------------
1. **Rotation-invariant point features.** Both clouds are voxel filtered (5 mm source,
   1.5 cm reference). Each point gets FPFH histograms at two radii (2.5 and 5 cm), 66
   values. Source normals are oriented toward the sensor, reference normals are the
   model's outward normals. Nothing in the network sees coordinates, so the prediction
   does not depend on the arbitrary pose of the scan.
2. **Encoder with context.** A shared MLP maps the 66 values to 64, then two rounds of
   "concatenate with the max over the 16 nearest neighbours, MLP" widen the receptive
   field (PointNet++-style set abstraction on features only, still pose invariant).
3. **Cross-attention to the reference** (PREDATOR's overlap-attention idea): every
   source point attends to every reference point; the attention logits are the
   correspondence scores, and an MLP on [own feature, attended reference feature] gives
   a per-point overlap/matchability score (is this point on the robot base at all?).
4. **Robust estimate.** Each scan point proposes its 3 most likely model points; the
   512 most confident proposals (attention probability x overlap score) feed a
   vectorised 3-point RANSAC whose triplets must be rigid-consistent (edge lengths agree
   within 2 cm), with a weighted SVD (Kabsch) refit on the inliers. The 5 best distinct
   hypotheses are refined with lrbo's point-to-plane ICP and the one with the best
   fitness x coverage wins.

Training (:func:`train_registration`) uses the generated registration dataset: per
source point the target is the index of its nearest reference point under the ground
truth (cross-entropy over the reference points) and an overlap label; synthetic
distractors (a support-plane patch and random outliers) are added to the scans so that
the overlap head learns to reject non-base points, as an ROI from a real detector has them.
"""

from __future__ import annotations

import json
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .transforms import invert_transform, make_transform, rotation_error_deg

__all__ = ["point_features", "RegistrationNet", "train_registration", "register_learned",
           "load_registration_model", "DEFAULT_WEIGHTS"]

DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "models" / "registration_ur5e.pt"
SRC_VOXEL, REF_VOXEL = 0.005, 0.015
RADII = (0.025, 0.05)
K_NBR = 16
N_SRC = 512


def point_features(points, *, normals=None, sensor_origin=(0.0, 0.0, 0.0), voxel_m=SRC_VOXEL):
    """Voxel-filtered points (N, 3) and their FPFH features (N, 66) float32.

    With ``normals`` (e.g. the model's) they are carried through the voxel filter;
    otherwise normals are estimated and oriented toward ``sensor_origin``.
    """
    from ._o3d import o3d as _load_o3d

    o3d = _load_o3d()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    pc = pc.voxel_down_sample(voxel_m)
    if normals is None:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=30))
        pc.orient_normals_towards_camera_location(np.asarray(sensor_origin, np.float64))
    else:
        pc.normalize_normals()
    feats = [np.asarray(o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=r, max_nn=100)).data).T
        for r in RADII]
    return np.asarray(pc.points), (np.hstack(feats) / 100.0).astype(np.float32)


def _neighbours(points, k=K_NBR):
    k = min(k, len(points))
    return cKDTree(points).query(points, k=k)[1].astype(np.int64).reshape(len(points), k)


def _torch():
    import torch

    return torch


def _mlp(nn, sizes):
    """Linear-LayerNorm-ReLU blocks, then a plain Linear output layer."""
    layers = []
    for a, b in zip(sizes[:-2], sizes[1:-1]):
        layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(sizes[-2], sizes[-1]))


def RegistrationNet(in_dim: int = 66, dim: int = 64):
    """Build the network (a ``torch.nn.Module``); see the module docstring."""
    torch = _torch()
    nn = torch.nn

    class _Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.enc = _mlp(nn, [in_dim, 128, dim])
            self.ctx1 = _mlp(nn, [2 * dim, 128, dim])
            self.ctx2 = _mlp(nn, [2 * dim, 128, dim])
            self.q = nn.Linear(dim, dim)
            self.k = nn.Linear(dim, dim)
            self.overlap = nn.Sequential(nn.Linear(2 * dim, 64), nn.ReLU(), nn.Linear(64, 1))
            self.log_scale = nn.Parameter(torch.tensor(np.log(dim ** -0.5 * 4), dtype=torch.float32))

        def encode(self, feats, nbr):
            f = self.enc(feats)
            f = f + self.ctx1(torch.cat([f, f[nbr].amax(1)], 1))
            f = f + self.ctx2(torch.cat([f, f[nbr].amax(1)], 1))
            return f

        def forward(self, src_feats, src_nbr, ref_enc):
            fs = self.encode(src_feats, src_nbr)
            logits = (self.q(fs) @ self.k(ref_enc).T) * self.log_scale.exp()
            att = torch.softmax(logits, 1)
            ov = self.overlap(torch.cat([fs, att @ ref_enc], 1)).squeeze(1)
            return logits, ov

    return _Net()


# ------------------------------------------------------------------------ training data
def _distractors(rng, T_src_base, sensor_origin, n_base):
    """Support-plane patch (base z = 0 annulus, camera side) + uniform outliers, source frame."""
    out = []
    if rng.random() < 0.7:
        n = int(n_base * rng.uniform(0.2, 0.8))
        r = np.sqrt(rng.uniform(0.09 ** 2, 0.4 ** 2, n))
        phi = rng.uniform(0, 2 * np.pi, n)
        P = np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.normal(0, 0.001, n)])
        P = P @ T_src_base[:3, :3].T + T_src_base[:3, 3]
        cam_dir = sensor_origin - T_src_base[:3, 3]
        out.append(P[(P - T_src_base[:3, 3]) @ cam_dir > -0.05 * np.linalg.norm(cam_dir)])
    if rng.random() < 0.5:
        lo, hi = T_src_base[:3, 3] - 0.4, T_src_base[:3, 3] + 0.4
        out.append(rng.uniform(lo, hi, (int(0.03 * n_base), 3)))
    return np.vstack(out) if out else np.zeros((0, 3))


def _training_sample(pair, ref_pts, ref_tree, rng, with_distractors=True):
    base = pair.source_points
    extra = (_distractors(rng, pair.T_src_base, pair.sensor_origin, len(base))
             if with_distractors else np.zeros((0, 3)))
    pts, feats = point_features(np.vstack([base, extra]), sensor_origin=pair.sensor_origin)
    if len(pts) > N_SRC:
        keep = rng.choice(len(pts), N_SRC, replace=False)
        pts, feats = pts[keep], feats[keep]
    Ti = invert_transform(pair.T_src_base)
    d, j = ref_tree.query(pts @ Ti[:3, :3].T + Ti[:3, 3])
    return feats, _neighbours(pts), j.astype(np.int64), (d < 0.012).astype(np.float32)


def _jitter(feats, rng, sigma=0.01):
    """Feature-space augmentation: small noise on the (fixed, precomputed) histograms."""
    return (feats + rng.normal(0, sigma, feats.shape)).astype(np.float32)


def _reference_inputs(model_base, normals_base):
    pts, feats = point_features(model_base, normals=normals_base, voxel_m=REF_VOXEL)
    return pts, feats, _neighbours(pts)


def train_registration(data_dir, out_path=DEFAULT_WEIGHTS, *, robot: str = "ur5e",
                       epochs: int = 30, lr: float = 2e-3, seed: int = 0,
                       max_pairs: int = 0, batch_size: int = 8, log_path=None, progress=None,
                       time_budget_s: float | None = None) -> dict:
    """Train the matcher on the dataset's train split; write weights; return the history.

    ``progress``: optional callable like ``tqdm`` (the library never prints). The
    per-epoch log (loss, correspondence recall at 2 cm on the test split) goes to
    ``log_path`` as JSON lines when given.
    """
    torch = _torch()
    from .datasets import load_registration_dataset

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train = load_registration_dataset(data_dir, "train", robot)
    test = load_registration_dataset(data_dir, "test", robot)
    ref_pts, ref_feats, ref_nbr = _reference_inputs(train.reference_points,
                                                    train.reference_normals)
    ref_tree = cKDTree(ref_pts)
    idx = np.arange(len(train)) if not max_pairs else rng.permutation(len(train))[:max_pairs]
    val_idx = np.linspace(0, len(test) - 1, min(len(test), 40)).astype(int)
    val = [_training_sample(test[int(i)], ref_pts, ref_tree, np.random.default_rng(int(i)))
           for i in val_idx]
    it = progress(idx, total=len(idx), desc="features") if progress else idx
    samples = [_training_sample(train[int(i)], ref_pts, ref_tree, rng) for i in it]
    net = RegistrationNet()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, epochs))
    rf = torch.from_numpy(ref_feats)
    rn = torch.from_numpy(ref_nbr)
    bce = torch.nn.BCEWithLogitsLoss()
    history = []
    log = open(log_path, "w") if log_path else None
    t0 = time.perf_counter()
    ep_iter = progress(range(epochs), total=epochs, desc="epochs") if progress else range(epochs)
    for ep in ep_iter:
        net.train()
        losses = []
        order = rng.permutation(len(samples))
        for b in range(0, len(order), batch_size):
            ref_enc = net.encode(rf, rn)  # one reference encoding per batch
            loss = 0.0
            for k in order[b:b + batch_size]:
                feats, nbr, j, pos = samples[k]
                feats = _jitter(feats, rng)
                logits, ov = net(torch.from_numpy(feats), torch.from_numpy(nbr), ref_enc)
                pos_t = torch.from_numpy(pos)
                m = pos_t > 0.5
                li = bce(ov, pos_t)
                if m.any():
                    li = li + torch.nn.functional.cross_entropy(logits[m],
                                                                torch.from_numpy(j)[m])
                loss = loss + li / len(order[b:b + batch_size])
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        sched.step()
        recall, ov_acc = _evaluate(net, val, rf, rn, ref_pts)
        rec = {"epoch": ep + 1, "loss": float(np.mean(losses)), "val_recall_2cm": recall,
               "val_overlap_acc": ov_acc, "lr": float(opt.param_groups[0]["lr"]),
               "elapsed_s": round(time.perf_counter() - t0, 1)}
        history.append(rec)
        if log:
            log.write(json.dumps(rec) + "\n")
            log.flush()
        if time_budget_s and time.perf_counter() - t0 > time_budget_s:
            break
    if log:
        log.close()
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": net.state_dict(), "robot": robot, "history": history,
                "seed": seed, "epochs": len(history), "format": "lrbo-registration-v1"},
               out_path)
    return {"history": history, "weights": str(out_path)}


def _evaluate(net, samples, rf, rn, ref_pts):
    torch = _torch()
    net.eval()
    hits, n, ok, m = 0, 0, 0, 0
    with torch.no_grad():
        ref_enc = net.encode(rf, rn)
        for feats, nbr, j, pos in samples:
            logits, ov = net(torch.from_numpy(feats), torch.from_numpy(nbr), ref_enc)
            pred = logits.argmax(1).numpy()
            sel = pos > 0.5
            d = np.linalg.norm(ref_pts[pred[sel]] - ref_pts[j[sel]], axis=1)
            hits += int(np.sum(d < 0.02))
            n += int(sel.sum())
            ok += int(np.sum((ov.numpy() > 0) == sel))
            m += len(sel)
    return hits / max(n, 1), ok / max(m, 1)


# ---------------------------------------------------------------------------- inference
@lru_cache(maxsize=4)
def load_registration_model(path=str(DEFAULT_WEIGHTS)):
    """The trained network from ``path`` (cached); FileNotFoundError with a hint if absent."""
    torch = _torch()
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no learned registration weights; train them with "
                                "'lrbo train registration --data DIR'")
    ck = torch.load(p, map_location="cpu", weights_only=False)
    if ck.get("format") != "lrbo-registration-v1":
        raise ValueError(f"{p}: not lrbo registration weights (format {ck.get('format')!r})")
    net = RegistrationNet()
    net.load_state_dict(ck["state_dict"])
    net.eval()
    return net


_REF_CACHE: dict = {}


def _reference_encoding(net, model_base, normals_base):
    torch = _torch()
    key = (id(net), model_base.shape, hash(np.ascontiguousarray(model_base[::97]).tobytes()))
    if key not in _REF_CACHE:
        pts, feats, nbr = _reference_inputs(model_base, normals_base)
        with torch.no_grad():
            enc = net.encode(torch.from_numpy(feats), torch.from_numpy(nbr))
        if len(_REF_CACHE) > 8:
            _REF_CACHE.clear()
        _REF_CACHE[key] = (pts, enc)
    return _REF_CACHE[key]


def _kabsch(A, B, w=None):
    """Batched weighted Kabsch: R, t with B ~ R A + t. A, B: (..., n, 3)."""
    w = np.ones(A.shape[:-1]) if w is None else w
    w = w / w.sum(-1, keepdims=True)
    ca, cb = (w[..., None] * A).sum(-2), (w[..., None] * B).sum(-2)
    H = np.einsum("...ni,...nj->...ij", w[..., None] * (A - ca[..., None, :]),
                  B - cb[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("...ij,...jk->...ik", Vt.swapaxes(-1, -2),
                                        U.swapaxes(-1, -2))))
    D = np.zeros(H.shape)
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    R = np.einsum("...ij,...jk,...kl->...il", Vt.swapaxes(-1, -2), D, U.swapaxes(-1, -2))
    return R, cb - np.einsum("...ij,...j->...i", R, ca)


def register_learned(points_src, model_base, normals_base, *, sensor_origin=(0.0, 0.0, 0.0),
                     weights=None, n_corr: int = 1024, n_hyp: int = 2000, top_k: int = 5,
                     inlier_m=0.02,
                     n_refine: int = 5, seed: int = 0, refine: bool = True,
                     up_src=None, max_tilt_deg: float = 20.0, min_fitness: float = 0.8):
    """Register a partial base scan to the model with the learned matcher (+ ICP).

    Returns a :class:`lrbo_lib.registration.RegistrationResult` (``T_cam_base`` maps
    model/base points into the source frame). ``sensor_origin``: camera centre in the
    source frame (the origin for a camera-frame ROI).

    ``result.ok`` is False (with ``result.reason``) when fewer than ``min_fitness`` of the
    scan points lie within 5 mm of the aligned model (on the simulated test split correct
    alignments score about 0.95-1.0, wrong ones 0.6 or less; noisier far scans score lower).

    ``up_src``: optional unit normal of the support plane in the source frame (e.g. the
    detector's ``normal_cam``). The base stands on that plane, so RANSAC hypotheses whose
    base z axis is more than ``max_tilt_deg`` from it (an upside-down or toppled fit of
    the nearly symmetric base) are dropped before ICP; if none survive, all are kept.
    """
    torch = _torch()
    from .detection import voxel_down
    from .registration import RegistrationResult, _coverage_score, alignment_quality, refine_icp

    t0 = time.perf_counter()
    net = load_registration_model(str(weights or DEFAULT_WEIGHTS))
    ref_pts, ref_enc = _reference_encoding(net, np.asarray(model_base, np.float64),
                                           np.asarray(normals_base, np.float64))
    pts, feats = point_features(points_src, sensor_origin=sensor_origin)
    rng = np.random.default_rng(seed)
    if len(pts) > N_SRC:
        keep = np.sort(rng.choice(len(pts), N_SRC, replace=False))
        pts, feats = pts[keep], feats[keep]
    with torch.no_grad():
        logits, ov = net(torch.from_numpy(feats), torch.from_numpy(_neighbours(pts)), ref_enc)
        prob = torch.softmax(logits, 1)
        pk, jk = prob.topk(top_k, dim=1)  # a few model candidates per scan point
        conf = (pk * torch.sigmoid(ov)[:, None]).numpy().astype(np.float64).ravel()
        jk = jk.numpy().ravel()
    src_i = np.repeat(np.arange(len(pts)), top_k)
    top = np.argsort(-conf)[:n_corr]
    A, B, w = pts[src_i[top]], ref_pts[jk[top]], conf[top] + 1e-9
    # 3-point RANSAC, hypotheses drawn by confidence; A (source) -> B (base frame).
    # Triplets must be rigid-consistent (edge lengths agree within 2 cm, edges > 3 cm).
    cand = rng.choice(len(top), size=(8 * n_hyp, 3), p=w / w.sum())
    ea = np.linalg.norm(A[cand] - A[np.roll(cand, 1, axis=1)], axis=2)
    eb = np.linalg.norm(B[cand] - B[np.roll(cand, 1, axis=1)], axis=2)
    good = np.all((np.abs(ea - eb) < 0.02) & (ea > 0.03), axis=1)
    tri = cand[good][:n_hyp]
    if len(tri) == 0:
        tri = cand[:n_hyp]
    R, t = _kabsch(A[tri], B[tri])
    # score every hypothesis on a quarter of the correspondences, the best 256 on all
    sub = np.argsort(-w)[: max(64, len(w) // 4)]
    moved = np.einsum("hij,nj->hni", R, A[sub]) + t[:, None, :]
    pre = ((np.sum((moved - B[sub][None]) ** 2, axis=2) < inlier_m ** 2) * w[sub][None]).sum(1)
    if up_src is not None:
        up = np.asarray(up_src, np.float64)
        up = up / np.linalg.norm(up)
        # R maps source -> base; the base z axis in the source frame is R[2, :]
        upright = R[:, 2, :] @ up > np.cos(np.radians(max_tilt_deg))
        if upright.any():
            pre = np.where(upright, pre, -1.0)
    keep = np.argsort(-pre)[:256]
    R, t = R[keep], t[keep]
    moved = np.einsum("hij,nj->hni", R, A) + t[:, None, :]
    score = ((np.sum((moved - B[None]) ** 2, axis=2) < inlier_m ** 2) * w[None]).sum(1)
    order = np.argsort(-score)
    if up_src is not None and upright.any():
        order = order[upright[keep][order]]
    fine, _ = voxel_down(np.asarray(points_src, np.float64), 0.003)
    tree = cKDTree(model_base)
    best = None
    picked = []
    for h in order:
        Rh = R[h]
        if any(rotation_error_deg(Rh, R[g]) < 10 and np.linalg.norm(t[h] - t[g]) < 0.03
               for g in picked):
            continue
        picked.append(h)
        inl = np.linalg.norm(moved[h] - B, axis=1) < inlier_m
        Rr, tr = _kabsch(A[inl], B[inl], w[inl]) if inl.sum() >= 3 else (Rh, t[h])
        T_base_src = make_transform(Rr, tr)
        T = invert_transform(T_base_src)
        if refine:
            T = refine_icp(fine, model_base, normals_base, T, tree=tree, max_points=1500)
        Tbs = invert_transform(T)
        src = fine @ Tbs[:3, :3].T + Tbs[:3, 3]
        sc = _coverage_score(src, model_base, normals_base,
                             Tbs[:3, :3] @ np.asarray(sensor_origin, np.float64) + Tbs[:3, 3],
                             tree, 0.005)[0]
        if best is None or sc > best[0]:
            best = (sc, T)
        if len(picked) == n_refine:
            break
    T = best[1]
    if refine:  # the winner gets a last ICP stage on more points
        T = refine_icp(fine, model_base, normals_base, T, schedule=((0.004, 15),), tree=tree,
                       max_points=3000)
    q = alignment_quality(fine, model_base, normals_base, T, inlier_m=0.005, tree=tree)
    ok = bool(q["fitness"] >= min_fitness)
    return RegistrationResult(T, q["fitness"], q["overlap"], q["inlier_rmse_m"],
                              q["n_inliers"], float("nan"),
                              "learned+icp" if refine else "learned",
                              time.perf_counter() - t0, ok=ok,
                              reason="" if ok else f"low fitness {q['fitness']:.2f} < "
                              f"{min_fitness} (share of scan points within 5 mm of the model)")
