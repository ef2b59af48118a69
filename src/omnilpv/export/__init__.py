"""From the simulation to the robot: the controller as C99 code, runs as MCAP logs."""

from .c import C_FILES, CExport, export_c, generate_c
from .mcaplog import MCAP_TOPICS, write_mcap

__all__ = ["export_c", "generate_c", "CExport", "C_FILES", "write_mcap", "MCAP_TOPICS"]
