"""The timing and the power stage a microcontroller gives the controller: sample jitter, a computation delay,
PWM quantisation of the voltages and a battery that sags under the wheels' current (the model and its
derivation: docs/theory/timing.md). :class:`Timing` is one run's hardware; the compiled kernels read it as a row
of :data:`~omnilpv.sim.kernels.TIMING_COLUMNS`, and the plain NumPy functions here are what the tests hold the
kernels to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..robot.params import RobotParams
from ..robot.wheel_faults import back_emf_constant, back_emf_constants, wheel_speeds
from ..validate import count, number
from .kernels import JITTER_STREAM, TIMING_COLUMNS, splitmix64

__all__ = [
    "Timing",
    "IDEAL",
    "TIMING_LIMITS",
    "TIMING_FACTORS",
    "bus_voltage",
    "applied_voltages",
    "sample_offsets",
    "timing_rows",
]

#: Allowed range of each field of :class:`Timing` (inclusive).
TIMING_LIMITS: dict[str, tuple[float, float]] = {
    "jitter": (0.0, 0.45),
    "compute_delay": (0.0, 1.0),
    "pwm_bits": (0, 24),
    "battery_level": (0.1, 1.0),
    "battery_resistance": (0.0, 10.0),
}
#: A campaign's timing factors (its result columns, :func:`omnilpv.studies.campaign.draws.draw_run`) and
#: their labels.
TIMING_FACTORS = {
    "jitter": "sample jitter [fraction of the period]",
    "compute_delay": "computation delay [fraction of the period]",
    "pwm_bits": "PWM resolution [bits, 0 ideal]",
    "battery_level": "battery [fraction of u_max]",
    "battery_resistance_ohm": "battery resistance [Ohm]",
}
_UNITS = {
    "jitter": "of the period",
    "compute_delay": "of the period",
    "pwm_bits": "bits (0: ideal)",
    "battery_level": "of u_max",
    "battery_resistance": "Ohm",
}


@dataclass(frozen=True)
class Timing:
    """One run's controller hardware.

    Parameters
    ----------
    jitter
        Sample jitter: each sample instant after the first is off ``k dt`` by a uniform draw in
        ``[-jitter dt, jitter dt]`` (from the run's seed, a stream of its own); the controller's clock
        keeps saying ``k dt``.
    compute_delay
        Computation time as a fraction of the period: the voltages of sample ``k`` reach the wheels at
        ``t_k + compute_delay dt``; the previous ones hold until then. ``1`` is one sample of input delay.
    pwm_bits
        Resolution of the H-bridges' duty cycle: each applied voltage is rounded to a multiple of
        ``V / (2**bits - 1)`` (sign and magnitude); 0 for an ideal bridge.
    battery_level
        The battery's open-circuit voltage as a fraction of the robot's ``u_max``.
    battery_resistance
        Its internal resistance [Ohm]: the bus sags as ``V = V_oc - R_b I`` under the wheels' current.
    """

    jitter: float = 0.0
    compute_delay: float = 0.0
    pwm_bits: int = 0
    battery_level: float = 1.0
    battery_resistance: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = TIMING_LIMITS[f.name]
            what = f"timing {f.name} [{_UNITS[f.name]}]"
            value = getattr(self, f.name)
            if f.name == "pwm_bits":
                bits = count(what, value, minimum=int(lo), maximum=int(hi))
                if bits == 1:
                    raise ConfigError(f"{what} must be 0 (ideal) or in [2, {int(hi)}], got 1")
                object.__setattr__(self, f.name, bits)
            else:
                object.__setattr__(self, f.name, number(what, value, minimum=lo, maximum=hi))

    @classmethod
    def from_mapping(cls, table: Any, *, where: str = "[timing]") -> Timing:
        """A ``[timing]`` table; an unknown key is refused by name."""
        if not isinstance(table, dict):
            raise ConfigError(f"{where} must be a table, got {type(table).__name__}")
        unknown = sorted(set(table) - set(TIMING_LIMITS))
        if unknown:
            raise ConfigError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(TIMING_LIMITS)}")
        try:
            return cls(**table)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @property
    def ideal(self) -> bool:
        """The default hardware: samples on time, voltages at once and exact, a stiff battery at ``u_max``."""
        return self == IDEAL

    def row(self, plant: RobotParams) -> np.ndarray:
        """This hardware on ``plant`` as a row of :data:`~omnilpv.sim.kernels.TIMING_COLUMNS`."""
        levels = 0.0 if self.pwm_bits == 0 else float(2**self.pwm_bits - 1)
        values = {
            "jitter": self.jitter,
            "compute_delay": self.compute_delay,
            "pwm_levels": levels,
            "battery_voltage": self.battery_level * plant.u_max,
            "battery_resistance": self.battery_resistance,
            "emf_constant": back_emf_constant(plant),
            "wheel_distance": plant.d,
            "armature_resistance": plant.R,
            "active": 0.0 if self.ideal else 1.0,
        }
        return np.array([values[c] for c in TIMING_COLUMNS])

    def to_dict(self) -> dict[str, float | int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: The ideal hardware (every default).
IDEAL = Timing()


def timing_rows(timing: Any, plants: tuple[RobotParams, ...]) -> tuple[tuple[Timing, ...], np.ndarray]:
    """``timing`` (None, one :class:`Timing` for every run, or one per run) checked against the N ``plants``:
    the timings and their kernel rows ``(N, len(TIMING_COLUMNS))``."""
    n = len(plants)
    if timing is None:
        items: list[Any] = [IDEAL] * n
    elif isinstance(timing, Timing):
        items = [timing] * n
    elif isinstance(timing, (list, tuple)) and len(timing) == n:
        items = list(timing)
    else:
        raise ConfigError(f"timing must be an omnilpv.Timing or {n} of them (one per run), got {timing!r:.80}")
    for r, item in enumerate(items):
        if not isinstance(item, Timing):
            raise ConfigError(f"timing[{r}] must be an omnilpv.Timing, got {type(item).__name__}")
    rows = np.array([t.row(p) for t, p in zip(items, plants, strict=True)], dtype=float).reshape(n, -1)
    return tuple(items), np.ascontiguousarray(rows)


# -- the plain NumPy model (what the kernels are tested against) --------------------------------------------


def bus_voltage(timing: Timing, plant: RobotParams, q: np.ndarray, u: np.ndarray) -> float:
    """The battery's bus voltage while the bridges are asked for ``u`` at the state ``q``.

    Solved directly: for every set ``S`` of wheels driven at ``+-V`` (the rest at their command), the
    quadratic ``V (V_oc - V) = R_b P_S(V)`` (``P_S`` the wheels' electrical power, each wheel with its own back-EMF
    ``kappa_j w_j`` and armature resistance ``R_j``) is solved for its larger root, and the answer is the root whose
    set is the one it implies (``|u_j| >= V`` exactly for ``j`` in ``S``), found by trying every set.
    """
    v_oc = timing.battery_level * plant.u_max
    rb = timing.battery_resistance
    if rb == 0.0:
        return v_oc
    u = np.asarray(u, dtype=float)
    n = plant.n_wheels
    emf = back_emf_constants(plant) * wheel_speeds(q, plant)  # each wheel's kappa_j times its rolling speed
    res = plant.wheels.per_wheel("R", plant.R)  # and its armature resistance
    best = None
    for mask in range(2**n):
        sat = np.array([(mask >> j) & 1 for j in range(n)], dtype=bool)
        sign = np.sign(u)
        if plant.is_paper_ring:  # the arithmetic the ring's kernel does (one R)
            a = 1.0 + rb * float(np.count_nonzero(sat)) / plant.R
            b = v_oc + rb / plant.R * float(np.sum(sign[sat] * emf[sat]))
            c = rb / plant.R * float(np.sum(u[~sat] * (u[~sat] - emf[~sat])))
        else:
            a = 1.0 + rb * float(np.sum(1.0 / res[sat]))
            b = v_oc + rb * float(np.sum(sign[sat] * emf[sat] / res[sat]))
            c = rb * float(np.sum(u[~sat] * (u[~sat] - emf[~sat]) / res[~sat]))
        v = max(0.0, (b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a))
        if np.array_equal(np.abs(u) >= v * (1.0 - 1e-12), sat) or np.array_equal(np.abs(u) >= v, sat):
            best = v if best is None else max(best, v)
    if best is None:  # no consistent set (rounding at a boundary): the fixed point of the iteration
        raise ConfigError("bus_voltage: no consistent set of saturated wheels")
    return best


def applied_voltages(timing: Timing, plant: RobotParams, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """What the bridges apply for the commands ``u`` at ``q``: clipped to the bus, rounded to the PWM's steps."""
    v = bus_voltage(timing, plant, q, u)
    out = np.clip(np.asarray(u, dtype=float), -v, v)
    if timing.pwm_bits:
        step = v / (2**timing.pwm_bits - 1)
        out = np.sign(out) * np.floor(np.abs(out) / step + 0.5) * step if step > 0 else np.zeros_like(out)
    return out


def sample_offsets(timing: Timing, seed: int, n: int, dt: float) -> np.ndarray:
    """``eps_k`` (n,), the true sample instants ``k dt + eps_k`` (``eps_0 = 0``), from the run's jitter stream."""
    eps = np.zeros(n)
    if timing.jitter == 0.0:
        return eps
    state = np.uint64(seed) ^ np.uint64(JITTER_STREAM)
    for k in range(1, n):
        state, uniform = splitmix64(state)
        state = np.uint64(state)  # the dispatcher hands a Python int back: keep the stream unsigned
        eps[k] = timing.jitter * dt * (2.0 * uniform - 1.0)
    return eps
