"""Generic switching polytopic LPV machinery: polytopes, partitions, LMI regions, synthesis, certificates.

This subpackage knows nothing about robots; its tests use a toy plant.
"""

from .certificate import Certificate, FrozenSamples, certify
from .lmiregion import LMIRegion
from .polytope import Box, ConvexPolygon
from .regions import CirclePartition, Sector, circle_point
from .symmetry import RegionSymmetry, find_region_symmetry
from .synthesis import DecayRateFamily, PolytopicRegion, StateFeedback, SwitchingPolytopicSystem, synthesize

__all__ = [
    "Box", "ConvexPolygon", "CirclePartition", "Sector", "circle_point", "LMIRegion",
    "PolytopicRegion", "SwitchingPolytopicSystem", "StateFeedback", "synthesize", "DecayRateFamily",
    "Certificate", "FrozenSamples", "certify", "RegionSymmetry", "find_region_symmetry",
]
