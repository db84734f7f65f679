"""The robustness protocol (lrbo_lib.study, lrbo_lib.study_tables; all data SIMULATED)."""

import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib.study import (
    PAPER_CONFIGURATIONS_DEG,
    StudyConfig,
    check_configuration,
    group_mounts,
    make_tasks,
    open_executor,
    run_cloud,
    run_tasks,
)
from lrbo_lib.study_tables import AXES, analyse, filter_registrations, group_tables
from lrbo_lib.transforms import make_transform, transform_errors

#: the small sweep that every executor runs: 1 configuration x 2 groups x 1 cloud
SMALL = StudyConfig(configurations_deg=PAPER_CONFIGURATIONS_DEG[:1], n_groups=2, n_clouds=1,
                    seeds=(4,))


def test_config_is_validated():
    with pytest.raises(ValueError, match="6 joint angles"):
        StudyConfig(configurations_deg=((0, -90, 0),))
    with pytest.raises(ValueError, match="n_clouds"):
        StudyConfig(n_clouds=0)
    with pytest.raises(ValueError, match="keep_fraction"):
        StudyConfig(keep_fraction=0)
    with pytest.raises(ValueError, match="dask://HOST:PORT"):
        with open_executor("spark://x"):
            pass


def test_tasks_are_picklable_seeded_and_cover_the_sweep():
    cfg = StudyConfig(n_groups=3, n_clouds=25, methods=("yaw-search", "learned"), seeds=(0, 1))
    tasks = make_tasks(cfg)
    assert len(tasks) == cfg.n_tasks == 2 * 2 * 3 * 6 * 25
    assert pickle.loads(pickle.dumps(tasks[7])) == tasks[7]
    assert make_tasks(cfg) == tasks  # deterministic
    # one scene per (seed, configuration, group), a fresh noise draw per cloud
    assert len({t.noise_seed for t in tasks if t.method == "learned"}) == 2 * 3 * 6 * 25
    assert len({(t.seed, t.config, t.group, t.scene_seed) for t in tasks}) == 2 * 6 * 3
    assert all(np.isclose(t.joints_deg[1], -90.0) for t in tasks)


def test_group_mounts_differ_by_the_remounting_error():
    cfg = StudyConfig(n_groups=6, mount_sigma_mm=2.0, mount_sigma_deg=0.5)
    T = group_mounts(cfg, seed=0)
    nominal = np.array(cfg.nominal_T_flange_cam)
    e = [transform_errors(t, nominal) for t in T]
    assert all(0.2 < x["translation_mm"] < 10 for x in e)
    assert all(0.02 < x["rotation_deg"] < 2.5 for x in e)
    assert transform_errors(T[0], T[1])["translation_mm"] > 0.1
    assert np.array_equal(group_mounts(cfg, seed=0)[3], T[3])


def test_default_configurations_meet_the_paper_criteria():
    """theta2 at -90 deg, the camera at the working distance, the base and the upper arm
    (joints 1 and 2) in view, the arm not in front of the lens."""
    for q in PAPER_CONFIGURATIONS_DEG:
        c = check_configuration(q)
        assert c["theta2_deg"] == pytest.approx(-90.0)
        assert 0.4 < c["camera_distance_m"] < 0.9, (q, c)
        assert c["base_points"] >= 10000 and c["upper_arm_points"] >= 10000, (q, c)
        assert c["arm_in_front"] <= 0.03, (q, c)


def _rec(T, overlap, ok=True, **kw):
    return {"ok": ok, "X": None if T is None else T.tolist(), "overlap": overlap, **kw}


def test_filter_keeps_the_best_overlap_and_drops_untrusted_results():
    """Low-overlap registrations are the wrong ones here: the filter must rank them out,
    and an untrusted result must never enter the mean, whatever its overlap."""
    rng = np.random.default_rng(2)
    truth = make_transform(Rotation.from_rotvec([0.1, 0, 0]).as_matrix(), [0.0, 0.07, 0.04])
    good = [make_transform(Rotation.from_rotvec(rng.normal(scale=2e-4, size=3)).as_matrix()
                           @ truth[:3, :3], truth[:3, 3] + rng.normal(scale=2e-4, size=3))
            for _ in range(6)]
    bad = [make_transform(truth[:3, :3], truth[:3, 3] + [0.004 * k, 0, 0]) for k in (1, 2, 3)]
    recs = ([_rec(T, 0.30 + 0.01 * i) for i, T in enumerate(good)]
            + [_rec(T, 0.1) for T in bad]
            + [_rec(make_transform(t=[0.5, 0.5, 0.5]), 0.9, ok=False)])
    f = filter_registrations(recs, keep_fraction=0.6)
    assert f["n_ok"] == 9 and f["n_kept"] == 6 and f["min_overlap_kept"] == pytest.approx(0.30)
    e = transform_errors(f["X"], truth)
    assert e["translation_mm"] < 0.3 and e["rotation_deg"] < 0.03
    assert f["covariance"].shape == (6, 6)
    none = filter_registrations([_rec(None, 0.0, ok=False)] * 3)
    assert none["X"] is None and none["n_kept"] == 0


def test_group_table_rv_sd_and_errors_are_the_papers_statistics():
    truth = make_transform(Rotation.from_euler("xyz", [2, -1, 3], degrees=True).as_matrix(),
                           [0.001, 0.07, 0.04])
    shifts_mm = np.array([0.0, 0.3, -0.2, 0.5, 0.1, -0.4])
    filtered = {(0, "m", 0, c): {"X": make_transform(truth[:3, :3], truth[:3, 3]
                                                     + [1e-3 * s, 0, 0])}
                for c, s in enumerate(shifts_mm)}
    t = group_tables(filtered, {(0, 0): truth}).loc[(0, "m", 1)]
    assert list(t.index) == list(AXES)
    assert t.loc["x (mm)", "RV"] == pytest.approx(0.9, abs=1e-9)
    assert t.loc["x (mm)", "SD"] == pytest.approx(np.std(shifts_mm, ddof=1), abs=1e-9)
    assert t.loc["x (mm)", "mean error"] == pytest.approx(shifts_mm.mean(), abs=1e-9)
    assert t.loc["x (mm)", "max |error|"] == pytest.approx(0.5, abs=1e-9)
    assert t.loc["y (mm)", "RV"] == pytest.approx(0.0, abs=1e-9)
    assert t.loc["rz (deg)", "truth"] == pytest.approx(3.0)


@pytest.fixture(scope="module")
def local_records():
    """The small sweep on local processes (the benchmark's default executor)."""
    with open_executor("local", workers=2) as ex:
        return run_tasks(make_tasks(SMALL), ex)


def test_a_small_study_is_accurate_against_ground_truth(local_records):
    res = analyse(SMALL, local_records)
    assert all(r["ok"] for r in local_records), [r["reason"] for r in local_records]
    for (_, _, g), row in res.fused.iterrows():
        assert row["error_translation_mm"] < 1.5 and row["error_rotation_deg"] < 0.2
    # the estimate tracks each group's own mount, not the nominal one
    t = res.per_configuration()
    assert (t["error_translation_mm"] < 1.5).all()
    assert res.summary["avg_sd_mm"] >= 0 or np.isnan(res.summary["avg_sd_mm"])


def test_dask_cluster_gives_identical_results_to_the_local_run(local_records):
    """The same tasks on a Dask LocalCluster (2 worker processes) give bit-identical records
    to the run on local processes."""
    distributed = pytest.importorskip("distributed")
    tasks = make_tasks(SMALL)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        dask_records = run_tasks(tasks, client.get_executor())
    assert len(dask_records) == len(local_records) == len(tasks)
    for a, c in zip(local_records, dask_records):
        assert (a["seed"], a["group"], a["config"], a["cloud"]) == \
            (c["seed"], c["group"], c["config"], c["cloud"])
        assert a["X"] == c["X"] and a["covariance"] == c["covariance"]
        assert (a["ok"], a["reason"], a["overlap"]) == (c["ok"], c["reason"], c["overlap"])


def test_run_cloud_reports_an_untrusted_result_without_raising():
    """A camera turned away from the robot by a wrong mount sees nothing: the sweep gets
    an untrusted record with the reason instead of an exception."""
    t = make_tasks(SMALL)[0]
    flipped = make_transform(Rotation.from_euler("x", 180, degrees=True).as_matrix()) \
        @ np.array(t.T_flange_cam)
    from dataclasses import replace

    rec = run_cloud(replace(t, T_flange_cam=tuple(map(tuple, flipped))))
    assert rec["ok"] is False and rec["reason"]
