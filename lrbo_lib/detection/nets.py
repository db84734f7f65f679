"""The learned detector's networks: input features, torch modules for training, and a
NumPy forward pass for inference (no torch import at inference on the CPU).

Segmentation network ("PPF-EdgeConv", see :mod:`lrbo_lib.detection.learned`): per point,
its eigenvalue shape ratios and range go through an MLP; three factorised EdgeConv layers
(max over neighbours of ReLU(A f_i + B f_j + C ppf_ij), then a node MLP; the third on a
dilated neighbourhood) and a head give one logit per point. The scoring head is a small
MLP on a proposal's quality measures (:data:`SCORE_FEATURES`).

Weights are :mod:`lrbo_lib.models` checkpoints (kinds ``detection-segmentation`` and
``detection-score``). ``device="cuda"`` (or ``"auto"`` with a GPU present) runs the
torch modules on the GPU instead of the NumPy pass.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..models import load_checkpoint, resolve_device, torch_module, weights_path

__all__ = ["K_NBR", "VOXEL_M", "SCORE_FEATURES", "graph_inputs", "feature_vector",
           "DetectionNet", "ScoreHead", "SegmentationModel", "ScoreModel", "load_segmentation",
           "load_score", "detection_weights", "score_weights"]

K_NBR = 16
VOXEL_M = 0.025
SEG_KIND, SCORE_KIND = "detection-segmentation", "detection-score"


def detection_weights(robot_name: str) -> Path:
    """The shipped segmentation weights of ``robot_name`` (only the UR5e has them)."""
    return weights_path(f"detection_{robot_name}.npz")


def score_weights(segmentation_weights) -> Path:
    """The scoring head's weights file beside the segmentation weights (``<stem>_score.npz``)."""
    w = Path(segmentation_weights)
    return w.with_name(w.stem + "_score.npz")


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


def graph_inputs(V):
    """Network inputs of voxel points V (N, 3): shape (N, 4), near/far neighbours (N, k),
    their point-pair features (N, k, 4) and the normals (N, 3)."""
    near, far, n, shape = _graph(V)
    return (shape.astype(np.float32), near.astype(np.int64), far.astype(np.int64),
            _ppf(V, n, near), _ppf(V, n, far), n)


SCORE_FEATURES = ("p_top", "p_box", "pos_box", "log_cluster", "mass_share", "coverage",
                  "coverage_base", "coverage_shoulder", "coverage_housing", "explained",
                  "box_explained", "log_box_points", "rmse_cm", "range_m", "view_cos")


def feature_vector(q):
    """The scoring head's input (len(SCORE_FEATURES),) from a detection's quality dict."""
    v = []
    for k in SCORE_FEATURES:
        x = float(q.get(k, np.nan))
        v.append(-1.0 if not np.isfinite(x) else x)
    return np.array(v, dtype=np.float32)


# ------------------------------------------------------------- torch modules (training)
def DetectionNet(dim: int = 48, hidden: int = 64):
    """Build the segmentation network (a ``torch.nn.Module``); see the module docstring."""
    torch = torch_module()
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


def ScoreHead(n_in: int = len(SCORE_FEATURES)):
    """The proposal scoring head: a small MLP on the quality measures (a ``torch.nn.Module``)."""
    nn = torch_module().nn
    return nn.Sequential(nn.Linear(n_in, 32), nn.ReLU(), nn.Linear(32, 32), nn.ReLU(),
                         nn.Linear(32, 1))


# ------------------------------------------------------------- NumPy inference
def _linear(W, x, name):
    y = x @ W[name + ".weight"].T
    b = W.get(name + ".bias")
    return y + b if b is not None else y


def _relu(x):
    return np.maximum(x, 0.0)


class SegmentationModel:
    """The segmentation network's forward pass on shipped weights; ``predict(V)`` gives the
    per-point base probability of voxel points V (N, 3). ``voxel_m`` is the voxel size the
    network was trained at."""

    def __init__(self, arrays: dict, hparams: dict, device: str = "cpu"):
        self.W = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
        self.dim, self.hidden = int(hparams["dim"]), int(hparams["hidden"])
        self.voxel_m = float(hparams["voxel_m"])
        self.device = resolve_device(device)
        self._torch_net = None
        if self.device != "cpu":
            torch = torch_module()
            net = DetectionNet(self.dim, self.hidden)
            net.load_state_dict({k: torch.from_numpy(v) for k, v in self.W.items()})
            self._torch_net = net.eval().to(self.device)

    def _edge(self, name, f, nbr, ppf):
        W = self.W
        pre = _linear(W, f, name + ".a")[:, None, :] + _linear(W, f, name + ".b")[nbr] + \
            _linear(W, ppf, name + ".c")
        return _relu(_linear(W, _relu(pre).max(1), name + ".out.0"))

    def logits(self, shape, near, far, ppf_near, ppf_far) -> np.ndarray:
        if self._torch_net is not None:
            torch = torch_module()
            with torch.no_grad():
                args = [torch.from_numpy(a).to(self.device)
                        for a in (shape, near, far, ppf_near, ppf_far)]
                return self._torch_net(*args).cpu().numpy()
        W = self.W
        f0 = _relu(_linear(W, _relu(_linear(W, shape, "pt.0")), "pt.2"))
        h1 = self._edge("e1", f0, near, ppf_near)
        h2 = self._edge("e2", h1, near, ppf_near)
        h3 = self._edge("e3", h2, far, ppf_far)
        h = _relu(_linear(W, np.concatenate([h1, h2, h3], 1), "head.0"))
        return _linear(W, h, "head.2")[:, 0]

    def predict(self, V) -> np.ndarray:
        shape, near, far, pn, pf, _ = graph_inputs(np.asarray(V, np.float64))
        z = self.logits(shape, near, far, pn, pf).astype(np.float64)
        with np.errstate(over="ignore"):  # a logit below -709: exp overflows, the score is 0
            return 1.0 / (1.0 + np.exp(-z))


class ScoreModel:
    """The proposal scoring head: ``model(feature_vector(q))`` -> probability (float)."""

    def __init__(self, arrays: dict):
        self.mu, self.sd = arrays["_mu"].astype(np.float32), arrays["_sd"].astype(np.float32)
        self.W = {k: np.asarray(v, np.float32) for k, v in arrays.items()
                  if not k.startswith("_")}

    def __call__(self, x) -> float:
        z = ((np.asarray(x, np.float32) - self.mu) / self.sd)[None]
        W = self.W
        h = _relu(_linear(W, _relu(_linear(W, z, "0")), "2"))
        y = float(_linear(W, h, "4")[0, 0])
        return float(1.0 / (1.0 + np.exp(-y)))


@lru_cache(maxsize=4)
def load_segmentation(path: str, device: str = "cpu") -> SegmentationModel:
    """The segmentation network from a checkpoint (cached). A missing file is a
    FileNotFoundError that says how to train one."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no detection weights; train them with "
                                "'lrbo train detection --data DIR'")
    header, arrays = load_checkpoint(p, SEG_KIND)
    return SegmentationModel(arrays, header["hparams"], device)


@lru_cache(maxsize=4)
def load_score(path: str) -> ScoreModel:
    """The scoring head from a checkpoint (cached); a missing file is an error naming it."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no detection scoring-head weights beside the "
                                "segmentation weights; train them with "
                                "'lrbo train detection --data DIR --stage score'")
    _, arrays = load_checkpoint(p, SCORE_KIND)
    return ScoreModel(arrays)
