"""What every closed-loop run is made of, checked once: the argument checks, the runs' inputs, the results.

:func:`prepare_runs` turns the keywords of :func:`omnilpv.simulate` and
:func:`omnilpv.simulate_batch` (one name per concept) into one :class:`Runs`, the packed
inputs every engine reads: the compiled batch kernel (:func:`run_model_batch`), the
fault-tolerant loop (a :class:`FaultTolerance` from the layer above) and the per-run loop.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit

from ..control.design import Design, is_paper_model
from ..errors import ConfigError
from ..io import atomic_write
from ..robot.errormodel import lpv_coordinates
from ..robot.model import wheel_matrices
from ..robot.params import RobotParams
from ..robot.trajectory import Circle, ConstantHeading, PlanarPath, RateHeading, Trajectory
from ..robot.wheel_faults import WheelFault, back_emf_constants, check_faults, kernel_faults
from ..validate import count, number, state_vector
from .base_kernels import BASE_PLANT_COLUMNS, BaseControl, base_run
from .kernels import (
    BATCH_METRICS,
    STATUS_OK,
    ControlArrays,
    RunArrays,
    RunRecords,
    batch_metric_names,
    batch_run,
    run_parallel,
)
from .timing import Timing, timing_rows

__all__ = [
    "Result",
    "BatchResult",
    "Runs",
    "FaultTolerance",
    "prepare_runs",
    "run_model_batch",
    "base_control_arrays",
    "base_plant_rows",
    "control_arrays",
    "run_arrays",
    "renamed_keywords",
    "CSV_COLUMNS",
    "MAX_SAMPLES",
    "MAX_RUNS",
    "MAX_DELAY",
    "float_rows",
    "integers",
    "stack_results",
    "check_design",
    "check_trajectory_argument",
    "check_substeps",
    "check_positive",
    "check_rate",
    "sample_count",
    "sample_trajectory",
    "circle_path",
    "desired_positions",
    "desired_rates",
    "kernel_array",
    "kernel_input",
]

CSV_COLUMNS = ("t,x,vx,y,vy,theta,omega,xr,vxr,yr,vyr,thetar,omegar,xd,yd,thetad,u0,u1,u2,u3,ur0,ur1,ur2,ur3").split(
    ","
)

#: Columns appended to ``trajectory.csv`` by a run with an estimator: the estimate the controller read.
ESTIMATE_COLUMNS = ("x_hat", "vx_hat", "y_hat", "vy_hat", "theta_hat", "omega_hat")

#: Longest run accepted in one call, in samples (keeps memory predictable: ~ 200 B per sample).
MAX_SAMPLES = 50_000_000

#: Most runs in one call (the per-run arrays and metrics stay well under a GiB).
MAX_RUNS = 1_000_000

#: Longest input delay accepted, in controller samples.
MAX_DELAY = 10_000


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
    metrics : dict of the run's metrics (:func:`omnilpv.sim.metrics.tracking_metrics`)
    rate : controller rate [Hz]
    engine : what ran the loop (``"compiled"``, ``"numpy"``, ``"c"``, ``"mujoco"`` ...)
    detection : the fault detector's findings (``ftc=`` runs; empty otherwise)
    q_hat : (N+1, 6) the state estimate the controller read (runs with ``sensors`` or ``estimator``; else None)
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
    detection: dict = field(default_factory=dict)
    q_hat: np.ndarray | None = None

    @property
    def status(self) -> int:
        """``STATUS_OK`` (0): a single run that diverges raises :class:`~omnilpv.errors.SimulationError`."""
        return STATUS_OK

    @property
    def errors(self) -> np.ndarray:
        """Tracking errors ``e = q_r - q`` (the paper's Fig. 4)."""
        return self.qr - self.q

    def table(self) -> np.ndarray:
        """The run as one array in the column order of :meth:`columns`."""
        parts = [self.t, self.q, self.qr, self.desired, self.u, self.ur]
        return np.column_stack(parts if self.q_hat is None else [*parts, self.q_hat])

    def columns(self) -> tuple[str, ...]:
        """:data:`CSV_COLUMNS` (``u0 ... u{N-1}``, ``ur0 ... ur{N-1}`` for a base of ``N`` wheels), then
        :data:`ESTIMATE_COLUMNS` for a run with an estimator (the true state keeps its ``x ... omega`` columns)."""
        n = int(self.u.shape[1]) if self.u.ndim == 2 else 4
        head = tuple(CSV_COLUMNS[:16]) + tuple(f"u{j}" for j in range(n)) + tuple(f"ur{j}" for j in range(n))
        return head + (ESTIMATE_COLUMNS if self.q_hat is not None else ())

    def to_csv(self, path: str | Path) -> Path:
        """Write ``trajectory.csv`` atomically (one row per controller sample)."""
        table, header = self.table(), ",".join(self.columns())
        return atomic_write(
            path, lambda p: np.savetxt(p, table, delimiter=",", header=header, comments="", fmt="%.12g")
        )


@dataclass(frozen=True, eq=False)
class BatchResult:
    """N closed-loop runs: the fields of :class:`Result` with a leading run axis.

    Attributes
    ----------
    t : (M,) recorded times [s] (every run's; empty when nothing was recorded)
    q, qr : (N, M, 6) robot and reference-model states at ``t``
    u, ur : (N, M, n_wheels) applied voltages and feedforward [V]
    desired : (M, 3) desired ``(x_d, y_d, theta_d)`` at ``t``
    saturated : (N, M) whether any wheel was clipped
    metrics : per-run metrics, ``metrics[name]`` of shape ``(N,)``, ``metrics["status"]`` among them
    rate : controller rate [Hz]
    engine : what ran the loops
    detection : per-run findings of the fault detector (``ftc=`` runs; empty otherwise)
    q_hat : (N, M, 6) the state estimates at ``t`` (runs with ``sensors`` or ``estimator``; else None)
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
    detection: dict = field(default_factory=dict)
    q_hat: np.ndarray | None = None

    @property
    def n_runs(self) -> int:
        return int(self.metrics["status"].shape[0])

    @property
    def status(self) -> np.ndarray:
        """Per run: 0 when it stayed finite, 1 when it diverged."""
        return self.metrics["status"].astype(int)

    @property
    def t_recorded(self) -> np.ndarray:
        """Deprecated name of :attr:`t`."""
        warnings.warn("BatchResult.t_recorded is deprecated; use BatchResult.t", DeprecationWarning, stacklevel=2)
        return self.t


@runtime_checkable
class FaultTolerance(Protocol):
    """A fault-tolerant control scheme (``simulate(..., ftc=...)``), such as :class:`omnilpv.fault.ftc.FTC`.

    The layer above implements it; this layer only calls it with the checked runs.
    """

    def run_batch(self, design: Design, runs: Runs) -> BatchResult:
        """Every run of ``runs`` under the scheme."""
        ...


def renamed_keywords(renames: Mapping[str, str], *, owner: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Accept the old keyword names of ``renames`` (old -> new) with a DeprecationWarning.

    The wrapper keeps the function's own signature (``inspect.signature`` shows the new names).
    """

    def wrap(func: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            for old, new in renames.items():
                if old in kwargs:
                    if new in kwargs:
                        raise ConfigError(f"{owner}: give {new}, not both {new} and its old name {old}")
                    warnings.warn(f"{owner}({old}=...) is deprecated; use {new}=", DeprecationWarning, stacklevel=2)
                    kwargs[new] = kwargs.pop(old)
            return func(*args, **kwargs)

        return wrapper

    return wrap


# -- argument checks ------------------------------------------------------------------------------


def check_positive(name: str, value: float, unit: str) -> float:
    """``value`` as a finite float > 0, or a ConfigError naming ``name``."""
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


def check_rate(design: Design, rate: float) -> None:
    """Refuse a controller rate below the design's bound :attr:`Design.min_rate_hz`."""
    if rate < design.min_rate_hz:
        raise ConfigError(
            f"rate {rate:g} Hz is too low for this design: its fastest frozen closed-loop pole has "
            f"|lambda| = {design.min_rate_hz:.4g} rad/s and the sampled loop needs rate >= |lambda| "
            f"(dt |lambda| <= 1), i.e. rate >= {math.ceil(design.min_rate_hz):g} Hz"
        )


def sample_trajectory(trajectory: Trajectory, n_samples: int, dt: float) -> tuple[np.ndarray, ...]:
    """The run's time grid and what the loop needs of the path, checked finite.

    Returns ``t`` (N+1,), the desired positions ``(x_d, y_d, theta_d)`` at ``t_k`` (N+1, 3)
    and the desired rates ``(dp, ddp)`` at the hold interval's mid-point ``t_k + dt/2``
    (N+1, 6), both C-contiguous float64 (the kernels' one array type).
    """
    t = np.arange(n_samples + 1) * dt
    return t, desired_positions(trajectory, t), desired_rates(trajectory, t, dt)


def circle_path(trajectory: Trajectory, t: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The Section 5 circle as the compiled single-run loop samples it itself: its ``path``
    (:data:`~omnilpv.sim.kernels.CIRCLE_PATH`) and the desired positions (N+1, 3) with the heading filled in, the
    loop to write ``x_d, y_d``; None for any other path (a subclass of :class:`Circle` included), or a circle
    with another heading (a subclass of those two included).

    The constants are NumPy's products in :meth:`Circle.planar`, so the loop's samples are the numbers of
    :func:`desired_positions` and :func:`desired_rates` wherever NumPy's sine is libm's.
    """
    if type(trajectory) is not Circle or type(trajectory.heading) not in (RateHeading, ConstantHeading):
        return None  # exact types: a subclass may evaluate otherwise
    theta, dtheta, _ = trajectory.heading.evaluate(t, t, t, t)  # neither heading reads the path
    rho, w = trajectory.radius, trajectory.angular_rate
    path = np.array([rho, w, float(dtheta[0]), 0.5 * dt, -rho * w, rho * w, -rho * w**2])
    desired = np.empty((t.size, 3))
    desired[:, 2] = theta
    return path, desired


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
    return out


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


def kernel_array(a: np.ndarray | Sequence[float] | Sequence[Sequence[float]]) -> np.ndarray:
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


def float_rows(
    name: str,
    value: Any,
    shape: tuple[int, ...],
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    broadcast: bool = False,
    allow_inf: bool = False,
) -> np.ndarray:
    """A float64 array of ``shape`` (``broadcast``: or of the shape of one row), checked element by element."""
    what = f"{name} must be {'finite ' if not allow_inf else ''}numbers"
    span = (
        f" in [{minimum:g}, {maximum:g}]"
        if minimum is not None and maximum is not None
        else f" >= {minimum:g}"
        if minimum is not None
        else ""
    )
    rows = f"shape {shape}" + (f" or {shape[1:]}" if broadcast else "")
    try:
        arr = np.asarray(value)
        if arr.dtype.kind not in "iuf":
            raise TypeError(arr.dtype)
        arr = np.array(np.broadcast_to(arr, shape) if broadcast and arr.shape == shape[1:] else arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{what}{span}, {rows}, got {value!r:.80}") from None
    ok = ~np.isnan(arr) if allow_inf else np.isfinite(arr)
    if minimum is not None:
        ok &= arr >= minimum
    if maximum is not None:
        ok &= arr <= maximum
    if arr.shape != shape or not np.all(ok):
        raise ConfigError(f"{what}{span}, {rows}, got {value!r:.80}")
    return arr


def integers(name: str, value: Any, n: int, lo: int, hi: int) -> np.ndarray:
    """One integer in ``[lo, hi]`` for every run (a single integer: the same for all; integer types only)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = [value] * n
    try:  # a list keeps its Python ints (NumPy would turn [2**64 - 1, 5] into float64)
        arr = np.array(value, dtype=object) if isinstance(value, (list, tuple)) else np.asarray(value)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if (
        arr.dtype == object
        and arr.shape == (n,)
        and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in arr)
    ):
        ok = all(lo <= int(v) <= hi for v in arr)  # Python ints beyond int64 (seeds up to 2**64 - 1)
        if ok:
            return np.array([int(v) for v in arr], dtype=np.uint64 if hi > 2**63 - 1 else np.int64)
    elif arr.dtype.kind in "iu" and arr.shape == (n,) and np.all(arr >= lo) and np.all(arr <= hi):
        return arr
    raise ConfigError(f"{name} must be an integer in [{lo}, {hi}] or {n} of them (one per run), got {value!r:.80}")


# -- the runs -------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Runs:
    """The checked inputs of N runs, as the engines read them (kernel-ready arrays).

    ``q0``, ``qr0``, ``noise_std`` (N, 6); ``seed`` (N,) uint64; ``delay`` (N,) int64 samples;
    ``plants`` the N robots driven (``plant_coefs`` (N, 9)); ``faults`` their checked wheel
    faults and ``fault_rows`` (N, 4, 7) the kernels' form; ``t`` (n+1,), ``desired_pos``
    (n+1, 3) and ``desired`` (n+1, 6) the shared time grid and path; every ``record_every``-th
    sample is recorded, ``n_rec`` of them (none when 0).
    """

    trajectory: Trajectory
    duration: float
    rate: float
    dt: float
    substeps: int
    t: np.ndarray
    desired_pos: np.ndarray
    desired: np.ndarray
    q0: np.ndarray
    qr0: np.ndarray
    plants: tuple[RobotParams, ...]
    plant_coefs: np.ndarray
    noise_std: np.ndarray
    seed: np.ndarray
    delay: np.ndarray
    faults: tuple[tuple[WheelFault, ...], ...]
    fault_rows: np.ndarray
    record_every: int
    n_rec: int
    timing: tuple[Timing, ...]
    timing_rows: np.ndarray

    @property
    def n_runs(self) -> int:
        return int(self.q0.shape[0])

    @property
    def t_recorded(self) -> np.ndarray:
        return self.t[:: self.record_every][: self.n_rec]

    @property
    def desired_recorded(self) -> np.ndarray:
        return self.desired_pos[:: self.record_every][: self.n_rec]


def _run_count(n_runs: Any, **given: Any) -> int:
    """N from whichever per-run arguments fix it; they must agree."""
    sizes = {}
    for name, value in given.items():
        if value is not None:
            try:
                sizes[name] = len(value)
            except TypeError:
                raise ConfigError(
                    f"{name} must be a sequence with one entry per run, got {type(value).__name__}"
                ) from None
    if n_runs is not None:
        sizes["n_runs"] = count("n_runs", n_runs, minimum=1, maximum=MAX_RUNS)
    if len(set(sizes.values())) != 1:
        raise ConfigError(
            f"simulate_batch: {', '.join(given)} and n_runs disagree on the number of runs N (got {sizes}) "
            "or none was given"
        )
    n = next(iter(sizes.values()))
    if not 1 <= n <= MAX_RUNS:
        raise ConfigError(f"simulate_batch: need at least one run and at most {MAX_RUNS}, got {n}")
    return n


def _is_single_state(value: Any) -> bool:
    return value is None or np.ndim(np.asarray(value, dtype=object)) <= 1


def prepare_runs(
    design: Design,
    trajectory: Any,
    *,
    n_runs: int | None,
    duration: float,
    rate: float,
    initial_state: Any,
    initial_reference: Any,
    plant: Any,
    substeps: int,
    faults: Any,
    noise_std: Any,
    seed: Any,
    delay: Any,
    record_rate: float | None,
    single: bool = False,
    timing: Any = None,
) -> Runs:
    """Check the keywords of :func:`omnilpv.simulate_batch` (or, ``single``, of one run) into :class:`Runs`.

    ``plant`` is a :class:`RobotParams` (every run), N of them, or None (the design's robot).
    ``record_rate=None`` records nothing unless ``single`` (then every sample).
    """
    trajectory = check_trajectory_argument(trajectory)
    duration = check_positive("duration", duration, "s")
    rate = check_positive("rate", rate, "Hz")
    check_rate(design, rate)
    substeps = check_substeps(substeps)
    n_samples = sample_count(duration, rate)
    if single:
        n = 1
        q0s = np.zeros((1, 6)) if initial_state is None else state_vector("initial_state", initial_state)[None, :]
        faults = [faults]
        plants = [design.params if plant is None else plant]
    else:
        per_run_plant = None if plant is None or isinstance(plant, RobotParams) else plant
        per_run_state = None if _is_single_state(initial_state) else initial_state
        per_run_timing = timing if isinstance(timing, (list, tuple)) else None
        n = _run_count(n_runs, initial_state=per_run_state, plant=per_run_plant, faults=faults, timing=per_run_timing)
        if initial_state is None:
            q0s = np.zeros((n, 6))
        elif per_run_state is None:
            q0s = np.tile(state_vector("initial_state", initial_state), (n, 1))
        else:
            q0s = float_rows("initial_state", initial_state, (n, 6))
        plants = [design.params if plant is None else plant] * n if per_run_plant is None else list(per_run_plant)
        faults = [None] * n if faults is None else list(faults)
    if not all(isinstance(p, RobotParams) for p in plants):
        raise ConfigError(
            "plant must be a RobotParams (or, for simulate_batch, one per run) or a Plant such as "
            f"omnilpv.plants.MujocoPlant, got {type(plants[0]).__name__}"
        )
    for p in plants:
        if p.n_wheels != design.params.n_wheels:
            raise ConfigError(f"plant has {p.n_wheels} wheels, the design's base {design.params.n_wheels}")
    if initial_reference is None:
        qr0s = np.tile(trajectory.initial_reference_state().astype(float), (n, 1))
    elif _is_single_state(initial_reference):
        qr0s = np.tile(state_vector("initial_reference", initial_reference), (n, 1))
    else:
        qr0s = float_rows("initial_reference", initial_reference, (n, 6))
    noise = (
        np.zeros((n, 6))
        if noise_std is None
        else float_rows("noise_std", noise_std, (n, 6), minimum=0.0, broadcast=True)
    )
    seeds: np.ndarray = integers("seed", 0 if seed is None else seed, n, 0, 2**64 - 1).astype(np.uint64)
    if not single and (seed is None or np.ndim(seed) == 0):
        seeds = seeds + np.arange(n, dtype=np.uint64)  # one stream per run: seed, seed + 1, ...
    delays = integers("delay", 0 if delay is None else delay, n, 0, min(MAX_DELAY, n_samples)).astype(np.int64)
    checked = tuple(
        check_faults(
            f,
            duration=duration,
            u_max=plants[r].u_max,
            source="faults" if single else f"faults[{r}]",
            n_wheels=plants[r].n_wheels,
        )
        for r, f in enumerate(faults)
    )
    rows = np.array([kernel_faults(fs, p) for fs, p in zip(checked, plants, strict=True)])
    if single:
        every, n_rec = 1, n_samples + 1
    elif record_rate is None:
        every, n_rec = 1, 0
    else:
        record_rate = check_positive("record_rate", record_rate, "Hz")
        every_f = rate / record_rate
        if not math.isclose(every_f, round(every_f)) or round(every_f) < 1:
            raise ConfigError(f"record_rate must divide the controller rate {rate:g} Hz, got {record_rate!r}")
        every = int(round(every_f))
        n_rec = n_samples // every + 1
    dt = 1.0 / rate
    timings, timing_table = timing_rows(timing, tuple(plants))
    t, desired_pos, desired = sample_trajectory(trajectory, n_samples, dt)
    return Runs(
        trajectory=trajectory,
        duration=duration,
        rate=rate,
        dt=dt,
        substeps=substeps,
        t=t,
        desired_pos=desired_pos,
        desired=desired,
        q0=kernel_array(q0s),
        qr0=kernel_array(qr0s),
        plants=tuple(plants),
        # the kernels' plant (the paper's ring); a base of its own runs the NumPy loop on robot.dynamics
        plant_coefs=kernel_array(
            np.array([p.coefficients().as_array() if is_paper_model(p) else np.zeros(9) for p in plants])
        ),
        noise_std=kernel_array(noise),
        seed=np.array(seeds, dtype=np.uint64),
        delay=np.array(delays, dtype=np.int64),
        faults=checked,
        fault_rows=kernel_array(rows),
        record_every=every,
        n_rec=n_rec,
        timing=timings,
        timing_rows=timing_table,
    )


def control_arrays(design: Design) -> ControlArrays:
    """The design's control law packed for the batch kernels (kernel-ready arrays)."""
    return ControlArrays(
        kernel_array(design.coefficients.as_array()),
        kernel_array(design.box.lower),
        kernel_array(design.box.upper),
        float(design.partition.offset),
        kernel_array(design.gains),
    )


def run_arrays(runs: Runs) -> RunArrays:
    """The runs' inputs packed for the batch kernels."""
    return RunArrays(
        runs.plant_coefs,
        float(runs.dt),
        int(runs.substeps),
        runs.desired,
        runs.desired_pos,
        runs.q0,
        runs.qr0,
        runs.noise_std,
        runs.seed,
        runs.delay,
        runs.fault_rows,
        int(runs.record_every),
        runs.timing_rows,
    )


def run_model_batch(design: Design, runs: Runs, *, metrics: bool = True) -> BatchResult:
    """Every run of ``runs`` on the model robot, in the compiled per-run loop (the ring's, or any base's) on
    numba's threads. ``metrics=False``: a base's loop computes the status alone (for a fully recorded run whose
    metrics are measured on its records afterwards, as :func:`omnilpv.simulate` does); the ring's kernel always has
    them."""
    if not is_paper_model(design.params):
        return _run_base_batch(design, runs, metrics=metrics)
    n, n_rec = runs.n_runs, runs.n_rec
    out_metrics = np.empty((n, len(BATCH_METRICS)))
    out_q, out_qr = np.empty((n, n_rec, 6)), np.empty((n, n_rec, 6))
    out_u, out_ur = np.empty((n, n_rec, 4)), np.empty((n, n_rec, 4))
    out_sat = np.empty((n, n_rec), dtype=np.bool_)
    run_parallel(
        batch_run,
        control_arrays(design),
        run_arrays(runs),
        RunRecords(out_metrics, out_q, out_qr, out_u, out_ur, out_sat),
    )
    table = {name: out_metrics[:, i].copy() for i, name in enumerate(BATCH_METRICS)}
    return BatchResult(
        runs.t_recorded, out_q, out_qr, out_u, out_ur, runs.desired_recorded, out_sat, table, runs.rate, "compiled"
    )


def base_control_arrays(design: Design) -> BaseControl:
    """A design for any base packed for :mod:`omnilpv.sim.base_kernels` (kernel-ready arrays)."""
    model = design.model
    head = np.concatenate([model.P.ravel(), model.K, [model.u_max, 1.0 if model.structure == "paper" else 0.0]])
    return BaseControl(
        kernel_array(head),
        kernel_array(model.Bb),
        kernel_array(np.linalg.pinv(model.Bb)),
        np.ascontiguousarray(lpv_coordinates(model), dtype=np.int64),
        kernel_array(design.box.lower),
        kernel_array(design.box.upper),
        float(design.partition.offset),
        kernel_array(design.gains.reshape(design.gains.shape[0], -1)),
    )


def base_plant_rows(plants: Sequence[RobotParams]) -> np.ndarray:
    """The robots driven, one row each (:data:`~omnilpv.sim.base_kernels.BASE_PLANT_COLUMNS`, then ``G diag(k_e) G^T``,
    ``G diag(k_u)`` and the rim-speed matrix ``G`` itself): the model :func:`omnilpv.robot.dynamics` integrates."""
    rows = []
    for p in plants:
        wrench, drag = wheel_matrices(p)
        head = [getattr(p, name) for name in BASE_PLANT_COLUMNS[:-1]] + [1.0 if p.structure == "paper" else 0.0]
        per_wheel = [back_emf_constants(p), p.wheels.per_wheel("R", p.R)]
        rows.append(np.concatenate([head, drag.ravel(), wrench.ravel(), p.wheels.G.ravel(), *per_wheel]))
    return kernel_array(np.array(rows))


def _run_base_batch(design: Design, runs: Runs, *, metrics: bool = True) -> BatchResult:
    """Every run on the model of its wheels, in the compiled loop of any base (its wheel faults and timing; every
    plant has the design's wheels, as :func:`prepare_runs` checked)."""
    n_wheels = design.params.n_wheels
    n, n_rec = runs.n_runs, runs.n_rec
    names = batch_metric_names(n_wheels) if metrics else ("status",)
    out_metrics = np.empty((n, len(names)))
    out_q, out_qr = np.empty((n, n_rec, 6)), np.empty((n, n_rec, 6))
    out_u, out_ur = np.empty((n, n_rec, n_wheels)), np.empty((n, n_rec, n_wheels))
    out_sat = np.empty((n, n_rec), dtype=np.bool_)
    args = (
        base_control_arrays(design),
        run_arrays(runs)._replace(plant_coefs=base_plant_rows(runs.plants)),
        RunRecords(out_metrics, out_q, out_qr, out_u, out_ur, out_sat),
    )
    run_parallel(base_run, *args)
    table = {name: out_metrics[:, i].copy() for i, name in enumerate(names)}
    return BatchResult(
        runs.t_recorded, out_q, out_qr, out_u, out_ur, runs.desired_recorded, out_sat, table, runs.rate, "compiled"
    )


def stack_results(results: Sequence[Result | None], runs: Runs, engine: str) -> BatchResult:
    """Single runs (``None``: one that diverged) as one :class:`BatchResult`, decimated as ``runs`` asks."""
    n, every, n_rec = len(results), runs.record_every, runs.n_rec
    q, qr = np.full((n, n_rec, 6), np.nan), np.full((n, n_rec, 6), np.nan)
    n_wheels = runs.plants[0].n_wheels
    u, ur = np.full((n, n_rec, n_wheels), np.nan), np.full((n, n_rec, n_wheels), np.nan)
    sat = np.zeros((n, n_rec), dtype=bool)
    estimated = any(r is not None and r.q_hat is not None for r in results)
    q_hat = np.full((n, n_rec, 6), np.nan) if estimated else None
    names = sorted({k for r in results if r is not None for k, v in r.metrics.items() if np.ndim(v) == 0})
    metrics = {k: np.full(n, np.nan) for k in names}
    metrics["status"] = np.ones(n)
    for i, res in enumerate(results):
        if res is None:
            continue
        metrics["status"][i] = 0.0
        for k in names:
            v = res.metrics.get(k)
            metrics[k][i] = np.nan if v is None else float(v)
        if n_rec:
            q[i], qr[i] = res.q[::every][:n_rec], res.qr[::every][:n_rec]
            u[i], ur[i] = res.u[::every][:n_rec], res.ur[::every][:n_rec]
            sat[i] = res.saturated[::every][:n_rec]
            if q_hat is not None and res.q_hat is not None:
                q_hat[i] = res.q_hat[::every][:n_rec]
    return BatchResult(
        runs.t_recorded, q, qr, u, ur, runs.desired_recorded, sat, metrics, runs.rate, engine, q_hat=q_hat
    )
