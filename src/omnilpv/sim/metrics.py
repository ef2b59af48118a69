"""Metrics of a closed-loop run: tracking, reference fidelity, saturation, effort."""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_angle", "tracking_metrics"]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles mapped to ``(-pi, pi]``."""
    return -((-np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi)


def tracking_metrics(t: np.ndarray, q: np.ndarray, qr: np.ndarray, desired: np.ndarray, u: np.ndarray,
                     saturated: np.ndarray, *, settle_fraction: float = 0.02,
                     settle_window_s: float = 5.0) -> dict[str, float | list[float] | None]:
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
