"""Hardware for capture: robots (:mod:`.robot`: the :class:`Robot` protocol, the simulated
cell's :class:`SimRobot`, a UR through ur_rtde as :class:`URRobot`).

ur_rtde is imported only inside :mod:`.ur_worker`, a child process of :class:`URRobot`.
Camera sources are in :mod:`lrbo_lib.cameras`.
"""

from .robot import (
    SAFETY_MODES,
    MotionLimits,
    MotionRefused,
    Robot,
    RobotConnectionError,
    RobotConnectionLost,
    RobotError,
    RobotRemoteControlError,
    RobotSafetyError,
    RobotSnapshot,
    RobotTcpOffsetError,
    RobotTimeoutError,
    SimRobot,
    URRobot,
    check_motion,
)

__all__ = ["Robot", "RobotSnapshot", "MotionLimits", "SimRobot", "URRobot", "RobotError",
           "RobotConnectionError", "RobotTimeoutError", "RobotConnectionLost",
           "RobotSafetyError", "RobotRemoteControlError", "RobotTcpOffsetError",
           "MotionRefused", "check_motion", "SAFETY_MODES"]
