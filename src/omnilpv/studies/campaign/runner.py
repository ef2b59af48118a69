"""Running a campaign: chunks of runs (one compiled batch call per controller rate) in this process or on Dask.
Everything that would make every chunk fail (a controller rate below the design's bound, a
trajectory that ``omnilpv run`` would refuse, an unreachable ``scheduler``) is refused before the
folder is touched; a failing chunk is retried, then reported in ``failed_chunks.json`` and the
summary; an interrupted campaign resumes where it stopped, with no chunk done twice.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ...control.design import Design
from ...control.robust_saturation import CertifiedPromise, promise_of, promise_violations
from ...errors import ConfigError, OmnilpvError
from ...fault.campaign_faults import faults_of, ftc_rows
from ...io import write_json
from ...robot.params import RobotParams
from ...sim.batch import simulate_batch
from ...validate import count
from .draws import draw_run, sensing_of
from .spec import STATE_NAMES, CampaignSpec, chunk_runs, timing_of
from .store import (
    CAMPAIGN_FORMAT,
    campaign_key,
    check_inputs,
    checksum,
    done_chunks,
    quarantine,
    read_campaign_folder,
    stored_design,
    write_chunk,
)
from .summary import summarize

__all__ = [
    "run_campaign",
    "run_chunk",
    "certificate_columns",
    "check_scheduler",
    "PROMISE_CHECK_RATE",
    "SCHEDULER_TIMEOUT_S",
]

#: Seconds to wait for a ``scheduler`` to answer before the campaign is refused.
SCHEDULER_TIMEOUT_S = 5.0


#: Rate [Hz] at which a run's error is checked against a robust design's promise (at most; a divisor of the rate).
PROMISE_CHECK_RATE = 100.0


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
        faults = [faults_of(d, p.u_max, spec.duration) for d, p in zip(group, plants, strict=True)]
        batch = simulate_batch(
            design,
            spec.make_trajectory(index),
            initial_state=np.array([[d[f"q0_{n}"] for n in STATE_NAMES] for d in group]),
            plant=plants,
            faults=faults,
            duration=spec.duration,
            rate=rate,
            noise_std=np.array([np.array(spec.noise_std) * d["noise_level"] for d in group]),
            seed=np.array([d["noise_seed"] for d in group], dtype=np.uint64),
            delay=np.array([d["delay_samples"] for d in group], dtype=np.int64),
            timing=[timing_of(d) for d in group],
            record_rate=None if promise is None else _record_rate(rate),
            **sensing_of(spec, design, group),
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
                plant=plants,
                faults=faults,
                initial_state=np.array([[d[f"q0_{n}"] for n in STATE_NAMES] for d in group]),
                noise_std=np.array([np.array(spec.noise_std) * d["noise_level"] for d in group]),
                seed=np.array([d["noise_seed"] for d in group], dtype=np.uint64),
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


def _mujoco_rows(spec: CampaignSpec, design: Any, draws: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The runs of a chunk on the MuJoCo robot, one :func:`omnilpv.simulate` each (no batch kernel)."""
    from ...errors import SimulationError
    from ...plants import Mechanics, MujocoPlant
    from ...sim.kernels import batch_metric_names
    from ...sim.simulate import simulate

    mechanics = Mechanics.from_mapping(spec.mechanics)
    rows = []
    for d in draws:
        plant = MujocoPlant(RobotParams.from_mapping(d["params"]), mechanics=mechanics)
        names = batch_metric_names(design.params.n_wheels)
        values: dict[str, float] = {name: math.nan for name in names}
        try:
            faults = faults_of(d, plant.params.u_max, spec.duration)
            result = simulate(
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
            values.update({k: math.nan if v is None else float(v) for k, v in result.metrics.items() if k in names})
            values.update(
                {f"peak_voltage_{j}_V": float(np.max(np.abs(result.u[:, j]))) for j in range(result.u.shape[1])}
            )
            values["status"] = 0.0
        except SimulationError:
            values["status"] = 1.0
        row = {key: v for key, v in d.items() if key != "params"}
        row.update(values)
        row["success"] = bool(values["status"] == 0 and values["final_position_error_m"] < spec.success_threshold_m)
        rows.append(row)
    return rows


def _record_rate(rate: float) -> float:
    """The largest rate at most :data:`PROMISE_CHECK_RATE` that divides ``rate`` (``rate / k``, ``k`` an integer)."""
    return rate / max(1, math.ceil(rate / PROMISE_CHECK_RATE - 1e-9))


def certificate_columns(
    promise: CertifiedPromise, draws: list[dict[str, Any]], plants: list[RobotParams], batch: Any, *, on_path: bool
) -> list[dict[str, Any]]:
    """Per run: whether a robust design's certificate covers it, and whether it broke the promise.

    Covered (``cert_covered``): the run follows the design's trajectory (``on_path``) for no longer
    than the design covers, the robot's coefficients lie in the proven box, the initial error
    ``e = q_r - q`` has ``V <= 1`` (inside ``E``), the rate is at least the proven sampled-data
    rate, and there is no fault, no input delay and the ideal hardware timing (the proof has none of them). Measurement noise is
    not in the proof either: the summary counts noise-free covered runs on their own.
    Broke the promise (``cert_left``): ``V > 1`` at some recorded sample, or ``V > level_F`` at some
    sample from ``T`` on (checked at the recorded rate, :data:`PROMISE_CHECK_RATE` at most).
    """
    found = promise_violations(promise, batch.t, batch.qr - batch.q)
    out = []
    for k, (d, plant) in enumerate(zip(draws, plants, strict=False)):
        in_box = promise.covers_robot(plant)
        in_E = bool(found["V0"][k] <= promise.level_E)
        fast = bool(d["rate_hz"] >= promise.min_rate_hz)
        healthy = bool(d["fault_wheel"] < 0)
        prompt = bool(d["delay_samples"] == 0 and timing_of(d).ideal)  # the proof has no delay, jitter or PWM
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
    through the batch kernel's threads. On one machine that is the fastest: a local cluster adds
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
        check_inputs(stored["inputs"], inputs, out)
        design = stored_design(out, stored["design_sha256"]) if (out / "gains.json").exists() else spec.make_design()
        if design.to_dict()["sha256"] != stored["design_sha256"]:
            raise ConfigError(
                f"campaign in {str(out)!r}: its design could not be made again as it was (gains.json "
                "is missing and the design now differs): start afresh in a new --out folder"
            )
    else:
        design = spec.make_design()
    spec.check_runs(design)
    design_sha256 = design.to_dict()["sha256"]
    key = campaign_key(identity, inputs, design_sha256)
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
            write_json(out / "spec.json", {**doc, "checksum": checksum(json.loads(json.dumps(doc, default=list)))})
        if stored is None or not (out / "gains.json").exists():
            design.save(out / "gains.json")
        quarantined = quarantine(out, spec, key)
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
    todo = [c for c in range(spec.n_chunks) if c not in done_chunks(out)]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    failed: dict[int, str] = {}
    start = time.perf_counter()
    done_runs = 0
    total = sum(len(chunk_runs(spec, c)) for c in todo)

    def finished(chunk: int, rows: list[dict[str, Any]]) -> None:
        nonlocal done_runs
        write_chunk(out, chunk, rows, key)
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
