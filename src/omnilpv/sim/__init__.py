"""Closed loops: compiled kernels and their NumPy twins, single and batch runs, metrics, figures."""

from .batch import simulate_batch
from .metrics import tracking_metrics, wrap_angle
from .runs import BatchResult, FaultTolerance, Result
from .simulate import Plant, simulate

__all__ = [
    "Result",
    "simulate",
    "BatchResult",
    "simulate_batch",
    "Plant",
    "FaultTolerance",
    "tracking_metrics",
    "wrap_angle",
]
