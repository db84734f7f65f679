"""The link-surface cache (lrbo_lib.surfaces): an edited mesh is never answered from a
stale cache entry, in this process or in a later one."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import trimesh

from lrbo_lib.surfaces import surface_key

UR5E_DH = {"d": [0.1625, 0, 0, 0.1333, 0.0997, 0.0996],
           "a": [0, -0.425, -0.3922, 0, 0, 0]}


def _robot_yaml(folder, name, mesh="base.stl"):
    path = folder / f"{name}.yaml"
    path.write_text(json.dumps({  # JSON is YAML
        "name": name, "dh": UR5E_DH,
        "links": [{"link": "base", "mesh": mesh, "frame": 0}],
        "reference_links": ["base"]}))
    return path


def _write_box(path, extents):
    trimesh.creation.box(extents=extents).export(path)


EXTENT_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from lrbo_lib.robots import load_robot_yaml
    from lrbo_lib.surfaces import link_surface
    robot = load_robot_yaml(sys.argv[1])
    P, _ = link_surface(robot, "base", 0.01, 6)
    print(" ".join(f"{v:.4f}" for v in np.ptp(P, axis=0)))
""")


def _extent_in_fresh_process(yaml_path, cache_dir):
    env = {**os.environ, "LRBO_CACHE_DIR": str(cache_dir)}
    env.pop("LRBO_NO_SURFACE_CACHE", None)
    out = subprocess.run([sys.executable, "-c", EXTENT_SCRIPT, str(yaml_path)], env=env,
                         capture_output=True, text=True, timeout=120, check=True)
    return np.array(out.stdout.split(), dtype=float)


def test_an_edited_mesh_changes_the_key_and_the_samples(tmp_path):
    from lrbo_lib.robots import load_robot_yaml

    _write_box(tmp_path / "base.stl", (0.20, 0.20, 0.10))
    yaml_path = _robot_yaml(tmp_path, "cache_probe")
    key_before = surface_key(load_robot_yaml(yaml_path), "base", 0.01, 6)
    cache = tmp_path / "cache"
    ext = _extent_in_fresh_process(yaml_path, cache)
    np.testing.assert_allclose(ext, [0.20, 0.20, 0.10], atol=0.011)
    assert any(cache.rglob("*.npz")), "the first computation is cached on disk"

    _write_box(tmp_path / "base.stl", (0.30, 0.20, 0.10))  # the same file, edited
    assert surface_key(load_robot_yaml(yaml_path), "base", 0.01, 6) != key_before
    ext = _extent_in_fresh_process(yaml_path, cache)  # same cache folder, same robot name
    np.testing.assert_allclose(ext, [0.30, 0.20, 0.10], atol=0.011)


def test_the_key_depends_on_spacing_views_and_scale(tmp_path):
    from lrbo_lib.robots import load_robot_yaml

    _write_box(tmp_path / "base.stl", (0.20, 0.20, 0.10))
    robot = load_robot_yaml(_robot_yaml(tmp_path, "cache_probe_b"))
    keys = {surface_key(robot, "base", 0.01, 6), surface_key(robot, "base", 0.005, 6),
            surface_key(robot, "base", 0.01, 12)}
    assert len(keys) == 3
    path = tmp_path / "scaled.yaml"
    doc = json.loads(_robot_yaml(tmp_path, "cache_probe_c").read_text())
    doc["links"][0]["scale"] = 0.001
    path.write_text(json.dumps(doc))
    assert surface_key(load_robot_yaml(path), "base", 0.01, 6) != \
        surface_key(robot, "base", 0.01, 6)
