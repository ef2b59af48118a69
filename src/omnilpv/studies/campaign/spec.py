"""The campaign spec: a TOML file of a design, trajectories and the distributions of what a real robot changes, each
table declared once (:mod:`omnilpv.schema`) with the experiment's declarations for the quantities an experiment
file shares, so a value refused in one is refused in the other (the format, with an example:
docs/tutorials/campaigns.md, "Write a spec").
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from ...control.design import Design, is_paper_model
from ...errors import ConfigError
from ...estimation.observer import LPVObserver
from ...estimation.sensors import GYRO, POSE, Gyro, PoseSensor
from ...fault.campaign_faults import FAULT_OPTION_FIELDS, FAULT_OPTIONS, parse_fault_options
from ...io import file_sha256, read_toml
from ...robot.params import RobotParams
from ...robot.trajectory import is_file_name
from ...robot.trajectory_io import trajectory_from_dict
from ...schema import (
    DURATION,
    FAULT_TIME,
    INITIAL_STATE,
    PROBABILITY,
    RATE,
    STATE_LIMITS,
    STATE_UNITS,
    Field,
    Table,
)
from ...sim.compiled_sensing import SplitmixSensors
from ...sim.simulate import check_rate, sample_count
from ...sim.timing import TIMING_LIMITS, Timing
from ..experiment import CHECKS, DESIGN, Experiment

__all__ = [
    "CampaignSpec",
    "PARAM_NAMES",
    "STATE_NAMES",
    "chunk_runs",
    "SPEC",
    "SECTIONS",
    "SENSORS",
    "sensors_of",
    "observer_of",
    "timing_of",
]

PARAM_NAMES = ("Kt", "l", "r", "R", "M", "d", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")
STATE_NAMES = ("x", "vx", "y", "vy", "theta", "omega")


def _parameters(what: str, names: Any) -> tuple[str, ...]:
    if names == "all":
        return PARAM_NAMES
    if not isinstance(names, list) or not names or any(not isinstance(n, str) or n not in PARAM_NAMES for n in names):
        raise ConfigError(f'{what} must be "all" or a list of {PARAM_NAMES}, got {names!r}')
    return tuple(names)


def _within_state(what: str, values: Any) -> tuple[float, ...]:
    """Six numbers >= 0, each at most the largest magnitude of its state (:data:`STATE_LIMITS`)."""
    out = Field("numbers", minimum=0.0, length=6).parse(what, values)
    if any(v > hi for v, hi in zip(out, STATE_LIMITS, strict=True)):
        limits = ", ".join(f"{v:g}" for v in STATE_LIMITS)
        raise ConfigError(f"{what} must be within ({limits}) {STATE_UNITS}, got {values!r}")
    return out


def _design(what: str, table: Any) -> dict[str, Any]:
    """``[design]``: an experiment's ``[design]`` table (checked now, designed later), or ``design_file``."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{what} must be a table")
    if "design_file" in table:
        if not is_file_name(table["design_file"]):
            raise ConfigError(f"{what} design_file must be a file name, got {table['design_file']!r}")
        if len(table) > 1:
            raise ConfigError(f"{what} design_file excludes the other design keys")
    else:
        DESIGN.parse(table, where=what)
    return dict(table)


def _trajectories(what: str, value: Any) -> tuple[dict[str, Any], ...]:
    tables = [value] if isinstance(value, Mapping) else value
    if not isinstance(tables, list) or not tables or not all(isinstance(t, Mapping) for t in tables):
        raise ConfigError(f"{what}: [trajectory] must be a table and [[trajectories]] a list of tables")
    return tuple(dict(t) for t in tables)


#: ``[uncertainty]``.
UNCERTAINTY = Table(
    {
        "levels": Field("numbers", minimum=0.0, maximum=0.5, default=(0.1,), doc="relative spread, drawn per run"),
        "distribution": Field("choice", choices=("uniform", "normal"), default="uniform"),
        "parameters": Field("custom", parse_with=_parameters, default=PARAM_NAMES, expects='"all" or a list of names'),
    }
)
#: ``[initial_state]``: a mean and a uniform spread; every drawn state stays within :data:`STATE_LIMITS`.
INITIAL = Table(
    {
        "mean": INITIAL_STATE,
        "spread": Field("custom", parse_with=_within_state, default=(0.0,) * 6, expects="6 numbers >= 0"),
    }
)
#: ``[noise]``: standard deviations of the measurement of each state, and their multipliers drawn per run.
NOISE = Table(
    {
        "std": Field("custom", parse_with=_within_state, default=(0.0,) * 6, expects="6 numbers >= 0"),
        "levels": Field("numbers", minimum=0.0, maximum=100.0, default=(1.0,)),
    }
)
#: ``[rates]``: the controller rates (the range of an experiment's rate).
RATES = Table({"values": RATE.many(default=(RATE.default,))})
#: ``[delay]``: input delays [samples].
DELAY = Table({"samples": Field("numbers", minimum=0, maximum=10_000, integer=True, default=(0,))})
#: ``[timing]``: the controller hardware's values (:class:`omnilpv.sim.timing.Timing`), one of each list drawn per run.
TIMING = Table(
    {
        "jitter": Field("numbers", minimum=0.0, maximum=TIMING_LIMITS["jitter"][1], default=(0.0,)),
        "compute_delay": Field("numbers", minimum=0.0, maximum=TIMING_LIMITS["compute_delay"][1], default=(0.0,)),
        "pwm_bits": Field("numbers", minimum=0, maximum=TIMING_LIMITS["pwm_bits"][1], integer=True, default=(0,)),
        "battery_level": Field(
            "numbers", minimum=TIMING_LIMITS["battery_level"][0], maximum=1.0, default=(1.0,), doc="of u_max"
        ),
        "battery_resistance": Field(
            "numbers", minimum=0.0, maximum=TIMING_LIMITS["battery_resistance"][1], default=(0.0,), unit="Ohm"
        ),
    }
)
#: ``[sensors]``: the LPV observer's ``sigma`` and ``omega_max`` (one observer for the campaign, designed for the
#: design's robot), and ``[sensors.gyro]`` / ``[sensors.pose]``: each field of :class:`~omnilpv.estimation.Gyro`
#: and :class:`~omnilpv.estimation.PoseSensor` as a list of values, one drawn per run (the realistic sensors'
#: values by default).
SENSORS = Table(
    {
        "observer_sigma": Field(
            "number", minimum=0.0, exclusive=True, maximum=1e4, unit="1/s", default=2.0, doc="certified decay rate"
        ),
        "observer_omega_max": Field(
            "number", minimum=0.0, maximum=1e4, unit="rad/s", default=5.0, doc="spin the certificate covers"
        ),
        "gyro": Field("table", table=Table({k: f.many(default=(getattr(Gyro(), k),)) for k, f in GYRO.fields.items()})),
        "pose": Field(
            "table", table=Table({k: f.many(default=(getattr(PoseSensor(), k),)) for k, f in POSE.fields.items()})
        ),
    }
)
#: ``[faults]``: the legacy effectiveness faults of the batch kernel, and :data:`FAULT_OPTIONS`.
FAULTS = Table(
    {
        "probability": PROBABILITY,
        "stuck_probability": PROBABILITY,
        "effectiveness": Field("numbers", minimum=0.0, maximum=1.0, length=2, pair=True, default=(0.5, 0.5)),
        "time": FAULT_TIME.many(length=2, pair=True, default=(0.0, 0.0)),
        **FAULT_OPTIONS.fields,
    }
)
#: The top level of a campaign spec.
SPEC = Table(
    {
        "seed": Field("count", minimum=0, maximum=2**63 - 1, default=0),
        "runs": Field("count", minimum=1, maximum=10_000_000, default=100),
        "chunk_size": Field("count", minimum=1, maximum=100_000, default=100),
        "success_threshold_m": Field("number", minimum=1e-9, maximum=STATE_LIMITS[0], unit="m", default=0.05),
        "duration": DURATION,
        "design": Field("custom", parse_with=_design, expects="a table"),
        "trajectory": Field("custom", parse_with=_trajectories, expects="a table"),
        "trajectories": Field("custom", parse_with=_trajectories, expects="a list of tables"),
        "uncertainty": Field("table", table=UNCERTAINTY),
        "initial_state": Field("table", table=INITIAL),
        "noise": Field("table", table=NOISE),
        "rates": Field("table", table=RATES),
        "delay": Field("table", table=DELAY),
        "timing": Field("table", table=TIMING),
        "sensors": Field("table", table=SENSORS),
        "faults": Field("table", table=FAULTS),
        "checks": Field("table", table=CHECKS),
        "plant": Field("choice", choices=("model", "mujoco"), default="model"),
        "mechanics": Field("table"),
    }
)
#: Each table of :data:`SPEC`, and the spec's field of each of its keys.
SECTIONS: dict[str, tuple[Table, dict[str, str]]] = {
    "uncertainty": (UNCERTAINTY, {"levels": "levels", "distribution": "distribution", "parameters": "parameters"}),
    "initial_state": (INITIAL, {"mean": "state_mean", "spread": "state_spread"}),
    "noise": (NOISE, {"std": "noise_std", "levels": "noise_levels"}),
    "rates": (RATES, {"values": "rates"}),
    "delay": (DELAY, {"samples": "delays"}),
    "timing": (
        TIMING,
        {
            "jitter": "timing_jitter",
            "compute_delay": "timing_compute_delay",
            "pwm_bits": "timing_pwm_bits",
            "battery_level": "timing_battery_level",
            "battery_resistance": "timing_battery_resistance",
        },
    ),
    "faults": (
        FAULTS,
        {
            "probability": "fault_probability",
            "stuck_probability": "stuck_probability",
            "effectiveness": "effectiveness",
            "time": "fault_time",
            **FAULT_OPTION_FIELDS,
        },
    ),
}
_F = {
    name: table.fields[key] for table, names in SECTIONS.values() for key, name in names.items()
}  # the spec's fields by name


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign; :meth:`from_toml` reads one (see the module docstring); defaults are the tables'."""

    seed: int = SPEC.fields["seed"].default
    runs: int = SPEC.fields["runs"].default
    chunk_size: int = SPEC.fields["chunk_size"].default
    success_threshold_m: float = SPEC.fields["success_threshold_m"].default
    duration: float = DURATION.default
    design: dict[str, Any] = field(default_factory=dict)
    trajectories: tuple[dict[str, Any], ...] = ({"kind": "circle"},)
    levels: tuple[float, ...] = _F["levels"].default
    distribution: str = _F["distribution"].default
    parameters: tuple[str, ...] = _F["parameters"].default
    state_mean: tuple[float, ...] = _F["state_mean"].default
    state_spread: tuple[float, ...] = _F["state_spread"].default
    noise_std: tuple[float, ...] = _F["noise_std"].default
    noise_levels: tuple[float, ...] = _F["noise_levels"].default
    rates: tuple[float, ...] = _F["rates"].default
    delays: tuple[int, ...] = _F["delays"].default
    timing_jitter: tuple[float, ...] = _F["timing_jitter"].default
    timing_compute_delay: tuple[float, ...] = _F["timing_compute_delay"].default
    timing_pwm_bits: tuple[int, ...] = _F["timing_pwm_bits"].default
    timing_battery_level: tuple[float, ...] = _F["timing_battery_level"].default
    timing_battery_resistance: tuple[float, ...] = _F["timing_battery_resistance"].default
    fault_probability: float = _F["fault_probability"].default
    stuck_probability: float = _F["stuck_probability"].default
    effectiveness: tuple[float, float] = _F["effectiveness"].default
    fault_time: tuple[float, float] = _F["fault_time"].default
    fault_kinds: tuple[str, ...] = _F["fault_kinds"].default
    stuck_voltage: tuple[float, float] = _F["stuck_voltage"].default
    fault_ramp: tuple[float, float] = _F["fault_ramp"].default
    ftc: bool = _F["ftc"].default
    false_alarm_rate: float = _F["false_alarm_rate"].default
    detector_model_uncertainty: float = _F["detector_model_uncertainty"].default
    checks: dict[str, bool] = field(default_factory=dict)
    sensors: dict[str, Any] = field(default_factory=dict)  # [sensors], filled with its defaults; {}: none
    plant: str = SPEC.fields["plant"].default  # or "mujoco": every run on the MuJoCo robot built with ``mechanics``
    mechanics: dict[str, Any] = field(default_factory=dict)
    base_dir: str = "."

    @classmethod
    def from_toml(cls, path: str | Path) -> CampaignSpec:
        path = Path(path)
        return cls.from_dict(
            read_toml(path, "campaign spec"), source=f"campaign spec {str(path)!r}", base_dir=path.parent
        )

    @classmethod
    def from_dict(
        cls, data: Mapping[str, Any], *, source: str = "campaign spec", base_dir: Path | None = None
    ) -> CampaignSpec:
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a table")
        if "trajectory" in data and "trajectories" in data:
            raise ConfigError(f"{source}: give [trajectory] or [[trajectories]], not both")
        top = SPEC.parse(
            data,
            where=source,
            name_of=lambda key: (
                f"{source}: [{key}]"
                if SPEC.fields[key].kind == "table" or key == "design"
                else (source if key in ("trajectory", "trajectories") else f"{source}: {key}")
            ),
        )
        kw: dict[str, Any] = {"base_dir": str(base_dir or ".")}
        kw.update({k: top[k] for k in ("seed", "runs", "chunk_size", "success_threshold_m", "duration") if k in top})
        for section, (_, names) in SECTIONS.items():
            if section != "faults":
                kw.update({names[key]: value for key, value in top.get(section, {}).items()})
        faults = top.get("faults", {})
        kw.update({SECTIONS["faults"][1][k]: v for k, v in faults.items() if k not in FAULT_OPTIONS.fields})
        kw.update(parse_fault_options(source, data.get("faults", {}), delays=kw.get("delays", (0,))))
        kw["delays"] = tuple(int(v) for v in kw.get("delays", (0,)))
        _check_timing(source, kw, data)
        if "sensors" in top:
            kw["sensors"] = _sensors(source, top["sensors"], kw, data)
        if "initial_state" in top:  # every drawn state is one an experiment file takes
            mean = kw.get("state_mean", INITIAL_STATE.default)
            spread = kw.get("state_spread", INITIAL.fields["spread"].default)
            if any(abs(m) + s > hi for m, s, hi in zip(mean, spread, STATE_LIMITS, strict=True)):
                limits = ", ".join(f"{v:g}" for v in STATE_LIMITS)
                raise ConfigError(
                    f"{source}: [initial_state] mean +- spread must stay within +-({limits}) {STATE_UNITS}, "
                    f"got mean {list(mean)} and spread {list(spread)}"
                )
        # files are found from the spec file's folder and stored absolute: a resume from another
        # current directory reads the same files (and their checksums say whether they changed)
        base = Path(os.path.abspath(base_dir or "."))
        kw["design"] = dict(top.get("design", {}))
        if "design_file" in kw["design"]:
            kw["design"]["design_file"] = os.path.abspath(base / kw["design"]["design_file"])
        trajs = top.get("trajectories", top.get("trajectory", ({"kind": "circle"},)))
        kw["trajectories"] = tuple(
            {**t, "path": os.path.abspath(base / t["path"])}
            if t.get("kind") == "csv" and is_file_name(t.get("path"))
            else dict(t)
            for t in trajs
        )
        kw["checks"] = top.get("checks", {})
        _parse_plant(source, data, kw)
        return cls(**kw)

    def make_trajectory(self, index: int = 0):
        """Trajectory number ``index`` of the campaign (runs draw one each)."""

        return trajectory_from_dict(self.trajectories[index], base_dir=Path(self.base_dir))

    def check(self) -> None:
        """Build every trajectory once, so a bad one fails before any work is sent out."""
        for k in range(len(self.trajectories)):
            self.make_trajectory(k)

    def check_runs(self, design: Design) -> None:
        """Refuse what would make every chunk fail: a rate the design does not accept, a run
        longer than one call allows, a trajectory that ``omnilpv run`` refuses (its [checks])."""
        for rate in self.rates:
            try:
                check_rate(design, rate)
                sample_count(self.duration, rate)
            except ConfigError as exc:
                raise ConfigError(f"campaign spec: [rates] values: {exc}") from None
        if not is_paper_model(design.params):  # a base of its own: its compiled loops take faults, timing, ftc
            for given, what in ((bool(self.sensors), "[sensors]"),):
                if given:
                    raise ConfigError(
                        f"campaign spec: {what} runs on the paper's ring for now; the design is for a base of its own "
                        f"({design.params.n_wheels} wheels): remove it"
                    )
        u_max = design.params.u_max
        if "stuck" in self.fault_kinds and max(map(abs, self.stuck_voltage)) > u_max:
            # as a [[faults]] table of an experiment: a stuck wheel holds at most the saturation
            low, high = self.stuck_voltage
            raise ConfigError(
                f"campaign spec: [faults] stuck_voltage = [{low:g}, {high:g}] V is beyond the saturation "
                f"+-{u_max:g} V of the design's robot"
            )
        omega_max = self.design.get("omega_max")
        checks: dict[str, Any] = self.checks  # keyword arguments of Experiment: its bool check switches
        for k in range(len(self.trajectories)):
            name = "[trajectory]" if len(self.trajectories) == 1 else f"[[trajectories]] number {k}"
            Experiment(
                params=design.params,
                trajectory=self.make_trajectory(k),
                duration=self.duration,
                omega_max=omega_max,
                source=f"campaign spec: {name}",
                **checks,
            ).check()

    def inputs(self) -> dict[str, dict[str, str]]:
        """The files the rows depend on, with their SHA-256: ``design_file`` and CSV trajectories."""
        found = {}
        if "design_file" in self.design:
            found["design_file"] = self.design["design_file"]
        for k, t in enumerate(self.trajectories):
            if t.get("kind") == "csv" and is_file_name(t.get("path")):
                found[f"trajectories[{k}].path"] = t["path"]
        return {
            name: {"path": str(path), "sha256": file_sha256(path, f"campaign input {name}")}
            for name, path in found.items()
        }

    def identity(self) -> dict[str, Any]:
        """What the rows depend on, without where files are: paths become the input's name
        (their contents are compared through :meth:`inputs`)."""
        d = self.to_dict()
        del d["base_dir"]
        if not d["sensors"]:
            del d["sensors"]  # a spec without [sensors] keeps the identity it always had
        d["design"] = {k: ("<input design_file>" if k == "design_file" else v) for k, v in d["design"].items()}
        d["trajectories"] = [
            {**t, "path": f"<input trajectories[{k}].path>"} if t.get("kind") == "csv" else t
            for k, t in enumerate(d["trajectories"])
        ]
        return json.loads(json.dumps(d, default=list))

    def make_design(self):
        """Load ``design_file`` (certified again) or design from the [design] table."""

        spec = dict(self.design)
        if "design_file" in spec:
            if len(spec) > 1:
                raise ConfigError("[design] design_file excludes the other design keys")
            return Design.load(spec["design_file"])
        exp = Experiment.from_dict(
            {"design": spec, "trajectory": self.trajectories[0], "simulation": {"duration": self.duration}},
            base_dir=Path(self.base_dir),
            source="campaign [design]",
        )
        return exp.make_design()

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.runs / self.chunk_size)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_stored(cls, stored: Any, *, source: str) -> CampaignSpec:
        """The spec as :meth:`to_dict` wrote it to ``spec.json`` (lists become tuples again)."""
        names = {f.name for f in fields(cls)}
        if not isinstance(stored, dict) or not set(stored) <= names:
            raise ConfigError(f"{source}: its spec is not a campaign spec of this omnilpv version")
        try:
            kw: dict[str, Any] = {
                k: (tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v)
                for k, v in stored.items()
            }
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: its spec cannot be read ({exc})") from None


def _check_timing(source: str, kw: dict[str, Any], data: Mapping[str, Any]) -> None:
    """Every value of ``[timing]`` is one a :class:`Timing` takes; the table goes with the model plant, without ftc."""
    kw["timing_pwm_bits"] = tuple(int(v) for v in kw.get("timing_pwm_bits", (0,)))
    if 1 in kw["timing_pwm_bits"]:
        raise ConfigError(f"{source}: [timing] pwm_bits must be 0 (ideal) or in [2, 24], got 1")
    if "timing" in data and kw.get("ftc"):
        raise ConfigError(
            f"{source}: [timing] runs without [faults] ftc (the fault-tolerant loop is ideal); remove one"
        )
    if "timing" in data and data.get("plant", "model") == "mujoco":
        raise ConfigError(f'{source}: plant = "mujoco" runs without [timing]; remove it')


def _sensors(source: str, table: Mapping[str, Any], kw: Mapping[str, Any], data: Mapping[str, Any]) -> dict[str, Any]:
    """``[sensors]`` with every default filled in (lists, for ``spec.json``); the table goes with the model plant,
    the ideal timing, no ftc and no full-state ``[noise]`` (the sensors are the noise)."""
    for present, why in (
        (data.get("plant", "model") == "mujoco", 'plant = "mujoco" (its sensors are its own)'),
        ("timing" in data, "[timing] (the compiled sensing kernel runs on the ideal hardware)"),
        (bool(kw.get("ftc")), "[faults] ftc (the fault-tolerant loop reads the state)"),
        (any(v > 0 for v in kw.get("noise_std", ())), "a [noise] std (the noise of the full-state measurement)"),
    ):
        if present:
            raise ConfigError(f"{source}: [sensors] runs without {why}; remove one")
    out: dict[str, Any] = {k: table.get(k, SENSORS.fields[k].default) for k in ("observer_sigma", "observer_omega_max")}
    for part in ("gyro", "pose"):
        fields_ = SENSORS.fields[part].table
        assert fields_ is not None
        given = table.get(part, {})
        out[part] = {k: list(given.get(k, f.default)) for k, f in fields_.fields.items()}
    return out


def sensors_of(spec: CampaignSpec, d: Mapping[str, Any]) -> Any:
    """The sensors of a drawn run (:func:`omnilpv.studies.campaign.draws.draw_run`), for the compiled kernel."""
    return SplitmixSensors(
        Gyro(**{k: d[f"gyro_{k}"] for k in spec.sensors["gyro"]}),
        PoseSensor(**{k: d[f"pose_{k}"] for k in spec.sensors["pose"]}),
    )


@functools.lru_cache(maxsize=4)
def _observer(robot: str, sigma: float, omega_max: float) -> LPVObserver:
    return LPVObserver(RobotParams.from_mapping(json.loads(robot)), sigma=sigma, omega_max=omega_max)


def observer_of(spec: CampaignSpec, design: Design) -> LPVObserver | None:
    """The campaign's LPV observer, for the design's robot (None without ``[sensors]``); one synthesis per
    process and design."""
    if not spec.sensors:
        return None
    robot = json.dumps(design.params.to_dict(), sort_keys=True)
    return _observer(robot, float(spec.sensors["observer_sigma"]), float(spec.sensors["observer_omega_max"]))


def timing_of(d: Mapping[str, Any]) -> Timing:
    """The :class:`Timing` of a drawn run (:func:`omnilpv.studies.campaign.draws.draw_run`)."""
    return Timing(
        jitter=d["jitter"],
        compute_delay=d["compute_delay"],
        pwm_bits=d["pwm_bits"],
        battery_level=d["battery_level"],
        battery_resistance=d["battery_resistance_ohm"],
    )


def _parse_plant(source: str, data: Mapping[str, Any], kw: dict[str, Any]) -> None:
    """``plant = "model" | "mujoco"`` and the ``[mechanics]`` table of the MuJoCo robot."""
    plant = data.get("plant", "model")
    if plant not in ("model", "mujoco"):
        raise ConfigError(f"{source}: plant must be 'model' or 'mujoco', got {plant!r}")
    mechanics = data.get("mechanics", {})
    if not isinstance(mechanics, Mapping):
        raise ConfigError(f"{source}: [mechanics] must be a table")
    if plant == "mujoco" or mechanics:
        from ...plants.mjcf import Mechanics  # MuJoCo is imported only by campaigns that use it

        Mechanics.from_mapping(mechanics, source=f"{source}: [mechanics]")
    if plant == "mujoco":
        # the MuJoCo robot takes wheel faults (WheelFault in its motor actuators) but not the batch kernel's
        # input delay or the FTC loop, which are written for the model (1)-(6)
        if any(kw.get("delays", (0,))) or kw.get("ftc"):
            raise ConfigError(f'{source}: plant = "mujoco" runs without [delay] and without [faults] ftc; remove them')
        if kw.get("fault_probability", 0.0) > 0 and not kw.get("fault_kinds"):
            raise ConfigError(
                f'{source}: plant = "mujoco" takes [faults] with kinds = [...] (the wheel fault '
                "kinds to draw), not the kernel's legacy effectiveness faults; add kinds"
            )
    kw["plant"], kw["mechanics"] = plant, dict(mechanics)


def chunk_runs(spec: CampaignSpec, chunk: int) -> range:
    return range(chunk * spec.chunk_size, min(spec.runs, (chunk + 1) * spec.chunk_size))
