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
5. **Box fit** (:func:`lrbo_lib.detection.boxfit.fit_base_box`, shared with the
   geometric detector's box baseline).
   The support plane is found by RANSAC around the proposal; the start is the centroid
   of the proposal's lowest 9 cm pushed back from the camera; in that plane's frame a
   3-DOF (x, y, yaw) ICP of the base + shoulder + upper-arm-housing template, from 12
   yaws × 5 start positions (batched), places the model; the box is the label box of
   :mod:`lrbo_lib.boxes` at that pose.
6. **Proposal score** (the second stage, like PV-RCNN++'s box confidence). A small MLP
   on the proposal's quality measures (:data:`SCORE_FEATURES`: network probabilities in
   the group and in the box, model coverage overall and per part, the share of observed
   points the model explains, fit RMSE, range, view angle) gives the probability that
   the box is the robot base (3D IoU > 0.5). It is trained by ``train_detection_score``
   on the proposals of the train split
   (:mod:`lrbo_lib.train.detection`). A score below the threshold is "base not found",
   never a made-up box.

All inputs and outputs are metres, camera frame.
"""

from __future__ import annotations

import contextlib
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..boxes import points_in_box
from ..pointcloud import stride_subsample, voxel_down
from ..transforms import check_points
from .boxfit import MAX_POINTS, fit_base_box, plane_near
from .nets import (
    VOXEL_M,
    detection_weights,
    feature_vector,
    load_score,
    load_segmentation,
    score_weights,
)
from .result import Detection

__all__ = ["detect_base_learned", "prepare_points", "proposals", "gate_reason",
           "MIN_COVERAGE", "MIN_SHOULDER_COVERAGE"]

#: a proposal whose fitted model has less of its camera-facing surface observed than this
#: gets score 0 (chosen on the train split: it drops 1 of 628 base proposals there)
MIN_COVERAGE = 0.15
#: ... and so does one whose shoulder (above the base) was hardly seen: a base housing
#: without an arm looks like the base from below (0 of 627 train-split base proposals lower)
MIN_SHOULDER_COVERAGE = 0.1


def gate_reason(q):
    """Why a proposal's quality rules it out before scoring ('' when it does not)."""
    if q["coverage"] < MIN_COVERAGE:
        return (f"only {100 * q['coverage']:.0f}% of the camera-facing base model seen "
                f"(< {100 * MIN_COVERAGE:.0f}%)")
    sh = q.get("coverage_shoulder", 1.0)
    if not sh >= MIN_SHOULDER_COVERAGE:  # NaN: no shoulder surface faces the camera
        return "no shoulder seen above the base (a base housing without an arm?)"
    return ""

def prepare_points(points_cam, max_points: int = MAX_POINTS, voxel_m: float = VOXEL_M):
    """Stride-subsample then voxel-filter; returns (points (K, 3), index into the input (K,))."""
    P = np.asarray(points_cam, dtype=np.float64)
    sub = stride_subsample(len(P), max_points)
    V, idx = voxel_down(P[sub], voxel_m)
    return V, sub[idx]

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

def proposals(P, net, robot, max_proposals, seed, head=None, stop_score=None):
    """Segment, group, box-fit and score; the fitted proposals with their quality filled in.

    A proposal the gates refuse scores 0; otherwise ``head`` scores it (without a head:
    p_top x min(1, coverage / 0.5)). With a head the search stops at the first score
    >= ``stop_score``.
    """
    V, _ = prepare_points(P, voxel_m=net.voxel_m)
    if len(V) < 32:
        return None, V
    prob = net.predict(V)
    rng = np.random.default_rng(seed)
    Ps = P[stride_subsample(len(P), MAX_POINTS)]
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
        plane = plane_near(V, g, rng)  # the voxel cloud is enough for the support plane
        if plane is None:
            continue
        boxfit = fit_base_box(Ps, g, robot, plane=plane, seed_points_cam=V[sub])
        if not boxfit.ok:
            continue
        fit = boxfit.candidate
        inb = points_in_box(V, fit.box, margin_m=0.01)
        q = fit.quality
        q["p_top"] = float(np.mean(np.sort(prob[idx])[-min(len(idx), 40):]))
        q["p_box"] = float(prob[inb].mean()) if inb.any() else 0.0
        q["pos_box"] = float((prob[inb] > 0.5).mean()) if inb.any() else 0.0
        q["log_cluster"] = float(np.log1p(len(idx)))
        q["mass_share"] = float(mass / total)
        q["log_box_points"] = float(np.log1p(q["box_points"]))
        q["rmse_cm"] = float(min(q["rmse_m"], 0.02) * 100)
        q["rejected"] = gate_reason(q)  # too little of the model seen: no box is trusted
        fit.score = (0.0 if q["rejected"] else head(feature_vector(q)) if head is not None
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
    c = _blas_controller()
    return contextlib.nullcontext() if c is None else c.limit(limits=1, user_api="blas")


def detect_base_learned(points_cam, robot: str = "ur5e", *, weights=None,
                        score_threshold: float = 0.5, max_proposals: int = 4,
                        stop_score: float = 0.97, seed: int = 0,
                        device: str = "cpu") -> Detection:
    """Detect the robot base in a full camera-frame cloud (N, 3), metres.

    Returns a :class:`Detection` whose candidates carry boxes; ``ok`` is False with reason
    "base not found" when no proposal scores above ``score_threshold``. The score is the
    learned scoring head's probability that the box is the robot base (IoU > 0.5), from
    the proposal's quality measures. Proposals are fitted largest first, at most
    ``max_proposals``; the search stops at a score >= ``stop_score``. ``weights``: the
    segmentation checkpoint (default: the robot's shipped one); the scoring head must lie
    beside it (``<stem>_score.npz``): a missing file of either is a FileNotFoundError
    naming it.
    """
    t0 = time.perf_counter()
    P = check_points(points_cam, "points_cam")
    if len(P) < 200:
        return Detection(False, f"too few points in the cloud ({len(P)} < 200)",
                         time_s=time.perf_counter() - t0, detector="learned")
    w = Path(weights) if weights else detection_weights(robot)
    net = load_segmentation(str(w), device)
    head = load_score(str(score_weights(w)))
    with _single_thread_blas():
        res = _detect(P, net, head, robot, score_threshold, max_proposals, stop_score, seed)
    res.time_s = time.perf_counter() - t0
    return res


def _detect(P, net, head, robot, score_threshold, max_proposals, stop_score, seed):
    dets, V = proposals(P, net, robot, max_proposals, seed, head=head, stop_score=stop_score)
    if dets is None:
        return Detection(False, "cloud too sparse after the voxel filter", detector="learned")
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
    return Detection(ok, reason, uniq, [d.plane for d in uniq], detector="learned")
