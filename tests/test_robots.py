"""Tests for lrbo_lib.robots: DH kinematics, the Menagerie mesh chain, the reference model
and the robot registry."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lrbo_lib import robots
from lrbo_lib.transforms import make_transform, rotation_z

# UR5e DH as UR publishes it (written out here, not read from the library)
D1, D4, D5, D6 = 0.1625, 0.1333, 0.0997, 0.0996
A2, A3 = -0.425, -0.3922
PI = np.pi


@pytest.fixture(scope="module")
def ur5e():
    return robots.get_robot("ur5e")


def _random_q(rng, n):
    return rng.uniform(-PI, PI, size=(n, 6))


def _poe_fk(q):
    """UR5e forward kinematics by the product of exponentials, from the joint axes at q = 0.

    An independent formulation: each joint i is a rotation by q_i about a fixed line
    (direction w_i through point p_i) in the base frame, and M is the flange at q = 0.
    """
    axes = [((0, 0, 1), (0, 0, 0)),
            ((0, -1, 0), (0, 0, D1)),
            ((0, -1, 0), (A2, 0, D1)),
            ((0, -1, 0), (A2 + A3, 0, D1)),
            ((0, 0, -1), (A2 + A3, -D4, D1)),
            ((0, -1, 0), (A2 + A3, 0, D1 - D5))]
    M = make_transform([[1, 0, 0], [0, 0, -1], [0, 1, 0]], [A2 + A3, -(D4 + D6), D1 - D5])
    T = np.eye(4)
    for (w, p), qi in zip(axes, q):
        R = Rotation.from_rotvec(np.asarray(w, float) * qi).as_matrix()
        T = T @ make_transform(R, np.asarray(p) - R @ np.asarray(p))
    return T @ M


# -------------------------------------------------------------------------- DH kinematics
def test_fk_zero(ur5e):
    T = ur5e.fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [A2 + A3, -(D4 + D6), D1 - D5], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [-0.8172, -0.2329, 0.0628], atol=1e-12)
    # flange x along base x, flange z (tool axis) along base -y
    np.testing.assert_allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)


def test_fk_arm_straight_up(ur5e):
    """q = [0, -pi/2, 0, -pi/2, 0, 0]: upper arm, forearm and wrist 1-2 stacked vertically.

    Height: shoulder d1 + upper arm |a2| + forearm |a3| + wrist 2 offset d5; the shoulder
    and wrist offsets d4 + d6 stay along -y; the tool axis points along -y.
    """
    T = ur5e.fk([0, -PI / 2, 0, -PI / 2, 0, 0])
    np.testing.assert_allclose(T[:3, 3], [0.0, -(D4 + D6), D1 - A2 - A3 + D5], atol=1e-12)
    assert T[2, 3] == pytest.approx(1.0794, abs=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], [[-1, 0, 0], [0, 0, -1], [0, -1, 0]], atol=1e-12)


def test_fk_home(ur5e):
    """Home [-pi/2, -pi/2, pi/2, -pi/2, -pi/2, 0]: upper arm up, forearm horizontal along +y
    (theta1 = -90 deg turns the q = 0 arm direction -x into +y), tool pointing down.

    x: the shoulder offset d4 (along -y at theta1 = 0) turned to -x;
    y: forearm |a3| plus the wrist-2 offset d5, both along +y;
    z: d1 + |a2| up, minus the flange offset d6 along the downward tool axis.
    """
    T = ur5e.fk([-PI / 2, -PI / 2, PI / 2, -PI / 2, -PI / 2, 0])
    np.testing.assert_allclose(T[:3, 3], [-D4, -A3 + D5, D1 - A2 - D6], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-12)


def test_fk_matches_product_of_exponentials(ur5e):
    rng = np.random.default_rng(0)
    for q in _random_q(rng, 200):
        np.testing.assert_allclose(ur5e.fk(q), _poe_fk(q), atol=1e-12)


def test_fk_joint1_rotates_about_base_z(ur5e):
    rng = np.random.default_rng(1)
    for q in _random_q(rng, 20):
        dq = rng.uniform(-1, 1)
        q2 = q.copy()
        q2[0] += dq
        np.testing.assert_allclose(ur5e.fk(q2), rotation_z(dq) @ ur5e.fk(q), atol=1e-12)


def test_fk_frames(ur5e):
    q = np.random.default_rng(2).uniform(-PI, PI, 6)
    frames = ur5e.fk_frames(q)
    assert len(frames) == 7
    np.testing.assert_array_equal(frames[0], np.eye(4))
    np.testing.assert_allclose(frames[-1], ur5e.fk(q), atol=1e-15)
    # the shoulder frame origin sits at height d1 whatever q
    np.testing.assert_allclose(frames[1][:3, 3], [0, 0, D1], atol=1e-12)
    # link lengths are invariant: shoulder to elbow |a2|, elbow to wrist |a3|
    assert np.linalg.norm(frames[2][:3, 3] - frames[1][:3, 3]) == pytest.approx(-A2)
    assert np.linalg.norm(frames[3][:3, 3] - frames[2][:3, 3]) == pytest.approx(-A3)


@pytest.mark.parametrize("q, match", [
    ([0, 90, 0, 0, 0, 0], "degrees"),
    ([0, -90, 90, -90, -90, 0], "degrees"),
    ([0, 0, 0, 0, 0], "6 joint angles"),
    ([0, 0, np.nan, 0, 0, 0], "NaN or inf"),
])
def test_fk_rejects_bad_joints(ur5e, q, match):
    with pytest.raises(ValueError, match=match):
        ur5e.fk(q)


# ------------------------------------------------------------------- mesh chain vs DH
def test_mesh_chain_flange_matches_dh(ur5e):
    """The Menagerie attachment_site (pos (0, 0.1, 0), quat wxyz (-1, 1, 0, 0) in wrist_3_link)
    is the DH flange up to the Menagerie's rounded link offsets (FACTS.md: median 1.02 mm,
    max 1.49 mm); the rotation is identical."""
    R_site = Rotation.from_quat([1, 0, 0, -1]).as_matrix()  # wxyz (-1, 1, 0, 0) in xyzw order
    T_w3_site = make_transform(R_site, [0, 0.1, 0])
    rng = np.random.default_rng(3)
    dist, rot = [], []
    for q in _random_q(rng, 200):
        T_site = ur5e.link_transforms(q)["wrist_3_link"] @ T_w3_site
        T_dh = ur5e.fk(q)
        dist.append(np.linalg.norm(T_site[:3, 3] - T_dh[:3, 3]))
        rot.append(np.abs(T_site[:3, :3] - T_dh[:3, :3]).max())
    assert max(dist) < 0.002
    assert 0.0005 < np.median(dist) < 0.0015  # the known ~1 mm difference, not zero
    assert max(rot) < 1e-6


def test_mesh_chain_links(ur5e):
    Ts = ur5e.link_transforms(np.zeros(6))
    assert list(Ts) == ["base", "shoulder_link", "upper_arm_link", "forearm_link",
                        "wrist_1_link", "wrist_2_link", "wrist_3_link"]
    # Menagerie base body is turned 180 deg about z (controller base vs ROS base_link)
    np.testing.assert_allclose(Ts["base"], rotation_z(PI), atol=1e-12)
    assert Ts["shoulder_link"][2, 3] == pytest.approx(0.163)  # rounded d1


def test_posed_meshes(ur5e):
    q = np.array([0.3, -1.2, 1.0, -0.5, 0.7, 0.1])
    parts = ur5e.posed_meshes(q)
    links = {p.link for p in parts}
    assert links == {"base", "shoulder_link", "upper_arm_link", "forearm_link",
                     "wrist_1_link", "wrist_2_link", "wrist_3_link"}
    assert any(p.is_black and p.link == "base" for p in parts)
    assert any(p.is_black and p.link == "shoulder_link" for p in parts)
    for p in parts:
        assert p.vertices_base.shape[1] == 3 and p.faces.shape[1] == 3
        assert p.faces.max() < len(p.vertices_base)
    ref = ur5e.posed_meshes(q, links=ur5e.reference_links)
    assert {p.link for p in ref} == set(ur5e.reference_links)
    with pytest.raises(ValueError, match="no meshes for links"):
        ur5e.posed_meshes(q, links=("no_such_link",))


# ---------------------------------------------------------------------- reference model
@pytest.fixture(scope="module")
def paper_reference(ur5e):
    return robots.reference_cloud(ur5e, [0, -PI / 2, 0, 0, 0, 0])


def test_reference_cloud_extents(paper_reference):
    """Base + shoulder + upper arm at theta1 = 0, theta2 = -90 deg (FACTS.md)."""
    P, N = paper_reference
    assert P.shape == N.shape and P.shape[0] > 10000
    np.testing.assert_allclose(P.min(0), [-0.0755, -0.2098, 0.0], atol=0.003)
    np.testing.assert_allclose(P.max(0), [0.0755, 0.0755, 0.648], atol=0.003)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-9)


def test_reference_cloud_normals_point_outward(paper_reference):
    """On the base cylinder (2-8 cm up, at the full radius) normals point away from the axis."""
    P, N = paper_reference
    r = np.linalg.norm(P[:, :2], axis=1)
    sel = (P[:, 2] > 0.02) & (P[:, 2] < 0.08) & (r > 0.07) & (P[:, 1] > -0.05)
    assert sel.sum() > 200
    radial = P[sel, :2] / r[sel, None]
    assert np.median(np.einsum("ij,ij->i", N[sel, :2], radial)) > 0.9


def test_reference_cloud_only_depends_on_theta1_theta2(ur5e, paper_reference):
    P, _ = paper_reference
    P2, _ = robots.reference_cloud(ur5e, [0, -PI / 2, 1.0, -2.0, 0.5, 3.0])
    np.testing.assert_array_equal(P, P2)
    np.testing.assert_array_equal(ur5e.reference_q([0.1, 0.2, 1, 2, 3, 4]),
                                  [0.1, 0.2, 0, 0, 0, 0])


def test_reference_cloud_theta1_rotates_about_z(ur5e, paper_reference):
    """Shoulder and upper arm turn with theta1 about the base z axis; the base stays."""
    moving = ("shoulder_link", "upper_arm_link")
    P0, N0 = robots.reference_cloud(ur5e, [0, -PI / 2, 0, 0, 0, 0], links=moving)
    P1, N1 = robots.reference_cloud(ur5e, [0.7, -PI / 2, 0, 0, 0, 0], links=moving)
    Rz = rotation_z(0.7)[:3, :3]
    np.testing.assert_allclose(P1, P0 @ Rz.T, atol=1e-12)
    np.testing.assert_allclose(N1, N0 @ Rz.T, atol=1e-12)
    assert np.abs(P1 - P0).max() > 0.05
    B0, _ = robots.reference_cloud(ur5e, [0, -PI / 2, 0, 0, 0, 0], links=("base",))
    B1, _ = robots.reference_cloud(ur5e, [0.7, -PI / 2, 0, 0, 0, 0], links=("base",))
    np.testing.assert_array_equal(B0, B1)
    # the full cloud's upper arm moves: the shoulder offset (-y at theta1 = 0) turns with theta1
    Pfull, _ = robots.reference_cloud(ur5e, [PI / 2, -PI / 2, 0, 0, 0, 0])
    assert Pfull[:, 0].max() == pytest.approx(0.2098, abs=0.003)  # -y turned onto +x


def test_reference_cloud_returns_a_fresh_copy(ur5e, paper_reference):
    q = [0, -PI / 2, 0, 0, 0, 0]
    P, N = robots.reference_cloud(ur5e, q)
    P[:] = 0.0  # the caller owns the result; the cached link surfaces must not change
    N[:] = 0.0
    P3, N3 = robots.reference_cloud(ur5e, q)
    np.testing.assert_array_equal(P3, paper_reference[0])
    np.testing.assert_array_equal(N3, paper_reference[1])


# ----------------------------------------------------------------------------- registry
def test_unknown_robot_lists_known_ones():
    with pytest.raises(ValueError, match=r"unknown robot 'kuka_kr6'; known robots: .*ur10e.*ur5e"):
        robots.get_robot("kuka_kr6")


def test_available_robots_and_case():
    names = robots.available_robots()
    assert {"ur3e", "ur5e", "ur10e", "ur16e"} <= set(names)
    assert robots.get_robot("UR5e") is robots.get_robot("ur5e")
    assert robots.get_robot("ur5e").has_meshes


@pytest.mark.parametrize("name, flange0", [
    # published DH: flange at q = 0 is (a2 + a3, -(d4 + d6), d1 - d5)
    ("ur3e", (-0.24355 - 0.2132, -(0.13105 + 0.0921), 0.15185 - 0.08535)),
    ("ur10e", (-0.6127 - 0.57155, -(0.17415 + 0.11655), 0.1807 - 0.11985)),
    ("ur16e", (-0.4784 - 0.36, -(0.17415 + 0.11655), 0.1807 - 0.11985)),
])
def test_other_ur_models_have_dh_but_no_meshes(name, flange0):
    model = robots.get_robot(name)
    np.testing.assert_allclose(model.fk(np.zeros(6))[:3, 3], flange0, atol=1e-12)
    assert not model.has_meshes
    with pytest.raises(ValueError, match="has no meshes.*load_robot_yaml"):
        model.link_transforms(np.zeros(6))


def _write_box(path, extents, offset):
    import trimesh

    box = trimesh.creation.box(extents=extents)
    box.apply_translation(offset)
    box.export(path)
    return box


def test_load_robot_yaml(tmp_path):
    _write_box(tmp_path / "base.stl", [0.15, 0.15, 0.1], [0, 0, 0.05])
    _write_box(tmp_path / "arm.obj", [0.05, 0.05, 0.3], [0.1, 0, 0])
    (tmp_path / "bot.yaml").write_text(
        "name: Test_Yaml_Bot\n"
        "dh: {d: [0.2, 0, 0, 0.1, 0.1, 0.1], a: [0, -0.4, -0.4, 0, 0, 0]}\n"
        "links:\n"
        "  - {link: base, mesh: base.stl, frame: 0, material: black}\n"
        "  - {link: shoulder_link, mesh: arm.obj, frame: 1}\n"
        "reference_links: [base, shoulder_link]\n")
    model = robots.load_robot_yaml(tmp_path / "bot.yaml")
    assert robots.get_robot("test_yaml_bot") is model
    assert "test_yaml_bot" in robots.available_robots()
    assert model.has_meshes
    assert model.alpha == pytest.approx((PI / 2, 0, 0, PI / 2, -PI / 2, 0))  # the UR default
    np.testing.assert_allclose(model.fk(np.zeros(6))[:3, 3], [-0.8, -0.2, 0.1], atol=1e-12)

    q0 = np.zeros(6)
    q1 = np.array([0.6, 0.3, -0.2, 0, 0, 0])
    at0 = {p.link: p for p in model.posed_meshes(q0)}
    at1 = {p.link: p for p in model.posed_meshes(q1)}
    assert at0["base"].is_black and not at0["shoulder_link"].is_black
    np.testing.assert_array_equal(at0["base"].vertices_base, at1["base"].vertices_base)
    # the shoulder mesh lives in DH frame 1 = Rz(q1) Tz(d1) Rx(pi/2): it turns with joint 1 only
    R1 = rotation_z(0.6)[:3, :3]
    np.testing.assert_allclose(at1["shoulder_link"].vertices_base,
                               at0["shoulder_link"].vertices_base @ R1.T, atol=1e-12)
    centre0 = at0["shoulder_link"].vertices_base.mean(0)
    np.testing.assert_allclose(centre0, [0.1, 0.0, 0.2], atol=1e-9)


def test_load_robot_yaml_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        robots.load_robot_yaml(tmp_path / "missing.yaml")
    (tmp_path / "nodh.yaml").write_text("name: x\n")
    with pytest.raises(ValueError, match="missing field 'dh'"):
        robots.load_robot_yaml(tmp_path / "nodh.yaml")
    (tmp_path / "short.yaml").write_text("name: x\ndh: {d: [0, 0, 0], a: [0, 0, 0]}\n")
    with pytest.raises(ValueError, match="6 values"):
        robots.load_robot_yaml(tmp_path / "short.yaml")
    (tmp_path / "nomesh.yaml").write_text(
        "name: x\ndh: {d: [0, 0, 0, 0, 0, 0], a: [0, 0, 0, 0, 0, 0]}\n"
        "links:\n  - {link: base, mesh: nowhere.stl, frame: 0}\n")
    with pytest.raises(FileNotFoundError, match="nowhere.stl"):
        robots.load_robot_yaml(tmp_path / "nomesh.yaml")
