"""The controller: LMI design and design files, the gain schedule (43), saturation-aware designs, governor.
Importing this package registers the saturation and virtual-actuator sections' checkers with
:meth:`Design.load` (see :func:`~omnilpv.control.design.register_section_certifier`).
"""

from .design import DESIGN_FORMAT, Design, design, make_partition, register_section_certifier
from .governor import CertifiedSet, GovernedStart, certified_set, govern
from .saturation import certify_saturation, saturation_design, voltage_budget
from .schedule import GainSchedule, saturate
from .virtual_actuator import add_virtual_actuators, certify_virtual_actuators  # registers its section's checker

__all__ = [
    "Design",
    "design",
    "make_partition",
    "DESIGN_FORMAT",
    "register_section_certifier",
    "GainSchedule",
    "saturate",
    "saturation_design",
    "certify_saturation",
    "voltage_budget",
    "CertifiedSet",
    "certified_set",
    "GovernedStart",
    "govern",
    "add_virtual_actuators",
    "certify_virtual_actuators",
]
