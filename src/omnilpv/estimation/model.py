"""The robot's model as an estimator needs it, in the coordinates where the wheels cannot see the heading.

The filter's state is ``s = (x, y, theta, v_f, v_n, omega)``: the position and heading in the world frame,
the twist ``nu = (v_f, v_n, omega)`` in the body frame. The twist obeys ``nu' = F_b(nu, u) / m`` (plus
``-omega S nu`` for the rigid body), with no ``theta`` in it, and the encoders and the gyro measure only
``nu``; so the heading is structurally unobservable from them whatever point the filter linearises at,
which the world-frame form ``(x, vx, y, vy, theta, omega)`` is not (its linearisation lends the wheels
a spurious view of the heading, and the filter grows overconfident; ``docs/theory/estimation.md``).
The derivative equals :func:`omnilpv.robot.dynamics` turned into these coordinates (tested), and its
Jacobian is in closed form (the Coulomb term's derivative, zero almost everywhere, left out).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..robot.dynamics import STRUCTURES, wheel_coefficients
from ..robot.geometry import WheelLayout
from ..robot.model import coulomb_sign
from ..robot.params import RobotParams

__all__ = ["RobotModel"]


@dataclass(frozen=True, eq=False)
class RobotModel:
    """The rigid-body or published model of a base, precomputed for batches of states.

    Parameters
    ----------
    params : RobotParams
        Mass, inertia, motor and friction.
    layout : WheelLayout, optional
        The wheels; ``None`` is the paper's ring of four at ``params.d``.
    structure : {"paper", "rigid"}
        As in :func:`omnilpv.robot.dynamics`.
    """

    params: RobotParams
    layout: WheelLayout | None = None
    structure: str = "paper"

    def __post_init__(self) -> None:
        if not isinstance(self.params, RobotParams):
            raise ConfigError(f"params must be RobotParams, got {type(self.params).__name__}")
        layout = WheelLayout.paper(self.params.d) if self.layout is None else self.layout
        if not isinstance(layout, WheelLayout):
            raise ConfigError(f"layout must be a WheelLayout or None, got {type(layout).__name__}")
        if self.structure not in STRUCTURES:
            raise ConfigError(f"structure must be one of {', '.join(map(repr, STRUCTURES))}, got {self.structure!r}")
        object.__setattr__(self, "layout", layout)
        p = self.params
        G = layout.G
        k_u, k_e = wheel_coefficients(p, layout)
        inv_mass = np.array([1.0 / p.M, 1.0 / p.M, 1.0 / p.J])
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "input_map", inv_mass[:, None] * (G * k_u[None, :]))  # (3, N)
        damping = G @ np.diag(k_e) @ G.T + np.diag([p.Bv, p.Bvn, p.Bw])
        object.__setattr__(self, "damping", inv_mass[:, None] * damping)  # (3, 3)
        object.__setattr__(self, "coulomb", inv_mass * np.array([p.Cv, p.Cvn, p.Cw]))
        radius = layout.per_wheel("r", p.r)
        object.__setattr__(self, "wheel_rate", G.T / radius[:, None])  # (N, 3): wheel speeds from nu

    # set in __post_init__ (declared for type checkers)
    G: np.ndarray = None  # type: ignore[assignment]
    input_map: np.ndarray = None  # type: ignore[assignment]
    damping: np.ndarray = None  # type: ignore[assignment]
    coulomb: np.ndarray = None  # type: ignore[assignment]
    wheel_rate: np.ndarray = None  # type: ignore[assignment]

    @property
    def n_wheels(self) -> int:
        return int(self.G.shape[1])

    def twist(self, q: np.ndarray) -> np.ndarray:
        """Body twist ``nu = (R^T v, omega)`` of world-frame states ``(..., 6)``."""
        c, s = np.cos(q[..., 4]), np.sin(q[..., 4])
        return np.stack([c * q[..., 1] + s * q[..., 3], -s * q[..., 1] + c * q[..., 3], q[..., 5]], axis=-1)

    def to_filter(self, q: np.ndarray) -> np.ndarray:
        """The filter's coordinates ``(x, y, theta, v_f, v_n, omega)`` of world-frame states ``(..., 6)``."""
        nu = self.twist(q)
        return np.stack([q[..., 0], q[..., 2], q[..., 4], nu[..., 0], nu[..., 1], nu[..., 2]], axis=-1)

    def to_world(self, s: np.ndarray) -> np.ndarray:
        """World-frame states ``(x, vx, y, vy, theta, omega)`` of filter states ``(..., 6)``."""
        c, sn = np.cos(s[..., 2]), np.sin(s[..., 2])
        vx = c * s[..., 3] - sn * s[..., 4]
        vy = sn * s[..., 3] + c * s[..., 4]
        return np.stack([s[..., 0], vx, s[..., 1], vy, s[..., 2], s[..., 5]], axis=-1)

    def world_jacobian(self, s: np.ndarray) -> np.ndarray:
        """``d q / d s`` of :meth:`to_world`, ``(..., 6, 6)`` (to carry a covariance into the world frame)."""
        c, sn = np.cos(s[..., 2]), np.sin(s[..., 2])
        T = np.zeros(s.shape[:-1] + (6, 6))
        T[..., 0, 0] = T[..., 2, 1] = T[..., 4, 2] = T[..., 5, 5] = 1.0
        T[..., 1, 2] = -sn * s[..., 3] - c * s[..., 4]
        T[..., 1, 3], T[..., 1, 4] = c, -sn
        T[..., 3, 2] = c * s[..., 3] - sn * s[..., 4]
        T[..., 3, 3], T[..., 3, 4] = sn, c
        return T

    def filter_jacobian(self, q: np.ndarray) -> np.ndarray:
        """``d s / d q`` of :meth:`to_filter`, ``(..., 6, 6)`` (to carry a prior into the filter's coordinates)."""
        c, sn = np.cos(q[..., 4]), np.sin(q[..., 4])
        nu = self.twist(q)
        T = np.zeros(q.shape[:-1] + (6, 6))
        T[..., 0, 0] = T[..., 1, 2] = T[..., 2, 4] = T[..., 5, 5] = 1.0
        T[..., 3, 1], T[..., 3, 3], T[..., 3, 4] = c, sn, nu[..., 1]
        T[..., 4, 1], T[..., 4, 3], T[..., 4, 4] = -sn, c, -nu[..., 0]
        return T

    def _body_acceleration(self, nu: np.ndarray, u: np.ndarray) -> np.ndarray:
        return u @ self.input_map.T - nu @ self.damping.T - self.coulomb * coulomb_sign(nu)

    def derivative(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``s' = f(s, u)`` over leading axes: :func:`omnilpv.robot.dynamics` in the filter's coordinates.

        ``p' = R(theta) (v_f, v_n)``, ``theta' = omega``, ``nu' = F_b / m``, plus ``(omega v_n, -omega v_f)``
        in ``(v_f', v_n')`` for the rigid body; the published structure's ``omega x v`` term in the world frame
        is exactly the one that cancels the frame's rotation, so in the body frame it has none.
        """
        c, sn = np.cos(s[..., 2]), np.sin(s[..., 2])
        vf, vn, w = s[..., 3], s[..., 4], s[..., 5]
        acc = self._body_acceleration(s[..., 3:6], u)
        af, an = acc[..., 0], acc[..., 1]
        if self.structure == "rigid":
            af = af + w * vn
            an = an - w * vf
        return np.stack([c * vf - sn * vn, sn * vf + c * vn, w, af, an, acc[..., 2]], axis=-1)

    def jacobian(self, s: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``df/ds`` of shape ``(..., 6, 6)``: every smooth term (the Coulomb term's derivative left out)."""
        c, sn = np.cos(s[..., 2]), np.sin(s[..., 2])
        vf, vn, w = s[..., 3], s[..., 4], s[..., 5]
        J = np.zeros(s.shape[:-1] + (6, 6))
        J[..., 0, 2] = -sn * vf - c * vn
        J[..., 0, 3], J[..., 0, 4] = c, -sn
        J[..., 1, 2] = c * vf - sn * vn
        J[..., 1, 3], J[..., 1, 4] = sn, c
        J[..., 2, 5] = 1.0
        J[..., 3:6, 3:6] = -self.damping
        if self.structure == "rigid":
            J[..., 3, 4] += w
            J[..., 3, 5] += vn
            J[..., 4, 3] -= w
            J[..., 4, 5] -= vf
        return J

    def wheel_speeds(self, s: np.ndarray) -> np.ndarray:
        """Angular speed of every wheel [rad/s] of filter states ``(..., 6)``, ``(..., N)``: ``G^T nu / r``
        (linear in the twist: its Jacobian is :attr:`wheel_rate` on the twist's columns)."""
        return s[..., 3:6] @ self.wheel_rate.T
