"""The four Lyapunov conditions behind one door: :data:`LYAPUNOV_CONDITIONS`, the objective each takes, and
:func:`build_condition`, which writes the chosen condition's LMIs on a modeller and returns the recovery of
its :class:`RobustFeedback` (what each condition certifies: ``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ...errors import ConfigError, SolverError
from ..lmiregion import LMIRegion
from ..problem import check_options, implies_stability, symmetric_value
from ..symmetry import RegionSymmetry
from .common_lyapunov import formulate_common
from .dilated import formulate_dilated
from .parameter_dependent import formulate_parameter
from .switched import formulate_switched
from .uncertain import UncertainSwitchingSystem

__all__ = [
    "Lyapunov",
    "LYAPUNOV_CONDITIONS",
    "RobustFeedback",
    "build_condition",
    "condition_options",
    "halfplane_sigma",
]

Lyapunov = Literal["common", "parameter", "dilated", "switched"]


#: The Lyapunov conditions :func:`~omnilpv.lpv.synthesize_robust` offers (``docs/theory/lyapunov.md``).
LYAPUNOV_CONDITIONS = ("common", "parameter", "dilated", "switched")


@dataclass(frozen=True, eq=False)
class RobustFeedback:
    """Solution of the robust LMIs: gains ``K[r]`` ``(N_r, m, n)`` and the Lyapunov matrices.

    ``X`` is ``(n, n)`` for ``lyapunov="common"`` and ``"dilated"``, ``(L, n, n)`` (one per Lyapunov
    index of the uncertainty vertices) for ``"parameter"`` (both extended forms with the slack ``G``
    ``(n, n)`` and ``eps``), and ``(R, n, n)`` (one per region) for ``"switched"``, with ``mu``.
    """

    X: np.ndarray
    gains: tuple[np.ndarray, ...]
    lyapunov: str
    G: np.ndarray | None
    eps: float
    status: str
    solve_time_s: float
    objective: str
    n_vertex_lmis: int
    solved_regions: int
    mu: float = float("nan")
    """``"switched"``: the jump bound ``X_r <= mu X_s`` the LMIs imposed."""
    adjacency: tuple[tuple[int, int], ...] = ()
    """``"switched"``: the ordered region pairs the jump bound was imposed on."""


def halfplane_sigma(region: LMIRegion, lyapunov: str = "parameter") -> float:
    """``sigma`` of a half-plane region ``Re z < -sigma``; :class:`ConfigError` naming ``lyapunov`` otherwise."""
    if region.order != 1 or not implies_stability(region) or region.beta[0, 0] != 1.0:
        raise ConfigError(f"synthesize_robust: lyapunov={lyapunov!r} supports half-plane regions Re z < -sigma only")
    return float(region.alpha[0, 0]) / 2.0


def condition_options(lyapunov: str, objective: str | None, gain_bound: float | None, margin: float) -> str:
    """The objective each condition takes (``None``: its default), checked."""
    if lyapunov not in LYAPUNOV_CONDITIONS:
        raise ConfigError(
            f"synthesize_robust: lyapunov must be one of {', '.join(map(repr, LYAPUNOV_CONDITIONS))}, got {lyapunov!r}"
        )
    if objective is None:
        objective = "guaranteed_cost" if lyapunov == "common" else "feasibility"
    if lyapunov != "common" and objective not in ("feasibility", "min_gain"):
        raise ConfigError(
            f"synthesize_robust: lyapunov={lyapunov!r} takes objective 'feasibility' or 'min_gain' "
            f"(its Lyapunov matrices are normalised X >= I), got {objective!r}"
        )
    check_options(objective, margin, gain_bound)
    return objective


def build_condition(
    modeller: Any,
    lyapunov: str,
    system: UncertainSwitchingSystem,
    symmetry: RegionSymmetry,
    region: LMIRegion,
    *,
    objective: str,
    Q_factor: np.ndarray,
    R_half: np.ndarray,
    margin: float,
    x_max: float,
    gain_bound: float | None,
    eps: float,
    mu: float,
    pairs: Sequence[tuple[int, int]],
) -> Callable[[Any, float], RobustFeedback]:
    """Write one condition's LMIs on ``modeller`` (the reduced system); returns ``outcome, time -> feedback``."""
    reduced = system.reduce(symmetry)
    solved = len(symmetry.representatives)

    def values(outcome: Any, keys: list[list[int]], inverse: Callable[[int], np.ndarray]) -> tuple[np.ndarray, ...]:
        return symmetry.expand(
            [np.array([outcome.values[k] @ inverse(r) for k in reg_keys]) for r, reg_keys in enumerate(keys)]
        )

    if lyapunov == "common":
        x_key, gamma_keys = formulate_common(
            modeller, reduced, region, objective, Q_factor, R_half, margin, x_max, gain_bound
        )

        def common(outcome: Any, elapsed: float) -> RobustFeedback:
            X = symmetric_value(outcome.values[x_key])
            X_inv = np.linalg.inv(X)
            return RobustFeedback(
                X,
                values(outcome, gamma_keys, lambda r: X_inv),
                "common",
                None,
                float("nan"),
                outcome.status,
                elapsed,
                objective,
                system.n_lmis,
                solved,
            )

        return common
    if lyapunov == "switched":
        halfplane_sigma(region, "switched")
        x_keys, gamma_keys, _ = formulate_switched(
            modeller, reduced, symmetry, region, mu, pairs, margin, x_max, gain_bound, objective
        )

        def switched(outcome: Any, elapsed: float) -> RobustFeedback:
            Xp = [symmetric_value(outcome.values[k]) for k in x_keys]
            inverses = [np.linalg.inv(X) for X in Xp]
            slot = {p: k for k, p in enumerate(symmetry.representatives)}
            X = np.array([Xp[slot[p]] for p in symmetry.source])
            return RobustFeedback(
                X,
                values(outcome, gamma_keys, lambda r: inverses[r]),
                "switched",
                None,
                float("nan"),
                outcome.status,
                elapsed,
                objective,
                system.n_lmis,
                solved,
                mu=mu,
                adjacency=tuple(pairs),
            )

        return switched
    single = lyapunov == "dilated"
    x_keys, g_key, l_keys, _ = (formulate_dilated if single else formulate_parameter)(
        modeller, reduced, halfplane_sigma(region, lyapunov), eps, margin, x_max, gain_bound, objective=objective
    )

    def extended(outcome: Any, elapsed: float) -> RobustFeedback:
        G = np.asarray(outcome.values[g_key], dtype=float)
        if not np.all(np.isfinite(G)):
            raise SolverError("synthesize_robust: the solver returned a non-finite slack G")
        G_inv = np.linalg.inv(G)
        X = np.array([symmetric_value(outcome.values[k]) for k in x_keys])
        return RobustFeedback(
            X[0] if single else X,
            values(outcome, l_keys, lambda r: G_inv),
            lyapunov,
            G,
            eps,
            outcome.status,
            elapsed,
            objective,
            system.n_lmis,
            solved,
        )

    return extended
