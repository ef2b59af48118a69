"""Switching polytopic LPV systems with constant polytopic uncertainty: in each region the plant is
``x' = (A(gamma) + dA(mu)) x + T(mu) B(delta) u`` with the uncertainty ``mu`` a convex combination of vertices
``(dA_u, T_u)``, so the closed loop is a convex combination of the vertex closed loops
``A_i + dA_u + T_u B_w K_i`` (:func:`vertex_closed_loops`; derivation in ``docs/theory/lyapunov.md``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ...validate import number
from ..symmetry import RegionSymmetry
from ..system import PolytopicRegion, SwitchingPolytopicSystem

__all__ = ["UncertainRegion", "UncertainSwitchingSystem", "vertex_closed_loops", "scale_uncertainty"]


@dataclass(frozen=True, eq=False)
class UncertainRegion:
    """One switching region: scheduled ``A`` ``(N, n, n)``, inputs ``B`` ``(W, n, m)``,
    uncertainty vertices ``dA`` ``(U, n, n)`` and ``T`` ``(U, n, n)`` (pairs). ``dA`` may also differ at each
    scheduling vertex, shape ``(N, U, n, n)``: a mismatch that is affine in the scheduling variables (it turns
    with the heading as ``A`` does) is then exact at every point of the polytope, with no cover of its own."""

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
        if (
            dA.ndim not in (3, 4)
            or dA.shape[-2:] != (n, n)
            or T.shape != dA.shape[-3:]
            or (dA.ndim == 4 and dA.shape[0] != nominal.A.shape[0])
        ):
            raise ConfigError(
                f"UncertainRegion: dA and T must both have shape (U, {n}, {n}) (dA may also be "
                f"({nominal.A.shape[0]}, U, {n}, {n}), one stack per scheduling vertex), got {dA.shape} and {T.shape}"
            )
        if not (np.all(np.isfinite(dA)) and np.all(np.isfinite(T))):
            raise ConfigError("UncertainRegion: uncertainty vertices must be finite")
        index = np.arange(T.shape[0]) if self.lyapunov_index is None else np.asarray(self.lyapunov_index)
        if (
            index.shape != (T.shape[0],)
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
    def lyapunov_indices(self) -> np.ndarray:
        """:attr:`lyapunov_index` as validated, never ``None`` (``__post_init__`` fills it in)."""
        assert self.lyapunov_index is not None
        return self.lyapunov_index

    @property
    def n_lyapunov(self) -> int:
        return int(self.lyapunov_indices.max()) + 1

    @property
    def nominal(self) -> PolytopicRegion:
        return PolytopicRegion(self.A, self.B)

    @property
    def n_uncertain(self) -> int:
        return int(self.T.shape[0])

    @property
    def per_vertex(self) -> bool:
        """True where ``dA`` differs at each scheduling vertex (shape ``(N, U, n, n)``)."""
        return bool(self.dA.ndim == 4)

    def dA_at(self, i: int) -> np.ndarray:
        """The uncertainty vertices ``dA_u`` at scheduling vertex ``i``, shape ``(U, n, n)``."""
        return self.dA[i] if self.dA.ndim == 4 else self.dA

    def open_loops(self) -> np.ndarray:
        """``A_i + dA_u`` at every pair, shape ``(N, 1, U, n, n)`` (broadcasts against the inputs' axis)."""
        dA = self.dA[:, None] if self.dA.ndim == 4 else self.dA[None, None]
        return self.A[:, None, None] + dA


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
        relabelled region's vertex conditions are the representative's, as in :mod:`omnilpv.lpv.symmetry`.
        """
        return SwitchingPolytopicSystem(
            tuple(
                PolytopicRegion(
                    np.concatenate(
                        [
                            r.A,
                            r.dA.reshape(-1, *r.T.shape[1:]),
                            r.T,
                            r.lyapunov_indices[:, None, None] * np.ones_like(r.T),
                        ]
                    ),
                    r.B,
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
    return region.open_loops() + TBK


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
