"""ipywidgets control panel for the calibration notebook (an adapter, like :mod:`viz`).

:class:`CalibrationPanel` holds a set of captures and re-runs the single-shot
calibration whenever a control changes, updating its 3D view and its result table in
place. Controls:

- ``capture``: which capture to calibrate;
- ``method``: registration method (:data:`lrbo_lib.config.METHODS`);
- ``detector``: base detector (:data:`lrbo_lib.config.DETECTORS`);
- ``noise``: depth-noise factor for *simulated* captures (re-simulates the same seed
  with :meth:`NoiseModel.scaled`; disabled for recorded captures);
- ``icp_coarse_mm`` / ``icp_fine_mm``: correspondence distances (Tukey widths) of the
  two final ICP stages, millimetres;
- ``layers``: which layers the 3D view draws (scan, ROI, model, frames); changing it
  redraws the view without re-running the calibration.

The panel displays itself (``panel`` as the last line of a cell); it never prints.
The 3D view follows :func:`lrbo_lib.viz.set_backend`: interactive trame in JupyterLab,
a static image when headless.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CalibrationPanel", "LAYER_NAMES"]

#: Layers of the panel's 3D view (actor names in :func:`lrbo_lib.viz.scene_plotter`;
#: "frames" covers every ``frame_*`` actor).
LAYER_NAMES = ("scan", "roi", "model", "frames")


def _result_table(result, capture):
    import pandas as pd

    sim = " (simulated)" if capture.meta.get("simulated") else ""
    rows = {"X": result.x_name, "ok": result.ok, "reason": result.quality.get("reason", ""),
            "method": result.quality.get("method", ""),
            "detector": result.quality.get("detector", ""),
            "n_roi_points": result.quality.get("n_roi_points", 0),
            "fitness": result.quality.get("fitness", np.nan),
            "overlap": result.quality.get("overlap", np.nan),
            "inlier_rmse_mm": result.quality.get("inlier_rmse_mm", np.nan),
            "total_time_s": round(result.timing_s.get("total", np.nan), 3)}
    if result.error:
        rows["rotation_error_deg" + sim] = round(result.error["rotation_deg"], 4)
        rows["translation_error_mm" + sim] = round(result.error["translation_mm"], 3)
    return pd.Series(rows, name="calibration result" + sim).to_frame()


class CalibrationPanel:
    """Controls + 3D view + result table around :func:`lrbo_lib.calibrate_capture`.

    Parameters
    ----------
    captures : dict of str -> Capture, optional
        Recorded captures by display name (e.g. from :func:`lrbo_lib.load_capture`).
    simulated : iterable of (mode, seed), optional
        Simulated captures (``"eye-to-hand"``/``"eye-in-hand"``, int seed) created on
        demand by :func:`lrbo_lib.simulate_capture`; only these react to ``noise``.
        Default: two of each mode when ``captures`` is not given.
    robot : str
        Robot of the simulated captures.
    noise_levels : sequence of float
        Choices of the noise factor (1.0 = the documented L215u-like model).
    """

    def __init__(self, captures=None, simulated=None, *, robot: str = "ur5e",
                 noise_levels=(0.5, 1.0, 1.5, 2.0)):
        import ipywidgets as W

        from .config import DETECTORS, METHODS

        if simulated is None and not captures:
            simulated = [("eye-to-hand", 1), ("eye-to-hand", 3), ("eye-in-hand", 0),
                         ("eye-in-hand", 2)]
        self._sources = {}
        for name, cap in (captures or {}).items():
            self._sources[str(name)] = ("recorded", cap)
        for mode, seed in simulated or ():
            self._sources[f"simulated {mode} seed {int(seed)}"] = ("simulated", (mode, int(seed)))
        if not self._sources:
            raise ValueError("CalibrationPanel needs at least one capture")
        if 1.0 not in noise_levels:
            raise ValueError("noise_levels must include 1.0 (the documented noise model)")
        self.robot = robot
        self._cache = {}
        self.capture = None
        self.result = None
        self.runs = 0
        self.visible = {}
        style = {"description_width": "120px"}
        self.controls = {
            "capture": W.Dropdown(options=list(self._sources), description="capture",
                                  style=style, layout=W.Layout(width="420px")),
            "method": W.Dropdown(options=list(METHODS), description="method", style=style),
            "detector": W.Dropdown(options=list(DETECTORS), description="detector",
                                   style=style),
            "noise": W.SelectionSlider(options=[float(v) for v in noise_levels], value=1.0,
                                       description="noise factor", style=style,
                                       continuous_update=False),
            "icp_coarse_mm": W.FloatSlider(value=6.0, min=2.0, max=20.0, step=0.5,
                                           description="ICP coarse (mm)", style=style,
                                           continuous_update=False),
            "icp_fine_mm": W.FloatSlider(value=3.0, min=1.0, max=10.0, step=0.5,
                                         description="ICP fine (mm)", style=style,
                                         continuous_update=False),
        }
        self.layers = W.SelectMultiple(options=list(LAYER_NAMES), value=list(LAYER_NAMES),
                                       description="3D layers", style=style, rows=4)
        self.layers.observe(lambda change: self.redraw(), names="value")
        self.status = W.HTML()
        self.table = W.HTML()
        self.view = W.Output(layout=W.Layout(min_height="300px"))
        for c in self.controls.values():
            c.observe(self._on_change, names="value")
        left = W.VBox(list(self.controls.values()) + [self.layers, self.status])
        self.widget = W.VBox([W.HBox([left, self.table]), self.view])
        self.widget.add_class("lrbo-calibration-panel")
        self.run()

    # -- state -------------------------------------------------------------------------
    def config(self):
        """The :class:`CalibrationConfig` the controls describe."""
        from .config import CalibrationConfig

        c = self.controls
        coarse, fine = c["icp_coarse_mm"].value / 1000.0, c["icp_fine_mm"].value / 1000.0
        return CalibrationConfig().replace(
            method=c["method"].value, detector=c["detector"].value,
            icp_final=((max(coarse, fine), 30), (min(coarse, fine), 30)))

    def current_capture(self):
        """The capture selected now (simulated ones at the chosen noise factor)."""
        from .sim.cell import NoiseModel, simulate_capture

        kind, src = self._sources[self.controls["capture"].value]
        self.controls["noise"].disabled = kind != "simulated"
        if kind == "recorded":
            return src
        key = (src, self.controls["noise"].value)
        if key not in self._cache:
            mode, seed = src
            self._cache[key] = simulate_capture(
                self.robot, mode, seed, noise=NoiseModel().scaled(key[1])).capture
        return self._cache[key]

    # -- actions -----------------------------------------------------------------------
    def run(self):
        """Re-run calibration with the current controls and refresh the view and table."""
        from .calibration import calibrate_capture

        self.status.value = "<i>running ...</i>"
        self.capture = self.current_capture()
        self.result = calibrate_capture(self.capture, self.config())
        self.runs += 1
        self.table.value = _result_table(self.result, self.capture).to_html(
            classes="lrbo-result-table")
        verdict = "trusted" if self.result.ok else "NOT trusted"
        self.status.value = (f"run {self.runs}: {self.result.x_name} {verdict}, "
                             f"{self.result.timing_s.get('total', float('nan')):.2f} s")
        self.redraw()
        return self.result

    def redraw(self):
        """Rebuild the 3D view of the last result with the selected layers."""
        from IPython.display import display

        from . import viz

        plotter = viz.result_plotter(self.capture, self.result, window_size=(800, 520))
        shown = set(self.layers.value)
        for name, actor in plotter.actors.items():
            layer = "frames" if name.startswith("frame_") else name
            if layer in LAYER_NAMES:
                actor.SetVisibility(layer in shown)
        #: actor name -> visible, as last drawn (the plotter closes once shown headless)
        self.visible = {n: bool(a.GetVisibility()) for n, a in plotter.actors.items()}
        self.view.clear_output(wait=True)
        with self.view:
            display(plotter.show(return_viewer=True))

    def _on_change(self, change):
        self.run()

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)
