"""Tolerances for two computations of the same closed-loop run, derived from rounding, not guessed.

Two engines (compiled and NumPy, one run and a batch) evaluate the same recursion with the
operations in another order. Each step rounds every state once, by at most ``eps`` relative
to its size; a stable loop does not amplify an error from one step to the next, so after
``N`` steps the states differ by at most ``N eps max|q|`` (the worst case: the errors add up).
The voltages ``u = u^r + K (q^r - q)`` then differ by at most ``2 |K|_inf`` times that.
A metric's tolerance follows from its Lipschitz constant in the states:

- distances (final, maximum, RMS of position errors, reference deviation): a point off by
  ``dq`` in x and in y moves a distance by at most ``sqrt(2) dq``; both ends may move (the
  robot and the reference), so ``2 sqrt(2) dq``; a maximum and a weighted RMS are
  1-Lipschitz in the largest sample;
- headings: ``2 dq`` (wrapping is 1-Lipschitz away from its cut);
- the effort ``sum dt |u|^2``: ``T (2 u_max du + du^2)``;
- peak voltages: ``du``;
- times of a sample (settling, last saturation): the same sample, so within half a period;
  a time in saturation (a sum of periods over equal flags): ``N eps T``;
plus the metric's own sum taken in another order, ``N eps |value|``.

Against the metric's size this is what matters: the reference deviation of the paper's run
is ~1.6e-8 m, so an absolute 1e-6 would accept anything; these bounds are ~1e-11 m.
"""

from __future__ import annotations

import numpy as np

EPS = np.finfo(float).eps


def state_bound(q: np.ndarray, steps: int) -> float:
    """``N eps max|q|``: how far two roundings of an ``N``-step stable recursion can drift apart."""
    return steps * EPS * float(np.max(np.abs(q)))


def voltage_bound(design, dq: float) -> float:  # noqa: ANN001 - an omnilpv Design
    """``2 |K|_inf dq``: the feedback's change when the robot and the reference each move by ``dq``."""
    return 2.0 * float(np.max(np.abs(design.gains).sum(axis=-1))) * dq


def metric_tolerance(
    name: str, value: float, *, dq: float, du: float, duration: float, rate: float, u_max: float
) -> float:
    """Absolute tolerance on metric ``name`` (of size ``value``) when states agree to ``dq``, voltages to ``du``."""
    steps = duration * rate
    own = steps * EPS * abs(value)
    if name in ("settling_time_s", "last_saturation_time_s"):
        return 0.5 / rate
    if name in ("duration_s", "settle_window_s", "time_in_saturation_s"):
        return steps * EPS * duration
    if name == "control_effort_V2s":
        return duration * (2 * u_max * du + du**2) + own
    if name.startswith("peak_voltage"):
        return du + own
    if name.endswith("_rad"):
        return 2 * dq + own
    if name.endswith("_m"):
        return 2 * np.sqrt(2) * dq + own
    raise KeyError(f"no tolerance derived for metric {name!r}")
