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
