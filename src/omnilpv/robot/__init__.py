"""The robot: Table 1 parameters, model (1)-(6), paths, reference model and feedforward, error model.
Imports only :mod:`omnilpv.lpv` and the base modules (errors, validation, files).
"""

from .dynamics import STRUCTURES, dynamics
from .errormodel import error_matrices, input_matrix_lpv, polytopic_system, scheduling_parameters, theta_box
from .feasibility import TrajectoryCheck, check_trajectory, feedforward_peaks
from .geometry import Wheel, WheelLayout
from .model import SIGN_DEADBAND, coulomb_sign, input_matrix, robot_derivative, velocity_accelerations
from .params import Coefficients, RobotParams
from .reference import feedforward, feedforward_batch, feedforward_rhs, reference_derivative
from .trajectory import (
    Circle,
    CsvTrajectory,
    JoinedTrajectory,
    Lemniscate,
    RoundedRectangle,
    Trajectory,
    WaypointSpline,
)

__all__ = [
    "dynamics",
    "STRUCTURES",
    "Wheel",
    "WheelLayout",
    "RobotParams",
    "Coefficients",
    "SIGN_DEADBAND",
    "coulomb_sign",
    "input_matrix",
    "velocity_accelerations",
    "robot_derivative",
    "reference_derivative",
    "feedforward_rhs",
    "feedforward",
    "feedforward_batch",
    "scheduling_parameters",
    "error_matrices",
    "input_matrix_lpv",
    "polytopic_system",
    "theta_box",
    "TrajectoryCheck",
    "check_trajectory",
    "feedforward_peaks",
    "Trajectory",
    "Circle",
    "Lemniscate",
    "RoundedRectangle",
    "WaypointSpline",
    "CsvTrajectory",
    "JoinedTrajectory",
]
