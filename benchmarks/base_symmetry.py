"""How symmetric the robot's base link is about its own axis (the model, no noise).

Samples the base link's surface (``--n`` points, seeded), turns them about the base z axis
by each angle, and measures each turned point's distance to the unturned surface (Open3D
ray-casting scene, exact point-to-triangle distance). A turn whose points all stay on
the surface cannot be seen in any cloud: a θ1 off by that angle, with a ``tcp_pose``
consistent with it, turns eye-to-hand X unseen (README, *Never confidently wrong*).

    python benchmarks/base_symmetry.py [--robot ur5e] [--n 60000]
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> None:
    import open3d as o3d
    import trimesh

    from lrbo_lib.robots import get_robot
    from lrbo_lib.transforms import rotation_z

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="ur5e")
    ap.add_argument("--n", type=int, default=60000, help="surface samples")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robot = get_robot(args.robot)
    link = robot.reference_links[0]
    parts = robot.posed_meshes(np.zeros(6), links=[link])
    mesh = trimesh.util.concatenate([trimesh.Trimesh(p.vertices_base, p.faces) for p in parts])
    pts, _ = trimesh.sample.sample_surface(mesh, args.n, seed=args.seed)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh(
        o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, np.int32))))
    lo, hi = mesh.bounds
    print(f"{args.robot} link {link!r}: {len(mesh.faces)} triangles, x {lo[0]:+.4f}..{hi[0]:+.4f}"
          f" y {lo[1]:+.4f}..{hi[1]:+.4f} z {lo[2]:.4f}..{hi[2]:.4f} m; {args.n} samples")
    print(f"{'turn deg':>8s} {'median mm':>10s} {'max mm':>8s} {'> 1 mm':>8s} {'> 3 mm':>8s}")
    for deg in (5, 10, 20, 30, 45, 90, 180, 270):
        q = pts @ rotation_z(np.radians(deg))[:3, :3].T
        d = scene.compute_distance(o3d.core.Tensor(q.astype(np.float32))).numpy() * 1000.0
        print(f"{deg:8d} {np.median(d):10.3f} {d.max():8.2f} {np.mean(d > 1):7.1%} "
              f"{np.mean(d > 3):7.1%}")


if __name__ == "__main__":
    main()
