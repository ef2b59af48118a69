"""Closed loops: compiled kernels and their NumPy twins, single and batch runs, sensors and estimators, metrics,
figures."""

from .batch import simulate_batch
from .compiled_sensing import SplitmixSensors
from .metrics import tracking_metrics, wrap_angle
from .runs import BatchResult, FaultTolerance, Result
from .sensing import Estimator, FullState, Passthrough, Sensors
from .simulate import Plant, simulate
from .timing import Timing

__all__ = [
    "Result",
    "simulate",
    "BatchResult",
    "simulate_batch",
    "Plant",
    "FaultTolerance",
    "Sensors",
    "Estimator",
    "FullState",
    "Passthrough",
    "SplitmixSensors",
    "Timing",
    "tracking_metrics",
    "wrap_angle",
]
