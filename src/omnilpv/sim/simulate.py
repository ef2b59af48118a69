"""Sampled-data closed-loop simulation: the Section 5 experiment and any other run.

Each controller sample ``t_k = k / rate``:

1. read the robot state ``q_k``;
2. compute ``u^r_k`` from (23)-(26) with the desired rates at the mid-point
   ``t_k + dt/2`` of the hold interval (second-order accurate hold);
3. schedule the gain on ``(th1, th2, th3)`` and the heading's region and apply
   ``u_k = sat(u^r_k - K e_k)``;
4. advance the reference model one step on the held sample ``q_k`` (PAPER-NOTES §7:
   the Coulomb cancellation then holds exactly and the reference stays on the path);
5. integrate the robot with ``u_k`` held (RK4, ``substeps`` steps per sample).

Two engines run the same loop: ``"compiled"`` (numba, :mod:`omnilpv.kernels`) and
``"numpy"`` (the plain reference path, about 500 times slower).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numba import njit

from ..control.design import Design
from ..control.schedule import saturate
from ..errors import ConfigError, SimulationError
from ..io import atomic_write
from ..robot.model import robot_derivative
from ..robot.params import RobotParams
from ..robot.reference import feedforward, reference_derivative
from ..robot.trajectory import Circle, PlanarPath, Trajectory
from ..robot.wheel_faults import WheelFault, check_faults, faulty_robot_derivative, kernel_faults
from ..validate import count, number, state_vector
from .kernels import STATUS_OK, closed_loop
from .metrics import tracking_metrics, tracking_metrics_compiled

__all__ = ["Result", "simulate", "CSV_COLUMNS"]

CSV_COLUMNS = ("t,x,vx,y,vy,theta,omega,xr,vxr,yr,vyr,thetar,omegar,xd,yd,thetad,u0,u1,u2,u3,ur0,ur1,ur2,ur3").split(
    ","
)

#: Longest run accepted in one call, in samples (keeps memory predictable: ~ 200 B per sample).
MAX_SAMPLES = 50_000_000


@dataclass(frozen=True, eq=False)
class Result:
    """One closed-loop run. Row ``k`` holds the state at ``t[k]`` and the input on ``[t_k, t_k+1)``.

    Attributes
    ----------
    t : (N+1,) time [s]
    q, qr : (N+1, 6) robot and reference-model states
    u, ur : (N+1, 4) applied voltages and feedforward [V]
    desired : (N+1, 3) desired ``(x_d, y_d, theta_d)``
    saturated : (N+1,) whether any wheel was clipped at that sample
    metrics : dict of the run's metrics (:func:`omnilpv.analysis.tracking_metrics`)
    """

    t: np.ndarray
    q: np.ndarray
    qr: np.ndarray
    u: np.ndarray
    ur: np.ndarray
    desired: np.ndarray
    saturated: np.ndarray
    metrics: dict
    rate: float
    engine: str

    @property
    def errors(self) -> np.ndarray:
        """Tracking errors ``e = q_r - q`` (the paper's Fig. 4)."""
        return self.qr - self.q

    def table(self) -> np.ndarray:
        """The run as one array in the column order of :data:`CSV_COLUMNS`."""
        return np.column_stack([self.t, self.q, self.qr, self.desired, self.u, self.ur])

    def to_csv(self, path: str | Path) -> Path:
        """Write ``trajectory.csv`` atomically (one row per controller sample)."""
        table = self.table()
        return atomic_write(
            path, lambda p: np.savetxt(p, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.12g")
        )


def _check_positive(name: str, value: float, unit: str) -> float:
    return number(name, value, minimum=0.0, exclusive=True, unit=unit)


def check_design(design: Any) -> Design:
    if not isinstance(design, Design):
        raise ConfigError(
            f"design must be an omnilpv Design (from omnilpv.design() or Design.load(path)), "
            f"got {type(design).__name__} {design!r:.60}"
        )
    return design


def check_trajectory_argument(trajectory: Any) -> Trajectory:
    """The paper's circle for ``None``; a :class:`Trajectory` as it is; anything else a ConfigError."""
    if trajectory is None:
        return Circle()
    if not isinstance(trajectory, Trajectory):
        kinds = ", ".join(sorted(cls.__name__ for cls in _trajectory_classes()))
        raise ConfigError(
            f"trajectory must be an omnilpv Trajectory object ({kinds}; e.g. omnilpv.Circle()) or "
            f"None for the paper's circle, got {type(trajectory).__name__} {trajectory!r:.60}"
        )
    return trajectory


def _trajectory_classes() -> list[type]:
    found, todo = [], list(Trajectory.__subclasses__())
    while todo:
        cls = todo.pop()
        todo += cls.__subclasses__()
        if cls.__module__.startswith("omnilpv.") and not cls.__name__.startswith("_") and cls is not PlanarPath:
            found.append(cls)
    return found


def check_substeps(substeps: Any) -> int:
    return count("substeps", substeps, minimum=1, maximum=1000)


def sample_count(duration: float, rate: float) -> int:
    """Controller samples of a run, ``round(duration * rate)``, within ``[1, MAX_SAMPLES]``."""
    product = duration * rate  # both validated finite and > 0; the product may still overflow
    if not math.isfinite(product) or not 0.5 <= product <= MAX_SAMPLES:
        raise ConfigError(
            f"duration * rate must give between 1 and {MAX_SAMPLES} controller samples, got "
            f"{duration:g} s * {rate:g} Hz = {product:g}"
        )
    return int(round(product))


def sample_trajectory(trajectory: Trajectory, n_samples: int, dt: float) -> tuple[np.ndarray, ...]:
    """The run's time grid and what the loop needs of the path, checked finite.

    Returns ``t`` (N+1,), the desired positions ``(x_d, y_d, theta_d)`` at ``t_k`` (N+1, 3)
    and the desired rates ``(dp, ddp)`` at the hold interval's mid-point ``t_k + dt/2``
    (N+1, 6), both C-contiguous float64 (the kernels' one array type).
    """
    t = np.arange(n_samples + 1) * dt
    return t, desired_positions(trajectory, t), desired_rates(trajectory, t, dt)


def desired_positions(trajectory: Trajectory, t: np.ndarray) -> np.ndarray:
    """``(x_d, y_d, theta_d)`` at each ``t_k``, (N+1, 3), checked finite."""
    desired = np.empty((t.size, 3))
    _rows_of(_evaluated(trajectory, t)[0], desired, 0)
    _check_finite("position is", desired, t)
    return desired


def desired_rates(trajectory: Trajectory, t: np.ndarray, dt: float) -> np.ndarray:
    """``(dp, ddp)`` at the mid-points ``t_k + dt/2`` of the hold intervals, (N+1, 6), checked finite."""
    rates = np.empty((t.size, 6))
    t_mid = t + 0.5 * dt
    _, dp_mid, ddp_mid = _evaluated(trajectory, t_mid)
    _rows_of(dp_mid, rates, 0)
    _rows_of(ddp_mid, rates, 3)
    _check_finite("derivatives are", rates, t_mid)
    return rates


def _evaluated(trajectory: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``trajectory.evaluate(t)`` as three C-contiguous (3, N+1) float64 arrays, or a ConfigError."""
    try:
        out = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in trajectory.evaluate(t))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"trajectory: evaluate(t) must give three (3, N) arrays of numbers: {exc}") from None
    if len(out) != 3 or any(a.shape != (3, t.size) for a in out):
        raise ConfigError(
            f"trajectory: evaluate(t) must give three arrays of shape (3, {t.size}), got shapes "
            f"{[a.shape for a in out]}"
        )
    return out  # type: ignore[return-value]


def _check_finite(what: str, values: np.ndarray, times: np.ndarray) -> None:
    # one contiguous sum first (fast); only when it is not finite, the row-wise look (a huge
    # but finite path can overflow the sum: the look then finds nothing)
    if not math.isfinite(float(np.sum(values))):
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            raise ConfigError(
                f"trajectory: its {what} not finite at t = {times[np.argmax(bad)]:g} s (of the "
                "run's time grid); check the path's data"
            )


@njit(cache=True)
def _rows_of(a, out, column):  # pragma: no cover - compiled
    """``out[:, column:column + 3] = a.T`` in one pass (NumPy's strided copy is several times slower)."""
    for k in range(a.shape[1]):
        for i in range(3):
            out[k, column + i] = a[i, k]


def _state(name: str, value: np.ndarray | None, default: np.ndarray) -> np.ndarray:
    return default.astype(float) if value is None else state_vector(name, value)


def check_rate(design: Design, rate: float) -> None:
    """Refuse a controller rate below the design's bound :attr:`Design.min_rate_hz`."""
    if rate < design.min_rate_hz:
        raise ConfigError(
            f"rate {rate:g} Hz is too low for this design: its fastest frozen closed-loop pole has "
            f"|lambda| = {design.min_rate_hz:.4g} rad/s and the sampled loop needs rate >= |lambda| "
            f"(dt |lambda| <= 1), i.e. rate >= {math.ceil(design.min_rate_hz):g} Hz"
        )


#: Engines beyond ``"compiled"`` and ``"numpy"``, by name: ``run(design, plant, dt, substeps, desired_rates,
#: q0, qr0, *, desired, rate) -> (q, qr, u, ur, saturated)``. :mod:`omnilpv.export` registers ``"c"`` and
#: ``"c-float"`` (the generated C controller in the loop, with this plant) without this layer importing it.
ENGINES: dict[str, Callable[..., tuple[np.ndarray, ...]]] = {}


def register_engine(name: str, run: Callable[..., tuple[np.ndarray, ...]]) -> None:
    """Make ``simulate(..., engine=name)`` run the loop with ``run`` (see :data:`ENGINES`)."""
    ENGINES[name] = run


def simulate(
    design: Design,
    trajectory: Trajectory | None = None,
    *,
    duration: float = 20.0,
    rate: float = 1000.0,
    initial_state: np.ndarray | None = None,
    initial_reference: np.ndarray | None = None,
    plant: Any = None,
    substeps: int = 1,
    engine: Literal["compiled", "numpy"] = "compiled",
    faults: Sequence[WheelFault] | WheelFault | None = None,
) -> Result:
    """Run the sampled-data closed loop of Section 5.

    Parameters
    ----------
    design
        A certified :class:`~omnilpv.design.Design`.
    trajectory
        Desired path; the paper's ``Circle(radius=2, period=20)`` by default.
    duration, rate
        Length of the run [s] and controller rate [Hz] (1 kHz in the paper's setting).
    initial_state
        Robot state at ``t = 0``; zero (the paper) by default.
    initial_reference
        Reference-model state at ``t = 0``; the desired state at ``t = 0`` by default.
    plant
        Parameters of the robot actually driven, when it differs from the design model; or a plant
        object with a ``closed_loop`` method that runs the same sampled controller on itself, such
        as :class:`omnilpv.plants.MujocoPlant` (then ``substeps`` and ``engine`` keep their defaults;
        ``faults`` go to its ``closed_loop``).
    substeps
        RK4 steps of the plant per controller sample.
    engine
        ``"compiled"`` (default), ``"numpy"``, or a registered engine: ``"c"`` and ``"c-float"``
        run the generated C controller (:func:`omnilpv.export_c`, compiled with the system's C
        compiler) against this plant.
    faults
        Wheel faults of the plant (:class:`omnilpv.robot.wheel_faults.WheelFault`, at most one per
        wheel, onset inside the run); none by default.
    """
    design = check_design(design)
    trajectory = check_trajectory_argument(trajectory)
    duration = _check_positive("duration", duration, "s")
    rate = _check_positive("rate", rate, "Hz")
    substeps = check_substeps(substeps)
    n_samples = sample_count(duration, rate)
    check_rate(design, rate)
    if engine not in ("compiled", "numpy", *ENGINES):
        names = ", ".join(repr(e) for e in ("compiled", "numpy", *ENGINES))
        raise ConfigError(f"engine must be one of {names}, got {engine!r}")
    plant = design.params if plant is None else plant
    if not isinstance(plant, RobotParams):
        # A plant built above this layer (omnilpv.plants.MujocoPlant) runs the loop itself through
        # its ``closed_loop`` method: the sim layer takes the behaviour as an argument, never imports it.
        closed_loop = getattr(plant, "closed_loop", None)
        if not callable(closed_loop):
            raise ConfigError(
                f"plant must be a RobotParams or a plant with a closed_loop method (e.g. "
                f"omnilpv.plants.MujocoPlant), got {type(plant).__name__}"
            )
        unsupported = [
            name
            for name, value, default in (("substeps", substeps, 1), ("engine", engine, "compiled"))
            if value != default
        ]
        if unsupported:
            raise ConfigError(
                f"{', '.join(unsupported)} cannot be set for a {type(plant).__name__} plant: the "
                "physics engine steps the robot between samples itself"
            )
        # faults only when given: a plant object without faults support still runs healthy
        extra = {} if faults is None else {"faults": faults}
        return closed_loop(
            design,
            trajectory,
            duration=duration,
            rate=rate,
            initial_state=initial_state,
            initial_reference=initial_reference,
            **extra,
        )
    faults = check_faults(faults, duration=duration, u_max=plant.u_max)
    dt = 1.0 / rate
    q0 = _state("initial_state", initial_state, np.zeros(6))
    qr0 = _state("initial_reference", initial_reference, trajectory.initial_reference_state())
    t = np.arange(n_samples + 1) * dt
    rates = desired_rates(trajectory, t, dt)
    desired = desired_positions(trajectory, t)
    if engine == "compiled":
        q, qr, u, ur, sat = _run_compiled(design, plant, dt, substeps, rates, q0, qr0, faults)
        metrics = tracking_metrics_compiled(t, q, qr, desired, u, sat)
    elif engine == "numpy":
        q, qr, u, ur, sat = _run_numpy(design, plant, dt, substeps, rates, q0, qr0, faults)
        metrics = tracking_metrics(t, q, qr, desired, u, sat)
    else:
        if faults:
            raise ConfigError(
                f"engine {engine!r} drives a healthy plant; wheel faults need engine 'compiled' or 'numpy'"
            )
        q, qr, u, ur, sat = ENGINES[engine](design, plant, dt, substeps, rates, q0, qr0, desired=desired, rate=rate)
        metrics = tracking_metrics(t, q, qr, desired, u, sat)
    return Result(t, q, qr, u, ur, desired, sat, metrics, rate, engine)


def _run_compiled(
    design: Design,
    plant: RobotParams,
    dt: float,
    substeps: int,
    desired_rates: np.ndarray,
    q0: np.ndarray,
    qr0: np.ndarray,
    faults: Sequence[WheelFault] = (),
) -> tuple[np.ndarray, ...]:
    n = desired_rates.shape[0]
    out_q, out_qr = np.empty((n, 6)), np.empty((n, 6))
    out_u, out_ur = np.empty((n, 4)), np.empty((n, 4))
    out_sat = np.empty(n, dtype=np.bool_)
    status = closed_loop(
        kernel_array(design.coefficients.as_array()),
        kernel_array(plant.coefficients().as_array()),
        kernel_array(design.box.lower),
        kernel_array(design.box.upper),
        float(design.partition.offset),
        kernel_array(design.gains),
        float(dt),
        int(substeps),
        kernel_input(desired_rates),
        kernel_array(q0),
        kernel_array(qr0),
        out_q,
        out_qr,
        out_u,
        out_ur,
        out_sat,
        kernel_array(kernel_faults(faults, plant)),
    )
    if status != STATUS_OK:
        raise SimulationError(
            f"the closed loop diverged (non-finite state, kernel status {status}); "
            "lower the initial error, raise the rate, or check the plant parameters"
        )
    return out_q, out_qr, out_u, out_ur, out_sat


def kernel_array(a: np.ndarray | list[float]) -> np.ndarray:
    """A fresh, writable, C-contiguous float64 copy: one array type for every kernel call.

    numba compiles one specialisation per argument type, and a read-only or
    non-contiguous array is another type: normalising here keeps the compiled (and
    cached) kernels to one each, instead of a new compilation of tens of seconds.
    """
    return np.array(a, dtype=np.float64, order="C")


def kernel_input(a: np.ndarray) -> np.ndarray:
    """``a`` itself when it already has the kernels' one array type (C-contiguous, aligned, writable
    float64): the large per-sample inputs are then not copied again; otherwise :func:`kernel_array`."""
    if (
        isinstance(a, np.ndarray)
        and a.dtype == np.float64
        and a.flags.c_contiguous
        and a.flags.aligned
        and a.flags.writeable
    ):
        return a
    return kernel_array(a)


def _rk4(f, x: np.ndarray, h: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _run_numpy(
    design: Design,
    plant: RobotParams,
    dt: float,
    substeps: int,
    desired_rates: np.ndarray,
    q0: np.ndarray,
    qr0: np.ndarray,
    faults: Sequence[WheelFault] = (),
) -> tuple[np.ndarray, ...]:
    """The plain NumPy loop: matrix products where the kernel has explicit sums."""
    co, co_plant = design.coefficients, plant.coefficients()
    schedule = design.schedule
    n = desired_rates.shape[0]
    out_q, out_qr = np.empty((n, 6)), np.empty((n, 6))
    out_u, out_ur = np.empty((n, 4)), np.empty((n, 4))
    out_sat = np.empty(n, dtype=bool)
    q, qr = q0.copy(), qr0.copy()
    h = dt / substeps
    for k in range(n):
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qr))):
            raise SimulationError(f"the closed loop diverged at t = {k * dt:g} s (non-finite state)")
        ur = feedforward(q, desired_rates[k, :3], desired_rates[k, 3:], co)
        command = ur - schedule.gain(q, co) @ (qr - q)  # (28): du = K e, u = u^r - du
        u = saturate(command, co.u_max)
        out_q[k], out_qr[k], out_u[k], out_ur[k] = q, qr, u, ur
        out_sat[k] = bool(np.any(np.abs(command) > co.u_max))
        if k == n - 1:
            break
        held = q.copy()
        qr = _rk4(lambda x: reference_derivative(x, held, ur, co), qr, dt)
        for _ in range(substeps):
            if faults:  # the fault's level held at the sample time, as in the kernel
                q = _rk4(lambda x: faulty_robot_derivative(x, u, k * dt, faults, plant), q, h)
            else:
                q = _rk4(lambda x: robot_derivative(x, u, co_plant), q, h)
    return out_q, out_qr, out_u, out_ur, out_sat
