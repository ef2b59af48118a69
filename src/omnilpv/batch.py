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

from .design import Design
from .errors import ConfigError
from .kernels import BATCH_METRICS, closed_loop_batch
from .params import RobotParams
from .simulate import MAX_SAMPLES, _check_positive, check_rate
from .trajectory import Circle, Trajectory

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
    out_metrics = np.empty((n, len(BATCH_METRICS)))
    out_q, out_qr, out_u = np.empty((n, n_rec, 6)), np.empty((n, n_rec, 6)), np.empty((n, n_rec, 4))
    closed_loop_batch(np.array(design.coefficients.as_array()), plant_coefs, design.box.lower, design.box.upper,
                      design.partition.offset, np.ascontiguousarray(design.gains), dt, substeps, desired,
                      desired_pos, q0s, qr0s, every, out_metrics, out_q, out_qr, out_u)
    metrics = {name: out_metrics[:, i].copy() for i, name in enumerate(BATCH_METRICS)}
    return BatchResult(metrics, t[::every][:n_rec], out_q, out_qr, out_u)
