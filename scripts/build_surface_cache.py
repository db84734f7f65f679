"""Write the shipped surface samples (package data) of the built-in robots.

    .venv/bin/python scripts/build_surface_cache.py

Ray-casts every link surface the pipeline uses (the registration reference at 3 mm and
the detector's template at 5 mm, 48 views; the free-space check's forearm and wrists at 8
mm, 24 views) and stores them in
lrbo_lib/models/surfaces/<robot>.npz, keyed by mesh hash (see lrbo_lib/surfaces.py).
"""

from __future__ import annotations

import os
import time

os.environ["LRBO_NO_SURFACE_CACHE"] = "1"  # compute, never read a cache

from lrbo_lib import boxes, surfaces  # noqa: E402
from lrbo_lib.robots import get_robot  # noqa: E402

ENTRIES = {"ur5e": [(link, spacing, 48) for link in ("base", "shoulder_link", "upper_arm_link")
                    for spacing in (0.003, 0.005)]
           # the free-space check's forearm and wrists (lrbo_lib.robots.posed_link_cloud)
           + [(link, 0.008, 24) for link in ("forearm_link", "wrist_1_link", "wrist_2_link")]}


def main() -> None:
    for name, entries in ENTRIES.items():
        robot = get_robot(name)
        path = surfaces.PACKAGE_CACHE_DIR / f"{name}.npz"
        if path.exists():
            path.unlink()
        for link, spacing, views in entries:
            t0 = time.perf_counter()
            P, N = surfaces.link_surface(robot, link, spacing, views)
            key = surfaces.surface_key(robot, link, spacing, views)
            surfaces.write_cache_entry(path, key, P, N)
            print(f"{name} {link} {1000 * spacing:.0f} mm: {len(P)} points "
                  f"({time.perf_counter() - t0:.2f} s), key {key}")
        for link in ("base", "shoulder_link"):  # the box label's convex hulls
            hull = boxes.link_hull(robot, link)
            surfaces.write_cache_entry(path, surfaces.mesh_key(robot, (link,), "hull"), hull,
                                       dtype=float)
            print(f"{name} {link} hull: {len(hull)} vertices")
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
