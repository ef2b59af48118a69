"""Robustness campaigns: thousands of closed loops on robots that are not quite the model, on Dask.

A campaign spec (TOML) names a design (a file, or a spec to design), a trajectory, and the
distributions of everything a real robot changes: plant parameters (each of Table 1 with a
relative spread, normal or uniform, at a level drawn per run), initial states, measurement
noise on each state, the controller rate, an input delay, and actuator faults. Every run's
inputs are drawn from its own seed, ``SeedSequence([seed, run])``: the same numbers whatever
the chunking and the number of workers.

Runs go in chunks (a chunk is one call of the compiled batch kernel per controller rate);
each finished chunk is written to ``runs/chunk-NNNNN.parquet`` atomically, so an interrupted
campaign resumes where it stopped, with no chunk done twice. A failing chunk is retried, then
reported in ``failed_chunks.json`` and the summary.

A campaign folder is checked before it is trusted, on resume and on rerun: ``spec.json``
stores the spec, the SHA-256 of every file the rows depend on (``design_file``, CSV paths,
resolved against the spec file's folder and stored absolute) and of the design, and a
checksum of itself; an edited or damaged ``spec.json``, another spec, a changed input file or
a replaced ``gains.json`` is refused. Every chunk carries the campaign's key in its Parquet
metadata: a chunk that is truncated, empty, unreadable, of another campaign, or not a chunk
at all (``chunk-old.parquet``) is moved to ``quarantine/``, reported, and computed again.
Everything that would make every chunk fail (a controller rate below the design's bound, a
trajectory that ``omnilpv run`` would refuse, an unreachable ``scheduler``) is refused before
the folder is touched.

.. code-block:: toml

    seed = 7
    runs = 10000
    chunk_size = 250
    success_threshold_m = 0.05     # final position error below this counts as a success
    duration = 20.0

    [design]                       # as in an experiment file, or  design_file = "gains.json"
    sigma = 0.1

    [trajectory]                   # or several [[trajectories]] tables: each run draws one
    kind = "circle"

    [uncertainty]
    levels = [0.0, 0.05, 0.1]      # relative spread of every parameter, drawn per run
    distribution = "uniform"       # or "normal" (the level is then the standard deviation)
    parameters = "all"             # or a list of names of Table 1

    [initial_state]
    mean = [0, 0, 0, 0, 0, 0]
    spread = [0.2, 0.0, 0.2, 0.0, 0.1, 0.0]   # uniform +- spread

    [noise]
    std = [0.002, 0.01, 0.002, 0.01, 0.005, 0.02]   # x, vx, y, vy, theta, omega
    levels = [0.0, 1.0]            # multipliers of std, drawn per run

    [rates]
    values = [200.0, 1000.0]       # controller rate [Hz], drawn per run

    [delay]
    samples = [0, 1]               # input delay [samples], drawn per run

    [faults]
    probability = 0.1              # share of runs with a faulty wheel
    stuck_probability = 0.3        # of those, the share stuck at 0 V
    effectiveness = [0.3, 0.8]     # otherwise a uniform effectiveness in this range
    time = [2.0, 10.0]             # fault time [s], uniform in this range
    # kinds = ["effectiveness", "lost", "stuck", "reversed"]   # instead: draw the kind per faulty run
    # stuck_voltage = [-6.0, 6.0]  # a stuck wheel's voltage [V], uniform; ramp = [0.0, 1.0]: onset ramp [s]
    # ftc = true                   # every run again with detection + virtual actuators (omnilpv.fault)
    # false_alarm_rate = 1e-6      # the detector's, per decision; model_uncertainty = 0.1: parameter spread

    [checks]                       # as in an experiment file: what `omnilpv run` would refuse
    allow_saturating_feedforward = false
    allow_fast_rotation = false
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..control.design import Design
from ..control.robust_saturation import CertifiedPromise, promise_of, promise_violations
from ..errors import ConfigError, OmnilpvError
from ..fault.campaign_faults import (
    FAULT_OPTION_KEYS,
    draw_fault,
    faults_of,
    ftc_rows,
    parse_fault_options,
    summarize_ftc,
)
from ..io import atomic_write, file_sha256, read_json, read_toml, write_json
from ..robot.params import RobotParams
from ..robot.trajectory import is_file_name
from ..robot.trajectory_io import trajectory_from_dict
from ..sim.batch import simulate_batch
from ..sim.figures import _pyplot, finish_plane, save_figure
from ..sim.simulate import check_rate, sample_count
from ..validate import count, number
from .experiment import Experiment

__all__ = [
    "CampaignSpec",
    "run_campaign",
    "run_chunk",
    "draw_run",
    "load_results",
    "summarize",
    "rerun",
    "read_campaign_folder",
    "check_scheduler",
    "certificate_columns",
    "summarize_certificate",
]

PARAM_NAMES = ("Kt", "l", "r", "R", "M", "d", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")
STATE_NAMES = ("x", "vx", "y", "vy", "theta", "omega")
_TOP = {
    "seed",
    "runs",
    "chunk_size",
    "success_threshold_m",
    "duration",
    "design",
    "trajectory",
    "trajectories",
    "uncertainty",
    "initial_state",
    "noise",
    "rates",
    "delay",
    "faults",
    "checks",
    "plant",
    "mechanics",
}
_CHECK_KEYS = ("allow_saturating_feedforward", "allow_fast_rotation")
#: ``format`` of the spec.json this version writes (and the only one it resumes).
CAMPAIGN_FORMAT = "omnilpv-campaign-2"
#: Key of the campaign's identity in every chunk's Parquet metadata.
_CHUNK_KEY = b"omnilpv_campaign"
_CHUNK_NAME = re.compile(r"chunk-(\d{5})\.parquet")
#: Seconds to wait for a ``scheduler`` to answer before the campaign is refused.
SCHEDULER_TIMEOUT_S = 5.0


def _num(
    source: str, name: str, v: Any, *, lo: float | None = None, hi: float | None = None, integer: bool = False
) -> float:
    return number(f"{source}: {name}", v, minimum=lo, maximum=hi, integer=integer)


def _list(
    source: str,
    name: str,
    v: Any,
    *,
    length: int | None = None,
    lo: float | None = None,
    hi: float | None = None,
    integer: bool = False,
) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or not v or (length is not None and len(v) != length):
        raise ConfigError(f"{source}: {name} must be a list of {length or 'one or more'} numbers, got {v!r}")
    return tuple(_num(source, f"{name}[{k}]", x, lo=lo, hi=hi, integer=integer) for k, x in enumerate(v))


def _table(source: str, data: Mapping[str, Any], name: str, allowed: set[str]) -> dict[str, Any]:
    t = data.get(name, {})
    if not isinstance(t, Mapping):
        raise ConfigError(f"{source}: [{name}] must be a table")
    unknown = sorted(set(t) - allowed)
    if unknown:
        raise ConfigError(f"{source}: [{name}] unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    return dict(t)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign; :meth:`from_toml` reads one (see the module docstring)."""

    seed: int = 0
    runs: int = 100
    chunk_size: int = 100
    success_threshold_m: float = 0.05
    duration: float = 20.0
    design: dict[str, Any] = field(default_factory=dict)
    trajectories: tuple[dict[str, Any], ...] = ({"kind": "circle"},)
    levels: tuple[float, ...] = (0.1,)
    distribution: str = "uniform"
    parameters: tuple[str, ...] = PARAM_NAMES
    state_mean: tuple[float, ...] = (0.0,) * 6
    state_spread: tuple[float, ...] = (0.0,) * 6
    noise_std: tuple[float, ...] = (0.0,) * 6
    noise_levels: tuple[float, ...] = (1.0,)
    rates: tuple[float, ...] = (1000.0,)
    delays: tuple[int, ...] = (0,)
    fault_probability: float = 0.0
    stuck_probability: float = 0.0
    effectiveness: tuple[float, float] = (0.5, 0.5)
    fault_time: tuple[float, float] = (0.0, 0.0)
    fault_kinds: tuple[str, ...] = ()
    stuck_voltage: tuple[float, float] = (0.0, 0.0)
    fault_ramp: tuple[float, float] = (0.0, 0.0)
    ftc: bool = False
    false_alarm_rate: float = 1e-6
    detector_model_uncertainty: float = 0.0
    checks: dict[str, bool] = field(default_factory=dict)
    plant: str = "model"  # or "mujoco": every run on the MuJoCo robot built with ``mechanics`` (issue 10)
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
        unknown = sorted(set(data) - _TOP)
        if unknown:
            raise ConfigError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(_TOP)}")
        kw: dict[str, Any] = {"base_dir": str(base_dir or ".")}
        if "seed" in data:
            kw["seed"] = int(_num(source, "seed", data["seed"], lo=0, hi=2**63 - 1, integer=True))
        if "runs" in data:
            kw["runs"] = int(_num(source, "runs", data["runs"], lo=1, hi=10_000_000, integer=True))
        if "chunk_size" in data:
            kw["chunk_size"] = int(_num(source, "chunk_size", data["chunk_size"], lo=1, hi=100_000, integer=True))
        if "success_threshold_m" in data:
            kw["success_threshold_m"] = _num(source, "success_threshold_m", data["success_threshold_m"], lo=1e-9)
        if "duration" in data:
            kw["duration"] = _num(source, "duration", data["duration"], lo=1e-3, hi=3600)
        design = data.get("design", {})
        if not isinstance(design, Mapping):
            raise ConfigError(f"{source}: [design] must be a table")
        # files are found from the spec file's folder and stored absolute: a resume from another
        # current directory reads the same files (and their checksums say whether they changed)
        base = Path(os.path.abspath(base_dir or "."))
        kw["design"] = dict(design)
        if "design_file" in design:
            if not is_file_name(design["design_file"]):
                raise ConfigError(f"{source}: [design] design_file must be a file name, got {design['design_file']!r}")
            kw["design"]["design_file"] = os.path.abspath(base / design["design_file"])
        if "trajectory" in data and "trajectories" in data:
            raise ConfigError(f"{source}: give [trajectory] or [[trajectories]], not both")
        trajs = data.get("trajectories", [data.get("trajectory", {"kind": "circle"})])
        if not isinstance(trajs, list) or not trajs or not all(isinstance(t, Mapping) for t in trajs):
            raise ConfigError(f"{source}: [trajectory] must be a table and [[trajectories]] a list of tables")
        kw["trajectories"] = tuple(
            {**t, "path": os.path.abspath(base / t["path"])}
            if t.get("kind") == "csv" and is_file_name(t.get("path"))
            else dict(t)
            for t in trajs
        )
        checks = _table(source, data, "checks", set(_CHECK_KEYS))
        for key, value in checks.items():
            if not isinstance(value, bool):
                raise ConfigError(f"{source}: [checks] {key} must be true or false, got {value!r}")
        kw["checks"] = checks
        unc = _table(source, data, "uncertainty", {"levels", "distribution", "parameters"})
        if "levels" in unc:
            kw["levels"] = _list(source, "[uncertainty] levels", unc["levels"], lo=0.0, hi=0.5)
        if "distribution" in unc:
            if unc["distribution"] not in ("uniform", "normal"):
                raise ConfigError(
                    f"{source}: [uncertainty] distribution must be 'uniform' or 'normal', got {unc['distribution']!r}"
                )
            kw["distribution"] = unc["distribution"]
        if "parameters" in unc and unc["parameters"] != "all":
            names = unc["parameters"]
            if not isinstance(names, list) or not names or any(n not in PARAM_NAMES for n in names):
                raise ConfigError(
                    f'{source}: [uncertainty] parameters must be "all" or a list of {PARAM_NAMES}, got {names!r}'
                )
            kw["parameters"] = tuple(names)
        init = _table(source, data, "initial_state", {"mean", "spread"})
        if "mean" in init:
            kw["state_mean"] = _list(source, "[initial_state] mean", init["mean"], length=6)
        if "spread" in init:
            kw["state_spread"] = _list(source, "[initial_state] spread", init["spread"], length=6, lo=0.0)
        noise = _table(source, data, "noise", {"std", "levels"})
        if "std" in noise:
            kw["noise_std"] = _list(source, "[noise] std", noise["std"], length=6, lo=0.0)
        if "levels" in noise:
            kw["noise_levels"] = _list(source, "[noise] levels", noise["levels"], lo=0.0, hi=100.0)
        rates = _table(source, data, "rates", {"values"})
        if "values" in rates:
            kw["rates"] = _list(source, "[rates] values", rates["values"], lo=1.0, hi=1e5)
        delay = _table(source, data, "delay", {"samples"})
        if "samples" in delay:
            kw["delays"] = tuple(
                int(v) for v in _list(source, "[delay] samples", delay["samples"], lo=0, hi=10_000, integer=True)
            )
        faults = _table(
            source, data, "faults", {"probability", "stuck_probability", "effectiveness", "time"} | FAULT_OPTION_KEYS
        )
        for key, name in (("probability", "fault_probability"), ("stuck_probability", "stuck_probability")):
            if key in faults:
                kw[name] = _num(source, f"[faults] {key}", faults[key], lo=0.0, hi=1.0)
        if "effectiveness" in faults:
            eff = _list(source, "[faults] effectiveness", faults["effectiveness"], length=2, lo=0.0, hi=1.0)
            kw["effectiveness"] = (min(eff), max(eff))
        if "time" in faults:
            ft = _list(source, "[faults] time", faults["time"], length=2, lo=0.0)
            kw["fault_time"] = (min(ft), max(ft))
        kw.update(parse_fault_options(source, faults, delays=kw.get("delays", (0,))))
        _parse_plant(source, data, kw)
        return cls(**kw)

    def make_trajectory(self, index: int = 0):  # type: ignore[no-untyped-def]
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
        omega_max = self.design.get("omega_max")
        for k in range(len(self.trajectories)):
            name = "[trajectory]" if len(self.trajectories) == 1 else f"[[trajectories]] number {k}"
            Experiment(
                params=design.params,
                trajectory=self.make_trajectory(k),
                duration=self.duration,
                omega_max=omega_max,
                source=f"campaign spec: {name}",
                **self.checks,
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
        d["design"] = {k: ("<input design_file>" if k == "design_file" else v) for k, v in d["design"].items()}
        d["trajectories"] = [
            {**t, "path": f"<input trajectories[{k}].path>"} if t.get("kind") == "csv" else t
            for k, t in enumerate(d["trajectories"])
        ]
        return json.loads(json.dumps(d, default=list))

    def make_design(self):  # type: ignore[no-untyped-def]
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
            kw = {
                k: (tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v)
                for k, v in stored.items()
            }
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: its spec cannot be read ({exc})") from None


def _parse_plant(source: str, data: Mapping[str, Any], kw: dict[str, Any]) -> None:
    """``plant = "model" | "mujoco"`` and the ``[mechanics]`` table of the MuJoCo robot."""
    plant = data.get("plant", "model")
    if plant not in ("model", "mujoco"):
        raise ConfigError(f"{source}: plant must be 'model' or 'mujoco', got {plant!r}")
    mechanics = data.get("mechanics", {})
    if not isinstance(mechanics, Mapping):
        raise ConfigError(f"{source}: [mechanics] must be a table")
    if plant == "mujoco" or mechanics:
        from ..plants.mjcf import Mechanics  # MuJoCo is imported only by campaigns that use it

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


def _mujoco_rows(spec: CampaignSpec, design: Any, draws: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs of a chunk on the MuJoCo robot, one :func:`simulate_mujoco` each (no batch kernel)."""
    from ..errors import SimulationError
    from ..plants import Mechanics, MujocoPlant, simulate_mujoco
    from ..sim.kernels import BATCH_METRICS

    mechanics = Mechanics.from_mapping(spec.mechanics)
    rows = []
    for d in draws:
        plant = MujocoPlant(RobotParams.from_mapping(d["params"]), mechanics=mechanics)
        values: dict[str, float] = {name: math.nan for name in BATCH_METRICS}
        try:
            faults = faults_of(d, plant.params.u_max, spec.duration) if spec.fault_kinds else ()
            result = simulate_mujoco(
                design,
                spec.make_trajectory(d["trajectory"]),
                plant=plant,
                duration=spec.duration,
                rate=d["rate_hz"],
                initial_state=np.array([d[f"q0_{n}"] for n in STATE_NAMES]),
                noise_std=np.array(spec.noise_std) * d["noise_level"],
                seed=int(d["noise_seed"]),
                faults=faults,
            )
            values.update(
                {k: math.nan if v is None else float(v) for k, v in result.metrics.items() if k in BATCH_METRICS}
            )
            values.update({f"peak_voltage_{j}_V": float(np.max(np.abs(result.u[:, j]))) for j in range(4)})
            values["status"] = 0.0
        except SimulationError:
            values["status"] = 1.0
        row = {key: v for key, v in d.items() if key != "params"}
        row.update(values)
        row["success"] = bool(values["status"] == 0 and values["final_position_error_m"] < spec.success_threshold_m)
        rows.append(row)
    return rows


@functools.lru_cache(maxsize=8)
def _nominal_values(nominal: RobotParams) -> dict[str, float]:
    return nominal.to_dict()  # dataclasses.asdict is slow: once per design, not once per run


def draw_run(spec: CampaignSpec, nominal: RobotParams, run: int) -> dict[str, Any]:
    """The inputs of run ``run``, from its own stream: identical whatever chunk or worker draws them."""
    rng = np.random.default_rng([spec.seed, run])
    level = float(spec.levels[rng.integers(len(spec.levels))])
    values = dict(_nominal_values(nominal))
    factors = {}
    for name in PARAM_NAMES:
        if spec.distribution == "uniform":
            f = 1.0 + level * rng.uniform(-1.0, 1.0)
        else:
            f = max(0.05, 1.0 + level * rng.normal())
        if name not in spec.parameters:
            f = 1.0
        factors[name] = f
        values[name] = values[name] * f
    state = np.array(spec.state_mean) + np.array(spec.state_spread) * rng.uniform(-1.0, 1.0, 6)
    noise_level = float(spec.noise_levels[rng.integers(len(spec.noise_levels))])
    rate = float(spec.rates[rng.integers(len(spec.rates))])
    delay = int(spec.delays[rng.integers(len(spec.delays))])
    faulty = rng.uniform() < spec.fault_probability
    wheel = int(rng.integers(4))
    stuck = rng.uniform() < spec.stuck_probability
    gain = 0.0 if stuck else float(rng.uniform(*spec.effectiveness))
    t_fault = float(rng.uniform(*spec.fault_time)) if spec.fault_time[1] > spec.fault_time[0] else spec.fault_time[0]
    noise_seed = int(rng.integers(0, 2**63 - 1))
    trajectory = int(rng.integers(len(spec.trajectories)))
    kinds = (
        draw_fault(
            rng,
            kinds=spec.fault_kinds,
            effectiveness=spec.effectiveness,
            stuck_voltage=spec.stuck_voltage,
            ramp=spec.fault_ramp,
        )
        if spec.fault_kinds
        else {}
    )
    if kinds:
        gain = kinds["fault_gamma"]
    return {
        "run": run,
        "seed": spec.seed,
        "noise_seed": noise_seed,
        "trajectory": trajectory,
        "uncertainty_level": level,
        **{f"factor_{k}": v for k, v in factors.items()},
        "params": values,
        **{f"q0_{n}": float(v) for n, v in zip(STATE_NAMES, state, strict=False)},
        "noise_level": noise_level,
        "rate_hz": rate,
        "delay_samples": delay,
        "fault_wheel": wheel if faulty else -1,
        "fault_gain": gain if faulty else 1.0,
        "fault_time_s": t_fault if faulty else math.inf,
        **kinds,
    }


def run_chunk(spec: CampaignSpec, design: Any, chunk: int) -> list[dict[str, Any]]:
    """Draw and simulate the runs of one chunk; one compiled batch call per controller rate."""

    first, last = chunk * spec.chunk_size, min(spec.runs, (chunk + 1) * spec.chunk_size)
    draws = [draw_run(spec, design.params, r) for r in range(first, last)]
    if spec.plant == "mujoco":
        return _mujoco_rows(spec, design, draws)
    rows: list[dict[str, Any]] = []
    promise = promise_of(design)
    for rate, index in sorted({(d["rate_hz"], d["trajectory"]) for d in draws}):
        group = [d for d in draws if d["rate_hz"] == rate and d["trajectory"] == index]
        plants = [RobotParams.from_mapping(d["params"]) for d in group]
        faults = (
            {"faults": [faults_of(d, p.u_max, spec.duration) for d, p in zip(group, plants, strict=False)]}
            if spec.fault_kinds
            else {
                "fault_wheel": np.array([d["fault_wheel"] for d in group]),
                "fault_time": np.array([d["fault_time_s"] for d in group]),
                "fault_gain": np.array([d["fault_gain"] for d in group]),
            }
        )
        batch = simulate_batch(
            design,
            spec.make_trajectory(index),
            initial_states=np.array([[d[f"q0_{n}"] for n in STATE_NAMES] for d in group]),
            params=plants,
            duration=spec.duration,
            rate=rate,
            noise_std=np.array([np.array(spec.noise_std) * d["noise_level"] for d in group]),
            seeds=np.array([d["noise_seed"] for d in group], dtype=np.uint64),
            delay_samples=np.array([d["delay_samples"] for d in group], dtype=np.int64),
            **faults,
            record_rate=None if promise is None else _record_rate(rate),
        )
        extra: list[dict[str, Any]] = (
            [{} for _ in group]
            if promise is None
            else certificate_columns(
                promise,
                group,
                plants,
                batch,
                on_path=(
                    spec.make_trajectory(index).to_dict() == promise.trajectory
                    and spec.duration <= promise.duration_s * (1 + 1e-12)
                ),
            )
        )
        if spec.ftc:
            ftc = ftc_rows(
                design,
                spec.make_trajectory(index),
                group,
                params=plants,
                faults=faults["faults"],
                initial_states=np.array([[d[f"q0_{n}"] for n in STATE_NAMES] for d in group]),
                noise_std=np.array([np.array(spec.noise_std) * d["noise_level"] for d in group]),
                seeds=np.array([d["noise_seed"] for d in group], dtype=np.uint64),
                duration=spec.duration,
                rate=rate,
                nominal_noise_std=np.array(spec.noise_std),
                false_alarm_rate=spec.false_alarm_rate,
                model_uncertainty=spec.detector_model_uncertainty,
                threshold_m=spec.success_threshold_m,
            )
            extra = [{**mine, **theirs} for mine, theirs in zip(extra, ftc, strict=False)]
        for k, d in enumerate(group):
            row = {key: v for key, v in d.items() if key != "params"}
            row.update({name: float(values[k]) for name, values in batch.metrics.items()})
            row["success"] = bool(
                batch.metrics["status"][k] == 0
                and batch.metrics["final_position_error_m"][k] < spec.success_threshold_m
            )
            row.update(extra[k])
            rows.append(row)
    rows.sort(key=lambda r: r["run"])
    return rows


#: Rate [Hz] at which a run's error is checked against a robust design's promise (at most; a divisor of the rate).
PROMISE_CHECK_RATE = 100.0


def _record_rate(rate: float) -> float:
    """The largest rate at most :data:`PROMISE_CHECK_RATE` that divides ``rate`` (``rate / k``, ``k`` an integer)."""
    return rate / max(1, math.ceil(rate / PROMISE_CHECK_RATE - 1e-9))


def certificate_columns(
    promise: CertifiedPromise, draws: list[dict[str, Any]], plants: list[RobotParams], batch: Any, *, on_path: bool
) -> list[dict[str, Any]]:
    """Per run: whether a robust design's certificate covers it, and whether it broke the promise (issue 12.3).

    Covered (``cert_covered``): the run follows the design's trajectory (``on_path``) for no longer
    than the design covers, the robot's coefficients lie in the proven box, the initial error
    ``e = q_r - q`` has ``V <= 1`` (inside ``E``), the rate is at least the proven sampled-data
    rate, and there is no fault and no input delay (the proof has neither). Measurement noise is
    not in the proof either: the summary counts noise-free covered runs on their own.
    Broke the promise (``cert_left``): ``V > 1`` at some recorded sample, or ``V > level_F`` at some
    sample from ``T`` on (checked at the recorded rate, :data:`PROMISE_CHECK_RATE` at most).
    """
    found = promise_violations(promise, batch.t_recorded, batch.qr - batch.q)
    out = []
    for k, (d, plant) in enumerate(zip(draws, plants, strict=False)):
        in_box = promise.covers_robot(plant)
        in_E = bool(found["V0"][k] <= promise.level_E)
        fast = bool(d["rate_hz"] >= promise.min_rate_hz)
        healthy = bool(d["fault_wheel"] < 0)
        prompt = bool(d["delay_samples"] == 0)
        out.append(
            {
                "cert_on_path": on_path,
                "cert_in_box": in_box,
                "cert_in_E": in_E,
                "cert_rate_ok": fast,
                "cert_V0": float(found["V0"][k]),
                "cert_max_V": float(found["max_V"][k]),
                "cert_max_V_after_T": float(found["max_V_after_T"][k]),
                "cert_covered": on_path and in_box and in_E and fast and healthy and prompt,
                "cert_left": bool(found["left"][k]),
            }
        )
    return out


def summarize_certificate(cols: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Covered runs and those of them that broke the promise (with their seeds), from the ``cert_*`` columns."""
    covered = np.asarray(cols["cert_covered"], dtype=bool)
    left = np.asarray(cols["cert_left"], dtype=bool)
    quiet = np.asarray(cols["noise_level"]) == 0
    broken = np.flatnonzero(covered & left)
    return {
        "runs_covered": int(covered.sum()),
        "runs_covered_noise_free": int((covered & quiet).sum()),
        "covered_broken": int(broken.size),
        "covered_noise_free_broken": int((covered & left & quiet).sum()),
        "broken_runs": [
            {
                "run": int(cols["run"][k]),
                "seed": int(cols["seed"][k]),
                "noise_seed": int(cols["noise_seed"][k]),
                "noise_level": float(cols["noise_level"][k]),
                "max_V": float(cols["cert_max_V"][k]),
                "max_V_after_T": float(cols["cert_max_V_after_T"][k]),
            }
            for k in broken[:100]
        ],
        "uncovered": {
            "off_path": int(np.sum(~np.asarray(cols["cert_on_path"], dtype=bool))),
            "outside_box": int(np.sum(~np.asarray(cols["cert_in_box"], dtype=bool))),
            "outside_E": int(np.sum(~np.asarray(cols["cert_in_E"], dtype=bool))),
            "rate_below_proven": int(np.sum(~np.asarray(cols["cert_rate_ok"], dtype=bool))),
            "faulty": int(np.sum(np.asarray(cols["fault_wheel"]) >= 0)),
            "delayed": int(np.sum(np.asarray(cols["delay_samples"]) > 0)),
        },
        "left_uncovered": int(np.sum(~covered & left)),
    }


def _write_chunk(out: Path, chunk: int, rows: list[dict[str, Any]], key: str) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows).replace_schema_metadata({_CHUNK_KEY: key.encode()})
    return atomic_write(out / "runs" / f"chunk-{chunk:05d}.parquet", lambda p: pq.write_table(table, p))


def _chunk_runs(spec: CampaignSpec, chunk: int) -> range:
    return range(chunk * spec.chunk_size, min(spec.runs, (chunk + 1) * spec.chunk_size))


def _chunk_problem(path: Path, spec: CampaignSpec, key: str) -> str | None:
    """Why ``runs/<path>`` is not a finished chunk of this campaign, or None when it is one."""
    import pyarrow.parquet as pq

    match = _CHUNK_NAME.fullmatch(path.name)
    if path.is_symlink() or not path.is_file():
        return "not a regular file"
    if match is None:
        return "not a chunk of a campaign (chunks are named chunk-NNNNN.parquet)"
    chunk = int(match.group(1))
    if chunk >= spec.n_chunks:
        return f"chunk {chunk} is beyond this campaign's {spec.n_chunks} chunks"
    if path.stat().st_size == 0:
        return "empty (zero bytes)"
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for a damaged file
        return f"unreadable ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
    if (table.schema.metadata or {}).get(_CHUNK_KEY) != key.encode():
        return "written for another spec, input file or design (its campaign key differs)"
    expected = list(_chunk_runs(spec, chunk))
    if "run" not in table.column_names or table.column("run").to_pylist() != expected:
        return f"does not hold runs {expected[0]}..{expected[-1]} once each"
    return None


def _quarantine(out: Path, spec: CampaignSpec, key: str) -> list[dict[str, str]]:
    """Move everything under ``runs/`` that is not a finished chunk of this campaign to ``quarantine/``."""
    moved = []
    for path in sorted((out / "runs").iterdir()):
        if path.name.startswith(".chunk-") and not path.is_symlink() and path.is_file():
            path.unlink(missing_ok=True)  # the temporary file of a chunk killed while being written
            continue
        reason = _chunk_problem(path, spec, key)
        if reason is None:
            continue
        (out / "quarantine").mkdir(exist_ok=True)
        target = out / "quarantine" / path.name
        n = 0
        while target.exists() or target.is_symlink():
            n += 1
            target = out / "quarantine" / f"{path.name}.{n}"
        os.replace(path, target)
        moved.append({"file": f"runs/{path.name}", "moved_to": f"quarantine/{target.name}", "reason": reason})
    return moved


def _done_chunks(out: Path) -> set[int]:
    """Chunks whose files are in ``runs/`` (checked by :func:`_quarantine` first)."""
    return {int(m.group(1)) for p in (out / "runs").iterdir() if (m := _CHUNK_NAME.fullmatch(p.name))}


def _checksum(doc: Any) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=list).encode()).hexdigest()


def _campaign_key(identity: dict[str, Any], inputs: dict[str, dict[str, str]], design_sha256: str) -> str:
    """What every row of the campaign depends on, in one hash (stored in each chunk)."""
    return _checksum(
        {"identity": identity, "inputs": {k: v["sha256"] for k, v in inputs.items()}, "design_sha256": design_sha256}
    )


def read_campaign_folder(out_dir: str | Path) -> dict[str, Any]:
    """``spec.json`` of a campaign folder, checked: written by this omnilpv version and not edited since.

    Raises :class:`ConfigError` (what is wrong and what to do) for a folder that is not a
    campaign, a damaged or hand-edited ``spec.json``, or one of an older format.
    """
    out = Path(out_dir)
    path = out / "spec.json"
    if not path.exists():
        raise ConfigError(f"{str(out)!r} is not a campaign folder (no spec.json)")
    doc = read_json(path, "campaign folder's spec.json")
    where = f"{str(path)!r}"
    if not isinstance(doc, dict) or "format" not in doc:
        raise ConfigError(
            f"{where} is not the spec.json of a campaign of this omnilpv version (no format); "
            "its rows cannot be checked: start the campaign in a new --out folder"
        )
    if doc.get("format") != CAMPAIGN_FORMAT:
        raise ConfigError(
            f"{where} has format {doc.get('format')!r}, this omnilpv reads {CAMPAIGN_FORMAT!r}: "
            "start the campaign in a new --out folder"
        )
    if doc.get("checksum") != _checksum({k: v for k, v in doc.items() if k != "checksum"}):
        raise ConfigError(
            f"{where} was edited or damaged (its checksum does not match its content): the rows "
            "of this folder can no longer be tied to a spec; restore it or use a new --out folder"
        )
    for name in ("spec", "identity", "inputs", "design_sha256", "key"):
        if name not in doc:
            raise ConfigError(f"{where} lacks {name!r}: start the campaign in a new --out folder")
    return doc


def _check_inputs(stored: dict[str, dict[str, str]], current: dict[str, dict[str, str]], out: Path) -> None:
    """Each file the rows depend on must have the content it had when the campaign started."""
    for name in sorted(set(stored) | set(current)):
        before, now = stored.get(name), current.get(name)
        if before is None or now is None or before.get("sha256") != now["sha256"]:
            path = (now or before or {}).get("path")
            raise ConfigError(
                f"campaign in {str(out)!r}: {name} {path!r} changed since the campaign started (its SHA-256 "
                "differs): resuming would mix rows of two inputs"
                + (" (two designs)" if name == "design_file" else "")
                + "; restore the file, or start afresh in a new --out folder"
            )


def _current_inputs(stored: dict[str, Any], out: Path) -> dict[str, dict[str, str]]:
    """The stored inputs' files hashed again (for a rerun: the paths spec.json stored)."""
    current = {}
    for name, entry in stored.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
            raise ConfigError(f"campaign in {str(out)!r}: spec.json has a malformed input {name!r}")
        current[name] = {"path": entry["path"], "sha256": file_sha256(entry["path"], f"campaign input {name}")}
    return current


def _stored_design(out: Path, design_sha256: str) -> Design:
    """``gains.json`` of the folder (certified again on load), which must be the design the rows used."""
    design = Design.load(out / "gains.json")
    if design.to_dict()["sha256"] != design_sha256:
        raise ConfigError(
            f"{str(out / 'gains.json')!r} is not the design this campaign's rows were computed with "
            "(its digest differs from spec.json's): restore it, or start afresh in a new --out folder"
        )
    return design


def check_scheduler(address: Any) -> str:
    """A ``dask.distributed`` scheduler address, ``host:port`` or ``tcp://host:port`` (also tls, ws, wss)."""
    form = r"(?:(?:tcp|tls|ws|wss)://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})"
    match = re.fullmatch(form, address.strip()) if isinstance(address, str) else None
    if match is None or not 1 <= int(match.group(1)) <= 65535:
        raise ConfigError(f"scheduler must be an address host:port or tcp://host:port (port 1..65535), got {address!r}")
    return address.strip()


def _connect(address: str, timeout: float = SCHEDULER_TIMEOUT_S) -> Any:
    from dask.distributed import Client

    try:
        return Client(address, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 - distributed raises OSError, TimeoutError, ValueError, even MemoryError
        raise ConfigError(
            f"scheduler {address!r}: no dask scheduler answered within {timeout:g} s "
            f"({type(exc).__name__}: {' '.join(str(exc).split())[:160]}); start one (`dask scheduler`) "
            "or leave the scheduler out for a local cluster"
        ) from None


def run_campaign(
    spec: CampaignSpec,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    in_process: bool = False,
    max_chunks: int | None = None,
    retries: int = 2,
    progress: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a campaign; returns the summary (also written to ``summary.json``).

    ``scheduler``: address of an existing ``dask.distributed`` scheduler; ``workers``: a local
    Dask cluster of that many processes (each chunk's batch kernel then on ``cores / workers``
    threads); neither (or ``in_process``): the chunks run in this process, each on all cores
    through the parallel batch kernel. On one machine that is the fastest: a local cluster adds
    its start-up (processes that import omnilpv and load the compiled kernels; measured in
    BENCHMARKS.md) and nothing else. ``max_chunks`` stops after that many new chunks (an
    interruption on purpose).

    Before the folder is touched: the spec's trajectories and input files are read, a folder
    of an earlier run is checked (:func:`read_campaign_folder`; same spec, same input files,
    same design), the design is made or loaded, the rates and trajectories are checked
    against it (:meth:`CampaignSpec.check_runs`) and the scheduler is reached. Then damaged or
    foreign files under ``runs/`` go to ``quarantine/`` (listed in the summary) and are computed again.
    """
    if not isinstance(spec, CampaignSpec):
        raise ConfigError(f"spec must be a CampaignSpec (CampaignSpec.from_toml(path)), got {type(spec).__name__}")
    out = Path(out_dir)
    retries = count("retries", retries, minimum=0, maximum=100)
    if max_chunks is not None:
        max_chunks = count("max_chunks", max_chunks, minimum=0, maximum=spec.n_chunks)
    if workers is not None:
        workers = count("workers", workers, minimum=1, maximum=1024)
    address = None if in_process or scheduler is None else check_scheduler(scheduler)
    in_process = in_process or (scheduler is None and workers is None)
    spec.check()
    identity, inputs = spec.identity(), spec.inputs()
    stored = read_campaign_folder(out) if (out / "spec.json").exists() else None
    if stored is not None:
        if stored["identity"] != identity:
            raise ConfigError(
                f"{str(out)!r} holds a campaign with another spec: use a new --out folder to start "
                "afresh, or the same spec to resume"
            )
        _check_inputs(stored["inputs"], inputs, out)
        design = _stored_design(out, stored["design_sha256"]) if (out / "gains.json").exists() else spec.make_design()
        if design.to_dict()["sha256"] != stored["design_sha256"]:
            raise ConfigError(
                f"campaign in {str(out)!r}: its design could not be made again as it was (gains.json "
                "is missing and the design now differs): start afresh in a new --out folder"
            )
    else:
        design = spec.make_design()
    spec.check_runs(design)
    design_sha256 = design.to_dict()["sha256"]
    key = _campaign_key(identity, inputs, design_sha256)
    client = None if address is None else _connect(address)
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
        if stored is None:
            doc = {
                "format": CAMPAIGN_FORMAT,
                "spec": spec.to_dict(),
                "identity": identity,
                "inputs": inputs,
                "design_sha256": design_sha256,
                "key": key,
            }
            write_json(out / "spec.json", {**doc, "checksum": _checksum(json.loads(json.dumps(doc, default=list)))})
        if stored is None or not (out / "gains.json").exists():
            design.save(out / "gains.json")
        quarantined = _quarantine(out, spec, key)
        if quarantined:
            warnings.warn(
                f"campaign in {out}: {len(quarantined)} damaged or foreign file(s) under runs/ moved to "
                f"quarantine/ and their chunks computed again: "
                + "; ".join(f"{q['file']}: {q['reason']}" for q in quarantined),
                stacklevel=2,
            )
        return _run_chunks(
            spec,
            design,
            out,
            key,
            quarantined,
            client=client,
            workers=workers,
            in_process=in_process,
            max_chunks=max_chunks,
            retries=retries,
            progress=progress,
        )
    finally:
        if client is not None:
            client.close()


def _run_chunk_on_worker(spec: CampaignSpec, design: Design, chunk: int, threads: int | None) -> list[dict[str, Any]]:
    """:func:`run_chunk` on a Dask worker, its batch kernel on ``threads`` threads (None: numba's default)."""
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    return run_chunk(spec, design, chunk)


def _run_chunks(
    spec: CampaignSpec,
    design: Design,
    out: Path,
    key: str,
    quarantined: list[dict[str, str]],
    *,
    client: Any,
    workers: int | None,
    in_process: bool,
    max_chunks: int | None,
    retries: int,
    progress: Callable[[int, int, float], None] | None,
) -> dict[str, Any]:
    todo = [c for c in range(spec.n_chunks) if c not in _done_chunks(out)]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    failed: dict[int, str] = {}
    start = time.perf_counter()
    done_runs = 0
    total = sum(len(_chunk_runs(spec, c)) for c in todo)

    def finished(chunk: int, rows: list[dict[str, Any]]) -> None:
        nonlocal done_runs
        _write_chunk(out, chunk, rows, key)
        done_runs += len(rows)
        if progress is not None:
            progress(done_runs, total, time.perf_counter() - start)

    if in_process:
        for chunk in todo:
            for attempt in range(retries + 1):
                try:
                    finished(chunk, run_chunk(spec, design, chunk))
                    break
                except OmnilpvError as exc:
                    if attempt == retries:
                        failed[chunk] = f"{type(exc).__name__}: {exc}"
    elif todo:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster, threads = None, None
        if client is None:
            n_workers = workers or os.cpu_count() or 1
            threads = max(1, (os.cpu_count() or 1) // n_workers)  # the cores shared out, not oversubscribed
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        try:
            futures = {
                client.submit(_run_chunk_on_worker, spec, design, chunk, threads, retries=retries, pure=False): chunk
                for chunk in todo
            }
            for future in as_completed(futures):
                chunk = futures[future]
                try:
                    finished(chunk, future.result())
                except Exception as exc:  # noqa: BLE001 - reported, never dropped silently
                    failed[chunk] = f"{type(exc).__name__}: {exc}"
        finally:
            if cluster is not None:
                client.close()
                cluster.close()
    write_json(out / "failed_chunks.json", {str(k): v for k, v in sorted(failed.items())})
    summary = summarize(out, spec)
    summary["failed_chunks"] = sorted(failed)
    summary["quarantined"] = quarantined
    summary["wall_time_s"] = time.perf_counter() - start
    summary["new_runs"] = done_runs
    write_json(out / "summary.json", summary)
    return summary


def load_results(out_dir: str | Path) -> Any:
    """All finished runs as a pyarrow Table, sorted by run."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted(p for p in (Path(out_dir) / "runs").glob("chunk-*.parquet") if _CHUNK_NAME.fullmatch(p.name))
    if not files:
        return pa.table({})
    table = pa.concat_tables([pq.read_table(f) for f in files])
    return table.sort_by("run")


def summarize(out_dir: str | Path, spec: CampaignSpec) -> dict[str, Any]:
    """Success rate, quantiles, worst runs (with their seeds) and success against each factor."""
    table = load_results(out_dir)
    if table.num_rows == 0:  # every chunk failed (or none ran yet): the same keys, nothing to count
        return {
            "runs_done": 0,
            "runs_total": spec.runs,
            "success_rate": math.nan,
            "success_threshold_m": spec.success_threshold_m,
            "steps": 0,
        }
    cols = {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}
    q = lambda x: {f"p{p}": float(np.nanpercentile(x, p)) for p in (5, 50, 95)} if np.any(np.isfinite(x)) else {}  # noqa: E731
    order = np.argsort(-np.nan_to_num(cols["final_position_error_m"], nan=np.inf))
    by = {}
    for factor in ("trajectory", "uncertainty_level", "noise_level", "rate_hz", "delay_samples"):
        by[factor] = {str(v): float(np.mean(cols["success"][cols[factor] == v])) for v in np.unique(cols[factor])}
    by["fault"] = {
        "none": float(np.mean(cols["success"][cols["fault_wheel"] < 0])) if np.any(cols["fault_wheel"] < 0) else None,
        "faulty": float(np.mean(cols["success"][cols["fault_wheel"] >= 0]))
        if np.any(cols["fault_wheel"] >= 0)
        else None,
    }
    return {
        "runs_done": int(table.num_rows),
        "runs_total": spec.runs,
        "success_rate": float(np.mean(cols["success"])),
        "success_threshold_m": spec.success_threshold_m,
        "rms_position_error_m": q(cols["rms_position_error_m"]),
        "settling_time_s": q(cols["settling_time_s"]),
        "time_in_saturation_s": q(cols["time_in_saturation_s"]),
        "success_by": by,
        "worst_runs": [
            {
                "run": int(cols["run"][k]),
                "seed": int(cols["seed"][k]),
                "final_position_error_m": float(cols["final_position_error_m"][k]),
            }
            for k in order[:10]
        ],
        "steps": int(np.sum(cols["rate_hz"] * spec.duration)),
        **({"ftc": summarize_ftc(cols)} if "ftc_success" in cols else {}),
        **({"certificate": summarize_certificate(cols)} if "cert_covered" in cols else {}),
    }


def rerun(out_dir: str | Path, run: int) -> Any:
    """Reproduce one run of a campaign alone: ``(inputs drawn, trajectory, BatchResult of one run)``.

    The folder is checked first (:func:`read_campaign_folder`), and so are the files the run
    depends on (``gains.json``, the CSV paths stored): a changed one would give another run.
    """
    out = Path(out_dir)
    doc = read_campaign_folder(out)
    spec = CampaignSpec.from_stored(doc["spec"], source=f"{str(out / 'spec.json')!r}")
    run = count("--run", run, minimum=0, maximum=spec.runs - 1)
    read = {k: v for k, v in doc["inputs"].items() if k != "design_file"}  # the design is gains.json's
    _check_inputs(read, _current_inputs(read, out), out)
    design = _stored_design(out, doc["design_sha256"])
    d = draw_run(spec, design.params, run)
    return (
        d,
        spec.make_trajectory(d["trajectory"]),
        simulate_batch(
            design,
            spec.make_trajectory(d["trajectory"]),
            initial_states=np.array([[d[f"q0_{n}"] for n in STATE_NAMES]]),
            params=[RobotParams.from_mapping(d["params"])],
            duration=spec.duration,
            rate=d["rate_hz"],
            noise_std=np.array(spec.noise_std) * d["noise_level"],
            seeds=np.array([d["noise_seed"]], dtype=np.uint64),
            delay_samples=np.array([d["delay_samples"]]),
            record_rate=d["rate_hz"],
            **(
                {"faults": [faults_of(d, design.params.u_max, spec.duration)]}
                if spec.fault_kinds
                else {
                    "fault_wheel": np.array([d["fault_wheel"]]),
                    "fault_time": np.array([d["fault_time_s"]]),
                    "fault_gain": np.array([d["fault_gain"]]),
                }
            ),
        ),
    )


def campaign_figures(out_dir: str | Path, *, worst: int = 3) -> list[Path]:
    """Distributions of the metrics, success against each factor, and the worst runs' paths (PNG and SVG)."""

    out = Path(out_dir)
    table = load_results(out)
    if table.num_rows == 0:
        return []  # no finished run: nothing to draw (the summary says so)
    plt = _pyplot()
    cols = {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}
    written: list[Path] = []
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, (name, label) in zip(
        axes.ravel(),
        (
            ("final_position_error_m", "final position error [m]"),
            ("rms_position_error_m", "RMS position error [m]"),
            ("settling_time_s", "2 % settling time [s]"),
            ("time_in_saturation_s", "time in saturation [s]"),
        ),
        strict=False,
    ):
        values = cols[name][np.isfinite(cols[name])]
        if name.endswith("_m") and values.size and values.min() > 0:
            ax.hist(values, bins=np.logspace(np.log10(values.min()), np.log10(values.max() + 1e-300), 40))
            ax.set_xscale("log")
        else:
            ax.hist(values, bins=40)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Campaign: {table.num_rows} runs")
    fig.tight_layout()
    written += save_figure(fig, out / "distributions")
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.5), sharey=True)
    for ax, (factor, label) in zip(
        axes,
        (
            ("uncertainty_level", "parameter spread"),
            ("noise_level", "noise level"),
            ("rate_hz", "controller rate [Hz]"),
            ("delay_samples", "input delay [samples]"),
        ),
        strict=False,
    ):
        levels = np.unique(cols[factor])
        rates = [np.mean(cols["success"][cols[factor] == v]) for v in levels]
        ax.bar([f"{v:g}" for v in levels], rates, color="tab:blue")
        ax.set_xlabel(label)
        ax.set_ylim(0, 1.05)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("success rate")
    fig.suptitle("Success rate against each factor")
    fig.tight_layout()
    written += save_figure(fig, out / "success_by_factor")
    order = np.argsort(-np.nan_to_num(cols["final_position_error_m"], nan=np.inf))[:worst]
    fig, ax = plt.subplots(figsize=(6, 6))
    for k in order:
        d, _, result = rerun(out, int(cols["run"][k]))
        ax.plot(result.q[0, :, 0], result.q[0, :, 2], lw=1, label=f"run {d['run']} (seed {d['seed']})")
    p = result.qr[0]
    ax.plot(p[:, 0], p[:, 2], "k--", lw=1, label="reference (last run)")
    finish_plane(ax, xlabel="x [m]", ylabel="y [m]", title="The worst runs")
    written += save_figure(fig, out / "worst_runs")
    return written
