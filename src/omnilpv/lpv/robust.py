"""Robust synthesis of switching polytopic LPV systems over constant parameter uncertainty.

In each switching region the plant is

    ``x' = (A(gamma) + dA(mu)) x + T(mu) B(delta) u``,   ``u = K(gamma) x``

with ``A(gamma) = sum_i gamma_i A_i`` scheduled (the gain follows it),
``B(delta) = sum_w delta_w B_w`` (measured or not, the gain does not follow it),
and the uncertainty ``mu`` (unknown, constant: the robot you have) a convex
combination of uncertainty vertices ``(dA_u, T_u)``: an additive perturbation of
``A`` and a left multiplier of ``B``. The closed loop

    ``sum_i sum_w sum_u gamma_i delta_w mu_u (A_i + dA_u + T_u B_w K_i)``

is a convex combination of vertex closed loops (product weights: each factor's
weights sum to one), so a condition affine in the closed-loop matrix that holds at
every vertex ``(i, w, u)`` holds everywhere. Two conditions are offered:

* ``lyapunov="common"``: one ``X > 0`` for every scheduling point and every robot,
  ``alpha X + beta He(M) < 0`` with ``M = (A_i + dA_u) X + T_u B_w Gamma_i``,
  ``K_i = Gamma_i X^-1`` (the nominal LMIs (44)-(45) at every uncertainty vertex).
  The nominal vertices (``dA = 0``, ``T = I``) also carry the guaranteed-cost LMI of
  :func:`~omnilpv.lpv.synthesis.synthesize`, so the cost is that of the nominal plant.
* ``lyapunov="parameter"``: ``X(mu) = sum_u mu_u X_u``, a Lyapunov matrix that
  depends on the (constant) uncertainty, with a common slack ``G`` and
  ``K_i = L_i G^-1``: the extended LMI (Apkarian, Tuan and Bernussou, IEEE TAC
  46(12), 2001; the form of Pipeleers, Demeulenaere, Swevers, Vandenberghe,
  Syst. Control Lett. 58, 2009, eq. (6))

      ``[[He(Abar G), X_u - G^T + eps Abar G], [X_u - G + eps G^T Abar^T, -eps He(G)]] < 0``

  with ``Abar G = (A_i + dA_u + sigma I) G + T_u B_w L_i``. Multiplying by ``[I, Abar]``
  on the left and its transpose on the right leaves ``Abar X + X Abar^T < 0``; it is
  affine in ``(X_u, G, L_i)`` and in each parameter group, so the vertices suffice.
  With ``G = X_u = X`` and small ``eps`` it contains the common condition. Half-plane
  regions ``Re z < -sigma`` only; ``eps`` (a time constant) is searched on a short grid.

The design is checked again in NumPy by :func:`certify_robust` from the numbers alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal, Sequence

import numpy as np

from ..errors import CertificateError, ConfigError, InfeasibleDesignError, SolverError
from .lmi import ClarabelModeller, raise_for_status
from .lmiregion import LMIRegion
from .symmetry import RegionSymmetry
from .synthesis import _check_options, _formulate, _implies_stability, _make_modeller, _row, _symmetry, \
    _weight_factor, _weight_root
from .system import PolytopicRegion, SwitchingPolytopicSystem

__all__ = ["UncertainRegion", "UncertainSwitchingSystem", "RobustFeedback", "RobustCertificate",
           "synthesize_robust", "synthesize_invariant_set", "certify_robust", "robust_max_sigma",
           "vertex_closed_loops"]

Lyapunov = Literal["common", "parameter"]


@dataclass(frozen=True, eq=False)
class UncertainRegion:
    """One switching region: scheduled ``A`` ``(N, n, n)``, inputs ``B`` ``(W, n, m)``,
    uncertainty vertices ``dA`` ``(U, n, n)`` and ``T`` ``(U, n, n)`` (pairs)."""

    A: np.ndarray
    B: np.ndarray
    dA: np.ndarray
    T: np.ndarray
    lyapunov_index: np.ndarray | None = None
    """For ``lyapunov="parameter"``: the Lyapunov matrix of each uncertainty vertex. Vertices that
    differ only in a coordinate that varies in time (not a constant parameter) must share one;
    ``None``: every vertex its own (all coordinates constant)."""

    def __post_init__(self) -> None:
        nominal = PolytopicRegion(self.A, self.B)  # validates A and B
        n = nominal.A.shape[1]
        dA, T = np.asarray(self.dA, dtype=float), np.asarray(self.T, dtype=float)
        if dA.ndim != 3 or dA.shape[1:] != (n, n) or T.shape != dA.shape:
            raise ConfigError(f"UncertainRegion: dA and T must both have shape (U, {n}, {n}), got {dA.shape} "
                              f"and {T.shape}")
        if not (np.all(np.isfinite(dA)) and np.all(np.isfinite(T))):
            raise ConfigError("UncertainRegion: uncertainty vertices must be finite")
        index = np.arange(dA.shape[0]) if self.lyapunov_index is None else np.asarray(self.lyapunov_index)
        if index.shape != (dA.shape[0],) or index.dtype.kind not in "iu" or index.min() < 0 or \
                set(index.tolist()) != set(range(int(index.max()) + 1)):
            raise ConfigError("UncertainRegion: lyapunov_index must give each uncertainty vertex an index "
                              "0..L-1, every index used")
        for name, value in (("A", nominal.A), ("B", nominal.B), ("dA", dA), ("T", T), ("lyapunov_index", index)):
            object.__setattr__(self, name, value)

    @property
    def n_lyapunov(self) -> int:
        return int(self.lyapunov_index.max()) + 1

    @property
    def nominal(self) -> PolytopicRegion:
        return PolytopicRegion(self.A, self.B)

    @property
    def n_uncertain(self) -> int:
        return int(self.dA.shape[0])


@dataclass(frozen=True, eq=False)
class UncertainSwitchingSystem:
    """A switching polytopic LPV system with constant polytopic uncertainty, one region per switching region."""

    regions: tuple[UncertainRegion, ...]

    def __post_init__(self) -> None:
        regions = tuple(self.regions)
        SwitchingPolytopicSystem(tuple(r.nominal for r in regions))  # validates shapes agree
        object.__setattr__(self, "regions", regions)

    @property
    def nominal(self) -> SwitchingPolytopicSystem:
        """The system at ``dA = 0``, ``T = I`` (which need not be an uncertainty vertex)."""
        return SwitchingPolytopicSystem(tuple(r.nominal for r in self.regions))

    @property
    def n_states(self) -> int:
        return self.nominal.n_states

    @property
    def n_inputs(self) -> int:
        return self.nominal.n_inputs

    @property
    def n_lmis(self) -> int:
        """Vertex conditions over scheduling x uncertainty: the sum of ``N_r W_r U_r``."""
        return sum(r.A.shape[0] * r.B.shape[0] * r.n_uncertain for r in self.regions)

    def proxy(self) -> SwitchingPolytopicSystem:
        """A system whose region symmetries are exactly this one's (``A``, ``dA``, ``T`` stacked as ``A``).

        ``B^(r) = B^(p) P`` gives ``T_u B^(r) = T_u B^(p) P``: with equal ``A``, ``dA`` and ``T`` a
        relabelled region's vertex conditions are the representative's, as in :mod:`.symmetry`.
        """
        return SwitchingPolytopicSystem(tuple(
            PolytopicRegion(np.concatenate([r.A, r.dA, r.T, r.lyapunov_index[:, None, None] * np.ones_like(r.T)]),
                            r.B) for r in self.regions))

    def reduce(self, symmetry: RegionSymmetry) -> "UncertainSwitchingSystem":
        return UncertainSwitchingSystem(tuple(self.regions[p] for p in symmetry.representatives))


def vertex_closed_loops(region: UncertainRegion, K: np.ndarray) -> np.ndarray:
    """Closed loops ``A_i + dA_u + T_u B_w K_i`` at every vertex, shape ``(N, W, U, n, n)``."""
    K = np.asarray(K, dtype=float)
    BK = np.einsum("wnm,imk->iwnk", region.B, K)  # (N, W, n, n)
    TBK = np.einsum("unp,iwpk->iwunk", region.T, BK)
    return region.A[:, None, None] + region.dA[None, None] + TBK


@dataclass(frozen=True, eq=False)
class RobustFeedback:
    """Solution of the robust LMIs: gains ``K[r]`` ``(N_r, m, n)`` and the Lyapunov matrices.

    ``X`` is ``(n, n)`` for ``lyapunov="common"`` and ``(L, n, n)`` (one per Lyapunov index
    of the uncertainty vertices) for ``"parameter"``, with the slack ``G`` ``(n, n)`` and ``eps``.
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


def _robust_conditions(modeller: Any, system: UncertainSwitchingSystem, region: LMIRegion, X: Any,
                       gammas: list[list[Any]], margin: float) -> None:
    """``alpha X + beta He((A_i + dA_u) X + T_u B_w Gamma_i) <= -margin I`` at every vertex."""
    for reg, reg_gammas in zip(system.regions, gammas):
        for A_i, Gamma_i in zip(reg.A, reg_gammas):
            for dA_u, T_u in zip(reg.dA, reg.T):
                if not np.any(dA_u) and np.array_equal(T_u, np.eye(T_u.shape[0])):
                    continue  # the nominal vertex: already written by _formulate
                for B_w in reg.B:
                    M = (A_i + dA_u) @ X + (T_u @ B_w) @ Gamma_i
                    modeller.nsd(region.block(X, M, bmat=modeller.bmat), margin)


def _formulate_common(modeller: Any, system: UncertainSwitchingSystem, region: LMIRegion, objective: str,
                      Q_factor: np.ndarray, R_half: np.ndarray, margin: float, x_max: float,
                      gain_bound: float | None) -> tuple[int, list[list[int]]]:
    x_key, gamma_keys = _formulate(modeller, system.nominal, region, objective, Q_factor, R_half, margin, x_max,
                                   gain_bound)
    variables = modeller._variables  # the handles _formulate returned, as expressions
    _robust_conditions(modeller, system, region, variables[x_key],
                       [[variables[k] for k in keys] for keys in gamma_keys], margin)
    return x_key, gamma_keys


def _formulate_parameter(modeller: Any, system: UncertainSwitchingSystem, sigma: float, eps: float,
                         margin: float, x_max: float, gain_bound: float | None = None
                         ) -> tuple[list[int], int, list[list[int]]]:
    """The extended LMIs with ``X(mu)``: ``X_u >= I`` normalises the scale (feasibility)."""
    n, m = system.n_states, system.n_inputs
    eye = np.eye(n)
    first = system.regions[0]
    xs = [modeller.symmetric(n) for _ in range(first.n_lyapunov)]
    g_key, G = modeller.matrix(n, n)
    for _, X_u in xs:
        modeller.psd(X_u - eye)
        modeller.psd(x_max * eye - X_u)
    modeller.minimize(None)
    ls = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions]
    for reg, reg_ls in zip(system.regions, ls):
        if not np.array_equal(reg.lyapunov_index, first.lyapunov_index):
            raise ConfigError("synthesize_robust: lyapunov='parameter' needs the same uncertainty vertices "
                              "in every region")
        for A_i, (_, L_i) in zip(reg.A, reg_ls):
            for index, dA_u, T_u in zip(reg.lyapunov_index, reg.dA, reg.T):
                X_u = xs[index][1]
                for B_w in reg.B:
                    AG = (A_i + dA_u + sigma * eye) @ G + (T_u @ B_w) @ L_i
                    off = X_u - G.T + eps * AG
                    modeller.nsd(modeller.bmat([[AG + AG.T, off], [off.T, -eps * (G + G.T)]]), margin)
            if gain_bound is not None:
                # [[G + G^T - I, L^T], [L, g^2 I]] >= 0 gives L^T L <= g^2 (G + G^T - I) <= g^2 G^T G
                # ((G - I)^T (G - I) >= 0), hence ||K_i|| = ||L_i G^-1|| <= g
                modeller.psd(modeller.bmat([[G + G.T - eye, L_i.T], [L_i, gain_bound**2 * np.eye(m)]]))
    return [k for k, _ in xs], g_key, [[k for k, _ in reg_ls] for reg_ls in ls]


def _sigma_of(region: LMIRegion) -> float:
    if region.order != 1 or not _implies_stability(region) or region.beta[0, 0] != 1.0:
        raise ConfigError("synthesize_robust: lyapunov='parameter' supports half-plane regions Re z < -sigma only")
    return float(region.alpha[0, 0]) / 2.0


def synthesize_robust(
    system: UncertainSwitchingSystem,
    region: LMIRegion,
    *,
    lyapunov: Lyapunov = "common",
    objective: Literal["guaranteed_cost", "min_gain", "feasibility"] = "guaranteed_cost",
    state_weight: np.ndarray | None = None,
    input_weight: np.ndarray | None = None,
    margin: float = 1e-6,
    x_max: float = 1e6,
    gain_bound: float | None = None,
    eps: float | Sequence[float] = (0.01, 0.03, 0.1, 0.3),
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
        LMI region of the frozen closed-loop poles; ``lyapunov="parameter"`` needs ``Re z < -sigma``.
    lyapunov
        ``"common"`` (one quadratic Lyapunov function for every plant) or ``"parameter"``
        (one per uncertainty vertex, interpolated; see the module docstring).
    objective, state_weight, input_weight, margin, x_max, gain_bound
        As in :func:`~omnilpv.lpv.synthesize`, for ``"common"`` (the cost is the nominal
        plant's). ``"parameter"`` solves the feasibility problem (``X_u >= I``); its gain bound
        is ``[[G + G^T - I, L_i^T], [L_i, g^2 I]] >= 0``, which gives ``||L_i G^-1|| <= g``.
    eps
        Slack scalar(s) of the extended LMI: each is tried in turn until one is feasible.

    Raises
    ------
    InfeasibleDesignError
        When the LMIs have no solution (for every ``eps``).
    """
    if not isinstance(system, UncertainSwitchingSystem):
        raise ConfigError(f"synthesize_robust: system must be an UncertainSwitchingSystem, got "
                          f"{type(system).__name__}")
    if lyapunov not in ("common", "parameter"):
        raise ConfigError(f"synthesize_robust: lyapunov must be 'common' or 'parameter', got {lyapunov!r}")
    _check_options(objective if lyapunov == "common" else "feasibility", margin, gain_bound)
    n, m = system.n_states, system.n_inputs
    Q_factor = _weight_factor(state_weight, n, "state_weight")
    R_half = _weight_root(input_weight, m, "input_weight")
    symmetry = _symmetry(system.proxy(), use_symmetry, objective if lyapunov == "common" else "feasibility", R_half)
    reduced = system.reduce(symmetry)
    what = f"the robust LMIs ({lyapunov} Lyapunov) for {region.description}"
    if lyapunov == "common":
        modeller = _make_modeller(formulation, solver)
        x_key, gamma_keys = _formulate_common(modeller, reduced, region, objective, Q_factor, R_half, margin, x_max,
                                              gain_bound)
        outcome = modeller.solve()
        raise_for_status(outcome, what)
        X = _symmetric(outcome.values[x_key])
        X_inv = np.linalg.inv(X)
        gains = symmetry.expand([np.array([outcome.values[k] @ X_inv for k in keys]) for keys in gamma_keys])
        return RobustFeedback(X, gains, "common", None, float("nan"), outcome.status, outcome.solve_time_s,
                              objective, system.n_lmis, len(symmetry.representatives))
    sigma = _sigma_of(region)
    eps_values = [float(e) for e in np.atleast_1d(np.asarray(eps, dtype=float))]
    if not eps_values or not all(np.isfinite(e) and e > 0 for e in eps_values):
        raise ConfigError(f"synthesize_robust: eps must be numbers > 0, got {eps!r}")
    elapsed, last = 0.0, ""
    for e in eps_values:
        modeller = ClarabelModeller()
        x_keys, g_key, l_keys = _formulate_parameter(modeller, reduced, sigma, e, margin, x_max, gain_bound)
        outcome = modeller.solve()
        elapsed += outcome.solve_time_s
        try:
            raise_for_status(outcome, what)
        except (InfeasibleDesignError, SolverError) as exc:
            last = str(exc)
            continue
        G = outcome.values[g_key]
        G_inv = np.linalg.inv(G)
        gains = symmetry.expand([np.array([outcome.values[k] @ G_inv for k in keys]) for keys in l_keys])
        X = np.array([_symmetric(outcome.values[k]) for k in x_keys])
        return RobustFeedback(X, gains, "parameter", G, e, outcome.status, elapsed, "feasibility", system.n_lmis,
                              len(symmetry.representatives))
    raise InfeasibleDesignError(f"{what} are infeasible for every eps in {eps_values} ({last})")


def synthesize_invariant_set(
    system: UncertainSwitchingSystem,
    *,
    alpha: float,
    headroom: np.ndarray,
    disturbance_bound: np.ndarray,
    max_extent: np.ndarray | None = None,
    state_scale: np.ndarray | None = None,
    margin: float = 1e-9,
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
    the numbers near one when the coordinates have very different sizes. Returns the feedback and ``gamma``.
    """
    h = np.asarray(headroom, dtype=float)
    Q = np.asarray(disturbance_bound, dtype=float)
    n, m = system.n_states, system.n_inputs
    if not (np.isfinite(alpha) and alpha > 0):
        raise ConfigError(f"synthesize_invariant_set: alpha must be a finite number > 0, got {alpha!r}")
    if h.shape != (m,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise ConfigError(f"synthesize_invariant_set: headroom must be {m} finite numbers > 0, got {headroom!r}")
    if Q.shape != (n, n) or not np.all(np.isfinite(Q)) or not np.allclose(Q, Q.T) or \
            np.linalg.eigvalsh(Q)[0] < -1e-12 * max(1.0, float(np.max(np.abs(Q)))):
        raise ConfigError(f"synthesize_invariant_set: disturbance_bound must be a symmetric PSD {n}x{n} matrix")
    D = np.ones(n) if state_scale is None else np.asarray(state_scale, dtype=float)
    if D.shape != (n,) or not np.all(np.isfinite(D)) or np.any(D <= 0):
        raise ConfigError(f"synthesize_invariant_set: state_scale must be {n} finite numbers > 0")
    _check_options("feasibility", margin, None)
    # In z = D^-1 x: A -> D^-1 A D, B -> D^-1 B, Q -> D^-1 Q D^-1, X -> D^-1 X D^-1, K -> K D.
    Di = 1.0 / D
    scaled = UncertainSwitchingSystem(tuple(
        UncertainRegion(Di[:, None] * r.A * D, Di[:, None] * r.B, Di[:, None] * r.dA * D, Di[:, None] * r.T * D,
                        r.lyapunov_index) for r in system.regions))
    Qz = Di[:, None] * Q * Di
    # a relabelling of the inputs must keep each input's headroom: P^T diag(h) P = diag(h)
    symmetry = _symmetry(scaled.proxy(), True, "guaranteed_cost", np.diag(h))
    reduced = scaled.reduce(symmetry)
    modeller = ClarabelModeller()
    x_key, X = modeller.symmetric(n)
    nu_key, nu = modeller.scalar()
    gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in reduced.regions]
    modeller.psd(X, margin)
    modeller.psd(nu)
    modeller.minimize(-1.0 * nu)
    if max_extent is not None:
        ext = np.asarray(max_extent, dtype=float)
        if ext.shape != (n,) or np.any(np.isnan(ext)) or np.any(ext <= 0):
            raise ConfigError(f"synthesize_invariant_set: max_extent must be {n} numbers > 0 (inf: no bound)")
        for k in np.flatnonzero(np.isfinite(ext)):
            pick = np.eye(n)[k:k + 1]
            modeller.psd((ext[k] / D[k]) ** 2 * np.eye(1) - pick @ X @ pick.T)
    nuQ = modeller.bmat([[Qz[a, b] * nu for b in range(n)] for a in range(n)])
    for reg, reg_gammas in zip(reduced.regions, gammas):
        for A_i, (_, Gamma_i) in zip(reg.A, reg_gammas):
            for dA_u, T_u in zip(reg.dA, reg.T):
                for B_w in reg.B:
                    M = (A_i + dA_u) @ X + (T_u @ B_w) @ Gamma_i
                    modeller.nsd(M + M.T + alpha * X + nuQ, margin)
            for j in range(m):
                row = _row(Gamma_i, j)
                modeller.psd(modeller.bmat([[X, row.T], [row, h[j] ** 2 * np.eye(1)]]))
    outcome = modeller.solve()
    raise_for_status(outcome, f"the robust invariant-set LMIs (alpha = {alpha:g})")
    Xz = _symmetric(outcome.values[x_key])
    Xz_inv = np.linalg.inv(Xz)
    gains_z = symmetry.expand([np.array([outcome.values[k] @ Xz_inv for k, _ in g]) for g in gammas])
    nu_val = float(np.asarray(outcome.values[nu_key]).ravel()[0])
    if not nu_val > 0:
        raise InfeasibleDesignError(f"the robust invariant-set LMIs (alpha = {alpha:g}) admit no bound on the "
                                    "exogenous input (nu = 0): lower alpha or the disturbance")
    X_val = D[:, None] * Xz * D
    gains = tuple(K * Di for K in gains_z)
    return (RobustFeedback(X_val, gains, "common", None, float("nan"), outcome.status, outcome.solve_time_s,
                           "invariant_set", system.n_lmis, len(symmetry.representatives)),
            1.0 / (alpha * nu_val))


def _symmetric(value: Any) -> np.ndarray:
    X = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(X)):
        raise SolverError("synthesize_robust: the solver returned a non-finite Lyapunov matrix")
    return 0.5 * (X + X.T)


def robust_max_sigma(system: UncertainSwitchingSystem, *, upper: float = 100.0, tol: float = 1e-3,
                     margin: float = 1e-6, x_max: float = 1e6, gain_bound: float | None = None,
                     use_symmetry: bool = True) -> tuple[float, RobustFeedback]:
    """Largest ``sigma`` with the common-``X`` robust LMIs feasible, by bisection on a problem built once.

    ``sigma`` enters the conic data linearly, so the builds at ``sigma = 0`` and ``1`` give every
    other value (as :class:`~omnilpv.lpv.synthesis.DecayRateFamily` does for the nominal LMIs).
    ``gain_bound`` keeps every vertex gain within ``||K_i||_2 <= gain_bound`` (with ``X >= I``);
    without one, a fully actuated plant reaches any ``sigma`` with ever larger gains.
    """
    _check_options("feasibility", margin, gain_bound)
    identity = RegionSymmetry.identity(len(system.regions), system.n_inputs)
    symmetry = _symmetry(system.proxy(), use_symmetry, "feasibility", np.eye(system.n_inputs)) \
        if use_symmetry else identity
    reduced = system.reduce(symmetry)
    builds = []
    for sigma in (0.0, 1.0):
        modeller = ClarabelModeller()
        keys = _formulate_common(modeller, reduced, LMIRegion.halfplane(sigma), "feasibility",
                                 np.zeros((1, system.n_states)), np.eye(system.n_inputs), margin, x_max, gain_bound)
        builds.append((modeller, keys, modeller.assemble()))
    (modeller, (x_key, gamma_keys), (A0, b, q, cones)), (_, _, (A1, _, _, _)) = builds
    dA = (A1 - A0).tocsc()
    elapsed = 0.0

    def solve(sigma: float) -> RobustFeedback | None:
        nonlocal elapsed
        outcome = modeller.solve(data=((A0 + sigma * dA).tocsc(), b, q, cones))
        elapsed += outcome.solve_time_s
        if outcome.status not in ("optimal", "optimal_inaccurate"):
            return None
        X = _symmetric(outcome.values[x_key])
        X_inv = np.linalg.inv(X)
        gains = symmetry.expand([np.array([outcome.values[k] @ X_inv for k in keys]) for keys in gamma_keys])
        return RobustFeedback(X, gains, "common", None, float("nan"), outcome.status, elapsed, "feasibility",
                              system.n_lmis, len(symmetry.representatives))

    best = solve(0.0)
    if best is None:
        raise InfeasibleDesignError("the robust LMIs are infeasible even for sigma = 0")
    lo, hi = 0.0, upper
    top = solve(upper)
    if top is not None:
        return upper, top
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        found = solve(mid)
        if found is None:
            hi = mid
        else:
            lo, best = mid, found
    return lo, best


@dataclass(frozen=True)
class RobustCertificate:
    """Margins of the independent check of a robust design; every ``max_*`` must be negative.

    ``max_vertex_lmi``: the largest eigenvalue of the vertex conditions (the region LMI with
    the common ``X``, or the extended LMI with ``X_u``, ``G``); ``decay_rate``: the largest
    ``sigma`` that the common ``X`` certifies at every vertex
    (``He(A_cl X) + 2 sigma X <= 0``), ``nan`` for ``"parameter"``.
    """

    lyapunov: str
    min_eig_X: float
    max_vertex_lmi: float
    n_vertex_lmis: int
    decay_rate: float

    @property
    def passed(self) -> bool:
        return bool(self.min_eig_X > 0.0 and np.isfinite(self.max_vertex_lmi) and self.max_vertex_lmi < 0.0)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["passed"] = self.passed
        return out


def certify_robust(system: UncertainSwitchingSystem, region: LMIRegion, X: np.ndarray, gains: Sequence[np.ndarray],
                   *, G: np.ndarray | None = None, eps: float = float("nan"),
                   raise_on_failure: bool = True) -> RobustCertificate:
    """Check a robust design from its numbers alone, at every vertex ``(i, w, u)``, in NumPy.

    With a common ``X`` (2-D): the region block of ``(A_i + dA_u + T_u B_w K_i) X`` and the largest
    certified decay rate. With ``X`` of shape ``(U, n, n)``: the extended LMI with ``G``, ``eps``
    and ``L_i = K_i G`` (half-plane ``region`` only).
    """
    X = np.asarray(X, dtype=float)
    n = system.n_states
    if len(gains) != len(system.regions):
        raise ConfigError("certify_robust: there must be one gain set per region")
    if not np.all(np.isfinite(X)) or not all(np.all(np.isfinite(K)) for K in gains):
        raise CertificateError("certify_robust: X or a gain has non-finite entries")
    worst, decay, count = -np.inf, np.inf, 0
    if X.ndim == 2:
        X = 0.5 * (X + X.T)
        min_eig = float(np.linalg.eigvalsh(X)[0])
        L = np.linalg.cholesky(X) if min_eig > 0 else None
        for reg, K in zip(system.regions, gains):
            closed = vertex_closed_loops(reg, K).reshape(-1, n, n)
            M = closed @ X
            worst = max(worst, float(np.max(np.linalg.eigvalsh(region.block_stack(X, M)))))
            if L is not None:  # sigma with L^-1 He(A X) L^-T <= -2 sigma I
                L_inv = np.linalg.inv(L)
                S = L_inv @ (M + np.swapaxes(M, -1, -2)) @ L_inv.T
                decay = min(decay, float(-np.max(np.linalg.eigvalsh(S)) / 2.0))
            count += closed.shape[0]
        return _finish(RobustCertificate("common", min_eig, worst, count, decay if L is not None else float("nan")),
                       raise_on_failure)
    if G is None or not np.isfinite(eps) or eps <= 0:
        raise ConfigError("certify_robust: a parameter-dependent X needs its slack G and eps > 0")
    sigma = _sigma_of(region)
    G = np.asarray(G, dtype=float)
    X = 0.5 * (X + np.swapaxes(X, -1, -2))
    min_eig = float(np.min(np.linalg.eigvalsh(X)))
    eye = np.eye(n)
    for reg, K in zip(system.regions, gains):
        if reg.n_lyapunov != X.shape[0]:
            raise ConfigError(f"certify_robust: {X.shape[0]} Lyapunov matrices for {reg.n_lyapunov} "
                              "Lyapunov indices")
        AG = (vertex_closed_loops(reg, K) + sigma * eye) @ G  # (N, W, U, n, n)
        off = X[reg.lyapunov_index][None, None] - G.T + eps * AG
        top = np.concatenate([AG + np.swapaxes(AG, -1, -2), off], axis=-1)
        bottom = np.concatenate([np.swapaxes(off, -1, -2), np.broadcast_to(-eps * (G + G.T), off.shape)], axis=-1)
        blocks = np.concatenate([top, bottom], axis=-2).reshape(-1, 2 * n, 2 * n)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(blocks))))
        count += blocks.shape[0]
    return _finish(RobustCertificate("parameter", min_eig, worst, count, float("nan")), raise_on_failure)


def _finish(cert: RobustCertificate, raise_on_failure: bool) -> RobustCertificate:
    if raise_on_failure and not cert.passed:
        raise CertificateError(
            f"robust design refused: its certificate failed (min eig X = {cert.min_eig_X:.3g} must be > 0, "
            f"largest vertex LMI eigenvalue = {cert.max_vertex_lmi:.3g} must be < 0 over "
            f"{cert.n_vertex_lmis} vertices). Do not use these gains; redesign."
        )
    return cert
