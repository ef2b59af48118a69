"""Experiments as files: a TOML file names the robot, the design, the trajectory and the run (sections ``robot``,
``[design]``, ``[trajectory]``, ``[simulation]``, ``[checks]``, ``[[faults]]``, ``[sensors]``, ``[timing]``), and every unknown key is refused
with the list of allowed ones (the format, with an example: docs/guides/experiments.md).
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
from ..estimation import ExtendedKalmanFilter, SensorSuite
from ..io import read_toml
from ..lpv.regions import CirclePartition
from ..lpv.robust import LYAPUNOV_CONDITIONS
from ..robot.errormodel import ParameterUncertainty
from ..robot.feasibility import TrajectoryCheck, check_trajectory
from ..robot.params import RobotParams
from ..robot.trajectory import Circle, Trajectory
from ..robot.trajectory_io import trajectory_from_dict
from ..robot.wheel_faults import check_faults, faults_from_tables
from ..schema import DURATION, INITIAL_STATE, RATE, SUBSTEPS, Field, Table, reject_unknown
from ..sim.simulate import MAX_SAMPLES, simulate
from ..sim.timing import Timing

__all__ = [
    "Experiment",
    "trajectory_from_dict",
    "LIMITS",
    "MAX_SECTORS",
    "check_fields",
    "parse_partition",
    "DESIGN",
    "SIMULATION",
    "CHECKS",
    "FIELDS",
]

#: Most heading sectors of a partition (each sector is its own set of LMIs).
MAX_SECTORS = 64

#: ``[simulation] plant``: model (1)-(6), or the robot in MuJoCo built with ``[robot.mechanics]``.
_PLANTS = ("model", "mujoco")
_CHECK_KEYS = ("allow_saturating_feedforward", "allow_fast_rotation")

#: Largest half-widths of the error box of a saturation-aware design (a heading error beyond pi is every heading).
_ERROR_BOX_LIMITS = (1e3, 1e3, 1e3, 1e3, math.pi, 1e3)


def parse_partition(value: Any, what: str) -> Any:
    """``"symmetric"``, ``"quadrants"``, ``"single"``, ``"sectorsN"`` or an integer ``N`` in ``[3, MAX_SECTORS]``
    (a string of digits counts as ``N``); anything else is a :class:`ConfigError` naming ``what``."""
    n: Any = None
    if isinstance(value, str) and value.isdecimal():
        n = value
    elif isinstance(value, str) and value.startswith("sectors") and value[7:].isdecimal():
        n = value[7:]
    elif isinstance(value, int) and not isinstance(value, bool):
        n = value
    elif value in ("symmetric", "quadrants", "single"):
        return value
    if n is not None and len(str(n)) <= 6 and 3 <= int(n) <= MAX_SECTORS:
        return int(n)
    raise ConfigError(
        f"{what} must be 'symmetric', 'quadrants', 'single' or an integer number of sectors in [3, {MAX_SECTORS}], "
        f"got {value!r}"
    )


def _error_box(what: str, box: Any) -> tuple[float, ...]:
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
            f"{what} must be 6 numbers in [0, ({limits})] (x, vx, y, vy, "
            f"theta, omega in m, m/s, m, m/s, rad, rad/s), not all zero, got {box!r}"
        )
    return tuple(float(v) for v in box)


#: ``[design]``. The ranges are far wider than any omnidirectional robot needs, narrow enough that
#: the LMIs stay well scaled: beyond them the solver fails, so they are refused here, by name
#: (a decay rate of 1e308 is no design, it is a typo).
DESIGN = Table(
    {
        "sigma": Field("number", minimum=0.0, maximum=1000.0, unit="1/s", default=0.1, doc="LMI region Re z < -sigma"),
        "partition": Field(
            "custom",
            default="symmetric",
            parse_with=lambda what, v: parse_partition(v, what),
            expects=f"'symmetric', 'quadrants', 'single' or an integer number of sectors in [3, {MAX_SECTORS}]",
        ),
        "objective": Field("choice", choices=("guaranteed_cost", "min_gain", "feasibility"), default="guaranteed_cost"),
        "omega_max": Field(
            "number", minimum=0.0, exclusive=True, maximum=1000.0, unit="rad/s", nullable=True, doc="th2, th3 box"
        ),
        "saturation": Field("choice", choices=("ignore", "avoid", "allow"), default="ignore"),
        "error_box": Field(
            "custom", default=(1.0, 0.0, 1.0, 0.0, 0.5, 0.0), parse_with=_error_box, expects="6 half-widths"
        ),
        "heading_spread": Field("number", minimum=0.0, exclusive=True, maximum=math.pi, unit="rad", default=1.0),
        "omega_spread": Field("number", minimum=0.0, exclusive=True, maximum=1000.0, unit="rad/s", default=1.0),
        "uncertainty": Field("table", nullable=True, doc="relative half-widths by parameter name"),
        "lyapunov": Field("choice", choices=LYAPUNOV_CONDITIONS, default="common"),
    }
)
#: ``[simulation]``.
SIMULATION = Table(
    {
        "duration": DURATION,
        "rate": RATE,
        "substeps": SUBSTEPS,
        "initial_state": INITIAL_STATE,
        "plant": Field("choice", choices=_PLANTS, default="model"),
    }
)
#: ``[checks]``.
CHECKS = Table({key: Field("flag", default=False) for key in _CHECK_KEYS})
#: Every field of an experiment by name, and the table it is written in.
FIELDS: dict[str, Field] = {**DESIGN.fields, **SIMULATION.fields, **CHECKS.fields}
FIELDS_TABLE = Table(FIELDS)
_SECTIONS = {"robot", "design", "trajectory", "simulation", "checks", "faults", "sensors", "timing"}

#: Ranges of an experiment's numbers, ``name: (minimum, minimum excluded, maximum, unit)`` (from the tables).
LIMITS: dict[str, tuple[float, bool, float, str]] = {
    key: FIELDS[key].range  # type: ignore[misc]
    for key in ("sigma", "omega_max", "heading_spread", "omega_spread", "duration", "rate")
}


def _check_samples(duration: Any, rate: Any, names: str) -> None:
    """``duration * rate`` between 1 and :data:`MAX_SAMPLES`; ``names`` says how they were written."""
    if duration is not None and rate is not None and not 1 <= round(duration * rate) <= MAX_SAMPLES:
        raise ConfigError(
            f"{names} must give between 1 and {MAX_SAMPLES} "
            f"controller samples, got {duration:g} s * {rate:g} Hz = {duration * rate:g}"
        )


def check_fields(values: Mapping[str, Any], name_of: Any) -> None:
    """Check the numbers of :data:`LIMITS` given in ``values`` (``None``: not given, as an option left
    out) and ``duration * rate``; ``name_of(key)`` is how the user wrote the field (``"--rate"``)."""
    for key in LIMITS:
        if values.get(key) is not None:
            FIELDS[key].parse(name_of(key), values[key])
    _check_samples(values.get("duration"), values.get("rate"), f"{name_of('duration')} * {name_of('rate')}")


@dataclass(frozen=True, eq=False)
class Experiment:
    """A whole run described by a TOML file (see the module docstring)."""

    # the defaults are the tables' (DESIGN, SIMULATION, CHECKS): declared once, there
    params: RobotParams = field(default_factory=RobotParams.paper)
    sigma: float = FIELDS["sigma"].default
    partition: Any = FIELDS["partition"].default
    objective: str = FIELDS["objective"].default
    omega_max: float | None = FIELDS["omega_max"].default
    saturation: str = FIELDS["saturation"].default
    error_box: tuple[float, ...] = FIELDS["error_box"].default
    heading_spread: float = FIELDS["heading_spread"].default
    omega_spread: float = FIELDS["omega_spread"].default
    trajectory: Trajectory = field(default_factory=Circle)
    duration: float = FIELDS["duration"].default
    rate: float = FIELDS["rate"].default
    substeps: int = FIELDS["substeps"].default
    initial_state: tuple[float, ...] = FIELDS["initial_state"].default
    allow_saturating_feedforward: bool = FIELDS["allow_saturating_feedforward"].default
    allow_fast_rotation: bool = FIELDS["allow_fast_rotation"].default
    source: str = "experiment"
    faults: tuple[Any, ...] = ()
    plant: str = FIELDS["plant"].default
    mechanics: Mapping[str, Any] | None = None
    """``[robot.mechanics]``: what the MuJoCo robot needs beyond Table 1 (``plant = "mujoco"``)."""
    uncertainty: Mapping[str, float] | None = FIELDS["uncertainty"].default
    """``[design.uncertainty]``: relative half-widths of Table 1 parameters or lumped coefficients."""
    lyapunov: str = FIELDS["lyapunov"].default
    """``[design] lyapunov``: the Lyapunov condition of :func:`omnilpv.design` (``"common"`` or ``"dilated"``)."""
    sensors: SensorSuite | None = None
    """``[sensors]``: what the controller reads, through :class:`~omnilpv.estimation.ExtendedKalmanFilter`
    (an empty table: :meth:`SensorSuite.realistic`); ``None``: the full state."""
    timing: Timing | None = None
    """``[timing]``: the controller hardware (:class:`~omnilpv.sim.timing.Timing`); ``None``: the ideal one."""

    def __post_init__(self) -> None:
        # an Experiment built in Python (or by the CLI, which names its options first) is checked too
        if not isinstance(self.params, RobotParams):
            raise ConfigError(f"{self.source}: params must be a RobotParams, got {type(self.params).__name__}")
        if not isinstance(self.trajectory, Trajectory):
            raise ConfigError(
                f"{self.source}: trajectory must be an omnilpv Trajectory, got {type(self.trajectory).__name__}"
            )
        values = {k: getattr(self, k) for k in FIELDS}
        if isinstance(self.partition, CirclePartition):  # a partition object of the Python API, not a table's
            del values["partition"]
        for key, value in FIELDS_TABLE.check_values(values, lambda key: f"{self.source}: {key}").items():
            object.__setattr__(self, key, value)
        _check_samples(self.duration, self.rate, f"{self.source}: duration * rate")
        if self.plant == "mujoco":  # mechanics that cannot keep M and J or close the rim: refused now, by name
            from ..plants.mjcf import Mechanics, robot_mjcf

            robot_mjcf(
                self.params, Mechanics.from_mapping(self.mechanics or {}, source=f"{self.source}: [robot.mechanics]")
            )
        if self.lyapunov != "common" and self.saturation != "ignore":
            # the certified set of a saturation-aware design is a level set of one common X
            raise ConfigError(
                f"{self.source}: [design] lyapunov = {self.lyapunov!r} does not combine with "
                f"saturation = {self.saturation!r}: the certified set needs the common X; "
                f"use lyapunov = 'common'"
            )
        if self.sensors is not None:
            if not isinstance(self.sensors, SensorSuite):
                raise ConfigError(
                    f"{self.source}: sensors must be an omnilpv.estimation.SensorSuite, got {type(self.sensors).__name__}"
                )
            if self.plant != "model":
                raise ConfigError(
                    f"{self.source}: [sensors] runs on plant = 'model' for now (the estimator's loop), "
                    f"got plant = {self.plant!r}"
                )
        if self.timing is not None:
            if not isinstance(self.timing, Timing):
                raise ConfigError(f"{self.source}: timing must be an omnilpv.Timing, got {type(self.timing).__name__}")
            if self.plant != "model":
                raise ConfigError(f"{self.source}: [timing] runs on plant = 'model', got plant = {self.plant!r}")
        if self.uncertainty is not None:  # names and widths checked now, by the table's name
            widths = ParameterUncertainty(self.params, self.uncertainty, source=f"{self.source}: [design.uncertainty]")
            object.__setattr__(self, "uncertainty", widths.to_dict())
        object.__setattr__(
            self,
            "faults",
            check_faults(
                self.faults,
                duration=self.duration,
                u_max=self.params.u_max,
                source=f"{self.source}: [[faults]]",
                n_wheels=self.params.n_wheels,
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
        reject_unknown(source, data, _SECTIONS)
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
        for section, table in (("design", DESIGN), ("simulation", SIMULATION), ("checks", CHECKS)):
            kw.update(table.parse(data.get(section, {}), where=f"{source}: [{section}]"))
        _check_samples(
            kw.get("duration", DURATION.default),
            kw.get("rate", RATE.default),
            f"{source}: [simulation] duration * [simulation] rate",
        )
        if "trajectory" in data:
            kw["trajectory"] = trajectory_from_dict(data["trajectory"], base_dir=base_dir)
        if "faults" in data:
            kw["faults"] = faults_from_tables(data["faults"], source=f"{source}: [[faults]]")
        if "sensors" in data:
            kw["sensors"] = SensorSuite.from_mapping(data["sensors"], where=f"{source}: sensors")
        if "timing" in data:
            kw["timing"] = Timing.from_mapping(data["timing"], where=f"{source}: [timing]")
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

    def make_design(self):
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
            # with [design.uncertainty]: the certified set holds for every robot of the box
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

    def run(self, design_obj, *, engine: str = "compiled"):
        """Simulate this experiment's robot, trajectory and initial state with ``design_obj``."""
        if self.plant == "mujoco":  # imported here: MuJoCo takes a second to load
            from ..plants import Mechanics, MujocoPlant

            if self.faults:
                raise ConfigError(f'{self.source}: [[faults]] are not simulated on plant = "mujoco"')
            mechanics = Mechanics.from_mapping(self.mechanics or {}, source=f"{self.source}: [robot.mechanics]")
            return simulate(
                design_obj,
                self.trajectory,
                plant=MujocoPlant(self.params, mechanics=mechanics),
                duration=self.duration,
                rate=self.rate,
                initial_state=np.array(self.initial_state),
                engine=engine,  # the API refuses an engine the plant does not run (e.g. "c")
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
            timing=self.timing,
            **self._sensing(),
        )

    def _sensing(self) -> dict[str, Any]:
        """``sensors=`` and ``estimator=`` for :func:`simulate` (none without ``[sensors]``)."""
        if self.sensors is None:
            return {}
        return {"sensors": self.sensors, "estimator": ExtendedKalmanFilter(self.params, self.sensors)}
