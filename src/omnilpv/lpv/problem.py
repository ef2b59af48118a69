"""Pieces shared by every LMI problem of the layer: option checks, the back end, weights, the region symmetry
to exploit, and the one-scalar families that bisections solve without rebuilding (theory:
``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import ConfigError, InfeasibleDesignError, SolverError
from .lmi import ClarabelModeller, CvxpyModeller
from .lmiregion import LMIRegion
from .symmetry import RegionSymmetry, find_region_symmetry
from .system import SwitchingPolytopicSystem

__all__ = [
    "AffineFamily",
    "bisect_largest",
    "check_options",
    "implies_stability",
    "make_modeller",
    "matrix_row",
    "region_symmetry",
    "symmetric_value",
    "weight_factor",
    "weight_root",
]


def implies_stability(region: LMIRegion) -> bool:
    """True when (45) implies (44): a first-order region ``alpha X + beta He(M) < 0`` with alpha >= 0 < beta."""
    return region.order == 1 and region.beta[0, 0] > 0 and region.alpha[0, 0] >= 0


def check_options(objective: str, margin: float, gain_bound: float | None) -> None:
    """Refuse an unknown objective, a negative or non-finite margin, or a gain bound the objective cannot hold."""
    if not (np.isfinite(margin) and margin >= 0):
        raise ConfigError(f"synthesize: margin must be finite and >= 0, got {margin!r}")
    if objective not in ("guaranteed_cost", "min_gain", "feasibility"):
        raise ConfigError(
            f"synthesize: objective must be 'guaranteed_cost', 'min_gain' or 'feasibility', got {objective!r}"
        )
    if gain_bound is not None:
        if not (np.isfinite(gain_bound) and gain_bound > 0):
            raise ConfigError(f"synthesize: gain_bound must be finite and > 0, got {gain_bound!r}")
        if objective == "guaranteed_cost":
            raise ConfigError("synthesize: gain_bound needs objective 'min_gain' or 'feasibility' (X >= I)")


def make_modeller(formulation: str, solver: str) -> Any:
    """The back end of ``formulation``: Clarabel's conic form built directly, or cvxpy with ``solver``."""
    if formulation == "clarabel":
        if solver.upper() != "CLARABEL":
            raise ConfigError(
                f"synthesize: formulation 'clarabel' uses Clarabel; for solver {solver!r} use formulation='cvxpy'"
            )
        return ClarabelModeller()
    if formulation == "cvxpy":
        return CvxpyModeller(solver)
    raise ConfigError(f"synthesize: formulation must be 'clarabel' or 'cvxpy', got {formulation!r}")


def region_symmetry(
    system: SwitchingPolytopicSystem, use_symmetry: bool, objective: str, R_half: np.ndarray
) -> RegionSymmetry:
    """The region symmetry to exploit: none when switched off, or when the relabelling would
    change the input weight of a guaranteed-cost objective (``P^T R P = R`` holds exactly when
    ``P^T R^(1/2) P = R^(1/2)``, the symmetric root being unique). The other objectives do not
    see ``R``."""
    if use_symmetry:
        found = find_region_symmetry(system)
        if not found.is_trivial and (objective != "guaranteed_cost" or found.preserves(R_half)):
            return found
    return RegionSymmetry.identity(len(system.regions), system.n_inputs)


def matrix_row(M: Any, j: int) -> Any:
    """Row ``j`` of a modeller expression, as a 1 x n matrix."""
    return np.eye(M.shape[0])[j : j + 1] @ M


def weight_factor(weight: np.ndarray | None, size: int, name: str) -> np.ndarray:
    """``C`` with ``C^T C = weight`` and as many rows as the weight's rank (smaller LMIs)."""
    root = weight_root(weight, size, name)
    vals, vecs = np.linalg.eigh(root)
    keep = vals > 1e-12 * max(1.0, float(vals.max()))
    return (vecs[:, keep] * vals[keep]).T if keep.any() else np.zeros((1, size))


def weight_root(weight: np.ndarray | None, size: int, name: str) -> np.ndarray:
    """Symmetric square root of a PSD weight matrix (identity when ``None``)."""
    if weight is None:
        return np.eye(size)
    W = np.asarray(weight, dtype=float)
    if W.shape != (size, size) or not np.all(np.isfinite(W)) or not np.allclose(W, W.T):
        raise ConfigError(f"synthesize: {name} must be a finite symmetric {size}x{size} matrix, got shape {W.shape}")
    vals, vecs = np.linalg.eigh(W)
    if vals.min() < -1e-12 * max(1.0, vals.max()):
        raise ConfigError(f"synthesize: {name} must be positive semidefinite, smallest eigenvalue {vals.min():.3g}")
    return (vecs * np.sqrt(np.clip(vals, 0.0, None))) @ vecs.T


def symmetric_value(value: Any) -> np.ndarray:
    """A solver's Lyapunov matrix, symmetrised; :class:`SolverError` when it is not finite."""
    X = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(X)):
        raise SolverError("synthesize_robust: the solver returned a non-finite Lyapunov matrix")
    return 0.5 * (X + X.T)


class AffineFamily:
    """A problem whose conic data is affine in one scalar ``t``, built at two values and solved at any.

    ``build(modeller, t)`` writes the LMIs at ``t`` and returns the recovery of the feedback; the
    two builds must share their structure (the same variables, cones and constants), which holds
    when ``t`` only multiplies variables by constants, as ``sigma`` does in ``2 sigma X`` or a
    scale ``s`` of the uncertainty does in ``s dA_u X``.
    """

    def __init__(self, build: Callable[[Any, float], Any], points: tuple[float, float] = (0.0, 1.0)) -> None:
        t0, t1 = points
        builds = []
        for t in points:
            modeller = ClarabelModeller()
            recover = build(modeller, t)
            builds.append((modeller, recover, modeller.assemble()))
        (self._modeller, self._recover, (A0, b, q, cones)), (_, _, (A1, b1, q1, cones1)) = builds
        if cones != cones1 or b.shape != b1.shape or not (np.allclose(b, b1) and np.allclose(q, q1)):
            raise RuntimeError("AffineFamily: the two builds differ in structure")  # a bug of the caller
        self._t0, self._A0, self._slope = t0, A0, ((A1 - A0) / (t1 - t0)).tocsc()
        self._b, self._q, self._cones = b, q, cones
        self.elapsed = 0.0

    def solve(self, t: float) -> tuple[Any, Any] | None:
        """``(outcome, feedback)`` at ``t``, or ``None`` when the solver finds no solution."""
        outcome = self._modeller.solve(
            data=((self._A0 + (t - self._t0) * self._slope).tocsc(), self._b, self._q, self._cones)
        )
        self.elapsed += outcome.solve_time_s
        if outcome.status not in ("optimal", "optimal_inaccurate"):
            return None
        return outcome, self._recover(outcome, self.elapsed)


def bisect_largest(
    solve: Callable[[float], Any],
    lower: float,
    upper: float,
    tol: float,
    what: str,
    *,
    upper_known_infeasible: bool = False,
) -> tuple[float, Any]:
    """Largest ``t`` in ``[lower, upper]`` with ``solve(t)`` not ``None`` (feasibility falls with ``t``).

    ``upper_known_infeasible`` (the caller has just failed there) skips both end solves: ``lower``
    is solved only if no midpoint is feasible.
    """
    best = None
    if not upper_known_infeasible:
        best = solve(lower)
        if best is None:
            raise InfeasibleDesignError(f"{what} are infeasible even at {lower:g}")
        top = solve(upper)
        if top is not None:
            return upper, top
    lo, hi = lower, upper
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        found = solve(mid)
        if found is None:
            hi = mid
        else:
            lo, best = mid, found
    if best is None:
        best = solve(lower)
        if best is None:
            raise InfeasibleDesignError(f"{what} are infeasible even at {lower:g}")
    return lo, best
