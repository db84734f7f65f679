"""Shared, seeded fixtures (all data SIMULATED). Session-scoped so that the expensive ones
are built once per run."""

import pytest


@pytest.fixture(scope="session")
def registration_dataset(tmp_path_factory):
    """A small registration dataset (6 viewpoints x 2 hidden-surface methods x 2 rigid
    augmentations, seed 3): (folder, manifest)."""
    from lrbo_lib.sim.pairs import generate_registration_dataset

    out = tmp_path_factory.mktemp("regds")
    man = generate_registration_dataset(out, n_viewpoints=6, n_augment=2, hsr="both", seed=3)
    return out, man


@pytest.fixture(scope="session")
def eye_to_hand_sim():
    """A simulated eye-to-hand capture (seed 1) with its labels and true camera pose."""
    from lrbo_lib.sim.cell import simulate_capture

    return simulate_capture(mode="eye-to-hand", seed=1)


@pytest.fixture(scope="session")
def detection_scenes(tmp_path_factory):
    """Six detection scenes with a robot (cell and distractor kinds, seed 11): (folder,
    all scenes)."""
    from lrbo_lib.sim.scenes import generate_detection_dataset, load_detection_dataset

    d = tmp_path_factory.mktemp("det")
    generate_detection_dataset(d, 6, seed=11, kinds=("cell", "distractors"))
    return d, load_detection_dataset(d, None)


#: the joints the registration tests pose the reference model at (θ1, θ2 matter)
REFERENCE_Q = (0.4, -1.2, 0.3, -1.0, 0.5, 0.0)


@pytest.fixture(scope="session")
def reference_model():
    """(q, model_base, normals_base) of the UR5e reference model at REFERENCE_Q."""
    import numpy as np

    from lrbo_lib.robots import reference_cloud

    q = np.array(REFERENCE_Q)
    model, normals = reference_cloud("ur5e", q)
    return q, model, normals


@pytest.fixture(scope="session")
def render_reference(reference_model):
    """``render(azimuth_deg, elevation_deg=30, distance_m=0.7, seed=0, noise=None)`` ->
    (points_cam, T_cam_base): the reference links (base, shoulder, upper arm) alone, ray
    cast by the simulated camera from a viewpoint around the base (default noise model)."""
    import numpy as np

    from lrbo_lib.robots import get_robot
    from lrbo_lib.sim.cell import LABELS, Scene, look_at, render
    from lrbo_lib.transforms import invert_transform

    robot = get_robot("ur5e")
    q = reference_model[0]
    scene = Scene()
    for part in robot.posed_meshes(robot.reference_q(q), links=robot.reference_links):
        scene.add(part.vertices_base, part.faces, LABELS["base"], part.is_black, part.link)

    def _render(azimuth_deg, elevation_deg=30.0, distance_m=0.7, seed=0, noise=None):
        a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
        target = np.array([0.0, 0.0, 0.2])
        eye = target + distance_m * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a),
                                              np.sin(e)])
        T_base_cam = look_at(eye, target)
        scan = render(scene, T_base_cam, None, noise, np.random.default_rng(seed))
        return scan.points_cam, invert_transform(T_base_cam)

    return _render
