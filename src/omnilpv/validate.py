"""Validation at the boundary: one way to check a number or a state, one form of message.

Every message names the field, the allowed range and the value received, so that the
CLI can print it as its one-line error.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = ["number", "state_vector"]


def number(what: str, value: Any, *, minimum: float | None = None, exclusive: bool = False,
           maximum: float | None = None, integer: bool = False, unit: str = "") -> float:
    """``value`` as a float, or :class:`ConfigError` naming ``what`` and the allowed range.

    ``minimum`` is excluded with ``exclusive``; ``maximum`` is included. Booleans are not numbers.
    """
    kind = "integer" if integer else "number"
    if minimum is not None and maximum is not None:
        span = f" in [{minimum:g}, {maximum:g}]"
    elif minimum is not None:
        span = f" {'>' if exclusive else '>='} {minimum:g}"
    elif maximum is not None:
        span = f" <= {maximum:g}"
    else:
        span = ""
    ok = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
          and (not integer or value == int(value))
          and (minimum is None or value > minimum or (not exclusive and value == minimum))
          and (maximum is None or value <= maximum))
    if not ok:
        raise ConfigError(f"{what} must be a finite {kind}{span}{' ' + unit if unit else ''}, got {value!r}")
    return float(value)


def state_vector(what: str, value: Any) -> np.ndarray:
    """Six finite numbers ``(x, vx, y, vy, theta, omega)`` as a float array (no strings, no booleans)."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray)) else []
    real = all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
               for v in items)
    arr = np.array(items, dtype=float) if real else np.empty(0)
    if len(items) != 6 or not real or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what} must be 6 finite numbers (x, vx, y, vy, theta, omega), got {value!r}")
    return arr
