"""What a trajectory asks of the robot before any feedback: feedforward voltages and rotation speed.
The feedforward (23)-(26) of a desired path, computed at the robot's state with every
combination of Coulomb signs, against the saturation ``u_max``; and the path's ``|omega|``
against the bound the polytopes of the error model (39)-(42) assume.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..schema import DURATION, RATE
from ..validate import number
from .model import BaseModel, base_model
from .params import RobotParams
from .reference import feedforward_batch
from .trajectory import Trajectory

__all__ = ["TrajectoryCheck", "check_trajectory", "feedforward_peaks", "feedforward_model"]


@dataclass(frozen=True)
class TrajectoryCheck:
    """What a trajectory asks of the robot before any feedback: feedforward voltage and rotation speed."""

    peak_feedforward_V: tuple[float, ...]
    time_of_peak_s: tuple[float, ...]
    u_max: float
    max_abs_omega: float
    time_of_max_omega_s: float
    omega_limit: float

    @property
    def voltage_ok(self) -> bool:
        return max(self.peak_feedforward_V) <= self.u_max

    @property
    def omega_ok(self) -> bool:
        return self.max_abs_omega <= self.omega_limit

    @property
    def headroom_V(self) -> tuple[float, ...]:
        """Voltage left to the feedback on each wheel in the worst case over the run."""
        return tuple(self.u_max - p for p in self.peak_feedforward_V)

    def suggested_omega_max(self, margin: float = 1.2) -> float:
        """A tighter angular-speed bound for the th2, th3 box: the trajectory's own range, with a margin."""
        return min(self.omega_limit, margin * self.max_abs_omega + 0.1)

    def problems(self) -> list[str]:
        out = []
        if not self.voltage_ok:
            j = int(np.argmax(self.peak_feedforward_V))
            out.append(
                f"the feedforward alone needs {self.peak_feedforward_V[j]:.3g} V on wheel {j} at t = "
                f"{self.time_of_peak_s[j]:.3g} s, {self.peak_feedforward_V[j] - self.u_max:.3g} V beyond the "
                f"saturation {self.u_max:g} V: slow the trajectory down (longer period, lower speed)"
            )
        if not self.omega_ok:
            out.append(
                f"|omega| reaches {self.max_abs_omega:.3g} rad/s at t = {self.time_of_max_omega_s:.3g} s, beyond "
                f"the {self.omega_limit:.4g} rad/s that the design's polytope assumes"
            )
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "peak_feedforward_V": list(self.peak_feedforward_V),
            "time_of_peak_s": list(self.time_of_peak_s),
            "headroom_V": list(self.headroom_V),
            "u_max": self.u_max,
            "max_abs_omega": self.max_abs_omega,
            "time_of_max_omega_s": self.time_of_max_omega_s,
            "omega_limit": self.omega_limit,
            "suggested_omega_max": self.suggested_omega_max(),
        }


def feedforward_model(params: RobotParams) -> Any:
    """The model whose feedforward :func:`feedforward_peaks` computes: the lumped coefficients of the paper's ring
    with the paper's structure, the :class:`~omnilpv.robot.model.BaseModel` of any other base. Both have ``u_max``
    and ``omega_bar``."""
    return params.coefficients() if params.is_paper_ring and params.structure == "paper" else base_model(params)


def check_trajectory(
    trajectory: Trajectory,
    params: RobotParams,
    *,
    duration: float,
    rate: float = 200.0,
    omega_limit: float | None = None,
) -> TrajectoryCheck:
    """Feedforward voltages and rotation speed along the trajectory, worst case over Coulomb signs.

    The robot is taken on the path (its heading and angular speed the path's); the
    Coulomb terms of the feedforward depend on the signs of the robot's velocities,
    so every sign combination is tried and the largest voltage kept.
    """
    duration = DURATION.parse("check_trajectory: duration", duration)
    rate = RATE.parse("check_trajectory: rate", rate)
    co = feedforward_model(params)
    limit = co.omega_bar if omega_limit is None else number("check_trajectory: omega_limit", omega_limit, minimum=0.0)
    t = np.linspace(0.0, duration, min(20_001, max(2, int(math.ceil(duration * rate)) + 1)))
    p, dp, ddp = trajectory.evaluate(t)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(dp)) and np.all(np.isfinite(ddp))):
        k = int(np.flatnonzero(~(np.all(np.isfinite(dp), axis=0) & np.all(np.isfinite(ddp), axis=0)))[0])
        raise ConfigError(f"trajectory: its derivatives do not exist (not finite) at t = {t[k]:g} s")
    peak, when = feedforward_peaks(t, p, dp, ddp, co, heading_offsets=(0.0,), omega_offsets=(0.0,))
    k_w = int(np.argmax(np.abs(dp[2])))
    return TrajectoryCheck(  # peak and when have one entry per wheel
        tuple(map(float, peak)),
        tuple(map(float, when)),
        co.u_max,
        float(abs(dp[2, k_w])),
        float(t[k_w]),
        limit,
    )


def feedforward_peaks(
    t: np.ndarray, p: np.ndarray, dp: np.ndarray, ddp: np.ndarray, co: Any, *, heading_offsets: Any, omega_offsets: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Largest ``|u^r_j|`` per wheel along a sampled path, and when it occurs.

    The feedforward is computed at the robot's state: the robot is put on the path with
    its heading and angular speed offset by every given value, and with every
    combination of the signs of its front, normal (and, where the path does not turn,
    angular) velocities, which choose the Coulomb terms.
    """
    n_wheels = co.n_wheels if isinstance(co, BaseModel) else 4
    peak = np.zeros(n_wheels)
    when = np.zeros(n_wheels)
    for dtheta in heading_offsets:
        theta = p[2] + dtheta
        s, c = np.sin(theta), np.cos(theta)
        for domega in omega_offsets:
            for sign in itertools.product((1.0, -1.0), repeat=3):
                front, normal, w_sign = (1e-3 * v for v in sign)
                omega = dp[2] + domega
                omega = np.where(np.abs(omega) < 1e-9, w_sign, omega)  # a sign where the path does not turn
                q = np.column_stack(
                    [np.zeros_like(s), front * c - normal * s, np.zeros_like(s), front * s + normal * c, theta, omega]
                )
                if isinstance(co, BaseModel):  # any base: the least-norm voltages of its model
                    ur = np.abs(co.feedforward(q.T, dp, ddp)).T
                else:
                    ur = np.abs(feedforward_batch(q, dp.T, ddp.T, co))
                k = np.argmax(ur, axis=0)
                better = ur[k, range(n_wheels)] > peak
                peak = np.where(better, ur[k, range(n_wheels)], peak)
                when = np.where(better, t[k], when)
    return peak, when
