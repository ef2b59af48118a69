"""Robust invariant sets: common ``X``, gains and the largest ``nu`` with ``He(A_cl X) + alpha X + nu Q <= 0``
at every vertex of scheduling x uncertainty, so that for an exogenous input ``w w^T <= Q`` the set
``E = {x^T X^-1 x <= 1}`` attracts to the level ``gamma = 1 / (alpha nu)`` without saturating
(``docs/theory/lyapunov.md``)."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ...errors import ConfigError, InfeasibleDesignError
from ...validate import number
from ..lmi import ClarabelModeller, raise_for_status
from ..problem import AffineFamily, bisect_largest, check_options, matrix_row, region_symmetry, symmetric_value
from ..symmetry import RegionSymmetry
from .conditions import RobustFeedback
from .uncertain import UncertainRegion, UncertainSwitchingSystem, scale_uncertainty
from .vertex_symmetry import VertexSymmetry, find_vertex_symmetry

__all__ = ["synthesize_invariant_set", "invariant_set_inputs", "invariant_set_max_scale", "scaled_problem"]


def synthesize_invariant_set(
    system: UncertainSwitchingSystem,
    *,
    alpha: float,
    headroom: np.ndarray,
    disturbance_bound: np.ndarray,
    max_extent: np.ndarray | None = None,
    state_scale: np.ndarray | None = None,
    margin: float = 1e-9,
    vertex_symmetry: bool = True,
) -> tuple[RobustFeedback, float]:
    """Robust gains with an attracting invariant set ``F`` for a bounded exogenous input, inside a set ``E``.

    For ``x' = A_cl x + w`` with ``w w^T <= Q`` (``disturbance_bound``; e.g. ``Q`` the shape
    matrix of an ellipsoid ``w^T Q^-1 w <= 1`` holding every ``w``), find a common ``X``,
    ``K_i = Gamma_i X^-1`` and the largest ``nu`` with, at every vertex of scheduling x uncertainty,

        ``He((A_i + dA_u) X + T_u B_w Gamma_i) + alpha X + nu Q <= 0``     (S-procedure)

    and no saturation on ``E = {x^T X^-1 x <= 1}`` (``[[h_j^2, Gamma_ij], [Gamma_ij^T, X]] >= 0``,
    so ``|K_ij x| <= h_j`` there), ``X_kk <= max_extent_k^2``. By a Schur complement the first
    gives ``[[He(A X) + alpha X, w], [w^T, -1/nu]] <= 0``, i.e. with ``V = x^T X^-1 x``:

        ``V' <= -alpha (V - gamma)``,  ``gamma = 1 / (alpha nu)``,

    for every plant of the polytope at every instant: ``V(t) <= gamma + (V(0) - gamma) e^(-alpha t)``,
    and every level set above ``gamma`` is invariant. ``alpha >= 2 sigma`` also places the frozen
    poles in ``Re z < -sigma``. ``state_scale`` (``D``, positive) solves in ``x = D z``, which keeps
    the numbers near one when the coordinates have very different sizes. ``vertex_symmetry`` writes one
    vertex LMI per orbit of the symmetries inside each region, on the solutions they leave unchanged (the
    same optimum; ``False``: every vertex). Returns the feedback and ``gamma``.
    """
    h, Q, D, ext = invariant_set_inputs(
        "synthesize_invariant_set",
        system,
        alpha=alpha,
        headroom=headroom,
        disturbance_bound=disturbance_bound,
        max_extent=max_extent,
        state_scale=state_scale,
        margin=margin,
    )
    scaled, Qz, Di = scaled_problem(system, Q, D)
    # a relabelling of the inputs must keep each input's headroom: P^T diag(h) P = diag(h)
    symmetry = region_symmetry(scaled.proxy(), True, "guaranteed_cost", np.diag(h))
    modeller = ClarabelModeller()
    recover = _formulate_invariant(
        modeller,
        scaled,
        symmetry,
        alpha=alpha,
        h=h,
        Qz=Qz,
        ext=ext,
        D=D,
        margin=margin,
        vertex_symmetry=vertex_symmetry,
    )
    outcome = modeller.solve()
    raise_for_status(outcome, f"the robust invariant-set LMIs (alpha = {alpha:g})")
    solution, nu_val = recover(outcome, outcome.solve_time_s)
    if not nu_val > 0:
        raise InfeasibleDesignError(
            f"the robust invariant-set LMIs (alpha = {alpha:g}) admit no bound on the "
            "exogenous input (nu = 0): lower alpha or the disturbance"
        )
    return solution, 1.0 / (alpha * nu_val)


def invariant_set_inputs(
    caller: str,
    system: UncertainSwitchingSystem,
    *,
    alpha: float,
    headroom: Any,
    disturbance_bound: Any,
    max_extent: Any,
    state_scale: Any,
    margin: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The checked ``(h, Q, D, extent)`` of an invariant-set problem (:func:`synthesize_invariant_set` and the
    saturation-allowing :func:`~omnilpv.lpv.robust_saturated.synthesize_robust_saturated`); errors name ``caller``."""
    h = np.asarray(headroom, dtype=float)
    Q = np.asarray(disturbance_bound, dtype=float)
    n, m = system.n_states, system.n_inputs
    if not (np.isfinite(alpha) and alpha > 0):
        raise ConfigError(f"{caller}: alpha must be a finite number > 0, got {alpha!r}")
    if h.shape != (m,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise ConfigError(f"{caller}: headroom must be {m} finite numbers > 0, got {headroom!r}")
    if (
        Q.shape != (n, n)
        or not np.all(np.isfinite(Q))
        or not np.allclose(Q, Q.T)
        or np.linalg.eigvalsh(Q)[0] < -1e-12 * max(1.0, float(np.max(np.abs(Q))))
    ):
        raise ConfigError(f"{caller}: disturbance_bound must be a symmetric PSD {n}x{n} matrix")
    D = np.ones(n) if state_scale is None else np.asarray(state_scale, dtype=float)
    if D.shape != (n,) or not np.all(np.isfinite(D)) or np.any(D <= 0):
        raise ConfigError(f"{caller}: state_scale must be {n} finite numbers > 0")
    check_options("feasibility", margin, None)
    return h, Q, D, _extent(max_extent, n, caller)


def _extent(max_extent: np.ndarray | None, n: int, caller: str = "synthesize_invariant_set") -> np.ndarray:
    if max_extent is None:
        return np.full(n, np.inf)
    ext = np.asarray(max_extent, dtype=float)
    if ext.shape != (n,) or np.any(np.isnan(ext)) or np.any(ext <= 0):
        raise ConfigError(f"{caller}: max_extent must be {n} numbers > 0 (inf: no bound)")
    return ext


def scaled_problem(
    system: UncertainSwitchingSystem, Q: np.ndarray, D: np.ndarray
) -> tuple[UncertainSwitchingSystem, np.ndarray, np.ndarray]:
    """In ``z = D^-1 x``: ``A -> D^-1 A D``, ``B -> D^-1 B``, ``Q -> D^-1 Q D^-1`` (then ``X -> D^-1 X D^-1``,
    ``K -> K D``)."""
    Di = 1.0 / D
    scaled = UncertainSwitchingSystem(
        tuple(
            UncertainRegion(
                Di[:, None] * r.A * D,
                Di[:, None] * r.B,
                Di[:, None] * r.dA * D,
                Di[:, None] * r.T * D,
                r.lyapunov_index,
            )
            for r in system.regions
        )
    )
    return scaled, Di[:, None] * Q * Di, Di


def _formulate_invariant(
    modeller: Any,
    scaled: UncertainSwitchingSystem,
    symmetry: RegionSymmetry,
    *,
    alpha: float,
    h: np.ndarray,
    Qz: np.ndarray,
    ext: np.ndarray,
    D: np.ndarray,
    margin: float,
    vertex_symmetry: bool = False,
) -> Callable[[Any, float], tuple[RobustFeedback, float]]:
    """The invariant-set LMIs of :func:`synthesize_invariant_set` in the scaled coordinates; returns the
    recovery ``outcome, time -> (feedback in x, nu)``. ``vertex_symmetry``: one LMI per orbit of the
    symmetries inside each region (:mod:`omnilpv.lpv.robust.vertex_symmetry`), on invariant ``X`` and gains."""
    n, m = scaled.n_states, scaled.n_inputs
    reduced = scaled.reduce(symmetry)
    groups = (
        [
            find_vertex_symmetry(reg, state_invariants=[Qz], state_vectors=[ext / D], input_vectors=[h])
            for reg in reduced.regions
        ]
        if vertex_symmetry
        else None
    )
    if groups is None:
        x_key, X = modeller.symmetric(n)
        nu_key, nu = modeller.scalar()
        gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in reduced.regions]
        vertices = [
            [(v, 1) for v in itertools.product(range(reg.A.shape[0]), range(reg.n_uncertain), range(reg.B.shape[0]))]
            for reg in reduced.regions
        ]
    else:  # one LMI per orbit, on the solutions the groups leave unchanged (exact: docs/theory/lyapunov.md)
        x_key, X = modeller.structured(_invariant_basis([S for g in groups for S in g.states], symmetric=True))
        nu_key, nu = modeller.scalar()
        gammas = [_invariant_gains(modeller, g, m, n) for g in groups]
        vertices = [g.vertex_orbits() for g in groups]
    modeller.psd(X, margin)
    modeller.psd(nu)
    modeller.minimize(-1.0 * nu)
    for k in np.flatnonzero(np.isfinite(ext)):
        pick = np.eye(n)[k : k + 1]
        modeller.psd((ext[k] / D[k]) ** 2 * np.eye(1) - pick @ X @ pick.T)
    nuQ = modeller.bmat([[Qz[a, b] * nu for b in range(n)] for a in range(n)])
    for reg, reg_gammas, reg_vertices in zip(reduced.regions, gammas, vertices, strict=True):
        for (i, u, w), _ in reg_vertices:
            M = (reg.A[i] + reg.dA_at(i)[u]) @ X + (reg.T[u] @ reg.B[w]) @ reg_gammas[i][1]
            modeller.nsd(M + M.T + alpha * X + nuQ, margin)
        for _, Gamma_i in reg_gammas:
            for j in range(m):
                row = matrix_row(Gamma_i, j)
                modeller.psd(modeller.bmat([[X, row.T], [row, h[j] ** 2 * np.eye(1)]]))

    def recover(outcome: Any, elapsed: float) -> tuple[RobustFeedback, float]:
        Xz = symmetric_value(outcome.values[x_key])
        Xz_inv = np.linalg.inv(Xz)
        gains_z = symmetry.expand([np.array([outcome.values[k] @ Xz_inv for k, _ in g]) for g in gammas])
        nu_val = float(np.asarray(outcome.values[nu_key]).ravel()[0])
        X_val = D[:, None] * Xz * D
        gains = tuple(K / D for K in gains_z)
        return (
            RobustFeedback(
                X_val,
                gains,
                "common",
                None,
                float("nan"),
                outcome.status,
                elapsed,
                "invariant_set",
                scaled.n_lmis,
                len(symmetry.representatives),
            ),
            nu_val,
        )

    return recover


def invariant_set_max_scale(
    system: UncertainSwitchingSystem,
    *,
    alpha: float,
    headroom: np.ndarray,
    disturbance_bound: np.ndarray,
    level_limit: float,
    max_extent: np.ndarray | None = None,
    state_scale: np.ndarray | None = None,
    tol: float = 0.01,
    margin: float = 1e-9,
    full_box_fails: bool = False,
) -> tuple[float, float]:
    """Largest ``s`` in ``(0, 1]`` for which :func:`synthesize_invariant_set` on :func:`scale_uncertainty`
    ``(system, s)``, with the exogenous bound ``s^2 Q``, attracts to a level ``gamma(s) < level_limit``;
    returns ``(s, gamma(s))``. One problem, built once.

    The exogenous input is linear in the uncertainty (``w = -G d``), so its bound scales as
    ``Q(s) = s^2 Q``; with ``nu' = s^2 nu`` the S-procedure term is ``nu' Q``, the vertex LMIs are affine
    in ``s`` and the objective (``max nu'``) does not change: ``gamma(s) = s^2 / (alpha nu'(s))``. A
    larger box only adds mismatch and plants, so the feasible scales form an interval from 0.
    ``full_box_fails`` (the caller has just found ``s = 1`` without a promise) saves the solves at the ends.
    """
    h = np.asarray(headroom, dtype=float)
    Q = np.asarray(disturbance_bound, dtype=float)
    n = system.n_states
    D = np.ones(n) if state_scale is None else np.asarray(state_scale, dtype=float)
    number("invariant_set_max_scale: level_limit", level_limit, minimum=0.0, exclusive=True)
    ext = _extent(max_extent, n)
    scaled, Qz, _ = scaled_problem(system, Q, D)
    symmetry = region_symmetry(scaled.proxy(), True, "guaranteed_cost", np.diag(h))

    def build(modeller: Any, s: float) -> Any:
        return _formulate_invariant(
            modeller, scale_uncertainty(scaled, s), symmetry, alpha=alpha, h=h, Qz=Qz, ext=ext, D=D, margin=margin
        )

    family = AffineFamily(build, points=(0.5, 1.0))

    def solve(s: float) -> float | None:
        found = family.solve(s)
        if found is None:
            return None
        nu_prime = found[1][1]
        gamma = s * s / (alpha * nu_prime) if nu_prime > 0 else np.inf
        return gamma if gamma < level_limit else None

    s, gamma = bisect_largest(
        solve,
        min(tol, 1e-3),
        1.0,
        tol,
        "the robust invariant-set LMIs on the uncertainty scaled by",
        upper_known_infeasible=full_box_fails,
    )
    return s, float(gamma)


def _invariant_basis(
    states: Sequence[np.ndarray], *, symmetric: bool = False, inputs: Sequence[np.ndarray] = ()
) -> np.ndarray:
    """An orthonormal basis ``(K, rows, cols)`` of the matrices ``Y`` with ``P^T Y S^T = Y`` for every pair
    ``(S, P)`` (``X = S X S^T`` with ``symmetric`` and no ``inputs``)."""
    n = states[0].shape[0]
    rows = inputs[0].shape[0] if inputs else n
    if symmetric:
        iu, ju = np.triu_indices(n)
        start = np.zeros((iu.size, n, n))
        start[np.arange(iu.size), iu, ju] = start[np.arange(iu.size), ju, iu] = 1.0
    else:
        start = np.eye(rows * n).reshape(rows * n, rows, n)
    lefts = [P.T for P in inputs] if inputs else list(states)
    flat = start.reshape(len(start), -1).T  # columns: the starting matrices
    moved = [
        np.einsum("ab,kbc,dc->kad", L, start, S).reshape(len(start), -1).T - flat
        for L, S in zip(lefts, states, strict=True)
    ]
    gram = sum(M.T @ M for M in moved)  # integer entries: the null space is exact
    vals, vecs = np.linalg.eigh(gram)
    coefficients = vecs[:, vals <= 1e-9 * max(1.0, float(vals.max()))].T  # null-space combinations
    basis = np.einsum("kc,cab->kab", coefficients, start)
    norms = np.sqrt(np.sum(basis**2, axis=(1, 2)))
    return basis / norms[:, None, None]


def _invariant_gains(modeller: Any, group: VertexSymmetry, m: int, n: int) -> list[tuple[int, Any]]:
    """Gains ``Gamma_i`` with ``Gamma_(g i) = P_g^T Gamma_i S_g^T``: one structured variable per orbit of the
    scheduling vertices (invariant under its stabiliser), the others its images; ``(handle, expression)``."""
    out: dict[int, tuple[int, Any]] = {}
    for i0, stabiliser, image in group.gain_orbits():
        key, Gamma = modeller.structured(
            _invariant_basis([group.states[g] for g in stabiliser], inputs=[group.inputs[g] for g in stabiliser])
        )
        out[i0] = (key, Gamma)
        for i, g in image.items():
            if i != i0:
                expr = group.inputs[g].T @ Gamma @ group.states[g].T
                out[i] = (modeller.track(expr), expr)
    return [out[i] for i in range(group.gain_map.shape[1])]
