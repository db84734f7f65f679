"""The simulated robot cell (SIMULATED data only): ray-cast UR5e scenes with clutter and a
structured-light-like noise model (:mod:`.cell`), the paper's registration pairs
(:mod:`.pairs`) and full-frame detection scenes with box labels and KITTI export
(:mod:`.scenes`), calibration targets (:mod:`.targets`), accuracy objects (:mod:`.objects`),
the grasp table top (:mod:`.tabletop`) and the room corner (:mod:`.room`). Nothing in
detection, registration or calibration imports this package.
"""

from . import objects, room, tabletop, targets
from .cell import (
                   LABELS,
                   CameraModel,
                   NoiseModel,
                   Scene,
                   SimulatedCapture,
                   base_visible_fraction,
                   render,
                   simulate_capture,
)
from .pairs import generate_registration_dataset, load_registration_dataset
from .scenes import export_kitti, generate_detection_dataset, load_detection_dataset
from .targets import Checkerboard, TargetNoise, TargetSession, simulate_target_session

__all__ = ["LABELS", "CameraModel", "NoiseModel", "Scene", "SimulatedCapture",
           "base_visible_fraction", "render", "simulate_capture",
           "generate_registration_dataset", "load_registration_dataset", "export_kitti",
           "generate_detection_dataset", "load_detection_dataset", "objects", "room",
           "tabletop", "targets", "Checkerboard", "TargetNoise", "TargetSession",
           "simulate_target_session"]
