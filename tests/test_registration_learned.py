"""The learned registration (lrbo_lib.registration.learned, .nets): pose-invariant inputs,
the shipped weights on simulated pairs, failure flags, and a 1-epoch training smoke test
(lrbo_lib.train.registration). Simulated data only; the accuracy of the shipped weights is
measured by benchmarks/registration.py."""

import numpy as np
import pytest

from lrbo_lib.evaluation import metrics
from lrbo_lib.registration import RegistrationResult, register_learned
from lrbo_lib.registration.nets import DEFAULT_WEIGHTS, load_registration_model, point_features
from lrbo_lib.sim.pairs import load_registration_dataset


@pytest.fixture(scope="module")
def tiny(registration_dataset):
    return registration_dataset[0]


def test_features_are_pose_invariant():
    """FPFH inputs see no coordinates: a rigidly moved cloud gives the same features."""
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from lrbo_lib.robots import reference_cloud

    pts, nrm = reference_cloud("ur5e", np.zeros(6))
    pts, nrm = pts[::8], nrm[::8]
    R = Rotation.random(random_state=np.random.default_rng(0)).as_matrix()
    t = np.array([0.3, -0.2, 1.0])
    P, F = point_features(pts, normals=nrm, voxel_m=1e-5)  # no voxel merging
    P2, F2 = point_features(pts @ R.T + t, normals=nrm @ R.T, voxel_m=1e-5)
    d, j = cKDTree(P2).query(P @ R.T + t)
    assert F.shape == (len(P), 66) and F.dtype == np.float32 and np.max(d) < 1e-6
    # FPFH keeps the 100 nearest neighbours: rounding can swap a few at the cut, so the
    # features agree closely (not bit for bit); other points' features differ a lot
    moved = np.abs(F - F2[j]).sum(1)
    other = np.abs(F - F[np.random.default_rng(1).permutation(len(F))]).sum(1)
    assert np.median(moved) < 1e-3 and np.mean(moved) < 0.1 * np.mean(other)


def test_training_smoke_and_inference(tiny, tmp_path):
    pytest.importorskip("torch")
    from lrbo_lib.train.registration import train_registration

    out = tmp_path / "w.npz"
    res = train_registration(tiny, out, epochs=1, max_pairs=2, batch_size=2,
                             log_path=tmp_path / "log.jsonl")
    assert out.is_file() and out.stat().st_size < 20e6
    h = res["history"]
    assert len(h) == 1 and h[0]["loss"] > 0 and 0 <= h[0]["val_recall_2cm"] <= 1
    assert (tmp_path / "log.jsonl").read_text().count("\n") == 1
    from lrbo_lib.models import load_checkpoint

    _, arrays = load_checkpoint(out, "registration")  # the format the inference reads
    _, shipped = load_checkpoint(DEFAULT_WEIGHTS, "registration")
    assert {k: v.shape for k, v in arrays.items()} == {k: v.shape for k, v in shipped.items()}
    test = load_registration_dataset(tiny, "test")
    p = test[0]
    r = register_learned(p.source_points, test.reference_points, test.reference_normals,
                         sensor_origin=p.sensor_origin, weights=out)
    assert isinstance(r, RegistrationResult) and r.method == "learned+icp"
    # one epoch on two pairs is no matcher: whatever it answers, ok must match the fitness
    assert r.ok == (r.fitness >= 0.8)
    from lrbo_lib.transforms import check_transform

    check_transform(r.T_cam_base, "T_cam_base")


def test_missing_or_wrong_weights(tmp_path):
    from lrbo_lib.models import CheckpointError, save_checkpoint

    with pytest.raises(FileNotFoundError, match="lrbo train registration"):
        load_registration_model(str(tmp_path / "none.npz"))
    save_checkpoint(tmp_path / "det.npz", "detection-score", {"w": np.zeros(3)})
    with pytest.raises(CheckpointError, match="expected 'registration'"):
        load_registration_model(str(tmp_path / "det.npz"))


@pytest.mark.parametrize("index", [0, 4, 6])
def test_shipped_weights_recover_the_seeded_pose_of_a_pair(tiny, index):
    """Pairs carry an arbitrary seeded rigid transform; pairs 4 and 6 are ones where
    FPFH + RANSAC lands 35 / 180 deg off (measured). Measured here: <= 0.04 deg, 0.3 mm."""
    test = load_registration_dataset(tiny, "test")
    p = test[index]
    r = register_learned(p.source_points, test.reference_points, test.reference_normals,
                         sensor_origin=p.sensor_origin)
    assert r.ok and r.reason == "" and r.fitness >= 0.8
    assert metrics.rre_deg(r.T_cam_base, p.T_src_base) < 0.5
    assert metrics.rte_m(r.T_cam_base, p.T_src_base) < 0.003


def test_up_vector_keeps_the_answer_upright(tiny):
    """Given the support-plane normal in the scan frame, the answer stands on it."""
    test = load_registration_dataset(tiny, "test")
    p = test[2]
    up = p.T_src_base[:3, 2]
    r = register_learned(p.source_points, test.reference_points, test.reference_normals,
                         sensor_origin=p.sensor_origin, up_src=up)
    assert r.ok and metrics.rre_deg(r.T_cam_base, p.T_src_base) < 0.5
    assert r.T_cam_base[:3, 2] @ up > np.cos(np.radians(1.0))


def test_a_flat_patch_is_flagged(tiny):
    """A flat patch is not the robot base: the answer must be flagged, not trusted."""
    test = load_registration_dataset(tiny, "test")
    rng = np.random.default_rng(0)
    face = np.column_stack([rng.uniform(-0.1, 0.1, 3000), rng.uniform(-0.1, 0.1, 3000),
                            np.full(3000, 0.6)])
    bad = register_learned(face, test.reference_points, test.reference_normals)
    assert not bad.ok and "low fitness" in bad.reason
