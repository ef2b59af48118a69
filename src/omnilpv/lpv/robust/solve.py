"""Robust synthesis over the four Lyapunov conditions: :func:`synthesize_robust` (one design, with the ``eps``
or ``mu`` grid of the extended and switched forms), and the bisections :func:`robust_max_sigma` and
:func:`robust_max_scale` on a problem built once, each point counted only when :func:`certify_robust` accepts
it (``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

import numpy as np

from ...errors import ConfigError, InfeasibleDesignError, SolverError
from ..lmi import ClarabelModeller, raise_for_status
from ..lmiregion import LMIRegion
from ..problem import AffineFamily, bisect_largest, make_modeller, region_symmetry, weight_factor, weight_root
from .certify import certify_robust
from .conditions import Lyapunov, RobustFeedback, build_condition, condition_options
from .switched import region_pairs
from .uncertain import UncertainSwitchingSystem, scale_uncertainty

__all__ = ["synthesize_robust", "robust_max_sigma", "robust_max_scale"]


def _grid(name: str, value: float | Sequence[float], low: float, strict: bool = True) -> list[float]:
    values = [float(v) for v in np.atleast_1d(np.asarray(value, dtype=float))]
    if not values or not all(np.isfinite(v) and (v > low if strict else v >= low) for v in values):
        raise ConfigError(f"synthesize_robust: {name} must be numbers {'>' if strict else '>='} {low:g}, got {value!r}")
    return values


def synthesize_robust(
    system: UncertainSwitchingSystem,
    region: LMIRegion,
    *,
    lyapunov: Lyapunov = "common",
    objective: Literal["guaranteed_cost", "min_gain", "feasibility"] | None = None,
    state_weight: np.ndarray | None = None,
    input_weight: np.ndarray | None = None,
    margin: float = 1e-6,
    x_max: float = 1e6,
    gain_bound: float | None = None,
    eps: float | Sequence[float] = (0.01, 0.03, 0.1, 0.3),
    mu: float | Sequence[float] = (1.5, 2.0, 4.0, 8.0, 16.0),
    adjacency: Sequence[tuple[int, int]] | None = None,
    formulation: Literal["clarabel", "cvxpy"] = "clarabel",
    solver: str = "CLARABEL",
    use_symmetry: bool = True,
) -> RobustFeedback:
    """Gains that place every frozen closed loop of every uncertain plant in ``region``.

    Parameters
    ----------
    system
        Vertex systems and uncertainty vertices of every region.
    region
        LMI region of the frozen closed-loop poles; every condition but ``"common"`` needs ``Re z < -sigma``.
    lyapunov
        ``"common"``, ``"parameter"``, ``"dilated"`` or ``"switched"`` (``docs/theory/lyapunov.md``).
    objective
        ``"guaranteed_cost"`` (the default of ``"common"``: the nominal plant's cost), ``"min_gain"``
        (the smallest largest vertex gain) or ``"feasibility"`` (the default of the others, ``X >= I``).
    state_weight, input_weight, margin, x_max, gain_bound
        As in :func:`~omnilpv.lpv.synthesize`. The extended forms bound the gain with
        ``[[G + G^T - I, L_i^T], [L_i, g^2 I]] >= 0``, which gives ``||L_i G^-1|| <= g``.
    eps
        Slack scalar(s) of the extended LMI (``"parameter"``, ``"dilated"``): tried in turn until one is feasible.
    mu
        Jump bound(s) ``X_r <= mu X_s`` of ``"switched"`` (each > 1), tried in increasing order: the first
        feasible gives the shortest dwell time :func:`dwell_time`.
    adjacency
        ``"switched"``: the region pairs the switching can jump between (both directions); all pairs by default.

    Raises
    ------
    InfeasibleDesignError
        When the LMIs have no solution (for every ``eps`` or ``mu``).
    """
    if not isinstance(system, UncertainSwitchingSystem):
        raise ConfigError(f"synthesize_robust: system must be an UncertainSwitchingSystem, got {type(system).__name__}")
    chosen = condition_options(lyapunov, objective, gain_bound, margin)
    n, m = system.n_states, system.n_inputs
    Q_factor = weight_factor(state_weight, n, "state_weight")
    R_half = weight_root(input_weight, m, "input_weight")
    symmetry = region_symmetry(system.proxy(), use_symmetry, chosen, R_half)
    pairs = region_pairs(adjacency, len(system.regions))
    what = f"the robust LMIs ({lyapunov} Lyapunov) for {region.description}"
    if lyapunov == "common":
        modeller = make_modeller(formulation, solver)
        recover = build_condition(
            modeller,
            lyapunov,
            system,
            symmetry,
            region,
            objective=chosen,
            Q_factor=Q_factor,
            R_half=R_half,
            margin=margin,
            x_max=x_max,
            gain_bound=gain_bound,
            eps=float("nan"),
            mu=float("nan"),
            pairs=pairs,
        )
        outcome = modeller.solve()
        raise_for_status(outcome, what)
        return recover(outcome, outcome.solve_time_s)
    if formulation != "clarabel" or solver.upper() != "CLARABEL":
        raise ConfigError(
            f"synthesize_robust: lyapunov={lyapunov!r} builds Clarabel's conic form directly: leave "
            "formulation and solver at their defaults"
        )
    tries = (
        [("mu", v) for v in sorted(_grid("mu", mu, 1.0))]
        if lyapunov == "switched"
        else [("eps", v) for v in _grid("eps", eps, 0.0)]
    )
    elapsed, last = 0.0, ""
    for name, value in tries:
        modeller = ClarabelModeller()
        recover = build_condition(
            modeller,
            lyapunov,
            system,
            symmetry,
            region,
            objective=chosen,
            Q_factor=Q_factor,
            R_half=R_half,
            margin=margin,
            x_max=x_max,
            gain_bound=gain_bound,
            eps=value if name == "eps" else float("nan"),
            mu=value if name == "mu" else float("nan"),
            pairs=pairs,
        )
        outcome = modeller.solve()
        elapsed += outcome.solve_time_s
        try:
            raise_for_status(outcome, what)
        except (InfeasibleDesignError, SolverError) as exc:
            last = str(exc)
            continue
        return recover(outcome, elapsed)
    raise InfeasibleDesignError(f"{what} are infeasible for every {tries[0][0]} in {[v for _, v in tries]} ({last})")


def _rechecked(
    system: UncertainSwitchingSystem, region: LMIRegion, found: RobustFeedback, pairs: Sequence[tuple[int, int]]
) -> RobustFeedback | None:
    """``found`` if its numbers pass :func:`certify_robust`, else ``None``.

    A bisection must count a point as feasible only when the NumPy check accepts it: near the limit the
    solver reports "optimal" for iterates whose vertex eigenvalues sit on the boundary (+3e-10 seen on
    a toy plant at ``s = 1``), and the answer would be a scale or rate that no certificate confirms.
    """
    cert = certify_robust(
        system,
        region,
        found.X,
        found.gains,
        G=found.G,
        eps=found.eps,
        lyapunov=found.lyapunov,
        mu=found.mu,
        adjacency=pairs or None,
        raise_on_failure=False,
    )
    return found if cert.passed else None


def robust_max_sigma(
    system: UncertainSwitchingSystem,
    *,
    lyapunov: Lyapunov = "common",
    upper: float = 100.0,
    tol: float = 1e-3,
    margin: float = 1e-6,
    x_max: float = 1e6,
    gain_bound: float | None = None,
    eps: float = 0.1,
    mu: float = 2.0,
    adjacency: Sequence[tuple[int, int]] | None = None,
    use_symmetry: bool = True,
) -> tuple[float, RobustFeedback]:
    """Largest ``sigma`` with the robust LMIs of ``lyapunov`` feasible, by bisection on a problem built once.

    ``sigma`` enters the conic data linearly (``2 sigma X`` or ``sigma G``), so the builds at
    ``sigma = 0`` and ``1`` give every other value (as :class:`~omnilpv.lpv.synthesis.DecayRateFamily`
    does for the nominal LMIs). ``gain_bound`` keeps every vertex gain within ``||K_i||_2 <= gain_bound``
    (with ``X >= I``); without one, a fully actuated plant reaches any ``sigma`` with ever larger gains.
    ``eps`` (extended forms) and ``mu`` (``"switched"``) are fixed.
    """
    objective = condition_options(lyapunov, "feasibility", gain_bound, margin)
    symmetry = region_symmetry(system.proxy(), use_symmetry, objective, np.eye(system.n_inputs))
    pairs = region_pairs(adjacency, len(system.regions))

    def build(modeller: Any, sigma: float) -> Any:
        return build_condition(
            modeller,
            lyapunov,
            system,
            symmetry,
            LMIRegion.halfplane(sigma),
            objective=objective,
            Q_factor=np.zeros((1, system.n_states)),
            R_half=np.eye(system.n_inputs),
            margin=margin,
            x_max=x_max,
            gain_bound=gain_bound,
            eps=eps,
            mu=mu,
            pairs=pairs,
        )

    family = AffineFamily(build)

    def solve(sigma: float) -> RobustFeedback | None:
        found = family.solve(sigma)
        return None if found is None else _rechecked(system, LMIRegion.halfplane(sigma), found[1], pairs)

    return bisect_largest(solve, 0.0, upper, tol, f"the robust LMIs ({lyapunov} Lyapunov) for sigma")


def robust_max_scale(
    system: UncertainSwitchingSystem,
    region: LMIRegion,
    *,
    tol: float = 0.01,
    margin: float = 1e-6,
    x_max: float = 1e6,
    gain_bound: float | None = None,
    use_symmetry: bool = True,
    full_box_fails: bool = False,
) -> tuple[float, RobustFeedback]:
    """Largest ``s`` in ``[0, 1]`` with the common-``X`` robust LMIs for ``region`` feasible on
    :func:`scale_uncertainty` ``(system, s)``: bisection on a problem built once (at ``s = 1/2`` and ``1``;
    at ``s = 0`` the uncertainty vertices collapse onto the nominal one, which is written once).
    ``full_box_fails`` (the caller has just failed at ``s = 1``) saves the solves at the ends."""
    objective = condition_options("common", "feasibility", gain_bound, margin)
    symmetry = region_symmetry(system.proxy(), use_symmetry, objective, np.eye(system.n_inputs))

    def build(modeller: Any, s: float) -> Any:
        return build_condition(
            modeller,
            "common",
            scale_uncertainty(system, s),
            symmetry,
            region,
            objective=objective,
            Q_factor=np.zeros((1, system.n_states)),
            R_half=np.eye(system.n_inputs),
            margin=margin,
            x_max=x_max,
            gain_bound=gain_bound,
            eps=float("nan"),
            mu=float("nan"),
            pairs=(),
        )

    family = AffineFamily(build, points=(0.5, 1.0))

    def solve(s: float) -> RobustFeedback | None:
        found = family.solve(s)
        return None if found is None else _rechecked(scale_uncertainty(system, s), region, found[1], ())

    low = min(tol, 1e-3)  # s = 0 itself has another structure; a tiny box stands for it
    return bisect_largest(
        solve,
        low,
        1.0,
        tol,
        f"the robust LMIs for {region.description} on the uncertainty scaled by",
        upper_known_infeasible=full_box_fails,
    )
