"""The switching gain-scheduled error-feedback controller, (28) with gain (43): each sample, the region ``r`` is the
sector of the robot's heading, the gain is ``K = sum_i gamma_i(th1, th2, th3) K_i^(r)`` with ``gamma`` the
multilinear coordinates of ``(th1, th2, th3)`` in the box, and the applied voltage is ``u = sat(u^r - K e)``
(``du = u^r - u = K e``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lpv.polytope import Box
from ..lpv.regions import CirclePartition
from ..robot.errormodel import scheduling_parameters
from ..robot.params import Coefficients

__all__ = ["GainSchedule", "saturate"]


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """Vertex gains of every region, ``gains[r, i]`` of shape ``(4, 6)``, over a ``Box`` and a partition."""

    box: Box
    partition: CirclePartition
    gains: np.ndarray

    def __post_init__(self) -> None:
        gains = np.asarray(self.gains, dtype=float)
        expected = (self.partition.n_regions, self.box.n_vertices)
        if gains.ndim != 4 or gains.shape[:2] != expected:
            raise ValueError(f"GainSchedule: gains must have shape {expected} + (m, n), got {gains.shape}")
        gains.flags.writeable = False
        object.__setattr__(self, "gains", gains)

    def region_of(self, q: np.ndarray) -> int:
        return self.partition.region_of(float(q[4]))

    def gain_at(self, th: np.ndarray, region: int) -> np.ndarray:
        """``K(th)`` of (43) in ``region``, with coordinates clipped to the box."""
        gamma = self.box.coordinates(th[:3], clip=True)
        return np.tensordot(gamma, self.gains[region], axes=1)

    def gain(self, q: np.ndarray, co: Coefficients) -> np.ndarray:
        """The scheduled, switched gain at the robot state ``q``."""
        return self.gain_at(scheduling_parameters(q, co), self.region_of(q))


def saturate(u: np.ndarray, u_max: float) -> np.ndarray:
    """Symmetric saturation of every motor voltage at ``+-u_max``: the ``sat`` of ``u = sat(u^r - K e)`` (28)."""
    return np.clip(u, -u_max, u_max)
