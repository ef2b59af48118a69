"""MJCF of the four-wheeled omnidirectional robot, generated from Table 1 plus :class:`Mechanics`: four wheels at
angles ``j pi/2`` on the circle of radius ``d`` pushing along the counter-clockwise tangent (the columns of ``B``
in (2), (4), (6)), DC motors as ``general`` actuators with the armature equation, the bearing losses as hinge
damping and friction loss, free rollers on every wheel, and the chassis taking what the wheels leave of ``M`` and
``J``; no model equation is applied as a force (the derivations: docs/theory/identification.md, "The MJCF").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np

from ..errors import ConfigError
from ..robot.params import RobotParams
from ..schema import reject_unknown
from ..validate import count, number

__all__ = ["Mechanics", "robot_mjcf", "wheel_layout", "joint_friction", "roller_geometry", "chassis_inertia"]

GRAVITY = 9.81


@dataclass(frozen=True)
class Mechanics:
    """What Table 1 does not say about the robot, and how MuJoCo steps it.

    Attributes
    ----------
    wheel_mass : float
        Hub of one wheel (without rollers) [kg].
    roller_count : int
        Rollers per wheel (even, >= 16), in two staggered rows.
    roller_mass : float
        One roller [kg].
    roller_radius : float or None
        Largest radius of a roller [m]; by default chosen so a roller spans 1.6 half-pitches
        of the rim (closed rim, no overlap with its row neighbours).
    roller_shape : "ellipsoid" or "capsule"
    ground_friction : float
        Sliding friction coefficient of roller on ground.
    chassis_height : float
        Height of the chassis' centre of mass above the ground [m] (load transfer).
    timestep : float
        MuJoCo step [s].
    bearing_friction : bool
        Wheel hinges with the damping and friction loss derived from Table 1 (module docstring).
    roller_damping : float
        Viscous friction of a roller's bearing [N m s/rad].
    contact_timeconst : float
        Time constant of the roller-ground contact (MuJoCo ``solref``) [s], at least twice the
        timestep. MuJoCo's default (0.02 s) is soft enough that every roller touchdown
        dissipates energy (measured: 10 % of the steady speed lost); 0.004 s with a hard
        impedance keeps the rolling loss below 0.5 %.
    """

    wheel_mass: float = 0.05
    roller_count: int = 16
    roller_mass: float = 0.002
    roller_radius: float | None = None
    roller_shape: Literal["ellipsoid", "capsule"] = "ellipsoid"
    ground_friction: float = 1.0
    chassis_height: float = 0.05
    timestep: float = 0.0005
    bearing_friction: bool = True
    roller_damping: float = 0.0
    contact_timeconst: float = 0.004

    def __post_init__(self) -> None:
        w = "robot.mechanics"
        object.__setattr__(
            self, "wheel_mass", number(f"{w}.wheel_mass", self.wheel_mass, minimum=0.0, exclusive=True, unit="kg")
        )
        n = count(f"{w}.roller_count", self.roller_count, minimum=16, maximum=128)
        if n % 2:
            raise ConfigError(f"{w}.roller_count must be even (two staggered rows), got {n}")
        object.__setattr__(self, "roller_count", n)
        object.__setattr__(
            self, "roller_mass", number(f"{w}.roller_mass", self.roller_mass, minimum=0.0, exclusive=True, unit="kg")
        )
        if self.roller_radius is not None:
            object.__setattr__(
                self,
                "roller_radius",
                number(f"{w}.roller_radius", self.roller_radius, minimum=0.0, exclusive=True, unit="m"),
            )
        if self.roller_shape not in ("ellipsoid", "capsule"):
            raise ConfigError(f"{w}.roller_shape must be 'ellipsoid' or 'capsule', got {self.roller_shape!r}")
        object.__setattr__(
            self,
            "ground_friction",
            number(f"{w}.ground_friction", self.ground_friction, minimum=0.0, exclusive=True, maximum=5.0),
        )
        object.__setattr__(
            self,
            "chassis_height",
            number(f"{w}.chassis_height", self.chassis_height, minimum=0.0, exclusive=True, maximum=1.0, unit="m"),
        )
        object.__setattr__(
            self, "timestep", number(f"{w}.timestep", self.timestep, minimum=1e-5, maximum=0.005, unit="s")
        )
        if not isinstance(self.bearing_friction, bool):
            raise ConfigError(f"{w}.bearing_friction must be true or false, got {self.bearing_friction!r}")
        object.__setattr__(
            self,
            "roller_damping",
            number(f"{w}.roller_damping", self.roller_damping, minimum=0.0, maximum=1.0, unit="N m s/rad"),
        )
        object.__setattr__(
            self,
            "contact_timeconst",
            number(
                f"{w}.contact_timeconst", self.contact_timeconst, minimum=2.0 * self.timestep, maximum=0.1, unit="s"
            ),
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "robot.mechanics") -> Mechanics:
        """From a ``[robot.mechanics]`` table; unknown keys are refused, missing ones take the defaults."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a table, got {type(data).__name__}")
        reject_unknown(source, data, {f.name for f in fields(cls)})
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def wheel_assembly_mass(self) -> float:
        return self.wheel_mass + self.roller_count * self.roller_mass


def wheel_layout(params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Wheel centres ``(N, 2)`` in the body plane and their drive directions ``(N, 2)`` (module docstring): the
    paper's ring at angles ``j pi/2`` on the circle of radius ``d``, or the robot's own wheels."""
    if params.layout is None:
        phi = np.arange(4) * (math.pi / 2.0)
        centres = params.d * np.column_stack([np.cos(phi), np.sin(phi)])
        drive = np.column_stack([-np.sin(phi), np.cos(phi)])
        return centres, drive
    wheels = params.layout.wheels
    return np.array([w.position for w in wheels]), np.array([w.drive for w in wheels])


def joint_friction(params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Damping [N m s/rad] and friction loss [N m] of the four wheel hinges of the paper's ring (module
    docstring). Another base has its friction along the body axes, which no set of wheel bearings
    reproduces in general: it is refused here (build its MuJoCo robot with ``bearing_friction = false``)."""
    if params.layout is not None and not params.is_paper_ring:
        raise ConfigError(
            "robot.mechanics.bearing_friction: the model's friction acts along the body axes, and the wheel "
            "bearings of a base other than the paper's ring cannot reproduce it; set bearing_friction = false "
            "(MuJoCo's robot then loses energy in its motors and contacts only, as the model does with zero "
            "friction terms)"
        )
    r = params.r
    damping = np.array([params.Bvn, params.Bv, params.Bvn, params.Bv]) * r**2 / 2.0
    frictionloss = np.array([params.Cvn, params.Cv, params.Cvn, params.Cv]) * r / 2.0
    return damping, frictionloss


def roller_free_angles(params: RobotParams) -> np.ndarray:
    """Each wheel's free-rolling direction from its drive direction [rad]: pi/2 for omni wheels."""
    if params.layout is None:
        return np.full(4, math.pi / 2.0)
    return np.array([math.radians(w.free_deg) for w in params.layout.wheels])


@dataclass(frozen=True)
class RollerGeometry:
    radius: float  # rho: largest radius of a roller
    half_length: float  # along its axis (ellipsoid semi-axis, or capsule segment half-length)
    centre_distance: float  # from the wheel axis to the roller's axis
    row_offset: float  # along the wheel axis, +- for the two rows
    half_angle: float  # angular half-extent of one roller seen from the wheel axis [rad]


def _half_angle(r: float, rho: float) -> float:
    return math.atan2(math.sqrt(r * rho), r - rho)


def roller_geometry(params: RobotParams, mech: Mechanics) -> RollerGeometry:
    """Roller sizes; :class:`ConfigError` if the rollers cannot close the rim (or overlap their row)."""
    r, n = params.r, mech.roller_count
    pitch = 2.0 * math.pi / n  # angle between consecutive rollers (alternating rows)
    rho = mech.roller_radius
    if rho is None:
        # solve half_angle(rho) = 0.8 pitch by bisection (half_angle grows with rho)
        lo, hi = 1e-9 * r, 0.5 * r
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _half_angle(r, mid) < 0.8 * pitch else (lo, mid)
        rho = 0.5 * (lo + hi)
    if not rho < 0.5 * r:
        raise ConfigError(
            f"robot.mechanics.roller_radius must be below half the wheel radius ({0.5 * r:g} m), got {rho:g}"
        )
    if mech.roller_shape == "ellipsoid":
        half_length = math.sqrt(r * rho)  # osculating: curvature a^2/rho = ... = 1/r at the contact
        half_angle = _half_angle(r, rho)
    else:
        # capsule: same angular span, straight middle segment plus the hemispherical caps
        half_angle = _half_angle(r, rho)
        half_length = max((r - rho) * math.tan(half_angle) - rho, 0.2 * rho)
    if not _omni_rollers(params):  # tilted rollers of a mecanum base: one row, free to overlap (they never collide)
        return RollerGeometry(
            radius=rho, half_length=half_length, centre_distance=r - rho, row_offset=0.0, half_angle=half_angle
        )
    if half_angle < 0.5 * pitch * 1.05:
        raise ConfigError(
            f"robot.mechanics.roller_count: {n} rollers of radius {rho:g} m leave gaps in the rim "
            f"(each spans +-{math.degrees(half_angle):.1f} deg, the rim needs "
            f"+-{math.degrees(0.5 * pitch):.1f} deg); use more rollers or larger ones"
        )
    if half_angle > pitch:
        raise ConfigError(
            f"robot.mechanics.roller_radius: rollers of radius {rho:g} m span "
            f"+-{math.degrees(half_angle):.1f} deg and would overlap their row neighbours "
            f"(+-{math.degrees(pitch):.1f} deg at most for {n} rollers); use smaller rollers"
        )
    return RollerGeometry(
        radius=rho, half_length=half_length, centre_distance=r - rho, row_offset=1.05 * rho, half_angle=half_angle
    )


def _omni_rollers(params: RobotParams) -> bool:
    """Every wheel an omni wheel (rollers at 90 deg to the drive), as on the paper's ring."""
    return bool(np.all(np.abs(np.cos(roller_free_angles(params))) < 1e-12))


def _roller_inertia(mech: Mechanics, g: RollerGeometry) -> tuple[float, float]:
    """(about the roller's axis, about a perpendicular axis) through its centre."""
    m, rho, a = mech.roller_mass, g.radius, g.half_length
    if mech.roller_shape == "ellipsoid":  # solid spheroid, semi-axes (rho, rho, a)
        return 2.0 * m * rho**2 / 5.0, m * (rho**2 + a**2) / 5.0
    length = 2.0 * a + 2.0 * rho  # capsule taken as a solid cylinder of its full length
    return m * rho**2 / 2.0, m * (3.0 * rho**2 + length**2) / 12.0


def _hub(params: RobotParams, g: RollerGeometry) -> tuple[float, float]:
    """Hub radius and half-width (a disc inside the rollers)."""
    # the two rows of an omni wheel are 2 row_offset apart; a mecanum wheel's one row as wide as theirs would be
    return max(params.r - 2.2 * g.radius, 0.3 * params.r), 2.0 * g.row_offset if g.row_offset > 0 else 2.1 * g.radius


def wheel_inertia_about_vertical(params: RobotParams, mech: Mechanics) -> float:
    """Inertia of one wheel assembly about the vertical axis through its centre [kg m^2].

    Rollers equally spaced in each row (>= 8 per row) make the wheel's inertia isotropic in
    its plane, so this does not depend on the wheel's angle.
    """
    g = roller_geometry(params, mech)
    hub_r, hub_w = _hub(params, g)
    hub = mech.wheel_mass * (3.0 * hub_r**2 + (2.0 * hub_w) ** 2) / 12.0
    i_axis, i_perp = _roller_inertia(mech, g)
    n = mech.roller_count
    # roller k's axis is the rim tangent at angle alpha_k; the vertical makes angle alpha_k with
    # that tangent, so its own inertia about the vertical is i_axis cos^2 + i_perp sin^2, and its
    # squared distance to the vertical through the wheel centre is offset^2 + (c cos alpha)^2;
    # sums of cos^2 over the rollers of a row are half their number.
    own = n * 0.5 * (i_axis + i_perp)
    shift = n * mech.roller_mass * (g.row_offset**2 + 0.5 * g.centre_distance**2)
    return hub + own + shift


def chassis_inertia(params: RobotParams, mech: Mechanics) -> tuple[float, float]:
    """Mass and vertical inertia left for the chassis; :class:`ConfigError` if the wheels take too much."""
    n = params.n_wheels
    wheels = n * mech.wheel_assembly_mass()
    m_c = params.M - wheels
    if m_c <= 0.1 * params.M:
        raise ConfigError(
            f"robot.mechanics: {n} wheels of {mech.wheel_assembly_mass():g} kg (wheel_mass + "
            f"roller_count * roller_mass) leave {m_c:g} kg of M = {params.M:g} kg for the chassis; "
            "lighter wheels or rollers are needed (at least 10 % of M for the chassis)"
        )
    centres, _ = wheel_layout(params)
    arms = float(np.sum(centres**2))  # sum of the wheels' squared distances to the centre
    j_c = params.J - n * wheel_inertia_about_vertical(params, mech) - mech.wheel_assembly_mass() * arms
    if j_c <= 0.05 * params.J:
        raise ConfigError(
            f"robot.mechanics: the wheels alone have {params.J - j_c:g} kg m^2 of vertical inertia, "
            f"J = {params.J:g} kg m^2; lighter wheels or rollers are needed"
        )
    return m_c, j_c


def _f(v: float) -> str:
    return f"{v:.10g}"


def _vec(v: Any) -> str:
    return " ".join(_f(float(x)) for x in v)


def robot_mjcf(params: RobotParams, mech: Mechanics | None = None) -> str:
    """The robot's MJCF as a string (``robot.xml``): open it with ``python -m mujoco.viewer --mjcf robot.xml``."""
    mech = Mechanics() if mech is None else mech
    if not isinstance(params, RobotParams):
        raise ConfigError(f"params must be a RobotParams, got {type(params).__name__}")
    if not isinstance(mech, Mechanics):
        raise ConfigError(f"mechanics must be a Mechanics, got {type(mech).__name__}")
    g = roller_geometry(params, mech)
    m_c, j_c = chassis_inertia(params, mech)
    r, n = params.r, mech.roller_count
    n_wheels = params.n_wheels
    radii = params.wheels.per_wheel("r", params.r)
    for j, rj in enumerate(radii):
        if rj != params.r:
            raise ConfigError(
                f"robot.wheels[{j}].r: the MuJoCo robot has one wheel radius (robot r = {params.r:g} m), got {rj:g}"
            )
    damping, frictionloss = (
        joint_friction(params) if mech.bearing_friction else (np.zeros(n_wheels), np.zeros(n_wheels))
    )
    centres, drives = wheel_layout(params)
    free = roller_free_angles(params)
    gears = params.wheels.per_wheel("l", params.l)
    torque_constants = params.wheels.per_wheel("Kt", params.Kt)
    resistances = params.wheels.per_wheel("R", params.R)
    reach = params.d if params.layout is None else float(np.max(np.hypot(centres[:, 0], centres[:, 1])))
    hub_r, hub_w = _hub(params, g)
    i_axis, i_perp = _roller_inertia(mech, g)
    hub_axis = mech.wheel_mass * hub_r**2 / 2.0
    hub_perp = mech.wheel_mass * (3.0 * hub_r**2 + (2.0 * hub_w) ** 2) / 12.0
    plate = 0.02  # chassis plate thickness for its horizontal inertia [m]
    i_c_horizontal = 0.5 * j_c + m_c * plate**2 / 12.0  # a plate: Ixx + Iyy >= Izz holds
    com_z = mech.chassis_height - r  # the body frame sits at the wheel axles
    mu = mech.ground_friction
    lines = [
        '<mujoco model="omnilpv four-wheeled omnidirectional robot">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(mech.timestep)}" integrator="implicitfast" gravity="0 0 {-GRAVITY}" '
        'cone="elliptic"/>',
        '  <visual><global offwidth="1280" offheight="720"/></visual>',
        "  <asset>",
        '    <texture name="grid" type="2d" builtin="checker" rgb1=".25 .3 .35" rgb2=".35 .4 .45" '
        'width="512" height="512"/>',
        '    <material name="grid" texture="grid" texrepeat="8 8" texuniform="true"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light pos="0 0 4" dir="0 0 -1" directional="true"/>',
        f'    <geom name="floor" type="plane" size="20 20 0.1" material="grid" contype="0" conaffinity="1" '
        f'friction="{_f(mu)} 0.005 0.0001" condim="3"/>',
        f'    <body name="chassis" pos="0 0 {_f(r)}">',
        '      <freejoint name="root"/>',
        f'      <inertial pos="0 0 {_f(com_z)}" mass="{_f(m_c)}" '
        f'diaginertia="{_f(i_c_horizontal)} {_f(i_c_horizontal)} {_f(j_c)}"/>',
        f'      <geom name="plate" type="cylinder" size="{_f(reach - 2.2 * hub_w)} {_f(plate / 2)}" '
        f'pos="0 0 {_f(com_z)}" rgba=".8 .5 .2 1" contype="0" conaffinity="0" mass="0"/>',
        f'      <geom name="front" type="box" size="{_f(0.3 * reach)} 0.004 0.002" '
        f'pos="{_f(0.5 * reach)} 0 {_f(com_z + plate / 2 + 0.002)}" rgba=".9 .1 .1 1" contype="0" '
        'conaffinity="0" mass="0"/>',
    ]
    for j in range(n_wheels):
        cx, cy = centres[j]
        dx, dy = drives[j]
        # local x: the hinge axis, the drive direction turned by +90 deg (inward radial on the paper's ring),
        # local y: the drive direction, z = x cross y (down)
        xyaxes = _vec([-dy, dx, 0.0, dx, dy, 0.0])
        # the rollers' axes at the contact are normal to the free-rolling direction (docs/theory/identification.md,
        # "The MJCF"): the rim tangent for an omni wheel, tilted towards the hinge axis for a mecanum wheel
        sf, cf = math.sin(free[j]), math.cos(free[j])
        omni = abs(cf) < 1e-12
        lines += [
            f'      <body name="wheel{j}" pos="{_f(cx)} {_f(cy)} 0" xyaxes="{xyaxes}">',
            f'        <joint name="wheel{j}" type="hinge" axis="1 0 0" damping="{_f(damping[j])}" '
            f'frictionloss="{_f(frictionloss[j])}" armature="0"/>',
            f'        <inertial pos="0 0 0" mass="{_f(mech.wheel_mass)}" '
            f'diaginertia="{_f(hub_axis)} {_f(hub_perp)} {_f(hub_perp)}"/>',
            f'        <geom name="hub{j}" type="cylinder" size="{_f(hub_r)} {_f(hub_w)}" zaxis="1 0 0" '
            'rgba=".3 .3 .3 1" contype="0" conaffinity="0" mass="0"/>',
        ]
        for k in range(n):
            alpha = 2.0 * math.pi * k / n
            ca, sa = math.cos(alpha), math.sin(alpha)
            # omni: two staggered rows; mecanum: one row of tilted rollers (rollers never collide with each other)
            offset = (g.row_offset if k % 2 == 0 else -g.row_offset) if omni else 0.0
            pos = _vec([offset, g.centre_distance * ca, g.centre_distance * sa])
            # roller frame: y radial outward, z its hinge axis (sin(free) t + cos(free) x with t the rim's tangent
            # (0, -sa, ca) and x the wheel axis), x = y cross z
            if omni:
                axes = _vec([1.0, 0.0, 0.0, 0.0, ca, sa])
            else:
                axes = _vec([sf, cf * sa, -cf * ca, 0.0, ca, sa])
            if mech.roller_shape == "ellipsoid":
                shape = f'type="ellipsoid" size="{_f(g.radius)} {_f(g.radius)} {_f(g.half_length)}"'
            else:
                shape = f'type="capsule" size="{_f(g.radius)} {_f(g.half_length)}"'
            lines += [
                f'        <body name="roller{j}_{k}" pos="{pos}" xyaxes="{axes}">',
                f'          <joint name="roller{j}_{k}" type="hinge" axis="0 0 1" '
                f'damping="{_f(mech.roller_damping)}" armature="1e-7"/>',
                f'          <inertial pos="0 0 0" mass="{_f(mech.roller_mass)}" '
                f'diaginertia="{_f(i_perp)} {_f(i_perp)} {_f(i_axis)}"/>',
                f'          <geom {shape} contype="1" conaffinity="0" condim="3" friction="{_f(mu)} 0.005 0.0001" '
                f'solref="{_f(mech.contact_timeconst)} 1" solimp="0.99 0.999 0.0005" '
                f'rgba="{".1 .1 .1 1" if k % 2 == 0 else ".5 .5 .5 1"}" mass="0"/>',
                "        </body>",
            ]
        lines.append("      </body>")
    lines += ["    </body>", "  </worldbody>", "  <actuator>"]
    for j in range(n_wheels):
        kt, res = float(torque_constants[j]), float(resistances[j])
        lines.append(
            f'    <general name="motor{j}" joint="wheel{j}" gear="{_f(gears[j])}" ctrlrange="{_f(-params.u_max)} '
            f'{_f(params.u_max)}" gaintype="fixed" gainprm="{_f(kt / res)}" biastype="affine" '
            f'biasprm="0 0 {_f(-(kt**2) / res)}"/>'
        )
    lines += ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)
