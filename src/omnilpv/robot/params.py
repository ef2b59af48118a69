"""Robot parameters (Table 1 of the paper) and the model coefficients derived from them, after the definitions under
equation (6) with one correction: the back-EMF term of ``A11`` and ``A22`` is *negative* (the transcribed positive
sign would make a short-circuited robot speed up on its own; derivation: docs/theory/model.md, "Correction 2").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..io import read_toml
from ..schema import Field, Table, reject_unknown
from .geometry import Wheel, WheelLayout

__all__ = ["RobotParams", "Coefficients", "LIMITS", "LUMPED", "ROBOT", "U_MAX", "STRUCTURES", "PER_WHEEL"]

#: ``"paper"``: equations (1)-(6) as published (with their omega x v term); ``"rigid"``: a rigid body.
STRUCTURES = ("paper", "rigid")
#: Motor parameters a wheel may have of its own (``[[robot.wheels]]``), each within its :data:`LIMITS`.
PER_WHEEL = ("Kt", "l", "r", "R")
#: Keys of ``[robot]`` that describe the base rather than Table 1.
_LAYOUT_KEYS = ("wheels", "ring", "structure")

#: Names of the lumped coefficients of model (1)-(6), the lumped form of a ``[robot]`` table.
LUMPED = ("A11", "A22", "A33", "b", "b3", "K11", "K22", "K33")

# Fields that are physical magnitudes and must be strictly positive.
_POSITIVE = ("Kt", "l", "r", "R", "M", "d", "J", "u_max")
# The others (friction coefficients) may be zero (an ideal robot), never negative.

#: Physical ranges ``[minimum, maximum]`` of every field: from a palm-sized robot of ten
#: grams to a platform of a hundred tonnes, with room on both sides (friction may be zero:
#: an ideal robot). Beyond them the coefficients under (6) span so many decades that the
#: LMIs are numerically meaningless (``M = 1e-308`` makes ``b`` overflow), so such values
#: are refused here, by name, instead of failing in the solver.
LIMITS: dict[str, tuple[float, float]] = {
    "Kt": (1e-5, 10.0),
    "l": (1e-2, 1e3),
    "r": (1e-3, 10.0),
    "R": (1e-4, 1e4),
    "M": (1e-2, 1e5),
    "d": (1e-3, 100.0),
    "J": (1e-7, 1e6),
    "Bv": (0.0, 1e5),
    "Bvn": (0.0, 1e5),
    "Bw": (0.0, 1e5),
    "Cv": (0.0, 1e6),
    "Cvn": (0.0, 1e6),
    "Cw": (0.0, 1e6),
    "u_max": (1e-2, 1e4),
}

_DESCRIPTIONS = {
    "Kt": "motor torque constant [V s/rad]",
    "l": "gearbox reduction [-]",
    "r": "wheel radius [m]",
    "R": "motor resistance [ohm]",
    "M": "mass [kg]",
    "d": "distance between wheels and robot centre [m]",
    "J": "moment of inertia [kg m^2]",
    "Bv": "front viscous friction [N s/m]",
    "Bvn": "orthogonal viscous friction [N s/m]",
    "Bw": "angular viscous friction [N m s/rad]",
    "Cv": "front Coulomb friction [N]",
    "Cvn": "orthogonal Coulomb friction [N]",
    "Cw": "angular Coulomb friction [N m]",
    "u_max": "motor voltage saturation [V]",
}

#: The ``[robot]`` table (Table 1 form): each field's sign, physical range and unit, declared once.
ROBOT = Table(
    {
        name: Field(
            "number",
            minimum=lo,
            maximum=hi,
            sign="> 0" if name in _POSITIVE else ">= 0",
            note="a physical robot in SI units",
            unit=_DESCRIPTIONS[name].rpartition("[")[2].rstrip("]").replace("-", ""),
            doc=_DESCRIPTIONS[name],
        )
        for name, (lo, hi) in LIMITS.items()
    }
)
#: The motor voltage saturation [V] of a robot (``[robot] u_max``, ``identify --u-max``).
U_MAX = ROBOT.fields["u_max"]
#: The lumped form of ``[robot]``: the coefficients (their signs are checked by :meth:`RobotParams.from_coefficients`).
LUMPED_TABLE = Table(
    {
        **{n: Field("number", doc=f"coefficient {n} of (1)-(6)") for n in LUMPED},
        **{n: ROBOT.fields[n] for n in ("u_max", "Kt", "l", "r", "R", "d")},
    }
)


def _wheel_dict(w: Wheel) -> dict[str, float]:
    out = {"x": w.x, "y": w.y, "drive_deg": w.drive_deg, "free_deg": w.free_deg}
    out.update({k: getattr(w, k) for k in PER_WHEEL if getattr(w, k) is not None})
    return out


def _what(name: str) -> str:
    return f"robot parameter {name!r} ({_DESCRIPTIONS[name]})"


@dataclass(frozen=True)
class Coefficients:
    """Coefficients of the dynamic model (1)-(6), derived from :class:`RobotParams`.

    Attributes
    ----------
    A11, A22, A33 : float
        Viscous and back-EMF terms (all negative for a physical robot).
    b : float
        ``l Kt / (r R M)``; ``B14 = B21 = b`` and ``B12 = B23 = -b``.
    b3 : float
        ``l Kt d / (r R J)``; ``B31 = B32 = B33 = B34 = b3``.
    K11, K22, K33 : float
        Coulomb friction terms (non-positive).
    u_max : float
        Saturation of every motor voltage [V].
    """

    A11: float
    A22: float
    A33: float
    b: float
    b3: float
    K11: float
    K22: float
    K33: float
    u_max: float

    @property
    def B12(self) -> float:
        return -self.b

    @property
    def B23(self) -> float:
        return -self.b

    @property
    def B14(self) -> float:
        return self.b

    @property
    def B21(self) -> float:
        return self.b

    @property
    def omega_bar(self) -> float:
        """Largest angular speed reachable under saturation (Section 5).

        ``|(sum_j B3j u_max + K33) / A33|``: the steady state of (6) with every
        wheel at ``u_max`` and Coulomb friction opposing the motion.
        """
        return abs((4.0 * self.b3 * self.u_max + self.K33) / self.A33)

    def as_array(self) -> list[float]:
        """The coefficients in the order the compiled kernels expect."""
        return [self.A11, self.A22, self.A33, self.b, self.b3, self.K11, self.K22, self.K33, self.u_max]


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of an omnidirectional robot (Table 1) and its base.

    Use :meth:`paper` for the values of the paper, :meth:`from_toml` or
    :meth:`from_mapping` for a robot of your own. Every field is validated on
    construction; the object is immutable. ``layout`` is the robot's wheels
    (:class:`~omnilpv.robot.geometry.WheelLayout`; ``None``: the paper's ring of four at
    lever arm ``d``) and ``structure`` its model: ``"paper"``, equations (1)-(6) as
    published, or ``"rigid"``, a rigid body (docs/theory/wheel-layouts.md).
    """

    Kt: float
    l: float
    r: float
    R: float
    M: float
    d: float
    J: float
    Bv: float
    Bvn: float
    Bw: float
    Cv: float
    Cvn: float
    Cw: float
    u_max: float = 12.0
    structure: str = "paper"
    layout: WheelLayout | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("structure", "layout"):
                continue
            # positive magnitudes; friction may be zero (an ideal robot) but never negative
            object.__setattr__(self, f.name, ROBOT.fields[f.name].parse(_what(f.name), getattr(self, f.name)))
        if self.structure not in STRUCTURES:
            raise ConfigError(
                f'robot.structure must be one of {", ".join(map(repr, STRUCTURES))} ("paper": equations (1)-(6) '
                f'as published, "rigid": a rigid body), got {self.structure!r}'
            )
        if self.layout is not None:
            if not isinstance(self.layout, WheelLayout):
                raise ConfigError(
                    f"robot layout must be a WheelLayout or None (the paper's ring), got {type(self.layout).__name__}"
                )
            for j, w in enumerate(self.layout.wheels):
                for name in PER_WHEEL:
                    value = getattr(w, name)
                    if value is not None:
                        ROBOT.fields[name].parse(f"robot.wheels[{j}].{name} ({_DESCRIPTIONS[name]})", value)
        co = self.coefficients_table1()
        if not all(math.isfinite(c) for c in co.as_array()) or co.omega_bar > 1e6:
            raise ConfigError(
                "robot parameters: these values give model coefficients beyond a physical robot "
                f"(A33 = {co.A33:g}, b3 = {co.b3:g}, top angular speed {co.omega_bar:g} rad/s): "
                "check the units of Table 1 (SI: kg, m, ohm, V s/rad)"
            )

    @classmethod
    def paper(cls) -> RobotParams:
        """Table 1 of the paper (values from Oliveira et al., 2009), saturation 12 V."""
        return cls(
            Kt=0.0259,
            l=5.0,
            r=0.0325,
            R=4.3111,
            M=2.34,
            d=0.089,
            J=0.0228,
            Bv=0.4978,
            Bvn=0.6763,
            Bw=0.0141,
            Cv=1.8738,
            Cvn=2.2198,
            Cw=0.1385,
            u_max=12.0,
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "robot parameters") -> RobotParams:
        """Build from a mapping of field names to numbers, rejecting unknown keys.

        Missing keys take the paper's value, so a file may override only what differs. The base is
        ``[[robot.wheels]]`` or ``[robot.ring]`` (:class:`~omnilpv.robot.geometry.WheelLayout`), the paper's
        ring of four at lever arm ``d`` when neither is given; ``structure`` is ``"paper"`` for the paper's
        ring and ``"rigid"`` for a base with wheels of its own, unless the table names it.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a table of parameters, got {type(data).__name__}")
        if "mechanics" in data:  # [robot.mechanics]: read by the MuJoCo plant (omnilpv.plants), not a parameter
            if not isinstance(data["mechanics"], Mapping):
                raise ConfigError(f"{source}: mechanics must be a [robot.mechanics] table")
            data = {k: v for k, v in data.items() if k != "mechanics"}
        base = {k: data[k] for k in _LAYOUT_KEYS if k in data}
        data = {k: v for k, v in data.items() if k not in _LAYOUT_KEYS}
        layout = WheelLayout.from_mapping(base)
        structure = base.get("structure", "paper" if layout is None else "rigid")
        if structure not in STRUCTURES:
            raise ConfigError(
                f"{source}: robot.structure must be one of {', '.join(map(repr, STRUCTURES))}, got {structure!r}"
            )
        if set(data) & set(LUMPED):
            if layout is not None:
                raise ConfigError(
                    f"{source}: the lumped form ({', '.join(LUMPED)}) describes the paper's ring of four wheels; "
                    "give Table 1 parameters with [[robot.wheels]] or [robot.ring]"
                )
            found = cls._from_lumped(data, source)
            return found if structure == found.structure else dataclasses.replace(found, structure=structure)
        reject_unknown(source, data, ROBOT.fields, noun="parameter")
        values: dict[str, Any] = asdict(cls.paper())
        values.update(data)  # each value checked by the constructor, by its name (ROBOT)
        values.update(structure=structure, layout=layout)
        return cls(**values)

    @classmethod
    def _from_lumped(cls, data: Mapping[str, Any], source: str) -> RobotParams:
        """``[robot]`` in the lumped form: the eight coefficients, ``u_max``, and optionally the motor
        and geometry (``Kt, l, r, R, d``) that :meth:`from_coefficients` keeps."""
        unknown = sorted(str(k) for k in data if k not in LUMPED_TABLE.fields)
        missing = [n for n in LUMPED if n not in data]
        if unknown or missing:
            raise ConfigError(
                f"{source}: the lumped form needs all of {', '.join(LUMPED)} (and optionally u_max, Kt, "
                f"l, r, R, d); {'unknown ' + ', '.join(map(repr, unknown)) if unknown else ''}"
                f"{'; ' if unknown and missing else ''}"
                f"{'missing ' + ', '.join(map(repr, missing)) if missing else ''}"
            )
        checked = {
            n: LUMPED_TABLE.fields[n].parse(f"{source}: {n}" if n in LUMPED else _what(n), v) for n, v in data.items()
        }
        paper: dict[str, Any] = asdict(cls.paper())
        paper.update({k: checked[k] for k in ("Kt", "l", "r", "R", "d") if k in checked})
        like = cls(**paper)
        values = {n: checked[n] for n in LUMPED}
        return cls.from_coefficients(
            Coefficients(**values, u_max=checked.get("u_max", like.u_max)), like=like, source=source
        )

    @classmethod
    def from_coefficients(
        cls, co: Coefficients, *, like: RobotParams | None = None, source: str = "coefficients"
    ) -> RobotParams:
        """A Table 1 robot whose :meth:`coefficients` are ``co`` (lumped form, e.g. identified from a log).

        With the motor constant ``s = l Kt / r`` chosen, the coefficients fix the rest:
        ``b = s / (R M)``, ``b3 = s d / (R J)``, back-EMF ``2 s b`` in ``A11, A22`` and
        ``4 d s b3`` in ``A33``, the remainder viscous friction, ``K`` the Coulomb friction.
        ``Kt, l, r, R, d`` come from ``like`` (the paper's by default); ``Kt`` is lowered where the
        coefficients' damping is smaller than that back-EMF alone (friction cannot be negative).
        """
        like = cls.paper() if like is None else like
        for n in ("A11", "A22", "A33", "K11", "K22", "K33"):
            if not getattr(co, n) <= 0.0:
                raise ConfigError(
                    f"{source}: coefficient {n} must be <= 0 for a physical robot (damping, friction), "
                    f"got {getattr(co, n)!r}"
                )
        for n in ("b", "b3"):
            if not getattr(co, n) > 0.0:
                raise ConfigError(
                    f"{source}: coefficient {n} must be > 0 (a positive voltage pushes), got {getattr(co, n)!r}"
                )
        s = min(like.l * like.Kt / like.r, -co.A11 / (2 * co.b), -co.A22 / (2 * co.b), -co.A33 / (4 * like.d * co.b3))
        if not s > 0.0:
            raise ConfigError(f"{source}: coefficients A11, A22, A33 leave no room for a motor (no back-EMF)")
        M = s / (like.R * co.b)
        J = s * like.d / (like.R * co.b3)
        return cls(
            Kt=s * like.r / like.l,
            l=like.l,
            r=like.r,
            R=like.R,
            M=M,
            d=like.d,
            J=J,
            Bv=max(M * (-co.A11 - 2 * s * co.b), 0.0),
            Bvn=max(M * (-co.A22 - 2 * s * co.b), 0.0),
            Bw=max(J * (-co.A33 - 4 * like.d * s * co.b3), 0.0),
            Cv=-co.K11 * M,
            Cvn=-co.K22 * M,
            Cw=-co.K33 * J,
            u_max=co.u_max,
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> RobotParams:
        """Read parameters from a TOML file: top-level keys, or a ``[robot]`` table."""
        data = read_toml(path, "robot file")
        if set(data) == {"robot"}:
            data = data["robot"]
        return cls.from_mapping(data, source=f"robot file {str(path)!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dictionary of the fields (for JSON files), which :meth:`from_mapping` reads back.

        The paper's ring with the paper's structure writes the Table 1 fields alone (as before wheel
        layouts existed, so the digests of older design files still hold); any other base adds
        ``structure`` and, for wheels of its own, ``wheels`` (one table per wheel, its own motor
        parameters only where it has them).
        """
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name in ROBOT.fields}
        if self.structure != "paper" or self.layout is not None:
            out["structure"] = self.structure
        if self.layout is not None:
            out["wheels"] = [_wheel_dict(w) for w in self.layout.wheels]
        return out

    @property
    def wheels(self) -> WheelLayout:
        """The base's wheels: :attr:`layout`, or the paper's ring of four at lever arm :attr:`d`."""
        return WheelLayout.paper(self.d) if self.layout is None else self.layout

    @property
    def n_wheels(self) -> int:
        return self.wheels.n_wheels

    @property
    def is_paper_ring(self) -> bool:
        """True for the paper's ring of four wheels at lever arm ``d`` with the robot's own motors, the base
        whose lumped :meth:`coefficients` (A11 ... K33) describe it."""
        if self.layout is None:
            return True
        return self.layout == WheelLayout.paper(self.d)

    def coefficients(self) -> Coefficients:
        """Model coefficients under equation (6), with the physical back-EMF sign.

        They describe the paper's ring of four wheels (:attr:`is_paper_ring`) with the paper's structure;
        another base has no such lumped form (its model is :func:`omnilpv.robot.model.base_model`), and
        asking for it is refused.
        """
        if not self.is_paper_ring:
            raise ConfigError(
                f"this robot has {self.n_wheels} wheels that are not the paper's ring of four at lever arm d: "
                "the lumped coefficients A11 ... K33 describe only that ring; a base of its own has its BaseModel "
                "(omnilpv.robot.model.base_model) and the model of its wheels (omnilpv.robot.dynamics)"
            )
        if self.structure != "paper":
            raise ConfigError(
                "this robot has structure 'rigid': the lumped coefficients A11 ... K33 are equations (1)-(6) of "
                "the paper's ring, with their omega x v term; the rigid body has its BaseModel "
                "(omnilpv.robot.model.base_model) and omnilpv.robot.dynamics"
            )
        return self.coefficients_table1()

    def coefficients_table1(self) -> Coefficients:
        """The coefficients under equation (6) of these Table 1 numbers on the paper's ring (lever arm ``d``),
        whatever this robot's own wheels."""
        emf = 2.0 * self.Kt**2 * self.l**2 / (self.r**2 * self.R * self.M)
        return Coefficients(
            A11=-emf - self.Bv / self.M,
            A22=-emf - self.Bvn / self.M,
            A33=-4.0 * self.d**2 * self.Kt**2 * self.l**2 / (self.r**2 * self.R * self.J) - self.Bw / self.J,
            b=self.l * self.Kt / (self.r * self.R * self.M),
            b3=self.l * self.Kt * self.d / (self.r * self.R * self.J),
            K11=-self.Cv / self.M,
            K22=-self.Cvn / self.M,
            K33=-self.Cw / self.J,
            u_max=self.u_max,
        )
