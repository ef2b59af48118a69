"""Where the wheels are: any omnidirectional base of 3 to 8 omni or mecanum wheels, and its rim-speed matrix G.
A :class:`Wheel` touches the ground at ``(x, y)`` in the body frame, pushes along ``drive_deg`` for a positive
voltage and rolls freely along ``drive_deg + free_deg`` (90 for an omni wheel, +-45 for a mecanum wheel).
:class:`WheelLayout` checks a layout and gives ``G`` (3 x N), whose column ``g_j`` maps the body twist to the
wheel's rim speed; the derivation is in ``docs/theory/wheel-layouts.md``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..schema import reject_unknown
from ..validate import number

__all__ = ["Wheel", "WheelLayout", "MIN_WHEELS", "MAX_WHEELS"]

MIN_WHEELS = 3
MAX_WHEELS = 8
#: Two wheels closer than this share a place [m].
_SAME_PLACE = 1e-4
#: A layout whose G has a singular value below this fraction of its largest cannot produce every body twist.
_RANK_TOLERANCE = 1e-6
#: Rollers within this angle of the drive direction cannot push [deg].
_FREE_MIN_DEG = 5.0
_PER_WHEEL = ("Kt", "l", "r", "R")


@dataclass(frozen=True)
class Wheel:
    """One wheel: contact point, drive and free-rolling directions, and optional motor parameters of its own.

    Parameters
    ----------
    x, y : float
        Contact point in the body frame [m] (x forward, y left).
    drive_deg : float
        Direction the wheel pushes the robot for a positive voltage, from body x [deg].
    free_deg : float
        Free-rolling direction of its rollers, from ``drive_deg`` [deg]: 90 omni, +45 or -45 mecanum.
    Kt, l, r, R : float or None
        This wheel's torque constant, gear ratio, radius and armature resistance, where it differs from
        the robot's (``None``: the robot's value).
    """

    x: float
    y: float
    drive_deg: float
    free_deg: float = 90.0
    Kt: float | None = None
    l: float | None = None
    r: float | None = None
    R: float | None = None

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def drive(self) -> np.ndarray:
        """Unit drive direction ``d_j`` in the body frame."""
        a = math.radians(self.drive_deg)
        return np.array([math.cos(a), math.sin(a)])

    @property
    def rolling_normal(self) -> np.ndarray:
        """Unit normal ``n_j`` of the free-rolling direction: the direction in which the rollers do not slip."""
        a = math.radians(self.drive_deg + self.free_deg + 90.0)
        return np.array([math.cos(a), math.sin(a)])

    @property
    def rim_row(self) -> np.ndarray:
        """``g_j = (h_j, p_j x h_j)`` with ``h_j = n_j / (d_j . n_j)``: the rim speed is ``g_j . nu``."""
        n = self.rolling_normal
        h = n / float(self.drive @ n)
        return np.array([h[0], h[1], self.x * h[1] - self.y * h[0]])


def _wheel_from_mapping(j: int, data: Any) -> Wheel:
    where = f"robot.wheels[{j}]"
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a table with x, y, drive_deg (and free_deg), got {type(data).__name__}")
    allowed = ("x", "y", "drive_deg", "free_deg", *_PER_WHEEL)
    reject_unknown(where, data, allowed)
    missing = [k for k in ("x", "y", "drive_deg") if k not in data]
    if missing:
        raise ConfigError(f"{where}: missing {', '.join(missing)}")
    values: dict[str, Any] = {
        "x": number(f"{where}.x [m]", data["x"], minimum=-10.0, maximum=10.0),
        "y": number(f"{where}.y [m]", data["y"], minimum=-10.0, maximum=10.0),
        # +-720: a ring wheel at angle a drives along a + 90, up to 450 deg (the ring takes angles within +-360)
        "drive_deg": number(f"{where}.drive_deg [deg]", data["drive_deg"], minimum=-720.0, maximum=720.0),
        "free_deg": number(f"{where}.free_deg [deg]", data.get("free_deg", 90.0), minimum=-180.0, maximum=180.0),
    }
    for k in _PER_WHEEL:
        if k in data:
            values[k] = number(f"{where}.{k}", data[k], minimum=0.0, exclusive=True)
    return Wheel(**values)


@dataclass(frozen=True)
class WheelLayout:
    """The wheels of a base, in the order of the voltages ``u0, u1, ...``; checked on construction.

    Refused, naming the wheel and its field: fewer than 3 or more than 8 wheels, non-finite values, two
    wheels at one place, rollers parallel to the drive (``free_deg`` near 0 or 180: the wheel cannot push),
    and layouts whose wheels cannot produce every body twist (the missing direction is named).
    """

    wheels: tuple[Wheel, ...]

    def __post_init__(self) -> None:
        wheels = tuple(self.wheels)
        object.__setattr__(self, "wheels", wheels)
        if not MIN_WHEELS <= len(wheels) <= MAX_WHEELS:
            raise ConfigError(f"robot.wheels: {MIN_WHEELS} to {MAX_WHEELS} wheels are allowed, got {len(wheels)}")
        for j, w in enumerate(wheels):
            if not isinstance(w, Wheel):
                raise ConfigError(f"robot.wheels[{j}]: expected a Wheel, got {type(w).__name__}")
            for name in ("x", "y", "drive_deg", "free_deg"):
                value = getattr(w, name)
                if not (isinstance(value, (int, float)) and math.isfinite(value)):
                    raise ConfigError(f"robot.wheels[{j}].{name}: must be a finite number, got {value!r}")
            free = math.remainder(w.free_deg, 180.0)
            if abs(free) < _FREE_MIN_DEG:
                raise ConfigError(
                    f"robot.wheels[{j}].free_deg: rollers within {_FREE_MIN_DEG:g} deg of the drive direction "
                    f"cannot push (90 omni, +45 or -45 mecanum), got {w.free_deg!r}"
                )
        pos = np.array([w.position for w in wheels])
        for j in range(len(wheels)):
            for k in range(j):
                if np.linalg.norm(pos[j] - pos[k]) < _SAME_PLACE:
                    raise ConfigError(
                        f"robot.wheels[{j}].x, y: at the same place as robot.wheels[{k}] ({pos[j].tolist()} m; "
                        f"two wheels must be at least {_SAME_PLACE:g} m apart)"
                    )
        G = self.G
        _, sv, vt = np.linalg.svd(G.T)
        if sv[-1] < _RANK_TOLERANCE * sv[0]:
            missing = vt[-1] / vt[-1][np.argmax(np.abs(vt[-1]))]  # largest component +1
            missing = np.where(np.abs(missing) < 1e-9, 0.0, missing) + 0.0
            raise ConfigError(
                "robot.wheels: these wheels cannot produce every body twist; no wheel drives the direction "
                f"(vx, vy, omega) ~ ({missing[0]:.3g}, {missing[1]:.3g}, {missing[2]:.3g})"
            )

    @classmethod
    def ring(cls, angles_deg: Sequence[float], radius: float, *, free_deg: float = 90.0) -> WheelLayout:
        """Omni wheels on a circle at ``angles_deg``, each driving along the counter-clockwise tangent."""
        r = number("robot.ring.radius [m]", radius, minimum=0.0, maximum=10.0, exclusive=True)
        if isinstance(angles_deg, (str, bytes)) or not isinstance(angles_deg, Sequence):
            raise ConfigError("robot.ring.angles_deg: expected a list of angles [deg]")
        wheels = []
        for j, a in enumerate(angles_deg):
            a = number(f"robot.ring.angles_deg[{j}] [deg]", a, minimum=-360.0, maximum=360.0)
            t = math.radians(a)
            wheels.append(Wheel(x=r * math.cos(t), y=r * math.sin(t), drive_deg=a + 90.0, free_deg=free_deg))
        return cls(tuple(wheels))

    @classmethod
    def paper(cls, d: float) -> WheelLayout:
        """The paper's "+": wheels 0..3 at 0, 90, 180 and 270 deg, lever arm ``d`` (one shared, immutable
        layout per ``d``: every model evaluation of a robot without wheels of its own asks for it)."""
        if cls is not WheelLayout:
            return cls.ring([0.0, 90.0, 180.0, 270.0], d)
        return _paper_ring(float(d))

    @classmethod
    def from_mapping(cls, robot: Mapping[str, Any]) -> WheelLayout | None:
        """The layout of a ``[robot]`` table: ``[[robot.wheels]]`` or ``[robot.ring]``; ``None`` for neither."""
        has_wheels, has_ring = "wheels" in robot, "ring" in robot
        if has_wheels and has_ring:
            raise ConfigError("robot: give either [robot.ring] or [[robot.wheels]], not both")
        if has_ring:
            ring = robot["ring"]
            if not isinstance(ring, Mapping) or set(ring) - {"angles_deg", "radius"} or "radius" not in ring:
                raise ConfigError("robot.ring: expected a table with angles_deg = [...] and radius = ... [m]")
            return cls.ring(ring.get("angles_deg", ()), ring["radius"])
        if has_wheels:
            tables = robot["wheels"]
            if isinstance(tables, (str, bytes)) or not isinstance(tables, Sequence):
                raise ConfigError("robot.wheels: expected [[robot.wheels]] tables")
            if not MIN_WHEELS <= len(tables) <= MAX_WHEELS:
                raise ConfigError(f"robot.wheels: {MIN_WHEELS} to {MAX_WHEELS} wheels are allowed, got {len(tables)}")
            return cls(tuple(_wheel_from_mapping(j, t) for j, t in enumerate(tables)))
        return None

    @property
    def n_wheels(self) -> int:
        return len(self.wheels)

    def twist_lost_without(self, wheel: int) -> np.ndarray | None:
        """The body twist ``(vx, vy, omega)`` the other wheels cannot produce once ``wheel`` is lost (largest
        component 1), or ``None`` when they still span every twist (``G`` without its column keeps rank 3):
        the condition for a virtual actuator to hide the loss."""
        if not 0 <= wheel < self.n_wheels:
            raise ConfigError(f"wheel must be 0..{self.n_wheels - 1}, got {wheel!r}")
        rest = np.delete(self.G, wheel, axis=1)
        if rest.shape[1] < 3:
            _, _, vt = np.linalg.svd(rest.T, full_matrices=True)
        else:
            _, sv, vt = np.linalg.svd(rest.T, full_matrices=True)
            if sv[-1] >= _RANK_TOLERANCE * sv[0]:
                return None
        missing = vt[-1] / vt[-1][np.argmax(np.abs(vt[-1]))]
        return np.where(np.abs(missing) < 1e-9, 0.0, missing) + 0.0

    @functools.cached_property
    def G(self) -> np.ndarray:
        """Rim-speed matrix (3, N), read-only: column ``j`` is ``g_j``, so the rim speeds are ``G^T nu``."""
        G = np.array([w.rim_row for w in self.wheels]).T
        G.setflags(write=False)
        return G

    def per_wheel(self, name: str, default: float) -> np.ndarray:
        """The wheels' values of a motor parameter (``Kt``, ``l``, ``r`` or ``R``), the robot's where not given."""
        return np.array([default if getattr(w, name) is None else float(getattr(w, name)) for w in self.wheels])

    def rotated(self, alpha_deg: float) -> WheelLayout:
        """The same base turned by ``alpha_deg`` about its centre (every position and direction)."""
        t = math.radians(alpha_deg)
        c, s = math.cos(t), math.sin(t)
        return WheelLayout(
            tuple(
                Wheel(
                    x=c * w.x - s * w.y,
                    y=s * w.x + c * w.y,
                    drive_deg=w.drive_deg + alpha_deg,
                    free_deg=w.free_deg,
                    Kt=w.Kt,
                    l=w.l,
                    r=w.r,
                    R=w.R,
                )
                for w in self.wheels
            )
        )


@functools.lru_cache(maxsize=64)
def _paper_ring(d: float) -> WheelLayout:
    return WheelLayout.ring([0.0, 90.0, 180.0, 270.0], d)
