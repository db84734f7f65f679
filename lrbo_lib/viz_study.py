"""Figures and 3D views of the robustness study (SIMULATED); they are built and returned,
never shown. matplotlib figures use ``matplotlib.figure.Figure`` (no pyplot state); 3D views
are ``pyvista.Plotter`` s that follow :func:`lrbo_lib.viz.set_backend`.

* :func:`configuration_figure`: the paper's Fig. (a): each axis of X against the
  configuration, one line per group, drawn relative to the group's true mount (the paper had
  none; the absolute values differ by the re-mounting, which would hide the spread);
* :func:`mean_sd_figure`: the paper's Fig. (b): mean +- SD per group and axis, relative to
  the truth, with SD and RV written beside each;
* :func:`frames_plotter`: the estimated camera frames against the true ones, in the flange
  frame, with the estimation error magnified so that sub-millimetre errors can be seen.
"""

from __future__ import annotations

import numpy as np

from .study_tables import AXES, axis_values

__all__ = ["configuration_figure", "mean_sd_figure", "frames_plotter"]

_GROUP_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _select(result, seed, method):
    seed = result.config.seeds[0] if seed is None else seed
    method = result.config.methods[0] if method is None else method
    return seed, method


def configuration_figure(result, *, seed=None, method=None):
    """X per configuration (x axis) for each group, the six axes in a 2 x 3 grid."""
    from matplotlib.figure import Figure

    seed, method = _select(result, seed, method)
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    n_conf = len(result.config.configurations_deg)
    for g in range(result.config.n_groups):
        vals = np.full((n_conf, 6), np.nan)
        for c in range(n_conf):
            f = result.filtered.get((seed, method, g, c))
            if f is not None and f["X"] is not None:
                vals[c] = axis_values(f["X"])
        truth = axis_values(result.truths[(seed, g)])
        col = _GROUP_COLOURS[g % len(_GROUP_COLOURS)]
        for i, ax in enumerate(axes):
            ax.plot(np.arange(1, n_conf + 1), vals[:, i] - truth[i], "o-", color=col,
                    label=f"group {g + 1} (truth {truth[i]:.2f})")
    for i, ax in enumerate(axes):
        ax.axhline(0.0, color="k", ls="--", lw=1)
        ax.set(xlabel="joint configuration", ylabel=f"estimate - truth, {AXES[i]}",
               xticks=range(1, n_conf + 1))
        ax.legend(fontsize=7)
    fig.suptitle(f"X = T_flange_cam per configuration after the filter, relative to each "
                 f"group's true mount (dashed) ({method}; SIMULATED)")
    return fig


def mean_sd_figure(result, *, seed=None, method=None):
    """Mean +- SD over the configurations per group and axis, with the truth (x) beside."""
    from matplotlib.figure import Figure

    seed, method = _select(result, seed, method)
    t = result.tables.reset_index()
    t = t[(t["seed"] == seed) & (t["method"] == method)]
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    for i, ax in enumerate(axes):
        rows = t[t["axis"] == AXES[i]]
        g = rows["group"].to_numpy()
        ax.errorbar(g, rows["mean error"], yerr=rows["SD"], fmt="o", capsize=5,
                    label="mean +- SD")
        ax.axhline(0.0, color="k", ls="--", lw=1, label="truth")
        for gg, m, sd, rv in zip(g, rows["mean error"], rows["SD"], rows["RV"]):
            ax.annotate(f"SD {sd:.3f}\nRV {rv:.3f}", (gg, m), textcoords="offset points",
                        xytext=(8, -4), fontsize=7)
        ax.set(xlabel="group", ylabel=f"estimate - truth, {AXES[i]}", xticks=list(g),
               xlim=(0.5, max(g) + 0.8))
    axes[0].legend(fontsize=8)
    fig.suptitle(f"mean +- SD over the configurations, relative to each group's true mount "
                 f"({method}; SIMULATED)")
    return fig


def _axes_polylines(T, length):
    import pyvista as pv

    o = T[:3, 3]
    return [pv.Line(o, o + length * T[:3, k]) for k in range(3)]


def frames_plotter(result, *, seed=None, method=None, magnify: float = 100.0,
                   axis_length_m: float = 0.02, window_size=(900, 650), off_screen=None):
    """The flange frame, each group's true camera frame (thick) and its estimated frames per
    configuration (thin), in the flange frame (metres). Each estimate is drawn at the truth
    moved by ``magnify`` x its error (translation and rotation), so that 0.1 mm shows as
    1 cm at the default 100x; the title says so. Actors: ``flange_*``, ``true_g<G>_*``,
    ``est_g<G>_c<C>_*``."""
    import pyvista as pv
    from scipy.spatial.transform import Rotation

    from . import viz
    from .transforms import make_transform

    seed, method = _select(result, seed, method)
    if off_screen is None:
        off_screen = viz.jupyter_backend() == "static" or pv.OFF_SCREEN
    pl = pv.Plotter(off_screen=off_screen, window_size=list(window_size))
    pl.set_background("white")
    colours = ("red", "green", "blue")
    for k, line in enumerate(_axes_polylines(np.eye(4), 2 * axis_length_m)):
        pl.add_mesh(line, color=colours[k], line_width=6, name=f"flange_{'xyz'[k]}")
    for g in range(result.config.n_groups):
        T_true = result.truths[(seed, g)]
        col = _GROUP_COLOURS[g % len(_GROUP_COLOURS)]
        for k, line in enumerate(_axes_polylines(T_true, axis_length_m)):
            pl.add_mesh(line, color=colours[k], line_width=7, name=f"true_g{g + 1}_{'xyz'[k]}")
        pl.add_mesh(pv.Sphere(0.0015, T_true[:3, 3]), color=col, name=f"true_g{g + 1}_origin")
        for c in range(len(result.config.configurations_deg)):
            f = result.filtered.get((seed, method, g, c))
            if f is None or f["X"] is None:
                continue
            X = f["X"]
            dR = Rotation.from_matrix(X[:3, :3] @ T_true[:3, :3].T).as_rotvec() * magnify
            T_show = make_transform(Rotation.from_rotvec(dR).as_matrix() @ T_true[:3, :3],
                                    T_true[:3, 3] + magnify * (X[:3, 3] - T_true[:3, 3]))
            for k, line in enumerate(_axes_polylines(T_show, 0.7 * axis_length_m)):
                pl.add_mesh(line, color=col, line_width=2,
                            name=f"est_g{g + 1}_c{c + 1}_{'xyz'[k]}")
    pl.add_text(f"flange frame; true camera frames (thick, RGB) and estimates per "
                f"configuration (thin, group colour),\nerrors magnified {magnify:g}x "
                f"({method}; SIMULATED)", position="upper_left", font_size=10, color="black",
                name="title")
    pl.add_legend([[f"group {g + 1}", _GROUP_COLOURS[g % len(_GROUP_COLOURS)]]
                   for g in range(result.config.n_groups)], bcolor="white", face="circle",
                  size=(0.18, 0.18), name="legend")
    pl.camera_position = "iso"
    pl.reset_camera()
    return pl
