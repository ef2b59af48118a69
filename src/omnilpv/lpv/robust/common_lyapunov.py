"""The common condition: one ``X > 0`` for every scheduling point and every robot of the box, the region LMI
``alpha X + beta He((A_i + dA_u) X + T_u B_w Gamma_i) < 0`` at every vertex and ``K_i = Gamma_i X^-1``; the
nominal vertices also carry the guaranteed-cost LMI of :func:`~omnilpv.lpv.synthesize` (``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..lmiregion import LMIRegion
from ..synthesis import formulate_lmis
from .uncertain import UncertainSwitchingSystem

__all__ = ["formulate_common"]


def _robust_conditions(
    modeller: Any, system: UncertainSwitchingSystem, region: LMIRegion, X: Any, gammas: list[list[Any]], margin: float
) -> None:
    """``alpha X + beta He((A_i + dA_u) X + T_u B_w Gamma_i) <= -margin I`` at every vertex."""
    for reg, reg_gammas in zip(system.regions, gammas, strict=False):
        for i, (A_i, Gamma_i) in enumerate(zip(reg.A, reg_gammas, strict=False)):
            for dA_u, T_u in zip(reg.dA_at(i), reg.T, strict=False):
                if not np.any(dA_u) and np.array_equal(T_u, np.eye(T_u.shape[0])):
                    continue  # the nominal vertex: already written by formulate_lmis
                for B_w in reg.B:
                    M = (A_i + dA_u) @ X + (T_u @ B_w) @ Gamma_i
                    modeller.nsd(region.block(X, M, bmat=modeller.bmat), margin)


def formulate_common(
    modeller: Any,
    system: UncertainSwitchingSystem,
    region: LMIRegion,
    objective: str,
    Q_factor: np.ndarray,
    R_half: np.ndarray,
    margin: float,
    x_max: float,
    gain_bound: float | None,
) -> tuple[int, list[list[int]]]:
    """The nominal LMIs of :func:`~omnilpv.lpv.synthesis.formulate_lmis` and the region LMI at every other
    uncertainty vertex; returns the handles of ``X`` and of every ``Gamma_i``."""
    x_key, gamma_keys = formulate_lmis(
        modeller, system.nominal, region, objective, Q_factor, R_half, margin, x_max, gain_bound
    )
    _robust_conditions(
        modeller,
        system,
        region,
        modeller.expression(x_key),
        [[modeller.expression(k) for k in keys] for keys in gamma_keys],
        margin,
    )
    return x_key, gamma_keys
