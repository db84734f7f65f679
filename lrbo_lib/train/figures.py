"""Training-curve figures (matplotlib, Agg; written to files, never shown)."""

from __future__ import annotations

__all__ = ["registration_training_figure", "detection_training_figure",
           "score_training_figure"]


def _two_panel_figure(path, x, xlabel, loss, loss_label, loss_title, curves, right_title,
                      ylim=(0, 1), logy=False):
    """A training figure: the loss on the left, validation curves (ys, marker, label) right."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8), layout="constrained")
    a, b = fig.subplots(1, 2)
    (a.semilogy if logy else a.plot)(x, loss, "o-")
    a.set(xlabel=xlabel, ylabel=loss_label, title=loss_title)
    for ys, marker, label in curves:
        b.plot(x, ys, marker, label=label)
    b.set(xlabel=xlabel, ylim=ylim, title=right_title)
    b.legend()
    fig.savefig(path, dpi=110)


def score_training_figure(hist, path):
    col = lambda k: [h[k] for h in hist]  # noqa: E731
    _two_panel_figure(path, col("step"), "step (full batch)", col("loss"), "BCE",
                      "scoring head loss (simulated data)",
                      [(col("fit_accuracy"), "o-", "fitted proposals"),
                       (col("holdout_accuracy"), "s-", "held-out train scenes")],
                      "proposal accuracy (simulated)", ylim=(0.8, 1.0), logy=True)


def detection_training_figure(hist, path):
    col = lambda k: [h[k] for h in hist]  # noqa: E731
    _two_panel_figure(path, col("epoch"), "epoch", col("loss"), "weighted BCE",
                      "training loss (simulated data)",
                      [(col(k), mk, k.replace("val_", "base-point ")) for k, mk in
                       (("val_point_iou", "o-"), ("val_precision", "s-"), ("val_recall", "^-"))],
                      "test split, 60 scenes (simulated)")


def registration_training_figure(hist, path):
    col = lambda k: [h[k] for h in hist]  # noqa: E731
    _two_panel_figure(path, col("epoch"), "epoch", col("loss"), "training loss (CE + BCE)",
                      "loss (simulated data)",
                      [(col("val_recall_2cm"), "o-", "correspondence recall @ 2 cm"),
                       (col("val_overlap_acc"), "s-", "overlap accuracy")],
                      "test split (simulated)")
