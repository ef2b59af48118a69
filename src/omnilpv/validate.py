"""Validation at the boundary: one way to check a number or a state, one form of message.
Every message names the field, the allowed range and the value received, so that the
CLI can print it as its one-line error.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = ["number", "count", "state_vector", "is_number"]


def is_number(value: Any) -> bool:
    """A Python or NumPy real number; booleans (Python or NumPy) are not numbers."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def number(
    what: str,
    value: Any,
    *,
    minimum: float | None = None,
    exclusive: bool = False,
    maximum: float | None = None,
    integer: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a float, or :class:`ConfigError` naming ``what`` and the allowed range.

    ``minimum`` is excluded with ``exclusive``; ``maximum`` is included. Booleans are not numbers;
    NumPy scalars (``np.int64``, ``np.float32``) are.
    """
    kind = "integer" if integer else "number"
    if minimum is not None and maximum is not None:
        span = f" in {'(' if exclusive else '['}{minimum:g}, {maximum:g}]"
    elif minimum is not None:
        span = f" {'>' if exclusive else '>='} {minimum:g}"
    elif maximum is not None:
        span = f" <= {maximum:g}"
    else:
        span = ""
    ok = (
        is_number(value)
        and math.isfinite(value)
        and (not integer or value == int(value))
        and (minimum is None or value > minimum or (not exclusive and value == minimum))
        and (maximum is None or value <= maximum)
    )
    if not ok:
        raise ConfigError(f"{what} must be a finite {kind}{span}{' ' + unit if unit else ''}, got {value!r}")
    return float(value)


def count(what: str, value: Any, *, minimum: int = 0, maximum: int | None = None, unit: str = "") -> int:
    """``value`` as an ``int`` (a Python or NumPy integer, or an integral float such as ``1000.0``),
    or :class:`ConfigError` naming ``what`` and the allowed range: ``n_runs=2.5`` or ``-1`` are refused."""
    ok = (
        is_number(value)
        and math.isfinite(value)
        and value == int(value)
        and value >= minimum
        and (maximum is None or value <= maximum)
    )
    if not ok:
        span = f"in [{minimum}, {maximum}]" if maximum is not None else f">= {minimum}"
        raise ConfigError(f"{what} must be an integer {span}{' ' + unit if unit else ''}, got {value!r}")
    return int(value)  # not int(float(value)): seeds up to 2**64 keep every digit


def state_vector(what: str, value: Any) -> np.ndarray:
    """Six finite numbers ``(x, vx, y, vy, theta, omega)`` as a float array (no strings, no booleans)."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else []
    real = all(is_number(v) for v in items)
    arr = np.array(items, dtype=float) if real else np.empty(0)
    if len(items) != 6 or not real or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what} must be 6 finite numbers (x, vx, y, vy, theta, omega), got {value!r}")
    return arr
