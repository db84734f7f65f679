"""Registration dataset generation (simulated) and the paper's registration metrics."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from lrbo_lib import metrics
from lrbo_lib.cli import main
from lrbo_lib.datasets import (generate_registration_dataset, load_registration_dataset,
                               registration_viewpoints)
from lrbo_lib.registration import register_fpfh_ransac, register_icp_centroid
from lrbo_lib.transforms import make_transform


def _T(rotvec_deg, t):
    return make_transform(Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix(), t)


# ------------------------------------------------------------------------------ metrics
def test_metrics_known_values():
    gt = _T([0, 0, 0], [0.1, 0.2, 0.3])
    est = _T([0, 0, 10], [0.1, 0.2, 0.34])
    assert metrics.rre_deg(est, gt) == pytest.approx(10.0, abs=1e-9)
    assert metrics.rte_m(est, gt) == pytest.approx(0.04, abs=1e-12)
    assert metrics.rmse_translation(est, gt) == pytest.approx(0.04 / np.sqrt(3), abs=1e-12)
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    assert metrics.rmse_rotation(est, gt) == pytest.approx(
        np.sqrt((2 * (1 - c) ** 2 + 2 * s ** 2) / 9), abs=1e-12)
    # a pure yaw of 10 deg is 10 deg of RE (alpha only)
    assert metrics.re_deg(est, gt) == pytest.approx(10.0, abs=1e-9)
    m = metrics.registration_metrics(est, gt)
    assert not m["success"] and not m["success_strict"]
    m = metrics.registration_metrics(_T([0.5, 0, 0], [0.1, 0.2, 0.302]), gt)
    assert m["success"] and m["success_strict"]
    m = metrics.registration_metrics(_T([3, 0, 0], [0.1, 0.2, 0.32]), gt)
    assert m["success"] and not m["success_strict"]


def test_euler_round_trip_and_wrap():
    ang = np.array([20.0, -130.0, 170.0])  # beta (y), alpha (z), gamma (x)
    R = Rotation.from_euler("ZYX", [ang[1], ang[0], ang[2]], degrees=True).as_matrix()
    np.testing.assert_allclose(metrics.euler_zyx_deg(R), ang, atol=1e-9)
    a = _T([0, 0, 179], [0, 0, 0])
    b = _T([0, 0, -179], [0, 0, 0])
    assert metrics.re_deg(a, b) == pytest.approx(2.0, abs=1e-9)  # wrapped, not 358


def test_failed_estimate_gives_nan_not_success():
    m = metrics.registration_metrics(np.full((4, 4), np.nan), np.eye(4), np.zeros((5, 3)),
                                     np.zeros((5, 3)))
    assert np.isnan(m["rre_deg"]) and np.isnan(m["or"]) and not m["success"]
    with pytest.raises(ValueError):
        metrics.rre_deg(np.eye(3), np.eye(4))


def test_overlap_ratio():
    rng = np.random.default_rng(0)
    ref = rng.uniform(-0.2, 0.2, (20000, 3))
    half = ref[ref[:, 0] > 0]
    T = _T([10, 20, 30], [0.5, 0, 0])
    src = half @ T[:3, :3].T + T[:3, 3]
    full = metrics.overlap_ratio(src, ref, T)
    assert 0.4 < full < 0.6  # half of the reference is matched
    wrong = metrics.overlap_ratio(src, ref, _T([0, 0, 0], [0.5, 0, 0]))
    assert wrong < full
    assert metrics.overlap_ratio(np.zeros((0, 3)), ref, T) == 0.0


# ----------------------------------------------------------------------------- dataset
@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("regds")
    man = generate_registration_dataset(out, n_viewpoints=6, n_augment=2, hsr="both", seed=3)
    return out, man


def test_viewpoints_grid():
    views = registration_viewpoints()
    assert len(views) == 90
    elev = sorted({v[0] for v in views})
    assert elev == [10.0, 27.5, 45.0, 62.5, 80.0]
    assert len({v[1] for v in views}) == 18
    for e, a, T in views[:5]:
        d = np.linalg.norm(T[:3, 3] - np.array([0.0, -0.05, 0.25]))
        assert d == pytest.approx(0.5, abs=1e-9)
    assert len(registration_viewpoints(7)) == 7
    with pytest.raises(ValueError, match="n_viewpoints"):
        registration_viewpoints(0)


def test_dataset_split_counts_and_ground_truth(small_dataset):
    out, man = small_dataset
    info = man["robots"]["ur5e"]
    assert info["pairs"]["train"] + info["pairs"]["test"] == 6 * 2 * 2  # views x hsr x aug
    doc = json.loads((out / "manifest.json").read_text())
    assert doc["simulated"] and doc["split_by"] == "viewpoint"
    train, test = load_registration_dataset(out, "train"), load_registration_dataset(out, "test")
    assert len(train) == info["pairs"]["train"] and len(test) == info["pairs"]["test"]
    assert not {p.viewpoint for p in train} & {p.viewpoint for p in test}
    assert {p.hsr for p in train} == {"zbuffer", "katz"}
    tree = cKDTree(train.reference_points)
    for p in list(train)[:4]:
        Ti = np.linalg.inv(p.T_src_base)
        d, _ = tree.query(p.source_points @ Ti[:3, :3].T + Ti[:3, 3])
        assert np.median(d) < 0.003  # ground truth puts the scan on the model
    # augmentations of one view differ by an arbitrary rigid transform
    a, b = train[0], train[1]
    assert a.viewpoint == b.viewpoint and metrics.rre_deg(a.T_src_base, b.T_src_base) > 1.0


def test_dataset_is_seeded(small_dataset, tmp_path):
    out, _ = small_dataset
    generate_registration_dataset(tmp_path, n_viewpoints=6, n_augment=2, hsr="both", seed=3)
    a, b = load_registration_dataset(out, "test"), load_registration_dataset(tmp_path, "test")
    np.testing.assert_array_equal(a[0].source_points, b[0].source_points)
    np.testing.assert_array_equal(a[0].T_src_base, b[0].T_src_base)


def test_dataset_errors(tmp_path, small_dataset):
    with pytest.raises(ValueError, match="hsr"):
        generate_registration_dataset(tmp_path, n_viewpoints=2, hsr="magic")
    with pytest.raises(FileNotFoundError, match="manifest"):
        load_registration_dataset(tmp_path / "nothing")
    with pytest.raises(ValueError, match="split"):
        load_registration_dataset(small_dataset[0], "val")
    with pytest.raises(ValueError, match="no robot"):
        load_registration_dataset(small_dataset[0], "test", robot="ur10e")


def test_dataset_cli(tmp_path, capsys):
    rc = main(["dataset", "registration", "--out", str(tmp_path / "d"), "--viewpoints", "3",
               "--augment", "1", "--hsr", "katz"])
    assert rc == 0
    assert "SIMULATED" in capsys.readouterr().out
    assert (tmp_path / "d" / "ur5e" / "test.npz").is_file()
    assert main(["dataset", "registration", "--out", str(tmp_path / "e"),
                 "--robots", "ur10e"]) == 2


def test_classical_baselines_on_a_pair(small_dataset):
    test = load_registration_dataset(small_dataset[0], "test")
    p = test[0]
    M, N = test.reference_points, test.reference_normals
    for fn in (register_fpfh_ransac, register_icp_centroid):
        res = fn(p.source_points, M, N)
        assert res.T_cam_base.shape == (4, 4) and np.all(np.isfinite(res.T_cam_base))
        m = metrics.registration_metrics(res.T_cam_base, p.T_src_base)
        assert np.isfinite(m["rre_deg"])


def test_evaluate_and_summarise(small_dataset):
    test = load_registration_dataset(small_dataset[0], "test")
    rows = metrics.evaluate_registration(test, ["icp", "fpfh-ransac+icp"], max_pairs=2)
    assert len(rows) == 4 and set(rows["method"]) == {"icp", "fpfh-ransac+icp"}
    table = metrics.summarise_registration(rows)
    for col in ("RMSE[R]", "RMSE[T]", "RRE (deg)", "RTE (m)", "RE (deg)", "OR", "SPS", "TPS",
                "T (s)", "strict success (1 deg, 5 mm)"):
        assert col in table.columns
    assert (table["N"] == 2).all()
    with pytest.raises(ValueError, match="unknown methods"):
        metrics.evaluate_registration(test, ["magic"])


def test_registration_plotter_shows_scan_and_model(small_dataset):
    pv = pytest.importorskip("pyvista")  # noqa: F841
    from lrbo_lib import viz

    test = load_registration_dataset(small_dataset[0], "test")
    p = test[0]
    pl = viz.registration_plotter([("truth", p.source_points, test.reference_points,
                                    p.T_src_base),
                                   ("failed", p.source_points, test.reference_points,
                                    np.full((4, 4), np.nan))], off_screen=True)
    img = viz.screenshot(pl)
    r, g, b = (img[..., k].astype(int) for k in range(3))
    assert np.sum((g > 150) & (r < 120) & (b < 120)) > 500   # the aligned scan, green
    assert np.sum((r > 200) & (g > 100) & (g < 180) & (b < 60)) > 500  # the model, orange
    with pytest.raises(ValueError):
        viz.registration_plotter([])
