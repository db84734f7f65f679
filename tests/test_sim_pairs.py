"""Registration dataset generation (lrbo_lib.sim.pairs; simulated data only)."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from lrbo_lib.cli import main
from lrbo_lib.evaluation import metrics
from lrbo_lib.sim.pairs import (
    generate_registration_dataset,
    load_registration_dataset,
    registration_viewpoints,
)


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


def test_dataset_split_counts_and_ground_truth(registration_dataset):
    out, man = registration_dataset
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


def test_dataset_is_seeded(registration_dataset, tmp_path):
    out, _ = registration_dataset
    generate_registration_dataset(tmp_path, n_viewpoints=6, n_augment=2, hsr="both", seed=3)
    a, b = load_registration_dataset(out, "test"), load_registration_dataset(tmp_path, "test")
    np.testing.assert_array_equal(a[0].source_points, b[0].source_points)
    np.testing.assert_array_equal(a[0].T_src_base, b[0].T_src_base)


def test_dataset_errors(tmp_path, registration_dataset):
    with pytest.raises(ValueError, match="hsr"):
        generate_registration_dataset(tmp_path, n_viewpoints=2, hsr="magic")
    with pytest.raises(FileNotFoundError, match="manifest"):
        load_registration_dataset(tmp_path / "nothing")
    with pytest.raises(ValueError, match="split"):
        load_registration_dataset(registration_dataset[0], "val")
    with pytest.raises(ValueError, match="no robot"):
        load_registration_dataset(registration_dataset[0], "test", robot="ur10e")


def test_dataset_cli(tmp_path, capsys):
    rc = main(["dataset", "registration", "--out", str(tmp_path / "d"), "--viewpoints", "3",
               "--augment", "1", "--hsr", "katz"])
    assert rc == 0
    assert "SIMULATED" in capsys.readouterr().out
    assert (tmp_path / "d" / "ur5e" / "test.npz").is_file()
    assert main(["dataset", "registration", "--out", str(tmp_path / "e"),
                 "--robots", "ur10e"]) == 2
