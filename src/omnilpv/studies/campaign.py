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
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from ..control.design import Design
from ..errors import ConfigError, OmnilpvError
from ..io import atomic_write, read_toml, write_json
from ..robot.params import RobotParams
from ..sim.batch import simulate_batch
from ..sim.plots import _pyplot, finish_plane, save_figure
from ..validate import number
from .experiment import Experiment, trajectory_from_dict

__all__ = ["CampaignSpec", "run_campaign", "run_chunk", "draw_run", "load_results", "summarize", "rerun"]

PARAM_NAMES = ("Kt", "l", "r", "R", "M", "d", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")
STATE_NAMES = ("x", "vx", "y", "vy", "theta", "omega")
_TOP = {"seed", "runs", "chunk_size", "success_threshold_m", "duration", "design", "trajectory", "trajectories",
        "uncertainty", "initial_state", "noise", "rates", "delay", "faults"}


def _num(source: str, name: str, v: Any, *, lo: float | None = None, hi: float | None = None,
         integer: bool = False) -> float:
    return number(f"{source}: {name}", v, minimum=lo, maximum=hi, integer=integer)


def _list(source: str, name: str, v: Any, *, length: int | None = None, lo: float | None = None,
          hi: float | None = None, integer: bool = False) -> tuple[float, ...]:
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
    base_dir: str = "."

    @classmethod
    def from_toml(cls, path: str | Path) -> "CampaignSpec":
        path = Path(path)
        return cls.from_dict(read_toml(path, "campaign spec"), source=f"campaign spec {str(path)!r}",
                             base_dir=path.parent)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "campaign spec",
                  base_dir: Path | None = None) -> "CampaignSpec":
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
        kw["design"] = dict(design)
        if "trajectory" in data and "trajectories" in data:
            raise ConfigError(f"{source}: give [trajectory] or [[trajectories]], not both")
        trajs = data.get("trajectories", [data.get("trajectory", {"kind": "circle"})])
        if not isinstance(trajs, list) or not trajs or not all(isinstance(t, Mapping) for t in trajs):
            raise ConfigError(f"{source}: [trajectory] must be a table and [[trajectories]] a list of tables")
        kw["trajectories"] = tuple(dict(t) for t in trajs)
        unc = _table(source, data, "uncertainty", {"levels", "distribution", "parameters"})
        if "levels" in unc:
            kw["levels"] = _list(source, "[uncertainty] levels", unc["levels"], lo=0.0, hi=0.5)
        if "distribution" in unc:
            if unc["distribution"] not in ("uniform", "normal"):
                raise ConfigError(f"{source}: [uncertainty] distribution must be 'uniform' or 'normal', "
                                  f"got {unc['distribution']!r}")
            kw["distribution"] = unc["distribution"]
        if "parameters" in unc and unc["parameters"] != "all":
            names = unc["parameters"]
            if not isinstance(names, list) or not names or any(n not in PARAM_NAMES for n in names):
                raise ConfigError(f"{source}: [uncertainty] parameters must be \"all\" or a list of {PARAM_NAMES}, "
                                  f"got {names!r}")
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
            kw["delays"] = tuple(int(v) for v in _list(source, "[delay] samples", delay["samples"], lo=0, hi=10_000,
                                                       integer=True))
        faults = _table(source, data, "faults", {"probability", "stuck_probability", "effectiveness", "time"})
        for key, name in (("probability", "fault_probability"), ("stuck_probability", "stuck_probability")):
            if key in faults:
                kw[name] = _num(source, f"[faults] {key}", faults[key], lo=0.0, hi=1.0)
        if "effectiveness" in faults:
            eff = _list(source, "[faults] effectiveness", faults["effectiveness"], length=2, lo=0.0, hi=1.0)
            kw["effectiveness"] = (min(eff), max(eff))
        if "time" in faults:
            ft = _list(source, "[faults] time", faults["time"], length=2, lo=0.0)
            kw["fault_time"] = (min(ft), max(ft))
        return cls(**kw)

    def make_trajectory(self, index: int = 0):  # type: ignore[no-untyped-def]
        """Trajectory number ``index`` of the campaign (runs draw one each)."""

        return trajectory_from_dict(self.trajectories[index], base_dir=Path(self.base_dir))

    def check(self) -> None:
        """Build every trajectory once, so a bad one fails before any work is sent out."""
        for k in range(len(self.trajectories)):
            self.make_trajectory(k)

    def make_design(self):  # type: ignore[no-untyped-def]
        """Load ``design_file`` (certified again) or design from the [design] table."""

        spec = dict(self.design)
        if "design_file" in spec:
            if len(spec) > 1:
                raise ConfigError("[design] design_file excludes the other design keys")
            path = Path(spec["design_file"])
            return Design.load(path if path.is_absolute() else Path(self.base_dir) / path)
        exp = Experiment.from_dict({"design": spec, "trajectory": self.trajectories[0],
                                    "simulation": {"duration": self.duration}},
                                   base_dir=Path(self.base_dir), source="campaign [design]")
        return exp.make_design()

    @property
    def n_chunks(self) -> int:
        return math.ceil(self.runs / self.chunk_size)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def draw_run(spec: CampaignSpec, nominal: RobotParams, run: int) -> dict[str, Any]:
    """The inputs of run ``run``, from its own stream: identical whatever chunk or worker draws them."""
    rng = np.random.default_rng([spec.seed, run])
    level = float(spec.levels[rng.integers(len(spec.levels))])
    values = nominal.to_dict()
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
    return {
        "run": run, "seed": spec.seed, "noise_seed": noise_seed, "trajectory": trajectory, "uncertainty_level": level,
        **{f"factor_{k}": v for k, v in factors.items()}, "params": values,
        **{f"q0_{n}": float(v) for n, v in zip(STATE_NAMES, state)},
        "noise_level": noise_level, "rate_hz": rate, "delay_samples": delay,
        "fault_wheel": wheel if faulty else -1, "fault_gain": gain if faulty else 1.0,
        "fault_time_s": t_fault if faulty else math.inf,
    }


def run_chunk(spec: CampaignSpec, design: Any, chunk: int) -> list[dict[str, Any]]:
    """Draw and simulate the runs of one chunk; one compiled batch call per controller rate."""

    first, last = chunk * spec.chunk_size, min(spec.runs, (chunk + 1) * spec.chunk_size)
    draws = [draw_run(spec, design.params, r) for r in range(first, last)]
    rows: list[dict[str, Any]] = []
    for rate, index in sorted({(d["rate_hz"], d["trajectory"]) for d in draws}):
        group = [d for d in draws if d["rate_hz"] == rate and d["trajectory"] == index]
        batch = simulate_batch(
            design, spec.make_trajectory(index),
            initial_states=np.array([[d[f"q0_{n}"] for n in STATE_NAMES] for d in group]),
            params=[RobotParams.from_mapping(d["params"]) for d in group],
            duration=spec.duration, rate=rate,
            noise_std=np.array([np.array(spec.noise_std) * d["noise_level"] for d in group]),
            seeds=np.array([d["noise_seed"] for d in group], dtype=np.uint64),
            delay_samples=np.array([d["delay_samples"] for d in group], dtype=np.int64),
            fault_wheel=np.array([d["fault_wheel"] for d in group]),
            fault_time=np.array([d["fault_time_s"] for d in group]),
            fault_gain=np.array([d["fault_gain"] for d in group]),
        )
        for k, d in enumerate(group):
            row = {key: v for key, v in d.items() if key != "params"}
            row.update({name: float(values[k]) for name, values in batch.metrics.items()})
            row["success"] = bool(batch.metrics["status"][k] == 0
                                  and batch.metrics["final_position_error_m"][k] < spec.success_threshold_m)
            rows.append(row)
    rows.sort(key=lambda r: r["run"])
    return rows


def _write_chunk(out: Path, chunk: int, rows: list[dict[str, Any]]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows)
    return atomic_write(out / "runs" / f"chunk-{chunk:05d}.parquet", lambda p: pq.write_table(table, p))


def _done_chunks(out: Path) -> set[int]:
    return {int(p.stem.split("-")[1]) for p in (out / "runs").glob("chunk-*.parquet")}


def run_campaign(spec: CampaignSpec, out_dir: str | Path, *, scheduler: str | None = None, workers: int | None = None,
                 in_process: bool = False, max_chunks: int | None = None, retries: int = 2,
                 progress: Callable[[int, int, float], None] | None = None) -> dict[str, Any]:
    """Run (or resume) a campaign; returns the summary (also written to ``summary.json``).

    ``scheduler``: address of an existing ``dask.distributed`` scheduler; otherwise a
    ``LocalCluster`` of ``workers`` processes (default: the cores), or, with ``in_process``,
    no Dask at all. ``max_chunks`` stops after that many new chunks (an interruption on purpose).
    """
    out = Path(out_dir)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for stale in (out / "runs").glob(".chunk-*"):  # temporary files of a chunk killed while being written
        stale.unlink(missing_ok=True)
    spec.check()
    previous = out / "spec.json"
    identity = lambda d: {k: v for k, v in d.items() if k != "base_dir"}  # noqa: E731 - where files are found is not what is run
    if previous.is_file() and identity(json.loads(previous.read_text(encoding="utf-8"))) != identity(json.loads(
            json.dumps(spec.to_dict(), default=list))):
        raise ConfigError(f"{str(out)!r} holds a campaign with another spec: use a new --out folder to start "
                          "afresh, or the same spec to resume")
    write_json(out / "spec.json", spec.to_dict())
    design = spec.make_design()
    design.save(out / "gains.json")
    todo = [c for c in range(spec.n_chunks) if c not in _done_chunks(out)]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    failed: dict[int, str] = {}
    start = time.perf_counter()
    done_runs = 0

    def finished(chunk: int, rows: list[dict[str, Any]]) -> None:
        nonlocal done_runs
        _write_chunk(out, chunk, rows)
        done_runs += len(rows)
        if progress is not None:
            progress(done_runs, sum(min(spec.chunk_size, spec.runs - c * spec.chunk_size) for c in todo),
                     time.perf_counter() - start)

    if in_process:
        for chunk in todo:
            for attempt in range(retries + 1):
                try:
                    finished(chunk, run_chunk(spec, design, chunk))
                    break
                except OmnilpvError as exc:
                    if attempt == retries:
                        failed[chunk] = f"{type(exc).__name__}: {exc}"
    else:
        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            n_workers = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        try:
            futures = {client.submit(run_chunk, spec, design, chunk, retries=retries, pure=False): chunk
                       for chunk in todo}
            for future in as_completed(futures):
                chunk = futures[future]
                try:
                    finished(chunk, future.result())
                except Exception as exc:  # noqa: BLE001 - reported, never dropped silently
                    failed[chunk] = f"{type(exc).__name__}: {exc}"
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    write_json(out / "failed_chunks.json", {str(k): v for k, v in sorted(failed.items())})
    summary = summarize(out, spec)
    summary["failed_chunks"] = sorted(failed)
    summary["wall_time_s"] = time.perf_counter() - start
    summary["new_runs"] = done_runs
    write_json(out / "summary.json", summary)
    return summary


def load_results(out_dir: str | Path) -> Any:
    """All finished runs as a pyarrow Table, sorted by run."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(out_dir) / "runs").glob("chunk-*.parquet"))
    if not files:
        return pa.table({})
    table = pa.concat_tables([pq.read_table(f) for f in files])
    return table.sort_by("run")


def summarize(out_dir: str | Path, spec: CampaignSpec) -> dict[str, Any]:
    """Success rate, quantiles, worst runs (with their seeds) and success against each factor."""
    table = load_results(out_dir)
    if table.num_rows == 0:
        return {"runs_done": 0, "runs_total": spec.runs}
    cols = {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}
    q = lambda x: {f"p{p}": float(np.nanpercentile(x, p)) for p in (5, 50, 95)} if np.any(np.isfinite(x)) else {}  # noqa: E731
    order = np.argsort(-np.nan_to_num(cols["final_position_error_m"], nan=np.inf))
    by = {}
    for factor in ("trajectory", "uncertainty_level", "noise_level", "rate_hz", "delay_samples"):
        by[factor] = {str(v): float(np.mean(cols["success"][cols[factor] == v])) for v in np.unique(cols[factor])}
    by["fault"] = {"none": float(np.mean(cols["success"][cols["fault_wheel"] < 0])) if np.any(cols["fault_wheel"] < 0)
                   else None,
                   "faulty": float(np.mean(cols["success"][cols["fault_wheel"] >= 0])) if np.any(cols["fault_wheel"] >= 0)
                   else None}
    return {
        "runs_done": int(table.num_rows), "runs_total": spec.runs,
        "success_rate": float(np.mean(cols["success"])),
        "success_threshold_m": spec.success_threshold_m,
        "rms_position_error_m": q(cols["rms_position_error_m"]),
        "settling_time_s": q(cols["settling_time_s"]),
        "time_in_saturation_s": q(cols["time_in_saturation_s"]),
        "success_by": by,
        "worst_runs": [{"run": int(cols["run"][k]), "seed": int(cols["seed"][k]),
                        "final_position_error_m": float(cols["final_position_error_m"][k])} for k in order[:10]],
        "steps": int(np.sum(cols["rate_hz"] * spec.duration)),
    }


def rerun(out_dir: str | Path, run: int) -> Any:
    """Reproduce one run of a campaign alone: ``(inputs drawn, trajectory, BatchResult of one run)``."""

    out = Path(out_dir)
    try:
        stored = json.loads((out / "spec.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{str(out)!r} is not a campaign folder (no spec.json)") from None
    spec = replace(CampaignSpec(), **{k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items()})
    if not 0 <= run < spec.runs:
        raise ConfigError(f"--run must be in [0, {spec.runs - 1}], got {run}")
    design = Design.load(out / "gains.json")
    d = draw_run(spec, design.params, run)
    return d, spec.make_trajectory(d["trajectory"]), simulate_batch(
        design, spec.make_trajectory(d["trajectory"]), initial_states=np.array([[d[f"q0_{n}"] for n in STATE_NAMES]]),
        params=[RobotParams.from_mapping(d["params"])], duration=spec.duration, rate=d["rate_hz"],
        noise_std=np.array(spec.noise_std) * d["noise_level"], seeds=np.array([d["noise_seed"]], dtype=np.uint64),
        delay_samples=np.array([d["delay_samples"]]), fault_wheel=np.array([d["fault_wheel"]]),
        fault_time=np.array([d["fault_time_s"]]), fault_gain=np.array([d["fault_gain"]]), record_rate=d["rate_hz"],
    )


def campaign_figures(out_dir: str | Path, *, worst: int = 3) -> list[Path]:
    """Distributions of the metrics, success against each factor, and the worst runs' paths (PNG and SVG)."""

    plt = _pyplot()
    out = Path(out_dir)
    table = load_results(out)
    cols = {name: np.asarray(table.column(name).to_numpy(zero_copy_only=False)) for name in table.column_names}
    written: list[Path] = []
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    for ax, (name, label) in zip(axes.ravel(), (("final_position_error_m", "final position error [m]"),
                                                ("rms_position_error_m", "RMS position error [m]"),
                                                ("settling_time_s", "2 % settling time [s]"),
                                                ("time_in_saturation_s", "time in saturation [s]"))):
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
    for ax, (factor, label) in zip(axes, (("uncertainty_level", "parameter spread"), ("noise_level", "noise level"),
                                         ("rate_hz", "controller rate [Hz]"), ("delay_samples", "input delay [samples]"))):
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

