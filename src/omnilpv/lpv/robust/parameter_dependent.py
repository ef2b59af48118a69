"""The parameter-dependent condition: the extended LMI of :mod:`omnilpv.lpv.robust.dilated` with a Lyapunov
matrix ``X(mu) = sum_u mu_u X_u`` that depends on the constant uncertainty (one ``X_k`` per Lyapunov index of
the uncertainty vertices), a common slack ``G`` and ``K_i = L_i G^-1`` (``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...errors import ConfigError
from .dilated import formulate_extended
from .uncertain import UncertainSwitchingSystem

__all__ = ["formulate_parameter"]


def formulate_parameter(
    modeller: Any,
    system: UncertainSwitchingSystem,
    sigma: float,
    eps: float,
    margin: float,
    x_max: float,
    gain_bound: float | None = None,
    *,
    objective: str = "feasibility",
) -> tuple[list[int], int, list[list[int]], int | None]:
    """The extended LMIs with ``X(mu)``: every region must list the same uncertainty vertices (handles as
    :func:`~omnilpv.lpv.robust.dilated.formulate_extended`)."""
    first = system.regions[0]
    if any(not np.array_equal(reg.lyapunov_indices, first.lyapunov_indices) for reg in system.regions):
        raise ConfigError("synthesize_robust: lyapunov='parameter' needs the same uncertainty vertices in every region")
    return formulate_extended(
        modeller,
        system,
        sigma,
        eps,
        margin,
        x_max,
        gain_bound,
        n_lyapunov=first.n_lyapunov,
        index_of=lambda reg: reg.lyapunov_indices,
        objective=objective,
    )
