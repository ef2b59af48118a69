"""Switching polytopic LPV systems: the vertex matrices of each switching region (Section 4).
``x' = A(theta) x + B(theta) u`` with ``A`` and ``B`` convex combinations of vertex
matrices inside each region of a switching partition; this is what the synthesis
and the certificate take, and what the symmetry reduction relabels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["PolytopicRegion", "SwitchingPolytopicSystem"]


@dataclass(frozen=True, eq=False)
class PolytopicRegion:
    """Vertex systems of one region: ``A`` of shape ``(N, n, n)``, ``B`` of shape ``(W, n, m)``.

    One gain ``K_i`` is designed per ``A`` vertex; it must serve every ``B`` vertex.
    """

    A: np.ndarray
    B: np.ndarray

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        B = np.asarray(self.B, dtype=float)
        if A.ndim != 3 or A.shape[1] != A.shape[2]:
            raise ConfigError(f"PolytopicRegion: A must have shape (N, n, n), got {A.shape}")
        if B.ndim != 3 or B.shape[1] != A.shape[1]:
            raise ConfigError(f"PolytopicRegion: B must have shape (W, n, m) with n = {A.shape[1]}, got {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ConfigError("PolytopicRegion: vertex matrices must be finite")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)


@dataclass(frozen=True, eq=False)
class SwitchingPolytopicSystem:
    """A switching polytopic LPV system: one :class:`PolytopicRegion` per switching region."""

    regions: tuple[PolytopicRegion, ...]

    def __post_init__(self) -> None:
        regions = tuple(self.regions)
        if not regions:
            raise ConfigError("SwitchingPolytopicSystem: need at least one region")
        shapes = {(r.A.shape[1], r.B.shape[2]) for r in regions}
        if len(shapes) != 1:
            raise ConfigError(f"SwitchingPolytopicSystem: regions disagree on (n_states, n_inputs): {shapes}")
        object.__setattr__(self, "regions", regions)

    @property
    def n_states(self) -> int:
        return int(self.regions[0].A.shape[1])

    @property
    def n_inputs(self) -> int:
        return int(self.regions[0].B.shape[2])

    @property
    def n_lmis(self) -> int:
        """Number of vertex LMIs (45): the sum over regions of ``N_r * W_r``."""
        return sum(r.A.shape[0] * r.B.shape[0] for r in self.regions)
