"""The learned registration: a 1-epoch training smoke test and the inference API.

Simulated data only. Accuracy of the shipped weights is measured by
benchmarks/registration.py, not here."""

import numpy as np
import pytest

pytest.importorskip("torch")

from lrbo_lib import learned_registration as L  # noqa: E402
from lrbo_lib.datasets import generate_registration_dataset, load_registration_dataset  # noqa: E402
from lrbo_lib.registration import RegistrationResult  # noqa: E402


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("reg")
    generate_registration_dataset(d, n_viewpoints=4, n_augment=2, seed=5)
    return d


def test_features_are_pose_invariant():
    """FPFH inputs see no coordinates: a rigidly moved cloud gives the same features."""
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from lrbo_lib.robots import reference_cloud

    pts, nrm = reference_cloud("ur5e", np.zeros(6))
    pts, nrm = pts[::8], nrm[::8]
    R = Rotation.random(random_state=np.random.default_rng(0)).as_matrix()
    t = np.array([0.3, -0.2, 1.0])
    P, F = L.point_features(pts, normals=nrm, voxel_m=1e-5)  # no voxel merging
    P2, F2 = L.point_features(pts @ R.T + t, normals=nrm @ R.T, voxel_m=1e-5)
    d, j = cKDTree(P2).query(P @ R.T + t)
    assert F.shape == (len(P), 66) and F.dtype == np.float32 and np.max(d) < 1e-6
    # FPFH keeps the 100 nearest neighbours: rounding can swap a few at the cut, so the
    # features agree closely (not bit for bit); other points' features differ a lot
    moved = np.abs(F - F2[j]).sum(1)
    other = np.abs(F - F[np.random.default_rng(1).permutation(len(F))]).sum(1)
    assert np.median(moved) < 1e-3 and np.mean(moved) < 0.1 * np.mean(other)


def test_training_smoke_and_inference(tiny, tmp_path):
    out = tmp_path / "w.pt"
    res = L.train_registration(tiny, out, epochs=1, max_pairs=2, batch_size=2,
                               log_path=tmp_path / "log.jsonl")
    assert out.is_file() and out.stat().st_size < 20e6
    h = res["history"]
    assert len(h) == 1 and np.isfinite(h[0]["loss"]) and 0 <= h[0]["val_recall_2cm"] <= 1
    assert (tmp_path / "log.jsonl").read_text().count("\n") == 1
    test = load_registration_dataset(tiny, "test")
    p = test[0]
    r = L.register_learned(p.source_points, test.reference_points, test.reference_normals,
                           sensor_origin=p.sensor_origin, weights=out)
    assert isinstance(r, RegistrationResult) and r.T_cam_base.shape == (4, 4)
    assert np.all(np.isfinite(r.T_cam_base)) and r.method == "learned+icp"
    np.testing.assert_allclose(r.T_cam_base[:3, :3] @ r.T_cam_base[:3, :3].T, np.eye(3),
                               atol=1e-9)


def test_missing_or_wrong_weights(tmp_path):
    with pytest.raises(FileNotFoundError, match="lrbo train registration"):
        L.load_registration_model(str(tmp_path / "none.pt"))
    import torch

    torch.save({"format": "something"}, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="not lrbo registration weights"):
        L.load_registration_model(str(tmp_path / "bad.pt"))


def test_shipped_weights_align_a_pair_and_flag_garbage(tiny):
    test = load_registration_dataset(tiny, "test")
    p = test[0]
    r = L.register_learned(p.source_points, test.reference_points, test.reference_normals,
                           sensor_origin=p.sensor_origin)
    from lrbo_lib import metrics

    assert r.ok and r.reason == "" and r.fitness >= 0.8
    assert metrics.rre_deg(r.T_cam_base, p.T_src_base) < 1.0
    assert metrics.rte_m(r.T_cam_base, p.T_src_base) < 0.005
    # a flat patch is not the robot base: the answer must be flagged, not trusted
    rng = np.random.default_rng(0)
    face = np.column_stack([rng.uniform(-0.1, 0.1, 3000), rng.uniform(-0.1, 0.1, 3000),
                            np.full(3000, 0.6)])
    bad = L.register_learned(face, test.reference_points, test.reference_normals)
    assert not bad.ok and "low fitness" in bad.reason
