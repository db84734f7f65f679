"""ipywidgets panel for the robustness notebook (an adapter, like :mod:`lrbo_lib.widgets`).

:class:`StudyPanel` runs the paper's protocol (:func:`lrbo_lib.study_tables.run_study`) at
a small size in this process and shows the RV / SD table beside the paper's numbers, the
fused estimate, and a 3D view of the estimated camera frames against the true ones
(:func:`lrbo_lib.viz_study.frames_plotter`). Controls:

- ``configurations``: which of the paper's six joint configurations to use;
- ``clouds``: clouds per configuration (independent noise draws at one pose);
- ``noise``: the random depth-noise factor (1.0 = the documented L215u-like model);
- ``mount_mm`` / ``mount_deg``: the 1-sigma of the camera re-mounting between groups;
- ``groups``: how many mountings.

A study takes seconds per cloud, so changing a control does not re-run it: the ``run``
button (or :meth:`StudyPanel.run` from code) does. Everything is **simulated**.
"""

from __future__ import annotations

__all__ = ["StudyPanel"]


class StudyPanel:
    """Controls + result tables + 3D frames view around the robustness protocol.

    Parameters
    ----------
    configurations : indices (0-5) of :data:`lrbo_lib.study.PAPER_CONFIGURATIONS_DEG`
        selected at start
    clouds, groups : int, start values
    seed : the study seed
    """

    def __init__(self, configurations=(0, 1), *, clouds: int = 3, groups: int = 2,
                 seed: int = 0):
        import ipywidgets as W

        from .study import PAPER_CONFIGURATIONS_DEG

        style = {"description_width": "150px"}
        opts = [(f"{i + 1}: " + ", ".join(f"{v:g}" for v in q), i)
                for i, q in enumerate(PAPER_CONFIGURATIONS_DEG)]
        self.seed = int(seed)
        self.result = None
        self.runs = 0
        self.controls = {
            "configurations": W.SelectMultiple(options=opts, value=tuple(configurations),
                                               description="configurations (deg)", rows=6,
                                               style=style, layout=W.Layout(width="520px")),
            "clouds": W.IntSlider(value=clouds, min=1, max=25, description="clouds / config",
                                  style=style),
            "groups": W.IntSlider(value=groups, min=1, max=3, description="groups (mounts)",
                                  style=style),
            "noise": W.FloatSlider(value=1.0, min=0.25, max=3.0, step=0.25,
                                   description="noise factor", style=style),
            "mount_mm": W.FloatSlider(value=2.0, min=0.0, max=10.0, step=0.5,
                                      description="re-mount 1-sigma (mm)", style=style),
            "mount_deg": W.FloatSlider(value=0.5, min=0.0, max=3.0, step=0.1,
                                       description="re-mount 1-sigma (deg)", style=style),
        }
        self.button = W.Button(description="run the protocol", button_style="primary")
        self.button.on_click(lambda _: self.run())
        self.status = W.HTML("<i>not run yet</i>")
        self.table = W.HTML()
        self.view = W.Output(layout=W.Layout(min_height="300px"))
        left = W.VBox(list(self.controls.values()) + [self.button, self.status])
        self.widget = W.VBox([W.HBox([left, self.table]), self.view])
        self.widget.add_class("lrbo-study-panel")

    def config(self):
        """The :class:`lrbo_lib.study.StudyConfig` the controls describe."""
        from .study import PAPER_CONFIGURATIONS_DEG, StudyConfig

        c = self.controls
        chosen = sorted(c["configurations"].value) or [0]
        return StudyConfig(configurations_deg=tuple(PAPER_CONFIGURATIONS_DEG[i] for i in chosen),
                           n_groups=c["groups"].value, n_clouds=c["clouds"].value,
                           noise_scale=c["noise"].value, mount_sigma_mm=c["mount_mm"].value,
                           mount_sigma_deg=c["mount_deg"].value, seeds=(self.seed,))

    def run(self):
        """Run the protocol with the current controls; refresh the tables and the view."""
        from .study_tables import run_study

        cfg = self.config()
        self.status.value = f"<i>running {cfg.n_tasks} clouds ...</i>"
        self.result = run_study(cfg)
        self.runs += 1
        n_ok = sum(r["ok"] for r in self.result.records)
        self.status.value = (f"run {self.runs}: {n_ok}/{len(self.result.records)} clouds "
                             "trusted (simulated)")
        comp = self.result.comparison().round(4).to_html(classes="lrbo-study-table")
        fused = self.result.fused.round(4).to_html(classes="lrbo-study-table")
        self.table.value = ("<b>averages (simulated) vs the paper</b>" + comp
                            + "<b>fused estimate per group (simulated)</b>" + fused)
        self.redraw()
        return self.result

    def redraw(self):
        """Rebuild the 3D frames view of the last result."""
        from IPython.display import display

        from .viz_study import frames_plotter

        if self.result is None:
            return
        plotter = frames_plotter(self.result, window_size=(800, 520))
        self.view.clear_output(wait=True)
        with self.view:
            display(plotter.show(return_viewer=True))

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget)
