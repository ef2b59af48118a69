"""The switched condition: one ``X_r`` per switching region and the jump bound ``X_r <= mu X_s`` between the
regions the switching may jump between; sound for a switching signal that dwells at least :func:`dwell_time`
between switches, not for the memoryless heading rule (``docs/theory/lyapunov.md`` derives both)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ...errors import ConfigError
from ..lmiregion import LMIRegion
from ..symmetry import RegionSymmetry
from .uncertain import UncertainSwitchingSystem

__all__ = ["dwell_time", "formulate_switched", "jump_bound", "region_pairs"]


def region_pairs(adjacency: Sequence[tuple[int, int]] | None, n_regions: int) -> tuple[tuple[int, int], ...]:
    """The ordered region pairs ``(r, s)`` between which the switching may jump (both directions)."""
    if adjacency is None:
        return tuple((r, s) for r in range(n_regions) for s in range(n_regions) if r != s)
    pairs = set()
    for pair in adjacency:
        r, s = (int(v) for v in pair)
        if not (0 <= r < n_regions and 0 <= s < n_regions and r != s):
            raise ConfigError(
                f"synthesize_robust: adjacency must list pairs of distinct regions in 0..{n_regions - 1}, got {pair!r}"
            )
        pairs |= {(r, s), (s, r)}
    return tuple(sorted(pairs))


def formulate_switched(
    modeller: Any,
    system: UncertainSwitchingSystem,
    symmetry: RegionSymmetry,
    region: LMIRegion,
    mu: float,
    pairs: Sequence[tuple[int, int]],
    margin: float,
    x_max: float,
    gain_bound: float | None,
    objective: str,
) -> tuple[list[int], list[list[int]], int | None]:
    """One ``X_p`` per solved region, ``K_i = Gamma_i X_p^-1``, the region LMI at every vertex of the
    region with its own ``X_p``, and ``X_r <= mu X_s`` for every pair that can switch (``docs/theory/lyapunov.md``).

    A relabelled copy of a solved region keeps its representative's ``X`` (its vertex LMIs are the
    representative's with ``P Gamma``), so the jump conditions are written between representatives."""
    n, m = system.n_states, system.n_inputs
    eye = np.eye(n)
    reps = symmetry.representatives
    xs = [modeller.symmetric(n) for _ in reps]
    kappa_key, kappa = modeller.scalar() if objective == "min_gain" else (None, None)
    gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions]
    modeller.minimize(kappa)  # after the last variable: the objective vector has one entry per variable
    for (_, X), reg, reg_gammas in zip(xs, system.regions, gammas, strict=False):
        modeller.psd(X - eye)
        modeller.psd(x_max * eye - X)
        for i, (A_i, (_, Gamma_i)) in enumerate(zip(reg.A, reg_gammas, strict=False)):
            for dA_u, T_u in zip(reg.dA_at(i), reg.T, strict=False):
                for B_w in reg.B:
                    modeller.nsd(region.block(X, (A_i + dA_u) @ X + (T_u @ B_w) @ Gamma_i, bmat=modeller.bmat), margin)
            if gain_bound is not None:  # K X K^T <= g^2 I and X >= I give ||K_i||_2 <= g
                modeller.psd(modeller.bmat([[X, Gamma_i.T], [Gamma_i, gain_bound**2 * np.eye(m)]]))
            if kappa is not None:
                modeller.psd(modeller.bmat([[X, Gamma_i.T], [Gamma_i, modeller.scaled_identity(kappa, m)]]))
    slot = {p: k for k, p in enumerate(reps)}
    written = set()
    for r, s in pairs:
        p, q = slot[symmetry.source[r]], slot[symmetry.source[s]]
        if p != q and (p, q) not in written:  # X_p <= mu X_q: V_q <= mu V_p when the switching jumps p -> q
            modeller.psd(mu * xs[q][1] - xs[p][1], margin)
            written.add((p, q))
    return [k for k, _ in xs], [[k for k, _ in g] for g in gammas], kappa_key


def dwell_time(mu: float, decay: float) -> float:
    """Shortest time between switches for which ``X_r <= mu X_s`` and ``V_r' <= -decay V_r`` give stability.

    With ``V = x^T X_r^-1 x`` in region ``r``, every jump multiplies ``V`` by at most ``mu`` and
    every region makes it fall at ``decay``; with ``N(t) <= 1 + t / tau`` switches in ``[0, t]``,
    ``V(t) <= mu exp(-(decay - ln(mu) / tau) t) V(0)`` (Liberzon, *Switching in Systems and Control*,
    2003, Thm 3.2; Hespanha and Morse, CDC 1999). Returns ``ln(mu) / decay``: any dwell time above it
    is stable, with the rate ``decay - ln(mu) / tau`` for ``V``.
    """
    if not (np.isfinite(mu) and mu >= 1.0 and np.isfinite(decay) and decay > 0):
        raise ConfigError(f"dwell_time: mu must be >= 1 and decay > 0, got mu = {mu!r}, decay = {decay!r}")
    return float(np.log(mu) / decay)


def jump_bound(X: np.ndarray, pairs: Sequence[tuple[int, int]]) -> float:
    """Smallest ``mu`` with ``X_r <= mu X_s`` for every pair: ``max lambda_max(X_s^-1/2 X_r X_s^-1/2)``
    (``1`` without pairs). ``X`` of shape ``(R, n, n)``, each positive definite."""
    worst = 1.0
    for r, s in pairs:
        L = np.linalg.cholesky(X[s])
        L_inv = np.linalg.inv(L)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(L_inv @ X[r] @ L_inv.T))))
    return worst
