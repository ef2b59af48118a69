"""Desired trajectories: position, heading and their first two derivatives at any time.
The paper tracks the circle (14)-(16), whose derivatives are (17)-(22). Beyond it:
a lemniscate (figure-eight), a rounded rectangle, a C^2 spline through waypoints
with a time law, and samples from a CSV file (smoothed). The robot is holonomic,
so the heading is independent of the path: constant, its own profile, or tangent
to the path.
Every trajectory gives ``evaluate(t) -> (p, dp, ddp)`` with ``p = (x_d, y_d, theta_d)``,
arrays of shape ``(3,) + t.shape``; that is all the feedforward (23)-(26) needs.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..io import read_csv
from ..validate import number, state_vector

__all__ = [
    "Trajectory",
    "Circle",
    "Lemniscate",
    "RoundedRectangle",
    "WaypointSpline",
    "CsvTrajectory",
    "JoinedTrajectory",
    "Heading",
    "ConstantHeading",
    "RateHeading",
    "SineHeading",
    "TangentHeading",
    "SampledHeading",
    "pose_path",
    "parse_heading",
    "is_file_name",
]


# Magnitudes of a path: far beyond any robot's, small enough that sums and squares of them
# stay finite in float64 (a radius of 1e308 squared is inf, a period of 5e-324 makes 2 pi / T inf).
MAX_LENGTH = 1e6  # [m] a coordinate, a radius, a side
MAX_SPEED = 1e3  # [m/s]
MIN_PERIOD, MAX_TIME = 1e-3, 1e7  # [s]
MAX_ANGLE = 1e6  # [rad]
MAX_TURN_RATE = 1e4  # [rad/s]


def _finite_number(
    owner: str, name: str, value: Any, *, positive: bool = False, limit: float | None = None, unit: str = ""
) -> float:
    """A finite number; ``positive``: in ``(0, limit]``, otherwise in ``[-limit, limit]``."""
    if limit is None:
        return number(f"{owner}: {name}", value, minimum=0.0 if positive else None, exclusive=positive, unit=unit)
    if positive:
        return number(f"{owner}: {name}", value, minimum=0.0, exclusive=True, maximum=limit, unit=unit)
    return number(f"{owner}: {name}", value, minimum=-limit, maximum=limit, unit=unit)


def _period(owner: str, name: str, value: Any) -> float:
    return number(f"{owner}: {name}", value, minimum=MIN_PERIOD, maximum=MAX_TIME, unit="s")


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _point(owner: str, name: str, value: Any) -> tuple[float, float]:
    """Two finite numbers, e.g. a centre [m]."""
    pair = tuple(value) if isinstance(value, (list, tuple, np.ndarray)) else ()
    if len(pair) != 2:
        raise ConfigError(f"{owner}: {name} must be two numbers [m], got {_short(value)}")
    return (
        _finite_number(owner, name, pair[0], limit=MAX_LENGTH, unit="m"),
        _finite_number(owner, name, pair[1], limit=MAX_LENGTH, unit="m"),
    )


def _pairs(owner: str, name: str, value: Any) -> np.ndarray:
    """A list of ``[x, y]`` pairs of finite numbers within ``MAX_LENGTH`` [m], as a ``(k, 2)`` array."""
    rows = value.tolist() if isinstance(value, np.ndarray) else value
    if not isinstance(rows, (list, tuple)):
        raise ConfigError(f"{owner}: {name} must be a list of [x, y] pairs [m], got {_short(value)}")
    for k, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) != 2 or not all(_is_real(v) for v in row):
            raise ConfigError(f"{owner}: {name}[{k}] must be an [x, y] pair of numbers [m], got {_short(row)}")
        if not all(math.isfinite(v) and abs(v) <= MAX_LENGTH for v in row):
            raise ConfigError(
                f"{owner}: {name}[{k}] must be finite numbers in [-{MAX_LENGTH:g}, {MAX_LENGTH:g}] m, got {_short(row)}"
            )
    return np.array(rows, dtype=float).reshape(-1, 2)


def _times(owner: str, name: str, value: Any) -> np.ndarray:
    """A list of finite numbers within ``[-MAX_TIME, MAX_TIME]`` [s]."""
    items = value.tolist() if isinstance(value, np.ndarray) else value
    if not isinstance(items, (list, tuple)) or not all(_is_real(v) for v in items):
        raise ConfigError(f"{owner}: {name} must be a list of numbers [s], got {_short(value)}")
    for v in items:
        number(f"{owner}: {name}", v, minimum=-MAX_TIME, maximum=MAX_TIME, unit="s")
    return np.array(items, dtype=float)


def _boolean(owner: str, name: str, value: Any) -> bool:
    # not bool(value): "no" is a true string, and a TOML `closed = "no"` must not close the path
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{owner}: {name} must be true or false, got {_short(value)}")
    return bool(value)


def _numerical(owner: str, action: str, call: Any) -> Any:
    """Run a SciPy fit; its numerical failures become a :class:`ConfigError` naming the path."""
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise", under="ignore"):
            return call()
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise ConfigError(
            f"{owner}: {action} failed ({type(exc).__name__}: {' '.join(str(exc).split())}); "
            "check that the points are distinct, finite and of moderate size"
        ) from None


def is_file_name(value: Any) -> bool:
    """A non-empty ``str`` or path without NUL (which ``open`` refuses with a ValueError)."""
    return isinstance(value, (str, os.PathLike)) and bool(str(value)) and "\x00" not in str(value)


# -- headings ----------------------------------------------------------------------


class Heading:
    """How the desired heading follows the path. ``evaluate`` gets the planar derivatives ``(2, ...)`` each."""

    def evaluate(
        self, t: np.ndarray, d1: np.ndarray, d2: np.ndarray, d3: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def to_dict(self) -> Any:
        raise NotImplementedError


@dataclass(frozen=True)
class ConstantHeading(Heading):
    """``theta_d = value`` [rad]."""

    value: float = 0.0

    def __post_init__(self) -> None:
        _finite_number("heading", "value", self.value, limit=MAX_ANGLE, unit="rad")

    def evaluate(self, t, d1, d2, d3):
        z = np.zeros_like(t)
        return z + self.value, z, z

    def to_dict(self) -> Any:
        return self.value


@dataclass(frozen=True)
class RateHeading(Heading):
    """``theta_d = initial + rate * t`` (the paper's circle has ``rate = 2 pi / T``)."""

    initial: float = 0.0
    rate: float = 0.0

    def __post_init__(self) -> None:
        _finite_number("heading 'rate'", "initial", self.initial, limit=MAX_ANGLE, unit="rad")
        _finite_number("heading 'rate'", "rate", self.rate, limit=MAX_TURN_RATE, unit="rad/s")

    def evaluate(self, t, d1, d2, d3):
        z = np.zeros_like(t)
        return self.initial + self.rate * t, z + self.rate, z

    def to_dict(self) -> Any:
        return {"kind": "rate", "initial": self.initial, "rate": self.rate}


@dataclass(frozen=True)
class SineHeading(Heading):
    """``theta_d = mean + amplitude sin(2 pi t / period)``."""

    mean: float = 0.0
    amplitude: float = 0.5
    period: float = 10.0

    def __post_init__(self) -> None:
        _finite_number("heading 'sine'", "mean", self.mean, limit=MAX_ANGLE, unit="rad")
        _finite_number("heading 'sine'", "amplitude", self.amplitude, limit=MAX_ANGLE, unit="rad")
        _period("heading 'sine'", "period", self.period)

    def evaluate(self, t, d1, d2, d3):
        w = 2 * math.pi / self.period
        return (
            self.mean + self.amplitude * np.sin(w * t),
            self.amplitude * w * np.cos(w * t),
            -self.amplitude * w * w * np.sin(w * t),
        )

    def to_dict(self) -> Any:
        return {"kind": "sine", "mean": self.mean, "amplitude": self.amplitude, "period": self.period}


@dataclass(frozen=True)
class TangentHeading(Heading):
    """``theta_d = atan2(y', x') + offset``: the robot's front along the velocity.

    ``theta' = (x' y'' - y' x'') / v^2`` and its derivative need the path's third
    derivative; both are undefined where the speed ``v`` is zero.
    """

    offset: float = 0.0
    min_speed: float = 1e-6

    def __post_init__(self) -> None:
        _finite_number("heading 'tangent'", "offset", self.offset, limit=MAX_ANGLE, unit="rad")
        _finite_number("heading 'tangent'", "min_speed", self.min_speed, positive=True, limit=MAX_SPEED, unit="m/s")

    def evaluate(self, t, d1, d2, d3):
        vx, vy = d1
        ax, ay = d2
        jx, jy = d3
        v2 = vx * vx + vy * vy
        if np.any(np.sqrt(v2) < self.min_speed):
            where = np.atleast_1d(t)[np.flatnonzero(np.atleast_1d(np.sqrt(v2)) < self.min_speed)[0]]
            raise ConfigError(
                f"trajectory: a tangent heading needs a moving path, but the speed is zero at t = {where:g} s; "
                "use a constant heading or a path that never stops"
            )
        cross = vx * ay - vy * ax
        dot = vx * ax + vy * ay
        theta = np.unwrap(np.arctan2(vy, vx).ravel()).reshape(np.shape(vx)) + self.offset
        rate = cross / v2
        accel = ((vx * jy - vy * jx) * v2 - cross * 2.0 * dot) / (v2 * v2)
        return theta, rate, accel

    def to_dict(self) -> Any:
        return "tangent" if self.offset == 0.0 else {"kind": "tangent", "offset": self.offset}


@dataclass(frozen=True, eq=False)
class SampledHeading(Heading):
    """``theta_d`` through headings given at times: a C^2 cubic spline of the unwrapped angles, at rest at both
    ends and outside them (the heading of a ``nav_msgs/Path``'s poses)."""

    times: Any
    angles: Any
    _spline: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import CubicSpline

        owner = "heading 'samples'"
        times = _times(owner, "times", self.times)
        angles = _times(owner, "angles", self.angles)  # the same check: finite, within MAX_TIME (>> MAX_ANGLE)
        if np.any(np.abs(angles) > MAX_ANGLE):
            raise ConfigError(f"{owner}: angles must be within +-{MAX_ANGLE:g} rad")
        if times.shape != angles.shape or times.size < 2:
            raise ConfigError(f"{owner}: times and angles must be two lists of the same length >= 2")
        if np.any(np.diff(times) <= 0):
            raise ConfigError(f"{owner}: times must be strictly increasing")
        unwrapped = np.unwrap(angles)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "angles", angles)
        object.__setattr__(self, "_spline", CubicSpline(times, unwrapped, bc_type="clamped"))

    def evaluate(self, t, d1, d2, d3):
        tau, beyond = _clip_time(t, (float(self.times[0]), float(self.times[-1])))
        return (
            self._spline(tau),
            np.where(beyond, 0.0, self._spline(tau, 1)),
            np.where(beyond, 0.0, self._spline(tau, 2)),
        )

    def to_dict(self) -> Any:
        return {"kind": "samples", "times": self.times.tolist(), "angles": self.angles.tolist()}


def pose_path(times: Any, poses: Any) -> WaypointSpline:
    """The trajectory through timed poses ``(x, y, theta)`` (a ``nav_msgs/Path``): the positions by a clamped
    C^2 spline (:class:`WaypointSpline`, at rest at both ends), the heading by :class:`SampledHeading`."""
    arr = np.asarray(poses, dtype=float) if _is_real_array(poses) else np.empty((0, 0))
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
        raise ConfigError(f"a path must be at least 2 poses (x, y, theta), got {_short(poses)}")
    t = _times("path", "times", times)
    if t.shape[0] != arr.shape[0]:
        raise ConfigError(f"path: times must be {arr.shape[0]} numbers (one per pose), got {t.shape[0]}")
    return WaypointSpline(
        waypoints=arr[:, :2].tolist(),
        times=t.tolist(),
        boundary="clamped",
        heading=SampledHeading(t, arr[:, 2]),
    )


def _is_real_array(value: Any) -> bool:
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return False
    return arr.dtype.kind in "iuf"


def parse_heading(spec: Any, *, owner: str = "trajectory") -> Heading:
    """``"tangent"``, a number (constant, rad), or a table ``{kind = "rate"|"sine"|"tangent", ...}``."""
    if isinstance(spec, Heading):
        return spec
    if spec == "tangent":
        return TangentHeading()
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        return ConstantHeading(float(spec))
    if isinstance(spec, dict):
        kinds = {
            "rate": RateHeading,
            "sine": SineHeading,
            "tangent": TangentHeading,
            "constant": ConstantHeading,
            "samples": SampledHeading,
        }
        spec = dict(spec)
        kind = spec.pop("kind", None)
        if not isinstance(kind, str) or kind not in kinds:
            raise ConfigError(f"{owner}: heading.kind must be one of {sorted(kinds)}, got {kind!r}")
        cls = kinds[kind]
        allowed = set(cls.__dataclass_fields__)  # type: ignore[attr-defined]
        unknown = sorted(set(spec) - allowed)
        if unknown:
            raise ConfigError(
                f"{owner}: unknown heading key(s) {unknown} for kind {kind!r}; allowed: {sorted(allowed)}"
            )
        return cls(**spec)
    raise ConfigError(f"{owner}: heading must be 'tangent', a number [rad] or a table with a kind, got {spec!r}")


# -- trajectories ------------------------------------------------------------------


class Trajectory:
    """Base class: a desired path ``p(t) = (x_d, y_d, theta_d)`` with two derivatives.

    Subclasses implement :meth:`evaluate`; everything else is derived from it.
    """

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(p, dp, ddp)``, each of shape ``(3,) + t.shape``: value, rate, acceleration."""
        raise NotImplementedError

    def state(self, t: float | np.ndarray) -> np.ndarray:
        """Desired state in the layout of ``q``: ``(x, vx, y, vy, theta, omega)``."""
        p, dp, _ = self.evaluate(np.asarray(t, dtype=float))
        return np.stack([p[0], dp[0], p[1], dp[1], p[2], dp[2]])

    def initial_reference_state(self) -> np.ndarray:
        """The reference model's initial state: the desired state at ``t = 0`` (Section 5)."""
        return self.state(0.0)

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError


class PlanarPath(Trajectory):
    """A path given by ``(x, y)`` and three derivatives, with a :class:`Heading`."""

    heading: Heading

    def planar(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(xy, xy', xy'', xy''')``, each of shape ``(2,) + t.shape``."""
        raise NotImplementedError

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        xy, d1, d2, d3 = self.planar(t)
        th, dth, ddth = self.heading.evaluate(t, d1, d2, d3)
        return (np.stack([xy[0], xy[1], th]), np.stack([d1[0], d1[1], dth]), np.stack([d2[0], d2[1], ddth]))


@dataclass(frozen=True)
class Circle(PlanarPath):
    """The circle (14)-(16): ``x = rho cos(2 pi t / T)``, ``y = rho sin(.)``, ``theta = 2 pi t / T``.

    Parameters
    ----------
    radius : float
        ``rho`` [m], > 0.
    period : float
        ``T`` [s], time of one revolution, > 0. Use ``clockwise=True`` to go round the other way.
    clockwise : bool
        Reverse the direction of travel (and of the paper's rotation).
    heading_offset : float
        Constant added to the paper's heading, ``theta_d = 2 pi t / T + offset`` [rad]. The
        paper's 0 keeps the robot's front velocity at zero all the way round (its
        Coulomb sign flips constantly); any other value gives velocities whose signs
        never change.
    heading : Heading, str, number or None
        Replace the paper's heading (``None``) by another one, e.g. ``"tangent"`` or ``0.0``.
    """

    radius: float = 2.0
    period: float = 20.0
    clockwise: bool = False
    heading_offset: float = 0.0
    heading: Any = None

    def __post_init__(self) -> None:
        owner = "trajectory 'circle'"
        _finite_number(owner, "radius", self.radius, positive=True, limit=MAX_LENGTH, unit="m")
        _period(owner, "period", self.period)
        _finite_number(owner, "heading_offset", self.heading_offset, limit=MAX_ANGLE, unit="rad")
        object.__setattr__(self, "clockwise", _boolean(owner, "clockwise", self.clockwise))
        heading = (
            RateHeading(self.heading_offset, self.angular_rate)
            if self.heading is None
            else parse_heading(self.heading, owner=owner)
        )
        object.__setattr__(self, "heading", heading)

    @property
    def angular_rate(self) -> float:
        """``2 pi / T`` [rad/s], signed by the direction."""
        return (-1.0 if self.clockwise else 1.0) * 2.0 * math.pi / self.period

    def planar(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        w, rho = self.angular_rate, self.radius
        wt = w * t
        s, c = np.sin(wt), np.cos(wt)
        # written into one array: simulate() samples the path at every controller sample, and
        # a temporary per product and per stack cost more than the sines (same numbers)
        out = np.empty((4, 2) + np.shape(t))
        np.multiply(rho, c, out=out[0, 0, ...]), np.multiply(rho, s, out=out[0, 1, ...])  # (14), (15)
        np.multiply(-rho * w, s, out=out[1, 0, ...]), np.multiply(rho * w, c, out=out[1, 1, ...])  # (17), (18)
        np.multiply(-rho * w**2, c, out=out[2, 0, ...]), np.multiply(-rho * w**2, s, out=out[2, 1, ...])  # (20), (21)
        np.multiply(rho * w**3, s, out=out[3, 0, ...]), np.multiply(-rho * w**3, c, out=out[3, 1, ...])
        return out[0], out[1], out[2], out[3]

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "circle",
            "radius": self.radius,
            "period": self.period,
            "clockwise": self.clockwise,
            "heading": self.heading.to_dict(),
        }


@dataclass(frozen=True)
class Lemniscate(PlanarPath):
    """Figure-eight ``x = cx + a sin(w t)``, ``y = cy + (b / 2) sin(2 w t)``, ``w = 2 pi / period``."""

    a: float = 2.0
    b: float = 2.0
    period: float = 30.0
    center: tuple[float, float] = (0.0, 0.0)
    heading: Any = 0.0

    def __post_init__(self) -> None:
        owner = "trajectory 'lemniscate'"
        _finite_number(owner, "a", self.a, positive=True, limit=MAX_LENGTH, unit="m")
        _finite_number(owner, "b", self.b, positive=True, limit=MAX_LENGTH, unit="m")
        _period(owner, "period", self.period)
        object.__setattr__(self, "center", _point(owner, "center", self.center))
        object.__setattr__(self, "heading", parse_heading(self.heading, owner=owner))

    def planar(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        w, a, h = 2 * math.pi / self.period, self.a, self.b / 2.0
        s1, c1, s2, c2 = np.sin(w * t), np.cos(w * t), np.sin(2 * w * t), np.cos(2 * w * t)
        return (
            np.stack([self.center[0] + a * s1, self.center[1] + h * s2]),
            np.stack([a * w * c1, 2 * h * w * c2]),
            np.stack([-a * w**2 * s1, -4 * h * w**2 * s2]),
            np.stack([-a * w**3 * c1, -8 * h * w**3 * c2]),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "lemniscate",
            "a": self.a,
            "b": self.b,
            "period": self.period,
            "center": list(self.center),
            "heading": self.heading.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class WaypointSpline(PlanarPath):
    """A C^2 cubic spline through waypoints, with a time law.

    Parameters
    ----------
    waypoints : (k, 2) array
        Points ``(x, y)`` [m], consecutive ones distinct; at least 2 (3 when closed).
    times : (k,) array, optional
        Strictly increasing times of the waypoints [s]; by default from ``speed``
        and the chord lengths (``times[0] = 0``).
    speed : float
        Nominal speed [m/s] for the default time law.
    closed : bool
        Join the last waypoint to the first (periodic spline, periodic in time).
    boundary : "clamped" or "natural"
        Open paths only: start and stop at rest (default), or with zero curvature.
    heading
        ``"tangent"``, a number (constant [rad]) or a :class:`Heading`.

    Notes
    -----
    After the last time an open path rests at its last point.
    """

    waypoints: Any
    times: Any = None
    speed: float = 0.5
    closed: bool = False
    boundary: str = "clamped"
    heading: Any = 0.0
    _spline: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import CubicSpline

        owner = "trajectory 'waypoints'"
        pts = _pairs(owner, "waypoints", self.waypoints)
        closed = _boolean(owner, "closed", self.closed)
        object.__setattr__(self, "closed", closed)
        if pts.shape[0] < (3 if closed else 2):
            raise ConfigError(
                f"{owner}: waypoints must be a list of at least {3 if closed else 2} [x, y] pairs, got {pts.shape[0]}"
            )
        if not isinstance(self.boundary, str) or self.boundary not in ("clamped", "natural"):
            raise ConfigError(f"{owner}: boundary must be 'clamped' or 'natural', got {_short(self.boundary)}")
        if closed:
            pts = np.vstack([pts, pts[:1]]) if not np.allclose(pts[0], pts[-1]) else pts
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if np.any(chords <= 1e-9):
            k = int(np.flatnonzero(chords <= 1e-9)[0])
            raise ConfigError(
                f"{owner}: waypoints {k} and {k + 1} coincide; the path's derivatives "
                "would not exist there: remove the duplicate"
            )
        if self.times is None:
            speed = _finite_number(owner, "speed", self.speed, positive=True, limit=MAX_SPEED, unit="m/s")
            times = np.concatenate([[0.0], np.cumsum(chords) / speed])
        else:
            times = _times(owner, "times", self.times)
            if closed and times.shape[0] == pts.shape[0] - 1:
                raise ConfigError(f"{owner}: a closed path needs one more time than waypoints (the return)")
            if times.shape != (pts.shape[0],):
                raise ConfigError(
                    f"{owner}: times must be {pts.shape[0]} numbers (one per waypoint"
                    f"{', and the return' if closed else ''}), got {times.shape[0]}"
                )
            if np.any(np.diff(times) <= 0):
                raise ConfigError(f"{owner}: times must be strictly increasing")
        if times[-1] - times[0] > MAX_TIME:
            raise ConfigError(f"{owner}: the path lasts {times[-1] - times[0]:g} s, more than {MAX_TIME:g} s")
        bc = "periodic" if self.closed else self.boundary
        spline = _numerical(
            owner, "the spline through the waypoints", lambda: CubicSpline(times, pts, axis=0, bc_type=bc)
        )
        object.__setattr__(self, "waypoints", pts)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "_spline", spline)
        object.__setattr__(self, "heading", parse_heading(self.heading, owner=owner))

    @property
    def duration(self) -> float:
        """Time of the last waypoint (one lap for a closed path) [s]."""
        return float(self.times[-1] - self.times[0])

    def planar(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t0, t1 = self.times[0], self.times[-1]
        if self.closed:
            tau = t0 + np.mod(t - t0, t1 - t0)
            beyond = np.zeros(np.shape(t), dtype=bool)
        else:
            tau = np.clip(t, t0, t1)
            beyond = (t < t0) | (t > t1)
        out = [np.moveaxis(self._spline(tau, nu), -1, 0) for nu in range(4)]
        for k in (1, 2, 3):  # at rest outside the time range of an open path
            out[k] = np.where(beyond, 0.0, out[k])
        return out[0], out[1], out[2], out[3]

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "waypoints",
            "waypoints": self.waypoints.tolist(),
            "times": self.times.tolist(),
            "closed": self.closed,
            "boundary": self.boundary,
            "heading": self.heading.to_dict(),
        }


# A corner that turns by pi/2 over the length L with curvature kappa(s) = (pi/L) sin^2(pi s/L):
# curvature and its derivative vanish at both ends, so straights and corners join with a
# continuous acceleration and jerk (the feedforward, and a tangent heading's angular
# acceleration, stay continuous; a circular arc would make them jump).
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(6)
_CORNER_GRID = 1024


def _unit_corner_angle(u: np.ndarray) -> np.ndarray:
    return np.pi * u / 2.0 - np.sin(2.0 * np.pi * u) / 4.0


def _gauss_integral(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``int_a^b (cos phi(u), sin phi(u)) du`` by 6-point Gauss-Legendre, shape ``(2,) + a.shape``."""
    half, mid = (b - a) / 2.0, (b + a) / 2.0
    nodes = mid[..., None] + half[..., None] * _GAUSS_X
    phi = _unit_corner_angle(nodes)
    return np.stack([np.sum(np.cos(phi) * _GAUSS_W, -1) * half, np.sum(np.sin(phi) * _GAUSS_W, -1) * half])


_CORNER_KNOTS = np.linspace(0.0, 1.0, _CORNER_GRID + 1)
_CORNER_TABLE = np.concatenate(
    [np.zeros((2, 1)), np.cumsum(_gauss_integral(_CORNER_KNOTS[:-1], _CORNER_KNOTS[1:]), axis=1)], axis=1
)
#: Displacement of the unit corner along each axis (by symmetry the same on both).
_CORNER_EXTENT = float(_CORNER_TABLE[0, -1])


def _unit_corner_position(u: np.ndarray) -> np.ndarray:
    j = np.clip((u * _CORNER_GRID).astype(int), 0, _CORNER_GRID - 1)
    return _CORNER_TABLE[:, j] + _gauss_integral(_CORNER_KNOTS[j], u)


@dataclass(frozen=True, eq=False)
class RoundedRectangle(PlanarPath):
    """A rectangle with rounded corners, driven counter-clockwise at constant ``speed``.

    It starts at the middle of the bottom edge heading +x. Each corner turns by pi/2
    with a curvature that rises and falls smoothly (``kappa ~ sin^2``) and spans
    ``corner_radius`` along both sides, so the path is C^3: its acceleration and jerk,
    hence the feedforward, are continuous (at the cost of a corner slightly tighter in
    the middle than a circular arc: peak curvature 1.84 / corner_radius).
    """

    width: float = 3.0
    height: float = 2.0
    corner_radius: float = 0.5
    speed: float = 0.4
    center: tuple[float, float] = (0.0, 0.0)
    heading: Any = 0.0

    def __post_init__(self) -> None:
        owner = "trajectory 'rectangle'"
        for name in ("width", "height", "corner_radius"):
            _finite_number(owner, name, getattr(self, name), positive=True, limit=MAX_LENGTH, unit="m")
        _finite_number(owner, "speed", self.speed, positive=True, limit=MAX_SPEED, unit="m/s")
        if 2 * self.corner_radius > min(self.width, self.height):
            raise ConfigError(
                f"{owner}: corner_radius must be at most half the shorter side "
                f"({min(self.width, self.height) / 2:g} m), got {self.corner_radius!r}"
            )
        object.__setattr__(self, "center", _point(owner, "center", self.center))
        object.__setattr__(self, "heading", parse_heading(self.heading, owner=owner))

    @property
    def corner_length(self) -> float:
        return self.corner_radius / _CORNER_EXTENT

    @property
    def perimeter(self) -> float:
        return (
            2 * (self.width - 2 * self.corner_radius)
            + 2 * (self.height - 2 * self.corner_radius)
            + 4 * self.corner_length
        )

    @property
    def duration(self) -> float:
        """Time of one lap [s]."""
        return self.perimeter / self.speed

    def planar(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        w, h, r, v, L = self.width, self.height, self.corner_radius, self.speed, self.corner_length
        s = np.mod(v * np.asarray(t, dtype=float), self.perimeter)
        # segments: (length, is corner, start point, direction index k: heading k pi/2)
        straights = [w / 2 - r, h - 2 * r, w - 2 * r, h - 2 * r, w / 2 - r]
        start = np.array([0.0, -h / 2])
        segments = []
        for k in range(5):
            direction = (
                np.array([math.cos(k * math.pi / 2), math.sin(k * math.pi / 2)]) if k < 4 else np.array([1.0, 0.0])
            )
            segments.append((straights[k], False, start.copy(), k % 4))
            start = start + straights[k] * direction
            if k < 4:
                segments.append((L, True, start.copy(), k))
                normal = np.array([-direction[1], direction[0]])
                start = start + r * direction + r * normal
        xy, d1, d2, d3 = (np.zeros((2,) + s.shape) for _ in range(4))
        s0 = 0.0
        for length, corner, origin, k in segments:
            mask = (s >= s0) & (s < s0 + length) if length > 0 else np.zeros(s.shape, dtype=bool)
            if np.any(mask):
                local = s[mask] - s0
                ck, sk = math.cos(k * math.pi / 2), math.sin(k * math.pi / 2)
                rot = np.array([[ck, -sk], [sk, ck]])
                if corner:
                    u = local / L
                    phi = k * math.pi / 2 + _unit_corner_angle(u)
                    kappa = math.pi / L * np.sin(math.pi * u) ** 2
                    dkappa = (math.pi / L) ** 2 * np.sin(2 * math.pi * u)
                    tangent, normal = np.stack([np.cos(phi), np.sin(phi)]), np.stack([-np.sin(phi), np.cos(phi)])
                    xy[:, mask] = origin[:, None] + L * (rot @ _unit_corner_position(u))
                    d1[:, mask] = v * tangent
                    d2[:, mask] = v**2 * kappa * normal
                    d3[:, mask] = v**3 * (dkappa * normal - kappa**2 * tangent)
                else:
                    tangent = rot @ np.array([1.0, 0.0])
                    xy[:, mask] = origin[:, None] + tangent[:, None] * local
                    d1[:, mask] = v * tangent[:, None]
            s0 += length
        xy += np.array(self.center).reshape((2,) + (1,) * s.ndim)
        return xy, d1, d2, d3

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "rectangle",
            "width": self.width,
            "height": self.height,
            "corner_radius": self.corner_radius,
            "speed": self.speed,
            "center": list(self.center),
            "heading": self.heading.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class CsvTrajectory(PlanarPath):
    """Samples ``t, x, y[, theta]`` from a CSV file, smoothed by cubic smoothing splines (C^2).

    Parameters
    ----------
    path : str or Path
        CSV file with a header naming at least ``t``, ``x``, ``y`` (``theta`` optional).
    smoothing : float or None
        Smoothing weight ``lam`` of :func:`scipy.interpolate.make_smoothing_spline`; ``None``
        chooses it by generalised cross-validation.
    heading
        Used when the file has no ``theta`` column: ``"tangent"``, a number or a :class:`Heading`.

    Notes
    -----
    Before the first sample and after the last the path rests at its end points.
    """

    path: Any
    smoothing: float | None = None
    heading: Any = 0.0
    _splines: Any = field(default=None, repr=False, compare=False)
    _range: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import make_smoothing_spline

        owner = "trajectory 'csv'"
        if not is_file_name(self.path):
            raise ConfigError(f"{owner}: path must be a file name (str or path, no NUL), got {_short(self.path)}")
        path = Path(self.path)
        rows = read_csv(path, "trajectory CSV")
        if not rows:
            raise ConfigError(f"trajectory CSV {str(path)!r} is empty")
        header = [h.strip() for h in rows[0]]
        seen: set[str] = set()
        for name in header:  # one pass: a header of a million names takes a second, not hours
            if name in seen:
                raise ConfigError(f"trajectory CSV {str(path)!r}: the column {name!r} is named twice; each column once")
            seen.add(name)
        missing = [c for c in ("t", "x", "y") if c not in seen]
        if missing:
            raise ConfigError(
                f"trajectory CSV {str(path)!r}: missing column(s) {missing}; the header must name "
                f"t, x, y (and optionally theta), got {header}"
            )
        cols = {name: header.index(name) for name in ("t", "x", "y", "theta") if name in header}
        data = []
        for lineno, row in enumerate(rows[1:], start=2):
            if not any(cell.strip() for cell in row):
                continue
            try:
                data.append([float(row[cols[name]]) for name in cols])
            except (ValueError, IndexError):
                raise ConfigError(f"trajectory CSV {str(path)!r}, line {lineno}: not a number in {row}") from None
        arr = np.array(data, dtype=float).reshape(-1, len(cols))
        if arr.shape[0] < 5:
            raise ConfigError(f"trajectory CSV {str(path)!r}: need at least 5 samples, got {arr.shape[0]}")
        if not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(arr), axis=1))[0]) + 2
            raise ConfigError(f"trajectory CSV {str(path)!r}, line {bad}: NaN or infinite value")
        if np.any(np.abs(arr) > MAX_LENGTH) or arr[-1, 0] - arr[0, 0] > MAX_TIME:
            raise ConfigError(
                f"trajectory CSV {str(path)!r}: values beyond {MAX_LENGTH:g} (m, s or rad) "
                f"or a time span beyond {MAX_TIME:g} s"
            )
        t = arr[:, 0]
        if np.any(np.diff(t) <= 0):
            bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 3
            raise ConfigError(f"trajectory CSV {str(path)!r}, line {bad}: time must be strictly increasing")
        if self.smoothing is not None:
            number(f"{owner}: smoothing", self.smoothing, minimum=0.0, maximum=1e12)
        names = list(cols)
        splines = {
            name: _numerical(
                owner,
                f"the smoothing spline of column {name!r}",
                lambda name=name: make_smoothing_spline(
                    t,
                    arr[:, names.index(name)] if name != "theta" else np.unwrap(arr[:, names.index(name)]),
                    lam=self.smoothing,
                ),
            )
            for name in names[1:]
        }
        object.__setattr__(self, "_splines", splines)
        object.__setattr__(self, "_range", (float(t[0]), float(t[-1])))
        heading = (
            _SplineHeading(splines["theta"], self._range)
            if "theta" in splines
            else parse_heading(self.heading, owner=owner)
        )
        object.__setattr__(self, "heading", heading)

    @property
    def duration(self) -> float:
        return self._range[1] - self._range[0]

    def planar(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        tau, beyond = _clip_time(t, self._range)
        out = []
        for nu in range(4):
            vals = np.stack([self._splines[c](tau, nu) for c in ("x", "y")])
            out.append(vals if nu == 0 else np.where(beyond, 0.0, vals))
        return out[0], out[1], out[2], out[3]

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "csv",
            "path": str(self.path),
            "smoothing": self.smoothing,
            "heading": "file" if isinstance(self.heading, _SplineHeading) else self.heading.to_dict(),
        }


def _clip_time(t: np.ndarray, time_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    return np.clip(t, *time_range), (t < time_range[0]) | (t > time_range[1])


@dataclass(frozen=True, eq=False)
class _SplineHeading(Heading):
    """Heading from a smoothing spline of the file's (unwrapped) theta column."""

    spline: Any
    time_range: tuple[float, float]

    def evaluate(self, t, d1, d2, d3):
        tau, beyond = _clip_time(t, self.time_range)
        return (
            self.spline(tau),
            np.where(beyond, 0.0, self.spline(tau, 1)),
            np.where(beyond, 0.0, self.spline(tau, 2)),
        )

    def to_dict(self) -> Any:
        return "file"


@dataclass(frozen=True, eq=False)
class JoinedTrajectory(Trajectory):
    """A path that starts from a given state and joins ``base`` smoothly by ``join_time``.

    ``p(t) = p_base(t) + dp0 h0(t/T) + dv0 T h1(t/T)`` for ``t < T``, with the quintic
    Hermite blends ``h0 = 1 - 10 s^3 + 15 s^4 - 6 s^5`` and ``h1 = s - 6 s^3 + 8 s^4 - 3 s^5``:
    position and velocity offsets ``dp0, dv0`` at ``t = 0``, none (with zero acceleration
    offset) from ``t = T`` on, so the joined path is C^2 and the feedforward exists.
    The heading offset is wrapped to ``(-pi, pi]`` (the short way round).
    """

    base: Trajectory
    start_state: Any
    join_time: float

    def __post_init__(self) -> None:
        q = state_vector("joined trajectory: start_state", self.start_state)
        number("joined trajectory: join_time", self.join_time, minimum=MIN_PERIOD, maximum=MAX_TIME, unit="s")
        object.__setattr__(self, "start_state", q)

    @property
    def offsets(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.base.state(0.0)
        dp = np.array([self.start_state[0] - d[0], self.start_state[2] - d[2], self.start_state[4] - d[4]])
        dp[2] = (dp[2] + math.pi) % (2 * math.pi) - math.pi
        dv = np.array([self.start_state[1] - d[1], self.start_state[3] - d[3], self.start_state[5] - d[5]])
        return dp, dv

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        p, dp, ddp = self.base.evaluate(t)
        T = self.join_time
        s = np.clip(t / T, 0.0, 1.0)
        h0 = 1 - 10 * s**3 + 15 * s**4 - 6 * s**5
        h0d = (-30 * s**2 + 60 * s**3 - 30 * s**4) / T
        h0dd = (-60 * s + 180 * s**2 - 120 * s**3) / T**2
        h1 = T * (s - 6 * s**3 + 8 * s**4 - 3 * s**5)
        h1d = 1 - 18 * s**2 + 32 * s**3 - 15 * s**4
        h1dd = (-36 * s + 96 * s**2 - 60 * s**3) / T
        off_p, off_v = self.offsets
        shape = (3,) + (1,) * t.ndim
        op, ov = off_p.reshape(shape), off_v.reshape(shape)
        return p + op * h0 + ov * h1, dp + op * h0d + ov * h1d, ddp + op * h0dd + ov * h1dd

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "joined",
            "base": self.base.to_dict(),
            "start_state": self.start_state.tolist(),
            "join_time": self.join_time,
        }
