"""Training of the learned base detector (torch, CPU): the segmentation network, then the
proposal scoring head. Both read a detection dataset from :mod:`lrbo_lib.sim.scenes` and
write :mod:`lrbo_lib.models` checkpoints; fixed seeds."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..boxes import box_iou_3d
from ..detection.boxfit import lift_axis_distance
from ..detection.learned import prepare_points, proposals
from ..detection.nets import (
    SCORE_FEATURES,
    VOXEL_M,
    DetectionNet,
    ScoreHead,
    detection_weights,
    feature_vector,
    graph_inputs,
    load_score,
    load_segmentation,
    score_weights,
    torch_module,
)
from ..models import save_checkpoint
from ..robots import get_robot
from ..sim.scenes import load_detection_dataset

__all__ = ["train_detection", "train_detection_score", "DEFAULT_DET_WEIGHTS"]

DEFAULT_DET_WEIGHTS = detection_weights("ur5e")


def _housing_mask(scene, robot_name, points, r=0.062):
    """Which ``points`` (camera frame) lie within ``r`` of the shoulder-lift axis: with the
    default 6.2 cm, the upper arm's housing that the box fit's template carries."""
    rob = get_robot(robot_name)
    T = scene.T_cam_base @ rob.link_transforms(rob.reference_q(scene.joints_rad))["upper_arm_link"]
    return lift_axis_distance(points, T) < r


def _scene_sample(scene, voxel_m=VOXEL_M, robot_name="ur5e"):
    """Network inputs and targets of one scene.

    Target 1: base and shoulder, plus the upper arm's housing (what the box fit matches);
    0: everything else, the rest of the arm included; the 2 cm band around the housing
    edge is left out of the loss.
    """
    V, vidx = prepare_points(scene.points_cam, voxel_m=voxel_m)
    lab = scene.labels[vidx]
    shape, near, far, pn, pf, _ = graph_inputs(V)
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
    torch = torch_module()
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
    save_checkpoint(out, "detection-segmentation",
                    {k: v.detach().numpy() for k, v in net.state_dict().items()},
                    hparams={"dim": int(net.dim), "hidden": int(net.hidden),
                             "voxel_m": float(voxel_m)},
                    meta={"robot": robot, "seed": seed, "epochs": len(history),
                          "train_scenes": len(samples)})
    load_segmentation.cache_clear()
    return history


def train_detection_score(data_dir, weights=DEFAULT_DET_WEIGHTS, *, seed: int = 0,
                          max_proposals: int = 6, steps: int = 600, holdout: float = 0.2,
                          log_path=None, progress=None) -> dict:
    """Train the proposal scoring head on the train split, with the segmentation weights.

    Every train scene goes through segmentation, grouping and the box fit (up to
    ``max_proposals`` proposals); a proposal is positive when its box has 3D IoU > 0.5 with
    the label box (robot-free scenes give negatives only). A seeded ``holdout`` share of
    the train scenes is kept out of the fit and reported. Writes the head beside
    ``weights`` (``<stem>_score.npz``) and returns a summary dict.
    """
    torch = torch_module()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = load_segmentation(str(weights))
    train = load_detection_dataset(data_dir, "train")
    it = progress(range(len(train)), total=len(train), desc="proposals") if progress else \
        range(len(train))
    X, Y, G = [], [], []
    for i in it:
        s = train[i]
        dets, _ = proposals(s.points_cam, net, train.doc["robot"], max_proposals, seed)
        for d in dets or []:
            if d.quality["rejected"]:
                continue  # scored 0 by the gates, never by the head
            X.append(feature_vector(d.quality))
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
    out = score_weights(weights)
    arrays = {k: v.detach().numpy() for k, v in head.state_dict().items()}
    arrays["_mu"], arrays["_sd"] = mu.astype(np.float32), sd.astype(np.float32)
    save_checkpoint(out, "detection-score", arrays,
                    hparams={"features": list(SCORE_FEATURES)}, meta={"seed": seed})
    load_score.cache_clear()
    summary = {"proposals": int(len(X)), "positives": int(Y.sum()), "holdout_scenes":
               int(len(np.unique(G[held]))), "history": hist,
               "holdout_scene_accuracy": float(np.mean(scene_ok)) if scene_ok else float("nan"),
               "features": list(SCORE_FEATURES), "weights": str(out)}
    if log_path:
        Path(log_path).write_text(json.dumps(summary, indent=1))
    return summary
