"""Switching partitions of a scheduling angle (Section 4, Fig. 2).
A parameter pair ``(sin a, cos a)`` lives on the unit circle. Any single convex
polytope around the whole circle contains the origin; a system whose input matrix
is linear in the pair loses rank there. Splitting the circle into sectors of
opening below pi gives one polygon per sector that holds its arc and excludes
the origin: the arc's two end points and the meeting point of their tangents.
With four sectors starting at 0 this is exactly the paper's triangles, with
corners at the axis points and at ``(+-1, +-1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .polytope import ConvexPolygon

__all__ = ["Sector", "CirclePartition", "circle_point"]

TWO_PI = 2.0 * math.pi


def circle_point(angle: float) -> np.ndarray:
    """The scheduling pair ``(sin a, cos a)`` of an angle, in that order."""
    return np.array([math.sin(angle), math.cos(angle)])


@dataclass(frozen=True, eq=False)
class Sector:
    """One region of a partition: angles in ``[start, stop)`` and a polygon holding their arc."""

    start: float
    stop: float
    polygon: ConvexPolygon

    def contains_angle(self, angle: float) -> bool:
        a = (angle - self.start) % TWO_PI
        return a < (self.stop - self.start) or math.isclose(a, 0.0)


@dataclass(frozen=True, eq=False)
class CirclePartition:
    """Partition of the circle of ``(sin a, cos a)`` into sectors with enclosing polygons.

    Use :meth:`sectors_of` for ``n`` equal sectors (``n = 4``: the paper's
    quadrants) or :meth:`single` for the standard, non-switching polytope: the
    square ``[-1, 1]^2``, which contains the origin.
    """

    sectors: tuple[Sector, ...]
    name: str

    @classmethod
    def sectors_of(cls, n: int, *, offset: float = 0.0) -> CirclePartition:
        """``n >= 3`` equal sectors, the first starting at angle ``offset`` [rad]."""
        if isinstance(n, bool) or not isinstance(n, int) or n < 3:
            raise ConfigError(
                f"partition: number of sectors must be an integer >= 3 (each sector's opening must be "
                f"below pi for its polygon to exclude the origin), got {n!r}"
            )
        if not math.isfinite(offset):
            raise ConfigError(f"partition: offset must be finite, got {offset!r}")
        width = TWO_PI / n
        # Tangents at the two ends meet on the bisector at radius 1 / cos(width / 2).
        apex_radius = 1.0 / math.cos(width / 2.0)
        sectors = []
        for k in range(n):
            a, b = offset + k * width, offset + (k + 1) * width
            polygon = ConvexPolygon(
                np.array([circle_point(a), apex_radius * circle_point((a + b) / 2.0), circle_point(b)])
            )
            sectors.append(Sector(a, b, polygon))
        return cls(tuple(sectors), name="quadrants" if (n == 4 and offset == 0.0) else f"sectors{n}")

    @classmethod
    def single(cls) -> CirclePartition:
        """One polytope, the square ``[-1, 1]^2`` around the whole circle (Fig. 2, dash-dot)."""
        square = ConvexPolygon(np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]))
        return cls((Sector(0.0, TWO_PI, square),), name="single")

    @property
    def n_regions(self) -> int:
        return len(self.sectors)

    @property
    def offset(self) -> float:
        return self.sectors[0].start

    def region_of(self, angle: float) -> int:
        """Index of the sector holding ``angle`` (sector ``k`` is ``[start_k, stop_k)``)."""
        n = len(self.sectors)
        k = int(((angle - self.offset) % TWO_PI) // (TWO_PI / n))
        return min(k, n - 1)  # guards the rounding of an angle a hair below 2 pi

    def regions_of(self, angles: np.ndarray) -> np.ndarray:
        """:meth:`region_of` for an array of angles at once."""
        n = len(self.sectors)
        k = ((np.asarray(angles, dtype=float) - self.offset) % TWO_PI) // (TWO_PI / n)
        return np.minimum(k.astype(np.int64), n - 1)

    def covers_circle(self, *, samples: int = 3600) -> bool:
        """Check that every sector's polygon holds its arc (a property of the construction)."""
        for angle in np.linspace(0.0, TWO_PI, samples, endpoint=False):
            sector = self.sectors[self.region_of(angle)]
            if not sector.polygon.contains(circle_point(angle), tol=1e-9):
                return False
        return True
