"""A reference governor for starts outside the certified set, so the robot never relies on luck: the reference
model starts on the segment from the robot's state to the path's, as close to the path as the certified set
``E_c`` allows, and joins the path along a C^2 quintic blend whose feedforward stays within what the certificate
leaves to it, so the error starts in ``E_c`` and stays there (docs/theory/certificates.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..robot.feasibility import feedforward_model, feedforward_peaks
from ..robot.trajectory import JoinedTrajectory, Trajectory
from ..validate import state_vector
from .design import Design
from .saturation import no_saturation_level, voltage_budget

__all__ = ["CertifiedSet", "certified_set", "GovernedStart", "govern"]


@dataclass(frozen=True, eq=False)
class CertifiedSet:
    """``E_c = {e^T X^-1 e <= level}``, with the voltage budget it was certified for."""

    X: np.ndarray
    level: float
    headroom: np.ndarray
    heading_spread: float
    omega_spread: float

    def value(self, e: np.ndarray) -> float:
        """``e^T X^-1 e / level``: at most 1 inside."""
        return float(e @ np.linalg.solve(self.X, e) / self.level)


def certified_set(
    design: Design,
    trajectory: Trajectory,
    *,
    duration: float,
    heading_spread: float = 1.0,
    omega_spread: float = 1.0,
    reserve: float = 0.1,
) -> CertifiedSet:
    """The certified set of a design along a trajectory.

    A saturation-aware design carries its own (``level = 1``). For any other design the
    largest level set of its Lyapunov function on which no wheel's feedback exceeds the
    budget (less ``reserve * u_max`` kept for a joining reference's feedforward), and which
    keeps heading and angular speed within the spreads, is computed.
    """
    if "saturation" in design.extra:
        info = design.extra["saturation"]
        return CertifiedSet(
            design.X, 1.0, np.asarray(info["headroom_V"]), info["heading_spread_rad"], info["omega_spread_rad_s"]
        )
    h = (
        voltage_budget(
            trajectory, design.params, duration=duration, heading_spread=heading_spread, omega_spread=omega_spread
        )
        - reserve * design.params.u_max
    )
    if np.any(h <= 0):
        raise ConfigError("the trajectory's feedforward alone reaches the saturation: no certified set exists")
    level = min(
        no_saturation_level(design.X, design.gains, h),
        heading_spread**2 / design.X[4, 4],
        omega_spread**2 / design.X[5, 5],
    )
    return CertifiedSet(design.X, level, h, heading_spread, omega_spread)


@dataclass(frozen=True, eq=False)
class GovernedStart:
    """What the governor chose: the reference's start, the joining path, and how far it had to go."""

    trajectory: JoinedTrajectory
    reference_start: np.ndarray
    fraction: float
    """``lambda``: 1 when the desired start itself is inside the certified set."""
    join_time: float
    initial_value: float
    """``V(e(0)) / c`` of the governed start (at most 1)."""


def govern(
    design: Design,
    trajectory: Trajectory,
    initial_state: np.ndarray,
    *,
    duration: float,
    cset: CertifiedSet | None = None,
    join_time: float | None = None,
    max_join_time: float = 240.0,
) -> GovernedStart:
    """Reference start inside the certified set and a joining path within the budget.

    ``join_time`` is found by doubling from 1 s until the joined path's feedforward
    (worst case over the set's heading and angular-speed spreads) leaves every wheel
    the headroom the certificate assumes; ``max_join_time`` bounds the search.
    """
    q0 = state_vector("initial_state", initial_state)
    cset = certified_set(design, trajectory, duration=duration) if cset is None else cset
    qd0 = trajectory.initial_reference_state()
    d = qd0 - q0
    d[4] = (d[4] + math.pi) % (2 * math.pi) - math.pi
    v = cset.value(d) if np.any(d) else 0.0
    lam = 1.0 if v <= 1.0 else 0.999 / math.sqrt(v)  # a hair inside: strict, not on the boundary
    qr0 = q0 + lam * d
    co = feedforward_model(design.params)  # the ring's coefficients or any base's BaseModel
    allowed = co.u_max - cset.headroom  # what the certificate leaves to the feedforward
    times = [join_time] if join_time is not None else [2.0**k for k in range(int(math.log2(max_join_time)) + 1)]
    for T in times:
        joined = JoinedTrajectory(trajectory, qr0, float(T))
        t = np.linspace(0.0, min(duration, T) if T else duration, 801)
        p, dp, ddp = joined.evaluate(t)
        peak, _ = feedforward_peaks(
            t,
            p,
            dp,
            ddp,
            co,
            heading_offsets=np.linspace(-cset.heading_spread, cset.heading_spread, 5),
            omega_offsets=(-cset.omega_spread, 0.0, cset.omega_spread),
        )
        if np.all(peak <= allowed):
            return GovernedStart(joined, qr0, lam, float(T), cset.value(qr0 - q0) if np.any(qr0 - q0) else 0.0)
    raise ConfigError(
        f"no joining time up to {max_join_time:g} s keeps the feedforward within the certified budget "
        f"({np.round(allowed, 2).tolist()} V): the desired path itself uses too much of the saturation"
    )
