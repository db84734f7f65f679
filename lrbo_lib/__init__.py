"""lrbo: marker-less robot hand-eye calibration from one point cloud of the robot base.

Public API (see CONVENTIONS.md for frames and units)::

    from lrbo_lib import simulate_capture, calibrate, load_capture

Transforms are (4, 4) float64 arrays, ``T_a_b`` maps frame-b points into frame a,
metres and radians inside.
"""

from .boxes import OrientedBox, base_box, box_iou_3d
from .calibration import (DETECTORS, METHODS, CalibrationConfig, CalibrationResult, calibrate,
                          calibrate_capture, hand_eye_from_base_pose)
from .capture import Capture, CaptureError, load_capture, load_captures, save_capture
from .datasets import generate_registration_dataset, load_registration_dataset
from .detection import DetectionResult, detect_base_geometric
from .learned_detection import BoxDetection, detect_base_learned, detect_box_geometric
from .metrics import registration_metrics
from .registration import (RegistrationResult, register_fgr_fpfh, register_fpfh_ransac,
                           register_icp_centroid, register_yaw_search)
from .scenes import export_kitti, generate_detection_dataset, load_detection_dataset
from .robots import RobotModel, available_robots, get_robot, load_robot_yaml, reference_cloud
from .simulation import CameraModel, NoiseModel, SimulatedCapture, simulate_capture
from .transforms import (check_points, check_transform, invert_transform, make_transform,
                         mean_transform, rotation_error_deg, transform_errors,
                         transform_from_ur_pose, transform_points, translation_error_mm,
                         ur_pose_from_transform)

__version__ = "0.1.0"

__all__ = [
    "DETECTORS", "METHODS", "CalibrationConfig", "CalibrationResult", "calibrate", "calibrate_capture",
    "hand_eye_from_base_pose", "Capture", "CaptureError", "load_capture", "load_captures",
    "save_capture", "DetectionResult", "detect_base_geometric", "RegistrationResult",
    "register_fpfh_ransac", "register_yaw_search", "register_fgr_fpfh",
    "register_icp_centroid", "generate_registration_dataset", "load_registration_dataset",
    "registration_metrics", "RobotModel", "available_robots",
    "get_robot", "load_robot_yaml", "reference_cloud", "CameraModel", "NoiseModel",
    "SimulatedCapture", "simulate_capture", "check_points", "check_transform",
    "invert_transform", "make_transform", "mean_transform", "rotation_error_deg",
    "transform_errors", "transform_from_ur_pose", "transform_points", "translation_error_mm",
    "ur_pose_from_transform", "__version__", "OrientedBox", "base_box", "box_iou_3d",
    "BoxDetection", "detect_base_learned", "detect_box_geometric", "export_kitti",
    "generate_detection_dataset", "load_detection_dataset",
]
