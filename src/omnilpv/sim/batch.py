"""Many closed loops at once: ``simulate_batch`` runs N sampled-data loops in parallel over the cores.

Each run may have its own initial state and its own plant parameters; the design,
the trajectory, the rate and the duration are shared. Per-run metrics are
computed inside the compiled kernel, so memory stays ``O(N)`` unless decimated
trajectories are asked for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.design import Design
from ..errors import ConfigError
from ..robot.params import RobotParams
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import WheelFault, check_faults, kernel_faults
from ..validate import count
from .kernels import BATCH_METRICS, _batch_run, closed_loop_batch, run_parallel
from .simulate import (
    _check_positive,
    check_design,
    check_rate,
    check_substeps,
    check_trajectory_argument,
    kernel_array,
    sample_count,
    sample_trajectory,
)

#: Most runs in one call (the per-run arrays and metrics stay well under a GiB).
MAX_RUNS = 1_000_000

__all__ = ["BatchResult", "simulate_batch"]


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Per-run metrics (``metrics[name]`` has shape ``(N,)``) and, if asked, decimated trajectories.

    ``t_recorded`` (M,), ``q``/``qr`` (N, M, 6), ``u`` (N, M, 4); empty when not recorded.
    ``status`` is 0 for a run that stayed finite, 1 for one that diverged.
    """

    metrics: dict[str, np.ndarray]
    t_recorded: np.ndarray
    q: np.ndarray
    qr: np.ndarray
    u: np.ndarray

    @property
    def n_runs(self) -> int:
        return int(self.metrics["status"].shape[0])

    @property
    def status(self) -> np.ndarray:
        return self.metrics["status"].astype(int)


def _run_count(initial_states: Any, params: Any, n_runs: Any) -> int:
    """N from whichever of ``initial_states``, ``params`` and ``n_runs`` are given; they must agree."""
    sizes = {}
    for name, value in (("initial_states", initial_states), ("params", params)):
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
            f"simulate_batch: initial_states, params and n_runs disagree on N (got {sizes}) or none was given"
        )
    n = next(iter(sizes.values()))
    if not 1 <= n <= MAX_RUNS:
        raise ConfigError(f"simulate_batch: need at least one run and at most {MAX_RUNS}, got {n}")
    return n


def _float_array(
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


def _integers(name: str, value: Any, n: int, lo: int, hi: int) -> np.ndarray:
    """N integers in ``[lo, hi]`` (integer dtypes only: ``0.5`` is not a wheel, ``-1`` not a seed)."""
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
    raise ConfigError(f"{name} must be {n} integers in [{lo}, {hi}] (one per run), got {value!r:.80}")


def simulate_batch(
    design: Design,
    trajectory: Trajectory | None = None,
    *,
    initial_states: np.ndarray | None = None,
    params: Sequence[RobotParams] | None = None,
    n_runs: int | None = None,
    duration: float = 20.0,
    rate: float = 1000.0,
    substeps: int = 1,
    record_rate: float | None = None,
    noise_std: np.ndarray | None = None,
    seeds: np.ndarray | None = None,
    delay_samples: np.ndarray | None = None,
    fault_wheel: np.ndarray | None = None,
    fault_time: np.ndarray | None = None,
    fault_gain: np.ndarray | None = None,
    faults: Sequence[Sequence[WheelFault] | WheelFault | None] | None = None,
) -> BatchResult:
    """Run N closed loops of :func:`omnilpv.simulate` in parallel and return per-run metrics.

    Parameters
    ----------
    initial_states
        ``(N, 6)`` robot states at ``t = 0``; zero when omitted.
    params
        N plant parameter sets (the robots actually driven); the design's robot when omitted.
    n_runs
        Number of runs when neither ``initial_states`` nor ``params`` fixes it.
    record_rate
        Keep the trajectories decimated to this rate [Hz] (must divide ``rate``); none by default.
    noise_std, seeds
        Measurement noise: standard deviations ``(6,)`` or ``(N, 6)`` of each measured state
        ``(x, vx, y, vy, theta, omega)`` [m, m/s, rad, rad/s], drawn from each run's own
        stream (``seeds``, default the run index): the same numbers on any number of threads.
    delay_samples
        Input delay of each run, in controller samples (integers >= 0).
    fault_wheel, fault_time, fault_gain
        Actuator faults: from ``fault_time`` [s] on, wheel ``fault_wheel`` (0..3, -1 for none)
        delivers ``fault_gain`` (in [0, 1]; 0: stuck at 0 V) of its voltage, its back-EMF braking kept.
    faults
        Per run, its wheel faults (:class:`omnilpv.robot.wheel_faults.WheelFault`: loss of
        effectiveness, lost, stuck, reversed; abrupt or ramped), or None; N entries. Not
        together with ``fault_wheel``.
    """
    design = check_design(design)
    trajectory = check_trajectory_argument(trajectory)
    duration = _check_positive("duration", duration, "s")
    rate = _check_positive("rate", rate, "Hz")
    check_rate(design, rate)
    substeps = check_substeps(substeps)
    n_samples = sample_count(duration, rate)
    n = _run_count(initial_states, params, n_runs)
    q0s = np.zeros((n, 6)) if initial_states is None else _float_array("initial_states", initial_states, (n, 6))
    plants = [design.params] * n if params is None else list(params)
    if not all(isinstance(p, RobotParams) for p in plants):
        raise ConfigError("params must be a sequence of RobotParams, one per run")
    if record_rate is None:
        every, n_rec = 1, 0
    else:
        record_rate = _check_positive("record_rate", record_rate, "Hz")
        every = rate / record_rate
        if not math.isclose(every, round(every)) or round(every) < 1:
            raise ConfigError(f"record_rate must divide the controller rate {rate:g} Hz, got {record_rate!r}")
        every = int(round(every))
        n_rec = n_samples // every + 1
    dt = 1.0 / rate
    t, desired_pos, desired = sample_trajectory(trajectory, n_samples, dt)
    qr0 = trajectory.initial_reference_state()
    qr0s = np.ascontiguousarray(np.broadcast_to(qr0, (n, 6)))
    plant_coefs = np.array([p.coefficients().as_array() for p in plants])
    noise = (
        np.zeros((n, 6))
        if noise_std is None
        else _float_array("noise_std", noise_std, (n, 6), minimum=0.0, broadcast=True)
    )
    seed_arr = (
        np.arange(n, dtype=np.uint64) if seeds is None else _integers("seeds", seeds, n, 0, 2**64 - 1).astype(np.uint64)
    )
    delays = (
        np.zeros(n, dtype=np.int64)
        if delay_samples is None
        else _integers("delay_samples", delay_samples, n, 0, 10_000)
    )
    wheel = np.full(n, -1, dtype=np.int64) if fault_wheel is None else _integers("fault_wheel", fault_wheel, n, -1, 3)
    f_time = (
        np.full(n, np.inf)
        if fault_time is None
        else _float_array("fault_time", fault_time, (n,), minimum=0.0, allow_inf=True)
    )
    f_gain = (
        np.ones(n) if fault_gain is None else _float_array("fault_gain", fault_gain, (n,), minimum=0.0, maximum=1.0)
    )
    fault_rows = np.array([kernel_faults((), p) for p in plants])
    if faults is not None:
        if fault_wheel is not None:
            raise ConfigError("simulate_batch: give faults or fault_wheel/fault_time/fault_gain, not both")
        if len(faults) != n:
            raise ConfigError(f"faults must have one entry per run (N = {n}), got {len(faults)}")
        for r, run_faults in enumerate(faults):
            checked = check_faults(run_faults, duration=duration, u_max=plants[r].u_max, source=f"faults[{r}]")
            fault_rows[r] = kernel_faults(checked, plants[r])
    else:
        for r in np.flatnonzero(wheel >= 0):  # the wheel multiplies its voltage by fault_gain, back-EMF kept
            fault_rows[r, wheel[r], :5] = (f_time[r], 0.0, f_gain[r], 1.0, 0.0)
    out_metrics = np.empty((n, len(BATCH_METRICS)))
    out_q, out_qr, out_u = np.empty((n, n_rec, 6)), np.empty((n, n_rec, 6)), np.empty((n, n_rec, 4))
    run_parallel(
        closed_loop_batch,
        _batch_run,  # the per-run loop compiled first (kernels.run_parallel)
        kernel_array(design.coefficients.as_array()),
        kernel_array(plant_coefs),
        kernel_array(design.box.lower),
        kernel_array(design.box.upper),
        float(design.partition.offset),
        kernel_array(design.gains),
        float(dt),
        int(substeps),
        kernel_array(desired),
        kernel_array(desired_pos),
        kernel_array(q0s),
        kernel_array(qr0s),
        kernel_array(noise),
        np.array(seed_arr, dtype=np.uint64),
        np.array(delays, dtype=np.int64),
        kernel_array(fault_rows),
        int(every),
        out_metrics,
        out_q,
        out_qr,
        out_u,
    )
    metrics = {name: out_metrics[:, i].copy() for i, name in enumerate(BATCH_METRICS)}
    return BatchResult(metrics, t[::every][:n_rec], out_q, out_qr, out_u)
