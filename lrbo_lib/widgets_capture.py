"""ipywidgets panel for the guided capture notebook (an adapter, like :mod:`lrbo_lib.widgets`).

:class:`CapturePanel` drives any :class:`~lrbo_lib.hardware.Robot` and
:class:`~lrbo_lib.cameras.Camera` (the simulated cell in CI, a UR over RTDE and a real
camera on a cell) and writes a crash-safe :class:`~lrbo_lib.session.CaptureSession`:

- live joints (``refresh``), the robot and camera in use, the session folder;
- calibration configurations: ``suggest`` the paper's kind (checked against the camera's
  view when its pose is known), ``teach`` the current pose, pick one in the list;
- **move** to the selected configuration: only with the confirmation box ticked (it
  unticks itself after every move), at the speed slider's value within the robot's
  :class:`~lrbo_lib.hardware.MotionLimits`;
- **capture** N clouds at the current pose (fused, with a progress bar) into the session,
  then a 3D preview (:func:`lrbo_lib.viz.scene_plotter`); **run all** moves to and
  captures every configuration in turn.

Every button has a method with the same effect, so a notebook can run headless. Errors
(robot faults, refused moves, camera errors) are shown in the panel's message line and
kept in ``panel.last_error``; nothing already captured is lost.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["CapturePanel"]


class CapturePanel:
    """Capture session controls around a robot and a camera.

    Parameters
    ----------
    robot : Robot (SimRobot, URRobot, ...)
    camera : Camera (SimCamera, FileCamera, RealSenseCamera, CallableCamera, ...)
    folder : str or Path
        The session folder (created, or continued when it holds a session).
    mode : {"eye-to-hand", "eye-in-hand"}
    clouds_per_pose : int
        Shots fused per capture (the paper: 25).
    robot_name : str
        Robot model for the capture files (default the robot's ``robot`` attribute or ur5e).
    """

    def __init__(self, robot, camera, folder, *, mode: str = "eye-to-hand",
                 clouds_per_pose: int = 3, robot_name: str | None = None):
        import ipywidgets as W

        from .session import MANIFEST, CaptureSession

        self.robot, self.camera = robot, camera
        name = robot_name or getattr(robot, "robot", "ur5e")
        self.session = (CaptureSession.open(folder) if (Path(folder) / MANIFEST).exists() else
                        CaptureSession.create(folder, mode=mode, robot=name,
                                              clouds_per_pose=clouds_per_pose))
        self.configs: list[np.ndarray] = []
        self.written = []
        self.last_error: Exception | None = None
        limits = getattr(robot, "limits", None)
        vmax = getattr(limits, "max_speed_rad_s", 0.5)
        style = {"description_width": "110px"}
        self.controls = {
            "configs": W.Select(options=[], description="configurations", rows=6,
                                style=style, layout=W.Layout(width="520px")),
            "confirm": W.Checkbox(value=False, description="I checked that the path is clear "
                                  "(needed for every move)", indent=False),
            "speed": W.FloatSlider(value=min(0.25, vmax), min=0.05, max=vmax, step=0.05,
                                   description="speed (rad/s)", style=style),
            "clouds": W.IntSlider(value=int(clouds_per_pose), min=1, max=25,
                                  description="clouds / pose", style=style),
        }
        self.buttons = {k: W.Button(description=d, layout=W.Layout(width="150px"))
                        for k, d in (("refresh", "refresh joints"), ("suggest", "suggest (paper)"),
                                     ("teach", "teach current pose"), ("move", "move to selected"),
                                     ("capture", "capture here"), ("run", "move + capture all"))}
        self.buttons["move"].button_style = "warning"
        self.buttons["run"].button_style = "warning"
        for k, b in self.buttons.items():
            b.on_click(lambda _b, k=k: self.press(k))
        self.joints_html = W.HTML()
        self.message = W.HTML()
        self.progress = W.IntProgress(value=0, min=0, max=1, description="clouds")
        self.saved = W.HTML()
        self.preview = W.Output(layout=W.Layout(min_height="300px"))
        head = W.HTML(f"<b>robot</b> {type(robot).__name__} &nbsp; <b>camera</b> "
                      f"{type(camera).__name__} &nbsp; <b>session</b> {self.session.folder} "
                      f"({self.session.mode})")
        row1 = W.HBox([self.buttons[k] for k in ("refresh", "suggest", "teach")])
        row2 = W.HBox([self.buttons[k] for k in ("move", "capture", "run")])
        self.widget = W.VBox([head, self.joints_html, self.controls["configs"], row1,
                              self.controls["speed"], self.controls["confirm"], row2,
                              self.controls["clouds"], self.progress, self.message,
                              self.saved, self.preview])
        self.widget.add_class("lrbo-capture-panel")
        self.refresh()

    # -- helpers ----------------------------------------------------------------------
    def _camera_pose(self):
        pose = getattr(self.camera, "pose", None)
        return pose() if callable(pose) else None

    def _label(self, i, q) -> str:
        from .session import view_check

        text = f"{i}: [" + ", ".join(f"{np.degrees(v):.1f}" for v in q) + "] deg"
        T = self._camera_pose()
        if T is not None and self.session.mode == "eye-to-hand":
            v = view_check(self.session.doc["robot"], q, T)
            text += f"  | base {v['base_range_m']:.2f} m, " + ("in view" if v["ok"]
                                                               else "NOT in view")
        return text

    def _update_list(self):
        self.controls["configs"].options = [(self._label(i, q), i)
                                            for i, q in enumerate(self.configs)]
        if self.configs:
            self.controls["configs"].value = len(self.configs) - 1 \
                if self.controls["configs"].value is None else self.controls["configs"].value

    def _say(self, text, error=False):
        colour = "#b00" if error else "#060"
        self.message.value = f"<span style='color:{colour}'>{text}</span>"

    def press(self, key: str):
        """What clicking button ``key`` does (refresh, suggest, teach, move, capture, run):
        the action, with any error shown in the message line and kept in ``last_error``."""
        self.last_error = None
        try:
            {"refresh": self.refresh, "suggest": self.suggest, "teach": self.teach,
             "move": self.move_selected, "capture": self.capture, "run": self.run_all}[key]()
        except Exception as exc:  # noqa: BLE001 - a button shows the error, never a traceback
            self.last_error = exc
            self._say(f"{type(exc).__name__}: {exc}", error=True)
            return None

    # -- actions (each button calls one) ------------------------------------------------
    def refresh(self) -> np.ndarray:
        """Read and show the robot's joints now."""
        q = self.robot.joints()
        cells = "".join(f"<td>J{i + 1} {np.degrees(v):8.2f}&deg;</td>" for i, v in enumerate(q))
        self.joints_html.value = f"<table class='lrbo-joints'><tr>{cells}</tr></table>"
        return q

    def suggest(self, n: int = 6) -> list[np.ndarray]:
        """Add the paper's kind of configurations (see :func:`suggest_configurations`)."""
        from .session import suggest_configurations

        kw = ({"T_base_cam": self._camera_pose()} if self.session.mode == "eye-to-hand"
              else {"T_flange_cam": getattr(self.camera, "T_flange_cam", None)})
        qs = suggest_configurations(self.session.mode, n, robot=self.session.doc["robot"], **kw)
        if not qs:
            raise ValueError("no suggested configuration passes the view check; teach poses "
                             "by hand (move the robot on the pendant, then 'teach')")
        self.configs.extend(qs)
        self._update_list()
        self._say(f"{len(qs)} configuration(s) suggested; check each before moving")
        return qs

    def teach(self) -> np.ndarray:
        """Add the robot's current joints as a configuration."""
        q = self.refresh()
        self.configs.append(q)
        self._update_list()
        self._say(f"configuration {len(self.configs) - 1} taught")
        return q

    def move_selected(self) -> np.ndarray:
        """Move to the selected configuration; needs the confirmation box ticked."""
        i = self.controls["configs"].value
        if i is None:
            raise ValueError("select a configuration first (suggest or teach one)")
        confirmed = bool(self.controls["confirm"].value)
        self.controls["confirm"].value = False  # one confirmation, one move
        q = self.robot.move_joints(self.configs[i], self.controls["speed"].value,
                                   2 * self.controls["speed"].value, confirm=confirmed)
        self.refresh()
        self._say(f"at configuration {i}")
        return q

    def capture(self):
        """Capture ``clouds`` shots at the current pose, fused, into the session."""
        n = int(self.controls["clouds"].value)
        self.progress.max, self.progress.value = n, 0

        def step(i, total):
            self.progress.value = i

        folder = self.session.capture_here(self.robot, self.camera, n_clouds=n, progress=step)
        self.written.append(folder)
        self.saved.value = "<b>saved</b> " + ", ".join(p.name for p in self.written)
        self._say(f"{folder.name} written ({n} cloud(s) fused)")
        self.show_preview(folder)
        return folder

    def run_all(self, start: int = 0) -> list:
        """Move to every configuration from ``start`` on and capture it (the box must be
        ticked once for the whole run)."""
        if not self.configs[start:]:
            raise ValueError("no configurations: suggest or teach some first")
        confirmed = bool(self.controls["confirm"].value)
        self.controls["confirm"].value = False
        out = []
        for i, q in list(enumerate(self.configs))[start:]:
            self.robot.move_joints(q, self.controls["speed"].value,
                                   2 * self.controls["speed"].value, confirm=confirmed)
            self.controls["configs"].value = i
            out.append(self.capture())
        self.refresh()
        return out

    def show_preview(self, folder=None):
        """3D view of a capture folder (default the last one) in the panel."""
        from IPython.display import display

        from . import viz
        from .capture import load_capture

        folder = folder or (self.written[-1] if self.written else None)
        if folder is None:
            return None
        cap = load_capture(folder)
        sim = " (simulated)" if cap.meta.get("simulated") else ""
        pl = viz.scene_plotter(cap.points_cam, title=f"{folder.name}: {len(cap.points_cam)} "
                               f"points{sim}", window_size=(760, 480))
        self.preview.clear_output(wait=True)
        with self.preview:
            display(pl.show(return_viewer=True))
        return cap

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)
