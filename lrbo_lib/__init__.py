"""lrbo: marker-less robot hand-eye calibration from one point cloud of the robot base.

Public API (see CONVENTIONS.md for frames and units; README "Architecture" for the
layout)::

    from lrbo_lib import simulate_capture, calibrate, load_capture

Transforms are (4, 4) float64 arrays, ``T_a_b`` maps frame-b points into frame a,
metres and radians inside. Stages: :mod:`lrbo_lib.detection`, :mod:`lrbo_lib.registration`,
:mod:`lrbo_lib.calibration` (with :mod:`lrbo_lib.quality` and :mod:`lrbo_lib.config`);
the simulated cell in :mod:`lrbo_lib.sim`, trainers in :mod:`lrbo_lib.train`, the
evaluation harness in :mod:`lrbo_lib.evaluation`.
"""

from .boxes import OrientedBox, base_box, box_iou_3d
from .calibration import CalibrationResult, calibrate, calibrate_capture, hand_eye_from_base_pose
from .capture import Capture, CaptureError, load_capture, load_captures, save_capture
from .config import (
                     DETECTORS,
                     DEVICES,
                     METHODS,
                     CalibrationConfig,
                     DetectionConfig,
                     GateConfig,
                     RegistrationConfig,
)
from .detection import (
                     BaseCandidate,
                     Detection,
                     detect_base,
                     detect_base_geometric,
                     detect_base_learned,
                     detect_box_geometric,
)
from .registration import RegistrationResult, register
from .robots import RobotModel, available_robots, get_robot, load_robot_yaml, reference_cloud
from .sim import (
                     CameraModel,
                     NoiseModel,
                     SimulatedCapture,
                     export_kitti,
                     generate_detection_dataset,
                     generate_registration_dataset,
                     load_detection_dataset,
                     load_registration_dataset,
                     simulate_capture,
)
from .transforms import (
                     check_points,
                     check_transform,
                     invert_transform,
                     make_transform,
                     mean_transform,
                     rotation_error_deg,
                     rotation_z,
                     transform_errors,
                     transform_from_ur_pose,
                     transform_points,
                     translation_error_mm,
                     ur_pose_from_transform,
)
from .version import __version__

__all__ = [
    "DETECTORS", "DEVICES", "METHODS", "CalibrationConfig", "DetectionConfig",
    "RegistrationConfig", "GateConfig", "CalibrationResult", "calibrate", "calibrate_capture",
    "hand_eye_from_base_pose", "Capture", "CaptureError", "load_capture", "load_captures",
    "save_capture", "Detection", "BaseCandidate", "detect_base", "detect_base_geometric",
    "detect_base_learned", "detect_box_geometric", "RegistrationResult", "register",
    "generate_registration_dataset", "load_registration_dataset", "RobotModel",
    "available_robots", "get_robot", "load_robot_yaml", "reference_cloud", "CameraModel",
    "NoiseModel", "SimulatedCapture", "simulate_capture", "check_points", "check_transform",
    "invert_transform", "make_transform", "mean_transform", "rotation_error_deg", "rotation_z",
    "transform_errors", "transform_from_ur_pose", "transform_points", "translation_error_mm",
    "ur_pose_from_transform", "__version__", "OrientedBox", "base_box", "box_iou_3d",
    "export_kitti", "generate_detection_dataset", "load_detection_dataset",
]
