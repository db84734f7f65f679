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

Training (:mod:`lrbo_lib.train.registration`) uses the generated registration dataset: per
source point the target is the index of its nearest reference point under the ground
truth (cross-entropy over the reference points) and an overlap label; synthetic
distractors (a support-plane patch and random outliers) are added to the scans so that
the overlap head learns to reject non-base points, as an ROI from a real detector has them.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from ..pointcloud import voxel_down
from ..transforms import invert_transform, make_transform, rotation_error_deg, transform_points
from .icp import refine_icp
from .nets import (
    DEFAULT_WEIGHTS,
    N_SRC,
    load_registration_model,
    neighbours,
    point_features,
    reference_inputs,
)
from .result import (
    MIN_PAIR_FITNESS,
    RegistrationResult,
    alignment_quality,
    coverage_score,
    judge_fitness,
)

__all__ = ["register_learned"]

_REF_CACHE: dict = {}


def _reference_encoding(net, model_base, normals_base):
    key = (id(net), model_base.shape, hash(np.ascontiguousarray(model_base[::97]).tobytes()))
    if key not in _REF_CACHE:
        pts, feats, nbr = reference_inputs(model_base, normals_base)
        enc = net.encode(feats, nbr)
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
                     up_src=None, max_tilt_deg: float = 20.0,
                     min_fitness: float = MIN_PAIR_FITNESS, device: str = "cpu"):
    """Register a partial base scan to the model with the learned matcher (+ ICP).

    Returns a :class:`lrbo_lib.registration.result.RegistrationResult` (``T_cam_base`` maps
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
    t0 = time.perf_counter()
    net = load_registration_model(str(weights or DEFAULT_WEIGHTS), device)
    ref_pts, ref_enc = _reference_encoding(net, np.asarray(model_base, np.float64),
                                           np.asarray(normals_base, np.float64))
    pts, feats = point_features(points_src, sensor_origin=sensor_origin)
    rng = np.random.default_rng(seed)
    if len(pts) > N_SRC:
        keep = np.sort(rng.choice(len(pts), N_SRC, replace=False))
        pts, feats = pts[keep], feats[keep]
    logits, ov = net.match(feats, neighbours(pts), ref_enc)
    z = np.exp(logits - logits.max(1, keepdims=True))
    prob = z / z.sum(1, keepdims=True)
    jk = np.argpartition(-prob, top_k - 1, axis=1)[:, :top_k]  # a few model candidates per point
    pk = np.take_along_axis(prob, jk, axis=1)
    order = np.argsort(-pk, axis=1, kind="stable")  # best first, as torch.topk returns them
    jk, pk = np.take_along_axis(jk, order, axis=1), np.take_along_axis(pk, order, axis=1)
    conf = (pk * (1.0 / (1.0 + np.exp(-ov)))[:, None]).astype(np.float64).ravel()
    jk = jk.ravel()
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
            T = refine_icp(fine, model_base, normals_base, T, tree=tree,
                           max_points=1500).T_cam_base
        Tbs = invert_transform(T)
        src = transform_points(Tbs, fine)
        sc = coverage_score(src, model_base, normals_base,
                             Tbs[:3, :3] @ np.asarray(sensor_origin, np.float64) + Tbs[:3, 3],
                             tree, 0.005)[0]
        if best is None or sc > best[0]:
            best = (sc, T)
        if len(picked) == n_refine:
            break
    T = best[1]
    icp_reason = ""
    if refine:  # the winner gets a last ICP stage on more points
        icp = refine_icp(fine, model_base, normals_base, T, schedule=((0.004, 15),), tree=tree,
                         max_points=3000)
        T, icp_reason = icp.T_cam_base, icp.reason
    q = alignment_quality(fine, model_base, normals_base, T, inlier_m=0.005, tree=tree)
    ok, reason = judge_fitness(q["fitness"], min_fitness)
    if icp_reason:
        ok, reason = False, "; ".join(r for r in (icp_reason, reason) if r)
    return RegistrationResult(T, q["fitness"], q["overlap"], q["inlier_rmse_m"],
                              q["n_inliers"], ok, reason, float("nan"),
                              "learned+icp" if refine else "learned", time.perf_counter() - t0)
