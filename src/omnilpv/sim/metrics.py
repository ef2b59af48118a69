"""Metrics of a closed-loop run: tracking, reference fidelity, saturation, effort.
Two paths compute the same numbers: :func:`tracking_metrics` (plain NumPy, the
reference) and :func:`tracking_metrics_compiled` (one compiled pass over the run, no
temporaries: what :func:`omnilpv.simulate` uses after the compiled kernel). They agree
to rounding (the sums are taken in another order); the tests hold them to each other.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..robot.angles import wrap_angle

__all__ = ["wrap_angle", "tracking_metrics", "tracking_metrics_compiled"]

#: Scalar metrics of one run in the order the compiled pass writes them (NaN stands for None).
_SCALAR_METRICS = (
    "duration_s",
    "final_position_error_m",
    "final_heading_error_rad",
    "final_reference_tracking_error_m",
    "max_reference_deviation_m",
    "max_reference_heading_deviation_rad",
    "rms_position_error_m",
    "max_position_error_m",
    "rms_position_error_after_settle_window_m",
    "max_position_error_after_settle_window_m",
    "settle_window_s",
    "rms_heading_error_rad",
    "settling_time_s",
    "control_effort_V2s",
    "time_in_saturation_s",
    "last_saturation_time_s",
)
_MAY_BE_NONE = ("settling_time_s", "last_saturation_time_s")
_TWO_PI = 2.0 * math.pi


def tracking_metrics(
    t: np.ndarray,
    q: np.ndarray,
    qr: np.ndarray,
    desired: np.ndarray,
    u: np.ndarray,
    saturated: np.ndarray,
    *,
    settle_fraction: float = 0.02,
    settle_window_s: float = 5.0,
) -> dict[str, float | list[float] | None]:
    """Metrics of one run.

    Position and heading errors are the robot against the *desired* path
    (``desired[:, 0:3] = (x_d, y_d, theta_d)``); the reference deviation is the
    reference model against the desired path. ``u`` rows are the inputs held on
    ``[t_k, t_{k+1})``, so integrals use the sample period of each row.
    """
    dt = np.diff(t, append=t[-1])
    pos_err = np.hypot(desired[:, 0] - q[:, 0], desired[:, 1] - q[:, 2])
    head_err = np.abs(wrap_angle(desired[:, 2] - q[:, 4]))
    ref_dev = np.hypot(qr[:, 0] - desired[:, 0], qr[:, 2] - desired[:, 1])
    ref_head_dev = np.abs(wrap_angle(qr[:, 4] - desired[:, 2]))
    duration = float(t[-1] - t[0])
    after = t >= t[0] + min(settle_window_s, duration)
    threshold = settle_fraction * max(float(pos_err[0]), 1e-12)
    outside = np.flatnonzero(pos_err > threshold)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = None  # never settled within the run
    else:
        settling = float(t[outside[-1] + 1] - t[0])
    sat_idx = np.flatnonzero(saturated)
    rms = lambda x, w: float(np.sqrt(np.sum(w * x**2) / max(np.sum(w), 1e-300)))  # noqa: E731
    return {
        "duration_s": duration,
        "final_position_error_m": float(pos_err[-1]),
        "final_heading_error_rad": float(head_err[-1]),
        "final_reference_tracking_error_m": float(np.hypot(qr[-1, 0] - q[-1, 0], qr[-1, 2] - q[-1, 2])),
        "max_reference_deviation_m": float(np.max(ref_dev)),
        "max_reference_heading_deviation_rad": float(np.max(ref_head_dev)),
        "rms_position_error_m": rms(pos_err, dt),
        "max_position_error_m": float(np.max(pos_err)),
        "rms_position_error_after_settle_window_m": rms(pos_err[after], dt[after]),
        "max_position_error_after_settle_window_m": float(np.max(pos_err[after])),
        "settle_window_s": float(min(settle_window_s, duration)),
        "rms_heading_error_rad": rms(head_err, dt),
        "settling_time_s": settling,
        "control_effort_V2s": float(np.sum(dt[:, None] * u**2)),
        "time_in_saturation_s": float(np.sum(dt[sat_idx])),
        "last_saturation_time_s": float(t[sat_idx[-1]]) if sat_idx.size else None,
        "peak_voltage_V": np.max(np.abs(u), axis=0).tolist(),
    }


@njit(cache=True, error_model="numpy", inline="always")
def _wrap_abs(a):
    """``|wrap_angle(a)|``: ``a`` less the nearest multiple of ``2 pi`` (by floor: Python's float
    modulo costs numba an fmod and sign fix-ups; the two agree to rounding)."""
    return abs(a - _TWO_PI * math.floor((a + math.pi) / _TWO_PI))


@njit(cache=True, error_model="numpy", inline="always")
def _distance(dx, dy):
    return math.sqrt(dx * dx + dy * dy)  # errors of metres: no overflow for hypot to guard against


@njit(cache=True, error_model="numpy")
def _metrics_pass(t, q, qr, desired, u, saturated, settle_fraction, settle_window_s, out, peak):
    """:func:`tracking_metrics` in one pass; ``out`` in the order of ``_SCALAR_METRICS``."""
    n = t.shape[0]
    t0 = t[0]
    duration = t[n - 1] - t0
    window = min(settle_window_s, duration)
    start_after = t0 + window
    e0 = _distance(desired[0, 0] - q[0, 0], desired[0, 1] - q[0, 2])
    threshold = settle_fraction * max(e0, 1e-12)
    w_all = w_after = 0.0
    sum_pos2 = sum_head2 = sum_pos2_after = 0.0
    max_pos = max_pos_after = max_ref = max_ref_head = 0.0
    effort = sat_time = 0.0
    last_outside = -1
    last_sat = -1
    pos = head = 0.0
    n_wheels = peak.shape[0]
    for j in range(n_wheels):
        peak[j] = 0.0
    for k in range(n):
        dt = t[k + 1] - t[k] if k < n - 1 else 0.0
        pos = _distance(desired[k, 0] - q[k, 0], desired[k, 1] - q[k, 2])
        head = _wrap_abs(desired[k, 2] - q[k, 4])
        ref = _distance(qr[k, 0] - desired[k, 0], qr[k, 2] - desired[k, 1])
        ref_head = _wrap_abs(qr[k, 4] - desired[k, 2])
        w_all += dt
        sum_pos2 += dt * pos * pos
        sum_head2 += dt * head * head
        max_pos = max(max_pos, pos)
        max_ref = max(max_ref, ref)
        max_ref_head = max(max_ref_head, ref_head)
        if t[k] >= start_after:
            w_after += dt
            sum_pos2_after += dt * pos * pos
            max_pos_after = max(max_pos_after, pos)
        if pos > threshold:
            last_outside = k
        uu = 0.0
        for j in range(n_wheels):
            uu += u[k, j] * u[k, j]
            peak[j] = max(peak[j], abs(u[k, j]))
        effort += dt * uu
        if saturated[k]:
            sat_time += dt
            last_sat = k
    out[0] = duration
    out[1] = pos
    out[2] = head
    out[3] = _distance(qr[n - 1, 0] - q[n - 1, 0], qr[n - 1, 2] - q[n - 1, 2])
    out[4] = max_ref
    out[5] = max_ref_head
    out[6] = math.sqrt(sum_pos2 / max(w_all, 1e-300))
    out[7] = max_pos
    out[8] = math.sqrt(sum_pos2_after / max(w_after, 1e-300))
    out[9] = max_pos_after
    out[10] = window
    out[11] = math.sqrt(sum_head2 / max(w_all, 1e-300))
    if last_outside < 0:
        out[12] = 0.0
    elif last_outside == n - 1:
        out[12] = np.nan  # never settled within the run
    else:
        out[12] = t[last_outside + 1] - t0
    out[13] = effort
    out[14] = sat_time
    out[15] = t[last_sat] if last_sat >= 0 else np.nan


def tracking_metrics_compiled(
    t: np.ndarray,
    q: np.ndarray,
    qr: np.ndarray,
    desired: np.ndarray,
    u: np.ndarray,
    saturated: np.ndarray,
    *,
    settle_fraction: float = 0.02,
    settle_window_s: float = 5.0,
) -> dict[str, float | list[float] | None]:
    """:func:`tracking_metrics` in one compiled pass (same keys, same values to rounding).

    Takes the arrays as :func:`omnilpv.simulate` makes them: float64 and C-contiguous,
    ``saturated`` boolean.
    """
    out, peak = np.empty(len(_SCALAR_METRICS)), np.empty(u.shape[1])
    _metrics_pass(t, q, qr, desired, u, saturated, float(settle_fraction), float(settle_window_s), out, peak)
    metrics: dict[str, float | list[float] | None] = {}
    for name, value in zip(_SCALAR_METRICS, out.tolist(), strict=False):
        metrics[name] = None if name in _MAY_BE_NONE and math.isnan(value) else value
    metrics["peak_voltage_V"] = peak.tolist()
    return metrics
