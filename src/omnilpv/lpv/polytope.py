"""Polytopes of scheduling parameters: boxes with multilinear coordinates, and convex polygons.
Nothing here knows about robots; the coordinates are the ``gamma_i`` of (33) and
(41), the vertices the corners at which the vertex systems of (44)-(45) are taken.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["Box", "ConvexPolygon"]


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box ``lower <= p <= upper`` in parameter space.

    Its ``2**p`` vertices are enumerated in the order of
    ``itertools.product([lo1, hi1], [lo2, hi2], ...)``: the first parameter is the
    most significant "bit".
    """

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        lower = np.atleast_1d(np.asarray(self.lower, dtype=float))
        upper = np.atleast_1d(np.asarray(self.upper, dtype=float))
        if lower.shape != upper.shape or lower.ndim != 1:
            raise ConfigError(f"Box: lower {lower.shape} and upper {upper.shape} must be 1-D of one length")
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ConfigError("Box: bounds must be finite")
        if np.any(upper <= lower):
            raise ConfigError(f"Box: every upper bound must exceed its lower bound, got {lower} and {upper}")
        lower.flags.writeable = False
        upper.flags.writeable = False
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def dim(self) -> int:
        return int(self.lower.size)

    @property
    def n_vertices(self) -> int:
        return 2**self.dim

    def vertices(self) -> np.ndarray:
        """Vertices, shape ``(2**dim, dim)``, in ``itertools.product`` order."""
        return np.array(list(itertools.product(*zip(self.lower, self.upper, strict=False))), dtype=float)

    def contains(self, point: np.ndarray, *, tol: float = 0.0) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= self.lower - tol) and np.all(p <= self.upper + tol))

    def coordinates(self, point: np.ndarray, *, clip: bool = True) -> np.ndarray:
        """Multilinear (barycentric-product) coordinates of ``point`` (shape ``(..., dim)``).

        ``gamma_v = prod_k (t_k if bit_k(v) else 1 - t_k)`` with
        ``t_k = (p_k - lo_k) / (hi_k - lo_k)``. They are non-negative, sum to one,
        and reproduce every function affine in each parameter exactly:
        ``sum_v gamma_v f(vertex_v) = f(point)``. With ``clip`` a point outside the
        box is first projected onto it, so the scheduled gain stays a convex
        combination of the vertex gains.
        """
        t = (np.asarray(point, dtype=float) - self.lower) / (self.upper - self.lower)
        if clip:
            t = np.clip(t, 0.0, 1.0)
        gamma = np.ones(t.shape[:-1] + (1,))
        for k in range(self.dim):  # first parameter most significant, as in vertices()
            tk = t[..., k, None, None]
            gamma = (gamma[..., :, None] * np.concatenate([1.0 - tk, tk], axis=-1)).reshape(t.shape[:-1] + (-1,))
        return gamma


@dataclass(frozen=True, eq=False)
class ConvexPolygon:
    """Convex polygon in the plane, vertices listed counter-clockwise or clockwise."""

    vertices: np.ndarray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ConfigError(f"ConvexPolygon: need at least 3 vertices of shape (k, 2), got {v.shape}")
        v.flags.writeable = False
        object.__setattr__(self, "vertices", v)

    def _signed_edge_distances(self, point: np.ndarray) -> np.ndarray:
        v = self.vertices
        edges = np.roll(v, -1, axis=0) - v
        rel = np.asarray(point, dtype=float) - v
        cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
        orientation = np.sign(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        return orientation * cross / np.linalg.norm(edges, axis=1)

    def contains(self, point: np.ndarray, *, tol: float = 1e-12) -> bool:
        """True when ``point`` lies in the closed polygon (within ``tol``)."""
        return bool(np.all(self._signed_edge_distances(point) >= -tol))
