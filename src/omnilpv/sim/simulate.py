"""Sampled-data closed-loop simulation: the Section 5 experiment and any other run.
Each controller sample ``t_k = k / rate``: read the robot state ``q_k`` (plus measurement
noise, if any); compute ``u^r_k`` from (23)-(26) with the desired rates at the mid-point
``t_k + dt/2`` of the hold interval; schedule the gain on ``(th1, th2, th3)`` and the heading's
region and apply ``u_k = sat(u^r_k - K e_k)`` (after the input delay, if any); advance the
reference model one step on the held sample ``q_k``; integrate the robot with ``u_k`` held (RK4,
``substeps`` steps per sample). Engines: ``"compiled"`` (numba, :mod:`omnilpv.sim.kernels`),
``"numpy"`` (the plain reference path around :class:`omnilpv.control.controller.Controller`),
and registered ones (``"c"``); plants: the model or any :class:`Plant`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from ..control.controller import STATUS_OK as CONTROLLER_OK
from ..control.controller import Controller, rk4_step
from ..control.design import Design, is_paper_model
from ..errors import ConfigError, SimulationError
from ..robot.dynamics import dynamics
from ..robot.model import robot_derivative
from ..robot.params import RobotParams
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import WheelFault, check_faults, faulty_robot_derivative, kernel_faults
from ..validate import state_vector
from .compiled_sensing import compiled_sensors, run_sensing_batch, takes_compiled_sensing
from .kernels import STATUS_OK, NoiseStream, closed_loop
from .metrics import tracking_metrics, tracking_metrics_compiled
from .runs import (
    CSV_COLUMNS,
    MAX_DELAY,
    MAX_SAMPLES,
    FaultTolerance,
    Result,
    Runs,
    check_design,
    check_positive,
    check_rate,
    check_substeps,
    check_trajectory_argument,
    circle_path,
    desired_positions,
    desired_rates,
    integers,
    kernel_array,
    kernel_input,
    prepare_runs,
    run_model_batch,
    sample_count,
    sample_trajectory,
)
from .sensing import Estimator, FullState, Passthrough, Sensors, WheelOdometry, read_estimate, sensing_pair
from .timing import IDEAL, Timing, applied_voltages, sample_offsets

__all__ = [
    "Result",
    "simulate",
    "Plant",
    "register_engine",
    "ENGINES",
    "CSV_COLUMNS",
    "MAX_SAMPLES",
    "check_design",
    "check_rate",
    "check_substeps",
    "check_trajectory_argument",
    "sample_count",
    "sample_trajectory",
    "desired_positions",
    "desired_rates",
    "kernel_array",
    "kernel_input",
    "result_of_run",
    "Sensors",
    "Estimator",
    "FullState",
    "Passthrough",
]


@runtime_checkable
class Plant(Protocol):
    """A robot that runs the sampled controller on itself, such as :class:`omnilpv.plants.MujocoPlant`.

    ``simulate(design, plant=p, ...)`` calls ``p.closed_loop`` with the checked options; the
    plant steps its own physics between samples (so ``substeps`` and ``engine`` do not apply). A plant
    that measures its own sensors sets ``takes_sensors = True`` and takes ``sensors=`` and ``estimator=``
    too (given only when the run has them).
    """

    def closed_loop(
        self,
        design: Design,
        trajectory: Trajectory,
        *,
        duration: float,
        rate: float,
        initial_state: np.ndarray | None,
        initial_reference: np.ndarray | None,
        faults: Sequence[WheelFault],
        noise_std: np.ndarray | None,
        seed: int,
        delay: int,
    ) -> Result:
        """The closed loop on this plant."""
        ...


#: Engines beyond ``"compiled"`` and ``"numpy"``, by name: ``run(design, plant, dt, substeps, desired_rates,
#: q0, qr0, *, desired, rate) -> (q, qr, u, ur, saturated)``. :mod:`omnilpv.export` registers ``"c"`` and
#: ``"c-float"`` (the generated C controller in the loop, with this plant) without this layer importing it.
ENGINES: dict[str, Callable[..., tuple[np.ndarray, ...]]] = {}


#: Registered engines whose controller also runs in the loop with sensors and an estimator: ``name -> factory``,
#: ``factory(design, rate)`` an object with :class:`~omnilpv.control.Controller`'s ``init``, ``step``, ``status``,
#: ``qr``, ``ur`` and ``saturated``.
LOOP_CONTROLLERS: dict[str, Callable[[Design, float], Any]] = {}


def register_engine(
    name: str, run: Callable[..., tuple[np.ndarray, ...]], *, controller: Callable[[Design, float], Any] | None = None
) -> None:
    """Make ``simulate(..., engine=name)`` run the loop with ``run`` (see :data:`ENGINES`); with
    ``controller``, its controller runs the loop with sensors and an estimator too (:data:`LOOP_CONTROLLERS`)."""
    ENGINES[name] = run
    if controller is not None:
        LOOP_CONTROLLERS[name] = controller


def check_engine(engine: Any) -> str:
    """``engine`` when it is ``"compiled"``, ``"numpy"`` or a registered one, else a ConfigError."""
    if engine not in ("compiled", "numpy", *ENGINES):
        names = ", ".join(repr(e) for e in ("compiled", "numpy", *ENGINES))
        raise ConfigError(f"engine must be one of {names}, got {engine!r}")
    return engine


def refuse_for_plant(plant: Any, **given: tuple[Any, Any]) -> None:
    """A ConfigError naming the options (``name=(value, default)``) a :class:`Plant` object cannot take."""
    unsupported = [name for name, (value, default) in given.items() if value is not default and value != default]
    if unsupported:
        raise ConfigError(
            f"{', '.join(unsupported)} cannot be set for a {type(plant).__name__} plant: the "
            "physics engine steps the robot between samples itself"
        )


def simulate(
    design: Design,
    trajectory: Trajectory | None = None,
    *,
    duration: float = 20.0,
    rate: float = 1000.0,
    initial_state: np.ndarray | None = None,
    initial_reference: np.ndarray | None = None,
    plant: RobotParams | Plant | None = None,
    substeps: int = 1,
    engine: Literal["compiled", "numpy"] | str = "compiled",
    faults: Sequence[WheelFault] | WheelFault | None = None,
    noise_std: np.ndarray | None = None,
    seed: int = 0,
    delay: int = 0,
    timing: Timing | None = None,
    ftc: FaultTolerance | None = None,
    sensors: Sensors | None = None,
    estimator: Estimator | None = None,
) -> Result:
    """Run the sampled-data closed loop of Section 5 once.

    Parameters
    ----------
    design
        A certified :class:`~omnilpv.control.design.Design`.
    trajectory
        Desired path; the paper's ``Circle(radius=2, period=20)`` by default.
    duration, rate
        Length of the run [s] and controller rate [Hz] (1 kHz in the paper's setting).
    initial_state
        Robot state at ``t = 0``; zero (the paper) by default.
    initial_reference
        Reference-model state at ``t = 0``; the desired state at ``t = 0`` by default.
    plant
        The robot driven: the design's model (default), other :class:`RobotParams`, or a
        :class:`Plant` object such as :class:`omnilpv.plants.MujocoPlant`.
    substeps
        RK4 steps of the model plant per controller sample.
    engine
        ``"compiled"`` (default), ``"numpy"``, or a registered engine (``"c"``, ``"c-float"``:
        the generated C controller, :mod:`omnilpv.export.c_runner`; with noise, a delay, faults or a timing,
        in the NumPy loop).
    faults
        Wheel faults of the plant (:class:`~omnilpv.robot.wheel_faults.WheelFault`, at most one
        per wheel, onset inside the run).
    noise_std, seed
        Measurement noise: six standard deviations ``(x, vx, y, vy, theta, omega)`` of the state
        the controller reads, drawn from the splitmix64 stream of ``seed`` (the same numbers in
        every engine and plant, and as run 0 of ``simulate_batch(seed=seed)``).
    delay
        Input delay in controller samples: the plant gets the voltages of ``delay`` samples
        ago (zero before the first arrives); ``u`` records what it got.
    timing
        The controller's hardware (:class:`~omnilpv.sim.timing.Timing`): sample jitter, computation delay,
        PWM resolution and a sagging battery; ideal by default. ``u`` then records what the bridges apply
        once the computation is done. Engines ``"compiled"`` and ``"numpy"``, on the model.
    ftc
        A fault-tolerant scheme (:class:`omnilpv.fault.ftc.FTC`: detector and virtual actuators);
        ``detection`` then holds the detector's findings.
    sensors, estimator
        What the controller reads (:class:`~omnilpv.sim.sensing.Sensors`, :class:`~omnilpv.sim.sensing.Estimator`;
        defaults :class:`~omnilpv.sim.sensing.FullState` with the run's noise and
        :class:`~omnilpv.sim.sensing.Passthrough`). At each sample the sensors measure the true state and the
        wheel angles, the estimator turns that into ``q_hat`` (recorded as :attr:`Result.q_hat`), and the
        controller reads it. With ``engine="compiled"``, an :class:`~omnilpv.estimation.LPVObserver` and a
        :class:`~omnilpv.estimation.SensorSuite` with a pose (or
        :class:`~omnilpv.sim.compiled_sensing.SplitmixSensors`) on the model robot, the run is the compiled
        sensing kernel (``engine == "compiled"``; the suite's gyro and pose drawn from splitmix64 streams of
        ``seed``, so other draws than the NumPy loop's ``numpy.random`` ones: :mod:`omnilpv.sim.compiled_sensing`);
        with a ``timing``, another estimator or other sensors, the NumPy loop around the Python controller
        (``engine == "numpy"``), or around the generated C one (``"c"``, ``"c-float"``;
        :class:`omnilpv.export.c_runner.CEstimator` runs the C estimator).

    Returns
    -------
    Result
        The run, sample by sample. A run that leaves the finite numbers raises
        :class:`~omnilpv.errors.SimulationError`.
    """
    design = check_design(design)
    trajectory = check_trajectory_argument(trajectory)
    duration = check_positive("duration", duration, "s")
    rate = check_positive("rate", rate, "Hz")
    substeps = check_substeps(substeps)
    n_samples = sample_count(duration, rate)
    check_rate(design, rate)
    engine = check_engine(engine)
    if ftc is not None and not isinstance(ftc, FaultTolerance):
        raise ConfigError(
            f"ftc must be a fault-tolerant scheme such as omnilpv.fault.ftc.FTC, got {type(ftc).__name__}"
        )
    if not is_paper_model(design.params):  # a base of its own: its compiled loop, the NumPy one, or MuJoCo's
        engine = check_base_run(design, engine=engine, plant=plant)
        if engine == "compiled" and (sensors is not None or estimator is not None):
            engine = "numpy"  # sensors and an estimator on a base of its own: the NumPy loop
        if engine == "compiled" and (plant is None or isinstance(plant, RobotParams)):
            runs = prepare_runs(
                design,
                trajectory,
                **_run_options(
                    duration, rate, initial_state, initial_reference, plant, substeps, faults, noise_std, seed, delay
                ),
                timing=timing,
            )
            if ftc is not None:
                refuse_timing_with_ftc(runs)
                return result_of_run(ftc.run_batch(design, runs), engine)
            return result_of_run(run_model_batch(design, runs, metrics=False), engine)  # measured on the records
    sensing = check_sensing(sensors, estimator, engine=engine, ftc=ftc, plant=plant)
    if plant is not None and not isinstance(plant, RobotParams):
        if not isinstance(plant, Plant):
            raise ConfigError(
                "plant must be a RobotParams or a Plant with a closed_loop method (e.g. "
                f"omnilpv.plants.MujocoPlant), got {type(plant).__name__}"
            )
        refuse_for_plant(
            plant, substeps=(substeps, 1), engine=(engine, "compiled"), ftc=(ftc, None), timing=(timing, None)
        )
        # the same checks as for the model, so that every plant sees checked options
        runs = prepare_runs(
            design,
            trajectory,
            **_run_options(duration, rate, initial_state, initial_reference, None, 1, faults, noise_std, seed, delay),
        )
        return plant.closed_loop(
            design,
            trajectory,
            duration=duration,
            rate=rate,
            initial_state=None if initial_state is None else runs.q0[0].copy(),
            initial_reference=None if initial_reference is None else runs.qr0[0].copy(),
            faults=runs.faults[0],
            noise_std=None if noise_std is None else runs.noise_std[0].copy(),
            seed=int(runs.seed[0]),
            delay=int(runs.delay[0]),
            **({"sensors": sensors, "estimator": estimator} if sensing else {}),
        )
    if sensing and takes_compiled_sensing(sensors, estimator, engine=engine, ftc=ftc):
        runs = prepare_runs(
            design,
            trajectory,
            **_run_options(
                duration, rate, initial_state, initial_reference, plant, substeps, faults, noise_std, seed, delay
            ),
            timing=timing,
        )
        if all(t.ideal for t in runs.timing):  # with a timing: the NumPy loop below
            return result_of_run(compiled_sensing_batch(design, runs, sensors, estimator), engine)
    if sensing and engine not in LOOP_CONTROLLERS:
        engine = "numpy"  # the loop with sensors runs the Python Controller, or a registered engine's (the C)
    plant = design.params if plant is None else plant
    integers("seed", seed, 1, 0, 2**64 - 1)  # checked on every path, used where there is noise
    plain = (
        noise_std is None
        and int(integers("delay", delay, 1, 0, MAX_DELAY)[0]) == 0
        and ftc is None
        and timing is None
        and not (faults and engine in LOOP_CONTROLLERS)  # the C controller drives a faulty plant in the NumPy loop
    )
    if not plain or engine == "numpy" or sensing:
        runs = prepare_runs(
            design,
            trajectory,
            **_run_options(
                duration, rate, initial_state, initial_reference, plant, substeps, faults, noise_std, seed, delay
            ),
            timing=timing,
        )
        if ftc is not None:
            if engine != "compiled":
                raise ConfigError(f"ftc runs in engine 'compiled' only, got engine {engine!r}")
            refuse_timing_with_ftc(runs)
            return result_of_run(ftc.run_batch(design, runs), engine)
        if engine == "compiled":
            return result_of_run(run_model_batch(design, runs), engine)
        if engine == "numpy" or engine in LOOP_CONTROLLERS:
            return _numpy_result(design, runs, sensors=sensors, estimator=estimator, sensing=sensing, engine=engine)
        raise ConfigError(
            f"engine {engine!r} runs without noise_std, delay and timing; measurement noise, input delays and the "
            "controller's timing need "
            "engine 'compiled' or 'numpy'"
        )
    faults = check_faults(
        (faults,) if isinstance(faults, WheelFault) else faults,
        duration=duration,
        u_max=plant.u_max,
        n_wheels=plant.n_wheels,
    )
    dt = 1.0 / rate
    q0 = _state("initial_state", initial_state, np.zeros(6))
    qr0 = _state("initial_reference", initial_reference, trajectory.initial_reference_state())
    t = np.arange(n_samples + 1) * dt
    circle = circle_path(trajectory, t, dt) if engine == "compiled" else None
    if circle is None:
        rates, desired = desired_rates(trajectory, t, dt), desired_positions(trajectory, t)
    else:  # the Section 5 circle: the loop samples it itself, NumPy only the heading
        rates, desired = None, circle[1]
    if engine == "compiled":
        sampled = None if circle is None else (circle[0], t, desired)
        q, qr, u, ur, sat = _run_compiled(design, plant, dt, substeps, rates, q0, qr0, faults, circle=sampled)
        metrics = tracking_metrics_compiled(t, q, qr, desired, u, sat)
    else:
        if faults:
            raise ConfigError(
                f"engine {engine!r} drives a healthy plant; wheel faults need engine 'compiled' or 'numpy'"
            )
        q, qr, u, ur, sat = ENGINES[engine](design, plant, dt, substeps, rates, q0, qr0, desired=desired, rate=rate)
        metrics = tracking_metrics(t, q, qr, desired, u, sat)
    return Result(t, q, qr, u, ur, desired, sat, metrics, rate, engine)


def _plant_rhs(
    plant: RobotParams, co_plant: Any, faults: Sequence[WheelFault], u: np.ndarray, t: float
) -> Callable[[np.ndarray], np.ndarray]:
    """The plant's right-hand side with ``u`` held (faulty at the fault levels of ``t``); ``co_plant`` None: a base
    of its own, on the model of its wheels (:func:`omnilpv.robot.dynamics`)."""
    if faults:
        return lambda x: faulty_robot_derivative(x, u, t, faults, plant)
    if co_plant is None:
        return lambda x: dynamics(plant, x, u)
    return lambda x: robot_derivative(x, u, co_plant)


def check_base_run(design: Design, *, engine: str, plant: Any) -> str:
    """The engine that runs a design for a base other than the paper's ring (``"compiled"``: the loop of
    :mod:`omnilpv.sim.base_kernels`), or a ConfigError naming what such a run cannot take."""
    if engine not in ("compiled", "numpy", *LOOP_CONTROLLERS):
        raise ConfigError(
            f"engine {engine!r} is built for the paper's ring of four wheels; this design's base has "
            f"{design.params.n_wheels} wheels ({design.params.structure} structure): use engine 'compiled', "
            "'numpy' or the C ('c', 'c-float')"
        )
    robot = plant if isinstance(plant, RobotParams) else getattr(plant, "params", None)
    if plant is not None and not isinstance(robot, RobotParams):
        raise ConfigError(
            f"a design for a base of its own runs on the model robot or a MuJoCo robot, got plant {type(plant).__name__}"
        )
    if robot is not None and robot.n_wheels != design.params.n_wheels:
        raise ConfigError(f"plant has {robot.n_wheels} wheels, the design's base {design.params.n_wheels}")
    return engine


def refuse_timing_with_ftc(runs: Runs) -> None:
    """The fault-tolerant loop runs on ideal hardware: a timing other than the ideal is refused by name."""
    if any(not t.ideal for t in runs.timing):
        raise ConfigError("timing runs without ftc (the fault-tolerant loop assumes the ideal hardware); drop one")


def _run_options(
    duration: float,
    rate: float,
    initial_state: Any,
    initial_reference: Any,
    plant: Any,
    substeps: int,
    faults: Any,
    noise_std: Any,
    seed: Any,
    delay: Any,
) -> dict[str, Any]:
    return dict(
        n_runs=1,
        duration=duration,
        rate=rate,
        initial_state=initial_state,
        initial_reference=initial_reference,
        plant=plant,
        substeps=substeps,
        faults=faults,
        noise_std=noise_std,
        seed=seed,
        delay=delay,
        record_rate=None,
        single=True,
    )


def result_of_run(batch: Any, engine: str) -> Result:
    """Run 0 of a fully recorded :class:`~omnilpv.sim.runs.BatchResult` as a :class:`Result` (metrics from its
    trajectories, plus the batch's own that they do not give); a ConfigError-free SimulationError if it diverged."""
    if int(batch.metrics["status"][0]) != STATUS_OK:
        raise SimulationError(
            "the closed loop diverged (non-finite state); lower the initial error, raise the rate, or check "
            "the plant parameters"
        )
    q, qr, u, ur, sat = batch.q[0], batch.qr[0], batch.u[0], batch.ur[0], batch.saturated[0]
    metrics = tracking_metrics_compiled(batch.t, q, qr, batch.desired, u, sat)
    for name, values in batch.metrics.items():
        if name != "status" and name not in metrics:
            metrics[name] = float(values[0])
    detection = {name: values[0] for name, values in batch.detection.items()}
    q_hat = None if batch.q_hat is None else batch.q_hat[0]
    return Result(batch.t, q, qr, u, ur, batch.desired, sat, metrics, batch.rate, engine, detection, q_hat)


def compiled_sensing_batch(design: Design, runs: Runs, sensors: Any, estimator: Any) -> Any:
    """The runs in the compiled sensing kernel (:func:`~omnilpv.sim.compiled_sensing.run_sensing_batch`), for
    sensors and an estimator that :func:`~omnilpv.sim.compiled_sensing.takes_compiled_sensing` accepted:
    ``sensors`` one for all or one per run; the run's ``noise_std`` refused as in the NumPy loop."""
    many = sensors if isinstance(sensors, (list, tuple)) else [sensors]
    sensing_pair(many[0], estimator, np.max(runs.noise_std, axis=0))  # noise_std is FullState's, refused here
    chosen = [s for s in map(compiled_sensors, many) if s is not None]  # all of them, as they were accepted
    return run_sensing_batch(design, runs, chosen if isinstance(sensors, (list, tuple)) else chosen[0], estimator)


def check_sensing(sensors: Any, estimator: Any, *, engine: str, ftc: Any, plant: Any) -> bool:
    """Whether the run has sensors or an estimator (checked: their protocols, and the loop that runs them)."""
    if sensors is None and estimator is None:
        return False
    if sensors is not None and not isinstance(sensors, Sensors):
        raise ConfigError(
            "sensors must have reset(q0, *, seed) and measure(t, q, wheel_angles) (omnilpv.sim.Sensors, e.g. "
            f"omnilpv.FullState()), got {type(sensors).__name__}"
        )
    if estimator is not None and not isinstance(estimator, Estimator):
        raise ConfigError(
            "estimator must have reset(q0, *, rate) and update(t, u_applied, measurement) (omnilpv.sim.Estimator, "
            f"e.g. omnilpv.Passthrough()), got {type(estimator).__name__}"
        )
    if engine not in ("compiled", "numpy", *LOOP_CONTROLLERS):
        names = ", ".join(repr(e) for e in ("compiled", "numpy", *LOOP_CONTROLLERS))
        raise ConfigError(f"sensors and estimator run in engine {names}, got engine {engine!r}")
    if ftc is not None:
        raise ConfigError("ftc cannot be combined with sensors or estimator: the fault-tolerant loop reads the state")
    if plant is not None and not isinstance(plant, RobotParams) and not getattr(plant, "takes_sensors", False):
        raise ConfigError(
            f"sensors and estimator run on the model robot or on a plant that reads them (takes_sensors = True, "
            f"as omnilpv.plants.MujocoPlant), got plant {type(plant).__name__}"
        )
    return True


def _state(name: str, value: np.ndarray | None, default: np.ndarray) -> np.ndarray:
    return default.astype(float) if value is None else state_vector(name, value)


def _numpy_result(
    design: Design,
    runs: Runs,
    *,
    sensors: Sensors | None = None,
    estimator: Estimator | None = None,
    sensing: bool = False,
    engine: str = "numpy",
) -> Result:
    """One run of ``runs`` (N = 1) in the plain NumPy loop, with its noise and delay (and its sensors and
    estimator, when ``sensing``: their defaults :class:`FullState` with the run's noise and :class:`Passthrough`)."""
    positional = (design, runs.plants[0], runs.dt, runs.substeps, runs.desired, runs.q0[0], runs.qr0[0], runs.faults[0])
    args: dict[str, Any] = {
        "delay": int(runs.delay[0]),
        "desired": runs.desired_pos,
        "timing": runs.timing[0],
        "seed": int(runs.seed[0]),
    }
    if sensing:
        args["sensors"], args["estimator"] = sensing_pair(sensors, estimator, runs.noise_std[0])
        if engine in LOOP_CONTROLLERS:
            args["controller"] = LOOP_CONTROLLERS[engine](design, runs.rate)
        q, qr, u, ur, sat, q_hat = _run_numpy(*positional, **args)
        metrics = tracking_metrics(runs.t, q, qr, runs.desired_pos, u, sat)
        return Result(runs.t, q, qr, u, ur, runs.desired_pos, sat, metrics, runs.rate, engine, q_hat=q_hat)
    args["noise"] = NoiseStream(int(runs.seed[0]), runs.noise_std[0])
    if engine in LOOP_CONTROLLERS:
        args["controller"] = LOOP_CONTROLLERS[engine](design, runs.rate)
    q, qr, u, ur, sat = _run_numpy(*positional, **args)
    metrics = tracking_metrics(runs.t, q, qr, runs.desired_pos, u, sat)
    return Result(runs.t, q, qr, u, ur, runs.desired_pos, sat, metrics, runs.rate, engine)


def _run_compiled(
    design: Design,
    plant: RobotParams,
    dt: float,
    substeps: int,
    desired_rates: np.ndarray | None,
    q0: np.ndarray,
    qr0: np.ndarray,
    faults: Sequence[WheelFault] = (),
    *,
    circle: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, ...]:
    """The compiled loop on ``desired_rates`` (N, 6); or, with ``circle = (path, t, desired)``
    (:func:`~omnilpv.sim.runs.circle_path`), on the circle the loop samples itself, writing ``x_d, y_d`` into
    ``desired``."""
    if circle is None:
        assert desired_rates is not None
        n = desired_rates.shape[0]
        path, grid, out_pos = np.empty(0), np.empty(0), np.empty((0, 3))
        rates = kernel_input(desired_rates)
    else:
        path, grid, out_pos = circle
        n = grid.size
        rates = np.empty((0, 6))
    out_q, out_qr = np.empty((n, 6)), np.empty((n, 6))
    out_u, out_ur = np.empty((n, 4)), np.empty((n, 4))
    out_sat = np.empty(n, dtype=np.bool_)
    status = closed_loop(
        kernel_array(design.coefficients.as_array()),
        kernel_array(plant.coefficients().as_array()),
        kernel_array(design.box.lower),
        kernel_array(design.box.upper),
        float(design.partition.offset),
        kernel_array(design.gains),
        float(dt),
        int(substeps),
        rates,
        kernel_array(q0),
        kernel_array(qr0),
        out_q,
        out_qr,
        out_u,
        out_ur,
        out_sat,
        path,
        grid,
        out_pos,
        kernel_array(kernel_faults(faults, plant)),
    )
    if status != STATUS_OK:
        raise SimulationError(
            f"the closed loop diverged (non-finite state, kernel status {status}); "
            "lower the initial error, raise the rate, or check the plant parameters"
        )
    return out_q, out_qr, out_u, out_ur, out_sat


def _run_numpy(
    design: Design,
    plant: RobotParams,
    dt: float,
    substeps: int,
    desired_rates: np.ndarray,
    q0: np.ndarray,
    qr0: np.ndarray,
    faults: Sequence[WheelFault] = (),
    *,
    noise: NoiseStream | None = None,
    delay: int = 0,
    desired: np.ndarray | None = None,
    sensors: Sensors | None = None,
    estimator: Estimator | None = None,
    seed: int = 0,
    timing: Timing = IDEAL,
    controller: Any = None,
) -> tuple[np.ndarray, ...]:
    """The plain NumPy loop around :class:`Controller` (matrix products where the kernel has explicit sums).

    ``noise`` adds the measurement noise the controller reads; ``delay`` holds the voltages
    back that many samples (zero before the first arrives); ``u`` records what the plant got.
    With ``sensors`` and ``estimator`` (both, or neither): at each sample ``t_k`` the sensors measure the
    true state and the wheel angles (integrated on the plant's RK4 stages, :class:`WheelOdometry`), the
    estimator is given the voltages of the previous hold and the measurement, and the controller reads its
    ``q_hat``; the estimates are returned as a sixth array. ``timing``: the hold from ``t_k`` (jittered,
    :func:`~omnilpv.sim.timing.sample_offsets` of ``seed``) to ``t_(k+1)`` drives the previous sample's applied
    voltages until the computation is done, then :func:`~omnilpv.sim.timing.applied_voltages`.
    """
    ring = is_paper_model(plant)
    co_plant = plant.coefficients() if ring else None
    n_wheels = plant.n_wheels
    n = desired_rates.shape[0]
    out_q, out_qr = np.empty((n, 6)), np.empty((n, 6))
    out_u, out_ur = np.empty((n, n_wheels)), np.empty((n, n_wheels))
    out_sat = np.empty(n, dtype=bool)
    if controller is None:  # else a registered engine's (the C controller behind the Controller interface)
        controller = Controller(design, 1.0 / dt)
        controller.dt = dt  # the caller's sample period to the last bit
    controller.init(qr0)
    poses = np.zeros((n, 3)) if desired is None else desired
    q = np.array(q0, dtype=float)
    history = [np.zeros(n_wheels)] * (delay + 1)
    h = dt / substeps
    odometry = None if sensors is None or estimator is None else WheelOdometry(plant)
    if odometry is not None:
        assert sensors is not None and estimator is not None
        out_q_hat = np.empty((n, 6))
        sensors.reset(q.copy(), seed=seed)
        estimator.reset(q.copy(), rate=1.0 / dt)
        step = odometry.rk4_step
    else:
        step = rk4_step
    u = np.zeros(n_wheels)
    timed = not timing.ideal
    eps = sample_offsets(timing, seed, n, dt)
    for k in range(n):
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(controller.qr))):
            raise SimulationError(f"the closed loop diverged at t = {k * dt:g} s (non-finite state)")
        out_q[k], out_qr[k] = q, controller.qr
        if odometry is not None:
            assert sensors is not None and estimator is not None
            measured = read_estimate(sensors, estimator, k * dt, q, odometry.angles, u)
            out_q_hat[k] = measured
        else:
            measured = q if noise is None else noise.measure(q)
        command = controller.step(measured, poses[k], desired_rates[k, :3], desired_rates[k, 3:])
        if controller.status != CONTROLLER_OK:
            raise SimulationError(f"the closed loop diverged at t = {k * dt:g} s (non-finite state)")
        history[k % (delay + 1)] = command
        before = u
        u = history[(k - delay) % (delay + 1)] if k >= delay else np.zeros(n_wheels)
        if timed:
            u = applied_voltages(timing, plant, q, u)
        out_u[k], out_ur[k] = u, controller.ur
        out_sat[k] = controller.saturated != 0
        if k == n - 1:
            break
        if timed:
            hold = dt + eps[k + 1] - eps[k]
            first = min(timing.compute_delay * dt, hold)
            t_true = k * dt + eps[k]
            for voltages, length in ((before, first), (u, hold - first)):
                if length > 0.0:
                    for _ in range(substeps):
                        q = step(_plant_rhs(plant, co_plant, faults, voltages, t_true), q, length / substeps)
            continue
        rhs = _plant_rhs(
            plant, co_plant, faults, u, k * dt
        )  # a fault's level held at the sample time, as in the kernel
        for _ in range(substeps):
            q = step(rhs, q, h)
    if odometry is not None:
        return out_q, out_qr, out_u, out_ur, out_sat, out_q_hat
    return out_q, out_qr, out_u, out_ur, out_sat
