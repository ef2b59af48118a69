"""Closed loops: compiled kernels and their NumPy twins, single and batch runs, metrics, figures."""

from .batch import BatchResult, simulate_batch
from .metrics import tracking_metrics, wrap_angle
from .simulate import Result, simulate

__all__ = ["Result", "simulate", "BatchResult", "simulate_batch", "tracking_metrics", "wrap_angle"]
