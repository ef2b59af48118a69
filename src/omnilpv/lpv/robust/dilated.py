"""The dilated condition: the extended LMI of Apkarian, Tuan and Bernussou with one common ``X``, a slack
``G`` and ``K_i = L_i G^-1`` (half-plane regions ``Re z < -sigma``); it certifies no more stability than the
common condition but bounds the gains less conservatively (``docs/theory/lyapunov.md``). Its LMI writer,
:func:`formulate_extended`, also serves the parameter-dependent condition."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .uncertain import UncertainRegion, UncertainSwitchingSystem

__all__ = ["formulate_dilated", "formulate_extended"]


def formulate_extended(
    modeller: Any,
    system: UncertainSwitchingSystem,
    sigma: float,
    eps: float,
    margin: float,
    x_max: float,
    gain_bound: float | None,
    *,
    n_lyapunov: int,
    index_of: Callable[[UncertainRegion], np.ndarray],
    objective: str,
) -> tuple[list[int], int, list[list[int]], int | None]:
    """The extended LMIs with ``n_lyapunov`` matrices ``X_k`` (vertex ``u`` of region ``reg`` takes
    ``X_(index_of(reg)[u])``); ``X_k >= I`` normalises the scale. Returns the handles of the ``X_k``, of
    ``G``, of every ``L_i`` and of ``kappa`` (``"min_gain"``: ``||K_i||^2 <= kappa``, minimised)."""
    n, m = system.n_states, system.n_inputs
    eye = np.eye(n)
    xs = [modeller.symmetric(n) for _ in range(n_lyapunov)]
    g_key, G = modeller.matrix(n, n)
    for _, X_u in xs:
        modeller.psd(X_u - eye)
        modeller.psd(x_max * eye - X_u)
    kappa_key, kappa = modeller.scalar() if objective == "min_gain" else (None, None)
    ls = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions]
    modeller.minimize(kappa)  # after the last variable: the objective vector has one entry per variable
    for reg, reg_ls in zip(system.regions, ls, strict=False):
        index = index_of(reg)
        for i, (A_i, (_, L_i)) in enumerate(zip(reg.A, reg_ls, strict=False)):
            for k, dA_u, T_u in zip(index, reg.dA_at(i), reg.T, strict=False):
                X_u = xs[k][1]
                for B_w in reg.B:
                    AG = (A_i + dA_u + sigma * eye) @ G + (T_u @ B_w) @ L_i
                    off = X_u - G.T + eps * AG
                    modeller.nsd(modeller.bmat([[AG + AG.T, off], [off.T, -eps * (G + G.T)]]), margin)
            # [[G + G^T - I, L^T], [L, g^2 I]] >= 0 gives L^T L <= g^2 (G + G^T - I) <= g^2 G^T G
            # ((G - I)^T (G - I) >= 0), hence ||K_i|| = ||L_i G^-1|| <= g
            if gain_bound is not None:
                modeller.psd(modeller.bmat([[G + G.T - eye, L_i.T], [L_i, gain_bound**2 * np.eye(m)]]))
            if kappa is not None:
                modeller.psd(modeller.bmat([[G + G.T - eye, L_i.T], [L_i, modeller.scaled_identity(kappa, m)]]))
    return [k for k, _ in xs], g_key, [[k for k, _ in reg_ls] for reg_ls in ls], kappa_key


def formulate_dilated(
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
    """The extended LMIs with one common ``X`` at every vertex (handles as :func:`formulate_extended`)."""
    return formulate_extended(
        modeller,
        system,
        sigma,
        eps,
        margin,
        x_max,
        gain_bound,
        n_lyapunov=1,
        index_of=lambda reg: np.zeros_like(reg.lyapunov_index),
        objective=objective,
    )
