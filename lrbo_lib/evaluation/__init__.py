"""Evaluation: pure metrics (:mod:`.metrics`), the one harness (:mod:`.harness`) used by
the benchmarks, ``lrbo demo`` and the notebooks, fault injection (:mod:`.faults`), the
comparison by robot moves (:mod:`.moves`), the reconstruction-accuracy protocols
(:mod:`.reconstruction_accuracy`) and the paper's comparison table (:mod:`.comparison`).
Named ``evaluation`` rather than ``eval`` so that ``from lrbo_lib import evaluation`` never
shadows Python's built-in ``eval``."""

from . import comparison, faults, harness, metrics, moves, reconstruction_accuracy
from .faults import FAULTS, evaluate_case, fault_set
from .harness import (
                      evaluate_detection,
                      evaluate_registration,
                      summarise_detection,
                      summarise_registration,
)
from .metrics import overlap_ratio, registration_metrics

__all__ = ["metrics", "harness", "faults", "moves", "reconstruction_accuracy", "comparison", "FAULTS", "fault_set", "evaluate_case",
           "evaluate_registration", "summarise_registration",
           "evaluate_detection", "summarise_detection", "registration_metrics",
           "overlap_ratio"]
