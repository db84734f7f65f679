"""The learned registration's network: pose-invariant FPFH point features, the torch
module for training, and a NumPy forward pass for inference (no torch import on the CPU).

Encoder: a shared MLP (Linear-LayerNorm-ReLU blocks) maps each point's 66 FPFH values to
64, then two rounds of "concatenate with the max over the 16 nearest neighbours, MLP"
widen the receptive field. Every scan point attends to every reference point (the
attention logits are the correspondence scores) and an MLP on [own feature, attended
reference feature] gives its overlap score. Weights are :mod:`lrbo_lib.models`
checkpoints of kind ``registration``.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..models import load_checkpoint, resolve_device, torch_module, weights_path
from ..pointcloud import o3d as open3d
from ..pointcloud import o3d_cloud

__all__ = ["point_features", "neighbours", "reference_inputs", "RegistrationNet",
           "RegistrationModel", "load_registration_model", "DEFAULT_WEIGHTS", "SRC_VOXEL",
           "REF_VOXEL", "N_SRC", "KIND"]

DEFAULT_WEIGHTS = weights_path("registration_ur5e.npz")
KIND = "registration"
SRC_VOXEL, REF_VOXEL = 0.005, 0.015
RADII = (0.025, 0.05)
K_NBR = 16
N_SRC = 512


def point_features(points, *, normals=None, sensor_origin=(0.0, 0.0, 0.0), voxel_m=SRC_VOXEL):
    """Voxel-filtered points (N, 3) and their FPFH features (N, 66) float32.

    With ``normals`` (e.g. the model's) they are carried through the voxel filter;
    otherwise normals are estimated and oriented toward ``sensor_origin``.
    """
    o3d = open3d()
    pc = o3d_cloud(points, normals).voxel_down_sample(voxel_m)
    if normals is None:
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=30))
        pc.orient_normals_towards_camera_location(np.asarray(sensor_origin, np.float64))
    else:
        pc.normalize_normals()
    feats = [np.asarray(o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=r, max_nn=100)).data).T
        for r in RADII]
    return np.asarray(pc.points), (np.hstack(feats) / 100.0).astype(np.float32)


def neighbours(points, k=K_NBR):
    k = min(k, len(points))
    return cKDTree(points).query(points, k=k)[1].astype(np.int64).reshape(len(points), k)



def reference_inputs(model_base, normals_base):
    pts, feats = point_features(model_base, normals=normals_base, voxel_m=REF_VOXEL)
    return pts, feats, neighbours(pts)



def _mlp(nn, sizes):
    """Linear-LayerNorm-ReLU blocks, then a plain Linear output layer."""
    layers = []
    for a, b in zip(sizes[:-2], sizes[1:-1]):
        layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(sizes[-2], sizes[-1]))


def RegistrationNet(in_dim: int = 66, dim: int = 64):
    """Build the network (a ``torch.nn.Module``); see the module docstring."""
    torch = torch_module()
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



def _linear(W, x, name):
    return x @ W[name + ".weight"].T + W[name + ".bias"]


def _mlp_np(W, x, name, n_hidden):
    """Linear-LayerNorm-ReLU blocks (torch's LayerNorm, eps 1e-5), then a Linear."""
    for i in range(n_hidden):
        x = _linear(W, x, f"{name}.{3 * i}")
        mu = x.mean(-1, keepdims=True)
        var = ((x - mu) ** 2).mean(-1, keepdims=True)
        x = (x - mu) / np.sqrt(var + 1e-5) * W[f"{name}.{3 * i + 1}.weight"] + \
            W[f"{name}.{3 * i + 1}.bias"]
        x = np.maximum(x, 0.0)
    return _linear(W, x, f"{name}.{3 * n_hidden}")


class RegistrationModel:
    """The matcher's forward pass on shipped weights (NumPy on the CPU, torch on CUDA)."""

    def __init__(self, arrays: dict, device: str = "cpu"):
        self.W = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
        self.device = resolve_device(device)
        self._torch_net = None
        if self.device != "cpu":
            torch = torch_module()
            net = RegistrationNet()
            net.load_state_dict({k: torch.from_numpy(v) for k, v in self.W.items()})
            self._torch_net = net.eval().to(self.device)

    def encode(self, feats, nbr) -> np.ndarray:
        if self._torch_net is not None:
            torch = torch_module()
            with torch.no_grad():
                return self._torch_net.encode(torch.from_numpy(feats).to(self.device),
                                              torch.from_numpy(nbr).to(self.device)).cpu().numpy()
        W = self.W
        f = _mlp_np(W, feats, "enc", 1)
        f = f + _mlp_np(W, np.concatenate([f, f[nbr].max(1)], 1), "ctx1", 1)
        return f + _mlp_np(W, np.concatenate([f, f[nbr].max(1)], 1), "ctx2", 1)

    def match(self, src_feats, src_nbr, ref_enc):
        """(correspondence logits (N, M), overlap logits (N,)) of scan points to the reference."""
        if self._torch_net is not None:
            torch = torch_module()
            with torch.no_grad():
                lg, ov = self._torch_net(torch.from_numpy(src_feats).to(self.device),
                                         torch.from_numpy(src_nbr).to(self.device),
                                         torch.from_numpy(ref_enc).to(self.device))
            return lg.cpu().numpy(), ov.cpu().numpy()
        W = self.W
        fs = self.encode(src_feats, src_nbr)
        logits = (_linear(W, fs, "q") @ _linear(W, ref_enc, "k").T) * np.exp(W["log_scale"])
        z = logits - logits.max(1, keepdims=True)
        att = np.exp(z)
        att /= att.sum(1, keepdims=True)
        h = np.maximum(_linear(W, np.concatenate([fs, att @ ref_enc], 1), "overlap.0"), 0.0)
        return logits, _linear(W, h, "overlap.2")[:, 0]


@lru_cache(maxsize=4)
def load_registration_model(path: str = str(DEFAULT_WEIGHTS),
                            device: str = "cpu") -> RegistrationModel:
    """The trained matcher from ``path`` (cached); FileNotFoundError with a hint if absent."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no learned registration weights; train them with "
                                "'lrbo train registration --data DIR'")
    _, arrays = load_checkpoint(p, KIND)
    return RegistrationModel(arrays, device)
