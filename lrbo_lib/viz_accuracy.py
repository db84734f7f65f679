"""PyVista views for the reconstruction-accuracy notebooks: uncalibrated against calibrated
fusions of the scans of one object (the paper's plane and hemisphere figures). Builds and
returns a ``pv.Plotter``; never shows it (see :mod:`lrbo_lib.viz` for the backend rule)."""

from __future__ import annotations

import numpy as np
import pyvista as pv

from . import viz

__all__ = ["fusion_plotter", "UNCALIBRATED_COLOUR", "CALIBRATED_COLOUR"]

#: the workbench's model (orange) and ROI (green) colours, so that views read alike
UNCALIBRATED_COLOUR, CALIBRATED_COLOUR = viz.LAYERS["model"][0], viz.LAYERS["roi"][0]


def fusion_plotter(uncalibrated_base, calibrated_base, *, titles=None, window_size=(1100, 460),
                   off_screen=None) -> pv.Plotter:
    """Two views side by side: the clouds fused without and with the calibration.

    Parameters
    ----------
    uncalibrated_base, calibrated_base : list of (N_i, 3) float64, metres, base frame
        One cloud per view; "uncalibrated" is usually each cloud placed with the flange
        pose alone (X = identity), which cannot fuse.
    titles : (str, str), optional
    """
    for name, clouds in (("uncalibrated_base", uncalibrated_base),
                         ("calibrated_base", calibrated_base)):
        if len(clouds) == 0:
            raise ValueError(f"{name} needs at least one cloud")
    if off_screen is None:
        off_screen = bool(pv.OFF_SCREEN)
    titles = titles or ("uncalibrated (flange pose only)", "calibrated (with X)")
    pl = pv.Plotter(shape=(1, 2), off_screen=off_screen, window_size=list(window_size),
                    notebook=(not off_screen and viz.jupyter_backend() == "client") or None)
    for k, (clouds, colour, title) in enumerate(((uncalibrated_base, UNCALIBRATED_COLOUR,
                                                  titles[0]),
                                                 (calibrated_base, CALIBRATED_COLOUR,
                                                  titles[1]))):
        pl.subplot(0, k)
        pl.set_background("white")
        P = np.vstack([np.asarray(c, dtype=np.float64) for c in clouds])
        pl.add_points(P, color=colour, point_size=2, name=f"fusion_{k}")
        pl.add_text(title, font_size=10, color="black", name=f"title_{k}")
        pl.view_isometric()
        pl.reset_camera()
    return pl
