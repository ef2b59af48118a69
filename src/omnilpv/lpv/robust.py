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
every vertex ``(i, w, u)`` holds everywhere. Four conditions are offered:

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

* ``lyapunov="dilated"``: the same extended LMI with one common ``X`` and the slack ``G``
  (``K_i = L_i G^-1``). For fixed gains it is equivalent to the common condition (multiply as above;
  conversely ``G = X`` and a small ``eps``), so it certifies no more *stability*; what differs is the
  parametrisation of the gains and the gain bound ``[[G + G^T - I, L^T], [L, g^2 I]] >= 0``, which
  is less conservative than ``[[X, Gamma^T], [Gamma, g^2 I]] >= 0`` with ``X >= I``. Its ``X`` is a
  common quadratic Lyapunov matrix of the closed loop, so a common-``X`` certificate checks it too.
* ``lyapunov="switched"``: one ``X_r`` per switching region, ``K_i = Gamma_i X_r^-1``, the region
  LMI at every vertex of region ``r`` with its own ``X_r``, and the jump bound ``X_r <= mu X_s`` for
  every pair of regions the switching can jump between (``adjacency``, both directions).

  *What the switching needs.* ``V = x^T X_sigma(t)^-1 x`` falls inside each region
  (``V' <= -2 sigma V``); at a switch ``r -> s`` it jumps, and only a condition on the jump makes the
  switched system stable. When the regions are a partition of the *state* on which ``V`` is defined,
  continuity of ``V`` across the switching surface (Johansson and Rantzer, IEEE TAC 43(4), 1998,
  piecewise quadratic functions) or the S-procedure on the surface gives it. Here the regions
  partition a *scheduling parameter* (for the robot, the heading ``theta``), and ``x`` (the error)
  may be any vector at the switching instant: ``V`` must not increase across ``r -> s`` for every
  ``x``, i.e. ``X_s^-1 <= X_r^-1``; the heading crosses every boundary in both directions, so
  ``X_r = X_s``, and going round the circle all ``X_r`` are one: the common condition. The
  min-switching rule (Geromel and Colaneri, SIAM J. Control Optim. 45(5), 2006) chooses the switching
  signal, which the heading does not let us do. What remains sound is a **dwell time**: with
  ``X_r <= mu X_s`` every jump multiplies ``V`` by at most ``mu``, and a switching signal whose
  switches are at least ``tau > ln(mu) / (2 sigma)`` apart is exponentially stable with
  ``V(t) <= mu e^(-(2 sigma - ln(mu)/tau) t) V(0)`` (:func:`dwell_time`; Liberzon 2003, Thm 3.2;
  Hespanha and Morse 1999). The certificate recomputes the smallest ``mu`` from the matrices.

  *When a dwell time holds.* A heading that turns at ``|omega| <= omega_max`` through sectors of
  width ``w`` spends at least ``w / omega_max`` between switches at *different* boundaries; it may
  also cross *one* boundary back and forth arbitrarily fast (``theta`` hovering at the boundary), and
  then no dwell time holds. The condition is sound for a switching signal that is known to dwell
  (time-driven switching, or a switching rule with hysteresis), not for the memoryless heading rule.

  *Symmetric partitions.* When every region is a relabelling of one (:mod:`.symmetry`; the robot's
  quadrants), averaging a switched solution over the relabellings gives a common ``X`` that is feasible
  too (the LMIs are convex), so per-region matrices certify no larger ``sigma`` than the common one; the
  solver then keeps one ``X`` for the whole orbit.

The design is checked again in NumPy by :func:`certify_robust` from the numbers alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from ..errors import CertificateError, ConfigError, InfeasibleDesignError, SolverError
from ..validate import number
from .lmi import ClarabelModeller, raise_for_status
from .lmiregion import LMIRegion
from .symmetry import RegionSymmetry
from .synthesis import (
    _check_options,
    _formulate,
    _implies_stability,
    _make_modeller,
    _row,
    _symmetry,
    _weight_factor,
    _weight_root,
)
from .system import PolytopicRegion, SwitchingPolytopicSystem

__all__ = [
    "UncertainRegion",
    "UncertainSwitchingSystem",
    "RobustFeedback",
    "RobustCertificate",
    "synthesize_robust",
    "synthesize_invariant_set",
    "certify_robust",
    "robust_max_sigma",
    "vertex_closed_loops",
    "LYAPUNOV_CONDITIONS",
    "dwell_time",
    "jump_bound",
    "scale_uncertainty",
    "robust_max_scale",
    "invariant_set_max_scale",
]

Lyapunov = Literal["common", "parameter", "dilated", "switched"]
#: The Lyapunov conditions :func:`synthesize_robust` offers (module docstring).
LYAPUNOV_CONDITIONS = ("common", "parameter", "dilated", "switched")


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
            raise ConfigError(
                f"UncertainRegion: dA and T must both have shape (U, {n}, {n}), got {dA.shape} and {T.shape}"
            )
        if not (np.all(np.isfinite(dA)) and np.all(np.isfinite(T))):
            raise ConfigError("UncertainRegion: uncertainty vertices must be finite")
        index = np.arange(dA.shape[0]) if self.lyapunov_index is None else np.asarray(self.lyapunov_index)
        if (
            index.shape != (dA.shape[0],)
            or index.dtype.kind not in "iu"
            or index.min() < 0
            or set(index.tolist()) != set(range(int(index.max()) + 1))
        ):
            raise ConfigError(
                "UncertainRegion: lyapunov_index must give each uncertainty vertex an index 0..L-1, every index used"
            )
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

    @classmethod
    def certain(cls, system: SwitchingPolytopicSystem) -> UncertainSwitchingSystem:
        """``system`` with one uncertainty vertex, the nominal plant (``dA = 0``, ``T = I``): the robust
        conditions then apply to a plant known exactly."""
        n = system.n_states
        return cls(tuple(UncertainRegion(r.A, r.B, np.zeros((1, n, n)), np.eye(n)[None]) for r in system.regions))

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
        return SwitchingPolytopicSystem(
            tuple(
                PolytopicRegion(
                    np.concatenate([r.A, r.dA, r.T, r.lyapunov_index[:, None, None] * np.ones_like(r.T)]), r.B
                )
                for r in self.regions
            )
        )

    def reduce(self, symmetry: RegionSymmetry) -> UncertainSwitchingSystem:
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


def _robust_conditions(
    modeller: Any, system: UncertainSwitchingSystem, region: LMIRegion, X: Any, gammas: list[list[Any]], margin: float
) -> None:
    """``alpha X + beta He((A_i + dA_u) X + T_u B_w Gamma_i) <= -margin I`` at every vertex."""
    for reg, reg_gammas in zip(system.regions, gammas, strict=False):
        for A_i, Gamma_i in zip(reg.A, reg_gammas, strict=False):
            for dA_u, T_u in zip(reg.dA, reg.T, strict=False):
                if not np.any(dA_u) and np.array_equal(T_u, np.eye(T_u.shape[0])):
                    continue  # the nominal vertex: already written by _formulate
                for B_w in reg.B:
                    M = (A_i + dA_u) @ X + (T_u @ B_w) @ Gamma_i
                    modeller.nsd(region.block(X, M, bmat=modeller.bmat), margin)


def _formulate_common(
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
    x_key, gamma_keys = _formulate(
        modeller, system.nominal, region, objective, Q_factor, R_half, margin, x_max, gain_bound
    )
    variables = modeller._variables  # the handles _formulate returned, as expressions
    _robust_conditions(
        modeller, system, region, variables[x_key], [[variables[k] for k in keys] for keys in gamma_keys], margin
    )
    return x_key, gamma_keys


def _formulate_parameter(
    modeller: Any,
    system: UncertainSwitchingSystem,
    sigma: float,
    eps: float,
    margin: float,
    x_max: float,
    gain_bound: float | None = None,
    *,
    single: bool = False,
    objective: str = "feasibility",
) -> tuple[list[int], int, list[list[int]], int | None]:
    """The extended LMIs with ``X(mu)`` (or, ``single``, one ``X``: the dilated form); ``X_u >= I``
    normalises the scale. Returns the handles of the ``X_u``, of ``G``, of every ``L_i`` and of ``kappa``
    (``"min_gain"``: ``||K_i||^2 <= kappa``, minimised)."""
    n, m = system.n_states, system.n_inputs
    eye = np.eye(n)
    first = system.regions[0]
    xs = [modeller.symmetric(n) for _ in range(1 if single else first.n_lyapunov)]
    g_key, G = modeller.matrix(n, n)
    for _, X_u in xs:
        modeller.psd(X_u - eye)
        modeller.psd(x_max * eye - X_u)
    kappa_key, kappa = modeller.scalar() if objective == "min_gain" else (None, None)
    ls = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in system.regions]
    modeller.minimize(kappa)  # after the last variable: the objective vector has one entry per variable
    for reg, reg_ls in zip(system.regions, ls, strict=False):
        if not single and not np.array_equal(reg.lyapunov_index, first.lyapunov_index):
            raise ConfigError(
                "synthesize_robust: lyapunov='parameter' needs the same uncertainty vertices in every region"
            )
        index = np.zeros_like(reg.lyapunov_index) if single else reg.lyapunov_index
        for A_i, (_, L_i) in zip(reg.A, reg_ls, strict=False):
            for k, dA_u, T_u in zip(index, reg.dA, reg.T, strict=False):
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


def _pairs(adjacency: Sequence[tuple[int, int]] | None, n_regions: int) -> tuple[tuple[int, int], ...]:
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


def _formulate_switched(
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
    region with its own ``X_p``, and ``X_r <= mu X_s`` for every pair that can switch (module docstring).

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
        for A_i, (_, Gamma_i) in zip(reg.A, reg_gammas, strict=False):
            for dA_u, T_u in zip(reg.dA, reg.T, strict=False):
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


def _sigma_of(region: LMIRegion, lyapunov: str = "parameter") -> float:
    if region.order != 1 or not _implies_stability(region) or region.beta[0, 0] != 1.0:
        raise ConfigError(f"synthesize_robust: lyapunov={lyapunov!r} supports half-plane regions Re z < -sigma only")
    return float(region.alpha[0, 0]) / 2.0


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


def _condition_options(lyapunov: str, objective: str | None, gain_bound: float | None, margin: float) -> str:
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
    _check_options(objective, margin, gain_bound)
    return objective


def _build(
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
        x_key, gamma_keys = _formulate_common(
            modeller, reduced, region, objective, Q_factor, R_half, margin, x_max, gain_bound
        )

        def common(outcome: Any, elapsed: float) -> RobustFeedback:
            X = _symmetric(outcome.values[x_key])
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
        _sigma_of(region, "switched")
        x_keys, gamma_keys, _ = _formulate_switched(
            modeller, reduced, symmetry, region, mu, pairs, margin, x_max, gain_bound, objective
        )

        def switched(outcome: Any, elapsed: float) -> RobustFeedback:
            Xp = [_symmetric(outcome.values[k]) for k in x_keys]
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
    x_keys, g_key, l_keys, _ = _formulate_parameter(
        modeller,
        reduced,
        _sigma_of(region, lyapunov),
        eps,
        margin,
        x_max,
        gain_bound,
        single=single,
        objective=objective,
    )

    def extended(outcome: Any, elapsed: float) -> RobustFeedback:
        G = np.asarray(outcome.values[g_key], dtype=float)
        if not np.all(np.isfinite(G)):
            raise SolverError("synthesize_robust: the solver returned a non-finite slack G")
        G_inv = np.linalg.inv(G)
        X = np.array([_symmetric(outcome.values[k]) for k in x_keys])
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
        ``"common"``, ``"parameter"``, ``"dilated"`` or ``"switched"`` (see the module docstring).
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
    objective = _condition_options(lyapunov, objective, gain_bound, margin)
    n, m = system.n_states, system.n_inputs
    Q_factor = _weight_factor(state_weight, n, "state_weight")
    R_half = _weight_root(input_weight, m, "input_weight")
    symmetry = _symmetry(system.proxy(), use_symmetry, objective, R_half)
    pairs = _pairs(adjacency, len(system.regions))
    what = f"the robust LMIs ({lyapunov} Lyapunov) for {region.description}"
    if lyapunov == "common":
        modeller = _make_modeller(formulation, solver)
        recover = _build(
            modeller,
            lyapunov,
            system,
            symmetry,
            region,
            objective=objective,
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
        recover = _build(
            modeller,
            lyapunov,
            system,
            symmetry,
            region,
            objective=objective,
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
    scaled, Qz, Di = _scaled_problem(system, Q, D)
    # a relabelling of the inputs must keep each input's headroom: P^T diag(h) P = diag(h)
    symmetry = _symmetry(scaled.proxy(), True, "guaranteed_cost", np.diag(h))
    modeller = ClarabelModeller()
    recover = _formulate_invariant(modeller, scaled, symmetry, alpha=alpha, h=h, Qz=Qz, ext=ext, D=D, margin=margin)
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
    _check_options("feasibility", margin, None)
    return h, Q, D, _extent(max_extent, n, caller)


def _extent(max_extent: np.ndarray | None, n: int, caller: str = "synthesize_invariant_set") -> np.ndarray:
    if max_extent is None:
        return np.full(n, np.inf)
    ext = np.asarray(max_extent, dtype=float)
    if ext.shape != (n,) or np.any(np.isnan(ext)) or np.any(ext <= 0):
        raise ConfigError(f"{caller}: max_extent must be {n} numbers > 0 (inf: no bound)")
    return ext


def _scaled_problem(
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
) -> Callable[[Any, float], tuple[RobustFeedback, float]]:
    """The invariant-set LMIs of :func:`synthesize_invariant_set` in the scaled coordinates; returns the
    recovery ``outcome, time -> (feedback in x, nu)``."""
    n, m = scaled.n_states, scaled.n_inputs
    reduced = scaled.reduce(symmetry)
    x_key, X = modeller.symmetric(n)
    nu_key, nu = modeller.scalar()
    gammas = [[modeller.matrix(m, n) for _ in range(reg.A.shape[0])] for reg in reduced.regions]
    modeller.psd(X, margin)
    modeller.psd(nu)
    modeller.minimize(-1.0 * nu)
    for k in np.flatnonzero(np.isfinite(ext)):
        pick = np.eye(n)[k : k + 1]
        modeller.psd((ext[k] / D[k]) ** 2 * np.eye(1) - pick @ X @ pick.T)
    nuQ = modeller.bmat([[Qz[a, b] * nu for b in range(n)] for a in range(n)])
    for reg, reg_gammas in zip(reduced.regions, gammas, strict=False):
        for A_i, (_, Gamma_i) in zip(reg.A, reg_gammas, strict=False):
            for dA_u, T_u in zip(reg.dA, reg.T, strict=False):
                for B_w in reg.B:
                    M = (A_i + dA_u) @ X + (T_u @ B_w) @ Gamma_i
                    modeller.nsd(M + M.T + alpha * X + nuQ, margin)
            for j in range(m):
                row = _row(Gamma_i, j)
                modeller.psd(modeller.bmat([[X, row.T], [row, h[j] ** 2 * np.eye(1)]]))

    def recover(outcome: Any, elapsed: float) -> tuple[RobustFeedback, float]:
        Xz = _symmetric(outcome.values[x_key])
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
    scaled, Qz, _ = _scaled_problem(system, Q, D)
    symmetry = _symmetry(scaled.proxy(), True, "guaranteed_cost", np.diag(h))

    def build(modeller: Any, s: float) -> Any:
        return _formulate_invariant(
            modeller, scale_uncertainty(scaled, s), symmetry, alpha=alpha, h=h, Qz=Qz, ext=ext, D=D, margin=margin
        )

    family = _AffineFamily(build, points=(0.5, 1.0))

    def solve(s: float) -> float | None:
        found = family.solve(s)
        if found is None:
            return None
        nu_prime = found[1][1]
        gamma = s * s / (alpha * nu_prime) if nu_prime > 0 else np.inf
        return gamma if gamma < level_limit else None

    s, gamma = _bisect(
        solve,
        min(tol, 1e-3),
        1.0,
        tol,
        "the robust invariant-set LMIs on the uncertainty scaled by",
        upper_known_infeasible=full_box_fails,
    )
    return s, float(gamma)


def _symmetric(value: Any) -> np.ndarray:
    X = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(X)):
        raise SolverError("synthesize_robust: the solver returned a non-finite Lyapunov matrix")
    return 0.5 * (X + X.T)


class _AffineFamily:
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
            raise RuntimeError("_AffineFamily: the two builds differ in structure")  # a bug of the caller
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


def _bisect(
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
    objective = _condition_options(lyapunov, "feasibility", gain_bound, margin)
    symmetry = _symmetry(system.proxy(), use_symmetry, objective, np.eye(system.n_inputs))
    pairs = _pairs(adjacency, len(system.regions))

    def build(modeller: Any, sigma: float) -> Any:
        return _build(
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

    family = _AffineFamily(build)

    def solve(sigma: float) -> RobustFeedback | None:
        found = family.solve(sigma)
        return None if found is None else _rechecked(system, LMIRegion.halfplane(sigma), found[1], pairs)

    return _bisect(solve, 0.0, upper, tol, f"the robust LMIs ({lyapunov} Lyapunov) for sigma")


def scale_uncertainty(system: UncertainSwitchingSystem, scale: float) -> UncertainSwitchingSystem:
    """The uncertainty box shrunk about the nominal plant: ``dA_u -> s dA_u``, ``T_u -> I + s (T_u - I)``.

    The vertices are affine in ``s``, so every vertex LMI is affine in it too: a bisection on ``s``
    needs no rebuild (:func:`robust_max_scale`). ``s = 1`` is the box itself.
    """
    s = number("scale_uncertainty: scale", scale, minimum=0.0)
    eye = np.eye(system.n_states)
    return UncertainSwitchingSystem(
        tuple(UncertainRegion(r.A, r.B, s * r.dA, eye + s * (r.T - eye), r.lyapunov_index) for r in system.regions)
    )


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
    objective = _condition_options("common", "feasibility", gain_bound, margin)
    symmetry = _symmetry(system.proxy(), use_symmetry, objective, np.eye(system.n_inputs))

    def build(modeller: Any, s: float) -> Any:
        return _build(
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

    family = _AffineFamily(build, points=(0.5, 1.0))

    def solve(s: float) -> RobustFeedback | None:
        found = family.solve(s)
        return None if found is None else _rechecked(scale_uncertainty(system, s), region, found[1], ())

    low = min(tol, 1e-3)  # s = 0 itself has another structure; a tiny box stands for it
    return _bisect(
        solve,
        low,
        1.0,
        tol,
        f"the robust LMIs for {region.description} on the uncertainty scaled by",
        upper_known_infeasible=full_box_fails,
    )


@dataclass(frozen=True)
class RobustCertificate:
    """Margins of the independent check of a robust design; every ``max_*`` must be negative.

    ``max_vertex_lmi``: the largest eigenvalue of the vertex conditions (the region LMI with
    the common ``X`` or each region's ``X_r``, or the extended LMI with ``X_u``, ``G``); ``decay_rate``:
    the largest ``sigma`` that the Lyapunov matrices certify at every vertex
    (``He(A_cl X) + 2 sigma X <= 0``; for ``"parameter"`` ``nan``). ``"switched"`` also has
    ``jump_bound``: the smallest ``mu`` with ``X_r <= mu X_s`` over the pairs that can switch
    (recomputed from the matrices; must not exceed the design's), and ``dwell_time_s``
    (:func:`dwell_time` of it at the decay ``2 decay_rate`` of ``V``).
    """

    lyapunov: str
    min_eig_X: float
    max_vertex_lmi: float
    n_vertex_lmis: int
    decay_rate: float
    jump_bound: float = float("nan")
    dwell_time_s: float = float("nan")

    @property
    def passed(self) -> bool:
        ok = self.min_eig_X > 0.0 and np.isfinite(self.max_vertex_lmi) and self.max_vertex_lmi < 0.0
        if self.lyapunov == "switched":
            ok = ok and np.isfinite(self.dwell_time_s) and self.decay_rate > 0
        return bool(ok)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["passed"] = self.passed
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def jump_bound(X: np.ndarray, pairs: Sequence[tuple[int, int]]) -> float:
    """Smallest ``mu`` with ``X_r <= mu X_s`` for every pair: ``max lambda_max(X_s^-1/2 X_r X_s^-1/2)``
    (``1`` without pairs). ``X`` of shape ``(R, n, n)``, each positive definite."""
    worst = 1.0
    for r, s in pairs:
        L = np.linalg.cholesky(X[s])
        L_inv = np.linalg.inv(L)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(L_inv @ X[r] @ L_inv.T))))
    return worst


def certify_robust(
    system: UncertainSwitchingSystem,
    region: LMIRegion,
    X: np.ndarray,
    gains: Sequence[np.ndarray],
    *,
    G: np.ndarray | None = None,
    eps: float = float("nan"),
    lyapunov: str | None = None,
    mu: float = float("nan"),
    adjacency: Sequence[tuple[int, int]] | None = None,
    raise_on_failure: bool = True,
) -> RobustCertificate:
    """Check a robust design from its numbers alone, at every vertex ``(i, w, u)``, in NumPy.

    ``lyapunov`` (inferred when ``None``: ``X`` 2-D without ``G`` is ``"common"``, with ``G``
    ``"dilated"``, 3-D with ``G`` ``"parameter"``):

    * ``"common"``: the region block of ``(A_i + dA_u + T_u B_w K_i) X`` and the largest certified decay rate;
    * ``"dilated"`` / ``"parameter"``: the extended LMI with ``G``, ``eps`` and ``L_i = K_i G`` (half-plane
      ``region`` only); ``"dilated"`` also reports the decay that ``X`` certifies directly (by the projection
      of the extended LMI it is at least the region's ``sigma``);
    * ``"switched"`` (``X`` of shape ``(R, n, n)``, one per region, and ``mu``): each region's block with its
      own ``X_r``, the jump bound recomputed over the ``adjacency`` pairs (all pairs by default), which must
      not exceed ``mu``, and the dwell time it needs.
    """
    X = np.asarray(X, dtype=float)
    n = system.n_states
    if len(gains) != len(system.regions):
        raise ConfigError("certify_robust: there must be one gain set per region")
    if not np.all(np.isfinite(X)) or not all(np.all(np.isfinite(K)) for K in gains):
        raise CertificateError("certify_robust: X or a gain has non-finite entries")
    if lyapunov is None:
        lyapunov = ("common" if G is None else "dilated") if X.ndim == 2 else "parameter"
    if lyapunov not in LYAPUNOV_CONDITIONS:
        raise ConfigError(f"certify_robust: lyapunov must be one of {LYAPUNOV_CONDITIONS}, got {lyapunov!r}")
    X = 0.5 * (X + np.swapaxes(X, -1, -2))
    if lyapunov in ("common", "switched"):
        per_region = X[None].repeat(len(system.regions), 0) if lyapunov == "common" else X
        if per_region.shape != (len(system.regions), n, n):
            raise ConfigError(
                f"certify_robust: lyapunov={lyapunov!r} needs X of shape ({n}, {n}) or, switched, "
                f"one per region ({len(system.regions)}, {n}, {n}); got {X.shape}"
            )
        worst, decay, count, min_eig = _region_blocks(system, region, per_region, gains)
        if lyapunov == "common":
            return _finish(RobustCertificate("common", min_eig, worst, count, decay), raise_on_failure)
        if not (np.isfinite(mu) and mu > 1.0):
            raise ConfigError(f"certify_robust: a switched design needs its jump bound mu > 1, got {mu!r}")
        found = jump_bound(per_region, _pairs(adjacency, len(system.regions))) if min_eig > 0 else float("inf")
        dwell = dwell_time(found, 2.0 * decay) if found <= mu * (1 + 1e-9) and decay > 0 else float("nan")
        return _finish(RobustCertificate("switched", min_eig, worst, count, decay, found, dwell), raise_on_failure)
    if G is None or not np.isfinite(eps) or eps <= 0:
        raise ConfigError(f"certify_robust: lyapunov={lyapunov!r} needs its slack G and eps > 0")
    sigma = _sigma_of(region, lyapunov)
    G = np.asarray(G, dtype=float)
    stack = X[None] if lyapunov == "dilated" else X
    if stack.ndim != 3 or stack.shape[1:] != (n, n):
        raise ConfigError(
            f"certify_robust: lyapunov={lyapunov!r} needs X of shape "
            f"{'(n, n)' if lyapunov == 'dilated' else '(L, n, n)'}, got {X.shape}"
        )
    min_eig = float(np.min(np.linalg.eigvalsh(stack)))
    eye = np.eye(n)
    worst, count = -np.inf, 0
    for reg, K in zip(system.regions, gains, strict=False):
        index = np.zeros_like(reg.lyapunov_index) if lyapunov == "dilated" else reg.lyapunov_index
        if int(index.max()) + 1 != stack.shape[0]:
            raise ConfigError(
                f"certify_robust: {stack.shape[0]} Lyapunov matrices for {reg.n_lyapunov} Lyapunov indices"
            )
        AG = (vertex_closed_loops(reg, K) + sigma * eye) @ G  # (N, W, U, n, n)
        off = stack[index][None, None] - G.T + eps * AG
        top = np.concatenate([AG + np.swapaxes(AG, -1, -2), off], axis=-1)
        bottom = np.concatenate([np.swapaxes(off, -1, -2), np.broadcast_to(-eps * (G + G.T), off.shape)], axis=-1)
        blocks = np.concatenate([top, bottom], axis=-2).reshape(-1, 2 * n, 2 * n)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(blocks))))
        count += blocks.shape[0]
    decay = float("nan")
    if lyapunov == "dilated" and min_eig > 0:
        decay = _region_blocks(system, LMIRegion.halfplane(0.0), X[None].repeat(len(system.regions), 0), gains)[1]
    return _finish(RobustCertificate(lyapunov, min_eig, worst, count, decay), raise_on_failure)


def _region_blocks(
    system: UncertainSwitchingSystem, region: LMIRegion, X: np.ndarray, gains: Sequence[np.ndarray]
) -> tuple[float, float, int, float]:
    """Largest eigenvalue of the region blocks with each region's ``X_r``, the largest ``sigma`` with
    ``He(A X_r) + 2 sigma X_r <= 0`` at every vertex, the count, and the smallest eigenvalue of the ``X_r``."""
    n = system.n_states
    worst, decay, count = -np.inf, np.inf, 0
    min_eig = float(np.min(np.linalg.eigvalsh(X)))
    for reg, K, X_r in zip(system.regions, gains, X, strict=False):
        closed = vertex_closed_loops(reg, K).reshape(-1, n, n)
        M = closed @ X_r
        worst = max(worst, float(np.max(np.linalg.eigvalsh(region.block_stack(X_r, M)))))
        if min_eig > 0:  # sigma with L^-1 He(A X) L^-T <= -2 sigma I
            L_inv = np.linalg.inv(np.linalg.cholesky(X_r))
            S = L_inv @ (M + np.swapaxes(M, -1, -2)) @ L_inv.T
            decay = min(decay, float(-np.max(np.linalg.eigvalsh(S)) / 2.0))
        count += closed.shape[0]
    return worst, (decay if min_eig > 0 else float("nan")), count, min_eig


def _finish(cert: RobustCertificate, raise_on_failure: bool) -> RobustCertificate:
    if raise_on_failure and not cert.passed:
        extra = (
            f", jump bound {cert.jump_bound:.4g} (must not exceed the design's mu) and decay rate "
            f"{cert.decay_rate:.3g} (must be > 0)"
            if cert.lyapunov == "switched"
            else ""
        )
        raise CertificateError(
            f"robust design refused: its certificate failed (min eig X = {cert.min_eig_X:.3g} must be > 0, "
            f"largest vertex LMI eigenvalue = {cert.max_vertex_lmi:.3g} must be < 0 over "
            f"{cert.n_vertex_lmis} vertices{extra}). Do not use these gains; redesign."
        )
    return cert
