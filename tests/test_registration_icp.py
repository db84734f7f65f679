"""lrbo's point-to-plane ICP and the mounting-surface helpers (lrbo_lib.registration.icp).

ICP started 2 deg / 1 cm from a seeded true pose must converge to it; started where no
scan point is near the model it must say so (``ok`` False with the reason) rather than
stop quietly. Scans are ray cast from the reference meshes (simulated)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib.pointcloud import kdtree
from lrbo_lib.registration import IcpResult, refine_icp, support_plane_model, support_plane_points
from lrbo_lib.registration.icp import MIN_ICP_MATCHES, NearestWithin
from lrbo_lib.transforms import make_transform, transform_errors

#: measured: 0.07-0.18 deg, 0.1-0.4 mm from 2 deg / 1 cm on default-noise scans
MAX_ROT_DEG, MAX_TRANS_MM = 0.3, 1.0


def _perturbation(rng, angle_deg, shift_m):
    rv = rng.normal(size=3)
    rv *= np.radians(angle_deg) / np.linalg.norm(rv)
    t = rng.normal(size=3)
    t *= shift_m / np.linalg.norm(t)
    return make_transform(Rotation.from_rotvec(rv).as_matrix(), t)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_from_2_deg_1_cm(seed, reference_model, render_reference):
    _, model, normals = reference_model
    rng = np.random.default_rng(seed)
    P, T = render_reference(rng.uniform(0, 360), rng.uniform(15, 60), seed=seed)
    T0 = _perturbation(rng, 2.0, 0.01) @ T
    start = transform_errors(T0, T)
    assert start["rotation_deg"] == pytest.approx(2.0, abs=0.01)
    r = refine_icp(P, model, normals, T0)
    assert isinstance(r, IcpResult) and r.ok and r.reason == ""
    e = transform_errors(r.T_cam_base, T)
    assert e["rotation_deg"] < MAX_ROT_DEG and e["translation_mm"] < MAX_TRANS_MM, e
    assert r.iterations > 0 and r.n_matches > 1000


def test_prebuilt_tree_and_point_budget_give_the_same_answer(reference_model,
                                                             render_reference):
    from scipy.spatial import cKDTree

    _, model, normals = reference_model
    P, T = render_reference(120.0, seed=4)
    T0 = _perturbation(np.random.default_rng(4), 2.0, 0.01) @ T
    a = refine_icp(P, model, normals, T0)
    b = refine_icp(P, model, normals, T0, tree=cKDTree(model))
    np.testing.assert_allclose(a.T_cam_base, b.T_cam_base, atol=1e-12)
    c = refine_icp(P, model, normals, T0, max_points=500)  # fewer points, still converges
    e = transform_errors(c.T_cam_base, T)
    assert c.ok and e["rotation_deg"] < 0.5 and e["translation_mm"] < 2.0


def test_reports_failure_when_started_far_away(reference_model, render_reference):
    _, model, normals = reference_model
    P, T = render_reference(200.0, seed=5)
    T0 = make_transform(None, [1.0, 0.0, 0.0]) @ T  # 1 m off: no scan point within 2 cm
    r = refine_icp(P, model, normals, T0)
    assert not r.ok
    assert r.reason.startswith("ICP: only 0 scan points within 20 mm")
    assert r.n_matches < MIN_ICP_MATCHES and r.iterations == 0
    np.testing.assert_allclose(r.T_cam_base, T0, atol=1e-12)  # the last estimate, unchanged


def test_too_few_correspondences_is_a_failure(reference_model):
    """Six unknowns need at least MIN_ICP_MATCHES correspondences."""
    _, model, normals = reference_model
    few = model[:: len(model) // (MIN_ICP_MATCHES - 1)][: MIN_ICP_MATCHES - 1]
    r = refine_icp(few, model, normals, np.eye(4))
    assert not r.ok and r.reason.startswith(f"ICP: only {MIN_ICP_MATCHES - 1} scan points")
    r = refine_icp(model[::500], model, normals, np.eye(4))
    assert r.ok and r.reason == ""


def test_support_plane_points_and_model():
    rng = np.random.default_rng(0)
    T = make_transform(Rotation.from_rotvec([0.4, 0.1, 0.0]).as_matrix(), [0.1, 0.2, 0.9])
    # the mounting surface around the base: base frame z = 0, in the camera frame
    xy = rng.uniform(-0.5, 0.5, (20000, 2))
    table_base = np.column_stack([xy, np.zeros(len(xy))])
    table = table_base @ T[:3, :3].T + T[:3, 3]
    n = T[:3, 2]
    plane = np.concatenate([n, [-n @ T[:3, 3]]])
    wall = np.concatenate([T[:3, 0], [-T[:3, 0] @ T[:3, 3] + 0.3]])  # tilted 90 deg: unused
    idx, used = support_plane_points(table, [None, wall, plane], T)
    np.testing.assert_array_equal(used, plane)
    r = np.hypot(*xy[idx].T)
    expected = np.flatnonzero((np.hypot(*xy.T) > 0.10) & (np.hypot(*xy.T) < 0.35))
    assert r.min() > 0.10 and r.max() < 0.35 and len(idx) == len(expected)
    # a plane 3 cm below the base is not its mounting surface
    low = np.concatenate([n, [-n @ T[:3, 3] + 0.03]])
    idx2, used2 = support_plane_points(table, [low], T)
    assert used2 is None and len(idx2) == 0
    pts, nrm = support_plane_model((0.10, 0.35), 0.005)
    rr = np.hypot(pts[:, 0], pts[:, 1])
    assert np.all(pts[:, 2] == 0) and np.all(nrm == [0, 0, 1])
    assert rr.min() >= 0.08 - 1e-9 and rr.max() <= 0.37 + 1e-9
    # the 2 cm margin is there in every direction, along the grid's axes too
    a = np.radians(np.arange(0, 360, 5))
    for r_probe in (0.09, 0.365):
        probe = r_probe * np.column_stack([np.cos(a), np.sin(a)])
        gap = np.linalg.norm(probe[:, None] - pts[None, :, :2], axis=2).min(axis=1)
        assert gap.max() < 0.005, (r_probe, np.degrees(a[gap.argmax()]))


@pytest.mark.parametrize("angle", [0.0, 1e-13, 1e-7, 1e-3, 0.5, 3.0])
def test_se3_left_update_matches_the_rotation_vector(angle):
    """The ICP's closed-form update equals scipy's rotation vector, down to tiny angles."""
    from lrbo_lib.registration.icp import se3_left_update

    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    x = np.r_[angle * axis, 0.01, -0.02, 0.03, 99.0]  # entries after the sixth are ignored
    T = se3_left_update(x)
    assert np.allclose(T[:3, :3], Rotation.from_rotvec(x[:3]).as_matrix(), atol=1e-14)
    assert np.allclose(T[:3, 3], [0.01, -0.02, 0.03]) and np.allclose(T[3], [0, 0, 0, 1])


def test_point_plane_jacobian_matches_finite_differences():
    from lrbo_lib.registration.icp import point_plane_jacobian, se3_left_update

    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    J = point_plane_jacobian(p, n, extra=2)
    assert J.shape == (20, 8)
    h = 1e-7
    for k in range(6):
        x = np.zeros(6)
        x[k] = h
        T = se3_left_update(x)
        r1 = np.einsum("ij,ij->i", p @ T[:3, :3].T + T[:3, 3] - q, n)
        r0 = np.einsum("ij,ij->i", p - q, n)
        assert np.allclose((r1 - r0) / h, J[:, k], atol=1e-5)


def _plain_nearest(tree, p, bound):
    d, j = tree.query(p, distance_upper_bound=bound)
    return np.isfinite(d), j


@pytest.mark.parametrize("step_m", [2e-5, 3e-4, 3e-3])
def test_nearest_within_gives_the_trees_answer_over_small_moves(step_m):
    """The cached search must give exactly the correspondences of a full query at every
    call: points that move a little, a lot, and ones near the bound, far out and inside."""
    rng = np.random.default_rng(7)
    model = rng.uniform(-0.1, 0.1, size=(4000, 3))
    tree = kdtree(model)
    bound = 0.004
    p = np.vstack([model[rng.choice(4000, 1500)] + rng.normal(scale=0.002, size=(1500, 3)),
                   rng.uniform(-0.2, 0.2, size=(500, 3))])  # many far from every sample
    near = NearestWithin(tree, model, bound)
    for _ in range(12):
        ok, j = near(p)
        ok0, j0 = _plain_nearest(tree, p, bound)
        np.testing.assert_array_equal(ok, ok0)
        np.testing.assert_array_equal(j[ok], j0[ok0])
        p = p + rng.normal(scale=step_m, size=p.shape)
    assert near.n_asked < 12 * len(p)  # it did not simply ask for every point each time
    if step_m <= 3e-4:  # small moves: most points are answered without the tree
        assert near.n_asked < 4 * len(p)


def test_nearest_within_decides_points_at_the_bound_like_the_tree():
    """Points placed at the bound, to rounding, are left to the tree's own comparison."""
    model = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    tree = kdtree(model)
    bound = 0.004
    xs = bound + np.array([-1e-12, 0.0, 1e-12, -1e-6, 1e-6])
    p = np.stack([xs, np.zeros(5), np.zeros(5)], axis=1)
    near = NearestWithin(tree, model, bound)
    for shift in (0.0, 1e-13, -1e-13):
        q = p + [shift, 0.0, 0.0]
        ok, _ = near(q)
        np.testing.assert_array_equal(ok, _plain_nearest(tree, q, bound)[0])


def test_refine_icp_with_the_cache_matches_a_full_query_each_iteration(reference_model,
                                                                        render_reference):
    """ICP's answer must be the one a query of every point at each iteration gives, to the
    bit (the cache changes the cost only)."""
    _, model, normals = reference_model
    rng = np.random.default_rng(3)
    P, T = render_reference(40.0, 30.0, seed=3)
    T0 = _perturbation(rng, 2.0, 0.01) @ T
    tree = kdtree(model)
    r = refine_icp(P, model, normals, T0, tree=tree)

    class _Every:  # the same tree, asked for every point every time
        def __init__(self, tree, model, bound_m, wide=2.0):
            self.bound = bound_m

        def __call__(self, p):
            return _plain_nearest(tree, p, self.bound)

    import lrbo_lib.registration.icp as icp_module

    real = icp_module.NearestWithin
    icp_module.NearestWithin = _Every
    try:
        r0 = refine_icp(P, model, normals, T0, tree=tree)
    finally:
        icp_module.NearestWithin = real
    np.testing.assert_array_equal(r.T_cam_base, r0.T_cam_base)
    assert r.iterations == r0.iterations and r.n_matches == r0.n_matches


def test_kdtree_finds_the_same_neighbours_as_scipys_default():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(11)
    model = rng.normal(scale=0.1, size=(5000, 3))
    q = rng.normal(scale=0.12, size=(3000, 3))
    for bound in (np.inf, 0.01):
        d0, j0 = cKDTree(model).query(q, distance_upper_bound=bound)
        d1, j1 = kdtree(model).query(q, distance_upper_bound=bound)
        np.testing.assert_array_equal(d0, d1)
        np.testing.assert_array_equal(j0, j1)
