"""Robust synthesis of switching polytopic LPV systems over constant parameter uncertainty: the uncertain
systems, one module per Lyapunov condition (common, dilated, parameter-dependent, switched), the invariant
sets, the synthesis and bisections, and the independent NumPy certificate; the theory (what each condition
certifies, and why the switched one is not sound for a heading-driven switching) is ``docs/theory/lyapunov.md``."""

from .certify import RobustCertificate, certify_robust
from .conditions import LYAPUNOV_CONDITIONS, RobustFeedback
from .invariant import invariant_set_inputs, invariant_set_max_scale, scaled_problem, synthesize_invariant_set
from .solve import robust_max_scale, robust_max_sigma, synthesize_robust
from .switched import dwell_time, jump_bound
from .uncertain import UncertainRegion, UncertainSwitchingSystem, scale_uncertainty, vertex_closed_loops
from .vertex_symmetry import VertexSymmetry, find_vertex_symmetry

__all__ = [
    "UncertainRegion",
    "UncertainSwitchingSystem",
    "RobustFeedback",
    "RobustCertificate",
    "synthesize_robust",
    "synthesize_invariant_set",
    "certify_robust",
    "robust_max_sigma",
    "vertex_closed_loops",
    "LYAPUNOV_CONDITIONS",
    "dwell_time",
    "jump_bound",
    "scale_uncertainty",
    "robust_max_scale",
    "invariant_set_max_scale",
    "invariant_set_inputs",
    "scaled_problem",
    "VertexSymmetry",
    "find_vertex_symmetry",
]
