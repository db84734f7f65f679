"""Camera sources: file replay (PLY / PCD / NPY, units), callables, the optional RealSense
import, the simulated camera (SIMULATED), and the fusion of several shots of one pose."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from lrbo_lib.cameras import (
    CallableCamera,
    CameraError,
    FileCamera,
    RealSenseCamera,
    SimCamera,
    capture_fused,
    fuse_clouds,
    read_cloud_file,
)
from lrbo_lib.hardware import SimRobot


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.2, 0.2, n),
                            rng.uniform(0.5, 1.0, n)])


def _write_ply(path, P):
    head = ("ply\nformat binary_little_endian 1.0\n"
            f"element vertex {len(P)}\nproperty float x\nproperty float y\nproperty float z\n"
            "end_header\n")
    path.write_bytes(head.encode() + P.astype("<f4").tobytes())


def _write_pcd(path, P, binary):
    head = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\n"
            f"COUNT 1 1 1 1\nWIDTH {len(P)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
            f"POINTS {len(P)}\nDATA {'binary' if binary else 'ascii'}\n")
    cols = np.column_stack([P, np.zeros(len(P))])
    if binary:
        path.write_bytes(head.encode() + cols.astype("<f4").tobytes())
    else:
        path.write_text(head + "\n".join(" ".join(f"{v:.6f}" for v in r) for r in cols) + "\n")


def test_file_camera_replays_every_format_in_order(tmp_path):
    P = _cloud()
    np.save(tmp_path / "a.npy", P)
    _write_ply(tmp_path / "b.ply", P)
    _write_pcd(tmp_path / "c.pcd", P, binary=False)
    _write_pcd(tmp_path / "d.pcd", P * 1000.0, binary=True)  # millimetres
    organised = np.full((10, 50, 3), np.nan)
    organised.reshape(-1, 3)[:] = P
    organised[0, :5] = 0.0  # "no return" pixels
    np.save(tmp_path / "e.npy", organised)
    (tmp_path / "notes.txt").write_text("ignored")
    cam = FileCamera(tmp_path)
    assert [p.name for p in cam.files] == ["a.npy", "b.ply", "c.pcd", "d.pcd", "e.npy"]
    got = [cam.capture() for _ in cam.files]
    for g, tol in zip(got, (1e-12, 1e-7, 1e-6, 1e-4, 1e-12)):
        if len(g) == len(P):
            assert np.max(np.abs(g - P)) < tol  # metres in every case (d.pcd converted)
    assert len(got[4]) == len(P) - 5  # zeros dropped
    with pytest.raises(CameraError, match="all 5 files .* were replayed"):
        cam.capture()
    loop = FileCamera(tmp_path, loop=True)
    for _ in range(6):
        loop.capture()


def test_units_are_checked(tmp_path):
    P = _cloud()
    np.save(tmp_path / "mm.npy", P * 1000.0)
    with pytest.raises(CameraError, match="looks like millimetres.*units='mm'"):
        read_cloud_file(tmp_path / "mm.npy", units="m")
    assert np.allclose(read_cloud_file(tmp_path / "mm.npy", units="mm"), P)
    np.save(tmp_path / "m.npy", P)
    with pytest.raises(CameraError, match="looks like metres"):
        read_cloud_file(tmp_path / "m.npy", units="mm")
    (tmp_path / "x.xyz").write_text("1 2 3\n")
    with pytest.raises(CameraError, match="unsupported cloud format"):
        read_cloud_file(tmp_path / "x.xyz")
    (tmp_path / "bad.ply").write_bytes(b"not a ply")
    with pytest.raises(CameraError, match="not a readable PLY"):
        read_cloud_file(tmp_path / "bad.ply")
    with pytest.raises(FileNotFoundError):
        FileCamera(tmp_path / "missing")
    with pytest.raises(CameraError, match="holds no"):
        FileCamera(tmp_path / "empty") if (tmp_path / "empty").mkdir() is None else None


def test_callable_camera():
    P = _cloud()
    assert np.array_equal(CallableCamera(lambda: P).capture(), P)
    with pytest.raises(CameraError, match=r"\(N, 3\)"):
        CallableCamera(lambda: P[:, :2]).capture()
    assert np.allclose(CallableCamera(lambda: P * 1000, units="mm").capture(), P)
    with pytest.raises(TypeError):
        CallableCamera(P)


def test_realsense_missing_gives_a_clear_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # import fails as if absent
    with pytest.raises(ImportError, match="not an lrbo dependency: pip install pyrealsense2"):
        RealSenseCamera()


def test_fusion_averages_noise_and_drops_outliers():
    rng = np.random.default_rng(1)
    u, v = np.meshgrid(np.linspace(-0.2, 0.2, 80), np.linspace(-0.15, 0.15, 60))
    surface = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, 0.8)])
    shots = [surface + np.column_stack([np.zeros((len(surface), 2)),
                                        rng.normal(scale=0.0015, size=len(surface))])
             for _ in range(9)]
    outliers = np.column_stack([rng.uniform(-0.2, 0.2, 50), rng.uniform(-0.15, 0.15, 50),
                                rng.uniform(0.5, 0.7, 50)])
    shots[4] = np.vstack([shots[4], outliers])  # flying pixels in one shot
    single = np.std(shots[0][:, 2] - 0.8)
    fused = fuse_clouds(shots)
    assert np.sum(fused[:, 2] < 0.75) == 0  # the outliers seen once are gone
    assert np.std(fused[:, 2] - 0.8) < 0.6 * single
    assert len(fused) > 0.95 * 80 * 60  # every ray of the surface kept
    assert np.array_equal(fuse_clouds(shots[:1]), shots[0])
    with pytest.raises(ValueError, match="at least one"):
        fuse_clouds([])


def test_sim_camera_follows_the_robot():
    robot = SimRobot([0.2, -1.2, 0.9, -1.2, -1.57, 0.0])
    cam = SimCamera(robot, "eye-to-hand", seed=4)
    seen = []
    P = capture_fused(cam, 2, progress=lambda i, n: seen.append((i, n)))
    assert seen == [(1, 2), (2, 2)] and np.median(P[:, 2]) > 0  # OpenCV: in front
    assert (cam.last_scan.labels == 1).sum() > 1500  # the base is in view
    eih = SimCamera(robot, "eye-in-hand")
    assert np.allclose(eih.pose(), robot.flange_pose() @ eih.T_flange_cam)
    robot.move_joints([0.6, -1.2, 0.9, -1.2, -1.57, 0.0], 0.3, 0.5, confirm=True)
    assert not np.allclose(eih.pose(), robot.flange_pose() @ np.eye(4))
    assert set(eih.ground_truth()) == {"T_flange_cam"}
    assert set(cam.ground_truth()) == {"T_base_cam"}
