"""Evaluation: pure metrics (:mod:`.metrics`), the one harness (:mod:`.harness`) used by
the benchmarks, ``lrbo demo`` and the notebooks, and fault injection (:mod:`.faults`).
Named ``evaluation`` rather than ``eval`` so that ``from lrbo_lib import evaluation`` never
shadows Python's built-in ``eval``."""

from . import faults, harness, metrics
from .faults import FAULTS, evaluate_case, fault_set
from .harness import (
                      evaluate_detection,
                      evaluate_registration,
                      summarise_detection,
                      summarise_registration,
)
from .metrics import overlap_ratio, registration_metrics

__all__ = ["metrics", "harness", "faults", "FAULTS", "fault_set", "evaluate_case",
           "evaluate_registration", "summarise_registration",
           "evaluate_detection", "summarise_detection", "registration_metrics",
           "overlap_ratio"]
