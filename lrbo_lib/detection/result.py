"""The one result type of every base detector."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BaseCandidate", "Detection"]


@dataclass
class BaseCandidate:
    """One hypothesis for the robot base, camera frame, metres.

    centre_cam : (3,) base origin (axis foot on the support plane)
    normal_cam : (3,) support-plane normal pointing up (towards the camera side)
    roi_index : (M,) int indices into the input cloud of the ROI points
    score : the detector's confidence. Learned detector: the scoring head's probability
        (0..1) that this is the base; geometric circle detector: band points on the fitted
        circle arc minus twice the points inside it; geometric box baseline:
        min(1, coverage / 0.5).
    plane : (4,) ``[n, d]`` with ``n . p + d = 0`` (camera on the positive side), or None
    box : :class:`lrbo_lib.boxes.OrientedBox` (camera frame) when a box was fitted
    quality : the measures the score comes from (box fit: model coverage overall and per
        part, share of points explained, fit RMSE, range; learned: network probabilities;
        ``"rejected"``: why a gate refused the proposal, '' when none did)
    """

    centre_cam: np.ndarray
    normal_cam: np.ndarray
    roi_index: np.ndarray
    score: float
    plane: np.ndarray | None = None
    box: object | None = None
    quality: dict = field(default_factory=dict)

    @property
    def coverage(self) -> float:
        """Share of the camera-facing model surface observed (box fits only, else NaN)."""
        return float(self.quality.get("coverage", np.nan))


@dataclass
class Detection:
    """What a detector found. ``ok`` is False, with the ``reason``, when it found no base.

    candidates : :class:`BaseCandidate`, best first
    planes : support planes seen, (4,) ``[n, d]`` each
    detector : which detector answered ("learned", "geometric", "geometric-box")
    """

    ok: bool
    reason: str
    candidates: list = field(default_factory=list)
    planes: list = field(default_factory=list)
    time_s: float = 0.0
    detector: str = ""
    note: str = ""

    @property
    def best(self) -> BaseCandidate | None:
        return self.candidates[0] if self.candidates else None
