"""Which frame a camera cloud is in: lrbo takes clouds in the camera's optical frame in the
OpenCV convention (+z forward along the view, x right, y down, origin at the optical
centre). A depth camera sees only what lies in front of it, so in that frame every point
has z > 0. A cloud with points behind the camera was written in another frame:

- the OpenGL convention (-z forward, y up): every point at z < 0;
- a camera *body* frame such as ROS's ``camera_link`` (x forward, y left, z up): every
  point at x > 0 and z on both sides, since the view's lower half lies below the lens;
- the robot's base or the world: points on both sides of every axis.

The depth model lrbo fits (a scale about the camera centre, along the rays) and the organised
cloud's pixel order are only meaningful in the optical frame, so such a cloud is refused
(:func:`lrbo_lib.capture.check_camera_convention`) instead of failing later with an
unexplained flag.
"""

from __future__ import annotations

import numpy as np

__all__ = ["camera_convention_problem", "tool_frame_answer", "MAX_BEHIND_SHARE"]

#: a larger share of (finite, non-zero) points at z <= 0 is refused: a depth camera's own
#: cloud has none (simulated: 0; a few stray points from a filter are let through)
MAX_BEHIND_SHARE = 0.01

_AXES = "xyz"
#: the optical frame's axes written in a body frame whose forward axis is ``key``
_HINTS = {(0, 1): "a camera body frame with x forward, such as ROS's camera_link (x forward, "
                  "y left, z up; its optical frame is x_opt = -y, y_opt = -z, z_opt = x)",
          (2, -1): "the OpenGL convention (-z forward: negate y and z)"}


def camera_convention_problem(points_cam) -> str:
    """'' when the (N, 3) cloud can be in the optical frame (OpenCV), else a sentence
    saying how many points lie behind the camera and which frame the cloud looks like it
    is in. Empty and all-NaN clouds pass (other checks refuse them)."""
    P = np.asarray(points_cam, dtype=np.float64)
    P = P[np.all(np.isfinite(P), axis=1) & np.any(P != 0.0, axis=1)]
    n = len(P)
    behind = int(np.sum(P[:, 2] <= 0.0))
    if not n or behind <= MAX_BEHIND_SHARE * n:
        return ""
    # the axis (and sign) along which nearly every point lies ahead: the cloud's "forward"
    share = {(a, s): float(np.mean(s * P[:, a] > 0.0)) for a in range(3) for s in (1, -1)}
    forward = max(share, key=share.get)
    if share[forward] >= 1.0 - MAX_BEHIND_SHARE:
        looks = _HINTS.get(forward, f"a frame with {'+-'[forward[1] < 0]}{_AXES[forward[0]]} "
                                    "forward")
    else:
        looks = "a frame such as the robot base or the world (points on both sides of every axis)"
    return (f"{behind} of {n} points are at z <= 0, behind the camera; lrbo expects the cloud in "
            "the camera's optical frame in the OpenCV convention (+z forward, x right, y down), "
            f"and this cloud looks like {looks}")


def tool_frame_answer(T_flange_cam, max_rotation_deg: float, max_off_axis_m: float) -> str:
    """Eye-in-hand: '' unless ``T_flange_cam`` is a pure offset along the flange's z axis,
    its rotation within ``max_rotation_deg`` of the identity and its translation within
    ``max_off_axis_m`` of that axis. A cloud already written in a tool (TCP) frame gives
    exactly that, the tool's offset (simulated: a 150 mm TCP gave (0.1, 0.1, 150) mm and no
    rotation, 122-140 mm from the true mounting), while a real camera's optical centre and
    axes sit that close to the flange's only by chance. ``max_rotation_deg`` 0 turns it off."""
    X = np.asarray(T_flange_cam, dtype=np.float64)
    cos = np.clip((np.trace(X[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    rot_deg, off_axis = float(np.degrees(np.arccos(cos))), float(np.hypot(X[0, 3], X[1, 3]))
    if max_rotation_deg <= 0 or rot_deg > max_rotation_deg or off_axis > max_off_axis_m:
        return ""  # turned off, or a camera
    return (f"T_flange_cam is a pure offset of {1000 * X[2, 3]:.1f} mm along the flange's axis "
            f"({rot_deg:.2f} deg from no rotation, {1000 * off_axis:.1f} mm off the axis): what "
            "a cloud already in a tool (TCP) frame gives, not a camera's mounting (write the "
            "cloud in the camera's optical frame, or, for a camera truly mounted so, set "
            "gates: {tool_frame_max_deg: 0})")
