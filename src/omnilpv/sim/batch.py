"""Many closed loops at once: ``simulate_batch`` runs N sampled-data loops in parallel over the cores.

Each run may have its own initial state and its own plant parameters; the design,
the trajectory, the rate and the duration are shared. Per-run metrics are
computed inside the compiled kernel, so memory stays ``O(N)`` unless decimated
trajectories are asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..control.design import Design
from ..errors import ConfigError
from ..robot.faults import WheelFault, check_faults, kernel_faults
from ..robot.params import RobotParams
from ..robot.trajectory import Circle, Trajectory
from .kernels import BATCH_METRICS, closed_loop_batch
from .simulate import MAX_SAMPLES, _check_positive, check_rate, kernel_array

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
        Per run, its wheel faults (:class:`omnilpv.robot.faults.WheelFault`: loss of
        effectiveness, lost, stuck, reversed; abrupt or ramped), or None; N entries. Not
        together with ``fault_wheel``.
    """
    if not isinstance(design, Design):
        raise ConfigError(f"design must be an omnilpv Design, got {type(design).__name__}")
    trajectory = Circle() if trajectory is None else trajectory
    duration = _check_positive("duration", duration, "s")
    rate = _check_positive("rate", rate, "Hz")
    check_rate(design, rate)
    sizes = {len(x) for x in (initial_states, params) if x is not None}
    if n_runs is not None:
        sizes.add(int(n_runs))
    if len(sizes) != 1:
        raise ConfigError(f"simulate_batch: initial_states, params and n_runs disagree on N (got sizes {sorted(sizes)}) "
                          "or none was given")
    n = sizes.pop()
    if n < 1:
        raise ConfigError(f"simulate_batch: need at least one run, got {n}")
    q0s = np.zeros((n, 6)) if initial_states is None else np.ascontiguousarray(initial_states, dtype=float)
    if q0s.shape != (n, 6) or not np.all(np.isfinite(q0s)):
        raise ConfigError(f"initial_states must be a finite array of shape (N, 6), got {q0s.shape}")
    plants = [design.params] * n if params is None else list(params)
    if not all(isinstance(p, RobotParams) for p in plants):
        raise ConfigError("params must be a sequence of RobotParams")
    n_samples = int(round(duration * rate))
    if n_samples < 1 or n_samples > MAX_SAMPLES:
        raise ConfigError(f"duration * rate must give between 1 and {MAX_SAMPLES} samples, got {n_samples}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 1000:
        raise ConfigError(f"substeps must be an integer in [1, 1000], got {substeps!r}")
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
    t = np.arange(n_samples + 1) * dt
    p_d, _, _ = trajectory.evaluate(t)
    _, dp_mid, ddp_mid = trajectory.evaluate(t + 0.5 * dt)
    desired = np.ascontiguousarray(np.vstack([dp_mid, ddp_mid]).T)
    desired_pos = np.ascontiguousarray(p_d.T)
    qr0 = trajectory.initial_reference_state()
    qr0s = np.ascontiguousarray(np.broadcast_to(qr0, (n, 6)))
    plant_coefs = np.array([p.coefficients().as_array() for p in plants])
    noise = np.zeros((n, 6)) if noise_std is None else np.ascontiguousarray(
        np.broadcast_to(np.asarray(noise_std, dtype=float), (n, 6)))
    if not np.all(np.isfinite(noise)) or np.any(noise < 0):
        raise ConfigError("noise_std must be finite standard deviations >= 0, shape (6,) or (N, 6)")
    seed_arr = np.arange(n, dtype=np.uint64) if seeds is None else np.asarray(seeds).astype(np.uint64)
    delays = np.zeros(n, dtype=np.int64) if delay_samples is None else np.asarray(delay_samples)
    if delays.shape != (n,) or not np.issubdtype(delays.dtype, np.integer) or np.any(delays < 0) or np.any(delays > 10_000):
        raise ConfigError("delay_samples must be N integers in [0, 10000]")
    wheel = np.full(n, -1, dtype=np.int64) if fault_wheel is None else np.asarray(fault_wheel, dtype=np.int64)
    f_time = np.full(n, np.inf) if fault_time is None else np.asarray(fault_time, dtype=float)
    f_gain = np.ones(n) if fault_gain is None else np.asarray(fault_gain, dtype=float)
    if (seed_arr.shape != (n,) or wheel.shape != (n,) or f_time.shape != (n,) or f_gain.shape != (n,)
            or np.any((wheel < -1) | (wheel > 3)) or np.any(np.isnan(f_time))
            or np.any(~np.isfinite(f_gain) | (f_gain < 0) | (f_gain > 1))):
        raise ConfigError("seeds, fault_wheel (-1..3), fault_time [s] and fault_gain (in [0, 1]) must have N entries")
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
    closed_loop_batch(kernel_array(design.coefficients.as_array()), kernel_array(plant_coefs),
                      kernel_array(design.box.lower), kernel_array(design.box.upper), float(design.partition.offset),
                      kernel_array(design.gains), float(dt), int(substeps), kernel_array(desired),
                      kernel_array(desired_pos), kernel_array(q0s), kernel_array(qr0s), kernel_array(noise),
                      np.array(seed_arr, dtype=np.uint64), np.array(delays, dtype=np.int64),
                      kernel_array(fault_rows), int(every),
                      out_metrics, out_q, out_qr, out_u)
    metrics = {name: out_metrics[:, i].copy() for i, name in enumerate(BATCH_METRICS)}
    return BatchResult(metrics, t[::every][:n_rec], out_q, out_qr, out_u)
