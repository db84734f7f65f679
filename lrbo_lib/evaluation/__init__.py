"""Evaluation: pure metrics (:mod:`.metrics`) and the one harness (:mod:`.harness`) used by
the benchmarks, ``lrbo demo`` and the notebooks. Named ``evaluation`` rather than ``eval``
so that ``from lrbo_lib import evaluation`` never shadows Python's built-in ``eval``."""

from . import harness, metrics
from .harness import (
                      evaluate_detection,
                      evaluate_registration,
                      summarise_detection,
                      summarise_registration,
)
from .metrics import overlap_ratio, registration_metrics

__all__ = ["metrics", "harness", "evaluate_registration", "summarise_registration",
           "evaluate_detection", "summarise_detection", "registration_metrics",
           "overlap_ratio"]
