"""Robust, saturation-allowing synthesis: an attracting invariant set ``E`` with the dead-zone of saturated
inputs inside it, by the generalised sector condition at every vertex of scheduling x uncertainty
(:func:`synthesize_robust_saturated`), and its NumPy re-check (:func:`sector_blocks`,
:func:`sector_attraction_level`); the derivation is in ``docs/theory/lyapunov.md``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InfeasibleDesignError
from .lmi import ClarabelModeller, raise_for_status
from .problem import matrix_row, region_symmetry, symmetric_value
from .robust import UncertainSwitchingSystem, invariant_set_inputs, scaled_problem

__all__ = ["RobustSaturatedFeedback", "synthesize_robust_saturated", "sector_blocks", "sector_attraction_level"]


@dataclass(frozen=True, eq=False)
class RobustSaturatedFeedback:
    """Gains ``K[r]`` ``(N_r, m, n)``, dead-zone gains ``G[r]`` (same shape), multipliers ``S[r]`` ``(m,)``
    (the diagonal, one per region), the common ``X`` and the attraction level ``gamma``."""

    X: np.ndarray
    gains: tuple[np.ndarray, ...]
    aux_gains: tuple[np.ndarray, ...]
    S: np.ndarray
    gamma: float
    status: str
    solve_time_s: float
    n_vertex_lmis: int
    solved_regions: int


def synthesize_robust_saturated(
    system: UncertainSwitchingSystem,
    *,
    alpha: float,
    headroom: np.ndarray,
    disturbance_bound: np.ndarray,
    max_extent: np.ndarray | None = None,
    state_scale: np.ndarray | None = None,
    margin: float = 1e-9,
) -> RobustSaturatedFeedback:
    """Robust gains whose saturation is allowed inside ``E``, maximising ``nu`` (the smallest ``gamma``).

    ``headroom``, ``disturbance_bound``, ``max_extent`` and ``state_scale`` as in
    :func:`~omnilpv.lpv.robust.synthesize_invariant_set`; the LMIs are in ``docs/theory/lyapunov.md``.

    Raises
    ------
    InfeasibleDesignError
        When the LMIs have no solution, or no bound on the exogenous input (``nu = 0``).
    """
    h, Q, D, ext = invariant_set_inputs(
        "synthesize_robust_saturated",
        system,
        alpha=alpha,
        headroom=headroom,
        disturbance_bound=disturbance_bound,
        max_extent=max_extent,
        state_scale=state_scale,
        margin=margin,
    )
    n, m = system.n_states, system.n_inputs
    scaled, Qz, Di = scaled_problem(system, Q, D)  # solved in z = D^-1 x, for numbers near one
    symmetry = region_symmetry(scaled.proxy(), True, "guaranteed_cost", np.diag(h))  # a relabelling keeps each h_j
    reduced = scaled.reduce(symmetry)
    modeller = ClarabelModeller()
    x_key, X = modeller.symmetric(n)
    nu_key, nu = modeller.scalar()
    gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in reduced.regions]
    aux = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in reduced.regions]
    multipliers = [modeller.diagonal(m) for _ in reduced.regions]
    modeller.psd(X, margin)
    modeller.psd(nu)
    modeller.minimize(-1.0 * nu)
    for k in np.flatnonzero(np.isfinite(ext)):
        pick = np.eye(n)[k : k + 1]
        modeller.psd((ext[k] / D[k]) ** 2 * np.eye(1) - pick @ X @ pick.T)
    nuQ = modeller.bmat([[Qz[a, b] * nu for b in range(n)] for a in range(n)])
    for reg, reg_gammas, reg_aux, (_, S) in zip(reduced.regions, gammas, aux, multipliers, strict=False):
        modeller.psd(S, margin)
        for i, (A_i, (_, Gamma_i), (_, W_i)) in enumerate(zip(reg.A, reg_gammas, reg_aux, strict=False)):
            for dA_u, T_u in zip(reg.dA_at(i), reg.T, strict=False):
                for B_w in reg.B:
                    TB = T_u @ B_w
                    M = (A_i + dA_u) @ X + TB @ Gamma_i
                    modeller.nsd(
                        modeller.bmat([[M + M.T + alpha * X + nuQ, TB @ S - W_i.T], [S @ TB.T - W_i, -2.0 * S]]), margin
                    )
            limited = Gamma_i - W_i
            for j in range(m):
                row = matrix_row(limited, j)
                modeller.psd(modeller.bmat([[X, row.T], [row, h[j] ** 2 * np.eye(1)]]))
    outcome = modeller.solve()
    raise_for_status(outcome, f"the robust saturation-allowing LMIs (alpha = {alpha:g})")
    Xz = symmetric_value(outcome.values[x_key])
    Xz_inv = np.linalg.inv(Xz)
    nu_val = float(np.asarray(outcome.values[nu_key]).ravel()[0])
    if not nu_val > 0:
        raise InfeasibleDesignError(
            f"the robust saturation-allowing LMIs (alpha = {alpha:g}) admit no bound on the "
            "exogenous input (nu = 0): lower alpha or the disturbance"
        )
    gains = symmetry.expand([np.array([outcome.values[k] @ Xz_inv for k, _ in g]) for g in gammas])
    dead = symmetry.expand([np.array([outcome.values[k] @ Xz_inv for k, _ in g]) for g in aux])
    by_region = dict(
        zip(symmetry.representatives, (np.diag(np.atleast_2d(outcome.values[k])) for k, _ in multipliers), strict=False)
    )
    # region r repeats p with inputs relabelled by P: its multiplier is P^T S P (a diagonal again)
    S_all = np.array(
        [
            np.diag(np.abs(P).T @ np.diag(by_region[p]) @ np.abs(P))
            for p, P in zip(symmetry.source, symmetry.transforms, strict=False)
        ]
    )
    return RobustSaturatedFeedback(
        X=D[:, None] * Xz * D,
        gains=tuple(K * Di for K in gains),
        aux_gains=tuple(G * Di for G in dead),
        S=S_all,
        gamma=1.0 / (alpha * nu_val),
        status=outcome.status,
        solve_time_s=outcome.solve_time_s,
        n_vertex_lmis=system.n_lmis,
        solved_regions=len(symmetry.representatives),
    )


def sector_blocks(
    closed: np.ndarray, inputs: np.ndarray, X: np.ndarray, W: np.ndarray, S: np.ndarray, alpha: float
) -> np.ndarray:
    """The sector matrices without the ``nu Q`` term, for stacks of closed loops ``(N, n, n)``
    (``A + dA + T B K``), their inputs ``T B`` ``(N, n, m)``, ``W = G X`` ``(N, m, n)`` and ``S`` ``(N, m)``."""
    M = closed @ X
    top = M + np.swapaxes(M, -1, -2) + alpha * X
    S_mat = S[:, :, None] * np.eye(S.shape[1])
    off = inputs @ S_mat - np.swapaxes(W, -1, -2)
    return np.concatenate(
        [np.concatenate([top, off], axis=-1), np.concatenate([np.swapaxes(off, -1, -2), -2.0 * S_mat], axis=-1)],
        axis=-2,
    )


def sector_attraction_level(blocks: np.ndarray, Q: np.ndarray, alpha: float) -> float:
    """``gamma = 1 / (alpha nu)``, ``nu`` the largest with ``block + nu diag(Q, 0) <= 0`` for every block
    of the stack; ``inf`` when some block is not negative definite."""
    n = Q.shape[0]
    Q_big = np.zeros(blocks.shape[-2:])
    Q_big[:n, :n] = Q
    vals, vecs = np.linalg.eigh(-blocks)
    if np.min(vals) <= 0:
        return float("inf")
    root = vecs / np.sqrt(vals)[:, None, :]  # nu_max = 1 / lambda_max(N^-1/2 Q N^-1/2), N = -block
    worst = float(np.max(np.linalg.eigvalsh(np.swapaxes(root, -1, -2) @ Q_big @ root)))
    return worst / alpha if worst > 0 else 0.0
