"""Generic switching polytopic LPV machinery: polytopes, partitions, LMI regions, synthesis, certificates.
This subpackage knows nothing about robots; its tests use a toy plant.
"""

from .certificate import Certificate, FrozenSamples, certify
from .discrete import (
    DiscreteCertificate,
    DiscreteFeedback,
    certify_discrete,
    discrete_min_radius,
    synthesize_discrete,
    zoh_vertices,
)
from .lmiregion import LMIRegion
from .polytope import Box, ConvexPolygon
from .regions import CirclePartition, Sector, circle_point
from .robust import (
    LYAPUNOV_CONDITIONS,
    RobustCertificate,
    RobustFeedback,
    UncertainRegion,
    UncertainSwitchingSystem,
    certify_robust,
    dwell_time,
    invariant_set_max_scale,
    jump_bound,
    robust_max_scale,
    robust_max_sigma,
    scale_uncertainty,
    synthesize_invariant_set,
    synthesize_robust,
    vertex_closed_loops,
)
from .robust_saturated import RobustSaturatedFeedback, synthesize_robust_saturated
from .sampled import SampledDataCertificate, certified_min_rate, sampled_data_certificate, zoh_closed_loops
from .symmetry import RegionSymmetry, find_region_symmetry
from .synthesis import (
    DecayRateFamily,
    PolytopicRegion,
    SaturatedFeedback,
    StateFeedback,
    SwitchingPolytopicSystem,
    box_vertices,
    synthesize,
    synthesize_saturated,
)

__all__ = [
    "Box",
    "ConvexPolygon",
    "CirclePartition",
    "Sector",
    "circle_point",
    "LMIRegion",
    "PolytopicRegion",
    "SwitchingPolytopicSystem",
    "StateFeedback",
    "synthesize",
    "DecayRateFamily",
    "Certificate",
    "FrozenSamples",
    "certify",
    "RegionSymmetry",
    "find_region_symmetry",
    "UncertainRegion",
    "UncertainSwitchingSystem",
    "RobustFeedback",
    "RobustCertificate",
    "synthesize_robust",
    "synthesize_invariant_set",
    "robust_max_sigma",
    "certify_robust",
    "LYAPUNOV_CONDITIONS",
    "dwell_time",
    "robust_max_scale",
    "scale_uncertainty",
    "invariant_set_max_scale",
    "jump_bound",
    "vertex_closed_loops",
    "synthesize_saturated",
    "SaturatedFeedback",
    "box_vertices",
    "synthesize_robust_saturated",
    "RobustSaturatedFeedback",
    "DiscreteFeedback",
    "DiscreteCertificate",
    "synthesize_discrete",
    "certify_discrete",
    "discrete_min_radius",
    "zoh_vertices",
    "SampledDataCertificate",
    "sampled_data_certificate",
    "certified_min_rate",
    "zoh_closed_loops",
]
