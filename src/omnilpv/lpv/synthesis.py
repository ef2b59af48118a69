"""State-feedback synthesis for switching polytopic LPV systems, LMIs (44)-(45): in each region the gain is scheduled
on the coordinates of the ``A`` vertices only, so the vertex LMIs with a common ``X`` and ``Gamma_i = K_i X`` cover
every point of the region exactly, and every objective (guaranteed cost, smallest gain, the paper's feasibility
problem) fixes the scale that the homogeneous LMIs lack (derivations: docs/theory/lmis.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..errors import ConfigError, InfeasibleDesignError, SolverError
from .certificate import certify
from .lmi import ClarabelModeller, raise_for_status
from .lmiregion import LMIRegion
from .problem import (
    check_options,
    implies_stability,
    make_modeller,
    matrix_row,
    region_symmetry,
    weight_factor,
    weight_root,
)
from .symmetry import RegionSymmetry
from .system import PolytopicRegion, SwitchingPolytopicSystem

__all__ = [
    "PolytopicRegion",
    "SwitchingPolytopicSystem",
    "StateFeedback",
    "synthesize",
    "DecayRateFamily",
    "SaturatedFeedback",
    "synthesize_saturated",
    "box_vertices",
    "formulate_lmis",
]


@dataclass(frozen=True, eq=False)
class StateFeedback:
    """Solution of the LMIs: common ``X``, vertex gains ``K[r]`` of shape ``(N_r, m, n)``.

    Convention: ``u = K(gamma) x`` closes the loop as ``A + B K``.
    """

    X: np.ndarray
    gains: tuple[np.ndarray, ...]
    solver: str
    status: str
    solve_time_s: float
    objective: str
    gain_bound: float
    """Largest spectral norm of a vertex gain."""
    solved_regions: int = 0
    """Regions whose LMIs went to the solver (the others are relabelled copies, :mod:`.symmetry`)."""


Objective = Literal["guaranteed_cost", "min_gain", "feasibility"]


def formulate_lmis(
    modeller: Any,
    system: SwitchingPolytopicSystem,
    region: LMIRegion,
    objective: str,
    Q_factor: np.ndarray,
    R_half: np.ndarray,
    margin: float,
    x_max: float,
    gain_bound: float | None,
) -> tuple[int, list[list[int]]]:
    """Write the LMIs once, against any modeller; returns the handles of X and of every Gamma_i.

    ``Q_factor`` is ``C`` with ``Q = C^T C`` (``r x n``, ``r`` the rank of ``Q``).
    """
    n, m = system.n_states, system.n_inputs
    r = Q_factor.shape[0]
    eye_n = np.eye(n)
    x_key, X = modeller.symmetric(n)
    gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions]
    if objective == "guaranteed_cost":
        _, Z = modeller.symmetric(n)
        modeller.psd(X, margin)
        modeller.psd(modeller.bmat([[Z, eye_n], [eye_n, X]]))  # Z >= X^-1
        modeller.minimize(modeller.trace(Z))
    elif objective == "min_gain":
        _, kappa = modeller.scalar()
        modeller.psd(X - eye_n)
        modeller.minimize(kappa)
    else:
        modeller.psd(X - eye_n)
        modeller.psd(x_max * eye_n - X)
        modeller.minimize(None)
    first_order = implies_stability(region)
    for reg, reg_gammas in zip(system.regions, gammas, strict=False):
        for A_i, (_, Gamma_i) in zip(reg.A, reg_gammas, strict=False):
            for B_w in reg.B:
                M = A_i @ X + B_w @ Gamma_i
                if objective == "guaranteed_cost":
                    # For a first-order region (Re z < -sigma) its block alpha X + beta He(M) takes the
                    # place of He(M): one LMI then implies (44), (45) and the cost bound of the
                    # sigma-shifted loop. Otherwise the cost LMI implies (44) and (45) stays apart.
                    top = region.block(X, M, bmat=modeller.bmat) if first_order else M + M.T
                    modeller.nsd(
                        modeller.bmat(
                            [
                                [top, X @ Q_factor.T, Gamma_i.T @ R_half],
                                [Q_factor @ X, -np.eye(r), np.zeros((r, m))],
                                [R_half @ Gamma_i, np.zeros((m, r)), -np.eye(m)],
                            ]
                        ),
                        margin,
                    )
                    if first_order:
                        continue
                elif not first_order:
                    modeller.nsd(M + M.T, margin)  # (44)
                modeller.nsd(region.block(X, M, bmat=modeller.bmat), margin)  # (45)
            if objective == "min_gain":
                modeller.psd(modeller.bmat([[X, Gamma_i.T], [Gamma_i, modeller.scaled_identity(kappa, m)]]))
            if gain_bound is not None:  # K X K^T <= g^2 I and X >= I give ||K_i||_2 <= g
                modeller.psd(modeller.bmat([[X, Gamma_i.T], [Gamma_i, gain_bound**2 * np.eye(m)]]))
    return x_key, [[key for key, _ in reg_gammas] for reg_gammas in gammas]


def _recover(
    outcome: Any,
    x_key: int,
    gamma_keys: list[list[int]],
    what: str,
    objective: str,
    formulation: str,
    solver: str,
    symmetry: RegionSymmetry,
) -> StateFeedback:
    raise_for_status(outcome, what)
    X_val = outcome.values[x_key]
    if X_val is None or not np.all(np.isfinite(X_val)):
        raise SolverError(f"synthesize: the solver reported {outcome.status!r} but returned no usable X")
    X_val = 0.5 * (X_val + X_val.T)
    X_inv = np.linalg.inv(X_val)
    gains = tuple(np.array([outcome.values[key] @ X_inv for key in keys]) for keys in gamma_keys)
    bound = max(float(np.max(np.linalg.norm(g, ord=2, axis=(1, 2)))) for g in gains)
    return StateFeedback(
        X=X_val,
        gains=symmetry.expand(gains),
        solver=f"{formulation}:{solver}",
        status=outcome.status,
        solve_time_s=outcome.solve_time_s,
        objective=objective,
        gain_bound=bound,
        solved_regions=len(symmetry.representatives),
    )


def synthesize(
    system: SwitchingPolytopicSystem,
    region: LMIRegion,
    *,
    objective: Objective = "guaranteed_cost",
    state_weight: np.ndarray | None = None,
    input_weight: np.ndarray | None = None,
    margin: float = 1e-6,
    x_max: float = 1e6,
    gain_bound: float | None = None,
    formulation: Literal["clarabel", "cvxpy"] = "clarabel",
    solver: str = "CLARABEL",
    use_symmetry: bool = True,
) -> StateFeedback:
    """Solve (44)-(45) for a common ``X`` and vertex gains, then recover ``K_i = Gamma_i X^-1``.

    Parameters
    ----------
    system
        Vertex systems of every region.
    region
        LMI region for the frozen closed-loop poles (``LMIRegion.halfplane(sigma)`` in the paper).
        When (45) implies (44) (a half-plane ``Re z < -sigma`` with ``sigma >= 0``), (44) is
        not passed to the solver; the certificate still checks it.
    objective
        ``"guaranteed_cost"`` (default), ``"min_gain"`` or ``"feasibility"``; see the
        module docstring.
    state_weight, input_weight
        ``Q`` (n x n) and ``R`` (m x m), symmetric positive semidefinite, for
        ``"guaranteed_cost"``; identity when omitted.
    margin
        Strictness margin: every LMI ``<= -margin * I``.
    x_max
        Upper bound of ``X`` for ``"feasibility"``.
    gain_bound
        Require ``||K_i||_2 <= gain_bound`` for every vertex gain (``"min_gain"`` or ``"feasibility"``).
    formulation
        ``"clarabel"`` builds Clarabel's conic form directly (fast); ``"cvxpy"``
        hands the same LMIs to cvxpy with ``solver`` (the reference).
    use_symmetry
        Solve only the regions that are not relabelled copies of others
        (:func:`~omnilpv.lpv.symmetry.find_region_symmetry`; the paper's quadrants
        are one quadrant and three copies) and map the gains onto the rest. The
        optimum is the same; ``False`` solves every region.

    Raises
    ------
    InfeasibleDesignError
        When the solver proves the LMIs infeasible.
    SolverError
        When the solver stops without a solution for another reason.
    """
    check_options(objective, margin, gain_bound)
    modeller = make_modeller(formulation, solver)
    n, m = system.n_states, system.n_inputs
    Q_factor = weight_factor(state_weight, n, "state_weight")
    R_half = weight_root(input_weight, m, "input_weight")
    symmetry = region_symmetry(system, use_symmetry, objective, R_half)
    x_key, gamma_keys = formulate_lmis(
        modeller, symmetry.reduce(system), region, objective, Q_factor, R_half, margin, x_max, gain_bound
    )
    outcome = modeller.solve()
    return _recover(
        outcome,
        x_key,
        gamma_keys,
        f"the LMIs (44)-(45) for {region.description}",
        objective,
        formulation,
        solver,
        symmetry,
    )


@dataclass(frozen=True, eq=False)
class SaturatedFeedback:
    """A design that knows the actuator limits, with the set it certifies.

    ``E = {e : e^T X^-1 e <= 1}`` is invariant and every trajectory from it converges
    at the LMI region's rate. ``mode="avoid"``: inside ``E`` no feedback exceeds its
    headroom (no saturation at all). ``mode="allow"``: saturation may occur inside
    ``E``; the generalised sector condition with the auxiliary gains ``G`` and the
    diagonal multiplier ``S`` keeps it stable. ``box_scale`` is the largest ``rho``
    with ``rho * box`` inside ``E``.
    """

    X: np.ndarray
    gains: tuple[np.ndarray, ...]
    aux_gains: tuple[np.ndarray, ...] | None
    S: np.ndarray | None
    headroom: np.ndarray
    box: np.ndarray
    box_scale: float
    mode: str
    status: str
    solve_time_s: float


def box_vertices(box: np.ndarray) -> np.ndarray:
    """Distinct vertices of the box ``|e_k| <= box_k`` (zero widths collapse)."""
    axes = [sorted({-b, b}) for b in np.asarray(box, dtype=float)]
    return np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(axes), -1).T


def synthesize_saturated(
    system: SwitchingPolytopicSystem,
    region: LMIRegion,
    *,
    headroom: np.ndarray,
    box: np.ndarray,
    mode: Literal["avoid", "allow"] = "avoid",
    max_extent: np.ndarray | None = None,
    margin: float = 1e-6,
    formulation: Literal["clarabel", "cvxpy"] = "clarabel",
    solver: str = "CLARABEL",
) -> SaturatedFeedback:
    """Saturation-aware synthesis: (44)-(45) plus input limits, with the largest certified set.

    The feedback of every input ``j`` may use ``headroom[j]`` (what the feedforward
    leaves of the saturation). The set ``E = {e^T X^-1 e <= 1}`` is made as large as
    possible in the direction of ``box`` (maximise ``rho`` with ``rho * box`` in ``E``:
    ``[[mu, v^T], [v, X]] >= 0`` for every box vertex ``v``, minimise ``mu = 1/rho^2``).

    * ``"avoid"``: ``K_i X K_i^T`` row by row below ``headroom^2``,
      ``[[h_j^2, Gamma_ij], [Gamma_ij^T, X]] >= 0``, so ``|K_i,j e| <= h_j`` on ``E``:
      the loop never saturates from ``E`` and stays the linear one, with (45).
    * ``"allow"``: the generalised sector condition for the dead-zone
      ``psi = v - sat(v)`` (Tarbouriech, Garcia, Gomes da Silva, Queinnec, 2011,
      Lemma 1.6 / Prop. 3.4, here with the switching polytopes): with ``W_i = G_i X``
      and ``S`` diagonal,
      ``[[2 sigma X + He(A_i X + B_w Gamma_i), B_w S - W_i^T], [S B_w^T - W_i, -2 S]] < 0``
      and ``[[X, (Gamma_i - W_i)_j^T], [(Gamma_i - W_i)_j, h_j^2]] >= 0``. Only for
      half-plane regions ``Re z < -sigma``.

    ``max_extent[k]`` (``inf``: none) bounds the extent of ``E`` along coordinate ``k``,
    ``X_kk <= max_extent_k^2``: how far the state may stray inside ``E``, e.g. so that
    the scheduling parameters stay in the polytope the vertices were built for.
    """
    h = np.asarray(headroom, dtype=float)
    b = np.asarray(box, dtype=float)
    n, m = system.n_states, system.n_inputs
    if h.shape != (m,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise ConfigError(
            f"synthesize_saturated: headroom must be {m} finite numbers > 0 (what the feedforward "
            f"leaves of the saturation on each input), got {headroom!r}"
        )
    if b.shape != (n,) or not np.all(np.isfinite(b)) or np.any(b < 0) or not np.any(b > 0):
        raise ConfigError(f"synthesize_saturated: box must be {n} finite numbers >= 0, not all zero, got {box!r}")
    if mode not in ("avoid", "allow"):
        raise ConfigError(f"synthesize_saturated: mode must be 'avoid' or 'allow', got {mode!r}")
    if mode == "allow" and not implies_stability(region):
        raise ConfigError("synthesize_saturated: mode 'allow' supports half-plane regions Re z < -sigma only")
    check_options("feasibility", margin, None)
    modeller = make_modeller(formulation, solver)
    x_key, X = modeller.symmetric(n)
    _, mu = modeller.scalar()
    gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions]
    aux = (
        [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions] if mode == "allow" else None
    )
    s_key, S = modeller.diagonal(m) if mode == "allow" else (None, None)
    modeller.psd(X, margin)
    if max_extent is not None:
        ext = np.asarray(max_extent, dtype=float)
        if ext.shape != (n,) or np.any(np.isnan(ext)) or np.any(ext <= 0):
            raise ConfigError(f"synthesize_saturated: max_extent must be {n} numbers > 0 (inf: no bound)")
        for k in np.flatnonzero(np.isfinite(ext)):
            pick = np.eye(n)[k : k + 1]
            modeller.psd(ext[k] ** 2 * np.eye(1) - pick @ X @ pick.T)
    for v in box_vertices(b):
        modeller.psd(modeller.bmat([[mu, v[None, :]], [v[:, None], X]]))
    modeller.minimize(mu)
    if S is not None:
        modeller.psd(S, margin)
    skip_44 = implies_stability(region)
    for r, (reg, reg_gammas) in enumerate(zip(system.regions, gammas, strict=False)):
        for i, (A_i, (_, Gamma_i)) in enumerate(zip(reg.A, reg_gammas, strict=False)):
            W_i = aux[r][i][1] if aux is not None else None
            for B_w in reg.B:
                M = A_i @ X + B_w @ Gamma_i
                if mode == "allow":
                    assert W_i is not None and S is not None  # both made above when mode == "allow"
                    modeller.nsd(
                        modeller.bmat(
                            [
                                [region.block(X, M, bmat=modeller.bmat), B_w @ S - W_i.T],
                                [S @ B_w.T - W_i, -2.0 * S],
                            ]
                        ),
                        margin,
                    )
                    continue
                if not skip_44:
                    modeller.nsd(M + M.T, margin)  # (44)
                modeller.nsd(region.block(X, M, bmat=modeller.bmat), margin)  # (45)
            limited = Gamma_i if W_i is None else Gamma_i - W_i
            for j in range(m):
                row = matrix_row(limited, j)
                modeller.psd(modeller.bmat([[X, row.T], [row, h[j] ** 2 * np.eye(1)]]))
    outcome = modeller.solve()
    base = _recover(
        outcome,
        x_key,
        [[k for k, _ in g] for g in gammas],
        f"the saturation-aware LMIs ({mode}) for {region.description}",
        "saturation",
        formulation,
        solver,
        RegionSymmetry.identity(len(system.regions), m),
    )
    X_inv = np.linalg.inv(base.X)
    G = tuple(np.array([outcome.values[k] @ X_inv for k, _ in g]) for g in aux) if aux is not None else None
    mu_val = float(np.asarray(outcome.values[1]).ravel()[0])
    S_val = np.diag(np.diag(np.atleast_2d(outcome.values[s_key]))) if s_key is not None else None
    return SaturatedFeedback(
        X=base.X,
        gains=base.gains,
        aux_gains=tuple(G) if G is not None else None,
        S=S_val,
        headroom=h,
        box=b,
        box_scale=1.0 / np.sqrt(mu_val),
        mode=mode,
        status=base.status,
        solve_time_s=base.solve_time_s,
    )


class DecayRateFamily:
    """The LMIs for ``Re z < -sigma`` built once, solved for any ``sigma`` (sweeps, bisection).

    ``sigma`` enters the conic data linearly (the coefficient ``2 sigma`` of ``X`` in (45)),
    so two builds, at ``sigma = 0`` and ``sigma = 1``, give ``A(sigma) = A0 + sigma (A1 - A0)``
    for every other value without rebuilding anything.
    """

    def __init__(
        self,
        system: SwitchingPolytopicSystem,
        *,
        objective: Objective = "feasibility",
        state_weight: np.ndarray | None = None,
        input_weight: np.ndarray | None = None,
        margin: float = 1e-6,
        x_max: float = 1e6,
        gain_bound: float | None = None,
        use_symmetry: bool = True,
    ) -> None:
        check_options(objective, margin, gain_bound)
        n, m = system.n_states, system.n_inputs
        Q_factor = weight_factor(state_weight, n, "state_weight")
        R_half = weight_root(input_weight, m, "input_weight")
        self.objective = objective
        self._system = system  # the whole system: what max_sigma's certificate checks
        self._symmetry = region_symmetry(system, use_symmetry, objective, R_half)
        system = self._symmetry.reduce(system)
        builds = []
        for sigma in (0.0, 1.0):
            modeller = ClarabelModeller()
            keys = formulate_lmis(
                modeller, system, LMIRegion.halfplane(sigma), objective, Q_factor, R_half, margin, x_max, gain_bound
            )
            builds.append((modeller, keys, modeller.assemble()))
        (self._modeller, (self._x_key, self._gamma_keys), (A0, b, q, cones)), (_, _, (A1, b1, _, cones1)) = builds
        if cones != cones1 or not np.array_equal(b, b1):
            raise RuntimeError("DecayRateFamily: the two builds differ in structure")  # cannot happen by construction
        self._A0, self._dA, self._b, self._q, self._cones = A0, (A1 - A0).tocsc(), b, q, cones

    def solve(self, sigma: float) -> StateFeedback:
        """Solve for ``Re z < -sigma``; raises :class:`InfeasibleDesignError` when infeasible."""
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ConfigError(f"sigma must be a finite number >= 0, got {sigma!r}")
        A = (self._A0 + sigma * self._dA).tocsc()
        outcome = self._modeller.solve(data=(A, self._b, self._q, self._cones))
        return _recover(
            outcome,
            self._x_key,
            self._gamma_keys,
            f"the LMIs (44)-(45) for Re z < {-sigma:g}",
            self.objective,
            "clarabel",
            "CLARABEL",
            self._symmetry,
        )

    def max_sigma(self, *, upper: float = 100.0, tol: float = 1e-3) -> tuple[float, StateFeedback]:
        """Largest ``sigma`` in ``[0, upper]`` whose solution :func:`~.certificate.certify` accepts, by
        bisection to ``tol``; with that solution.

        A point counts as feasible only when the NumPy check passes its numbers: near the limit the
        solver reports "optimal" for iterates on the boundary, or fails numerically (a
        :class:`SolverError`); both count as "not proven" there instead of ending the search.
        """
        best = self._proven(0.0)
        if best is None:
            raise InfeasibleDesignError("the LMIs are infeasible (or not certified) even for sigma = 0")
        top = self._proven(upper)
        if top is not None:
            return upper, top
        lo, hi, found = 0.0, upper, (0.0, best)
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            solution = self._proven(mid)
            if solution is None:
                hi = mid
            else:
                lo, found = mid, (mid, solution)
        return found

    def _proven(self, sigma: float) -> StateFeedback | None:
        try:
            solution = self.solve(sigma)
        except (InfeasibleDesignError, SolverError):
            return None
        check = certify(self._system, LMIRegion.halfplane(sigma), solution.X, solution.gains, raise_on_failure=False)
        return solution if check.passed else None
