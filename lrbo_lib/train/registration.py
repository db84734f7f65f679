"""Training of the learned registration (torch, CPU) on a registration dataset from
:mod:`lrbo_lib.sim.pairs`; writes a :mod:`lrbo_lib.models` checkpoint. Fixed seeds."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..models import save_checkpoint, torch_module
from ..registration.nets import (
    DEFAULT_WEIGHTS,
    KIND,
    N_SRC,
    RegistrationNet,
    load_registration_model,
    neighbours,
    point_features,
    reference_inputs,
)
from ..sim.pairs import load_registration_dataset
from ..transforms import invert_transform, transform_points

__all__ = ["train_registration", "DEFAULT_WEIGHTS"]


def _distractors(rng, T_src_base, sensor_origin, n_base):
    """Support-plane patch (base z = 0 annulus, camera side) + uniform outliers, source frame."""
    out = []
    if rng.random() < 0.7:
        n = int(n_base * rng.uniform(0.2, 0.8))
        r = np.sqrt(rng.uniform(0.09 ** 2, 0.4 ** 2, n))
        phi = rng.uniform(0, 2 * np.pi, n)
        P = np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.normal(0, 0.001, n)])
        P = transform_points(T_src_base, P)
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
    d, j = ref_tree.query(transform_points(Ti, pts))
    return feats, neighbours(pts), j.astype(np.int64), (d < 0.012).astype(np.float32)


def _jitter(feats, rng, sigma=0.01):
    """Feature-space augmentation: small noise on the (fixed, precomputed) histograms."""
    return (feats + rng.normal(0, sigma, feats.shape)).astype(np.float32)



def train_registration(data_dir, out_path=DEFAULT_WEIGHTS, *, robot: str = "ur5e",
                       epochs: int = 30, lr: float = 2e-3, seed: int = 0,
                       max_pairs: int = 0, batch_size: int = 8, log_path=None, progress=None,
                       time_budget_s: float | None = None) -> dict:
    """Train the matcher on the dataset's train split; write weights; return the history.

    ``progress``: optional callable like ``tqdm`` (the library never prints). The
    per-epoch log (loss, correspondence recall at 2 cm on the test split) goes to
    ``log_path`` as JSON lines when given.
    """
    torch = torch_module()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train = load_registration_dataset(data_dir, "train", robot)
    test = load_registration_dataset(data_dir, "test", robot)
    ref_pts, ref_feats, ref_nbr = reference_inputs(train.reference_points,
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
    save_checkpoint(out_path, KIND, {k: v.detach().numpy() for k, v in net.state_dict().items()},
                    hparams={"in_dim": 66, "dim": 64},
                    meta={"robot": robot, "seed": seed, "epochs": len(history)})
    load_registration_model.cache_clear()
    return {"history": history, "weights": str(out_path)}


def _evaluate(net, samples, rf, rn, ref_pts):
    torch = torch_module()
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
