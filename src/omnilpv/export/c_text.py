"""The spelling of generated C shared by the controller's and the estimator's units: literals that read back
exactly, the float build's spelling, the symbol prefix, and the template files shipped as package data."""

from __future__ import annotations

import math
import re
from importlib import resources

import numpy as np

from ..errors import ConfigError

__all__ = [
    "FLOAT_SIGN_DEADBAND",
    "DEFAULT_PREFIX",
    "HEADING_WRAP_TURNS",
    "MIN_RATE",
    "MAX_RATE",
    "check_prefix",
    "rename_symbols",
    "c_literal",
    "c_array",
    "float_spelling",
    "template_text",
    "fill_template",
]

#: Dead band of the Coulomb sign in the float build. The double build uses the simulation's
#: 1e-12; a float velocity computed from terms of order one carries rounding of about
#: ``FLT_EPSILON`` = 1.2e-7, so the band is a few ulps of that: 1e-6 m/s (rad/s), still far
#: below any velocity a wheel encoder resolves.
FLOAT_SIGN_DEADBAND = 1e-6


#: The symbol prefix of a default export: ``omnilpv_step``, ``omnilpv_state``, ``OMNILPV_RATE_HZ``.
DEFAULT_PREFIX = "omnilpv"

_PREFIX = re.compile(r"[a-z][a-z0-9_]{0,30}")


#: The half-width [rad] of the interval the reference heading is kept in, by precision: float, pi (the
#: finest resolution, 2.4e-7 rad); double, 32 pi (16 turns each way, where one ulp is 1.4e-14 rad), so
#: that the first 16 turns are the simulation's sums bit for bit (the simulation does not wrap).
HEADING_WRAP_TURNS = {"float": 1, "double": 32}


#: Controller rates [Hz] an export accepts: from 1 Hz (slower than any design's bound) to 1 MHz (beyond any
#: robot's controller; 1 / rate and its powers up to the fourth in the RK4 step stay normal doubles and floats).
MIN_RATE, MAX_RATE = 1.0, 1e6


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a valid symbol prefix: a lower-case C identifier of 1 to 31 characters, not
    ending in ``_`` (the export adds it). Raises :class:`ConfigError` naming the field otherwise."""
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix) or prefix.endswith("_"):
        raise ConfigError(
            f"prefix must be a lower-case C identifier of 1 to 31 characters ([a-z][a-z0-9_]*, not ending in '_'), "
            f"got {prefix!r}"
        )
    return prefix


def rename_symbols(text: str, prefix: str, *, keep: str = r"controller(?:_cross)?\b") -> str:
    """``text`` with the symbols ``omnilpv_*`` and macros ``OMNILPV_*`` renamed to ``prefix``; the names that
    ``omnilpv_`` + the pattern ``keep`` matches (the file names: ``omnilpv_controller.h``,
    ``omnilpv_controller_cross.o``) stay."""
    if prefix == DEFAULT_PREFIX:
        return text
    text = re.sub(rf"\bomnilpv_(?!{keep})", prefix + "_", text)
    return re.sub(r"\bOMNILPV_", prefix.upper() + "_", text)


def c_literal(x: float, single: bool) -> str:
    """A C literal that the compiler reads back as exactly the stored value (the nearest float32 in float)."""
    x = float(x)
    if not math.isfinite(x):
        raise ConfigError(f"cannot export a non-finite number ({x!r}) into C")
    # the shortest decimal that reads back as the same float32 / float64, always with a point
    text = str(np.float32(x)) if single else repr(x)
    mantissa, e, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + e + exponent + ("f" if single else "")


def c_array(values: np.ndarray, single: bool, indent: str = "    ") -> str:
    """A nested C initialiser of ``values`` (any shape), each number a :func:`c_literal`."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        return "{" + ", ".join(c_literal(v, single) for v in values) + "}"
    inner = (",\n" + indent + " ").join(c_array(v, single, indent + " ") for v in values)
    return "{" + inner + "}"


def float_spelling(text: str) -> str:
    """Template code in double spelling turned into float's: every literal with ``f``, the float libm names."""
    text = re.sub(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?)(?![\w.])", r"\1f", text)
    return re.sub(r"\b(sin|cos|floor|fabs|fmod)\(", r"\1f(", text)


_PLACEHOLDER = re.compile(r"@([A-Z][A-Z0-9_]*)@")


def template_text(name: str) -> str:
    """The text of a template file shipped with the package (``omnilpv/export/templates``)."""
    return (resources.files(__package__) / "templates" / name).read_text(encoding="utf-8")


def fill_template(template: str, **values: str) -> str:
    """``template`` with every ``@NAME@`` replaced by ``values[NAME]``; each placeholder must be given, and
    each value used (a misspelt name fails here instead of leaving ``@NAME@`` in the C)."""
    used = set(_PLACEHOLDER.findall(template))
    if used != set(values):
        raise RuntimeError(f"template placeholders {sorted(used)} do not match the values {sorted(values)}")
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], template)
