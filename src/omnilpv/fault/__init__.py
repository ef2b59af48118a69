"""Fault-tolerant control: detection, isolation and estimation of a failing wheel, the loop with
virtual actuators, and the fault study (layer 6: on top of the simulation)."""

from .detection import Detection, DetectorConfig, detect

__all__ = ["Detection", "DetectorConfig", "detect"]
