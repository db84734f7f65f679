"""Detection scene dataset: generation, loading, labels, KITTI export."""

import json

import numpy as np
import pytest

from lrbo_lib.boxes import box_iou_3d, from_kitti_line, points_in_box
from lrbo_lib.sim.scenes import export_kitti, generate_detection_dataset, load_detection_dataset


@pytest.fixture(scope="module")
def det_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("det")
    generate_detection_dataset(d, 6, seed=3, kinds=("distractors", "empty"))
    return d


def test_manifest_split_and_kinds(det_dir):
    doc = json.loads((det_dir / "manifest.json").read_text())
    assert doc["simulated"] and doc["kind"] == "detection"
    assert doc["counts"] == {"train": 4, "test": 2}
    kinds = {r["kind"] for r in doc["scenes"]}
    assert kinds <= {"distractors", "empty"}
    assert {r["mode"] for r in doc["scenes"]} == {"eye-in-hand", "eye-to-hand"}
    # same seed, same scenes
    again = generate_detection_dataset(det_dir.parent / "again", 2, seed=3,
                                       kinds=("distractors", "empty"))
    assert again["scenes"][1]["T_cam_base"] == doc["scenes"][1]["T_cam_base"]


def test_scenes_load_with_consistent_labels(det_dir):
    data = load_detection_dataset(det_dir, None)
    assert len(data) == 6
    for s in data:
        assert s.points_cam.shape[1] == 3 and len(s.points_cam) == len(s.labels)
        assert len(s.points_cam) == s.meta["n_points"]
        assert np.all(s.points_cam[:, 2] > 0.25)
        if not s.has_robot:
            assert s.box is None and s.T_cam_base is None
            assert not np.any(s.labels == 1)
            continue
        base = s.labels == 1
        assert base.sum() == s.n_base_points > 0
        # the box holds the base points (a few flying pixels may fall outside) and is upright
        assert points_in_box(s.points_cam[base], s.box, margin_m=0.005).mean() > 0.97
        assert np.allclose(s.box.T_cam_box[:3, 2], s.up_cam, atol=1e-9)
        assert np.allclose(s.T_cam_base[:3, 2], s.up_cam)


def test_kitti_export_round_trip(det_dir, tmp_path):
    c = export_kitti(det_dir, tmp_path / "kitti")
    data = load_detection_dataset(det_dir, None)
    assert c["scenes"] == 6 and c["boxes"] == sum(s.has_robot for s in data)
    root = tmp_path / "kitti" / "training"
    for s in data:
        name = f"{s.index:06d}"
        calib = {ln.split(":")[0]: np.array(ln.split()[1:], float)
                 for ln in (root / "calib" / f"{name}.txt").read_text().splitlines()}
        R_rect = calib["R0_rect"].reshape(3, 3)
        velo = np.fromfile(root / "velodyne" / f"{name}.bin", dtype=np.float32).reshape(-1, 4)
        Tr = calib["Tr_velo_to_cam"].reshape(3, 4)
        back = velo[:, :3].astype(np.float64) @ Tr[:, :3].T + Tr[:, 3]
        assert np.abs(back - s.points_cam).max() < 1e-5
        # LiDAR-style frame: z up along the support-plane normal
        assert np.allclose(Tr[:, :3] @ [0, 0, 1], s.up_cam, atol=1e-6)
        text = (root / "label_2" / f"{name}.txt").read_text()
        if s.box is None:
            assert text == ""
        else:
            assert box_iou_3d(from_kitti_line(text.strip(), R_rect), s.box) > 0.99
    split = (tmp_path / "kitti" / "ImageSets" / "val.txt").read_text().split()
    assert len(split) == 2


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        load_detection_dataset(tmp_path)
    with pytest.raises(ValueError, match="kinds"):
        generate_detection_dataset(tmp_path / "x", 4, kinds=("garage",))
    with pytest.raises(ValueError, match="n_scenes"):
        generate_detection_dataset(tmp_path / "x", 1)
    with pytest.raises(ValueError, match="workers"):
        generate_detection_dataset(tmp_path / "x", 4, workers=0)


@pytest.mark.slow
def test_worker_processes_write_the_same_dataset(det_dir, tmp_path):
    """Every scene has its own seed: two worker processes give identical scenes."""
    generate_detection_dataset(tmp_path, 6, seed=3, kinds=("distractors", "empty"), workers=2)
    a = json.loads((det_dir / "manifest.json").read_text())
    b = json.loads((tmp_path / "manifest.json").read_text())
    assert a["scenes"] == b["scenes"]
    for r in a["scenes"]:
        name = f"scenes/{r['index']:06d}.npz"
        with np.load(det_dir / name) as x, np.load(tmp_path / name) as y:
            assert np.array_equal(x["depth"], y["depth"])
            assert np.array_equal(x["labels"], y["labels"])
