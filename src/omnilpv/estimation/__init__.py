"""State estimation for a real robot: the sensors it has (encoders, a gyro, an external pose, an accelerometer),
an extended Kalman filter on the robot's model, and an LPV observer whose error dynamics are certified by LMIs.
"""

from .ekf import BatchEKF, ExtendedKalmanFilter, Innovation, ProcessNoise
from .model import RobotModel
from .observer import LPVObserver
from .sensors import PRESETS, Accelerometer, Encoders, Gyro, PoseSensor, SensorSuite

__all__ = [
    "Encoders",
    "Gyro",
    "PoseSensor",
    "Accelerometer",
    "SensorSuite",
    "PRESETS",
    "RobotModel",
    "ProcessNoise",
    "BatchEKF",
    "ExtendedKalmanFilter",
    "Innovation",
    "LPVObserver",
]
