"""lrbo: marker-less robot hand-eye calibration from one point cloud of the robot base.

Public API (see CONVENTIONS.md for frames and units; README "Architecture" for the
layout)::

    from lrbo_lib import simulate_capture, calibrate, load_capture

Transforms are (4, 4) float64 arrays, ``T_a_b`` maps frame-b points into frame a,
metres and radians inside. Stages: :mod:`lrbo_lib.detection`, :mod:`lrbo_lib.registration`,
:mod:`lrbo_lib.calibration` (with :mod:`lrbo_lib.quality` and :mod:`lrbo_lib.config`);
the simulated cell in :mod:`lrbo_lib.sim`, trainers in :mod:`lrbo_lib.train`, the
evaluation harness in :mod:`lrbo_lib.evaluation`.

Around the pipeline: classical target-based solvers (:mod:`lrbo_lib.handeye`,
:mod:`lrbo_lib.handeye_dual`), per-result uncertainty (:mod:`lrbo_lib.uncertainty`), the
paper's robustness protocol (:mod:`lrbo_lib.study`), accuracy by reconstruction and
``lrbo verify`` (:mod:`lrbo_lib.accuracy`, :mod:`lrbo_lib.verify`), the real-cell path
(:mod:`lrbo_lib.hardware`, :mod:`lrbo_lib.cameras`, :mod:`lrbo_lib.session`,
:mod:`lrbo_lib.export`) and the demonstrations (:mod:`lrbo_lib.grasp`,
:mod:`lrbo_lib.reconstruction`).
"""

from .accuracy import extract_object, fit_plane, fit_sphere, plane_angle_deg
from .boxes import OrientedBox, base_box, box_iou_3d
from .calibration import CalibrationResult, calibrate, calibrate_capture, hand_eye_from_base_pose
from .cameras import (
                     CallableCamera,
                     Camera,
                     FileCamera,
                     RealSenseCamera,
                     SimCamera,
                     capture_fused,
                     fuse_clouds,
)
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
from .export import FORMATS as EXPORT_FORMATS
from .export import export_text, hand_eye_from_result, load_result, read_export
from .grasp import (
                     ROBOTIQ_2F85,
                     CubeNotFoundError,
                     GripperSpec,
                     detect_cube,
                     execute_grasp,
                     grasp_outcome,
                     plan_grasp,
)
from .handeye import AX_XB_METHODS, loop_residuals, solve_ax_xb
from .handeye_dual import AX_YB_METHODS, solve_ax_yb
from .hardware import (
                     MotionLimits,
                     MotionRefused,
                     Robot,
                     RobotConnectionError,
                     RobotConnectionLost,
                     RobotError,
                     RobotRemoteControlError,
                     RobotSafetyError,
                     RobotTcpOffsetError,
                     RobotTimeoutError,
                     SimRobot,
                     URRobot,
)
from .kinematic_doubt import link_placement_covariance
from .reconstruction import fuse_views, plane_thickness, surface_sharpness, voxel_fuse
from .registration import RegistrationResult, register
from .robots import RobotModel, available_robots, get_robot, load_robot_yaml, reference_cloud
from .session import CaptureSession, load_configs, suggest_configurations, view_check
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
from .study import PAPER_CONFIGURATIONS_DEG, StudyConfig
from .study_tables import StudyResult, filter_registrations, run_study
from .surface_offset import surface_offset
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
from .uncertainty import bootstrap_covariance, covariance_of_x, coverage, error_vector
from .verify import VerifyResult, load_calibration, verify_captures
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
    # classical solvers
    "solve_ax_xb", "solve_ax_yb", "loop_residuals", "AX_XB_METHODS", "AX_YB_METHODS",
    # the paper's robustness protocol, uncertainty
    "StudyConfig", "PAPER_CONFIGURATIONS_DEG", "run_study", "filter_registrations",
    "StudyResult", "error_vector", "covariance_of_x", "bootstrap_covariance", "coverage",
    "link_placement_covariance", "surface_offset",
    # accuracy by reconstruction, lrbo verify
    "fit_plane", "fit_sphere", "extract_object", "plane_angle_deg", "verify_captures",
    "load_calibration", "VerifyResult",
    # the real cell: robot, cameras, capture sessions, export
    "Robot", "SimRobot", "URRobot", "MotionLimits", "MotionRefused", "RobotError",
    "RobotConnectionError", "RobotTimeoutError", "RobotConnectionLost", "RobotSafetyError",
    "RobotRemoteControlError", "RobotTcpOffsetError", "Camera", "SimCamera", "FileCamera",
    "RealSenseCamera", "CallableCamera", "fuse_clouds", "capture_fused", "CaptureSession",
    "suggest_configurations", "view_check", "load_configs", "load_result",
    "hand_eye_from_result", "export_text", "read_export", "EXPORT_FORMATS",
    # demonstrations
    "GripperSpec", "ROBOTIQ_2F85", "CubeNotFoundError", "detect_cube", "plan_grasp",
    "grasp_outcome", "execute_grasp", "fuse_views", "plane_thickness", "surface_sharpness",
    "voxel_fuse",
]
