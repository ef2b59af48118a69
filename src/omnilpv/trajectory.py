"""Desired trajectories: position, heading and their first two derivatives at any time.

The paper tracks the circle (14)-(16); its derivatives are (17)-(22).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

__all__ = ["Trajectory", "Circle"]


class Trajectory:
    """Base class: a C^2 desired path ``p(t) = (x_d, y_d, theta_d)``.

    Subclasses implement :meth:`evaluate`; everything else (sampling on a grid,
    the initial reference state) is derived from it.
    """

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(p, dp, ddp)``, each of shape ``(3,) + t.shape``: value, rate, acceleration."""
        raise NotImplementedError

    def state(self, t: float | np.ndarray) -> np.ndarray:
        """Desired state in the layout of ``q``: ``(x, vx, y, vy, theta, omega)``."""
        p, dp, _ = self.evaluate(np.asarray(t, dtype=float))
        return np.stack([p[0], dp[0], p[1], dp[1], p[2], dp[2]])

    def initial_reference_state(self) -> np.ndarray:
        """The reference model's initial state: the desired state at ``t = 0`` (Section 5)."""
        return self.state(0.0)

    def to_dict(self) -> dict[str, object]:
        raise NotImplementedError


@dataclass(frozen=True)
class Circle(Trajectory):
    """The circle (14)-(16): ``x = rho cos(2 pi t / T)``, ``y = rho sin(.)``, ``theta = 2 pi t / T``.

    Parameters
    ----------
    radius : float
        ``rho`` [m], > 0.
    period : float
        ``T`` [s], time of one revolution, > 0. Negative periods are not allowed;
        use ``clockwise=True`` to go round the other way.
    clockwise : bool
        Reverse the direction of travel (and of rotation).
    heading_offset : float
        Constant added to the heading, ``theta_d = 2 pi t / T + offset`` [rad]. The
        paper's 0 keeps the robot's front velocity at zero all the way round (its
        Coulomb sign flips constantly); any other value gives velocities whose signs
        never change.
    """

    radius: float = 2.0
    period: float = 20.0
    clockwise: bool = False
    heading_offset: float = 0.0

    def __post_init__(self) -> None:
        for name in ("radius", "period"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"Circle: {name} must be a finite number > 0, got {value!r}")
        if isinstance(self.heading_offset, bool) or not isinstance(self.heading_offset, (int, float)) \
                or not math.isfinite(self.heading_offset):
            raise ConfigError(f"Circle: heading_offset must be a finite number [rad], got {self.heading_offset!r}")

    @property
    def angular_rate(self) -> float:
        """``2 pi / T`` [rad/s], signed by the direction."""
        return (-1.0 if self.clockwise else 1.0) * 2.0 * math.pi / self.period

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        w, rho = self.angular_rate, self.radius
        phase = w * t
        s, c = np.sin(phase), np.cos(phase)
        zero = np.zeros_like(t)
        p = np.stack([rho * c, rho * s, phase + self.heading_offset])  # (14)-(16)
        dp = np.stack([-rho * w * s, rho * w * c, zero + w])  # (17)-(19)
        ddp = np.stack([-rho * w**2 * c, -rho * w**2 * s, zero])  # (20)-(22)
        return p, dp, ddp

    def to_dict(self) -> dict[str, object]:
        return {"kind": "circle", "radius": self.radius, "period": self.period, "clockwise": self.clockwise,
                "heading_offset": self.heading_offset}
