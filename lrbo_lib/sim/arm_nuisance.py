"""Two things a real arm has that the nominal model does not (SIMULATED nuisances).

* :func:`kinematic_deltas`: every link placed a calibration's worth off its nominal
  placement, as a real UR's factory-calibrated links are (the controller's DH stays the
  nominal one here, so ``tcp_pose`` is the nominal forward kinematics of the joints);
* :func:`arm_cable_mesh`: a tool cable strapped along the upper arm and the forearm, whose
  near side lies within a centimetre of the links' surfaces.

Both feed :func:`lrbo_lib.sim.cell.simulate_capture` (``robot=`` a model with
``mesh_chain_deltas``; ``cable=True``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..robots import RobotModel
from ..transforms import make_transform

__all__ = ["UR_DELTA_SIGMAS", "kinematic_deltas", "with_kinematic_deltas", "arm_cable_mesh", "CABLE_LINKS"]

#: the links a tool cable runs along (UR naming)
CABLE_LINKS = ("upper_arm_link", "forearm_link")


#: per-link 1-sigma (mm, deg) of a UR's real link placement against the nominal one. Public
#: calibration.conf files of UR arms show joint 1 placed within ~0.4 mm / 0.02 deg of the
#: base frame (which is defined by it) and the twists of joints 2-4 off by 0.06-0.23 deg
#: (delta_alpha 0.001-0.004 rad); the translations of the later links are a few tenths of
#: a mm once their DH parametrisation is untangled.
UR_DELTA_SIGMAS = {"shoulder_link": (0.2, 0.02), "upper_arm_link": (0.3, 0.1),
                   "forearm_link": (0.3, 0.1), "wrist_1_link": (0.3, 0.1),
                   "wrist_2_link": (0.3, 0.1), "wrist_3_link": (0.3, 0.1)}


def kinematic_deltas(robot: RobotModel, rng: np.random.Generator, *, scale: float = 1.0,
                     sigmas: dict | None = None) -> dict:
    """``{body: T (4, 4)}`` for every moving link: a translation N(0, sigma_mm) and a
    rotation vector N(0, sigma_deg) per axis, applied where the link meets its parent;
    ``sigmas`` per link (default :data:`UR_DELTA_SIGMAS`), all multiplied by ``scale``."""
    from scipy.spatial.transform import Rotation

    if scale < 0:
        raise ValueError(f"scale must be >= 0, got {scale}")
    sigmas = UR_DELTA_SIGMAS if sigmas is None else sigmas
    out = {}
    for name in robot.link_transforms(np.zeros(6)):
        if name not in sigmas:
            continue
        s_mm, s_deg = (scale * v for v in sigmas[name])
        R = Rotation.from_rotvec(np.radians(rng.normal(0.0, s_deg, 3))).as_matrix()
        out[name] = make_transform(R, rng.normal(0.0, s_mm, 3) / 1000.0)
    return out


def with_kinematic_deltas(robot: RobotModel, deltas: dict) -> RobotModel:
    """A copy of ``robot`` (same name, same DH) whose meshes sit on the perturbed chain."""
    if robot.mjcf_path is None:
        raise ValueError(f"robot {robot.name!r} has no MJCF chain to perturb")
    return replace(robot, mesh_chain_deltas={k: np.array(v, dtype=np.float64)
                                             for k, v in deltas.items()})


def _tube(samples: np.ndarray):
    """Axis point, unit axis, half-length and radius of a link's main tube: PCA of its
    surface samples, then again of the middle half alone (the joint housings at the ends
    tilt the first axis); radius: median distance to that axis."""
    c = samples.mean(axis=0)
    u = np.linalg.svd(samples - c, full_matrices=False)[2][0]
    s = (samples - c) @ u
    lo, hi = np.percentile(s, [2, 98])
    mid = samples[(s > lo + 0.25 * (hi - lo)) & (s < hi - 0.25 * (hi - lo))]
    # a tube's surface samples are centred on its axis
    c2 = mid.mean(axis=0)
    u2 = np.linalg.svd(mid - c2, full_matrices=False)[2][0]
    radial = (mid - c2) - np.outer((mid - c2) @ u2, u2)
    radius = float(np.median(np.linalg.norm(radial, axis=1)))
    s2 = (samples - c2) @ u2
    lo2, hi2 = np.percentile(s2, [2, 98])
    return c2 + 0.5 * (lo2 + hi2) * u2, u2, 0.5 * (hi2 - lo2), radius


def arm_cable_mesh(robot: RobotModel, q, rng: np.random.Generator, *,
                   links=CABLE_LINKS, radius_m: tuple = (0.004, 0.008)):
    """(vertices_base, faces) of a straight cable along each of ``links`` at joints ``q``:
    radius uniform in ``radius_m``, lying on the tube's surface at a random angle, covering
    60-90% of its length."""
    import trimesh

    from ..robots import posed_link_cloud

    rc = float(rng.uniform(*radius_m))
    V, F = [], []
    n = 0
    for link in links:
        p0, u, half, R = _tube(posed_link_cloud(robot, q, [link], spacing_m=0.005)[0])
        a = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(u, a)
        phi = rng.uniform(0.0, 2 * np.pi)
        centre = p0 + (R + rc) * (np.cos(phi) * a + np.sin(phi) * b)
        length = 2 * half * rng.uniform(0.6, 0.9)
        T = make_transform(np.column_stack([a, b, u]), centre)
        tube = trimesh.creation.cylinder(radius=rc, height=length, sections=48, transform=T)
        V.append(np.asarray(tube.vertices))
        F.append(np.asarray(tube.faces) + n)
        n += len(tube.vertices)
    return np.vstack(V), np.vstack(F)
