"""Fewer points for display, the same picture: min-max decimation of long traces.
A 20 s run at 1 kHz has 20,001 samples per signal; a browser draws 2,000 as well and
the eye cannot tell them apart, provided the peaks survive. :func:`minmax_indices`
cuts the samples into equal buckets and keeps, in each, the sample of the smallest
and of the largest value of every signal given (plus the first and the last sample),
so a saturation at ``+-u_max``, an overshoot or a one-sample spike is drawn at its
true height; a plain stride would step over it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["minmax_indices", "uniform_indices", "MAX_POINTS"]

#: Points per drawn trace in a report (the issue's display budget).
MAX_POINTS = 2000


def minmax_indices(*signals: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Sorted sample indices keeping every signal's minimum and maximum in each bucket.

    Parameters
    ----------
    *signals : array_like, shape (n,)
        Signals sampled at the same instants; the indices serve all of them (for a
        path, pass ``x`` and ``y``).
    max_points : int
        At most this many indices are returned (``>= 2 + 2 * len(signals)``).

    Returns
    -------
    numpy.ndarray of int
        Increasing indices into the samples, the first and the last included; all
        of them when ``n <= max_points``. NaNs are ignored in the extremes.
    """
    if not signals:
        raise ValueError("minmax_indices needs at least one signal")
    arrays = [np.asarray(s, dtype=float).ravel() for s in signals]
    n = arrays[0].size
    if any(a.size != n for a in arrays):
        raise ValueError("minmax_indices: the signals must have the same length")
    if max_points < 2 + 2 * len(arrays):
        raise ValueError(f"max_points must be >= {2 + 2 * len(arrays)} for {len(arrays)} signal(s), got {max_points}")
    if n <= max_points:
        return np.arange(n)
    # the first and last sample are kept apart; each bucket gives up to 2 per signal
    buckets = (max_points - 2) // (2 * len(arrays))
    edges = np.linspace(1, n - 1, buckets + 1).astype(int)
    starts, stops = edges[:-1], edges[1:]
    keep = [np.array([0, n - 1])]
    width = int(np.max(stops - starts))
    # buckets as rows of a padded matrix: one argmin/argmax per row, no Python loop over buckets
    cols = starts[:, None] + np.arange(width)[None, :]
    valid = cols < stops[:, None]
    cols = np.where(valid, cols, stops[:, None] - 1)
    for a in arrays:
        block = a[cols]
        lo = np.where(valid & np.isfinite(block), block, np.inf)
        hi = np.where(valid & np.isfinite(block), block, -np.inf)
        keep.append(cols[np.arange(buckets), np.argmin(lo, axis=1)])
        keep.append(cols[np.arange(buckets), np.argmax(hi, axis=1)])
    return np.unique(np.concatenate(keep))


def uniform_indices(n: int, count: int) -> np.ndarray:
    """``count`` indices evenly spread over ``0 .. n - 1`` (both ends included): frames of an animation."""
    if n <= count:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, count)).astype(int))
