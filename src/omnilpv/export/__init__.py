"""From the simulation to the robot: the controller and the LPV observer as C99 code, runs as MCAP logs.
Importing it registers the engines ``"c"`` and ``"c-float"`` of :func:`omnilpv.simulate`
(:mod:`omnilpv.export.c_runner`: the generated controller, compiled, in the loop).
"""

from . import c_runner  # noqa: F401  (registers the simulation engines 'c' and 'c-float')
from .c import C_FILES, CExport, export_c, generate_c
from .c_estimator import ESTIMATOR_FILES, ESTIMATOR_STATUS, EstimatorExport, export_observer_c, generate_observer_c

__all__ = [
    "export_c",
    "generate_c",
    "CExport",
    "C_FILES",
    "export_observer_c",
    "generate_observer_c",
    "EstimatorExport",
    "ESTIMATOR_FILES",
    "ESTIMATOR_STATUS",
    "write_mcap",
    "MCAP_TOPICS",
]


def __getattr__(name: str):  # PEP 562: MCAP needs the [mcap] extra
    if name in ("write_mcap", "MCAP_TOPICS"):
        from ..extras import require

        require("mcap", extra="mcap", feature="MCAP logs")
        from . import mcaplog

        return getattr(mcaplog, name)
    raise AttributeError(f"module 'omnilpv.export' has no attribute {name!r}")
