"""Symmetries between the regions of a switching polytopic system, to solve fewer LMIs: a region whose ``A`` vertices
are another's and whose ``B`` vertices are the other's with the inputs signed-permuted, ``B^(r) = B^(p) P``, has the
same LMIs with ``Gamma^(r) = P^T Gamma^(p)``, so only representatives are solved (the robot's four quadrants are
one; docs/theory/lmis.md, "One quadrant solved, four certified"); the certificate never relies on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .system import SwitchingPolytopicSystem

__all__ = ["RegionSymmetry", "find_region_symmetry", "signed_permutation"]


@dataclass(frozen=True, eq=False)
class RegionSymmetry:
    """Each region's representative and the signed input permutation that maps onto it.

    ``source[r]`` is the representative whose LMIs region ``r`` repeats
    (``source[p] == p`` for a representative) and ``transforms[r]`` the ``m x m``
    signed permutation ``P`` with ``A^(r) = A^(p)`` and ``B_w^(r) = B_w^(p) P``.
    """

    source: tuple[int, ...]
    transforms: tuple[np.ndarray, ...]

    @classmethod
    def identity(cls, n_regions: int, n_inputs: int) -> RegionSymmetry:
        """No symmetry: every region is its own representative."""
        return cls(tuple(range(n_regions)), tuple(np.eye(n_inputs) for _ in range(n_regions)))

    @property
    def representatives(self) -> tuple[int, ...]:
        """The regions whose LMIs are solved, in increasing order."""
        return tuple(r for r, p in enumerate(self.source) if r == p)

    @property
    def is_trivial(self) -> bool:
        return len(self.representatives) == len(self.source)

    def preserves(self, weight: np.ndarray, *, rtol: float = 1e-12) -> bool:
        """True when every transform leaves the input weight ``R`` unchanged: ``P^T R P = R``."""
        W = np.asarray(weight, dtype=float)
        scale = max(1.0, float(np.max(np.abs(W))))
        return all(np.allclose(P.T @ W @ P, W, rtol=0.0, atol=rtol * scale) for P in self.transforms)

    def reduce(self, system: SwitchingPolytopicSystem) -> SwitchingPolytopicSystem:
        """The system of the representative regions only."""
        return SwitchingPolytopicSystem(tuple(system.regions[p] for p in self.representatives))

    def expand(self, gains: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
        """Gains of every region from those of the representatives: ``K^(r) = P^T K^(p)``."""
        by_region = dict(zip(self.representatives, gains, strict=False))
        return tuple(
            np.einsum("jk,ijn->ikn", P, by_region[p]) for p, P in zip(self.source, self.transforms, strict=False)
        )


def find_region_symmetry(system: SwitchingPolytopicSystem, *, rtol: float = 1e-9) -> RegionSymmetry:
    """Map each region onto an earlier one when their vertex systems differ by a signed input permutation.

    Vertices must come in the same order in both regions (a partition built by
    rotating one sector does). Entries are compared to ``rtol`` times the largest
    entry, so vertices computed by trigonometry at rotated angles still match.
    """
    m = system.n_inputs
    regions = system.regions
    scale = max(float(np.max(np.abs(r.B))) for r in regions) or 1.0
    atol = rtol * scale
    source: list[int] = []
    transforms: list[np.ndarray] = []
    for r, reg in enumerate(regions):
        found = None
        for p in dict.fromkeys(source):  # representatives so far
            rep = regions[p]
            if rep.A.shape != reg.A.shape or rep.B.shape != reg.B.shape:
                continue
            if not np.allclose(reg.A, rep.A, rtol=0.0, atol=rtol * max(1.0, float(np.max(np.abs(rep.A))))):
                continue
            P = signed_permutation(rep.B, reg.B, atol)
            if P is not None:
                found = (p, P)
                break
        if found is None:
            found = (r, np.eye(m))
        source.append(found[0])
        transforms.append(found[1])
    return RegionSymmetry(tuple(source), tuple(transforms))


def signed_permutation(B_from: np.ndarray, B_to: np.ndarray, atol: float) -> np.ndarray | None:
    """``P`` (signed permutation) with ``B_to[w] = B_from[w] @ P`` for every vertex ``w`` (arrays ``(W, n, m)``),
    each column matched to ``atol``; or None."""
    m = B_from.shape[2]
    cols_from = B_from.transpose(2, 0, 1).reshape(m, -1)  # input column l over all vertices
    cols_to = B_to.transpose(2, 0, 1).reshape(m, -1)
    P = np.zeros((m, m))
    used = np.zeros(m, dtype=bool)
    for k in range(m):
        match = next(
            (
                (l, sign)
                for l in range(m)
                if not used[l]
                for sign in (1.0, -1.0)
                if np.allclose(cols_to[k], sign * cols_from[l], rtol=0.0, atol=atol)
            ),
            None,
        )
        if match is None:
            return None
        P[match[0], k] = match[1]
        used[match[0]] = True
    return P
