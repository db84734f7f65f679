"""PyVista and matplotlib adapters for notebooks: build figures, never show or print them.

Functions return a ``pv.Plotter`` (call ``.show()`` in the notebook) or a matplotlib
``Figure``. All 3D layers are drawn in the **camera frame** (metres).

Backend rule (one switch, :func:`jupyter_backend`)
--------------------------------------------------
``"static"`` (PNG images, ``pv.OFF_SCREEN = True``) when any of these holds, else
``"client"`` (interactive trame/vtk.js rendered in the browser):

1. ``LRBO_VIZ_STATIC`` or ``PYVISTA_OFF_SCREEN`` is set to a true value (``1``, ``true``);
2. the code runs under pytest (``PYTEST_CURRENT_TEST`` is set; nbmake kernels inherit it)
   or ``CI`` is true;
3. there is no live Jupyter kernel (plain Python, scripts, IPython terminal).

Other headless runners (``jupyter nbconvert --execute``, papermill) should set
``LRBO_VIZ_STATIC=1``. :func:`set_backend` applies the rule (or an explicit mode).
"""

from __future__ import annotations

import os

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import numpy as np  # noqa: E402
import pyvista as pv  # noqa: E402

__all__ = ["jupyter_backend", "set_backend", "scene_plotter", "result_plotter",
           "registration_plotter", "registration_error_figure",
           "add_layer_toggles", "depth_image_figure", "screenshot", "LAYERS",
           "detection_plotter", "iou_figure", "detection_summary_figure"]

#: Layer name -> (colour, default legend text). Actor names are these keys.
LAYERS = {"scan": ("darkgray", "scan"), "roi": ("limegreen", "ROI (base)"),
          "model": ("darkorange", "model (aligned)")}
_FRAME_NAMES = ("cam", "base", "flange")
_AXIS_COLOURS = ("red", "green", "blue")  # x, y, z
_TRUE = {"1", "true", "yes", "on"}
_backend: str | None = None


def _env_true(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in _TRUE


def _in_jupyter_kernel() -> bool:
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


def jupyter_backend() -> str:
    """The backend the rule in the module docstring picks: ``"static"`` or ``"client"``."""
    headless = (_env_true("LRBO_VIZ_STATIC") or _env_true("PYVISTA_OFF_SCREEN")
                or "PYTEST_CURRENT_TEST" in os.environ or _env_true("CI"))
    return "static" if headless or not _in_jupyter_kernel() else "client"


def set_backend(mode: str | None = None) -> str:
    """Apply a pyvista Jupyter backend and return its name.

    Parameters
    ----------
    mode : {"static", "client"}, optional
        None applies :func:`jupyter_backend`. ``"static"`` also sets ``pv.OFF_SCREEN``;
        ``"client"`` imports ``trame_pyvista`` first, as pyvista 0.49 requires.
    """
    global _backend
    mode = jupyter_backend() if mode is None else mode
    if mode not in ("static", "client"):
        raise ValueError(f"mode must be 'static' or 'client', got {mode!r}")
    if mode == "client":
        import trame_pyvista  # noqa: F401  (registers the client backend)
    pv.OFF_SCREEN = mode == "static"
    pv.set_jupyter_backend(mode)
    _backend = mode
    return mode


def _axes_lines(T: np.ndarray, length: float) -> list[pv.PolyData]:
    o = T[:3, 3]
    return [pv.Line(o, o + length * T[:3, k]) for k in range(3)]


def _set_view(pl, P, roi_index, frames):
    """Oblique view of the ROI and the frames, with the base z axis (if known) up."""
    focus = P[np.asarray(roi_index, dtype=np.int64)] if roi_index is not None else P
    pts = np.vstack([np.percentile(focus, [2, 98], axis=0)] + [T[:3, 3] for T in frames.values()])
    centre = pts.mean(axis=0)
    up = frames["base"][:3, 2] if "base" in frames else np.array([0.0, -1.0, 0.0])
    d = centre - centre @ up * up  # optical-axis-ish direction, horizontal
    side = np.cross(up, d)
    view = d * np.cos(0.8) + side * np.sin(0.8) - 0.5 * np.linalg.norm(d) * up
    pl.camera.focal_point = centre
    pl.camera.position = centre - view
    pl.camera.up = up
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pl.reset_camera(bounds=np.column_stack([lo, hi]).ravel())


def scene_plotter(points_cam, *, roi_index=None, T_cam_base=None, model_points_base=None,
                  T_cam_flange=None, labels=None, title=None, window_size=(900, 650),
                  axis_length_m=0.15, off_screen=None) -> pv.Plotter:
    """A plotter with the scan, ROI, aligned reference model and frames, in the camera frame.

    Parameters
    ----------
    points_cam : (N, 3) float64, metres, camera frame
        The scan, drawn grey (layer ``"scan"``).
    roi_index : (K,) int, optional
        Indices into ``points_cam`` of the detected base; drawn green (``"roi"``).
    T_cam_base : (4, 4) float64, optional
        Maps base-frame points into the camera frame (registration result). Places
        ``model_points_base`` (``"model"``, orange) and the ``base`` axes.
    model_points_base : (M, 3) float64, metres, base frame, optional
    T_cam_flange : (4, 4) float64, optional
        Flange pose in the camera frame; draws the ``flange`` axes.
    labels : dict of str, optional
        Legend or frame text per layer/frame name, overriding the defaults
        (e.g. ``{"model": "UR5e base model (simulated)"}``).
    title : str, optional
        Text in the upper left corner (actor ``"title"``).
    axis_length_m : float
        Length of the x (red), y (green), z (blue) frame axes, metres.
    off_screen : bool, optional
        None follows the backend (:func:`set_backend` is applied if not yet called).

    Returns
    -------
    pyvista.Plotter
        Actors are named ``scan``, ``roi``, ``model``, ``frame_<frame>_<x|y|z>``,
        ``frame_labels-points``/``-labels`` (off screen; 3D text ``frame_label_<frame>`` in
        interactive views, where vtk.js draws no 2D labels), ``title`` and ``legend``, so that layers can
        be toggled (``plotter.actors["roi"].SetVisibility(False)``).
    """
    if off_screen is None:
        off_screen = (_backend or set_backend()) == "static"
    text = {k: v[1] for k, v in LAYERS.items()} | {f: f for f in _FRAME_NAMES}
    text |= dict(labels or {})
    P = np.asarray(points_cam, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_cam must have shape (N, 3), got {P.shape}")
    # notebook=True pins pyvista's Jupyter path: its own kernel detection can fail when
    # a widget callback (not a cell) builds the view
    pl = pv.Plotter(off_screen=off_screen, window_size=list(window_size),
                    notebook=(not off_screen and _in_jupyter_kernel()) or None)
    pl.set_background("white")
    pl.add_points(P, color=LAYERS["scan"][0], point_size=2, name="scan", label=text["scan"])
    if roi_index is not None:
        pl.add_points(P[np.asarray(roi_index, dtype=np.int64)], color=LAYERS["roi"][0],
                      point_size=3, name="roi", label=text["roi"])
    frames = {"cam": np.eye(4)}
    if T_cam_base is not None and np.all(np.isfinite(T_cam_base)):
        T_cam_base = np.asarray(T_cam_base, dtype=np.float64)
        frames["base"] = T_cam_base
        if model_points_base is not None:
            M = np.asarray(model_points_base, dtype=np.float64)
            pl.add_points(M @ T_cam_base[:3, :3].T + T_cam_base[:3, 3],
                          color=LAYERS["model"][0], point_size=3,
                          name="model", label=text["model"])
    if T_cam_flange is not None and np.all(np.isfinite(T_cam_flange)):
        frames["flange"] = np.asarray(T_cam_flange, dtype=np.float64)
    for name, T in frames.items():
        for k, line in enumerate(_axes_lines(T, axis_length_m)):
            pl.add_mesh(line, color=_AXIS_COLOURS[k], line_width=5,
                        name=f"frame_{name}_{'xyz'[k]}")
    if off_screen:
        pl.add_point_labels(np.array([T[:3, 3] for T in frames.values()]),
                            [text[n] for n in frames], name="frame_labels", font_size=14,
                            point_size=8, point_color="black", shape_opacity=0.3,
                            always_visible=True)
    if title:
        pl.add_text(title, position="upper_left", font_size=11, color="black", name="title")
    # square box: pyvista 0.49 places "upper right" legends by their height (size[1])
    pl.add_legend(bcolor="white", face="circle", size=(0.22, 0.22), name="legend")
    _set_view(pl, P, roi_index, frames)
    if not off_screen:
        # vtk.js (the interactive browser view) draws no 2D label actors: use 3D text
        # meshes facing the initial view instead
        toward = np.asarray(pl.camera.position) - np.asarray(pl.camera.focal_point)
        toward /= np.linalg.norm(toward)
        up = np.asarray(pl.camera.up, dtype=np.float64)
        up = up - (up @ toward) * toward
        up /= np.linalg.norm(up)
        R = np.column_stack([np.cross(up, toward), up, toward])  # text x, y, normal
        for name, T in frames.items():
            txt = pv.Text3D(text[name], depth=0.0)
            pts = np.asarray(txt.points, dtype=np.float64)
            pts = (pts - pts.min(0)) * (0.3 * axis_length_m / max(np.ptp(pts[:, 1]), 1e-9))
            txt.points = pts @ R.T + T[:3, 3] + 0.1 * axis_length_m * (R[:, 0] + R[:, 1])
            pl.add_mesh(txt, color="black", name=f"frame_label_{name}")
    return pl


def result_plotter(capture, result, **kwargs) -> pv.Plotter:
    """:func:`scene_plotter` for a :class:`~lrbo_lib.Capture` and its calibration result.

    The reference model is posed at the capture's joints
    (:func:`lrbo_lib.robots.reference_cloud`) and placed with ``result.T_cam_base``;
    the flange frame is ``T_cam_base @ T_base_flange``. A failed result (NaN
    transforms) shows the scan and ROI only. ``kwargs`` go to :func:`scene_plotter`.
    """
    from .robots import reference_cloud

    T_cam_base = np.asarray(result.T_cam_base, dtype=np.float64)
    ok = bool(np.all(np.isfinite(T_cam_base)))
    model_base, _ = reference_cloud(capture.robot, capture.joints_rad) if ok else (None, None)
    sim = "simulated " if capture.meta.get("simulated") else ""
    status = "ok" if result.ok else f"NOT TRUSTED: {result.quality.get('reason', '')}"
    kwargs.setdefault("title", f"{sim}{capture.robot} {capture.mode} capture, calibration {status}")
    return scene_plotter(capture.points_cam, roi_index=result.roi_index,
                         T_cam_base=T_cam_base if ok else None, model_points_base=model_base,
                         T_cam_flange=T_cam_base @ capture.T_base_flange() if ok else None,
                         **kwargs)


def registration_plotter(pairs, *, ncols: int = 3, window_size=(1200, 420),
                         off_screen=None) -> pv.Plotter:
    """Side-by-side views of registration results, each in the reference (base) frame.

    Parameters
    ----------
    pairs : list of (title, source_points (N, 3), reference_points (M, 3), T_src_base (4, 4))
        The source is mapped into the base frame by inv(T_src_base) and drawn in the
        workbench's ROI colour (green) over the reference model (orange), the colours of
        :func:`scene_plotter`. A NaN transform (failed method) shows the reference only.
    """
    if off_screen is None:
        off_screen = (_backend or set_backend()) == "static"
    n = len(pairs)
    if n == 0:
        raise ValueError("registration_plotter needs at least one pair")
    cols = min(ncols, n)
    rows = int(np.ceil(n / cols))
    pl = pv.Plotter(shape=(rows, cols), off_screen=off_screen,
                    window_size=[window_size[0], window_size[1] * rows],
                    notebook=(not off_screen and _in_jupyter_kernel()) or None)
    for k, (title, src, ref, T) in enumerate(pairs):
        pl.subplot(k // cols, k % cols)
        pl.set_background("white")
        pl.add_points(np.asarray(ref, dtype=np.float64), color=LAYERS["model"][0], point_size=2,
                      name=f"model_{k}")
        T = np.asarray(T, dtype=np.float64)
        if np.all(np.isfinite(T)):
            Ti = np.linalg.inv(T)
            S = np.asarray(src, dtype=np.float64) @ Ti[:3, :3].T + Ti[:3, 3]
            pl.add_points(S, color=LAYERS["roi"][0], point_size=3, name=f"source_{k}")
        pl.add_text(title, font_size=9, color="black", name=f"title_{k}")
        pl.view_isometric()
    return pl


def registration_error_figure(rows, *, title="registration errors (simulated test pairs)"):
    """Error bars (mean ± SD) of RRE, RTE and OR per method, like the paper's comparison.

    ``rows``: the DataFrame of :func:`lrbo_lib.evaluation.evaluate_registration`.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 3.8), layout="constrained")
    axes = fig.subplots(1, 3)
    g = rows.groupby("method", sort=False)
    names = list(g.groups)
    for ax, col, lab in zip(axes, ("rre_deg", "rte_m", "or"),
                            ("RRE (deg)", "RTE (m)", "overlap ratio OR")):
        mean, sd = g[col].mean()[names].to_numpy(), g[col].std().fillna(0.0)[names].to_numpy()
        low = np.minimum(sd, 0.95 * mean) if col != "or" else sd  # keep log axes positive
        ax.errorbar(range(len(names)), mean, yerr=[low, sd], fmt="o", capsize=4)
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set_ylabel(lab)
        if col != "or":
            ax.set_yscale("log")
    fig.suptitle(title + " - lower RRE/RTE and higher OR are better")
    return fig


def _box_lines(box):
    from .boxes import BOX_EDGES, box_corners

    c = box_corners(box)
    lines = np.hstack([np.full((len(BOX_EDGES), 1), 2), BOX_EDGES]).ravel()
    # tubes, not lines: the browser (vtk.js) draws lines one pixel wide
    return pv.PolyData(c, lines=lines).tube(radius=0.005, n_sides=8)


def detection_plotter(points_cam, detection=None, *, box_true=None, title=None,
                      window_size=(900, 650), off_screen=None) -> pv.Plotter:
    """The raw cloud (grey), the detected base ROI (green) and box, the true box (orange).

    Parameters
    ----------
    points_cam : (N, 3) metres, camera frame
    detection : :class:`lrbo_lib.detection.Detection`, optional; its best candidate's ROI
        points (``"roi"``) and score are drawn, with its box (green wire, actor ``"box"``)
        when the detector fitted one (``detection.best.box``; the geometric circle
        detector fits none).
    box_true : :class:`lrbo_lib.boxes.OrientedBox`, optional; the label (``"box_true"``).
    """
    if off_screen is None:
        off_screen = (_backend or set_backend()) == "static"
    P = np.asarray(points_cam, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points_cam must have shape (N, 3), got {P.shape}")
    pl = pv.Plotter(off_screen=off_screen, window_size=list(window_size),
                    notebook=(not off_screen and _in_jupyter_kernel()) or None)
    pl.set_background("white")
    pl.add_points(P[:: max(1, len(P) // 150_000)], color=LAYERS["scan"][0], point_size=2,
                  name="scan", label="scan")
    roi = None
    best = detection.best if detection is not None else None
    if best is not None and detection.ok:
        roi = best.roi_index
        pl.add_points(P[roi], color=LAYERS["roi"][0], point_size=3, name="roi",
                      label=f"detected base (score {best.score:.2f})")
        if best.box is not None:
            pl.add_mesh(_box_lines(best.box), color="green", lighting=False, name="box")
    if box_true is not None:
        pl.add_mesh(_box_lines(box_true), color=LAYERS["model"][0], lighting=False,
                    name="box_true",
                    label="true box (simulated label)")
    msg = title or ""
    if detection is not None and not detection.ok:
        msg = (msg + "  " if msg else "") + detection.reason
    if msg:
        pl.add_text(msg, position="upper_left", font_size=11, color="black", name="title")
    pl.add_legend(bcolor="white", face="circle", size=(0.3, 0.15), name="legend")
    _set_view(pl, P, roi, {"cam": np.eye(4)})
    return pl


def iou_figure(box_a, box_b, *, title="3D IoU of two oriented boxes"):
    """Illustrate 3D IoU: both boxes in 3D, and IoU against yaw and offset errors."""
    from matplotlib.figure import Figure

    from .boxes import BOX_EDGES, OrientedBox, box_corners, box_iou_3d
    from .transforms import make_transform

    fig = Figure(figsize=(11, 4), layout="constrained")
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    for box, col, lab in ((box_a, "tab:green", "A"), (box_b, "tab:orange", "B")):
        c = box_corners(box)
        for i, j in BOX_EDGES:
            ax.plot(*c[[i, j]].T, color=col)
        ax.text(*box.centre, lab, color=col)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)",
           title=f"IoU(A, B) = {box_iou_3d(box_a, box_b):.3f}")
    ax.set_box_aspect(np.ptp(np.vstack([box_corners(box_a), box_corners(box_b)]), axis=0))
    yaw = np.linspace(0, 45, 46)
    ious = []
    for y in yaw:
        c, s_ = np.cos(np.radians(y)), np.sin(np.radians(y))
        R = box_a.T_cam_box[:3, :3] @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
        ious.append(box_iou_3d(box_a, OrientedBox(make_transform(R, box_a.centre),
                                                   box_a.size_m)))
    b = fig.add_subplot(1, 3, 2)
    b.plot(yaw, ious)
    b.set(xlabel="yaw error about the box z axis (deg)", ylabel="3D IoU", ylim=(0, 1.02),
          title="same box, turned")
    off = np.linspace(0, 0.05, 51)
    b2 = fig.add_subplot(1, 3, 3)
    for k, name in enumerate("xyz"):
        v = [box_iou_3d(box_a, OrientedBox(box_a.T_cam_box @ make_transform(
            t=np.eye(3)[k] * o), box_a.size_m)) for o in off]
        b2.plot(1000 * off, v, label=f"shift along box {name} ({1000 * box_a.size_m[k]:.0f} mm)")
    b2.axhline(0.9, color="grey", ls=":", lw=1)
    b2.set(xlabel="centre offset (mm)", ylabel="3D IoU", ylim=(0, 1.02), title="same box, shifted")
    b2.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def detection_summary_figure(rows, *, title="base detection (simulated test scenes)"):
    """IoU and score histograms per detector from :func:`lrbo_lib.evaluation.evaluate_detection`."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.8), layout="constrained")
    a, b = fig.subplots(1, 2)
    bins = np.linspace(0, 1, 41)
    for name, g in rows.groupby("detector", sort=False):
        vis = g[g["visible"]]
        a.hist(vis["iou"], bins=bins, alpha=0.55, label=f"{name} (N={len(vis)})")
        b.hist(vis["score"], bins=bins, alpha=0.45, label=f"{name}: base visible")
        b.hist(g[~g["has_robot"]]["score"], bins=bins, histtype="step", lw=2,
               label=f"{name}: no robot")
    a.set(xlabel="3D IoU with the true box", ylabel="scenes", title="3D IoU, base visible")
    a.legend()
    b.set(xlabel="score", ylabel="scenes", title="scores")
    b.legend(fontsize=7)
    fig.suptitle(title)
    return fig


def add_layer_toggles(plotter: pv.Plotter, layers=("scan", "roi", "model")) -> list[str]:
    """Add one VTK checkbox button per present layer (bottom left); return their names.

    The buttons are VTK widgets: they work in desktop windows and the trame
    ``"server"`` backend, appear (inert) in static images, and are not drawn by the
    vtk.js ``"client"`` backend, whose toolbar offers its own controls.
    """
    present = [n for n in layers if n in plotter.actors]
    for i, name in enumerate(present):
        actor = plotter.actors[name]

        def toggle(state, actor=actor):
            actor.SetVisibility(bool(state))

        plotter.add_checkbox_button_widget(toggle, value=bool(actor.GetVisibility()),
                                           position=(10, 10 + 34 * i), size=28, border_size=3,
                                           color_on=LAYERS[name][0], color_off="white")
    return present


def depth_image_figure(scan, *, title="simulated depth and label images"):
    """A matplotlib Figure with the depth image (m) and the per-pixel label image.

    Parameters
    ----------
    scan : lrbo_lib.sim.cell.Scan
        Uses ``depth_m`` (H, W) float64 metres (0 = no return), ``labels`` (N,) int
        (see ``lrbo_lib.sim.cell.LABELS``) and ``pixels`` (N, 2) int (row, col).
    """
    from matplotlib import colormaps
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure  # no pyplot: no global figure state

    from .sim.cell import LABELS

    depth = np.where(scan.depth_m > 0, scan.depth_m, np.nan)
    label_img = np.full(depth.shape, np.nan)
    label_img[scan.pixels[:, 0], scan.pixels[:, 1]] = scan.labels
    fig = Figure(figsize=(11, 4), layout="constrained")
    ax_d, ax_l = fig.subplots(1, 2)
    im = ax_d.imshow(depth, cmap="viridis")
    fig.colorbar(im, ax=ax_d, label="depth z (m), camera frame")
    n = len(LABELS)
    cmap = ListedColormap(colormaps["tab10"].colors[:n])
    im = ax_l.imshow(label_img, cmap=cmap, vmin=-0.5, vmax=n - 0.5, interpolation="nearest")
    bar = fig.colorbar(im, ax=ax_l, ticks=range(n))
    bar.ax.set_yticklabels(sorted(LABELS, key=LABELS.get))
    ax_d.set_title("depth (white: no return)")
    ax_l.set_title("ground-truth label per pixel")
    for ax in (ax_d, ax_l):
        ax.set_xlabel("column (px)")
        ax.set_ylabel("row (px)")
    fig.suptitle(title)
    return fig


def screenshot(plotter: pv.Plotter, path=None) -> np.ndarray:
    """Render ``plotter`` off screen and return the image; also write a PNG if ``path``.

    The plotter must be off screen (static backend) or already shown. Changes made
    since the last render (e.g. a layer hidden with ``SetVisibility``) are included.

    Returns
    -------
    (H, W, 3) uint8 RGB image.
    """
    plotter.render()  # pick up visibility changes made since the last render
    img = plotter.screenshot(filename=None if path is None else str(path), return_img=True)
    return np.asarray(img)
