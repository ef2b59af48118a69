"""The loop with sensors in the compiled kernels: which runs take it, the sensors packed for it, and its NumPy twin.

``simulate(design, engine="compiled", sensors=S, estimator=E)`` (the default engine) and ``simulate_batch`` run
the compiled sensing kernel (:mod:`omnilpv.sim.sensing_kernels`) when

- ``E`` is an :class:`~omnilpv.estimation.LPVObserver` (that class itself: a subclass may change what it does)
  of a four-wheel robot, and
- ``S`` is a :class:`~omnilpv.estimation.SensorSuite` (that class itself) with a pose sensor, or
  :class:`SplitmixSensors`, and
- the plant is the model robot (a :class:`~omnilpv.robot.RobotParams`), the hardware timing is ideal and
  there is no ``ftc``.

The result then says ``engine == "compiled"``. Everything else with sensors (the EKF, any other estimator or
sensors, a timing, ``engine="numpy"``) runs the NumPy loop as before, ``engine == "numpy"``.

A :class:`SensorSuite` in the compiled path means **the same model, the splitmix64 streams**: its gyro and pose
(their noise, bias, scale error, frame rate, latency and dropouts; the kernel reads no encoders and no
accelerometer, which the observer does not use) become a :class:`SplitmixSensors`, whose noise comes from the
run's seed through splitmix64, not from the suite's ``numpy.random`` streams. The same seed therefore gives other
draws (the same statistics) than ``engine="numpy"`` with that suite; ``engine="numpy", sensors=SplitmixSensors``
gives the compiled run's numbers to rounding. The observer object itself is not stepped: its ``outside`` count is
not updated by a compiled run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..control.design import Design
from ..errors import ConfigError
from ..estimation.observer import LPVObserver
from ..estimation.sensors import Gyro, PoseSensor, SensorSuite
from ..robot.angles import wrap_angle
from ..robot.errormodel import lpv_coordinates
from .kernels import BATCH_METRICS, RunRecords, run_parallel, splitmix64
from .runs import BatchResult, Runs, control_arrays, kernel_array, run_arrays
from .sensing_kernels import (
    GYRO_STREAM,
    POSE_STREAM,
    POSE_TIME_TOL,
    ObserverArrays,
    SensorArrays,
    normal_pair,
    sensing_run,
)

__all__ = [
    "SplitmixSensors",
    "compiled_sensors",
    "takes_compiled_sensing",
    "observer_arrays",
    "run_sensing_batch",
]


class SplitmixSensors:
    """A gyro and an external pose, the model of :class:`~omnilpv.estimation.SensorSuite`'s (event for event),
    their noise drawn from the splitmix64 streams the compiled sensing kernel draws from: the NumPy reference of
    that kernel, and a ``Sensors`` object of any loop. ``measure`` gives ``"gyro"`` (1,), ``"pose"`` (3,),
    ``"pose_stamp"`` (1,) and ``"pose_valid"`` (1,), as the suite does. The streams
    (:mod:`omnilpv.sim.sensing_kernels`): the gyro's is the run's seed XOR ``GYRO_STREAM``, the pose's the seed
    XOR ``POSE_STREAM``.

    Parameters
    ----------
    gyro, pose
        The sensors' configurations (:class:`~omnilpv.estimation.Gyro`, :class:`~omnilpv.estimation.PoseSensor`);
        the realistic ones by default. A pose is required (the LPV observer reads it).
    """

    def __init__(self, gyro: Gyro | None = None, pose: PoseSensor | None = None) -> None:
        gyro = Gyro() if gyro is None else gyro
        pose = PoseSensor() if pose is None else pose
        if not isinstance(gyro, Gyro) or not isinstance(pose, PoseSensor):
            raise ConfigError(
                f"SplitmixSensors takes a Gyro and a PoseSensor, got {type(gyro).__name__} and {type(pose).__name__}"
            )
        self.gyro, self.pose = gyro, pose
        self._started = False

    @classmethod
    def from_suite(cls, suite: SensorSuite) -> SplitmixSensors:
        """The gyro and the pose of ``suite`` (which must have a pose)."""
        if suite.pose is None:
            raise ConfigError("the compiled sensing path needs a pose sensor (the LPV observer reads it)")
        return cls(suite.gyro, suite.pose)

    def __repr__(self) -> str:
        return f"SplitmixSensors(gyro={self.gyro!r}, pose={self.pose!r})"

    def row(self) -> np.ndarray:
        """The kernel's row of these sensors (:data:`~omnilpv.sim.sensing_kernels.SENSOR_COLUMNS`)."""
        g, p = self.gyro, self.pose
        return np.array(
            [
                g.reading_std,
                g.bias_random_walk,
                g.initial_bias,
                g.initial_bias_std,
                g.scale_error,
                1.0 / p.rate,
                p.latency,
                p.position_noise,
                p.heading_noise,
                p.dropout_probability,
            ]
        )

    def frames_in_flight(self, rate: float) -> int:
        """At most how many frames are captured and not yet arrived at once, at the controller ``rate`` [Hz]."""
        return int(self.pose.latency * min(self.pose.rate, rate)) + 3

    # -- the Sensors interface ------------------------------------------------------------------------------
    def reset(self, q0: np.ndarray, *, seed: int) -> None:
        """Start a run: the streams at ``seed``, the turn-on bias drawn."""
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
            raise ConfigError(f"sensors: seed must be an integer in [0, 2**64), got {seed!r}")
        state, z, _ = normal_pair(np.uint64(seed) ^ np.uint64(GYRO_STREAM))
        self._gyro_state = np.uint64(state)
        self._pose_state = np.uint64(seed) ^ np.uint64(POSE_STREAM)
        self._bias = self.gyro.initial_bias + self.gyro.initial_bias_std * z
        self._t: float | None = None
        self._next_frame = 0.0
        self._queue: list[tuple[float, float, np.ndarray, bool]] = []
        self._started = True

    def _normals(self) -> tuple[float, float]:
        state, z0, z1 = normal_pair(self._pose_state)
        self._pose_state = np.uint64(state)  # numba hands the state back as a Python int
        return z0, z1

    def measure(self, t: float, q: np.ndarray, wheel_angles: np.ndarray) -> Mapping[str, np.ndarray]:
        """The gyro and the pose at ``t`` [s] of the true state ``q`` (the wheel angles are not read)."""
        if not self._started:
            raise ConfigError("sensors: call reset(q0, seed=...) before measure()")
        t = float(t)
        g, p = self.gyro, self.pose
        state, z_walk, z_white = normal_pair(self._gyro_state)
        self._gyro_state = np.uint64(state)
        if self._t is not None:
            self._bias = self._bias + g.bias_random_walk * math.sqrt(t - self._t) * z_walk
        gyro = (1.0 + g.scale_error) * float(q[5]) + self._bias + g.reading_std * z_white
        if self._t is None:
            self._next_frame = t
        if t >= self._next_frame - POSE_TIME_TOL:  # a frame is captured
            nx, ny = self._normals()
            nth, _ = self._normals()
            state, uniform = splitmix64(self._pose_state)
            self._pose_state = np.uint64(state)
            reading = np.array([q[0] + nx * p.position_noise, q[2] + ny * p.position_noise, 0.0])
            reading[2] = float(wrap_angle(q[4] + nth * p.heading_noise))
            self._queue.append((t + p.latency, t, reading, bool(uniform >= p.dropout_probability)))
            while self._next_frame <= t + POSE_TIME_TOL:
                self._next_frame += 1.0 / p.rate
        pose, stamp, valid = np.full(3, np.nan), np.full(1, np.nan), np.zeros(1, dtype=bool)
        while self._queue and self._queue[0][0] <= t + POSE_TIME_TOL:  # the newest kept frame that arrived wins
            _, captured, reading, kept = self._queue.pop(0)
            if kept:
                pose, stamp[0], valid[0] = reading, captured, True
        self._t = t
        return {"gyro": np.array([gyro]), "pose": pose, "pose_stamp": stamp, "pose_valid": valid}


def compiled_sensors(sensors: Any) -> SplitmixSensors | None:
    """The :class:`SplitmixSensors` the compiled kernel runs for ``sensors``, or None when it cannot run them."""
    if isinstance(sensors, SplitmixSensors):
        return sensors
    if type(sensors) is SensorSuite and sensors.pose is not None:
        return SplitmixSensors.from_suite(sensors)
    return None


def takes_compiled_sensing(sensors: Any, estimator: Any, *, engine: str, ftc: Any = None) -> bool:
    """Whether a run with these sensors and estimator goes through the compiled sensing kernel (before the
    plant and the timing are looked at: see the module docstring). ``sensors`` may be a sequence, one per run."""
    if engine != "compiled" or ftc is not None or type(estimator) is not LPVObserver:
        return False
    if estimator.model.n_wheels != 4:
        return False
    many = sensors if isinstance(sensors, (list, tuple)) else [sensors]
    return bool(many) and all(compiled_sensors(s) is not None for s in many)


def observer_arrays(observer: LPVObserver) -> ObserverArrays:
    """The observer packed for the kernel (:data:`~omnilpv.sim.sensing_kernels.ObserverArrays`)."""
    model = observer.model
    if model.n_wheels != 4:
        raise ConfigError(f"the compiled observer drives four wheels, got a robot of {model.n_wheels}")
    axes = np.array(lpv_coordinates(model), dtype=np.int64)
    flags = [model.structure == "paper", model.P[0, 1] != 0.0, bool(model.coupled)]
    return ObserverArrays(
        kernel_array(model.P),
        kernel_array(model.Bb),
        kernel_array(model.K),
        kernel_array([float(f) for f in flags]),
        kernel_array(observer.box.lower if axes.size else np.zeros(0)),
        kernel_array(observer.box.upper if axes.size else np.zeros(0)),
        axes,
        kernel_array(observer.L),
    )


def run_sensing_batch(
    design: Design, runs: Runs, sensors: SplitmixSensors | Sequence[SplitmixSensors], observer: LPVObserver
) -> BatchResult:
    """Every run of ``runs`` with ``sensors`` (one for all, or one per run) and ``observer``, side by side in
    the compiled sensing loop (:func:`~omnilpv.sim.kernels.run_parallel`); ``q_hat`` recorded with ``q``. The
    runs' timing must be ideal and their ``noise_std`` zero (the sensors are the noise)."""
    n, n_rec = runs.n_runs, runs.n_rec
    many = [sensors] * n if isinstance(sensors, SplitmixSensors) else list(sensors)
    if len(many) != n:
        raise ConfigError(f"sensors: one for every run or {n} of them (one per run), got {len(many)}")
    if any(not t.ideal for t in runs.timing):
        raise ConfigError("the compiled sensing kernel runs on the ideal hardware timing")
    rows = kernel_array(np.array([s.row() for s in many]).reshape(n, -1))
    queue = max(s.frames_in_flight(runs.rate) for s in many)
    out_metrics = np.empty((n, len(BATCH_METRICS)))
    out_q, out_qr, out_qhat = np.empty((n, n_rec, 6)), np.empty((n, n_rec, 6)), np.empty((n, n_rec, 6))
    out_u, out_ur = np.empty((n, n_rec, 4)), np.empty((n, n_rec, 4))
    out_sat = np.empty((n, n_rec), dtype=np.bool_)
    run_parallel(
        sensing_run,
        control_arrays(design),
        run_arrays(runs),
        SensorArrays(rows, int(queue)),
        observer_arrays(observer),
        RunRecords(out_metrics, out_q, out_qr, out_u, out_ur, out_sat),
        out_qhat,
    )
    metrics = {name: out_metrics[:, i].copy() for i, name in enumerate(BATCH_METRICS)}
    recorded = (runs.t_recorded, out_q, out_qr, out_u, out_ur, runs.desired_recorded, out_sat)
    return BatchResult(*recorded, metrics, runs.rate, "compiled", q_hat=out_qhat)
