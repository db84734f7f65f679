"""Export a hand-eye result (``lrbo calibrate --out result.json``) where robot software wants it.

X is always written with its direction and frames spelled out: ``T_parent_child`` maps
points in the child frame into the parent frame (``p_parent = T @ p_child``), which is also
the pose of the child frame in the parent frame.

* eye-in-hand: X = ``T_flange_cam``; parent ``tool0`` (the UR flange with zero TCP offset,
  ur_description's ``tool0``), child ``camera_optical_frame``;
* eye-to-hand: X = ``T_base_cam``; parent ``base`` (the UR controller's base frame,
  ur_description's ``base``, which is ``base_link`` turned 180 deg about z), child
  ``camera_optical_frame``.

The camera frame is the optical frame (OpenCV / ROS REP 103 optical: z forward, x right,
y down). Formats (:data:`FORMATS`):

``json`` / ``yaml``
    the 4x4 matrix (metres) plus translation (m), quaternion (x, y, z, w), rotation vector
    (rad), frame names, units, mode, trust and simulated flags;
``opencv-yaml``
    an OpenCV FileStorage file (``%YAML:1.0``) with the 4x4 ``!!opencv-matrix`` of doubles
    under the transform's name (read with ``cv2.FileStorage(path, cv2.FILE_STORAGE_READ)
    .getNode("T_base_cam").mat()``);
``ros2-tf``
    a ROS 2 launch file that starts ``tf2_ros static_transform_publisher``, with the
    equivalent ``ros2 run`` command line; quaternion order x, y, z, w;
``urdf``
    a fixed ``<joint>`` (``origin xyz`` in m, ``rpy`` = roll-pitch-yaw about the fixed
    x, y, z axes, R = Rz(yaw) Ry(pitch) Rx(roll), as URDF defines it);
``ur-pose``
    one line ``p[x, y, z, rx, ry, rz]``: position (m, or mm with ``units="mm"``) and
    rotation vector (rad), as URScript and the pendant write poses (eye-in-hand: usable as
    the camera's TCP offset; eye-to-hand: the camera pose in the base frame).

Numbers are written with Python's shortest round-trip repr, so every format reads back to
the same transform (tests: 1e-9). :func:`read_export` parses each format back.
An untrusted result (``quality.ok`` false) is refused unless ``force=True``; the output
then says UNTRUSTED.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .jsonio import json_dumps
from .transforms import check_transform, make_transform, transform_from_ur_pose

__all__ = ["FORMATS", "HandEye", "load_result", "hand_eye_from_result", "export_text",
           "read_export", "FRAMES"]

FORMATS = ("json", "yaml", "opencv-yaml", "ros2-tf", "urdf", "ur-pose")
#: mode -> (X's name, parent frame, child frame)
FRAMES = {"eye-in-hand": ("T_flange_cam", "tool0", "camera_optical_frame"),
          "eye-to-hand": ("T_base_cam", "base", "camera_optical_frame")}
CONVENTION = ("T maps points in child_frame into parent_frame (p_parent = T @ p_child); it is "
              "the pose of child_frame in parent_frame")
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


@dataclass
class HandEye:
    """A hand-eye transform ready to export.

    T : (4, 4) float64, maps child-frame points into the parent frame, metres
    """

    mode: str
    T: np.ndarray
    parent_frame: str
    child_frame: str
    trusted: bool = True
    reason: str = ""
    simulated: bool = False
    source: str = ""

    @property
    def name(self) -> str:
        return FRAMES[self.mode][0]


def load_result(path, *, force: bool = False, parent_frame=None, child_frame=None) -> HandEye:
    """The hand-eye transform of a ``lrbo calibrate`` result file.

    Raises ValueError for a file without a transform, and for an untrusted result
    (``quality.ok`` not true) unless ``force``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"result file {path} does not exist")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not a result JSON ({exc.msg}, line {exc.lineno})") from None
    mode = doc.get("mode") if isinstance(doc, dict) else None
    if mode not in FRAMES:
        raise ValueError(f"{path}: no 'mode' (eye-in-hand / eye-to-hand); is it a result "
                         "written by 'lrbo calibrate --out'?")
    name, parent, child = FRAMES[mode]
    X = doc.get(name)
    if X is None or np.asarray(X, dtype=object).size != 16 or \
            any(v is None for v in np.asarray(X, dtype=object).ravel()):
        raise ValueError(f"{path}: {name} is missing or null (the calibration found no "
                         "alignment); nothing to export")
    T = check_transform(X, f"{path}: {name}")
    q = doc.get("quality") or {}
    trusted = q.get("ok") is True
    reason = str(q.get("reason") or ("quality checks failed" if not trusted else ""))
    if not trusted and not force:
        raise ValueError(f"{path}: the result is UNTRUSTED ({reason}); exporting it would hand "
                         "the robot a transform that failed lrbo's checks; re-capture and "
                         "calibrate again, or pass --force to export it marked UNTRUSTED")
    return HandEye(mode, T, parent_frame or parent, child_frame or child, trusted, reason,
                   bool(doc.get("simulated", False)), str(path))


def hand_eye_from_result(result, *, simulated: bool = False, force: bool = False) -> HandEye:
    """:class:`HandEye` of an in-memory :class:`~lrbo_lib.CalibrationResult` (same rules as
    :func:`load_result`: an untrusted result needs ``force``)."""
    _, parent, child = FRAMES[result.mode]
    reason = str(result.quality.get("reason") or ("" if result.ok else "quality checks failed"))
    if not result.ok and not force:
        raise ValueError(f"the result is UNTRUSTED ({reason}); pass force=True to export it "
                         "marked UNTRUSTED")
    T = check_transform(result.X, result.x_name)
    return HandEye(result.mode, T, parent, child, result.ok, reason, bool(simulated), "")


def _r(v) -> str:
    return repr(float(v))


def _flags(he: HandEye, lead: str) -> str:
    out = []
    if not he.trusted:
        out.append(f"{lead} UNTRUSTED: {he.reason} (exported with --force)")
    if he.simulated:
        out.append(f"{lead} SIMULATED: computed from the simulated cell")
    return "".join(line + "\n" for line in out)


def _document(he: HandEye) -> dict:
    R = he.T[:3, :3]
    return {"format": "lrbo hand-eye transform", "transform": he.name, "mode": he.mode,
            "parent_frame": he.parent_frame, "child_frame": he.child_frame,
            "convention": CONVENTION,
            "camera_frame": "optical frame: z forward, x right, y down (OpenCV)",
            "units": {"translation": "m", "rotation_vector": "rad", "matrix": "m"},
            "matrix": [[float(v) for v in row] for row in he.T],
            "translation_m": [float(v) for v in he.T[:3, 3]],
            "quaternion_xyzw": [float(v) for v in Rotation.from_matrix(R).as_quat()],
            "rotation_vector_rad": [float(v) for v in Rotation.from_matrix(R).as_rotvec()],
            "trusted": he.trusted, "untrusted_reason": he.reason or None,
            "simulated": he.simulated, "source": he.source}


def export_text(he: HandEye, fmt: str, *, units: str = "m") -> str:
    """The text of ``he`` in format ``fmt`` (see the module docstring)."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if units not in ("m", "mm"):
        raise ValueError(f"units must be 'm' or 'mm', got {units!r}")
    if units == "mm" and fmt != "ur-pose":
        raise ValueError(f"--units mm applies to ur-pose only; {fmt} is written in metres")
    T, p, c = he.T, he.parent_frame, he.child_frame
    t = T[:3, 3]
    if fmt == "json":
        return json_dumps(_document(he)) + "\n"
    if fmt == "yaml":
        import yaml

        return (_flags(he, "#") + f"# {CONVENTION}\n"
                + yaml.safe_dump(_document(he), sort_keys=False, default_flow_style=None))
    if fmt == "opencv-yaml":
        data = ", ".join(_r(v) for v in T.ravel())
        return ("%YAML:1.0\n---\n" + _flags(he, "#")
                + f"# {he.name}: {CONVENTION}; parent {p}, child {c}; metres\n"
                + f"{he.name}: !!opencv-matrix\n   rows: 4\n   cols: 4\n   dt: d\n"
                + f"   data: [ {data} ]\n"
                + f'parent_frame: "{p}"\nchild_frame: "{c}"\nunits: "m"\n'
                + f'mode: "{he.mode}"\ntrusted: {int(he.trusted)}\nsimulated: {int(he.simulated)}\n')
    if fmt == "ros2-tf":
        qx, qy, qz, qw = Rotation.from_matrix(T[:3, :3]).as_quat()
        args = [("--x", t[0]), ("--y", t[1]), ("--z", t[2]), ("--qx", qx), ("--qy", qy),
                ("--qz", qz), ("--qw", qw)]
        flat = " ".join(f"{k} {_r(v)}" for k, v in args)
        items = ", ".join(f"'{k}', '{_r(v)}'" for k, v in args)
        return (_flags(he, "#")
                + f"# ROS 2 static transform {p} -> {c} ({he.name}, lrbo, {he.mode}).\n"
                + "# Translation in metres; quaternion order x, y, z, w (ROS order).\n"
                + f"# The same from a shell:\n#   ros2 run tf2_ros static_transform_publisher "
                  f"{flat} --frame-id {p} --child-frame-id {c}\n"
                + "from launch import LaunchDescription\nfrom launch_ros.actions import Node\n\n\n"
                + "def generate_launch_description():\n    return LaunchDescription([Node(\n"
                + "        package='tf2_ros', executable='static_transform_publisher',\n"
                + f"        name='lrbo_hand_eye',\n        arguments=[{items},\n"
                + f"                   '--frame-id', '{p}', '--child-frame-id', '{c}'])])\n")
    if fmt == "urdf":
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
        return (f"<!-- lrbo hand-eye {he.name} ({he.mode}): {p} -> {c}; xyz in metres, rpy "
                "in radians (fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)) -->\n"
                + "".join(f"<!-- {line[2:]} -->\n" for line in _flags(he, "#").splitlines())
                + f'<link name="{c}"/>\n<joint name="{c}_joint" type="fixed">\n'
                + f'  <parent link="{p}"/>\n  <child link="{c}"/>\n'
                + f'  <origin xyz="{" ".join(_r(v) for v in t)}" '
                + f'rpy="{" ".join(_r(v) for v in rpy)}"/>\n</joint>\n')
    pose = np.concatenate([t * (1000.0 if units == "mm" else 1.0),
                           Rotation.from_matrix(T[:3, :3]).as_rotvec()])
    return "p[" + ", ".join(_r(v) for v in pose) + "]\n"


def _floats(pattern, text, what):
    m = re.search(pattern, text)
    if not m:
        raise ValueError(f"no {what} found")
    return [float(v) for v in re.findall(_NUM, m.group(1))]


def read_export(text: str, fmt: str, *, units: str = "m") -> np.ndarray:
    """The (4, 4) transform written by :func:`export_text` (metres)."""
    if fmt in ("json", "yaml"):
        if fmt == "json":
            doc = json.loads(text)
        else:
            import yaml

            doc = yaml.safe_load(text)
        return check_transform(doc["matrix"], "matrix")
    if fmt == "opencv-yaml":
        vals = _floats(r"data:\s*\[([^\]]*)\]", text, "opencv-matrix data")
        return check_transform(np.reshape(vals, (4, 4)), "opencv-matrix")
    if fmt == "ros2-tf":
        v = {k: float(x) for k, x in re.findall(r"--(x|y|z|qx|qy|qz|qw)\s+(" + _NUM + ")", text)}
        quat = [v["qx"], v["qy"], v["qz"], v["qw"]]
        return make_transform(Rotation.from_quat(quat).as_matrix(), [v["x"], v["y"], v["z"]])
    if fmt == "urdf":
        xyz = _floats(r'xyz="([^"]*)"', text, "origin xyz")
        rpy = _floats(r'rpy="([^"]*)"', text, "origin rpy")
        return make_transform(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)
    if fmt == "ur-pose":
        pose = np.array(_floats(r"p\[([^\]]*)\]", text, "p[...] pose"))
        if units == "mm":
            pose[:3] /= 1000.0
        return transform_from_ur_pose(pose)
    raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
