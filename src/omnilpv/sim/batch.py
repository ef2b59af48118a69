"""Many closed loops at once: ``simulate_batch`` runs N sampled-data loops, on the model in parallel over the cores.
Its keywords are those of :func:`omnilpv.simulate`, each per run or shared; the design, the
trajectory, the rate and the duration are shared. On the model robot the per-run metrics
are computed inside the compiled kernel, so memory stays ``O(N)`` unless decimated
trajectories are asked for; other engines and plants run the N loops one after another.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..control.design import Design
from ..errors import ConfigError, SimulationError
from ..robot.params import RobotParams
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import WheelFault
from .compiled_sensing import takes_compiled_sensing
from .runs import (
    MAX_RUNS,
    BatchResult,
    FaultTolerance,
    Result,
    Runs,
    check_design,
    prepare_runs,
    renamed_keywords,
    run_model_batch,
    stack_results,
)
from .sensing import Estimator, Sensors
from .simulate import (
    Plant,
    check_engine,
    check_sensing,
    compiled_sensing_batch,
    refuse_for_plant,
    refuse_timing_with_ftc,
    simulate,
)
from .timing import Timing

__all__ = ["BatchResult", "simulate_batch", "MAX_RUNS"]

#: Old keyword names of :func:`simulate_batch` (deprecated) and their new ones.
_RENAMED = {"initial_states": "initial_state", "params": "plant", "seeds": "seed", "delay_samples": "delay"}


def simulate_batch(
    design: Design,
    trajectory: Trajectory | None = None,
    *,
    n_runs: int | None = None,
    duration: float = 20.0,
    rate: float = 1000.0,
    initial_state: np.ndarray | None = None,
    initial_reference: np.ndarray | None = None,
    plant: RobotParams | Sequence[RobotParams] | Plant | None = None,
    substeps: int = 1,
    engine: str = "compiled",
    faults: Sequence[Sequence[WheelFault] | WheelFault | None] | None = None,
    noise_std: np.ndarray | None = None,
    seed: int | np.ndarray = 0,
    delay: int | np.ndarray = 0,
    timing: Timing | Sequence[Timing] | None = None,
    ftc: FaultTolerance | None = None,
    sensors: Sensors | Sequence[Sensors] | None = None,
    estimator: Estimator | None = None,
    record_rate: float | None = None,
) -> BatchResult:
    """Run N closed loops of :func:`omnilpv.simulate`; the same keywords, each per run or shared.

    Parameters
    ----------
    n_runs
        Number of runs N when no per-run argument fixes it.
    initial_state, initial_reference
        ``(6,)`` for every run or ``(N, 6)``; zero and the path's start by default.
    plant
        The design's model (default), a :class:`RobotParams` for every run, N of them, or a
        :class:`~omnilpv.sim.simulate.Plant` object (its runs one after another).
    substeps, engine
        As in :func:`omnilpv.simulate`; ``engine="compiled"`` runs the compiled per-run loop on
        all of numba's threads (:func:`~omnilpv.sim.kernels.run_parallel`), any other engine the runs one after
        another.
    faults
        N entries, each the run's wheel faults (a :class:`~omnilpv.robot.wheel_faults.WheelFault`,
        several, or None).
    noise_std, seed
        Measurement noise ``(6,)`` or ``(N, 6)``, from each run's own splitmix64 stream: ``seed``
        an integer (run ``r`` gets ``seed + r``) or N of them; the same numbers on any thread.
    delay
        Input delay in samples, one for all or N of them.
    timing
        The controller's hardware (:class:`~omnilpv.sim.timing.Timing`), one for all or N of them; the
        jitter of run ``r`` is drawn from its own seed.
    ftc
        A fault-tolerant scheme (:class:`omnilpv.fault.ftc.FTC`); ``detection`` then holds the
        detector's findings per run.
    sensors, estimator
        As in :func:`omnilpv.simulate`; ``q_hat`` then holds the estimates (decimated as ``q``). An
        :class:`~omnilpv.estimation.LPVObserver` with a :class:`~omnilpv.estimation.SensorSuite` (with a pose)
        or :class:`~omnilpv.sim.compiled_sensing.SplitmixSensors` on the model with the ideal timing: the runs side
        by side in the compiled sensing loop, run ``r`` the single run of its seed, and ``sensors`` may then
        be one per run (N of them). Otherwise the runs one after another in the NumPy loop, the same objects
        reset for each run with its seed.
    record_rate
        Keep the trajectories decimated to this rate [Hz] (must divide ``rate``); none by default.

    Returns
    -------
    BatchResult
        The fields of :class:`~omnilpv.sim.simulate.Result` with a leading run axis; a run that
        diverged has ``status`` 1 (it does not raise).
    """
    return _batch(
        design,
        trajectory,
        n_runs=n_runs,
        duration=duration,
        rate=rate,
        initial_state=initial_state,
        initial_reference=initial_reference,
        plant=plant,
        substeps=substeps,
        engine=engine,
        faults=faults,
        noise_std=noise_std,
        seed=seed,
        delay=delay,
        timing=timing,
        ftc=ftc,
        sensors=sensors,
        estimator=estimator,
        record_rate=record_rate,
    )


def _batch(
    design: Any,
    trajectory: Any = None,
    *,
    n_runs: Any = None,
    duration: Any = 20.0,
    rate: Any = 1000.0,
    initial_state: Any = None,
    initial_reference: Any = None,
    plant: Any = None,
    substeps: Any = 1,
    engine: Any = "compiled",
    faults: Any = None,
    noise_std: Any = None,
    seed: Any = 0,
    delay: Any = 0,
    timing: Any = None,
    ftc: Any = None,
    sensors: Any = None,
    estimator: Any = None,
    record_rate: Any = None,
) -> BatchResult:
    design = check_design(design)
    engine = check_engine(engine)
    compiled = takes_compiled_sensing(sensors, estimator, engine=engine, ftc=ftc)
    if isinstance(sensors, (list, tuple)) and not compiled:
        raise ConfigError(
            "sensors: one per run runs in the compiled sensing kernel only (engine 'compiled', an LPVObserver, each "
            "a SensorSuite with a pose or SplitmixSensors); give one Sensors object for the NumPy loop"
        )
    sensing = check_sensing(
        sensors[0] if isinstance(sensors, (list, tuple)) else sensors,
        estimator,
        engine=engine,
        ftc=ftc,
        plant=None if isinstance(plant, (list, tuple)) else plant,
    )
    if ftc is not None and not isinstance(ftc, FaultTolerance):
        raise ConfigError(
            f"ftc must be a fault-tolerant scheme such as omnilpv.fault.ftc.FTC, got {type(ftc).__name__}"
        )
    other_plant = plant is not None and not isinstance(plant, RobotParams) and isinstance(plant, Plant)
    if other_plant:
        refuse_for_plant(
            plant, substeps=(substeps, 1), engine=(engine, "compiled"), ftc=(ftc, None), timing=(timing, None)
        )
    runs = prepare_runs(
        design,
        trajectory,
        n_runs=n_runs,
        duration=duration,
        rate=rate,
        initial_state=initial_state,
        initial_reference=initial_reference,
        plant=None if other_plant else plant,
        substeps=substeps,
        faults=faults,
        noise_std=noise_std,
        seed=seed,
        delay=delay,
        record_rate=record_rate,
        timing=timing,
    )
    if ftc is not None:
        if engine != "compiled":
            raise ConfigError(f"ftc runs in engine 'compiled' only, got engine {engine!r}")
        refuse_timing_with_ftc(runs)
        return ftc.run_batch(design, runs)
    if sensing and compiled and not other_plant and all(t.ideal for t in runs.timing):
        return compiled_sensing_batch(design, runs, sensors, estimator)
    if isinstance(sensors, (list, tuple)):
        raise ConfigError("sensors: one per run runs on the model robot with the ideal timing only")
    if sensing:
        return _one_by_one(design, runs, None, "numpy", sensors=sensors, estimator=estimator)
    if engine == "compiled" and not other_plant:
        return run_model_batch(design, runs)
    return _one_by_one(design, runs, plant if other_plant else None, engine)


simulate_batch = renamed_keywords(_RENAMED, owner="simulate_batch")(simulate_batch)


def _one_by_one(
    design: Design, runs: Runs, plant: Any, engine: str, *, sensors: Any = None, estimator: Any = None
) -> BatchResult:
    """The runs through :func:`simulate`, one after another (a diverged run: ``status`` 1)."""
    results: list[Result | None] = []
    for r in range(runs.n_runs):
        try:
            results.append(
                simulate(
                    design,
                    runs.trajectory,
                    duration=runs.duration,
                    rate=runs.rate,
                    initial_state=runs.q0[r],
                    initial_reference=runs.qr0[r],
                    plant=runs.plants[r] if plant is None else plant,
                    substeps=runs.substeps,
                    engine=engine,
                    faults=runs.faults[r],
                    noise_std=runs.noise_std[r] if np.any(runs.noise_std[r] > 0) else None,
                    seed=int(runs.seed[r]),
                    delay=int(runs.delay[r]),
                    timing=None if runs.timing[r].ideal else runs.timing[r],
                    sensors=sensors,
                    estimator=estimator,
                )
            )
        except SimulationError:
            results.append(None)
    return stack_results(results, runs, "mujoco" if plant is not None else engine)
