"""Wheel faults: what a failing motor does to the plant (1)-(6); a fault changes one wheel's force to
``(l Kt / (r R)) (g u_j + s - m kappa w_j)`` (effectiveness, lost, stuck, reversed, attenuated), so the faulty plant is the
nominal one driven by effective voltages, which is how the kernels apply it (derivation:
docs/theory/fault-tolerance.md, "Wheel faults in the plant").
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..schema import FAULT_RAMP, FAULT_TIME, FAULT_VOLTAGE, Field, Table, reject_unknown
from .dynamics import dynamics
from .geometry import MAX_WHEELS
from .model import robot_derivative
from .params import RobotParams

__all__ = [
    "FAULT_KINDS",
    "WheelFault",
    "check_faults",
    "fault_levels",
    "wheel_terms",
    "back_emf_constant",
    "back_emf_constants",
    "drive_directions",
    "wheel_speeds",
    "effective_voltages",
    "faulty_robot_derivative",
    "kernel_faults",
    "KERNEL_FAULT_COLUMNS",
    "N_WHEELS",
    "faults_from_tables",
    "FAULT_TABLE",
]

N_WHEELS = 4
FAULT_KINDS = ("effectiveness", "lost", "stuck", "reversed", "attenuated")


def _wheel(what: str, wheel: Any) -> int:
    if isinstance(wheel, bool) or not isinstance(wheel, (int, np.integer)) or not 0 <= wheel < MAX_WHEELS:
        raise ConfigError(
            f"{what} must be an integer in 0..{MAX_WHEELS - 1} (0..3 on the paper's robot), got {wheel!r}"
        )
    return int(wheel)


#: A ``[[faults]]`` table of an experiment file: the fields of :class:`WheelFault`, declared once.
FAULT_TABLE = Table(
    {
        "wheel": Field(
            "custom", parse_with=_wheel, expects=f"an integer in 0..{MAX_WHEELS - 1}", doc="the faulty wheel"
        ),
        "kind": Field("choice", choices=FAULT_KINDS, default="lost"),
        "gamma": Field("number", minimum=-1.0, maximum=1.0, default=0.0, doc="torque effectiveness"),
        "voltage": FAULT_VOLTAGE,
        "time": FAULT_TIME,
        "ramp": FAULT_RAMP,
    }
)
_NAMES = {"gamma": "gamma (torque effectiveness)", "voltage": "voltage (stuck wheel)"}

#: Row layout of :func:`kernel_faults` (one row per wheel; ``onset = inf``: healthy).
KERNEL_FAULT_COLUMNS = ("onset_s", "ramp_s", "gain", "emf", "offset_V", "kappa", "d")


@dataclass(frozen=True)
class WheelFault:
    """One wheel's fault (see the module docstring for the physics).

    Parameters
    ----------
    wheel
        The wheel's index, in the order of the voltages (0..3 on the paper's robot; below the robot's number of
        wheels, which :func:`check_faults` checks).
    kind
        ``"effectiveness"`` (with ``gamma``: the motor's torque constant scaled, so its back-EMF
        braking scales with ``|gamma|`` too), ``"lost"`` (``gamma = 0``), ``"reversed"``
        (``gamma = -1``), ``"stuck"`` (with ``voltage``) or ``"attenuated"`` (with ``gamma``: the
        driver delivers ``gamma`` times the commanded voltage to an intact motor, whose back-EMF
        braking stays whole; ``g = gamma``, ``m = 1``).
    gamma
        Torque effectiveness in ``[-1, 1]`` of an ``"effectiveness"`` fault, or the voltage gain of an
        ``"attenuated"`` one.
    voltage
        Voltage [V] of a ``"stuck"`` wheel.
    time
        Onset [s], ``>= 0``.
    ramp
        Duration [s] of the linear transition from healthy to faulty; 0: abrupt.
    """

    wheel: int
    kind: str = FAULT_TABLE.fields["kind"].default
    gamma: float = FAULT_TABLE.fields["gamma"].default
    voltage: float = FAULT_TABLE.fields["voltage"].default
    time: float = FAULT_TABLE.fields["time"].default
    ramp: float = FAULT_TABLE.fields["ramp"].default

    def __post_init__(self) -> None:
        for name, f in FAULT_TABLE.fields.items():
            object.__setattr__(self, name, f.parse(f"fault {_NAMES.get(name, name)}", getattr(self, name)))
        if self.kind == "lost":
            object.__setattr__(self, "gamma", 0.0)
        elif self.kind == "reversed":
            object.__setattr__(self, "gamma", -1.0)

    @property
    def gain(self) -> float:
        """``g``: what the wheel makes of its commanded voltage."""
        return 0.0 if self.kind == "stuck" else self.gamma

    @property
    def emf(self) -> float:
        """``m``: the share of the back-EMF braking that remains."""
        return 1.0 if self.kind in ("stuck", "attenuated") else abs(self.gamma)

    @property
    def offset(self) -> float:
        """``s``: the voltage the wheel applies regardless of its command."""
        return self.voltage if self.kind == "stuck" else 0.0

    def level(self, t: float | np.ndarray) -> float | np.ndarray:
        """How far the fault has developed at ``t``: 0 (healthy) to 1 (fully faulty)."""
        t = np.asarray(t, dtype=float)
        if self.ramp > 0.0:
            out = np.clip((t - self.time) / self.ramp, 0.0, 1.0)
        else:
            out = (t >= self.time).astype(float)
        return out if out.ndim else float(out)

    def describe(self) -> str:
        """``"wheel 2 lost at 8 s"`` and the like."""
        what = {
            "lost": "lost",
            "reversed": "reversed polarity",
            "stuck": f"stuck at {self.voltage:g} V",
            "effectiveness": f"effectiveness {self.gamma:g}",
            "attenuated": f"driven at {self.gamma:g} of its voltage",
        }[self.kind]
        ramp = f", ramp {self.ramp:g} s" if self.ramp > 0 else ""
        return f"wheel {self.wheel} {what} at {self.time:g} s{ramp}"

    def to_dict(self) -> dict[str, float | int | str]:
        return {
            "wheel": self.wheel,
            "kind": self.kind,
            "gamma": self.gamma,
            "voltage": self.voltage,
            "time": self.time,
            "ramp": self.ramp,
        }


def check_faults(
    faults: Iterable[WheelFault] | None,
    *,
    duration: float | None = None,
    u_max: float | None = None,
    source: str = "faults",
    n_wheels: int | None = None,
) -> tuple[WheelFault, ...]:
    """Validate a set of faults: at most one per wheel, onset inside the run, stuck voltages within ``u_max``, and
    (with ``n_wheels``, the robot's) every wheel one the robot has."""
    if faults is None:
        return ()
    if isinstance(faults, WheelFault):
        faults = (faults,)
    out = tuple(faults)
    for k, f in enumerate(out):
        if not isinstance(f, WheelFault):
            raise ConfigError(f"{source}[{k}] must be a WheelFault, got {type(f).__name__}")
        if duration is not None and f.time >= duration:
            raise ConfigError(f"{source}[{k}].time = {f.time:g} s is outside the run [0, {duration:g}) s")
        if n_wheels is not None and f.wheel >= n_wheels:
            raise ConfigError(f"{source}[{k}].wheel = {f.wheel}: the robot has {n_wheels} wheels (0..{n_wheels - 1})")
        if u_max is not None and f.kind == "stuck" and abs(f.voltage) > u_max:
            raise ConfigError(f"{source}[{k}].voltage = {f.voltage:g} V is beyond the saturation +-{u_max:g} V")
    wheels = [f.wheel for f in out]
    if len(set(wheels)) != len(wheels):
        raise ConfigError(f"{source}: at most one fault per wheel, got wheels {wheels}")
    return out


def fault_levels(faults: Sequence[WheelFault], t: float, *, n_wheels: int = N_WHEELS) -> np.ndarray:
    """Level (0..1) of each wheel's fault at ``t``, shape ``(n_wheels,)``."""
    lev = np.zeros(n_wheels)
    for f in faults:
        lev[f.wheel] = f.level(t)
    return lev


def wheel_terms(
    faults: Sequence[WheelFault], t: float, *, n_wheels: int = N_WHEELS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(g, m, s)`` of every wheel at ``t``: healthy ``(1, 1, 0)`` blended linearly into the fault."""
    g, m, s = np.ones(n_wheels), np.ones(n_wheels), np.zeros(n_wheels)
    for f in faults:
        lev = float(f.level(t))
        g[f.wheel] = 1.0 + lev * (f.gain - 1.0)
        m[f.wheel] = 1.0 + lev * (f.emf - 1.0)
        s[f.wheel] = lev * f.offset
    return g, m, s


def back_emf_constant(params: RobotParams) -> float:
    """``kappa = Kt l / r``: volts of back-EMF per m/s of a wheel's rolling speed."""
    return params.Kt * params.l / params.r


def back_emf_constants(params: RobotParams) -> np.ndarray:
    """``kappa_j = Kt_j l_j / r_j`` of every wheel (its own motor where it has one), shape ``(N,)``."""
    layout = params.wheels
    return layout.per_wheel("Kt", params.Kt) * layout.per_wheel("l", params.l) / layout.per_wheel("r", params.r)


def drive_directions(theta: float) -> np.ndarray:
    """Unit drive directions ``e_j`` of the four wheels in the inertial frame, shape ``(4, 2)``.

    They are the columns of the first two rows of :func:`omnilpv.robot.model.input_matrix`
    divided by ``b``: wheel ``j`` at angle ``theta + (j + 1) pi / 2``.
    """
    angles = theta + (np.arange(N_WHEELS) + 1.0) * (math.pi / 2.0)
    return np.column_stack([np.cos(angles), np.sin(angles)])


def wheel_speeds(q: np.ndarray, params: RobotParams) -> np.ndarray:
    """Rolling speed of each wheel [m/s], shape ``(N,)``: ``w_j = e_j . v + d omega`` on the paper's ring, the rim
    speeds ``G^T nu`` of any other base (``nu`` the body twist)."""
    q = np.asarray(q, dtype=float)
    if params.is_paper_ring:
        return drive_directions(q[4]) @ np.array([q[1], q[3]]) + params.d * q[5]
    s, c = math.sin(q[4]), math.cos(q[4])
    nu = np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])
    return nu @ params.wheels.G


def effective_voltages(
    q: np.ndarray, u: np.ndarray, t: float, faults: Sequence[WheelFault], params: RobotParams
) -> np.ndarray:
    """Voltages that, on the *nominal* columns, give the faulty wheels' forces: ``g u + s + (1 - m) kappa w``."""
    g, m, s = wheel_terms(faults, t, n_wheels=params.n_wheels)
    return g * np.asarray(u, dtype=float) + s + (1.0 - m) * back_emf_constants(params) * wheel_speeds(q, params)


def faulty_robot_derivative(
    q: np.ndarray, u: np.ndarray, t: float, faults: Sequence[WheelFault], params: RobotParams
) -> np.ndarray:
    """Right-hand side of the faulty robot: (1)-(6) with the effective voltages (any other base: the model of its
    wheels, :func:`omnilpv.robot.dynamics`, with them)."""
    ue = effective_voltages(q, u, t, faults, params)
    if params.is_paper_ring and params.structure == "paper":
        return robot_derivative(q, ue, params.coefficients())
    return dynamics(params, q, ue)


def kernel_faults(faults: Sequence[WheelFault], params: RobotParams) -> np.ndarray:
    """The faults as the ``(N, 7)`` array of the compiled kernels (rows: wheels; :data:`KERNEL_FAULT_COLUMNS`; a base
    of its own has each wheel's ``kappa`` and no ``d``: its kernel takes the rim speeds from ``G``)."""
    out = np.zeros((params.n_wheels, len(KERNEL_FAULT_COLUMNS)))
    out[:, 0] = np.inf
    out[:, 2] = 1.0
    out[:, 3] = 1.0
    out[:, 5] = back_emf_constants(params)
    out[:, 6] = params.d if params.is_paper_ring else 0.0
    for f in faults:
        out[f.wheel, :5] = (f.time, f.ramp, f.gain, f.emf, f.offset)
    return out


def faults_from_tables(tables: Any, *, source: str = "[[faults]]") -> tuple[WheelFault, ...]:
    """Faults from ``[[faults]]`` tables of an experiment file (:data:`FAULT_TABLE`: :class:`WheelFault`'s fields).

    Errors name the table and the field: ``"exp.toml: [[faults]] 1: fault gamma ... got 1.5"``.
    """
    if isinstance(tables, Mapping):
        tables = [tables]
    if not isinstance(tables, list):
        raise ConfigError(f"{source}: faults must be [[faults]] tables, got {type(tables).__name__}")
    out = []
    for k, table in enumerate(tables):
        where = f"{source} {k}"
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: must be a table")
        reject_unknown(where, table, FAULT_TABLE.fields)
        if "wheel" not in table:
            raise ConfigError(f"{where}: wheel is required (0..3 on the paper's robot)")
        try:
            out.append(WheelFault(**dict(table)))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    return tuple(out)
