"""Experiments as files: a TOML file names the robot, the design, the trajectory and the run.

.. code-block:: toml

    robot = "paper"                 # or a [robot] table of Table 1 names (missing keys: the paper's)

    [design]
    sigma = 0.1                     # LMI region Re z < -sigma
    partition = "quadrants"         # or "single", or an integer number of sectors
    objective = "guaranteed_cost"   # or "min_gain", "feasibility"
    # omega_max = 5.0               # tighter box for th2, th3 [rad/s]; default omega_bar

    [trajectory]
    kind = "circle"                 # circle | lemniscate | rectangle | waypoints | csv
    radius = 2.0
    period = 20.0

    [simulation]
    duration = 20.0                 # [s]
    rate = 1000.0                   # controller rate [Hz]
    initial_state = [0, 0, 0, 0, 0, 0]

    [checks]
    allow_saturating_feedforward = false
    allow_fast_rotation = false

    [[faults]]                      # optional, one table per faulty wheel (omnilpv.robot.wheel_faults)
    wheel = 0                       # 0..3
    kind = "lost"                   # effectiveness (with gamma in [-1, 1]) | lost | stuck (with voltage) | reversed
    time = 8.0                      # onset [s], inside the run
    ramp = 0.0                      # [s] from healthy to faulty; 0: abrupt

Unknown keys anywhere are refused with the list of allowed ones.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..control.design import design
from ..control.saturation import saturation_design
from ..errors import ConfigError
from ..io import read_toml
from ..lpv.regions import CirclePartition
from ..lpv.robust import LYAPUNOV_CONDITIONS
from ..robot.errormodel import ParameterUncertainty
from ..robot.feasibility import TrajectoryCheck, check_trajectory
from ..robot.params import RobotParams
from ..robot.trajectory import Circle, Trajectory
from ..robot.trajectory_io import trajectory_from_dict
from ..robot.wheel_faults import check_faults, faults_from_tables
from ..sim.simulate import MAX_SAMPLES, simulate
from ..validate import number, state_vector

__all__ = ["Experiment", "trajectory_from_dict", "LIMITS", "MAX_SECTORS", "check_fields", "parse_partition"]

#: Physical ranges of an experiment's numbers, ``name: (minimum, minimum excluded, maximum, unit)``.
#: Far wider than any omnidirectional robot needs, narrow enough that the LMIs and the
#: simulation stay well scaled: beyond them the solver or the kernel fails, so they are
#: refused here, naming the field (a decay rate of 1e308 is no design, it is a typo).
LIMITS: dict[str, tuple[float, bool, float, str]] = {
    "sigma": (0.0, False, 1000.0, "1/s"),
    "omega_max": (0.0, True, 1000.0, "rad/s"),
    "heading_spread": (0.0, True, math.pi, "rad"),
    "omega_spread": (0.0, True, 1000.0, "rad/s"),
    "duration": (0.0, True, 1e6, "s"),
    "rate": (0.0, True, 1e6, "Hz"),
}
#: Most heading sectors of a partition (each sector is its own set of LMIs).
MAX_SECTORS = 64

_SECTIONS = {"robot", "design", "trajectory", "simulation", "checks", "faults"}
_DESIGN_KEYS = {
    "sigma",
    "partition",
    "objective",
    "omega_max",
    "saturation",
    "error_box",
    "heading_spread",
    "omega_spread",
    "uncertainty",
    "lyapunov",
}
_SIM_KEYS = {"duration", "rate", "substeps", "initial_state", "plant"}
#: ``[simulation] plant``: model (1)-(6), or the robot in MuJoCo built with ``[robot.mechanics]`` (issue 10).
_PLANTS = ("model", "mujoco")
_CHECK_KEYS = {"allow_saturating_feedforward", "allow_fast_rotation"}


def _reject_unknown(section: str, data: Mapping[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(
            f"{section}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(sorted(allowed))}"
        )


def parse_partition(value: Any, what: str) -> Any:
    """``"quadrants"``, ``"single"``, ``"sectorsN"`` or an integer ``N`` in ``[3, MAX_SECTORS]``
    (a string of digits counts as ``N``); anything else is a :class:`ConfigError` naming ``what``."""
    n: Any = None
    if isinstance(value, str) and value.isdecimal():
        n = value
    elif isinstance(value, str) and value.startswith("sectors") and value[7:].isdecimal():
        n = value[7:]
    elif isinstance(value, int) and not isinstance(value, bool):
        n = value
    elif value in ("quadrants", "single"):
        return value
    if n is not None and len(str(n)) <= 6 and 3 <= int(n) <= MAX_SECTORS:
        return int(n)
    raise ConfigError(
        f"{what} must be 'quadrants', 'single' or an integer number of sectors in [3, {MAX_SECTORS}], got {value!r}"
    )


def check_fields(values: Mapping[str, Any], name_of: Any) -> None:
    """Check the numbers of :data:`LIMITS` present in ``values`` and ``duration * rate``;
    ``name_of(key)`` is how the user wrote the field (``"--rate"``, ``"[simulation] rate"``)."""
    for key, (lo, exclusive, hi, unit) in LIMITS.items():
        if values.get(key) is not None:
            number(name_of(key), values[key], minimum=lo, exclusive=exclusive, maximum=hi, unit=unit)
    duration, rate = values.get("duration"), values.get("rate")
    if duration is not None and rate is not None and not 1 <= round(duration * rate) <= MAX_SAMPLES:
        raise ConfigError(
            f"{name_of('duration')} * {name_of('rate')} must give between 1 and {MAX_SAMPLES} "
            f"controller samples, got {duration:g} s * {rate:g} Hz = {duration * rate:g}"
        )


#: Largest magnitudes of an initial state (x, vx, y, vy, theta, omega) [m, m/s, m, m/s, rad, rad/s].
_STATE_LIMITS = (1e6, 1e3, 1e6, 1e3, 1e6, 1e4)


#: Largest half-widths of the error box of a saturation-aware design (a heading error beyond pi is every heading).
_ERROR_BOX_LIMITS = (1e3, 1e3, 1e3, 1e3, math.pi, 1e3)


def _initial_state(what: str, value: Any) -> tuple[float, ...]:
    q = state_vector(what, value)
    if np.any(np.abs(q) > _STATE_LIMITS):
        limits = ", ".join(f"{v:g}" for v in _STATE_LIMITS)
        raise ConfigError(f"{what} must be within +-({limits}) (m, m/s, m, m/s, rad, rad/s), got {value!r}")
    return tuple(float(v) for v in q)


def _check_design_section(kw: dict[str, Any], source: str) -> None:
    sections = {"duration": "simulation", "rate": "simulation"}
    check_fields(kw, lambda key: f"{source}: [{sections.get(key, 'design')}] {key}")
    if "objective" in kw and kw["objective"] not in ("guaranteed_cost", "min_gain", "feasibility"):
        raise ConfigError(
            f"{source}: [design] objective must be 'guaranteed_cost', 'min_gain' or 'feasibility', "
            f"got {kw['objective']!r}"
        )
    if "partition" in kw:
        kw["partition"] = parse_partition(kw["partition"], f"{source}: [design] partition")
    if "saturation" in kw and kw["saturation"] not in ("ignore", "avoid", "allow"):
        raise ConfigError(
            f"{source}: [design] saturation must be 'ignore', 'avoid' or 'allow', got {kw['saturation']!r}"
        )
    if "error_box" in kw:
        box = kw["error_box"]
        if (
            not isinstance(box, (list, tuple))
            or len(box) != 6
            or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= hi
                for v, hi in zip(box, _ERROR_BOX_LIMITS, strict=False)
            )
            or not any(v > 0 for v in box)
        ):
            limits = ", ".join(f"{v:g}" for v in _ERROR_BOX_LIMITS)
            raise ConfigError(
                f"{source}: [design] error_box must be 6 numbers in [0, ({limits})] (x, vx, y, vy, "
                f"theta, omega in m, m/s, m, m/s, rad, rad/s), not all zero, got {box!r}"
            )
        kw["error_box"] = tuple(float(v) for v in box)
    if "substeps" in kw:
        v = kw["substeps"]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1000:
            raise ConfigError(f"{source}: [simulation] substeps must be an integer in [1, 1000], got {v!r}")


@dataclass(frozen=True, eq=False)
class Experiment:
    """A whole run described by a TOML file (see the module docstring)."""

    params: RobotParams = field(default_factory=RobotParams.paper)
    sigma: float = 0.1
    partition: Any = "quadrants"
    objective: str = "guaranteed_cost"
    omega_max: float | None = None
    saturation: str = "ignore"
    error_box: tuple[float, ...] = (1.0, 0.0, 1.0, 0.0, 0.5, 0.0)
    heading_spread: float = 1.0
    omega_spread: float = 1.0
    trajectory: Trajectory = field(default_factory=Circle)
    duration: float = 20.0
    rate: float = 1000.0
    substeps: int = 1
    initial_state: tuple[float, ...] = (0.0,) * 6
    allow_saturating_feedforward: bool = False
    allow_fast_rotation: bool = False
    source: str = "experiment"
    faults: tuple[Any, ...] = ()
    plant: str = "model"
    mechanics: Mapping[str, Any] | None = None
    """``[robot.mechanics]``: what the MuJoCo robot needs beyond Table 1 (``plant = "mujoco"``)."""
    uncertainty: Mapping[str, float] | None = None
    """``[design.uncertainty]``: relative half-widths of Table 1 parameters or lumped coefficients (issue 12)."""
    lyapunov: str = "common"
    """``[design] lyapunov``: the Lyapunov condition of :func:`omnilpv.design` (``"common"`` or ``"dilated"``)."""

    def __post_init__(self) -> None:
        # an Experiment built in Python (or by the CLI, which names its options first) is checked too
        if not isinstance(self.params, RobotParams):
            raise ConfigError(f"{self.source}: params must be a RobotParams, got {type(self.params).__name__}")
        if not isinstance(self.trajectory, Trajectory):
            raise ConfigError(
                f"{self.source}: trajectory must be an omnilpv Trajectory, got {type(self.trajectory).__name__}"
            )
        check_fields({k: getattr(self, k) for k in LIMITS}, lambda key: f"{self.source}: {key}")
        object.__setattr__(self, "initial_state", _initial_state(f"{self.source}: initial_state", self.initial_state))
        if self.plant not in _PLANTS:
            raise ConfigError(
                f"{self.source}: [simulation] plant must be one of {', '.join(map(repr, _PLANTS))}, got {self.plant!r}"
            )
        if self.plant == "mujoco":  # mechanics that cannot keep M and J or close the rim: refused now, by name
            from ..plants.mjcf import Mechanics, robot_mjcf

            robot_mjcf(
                self.params, Mechanics.from_mapping(self.mechanics or {}, source=f"{self.source}: [robot.mechanics]")
            )
        if not isinstance(self.partition, CirclePartition):
            object.__setattr__(self, "partition", parse_partition(self.partition, f"{self.source}: partition"))
        if self.lyapunov not in LYAPUNOV_CONDITIONS:
            raise ConfigError(
                f"{self.source}: [design] lyapunov must be one of "
                f"{', '.join(map(repr, LYAPUNOV_CONDITIONS))}, got {self.lyapunov!r}"
            )
        if self.lyapunov != "common" and self.saturation != "ignore":
            # the certified set of a saturation-aware design is a level set of one common X (issue 12.3)
            raise ConfigError(
                f"{self.source}: [design] lyapunov = {self.lyapunov!r} does not combine with "
                f"saturation = {self.saturation!r}: the certified set needs the common X; "
                f"use lyapunov = 'common'"
            )
        if self.uncertainty is not None:  # names and widths checked now, by the table's name
            widths = ParameterUncertainty(self.params, self.uncertainty, source=f"{self.source}: [design.uncertainty]")
            object.__setattr__(self, "uncertainty", widths.to_dict())
        object.__setattr__(
            self,
            "faults",
            check_faults(
                self.faults, duration=self.duration, u_max=self.params.u_max, source=f"{self.source}: [[faults]]"
            ),
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> Experiment:
        path = Path(path)
        data = read_toml(path, "experiment file")
        return cls.from_dict(data, base_dir=path.parent, source=str(path))

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, base_dir: Path | None = None, source: str = "experiment"
    ) -> Experiment:
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a table at the top level")
        _reject_unknown(source, data, _SECTIONS)
        robot = data.get("robot", "paper")
        if robot == "paper":
            params = RobotParams.paper()
        elif isinstance(robot, Mapping):
            params = RobotParams.from_mapping(robot, source=f"{source}: [robot]")
        else:
            raise ConfigError(f'{source}: robot must be "paper" or a [robot] table, got {robot!r}')
        kw: dict[str, Any] = {"params": params, "source": source}
        if isinstance(robot, Mapping) and "mechanics" in robot:
            kw["mechanics"] = dict(robot["mechanics"])
        for section, allowed in (("design", _DESIGN_KEYS), ("simulation", _SIM_KEYS), ("checks", _CHECK_KEYS)):
            table = data.get(section, {})
            if not isinstance(table, Mapping):
                raise ConfigError(f"{source}: [{section}] must be a table")
            _reject_unknown(f"{source}: [{section}]", table, allowed)
            kw.update(table)
        _check_design_section(kw, source)
        for key in _CHECK_KEYS:
            if key in kw and not isinstance(kw[key], bool):
                raise ConfigError(f"{source}: [checks] {key} must be true or false, got {kw[key]!r}")
        if "initial_state" in kw:
            kw["initial_state"] = _initial_state(f"{source}: [simulation] initial_state", kw["initial_state"])
        if "trajectory" in data:
            kw["trajectory"] = trajectory_from_dict(data["trajectory"], base_dir=base_dir)
        if "faults" in data:
            kw["faults"] = faults_from_tables(data["faults"], source=f"{source}: [[faults]]")
        return cls(**kw)

    def check(self) -> TrajectoryCheck:
        """:func:`check_trajectory` for this experiment; raises unless the checks allow what it finds."""
        result = check_trajectory(self.trajectory, self.params, duration=self.duration, omega_limit=self.omega_max)
        problems = []
        if not result.voltage_ok and not self.allow_saturating_feedforward:
            problems += [p for p in result.problems() if "feedforward" in p]
        if not result.omega_ok and not self.allow_fast_rotation:
            problems += [
                p + " (set [checks] allow_fast_rotation = true to run anyway, or raise omega_max)"
                for p in result.problems()
                if "omega" in p
            ]
        if problems:
            raise ConfigError(
                f"{self.source}: trajectory refused: "
                + "; ".join(problems)
                + " ([checks] allow_saturating_feedforward = true overrides the voltage check)"
            )
        return result

    def make_design(self):  # type: ignore[no-untyped-def]
        """The paper's design (``saturation = "ignore"``) or a saturation-aware one for this trajectory;
        robust over ``[design.uncertainty]`` when it is given (either kind)."""
        if self.uncertainty is not None and self.saturation == "ignore":
            return design(
                self.params,
                sigma=self.sigma,
                partition=self.partition,
                omega_max=self.omega_max,
                uncertainty=self.uncertainty,
                trajectory=self.trajectory,
                duration=self.duration,
                heading_spread=self.heading_spread,
                omega_spread=self.omega_spread,
                lyapunov=self.lyapunov,
            )
        if self.saturation != "ignore":
            # with [design.uncertainty]: the certified set holds for every robot of the box (issue 12.3)
            return saturation_design(
                self.params,
                self.trajectory,
                mode=self.saturation,
                sigma=self.sigma,
                partition=self.partition,
                error_box=self.error_box,
                duration=self.duration,
                heading_spread=self.heading_spread,
                omega_spread=self.omega_spread,
                uncertainty=self.uncertainty,
            )

        return design(
            self.params,
            sigma=self.sigma,
            partition=self.partition,
            objective=self.objective,
            omega_max=self.omega_max,
            lyapunov=self.lyapunov,
        )

    def run(self, design_obj, *, engine: str = "compiled"):  # type: ignore[no-untyped-def]
        """Simulate this experiment's robot, trajectory and initial state with ``design_obj``."""
        if self.plant == "mujoco":  # imported here: MuJoCo takes a second to load
            from ..plants import Mechanics, MujocoPlant, simulate_mujoco

            if self.faults:
                raise ConfigError(f'{self.source}: [[faults]] are not simulated on plant = "mujoco"')
            mechanics = Mechanics.from_mapping(self.mechanics or {}, source=f"{self.source}: [robot.mechanics]")
            return simulate_mujoco(
                design_obj,
                self.trajectory,
                plant=MujocoPlant(self.params, mechanics=mechanics),
                duration=self.duration,
                rate=self.rate,
                initial_state=np.array(self.initial_state),
            )

        return simulate(
            design_obj,
            self.trajectory,
            duration=self.duration,
            rate=self.rate,
            initial_state=np.array(self.initial_state),
            plant=self.params,
            substeps=self.substeps,
            engine=engine,
            faults=self.faults,
        )  # type: ignore[arg-type]
