"""Config tables declared once: each field's type, range, unit and default, and the messages made from them.
A :class:`Field` declares one value (a number and its range, a count, a flag, a choice, a list of
numbers, a state, or a check of its own) and a :class:`Table` the fields of one table; parsing a
table refuses what is not a table, every unknown key (:func:`reject_unknown`, the one place that
check is written) and every value outside its declaration, ``None`` included (JSON and the Python
API can carry ``None`` where TOML cannot), with one line naming the field, the value and what is
allowed. This is a small module of our own, not pydantic or msgspec: neither is in the core
install, and both word their errors themselves ("Input should be greater than 0", "Expected
`float` >= 0.0 - at `$.duration`"), so keeping today's messages (field, value, allowed range, unit)
would need a hand-written validator per field, the library then adding nothing but a dependency;
msgspec also refuses NumPy scalars, which the API takes. The quantities that several tables and
the command line share (:data:`DURATION`, :data:`RATE`, :data:`INITIAL_STATE`, the fault fields)
are declared here, so that each has one range everywhere.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ConfigError
from .validate import count, number, state_vector

__all__ = [
    "Field",
    "Table",
    "reject_unknown",
    "DURATION",
    "RATE",
    "SUBSTEPS",
    "INITIAL_STATE",
    "STATE_LIMITS",
    "STATE_UNITS",
    "FAULT_VOLTAGE_LIMIT",
    "FAULT_VOLTAGE",
    "FAULT_TIME",
    "FAULT_RAMP",
    "PROBABILITY",
]

_KINDS = ("number", "count", "flag", "choice", "numbers", "table", "custom")


def reject_unknown(where: str, data: Mapping[str, Any], allowed: Any, *, noun: str = "key") -> None:
    """:class:`ConfigError` naming the keys of ``data`` outside ``allowed`` and listing the allowed ones."""
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise ConfigError(
            f"{where}: unknown {noun}(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(allowed))}"
        )


def _span(minimum: float | None, maximum: float | None, exclusive: bool) -> str:
    if minimum is not None and maximum is not None:
        return f"in {'(' if exclusive else '['}{minimum:g}, {maximum:g}]"
    if minimum is not None:
        return f"{'>' if exclusive else '>='} {minimum:g}"
    if maximum is not None:
        return f"<= {maximum:g}"
    return ""


@dataclass(frozen=True)
class Field:
    """One value of a table: what it is, what is allowed, its unit and default.

    ``kind`` is ``"number"`` (a finite number in ``[minimum, maximum]``, ``minimum`` excluded with
    ``exclusive``; ``integer`` asks for an integral one), ``"count"`` (an ``int`` in
    ``[minimum, maximum]``), ``"flag"`` (true or false), ``"choice"`` (one of ``choices``),
    ``"numbers"`` (a list of ``length`` numbers, one or more when ``length`` is None, each
    in the range, sorted to ``(low, high)`` with ``pair``), ``"table"`` (a table, its keys
    checked by ``table`` when given) or ``"custom"`` (``parse(what, value)`` checks it; ``expects``
    says what it takes). ``sign`` (``"> 0"`` or ``">= 0"``) is checked before the range, with its
    own message. ``nullable``: the Python constructor that the table fills may hold ``None``
    (meaning "not given"); a table itself never may.
    """

    kind: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive: bool = False
    unit: str = ""
    default: Any = None
    choices: tuple[Any, ...] = ()
    length: int | None = None
    integer: bool = False
    pair: bool = False
    sign: str | None = None
    note: str = ""
    table: Table | None = None
    parse_with: Callable[[str, Any], Any] | None = None
    expects: str = ""
    nullable: bool = False
    doc: str = ""

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"Field kind must be one of {_KINDS}, got {self.kind!r}")
        if self.kind == "custom" and self.parse_with is None:
            raise ValueError("a custom Field needs parse_with")

    @property
    def range(self) -> tuple[float | None, bool, float | None, str]:
        """``(minimum, minimum excluded, maximum, unit)`` of a number."""
        return self.minimum, self.exclusive, self.maximum, self.unit

    def many(self, *, length: int | None = None, pair: bool = False, default: Any = None, doc: str = "") -> Field:
        """A list of this number field's values: the same range and unit for each (``pair``: sorted ``(low, high)``)."""
        if self.kind != "number":
            raise ValueError("only a number field has a list form")
        return Field(
            "numbers",
            minimum=self.minimum,
            maximum=self.maximum,
            exclusive=self.exclusive,
            unit=self.unit,
            integer=self.integer,
            length=length,
            pair=pair,
            default=default,
            doc=doc or self.doc,
        )

    def describe(self) -> str:
        """What the field takes, in the words of its error message (``"a finite number in (0, 1e+06] s"``)."""
        unit = f" {self.unit}" if self.unit else ""
        if self.kind in ("number", "count"):
            span = _span(self.minimum, self.maximum, self.exclusive)
            what = "an integer" if self.kind == "count" else f"a finite {'integer' if self.integer else 'number'}"
            return f"{what}{' ' + span if span else ''}{unit}"
        if self.kind == "flag":
            return "true or false"
        if self.kind == "choice":
            return "one of " + ", ".join(map(repr, self.choices))
        if self.kind == "numbers":
            return f"a list of {self.length or 'one or more'} numbers"
        if self.kind == "table":
            return "a table"
        return self.expects or "valid"

    def parse(self, what: str, value: Any) -> Any:
        """``value`` checked (and normalised: floats, ints, tuples), or :class:`ConfigError` naming ``what``."""
        if self.kind == "number":
            if self.sign is not None:
                v = number(what, value, minimum=0.0, exclusive=self.sign == "> 0", integer=self.integer)
                if not (self.minimum is None or v >= self.minimum) or not (self.maximum is None or v <= self.maximum):
                    note = f" ({self.note})" if self.note else ""
                    raise ConfigError(f"{what} must be in [{self.minimum:g}, {self.maximum:g}]{note}, got {v!r}")
                return v
            return number(
                what,
                value,
                minimum=self.minimum,
                exclusive=self.exclusive,
                maximum=self.maximum,
                integer=self.integer,
                unit=self.unit,
            )
        if self.kind == "count":
            return count(
                what,
                value,
                minimum=int(self.minimum or 0),
                maximum=None if self.maximum is None else int(self.maximum),
                unit=self.unit,
            )
        if self.kind == "flag":
            if not isinstance(value, (bool, np.bool_)):
                raise ConfigError(f"{what} must be true or false, got {value!r}")
            return bool(value)
        if self.kind == "choice":
            if not any(value == c and type(value) is type(c) for c in self.choices):
                raise ConfigError(f"{what} must be {self.describe()}, got {value!r}")
            return value
        if self.kind == "numbers":
            if (
                not isinstance(value, (list, tuple))
                or not value
                or (self.length is not None and len(value) != self.length)
            ):
                raise ConfigError(f"{what} must be {self.describe()}, got {value!r}")
            item = Field(
                "number",
                minimum=self.minimum,
                maximum=self.maximum,
                exclusive=self.exclusive,
                integer=self.integer,
                unit=self.unit,
            )
            out = tuple(item.parse(f"{what}[{k}]", x) for k, x in enumerate(value))
            return (min(out), max(out)) if self.pair else out
        if self.kind == "table":
            if not isinstance(value, Mapping):
                raise ConfigError(f"{what} must be a table, got {value!r}")
            return dict(value) if self.table is None else self.table.parse(value, where=what)
        return self.parse_with(what, value)  # type: ignore[misc]


@dataclass(frozen=True)
class Table:
    """The fields of one table, by key; :meth:`parse` checks a table of a file (or of the API) against them."""

    fields: Mapping[str, Field] = field(default_factory=dict)

    def parse(self, data: Any, *, where: str, name_of: Callable[[str], str] | None = None) -> dict[str, Any]:
        """The keys of ``data`` checked and normalised (absent keys stay absent: :meth:`defaults` has them).

        ``where`` names the table in messages (``"exp.toml: [simulation]"``); a field is named
        ``"<where> <key>"``, or ``name_of(key)``. ``None`` is never a value of a table: it is refused
        by the field's own message (``"... duration must be a finite number in (0, 1e+06] s, got None"``).
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"{where} must be a table")
        reject_unknown(where, data, self.fields)
        name = name_of or (lambda key: f"{where} {key}")
        return {key: self.fields[key].parse(name(key), value) for key, value in data.items()}

    def check_values(self, values: Mapping[str, Any], name_of: Callable[[str], str]) -> dict[str, Any]:
        """The fields present in ``values`` checked (``None`` passes only a ``nullable`` field); ``name_of(key)`` names one."""
        return {
            key: value if value is None and self.fields[key].nullable else self.fields[key].parse(name_of(key), value)
            for key, value in values.items()
            if key in self.fields
        }

    def defaults(self) -> dict[str, Any]:
        return {key: f.default for key, f in self.fields.items()}

    def __iter__(self):
        return iter(self.fields)


# -- the quantities that several tables and the command line share ------------------------------------------

#: Run length [s]: far longer than any experiment, short enough that ``duration * rate`` stays countable.
DURATION = Field("number", minimum=0.0, exclusive=True, maximum=1e6, unit="s", default=20.0, doc="run length")
#: Controller rate [Hz].
RATE = Field("number", minimum=0.0, exclusive=True, maximum=1e6, unit="Hz", default=1000.0, doc="controller rate")
#: Integration substeps per controller sample.
SUBSTEPS = Field(
    "custom",
    default=1,
    expects="an integer in [1, 1000]",
    parse_with=lambda what, v: _substeps(what, v),
    doc="plant integration steps per controller sample",
)

#: Largest magnitudes of a state (x, vx, y, vy, theta, omega).
STATE_LIMITS = (1e6, 1e3, 1e6, 1e3, 1e6, 1e4)
STATE_UNITS = "(m, m/s, m, m/s, rad, rad/s)"


def _substeps(what: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 1000:
        raise ConfigError(f"{what} must be an integer in [1, 1000], got {v!r}")
    return int(v)


def _state(what: str, value: Any) -> tuple[float, ...]:
    q = state_vector(what, value)
    if np.any(np.abs(q) > STATE_LIMITS):
        limits = ", ".join(f"{v:g}" for v in STATE_LIMITS)
        raise ConfigError(f"{what} must be within +-({limits}) {STATE_UNITS}, got {value!r}")
    return tuple(float(v) for v in q)


#: A state ``(x, vx, y, vy, theta, omega)`` within :data:`STATE_LIMITS`.
INITIAL_STATE = Field(
    "custom",
    default=(0.0,) * 6,
    parse_with=_state,
    expects=f"6 finite numbers within +-{STATE_LIMITS} {STATE_UNITS}",
    doc="initial state of the robot",
)

#: Largest voltage a stuck wheel may be declared at, before the robot's own saturation is known: the
#: largest ``u_max`` a robot may have (``[robot] u_max``); with the robot, ``|voltage| <= u_max``.
FAULT_VOLTAGE_LIMIT = 1e4
FAULT_VOLTAGE = Field(
    "number", minimum=-FAULT_VOLTAGE_LIMIT, maximum=FAULT_VOLTAGE_LIMIT, unit="V", default=0.0, doc="stuck voltage"
)
#: Onset of a fault [s] (inside the run: at most the longest :data:`DURATION`).
FAULT_TIME = Field("number", minimum=0.0, maximum=DURATION.maximum, unit="s", default=0.0, doc="fault onset")
#: Ramp of a fault from healthy to faulty [s].
FAULT_RAMP = Field("number", minimum=0.0, maximum=DURATION.maximum, unit="s", default=0.0, doc="fault ramp")
#: A probability.
PROBABILITY = Field("number", minimum=0.0, maximum=1.0, default=0.0)
