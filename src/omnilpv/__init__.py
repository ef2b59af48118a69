"""omnilpv: switching quasi-LPV model-reference tracking control of a four-wheeled omnidirectional robot.
Implements Rotondo, Nejjari and Puig, *Model Reference Switching Quasi-LPV Control
of a Four Wheeled Omnidirectional Robot*: robot and reference models, the exact
quasi-LPV error model, certified LMI synthesis with pole clustering over a
switching polytopic partition, and the sampled-data closed loop.

>>> import omnilpv
>>> d = omnilpv.design(omnilpv.RobotParams.paper(), sigma=0.1)       # doctest: +SKIP
>>> r = omnilpv.simulate(d, omnilpv.Circle(radius=2.0, period=20.0))  # doctest: +SKIP
>>> r.metrics["final_position_error_m"] < 5e-3                       # doctest: +SKIP
True
"""

from ._version import __version__
from .control import Design, design
from .control.controller import Controller
from .errors import (
    CertificateError,
    ConfigError,
    DesignFileError,
    FigureError,
    InfeasibleDesignError,
    OmnilpvError,
    SimulationError,
    SolverError,
)
from .export import export_c
from .lpv import LMIRegion
from .robot import Circle, Coefficients, RobotParams, Trajectory
from .robot.identification import Identification, Log, identify, read_log
from .robot.wheel_faults import WheelFault
from .sim import (
    BatchResult,
    Estimator,
    FullState,
    Passthrough,
    Plant,
    Result,
    Sensors,
    Timing,
    simulate,
    simulate_batch,
)

__all__ = [
    "design",
    "Design",
    "simulate",
    "Result",
    "simulate_batch",
    "BatchResult",
    "Plant",
    "Sensors",
    "Estimator",
    "FullState",
    "Passthrough",
    "Timing",
    "Controller",
    "FTC",
    "RobotParams",
    "Coefficients",
    "Circle",
    "Trajectory",
    "LMIRegion",
    "OmnilpvError",
    "ConfigError",
    "DesignFileError",
    "InfeasibleDesignError",
    "SolverError",
    "CertificateError",
    "SimulationError",
    "FigureError",
    "export_c",
    "MujocoPlant",
    "Mechanics",
    "simulate_mujoco",
    "identify",
    "Identification",
    "Log",
    "read_log",
    "__version__",
    "WheelFault",
    "DetectorConfig",
    "detect",
    "design_virtual_actuator",
    "virtual_actuator_bank",
    "add_virtual_actuators",
    "simulate_ftc_batch",
    "fault_study",
]

#: Names whose modules import MuJoCo (over a second): loaded on first use, not by ``import omnilpv``.
_LAZY = {
    "MujocoPlant": "omnilpv.plants",
    "Mechanics": "omnilpv.plants",
    "simulate_mujoco": "omnilpv.plants",
    # fault-tolerant control: compiled kernels of their own, loaded on first use
    "DetectorConfig": "omnilpv.fault",
    "detect": "omnilpv.fault",
    "simulate_ftc_batch": "omnilpv.fault.ftc",
    "FTC": "omnilpv.fault.ftc",
    "fault_study": "omnilpv.fault.study",
    "design_virtual_actuator": "omnilpv.control.virtual_actuator",
    "virtual_actuator_bank": "omnilpv.control.virtual_actuator",
    "add_virtual_actuators": "omnilpv.control.virtual_actuator",
}


def __getattr__(name: str):  # PEP 562
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'omnilpv' has no attribute {name!r}")
