"""What a real omni robot measures: wheel encoder counts, a z-gyro, optionally an external pose with latency
and dropouts and a body-frame accelerometer, each a frozen, validated configuration whose defaults name the
class of hardware they come from; :class:`SensorSuite` turns true states into seeded measurements (the
``Sensors`` interface of the closed loop) and parses the experiment table ``[sensors]``; the noise models
and the sources of every default are in ``docs/guides/sensors.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..robot.angles import wrap_angle
from ..schema import Field, Table, reject_unknown

__all__ = [
    "Encoders",
    "Gyro",
    "PoseSensor",
    "Accelerometer",
    "SensorSuite",
    "ENCODERS",
    "GYRO",
    "POSE",
    "ACCELEROMETER",
    "PRESETS",
]

#: Two event times closer than this count as one instant [s] (a sample at ``k / rate`` in floating point).
_TIME_TOL = 1e-9


# -- declarations: one range and unit per field, used by the constructors and by [sensors] -----------------

ENCODERS = Table(
    {
        "counts_per_rev": Field(
            "count", minimum=1, maximum=10**9, default=2048, doc="counts per wheel revolution, after the gear"
        ),
        "missed_count_probability": Field(
            "number", minimum=0.0, maximum=1.0, default=0.0, doc="probability that one count is lost"
        ),
    }
)
GYRO = Table(
    {
        "noise_density": Field("number", minimum=0.0, maximum=1.0, unit="rad/s/sqrt(Hz)", doc="white rate noise"),
        "bias_random_walk": Field("number", minimum=0.0, maximum=1.0, unit="rad/s^2/sqrt(Hz)", doc="bias drift"),
        "initial_bias": Field("number", minimum=-10.0, maximum=10.0, unit="rad/s", doc="bias at the start"),
        "initial_bias_std": Field("number", minimum=0.0, maximum=10.0, unit="rad/s", doc="run-to-run turn-on bias"),
        "scale_error": Field("number", minimum=-0.5, maximum=0.5, doc="relative scale-factor error"),
        "rate": Field("number", minimum=0.0, exclusive=True, maximum=1e5, unit="Hz", doc="output data rate"),
    }
)
POSE = Table(
    {
        "rate": Field("number", minimum=0.0, exclusive=True, maximum=1e4, unit="Hz", doc="frames per second"),
        "latency": Field("number", minimum=0.0, maximum=1.0, unit="s", doc="from capture to arrival"),
        "position_noise": Field("number", minimum=0.0, maximum=10.0, unit="m", doc="std of x and y"),
        "heading_noise": Field("number", minimum=0.0, maximum=math.pi, unit="rad", doc="std of the heading"),
        "dropout_probability": Field("number", minimum=0.0, maximum=1.0, doc="probability that a frame is lost"),
    }
)
ACCELEROMETER = Table(
    {
        "noise_density": Field("number", minimum=0.0, maximum=100.0, unit="m/s^2/sqrt(Hz)", doc="white noise"),
        "bias_random_walk": Field("number", minimum=0.0, maximum=100.0, unit="m/s^3/sqrt(Hz)", doc="bias drift"),
        "initial_bias_std": Field("number", minimum=0.0, maximum=100.0, unit="m/s^2", doc="turn-on bias"),
        "rate": Field("number", minimum=0.0, exclusive=True, maximum=1e5, unit="Hz", doc="output data rate"),
    }
)


def _validate(obj: Any, table: Table, where: str) -> None:
    for f in fields(obj):
        spec = table.fields[f.name]
        unit = f" [{spec.unit}]" if spec.unit else ""
        object.__setattr__(obj, f.name, spec.parse(f"{where}.{f.name}{unit}", getattr(obj, f.name)))


@dataclass(frozen=True)
class Encoders:
    """Incremental encoders on every wheel.

    Parameters
    ----------
    counts_per_rev : int
        Counts per *wheel* revolution, after the gear (a 512-line quadrature encoder, x4, is 2048).
    missed_count_probability : float
        Probability that one count is lost (electrical noise, a too-slow counter), in [0, 1].
    """

    counts_per_rev: int = 2048
    missed_count_probability: float = 0.0

    def __post_init__(self) -> None:
        _validate(self, ENCODERS, "sensors.encoders")

    @property
    def resolution(self) -> float:
        """One count [rad of the wheel]."""
        return 2.0 * math.pi / self.counts_per_rev


@dataclass(frozen=True)
class Gyro:
    """A z-gyro: ``reading = (1 + scale_error) omega + bias + white noise``; the bias is a random walk.

    Parameters
    ----------
    noise_density : float
        White rate noise [rad/s/sqrt(Hz)]; one reading has std ``noise_density * sqrt(rate)``.
    bias_random_walk : float
        Density of the bias's random walk [rad/s^2/sqrt(Hz)]: its std grows as ``bias_random_walk * sqrt(t)``.
    initial_bias : float
        Bias at the start [rad/s], known to the simulation, not to the estimator.
    initial_bias_std : float
        Run-to-run spread of the turn-on bias [rad/s], drawn once per run around ``initial_bias``.
    scale_error : float
        Relative scale-factor error (0.005 is 0.5 %).
    rate : float
        Output data rate [Hz], which sets the noise of one reading.
    """

    noise_density: float = math.radians(0.005)
    bias_random_walk: float = 1.9393e-5
    initial_bias: float = 0.0
    initial_bias_std: float = math.radians(0.5)
    scale_error: float = 0.005
    rate: float = 1000.0

    def __post_init__(self) -> None:
        _validate(self, GYRO, "sensors.gyro")

    @property
    def reading_std(self) -> float:
        """Std of the white noise of one reading [rad/s]."""
        return self.noise_density * math.sqrt(self.rate)


@dataclass(frozen=True)
class PoseSensor:
    """An external pose ``(x, y, theta)`` (motion capture, a localisation stack) with latency and dropouts.

    Parameters
    ----------
    rate : float
        Frames per second [Hz].
    latency : float
        From capture to arrival [s], at most 1 s: the pose arriving at ``t`` is the one captured at
        ``t - latency``, and carries that stamp.
    position_noise, heading_noise : float
        Std of ``x`` and ``y`` [m] and of the heading [rad]; the heading arrives wrapped into (-pi, pi].
    dropout_probability : float
        Probability that a frame never arrives, in [0, 1].
    """

    rate: float = 50.0
    latency: float = 0.02
    position_noise: float = 1e-3
    heading_noise: float = math.radians(0.2)
    dropout_probability: float = 0.0

    def __post_init__(self) -> None:
        _validate(self, POSE, "sensors.pose")


@dataclass(frozen=True)
class Accelerometer:
    """A body-frame accelerometer (x, y): the acceleration of the robot's centre turned into the body frame,
    plus a random-walk bias and white noise.

    Parameters
    ----------
    noise_density : float
        White noise [m/s^2/sqrt(Hz)].
    bias_random_walk : float
        Density of the bias's random walk [m/s^3/sqrt(Hz)].
    initial_bias_std : float
        Run-to-run turn-on bias [m/s^2].
    rate : float
        Output data rate [Hz].
    """

    noise_density: float = 70e-6 * 9.80665
    bias_random_walk: float = 3.0e-3
    initial_bias_std: float = 0.02 * 9.80665
    rate: float = 1000.0

    def __post_init__(self) -> None:
        _validate(self, ACCELEROMETER, "sensors.accelerometer")


@dataclass
class _RunState:
    """What one run (or a batch of ``B`` synchronous runs) remembers between samples; not configuration."""

    encoders: np.random.Generator
    gyro: np.random.Generator
    pose: np.random.Generator
    accel: np.random.Generator
    gyro_bias: np.ndarray  # (B,)
    accel_bias: np.ndarray  # (B, 2)
    t_prev: float | None = None
    raw_prev: np.ndarray | None = None
    offset: np.ndarray | None = None
    missed: np.ndarray | None = None
    v_prev: np.ndarray | None = None
    next_frame: float = 0.0
    queue: list[tuple[float, float, np.ndarray, np.ndarray]] = field(default_factory=list)


#: The named presets: ``realistic`` (encoders, MEMS gyro, motion capture) and ``odometry`` (no pose).
PRESETS = ("realistic", "odometry")
_SUITE_KEYS = ("preset", "encoders", "gyro", "pose", "accelerometer")


@dataclass(frozen=True)
class SensorSuite:
    """The sensors of a robot, and the ``Sensors`` interface of the closed loop.

    :meth:`reset` starts a run (noise from ``numpy.random.Generator(PCG64(SeedSequence(seed)))``, one
    spawned stream per sensor, so that adding the pose leaves the gyro's noise unchanged); :meth:`measure`
    turns the true state and wheel angles of one sample into the measurement mapping:

    - ``"encoder_counts"``: int64 ``(N,)``, cumulative counts (the encoder's zero is a random fraction of a
      count from the wheel's, drawn at reset);
    - ``"gyro"``: ``(1,)`` [rad/s];
    - with a pose sensor, ``"pose"`` ``(3,)`` (x [m], y [m], heading wrapped into (-pi, pi]),
      ``"pose_stamp"`` ``(1,)`` [s] (the capture time) and ``"pose_valid"`` bool ``(1,)``: true on the sample
      a frame arrives (NaN pose and stamp otherwise);
    - with an accelerometer, ``"accel"`` ``(2,)`` [m/s^2] in the body frame.

    The configuration is immutable; the state of the current run lives in a private object that
    :meth:`reset` replaces, so one suite serves one run at a time.
    """

    encoders: Encoders = field(default_factory=Encoders)
    gyro: Gyro = field(default_factory=Gyro)
    pose: PoseSensor | None = field(default_factory=PoseSensor)
    accelerometer: Accelerometer | None = None
    _run: list[_RunState] = field(default_factory=list, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        for name, kind, optional in (
            ("encoders", Encoders, False),
            ("gyro", Gyro, False),
            ("pose", PoseSensor, True),
            ("accelerometer", Accelerometer, True),
        ):
            value = getattr(self, name)
            if not (isinstance(value, kind) or (optional and value is None)):
                raise ConfigError(
                    f"sensors.{name} must be a {kind.__name__}{' or None' if optional else ''}, "
                    f"got {type(value).__name__}"
                )

    # -- presets and files ---------------------------------------------------------------------------------
    @classmethod
    def realistic(cls) -> SensorSuite:
        """2048-count encoders, a MEMS gyro, and a motion-capture pose at 50 Hz with 20 ms latency."""
        return cls()

    @classmethod
    def odometry(cls) -> SensorSuite:
        """The realistic encoders and gyro alone: no external pose (dead reckoning)."""
        return cls(pose=None)

    @classmethod
    def preset(cls, name: str) -> SensorSuite:
        """The preset called ``name`` (one of :data:`PRESETS`)."""
        if name not in PRESETS:
            raise ConfigError(f"sensors.preset must be one of {', '.join(map(repr, PRESETS))}, got {name!r}")
        return cls.realistic() if name == "realistic" else cls.odometry()

    @classmethod
    def from_mapping(cls, table: Any, *, where: str = "sensors") -> SensorSuite:
        """A suite from the experiment table ``[sensors]``; an empty table is :meth:`realistic`.

        ``preset`` picks the starting point; ``[sensors.encoders]``, ``[sensors.gyro]``,
        ``[sensors.pose]`` and ``[sensors.accelerometer]`` override its fields (an accelerometer table
        adds one). ``pose = false`` (or ``accelerometer = false``) removes that sensor. Unknown keys and
        values out of range are refused, naming the field and what is allowed.
        """
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where} must be a table, got {type(table).__name__}")
        reject_unknown(where, table, _SUITE_KEYS)
        preset = table.get("preset", "realistic")
        if not isinstance(preset, str):
            raise ConfigError(f"{where}.preset must be one of {', '.join(map(repr, PRESETS))}, got {preset!r}")
        base = cls.preset(preset)
        parts: dict[str, Any] = {}
        for name, kind, spec, optional in (
            ("encoders", Encoders, ENCODERS, False),
            ("gyro", Gyro, GYRO, False),
            ("pose", PoseSensor, POSE, True),
            ("accelerometer", Accelerometer, ACCELEROMETER, True),
        ):
            if name not in table:
                continue
            value = table[name]
            if optional and isinstance(value, bool):
                parts[name] = (getattr(base, name) or kind()) if value else None
                continue
            if not isinstance(value, Mapping):
                allowed = "a table or true/false" if optional else "a table"
                raise ConfigError(f"{where}.{name} must be {allowed}, got {value!r}")
            reject_unknown(f"{where}.{name}", value, spec.fields)
            start = getattr(base, name) or kind()
            try:
                parts[name] = replace(start, **dict(value))
            except ConfigError as exc:
                raise ConfigError(str(exc).replace("sensors.", f"{where}.", 1)) from None
        return replace(base, **parts)

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-ready form; :meth:`from_mapping` reads it back to an equal suite."""
        out: dict[str, Any] = {"encoders": asdict(self.encoders), "gyro": asdict(self.gyro)}
        out["pose"] = asdict(self.pose) if self.pose is not None else False
        out["accelerometer"] = asdict(self.accelerometer) if self.accelerometer is not None else False
        return out

    # -- the Sensors interface ----------------------------------------------------------------------------
    def reset(self, q0: np.ndarray, *, seed: int) -> None:
        """Start a run from the true state ``q0``: draw the turn-on biases and the encoder offsets."""
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise ConfigError(f"sensors: q0 must be 6 finite numbers (x, vx, y, vy, theta, omega), got {q0!r}")
        self.reset_batch(q0[None], seed=seed)

    def measure(self, t: float, q: np.ndarray, wheel_angles: np.ndarray) -> dict[str, np.ndarray]:
        """The measurement of the sample at time ``t`` [s] of the true state ``q`` and wheel angles [rad]."""
        q = np.asarray(q, dtype=float)
        phi = np.asarray(wheel_angles, dtype=float)
        if q.shape != (6,) or phi.ndim != 1:
            raise ConfigError(f"sensors: q must be (6,) and wheel_angles (N,), got {q.shape} and {phi.shape}")
        return {k: v[0] for k, v in self.measure_batch(t, q[None], phi[None]).items()}

    def reset_batch(self, q0: np.ndarray, *, seed: int) -> None:
        """:meth:`reset` for ``B`` synchronous runs ``q0`` ``(B, 6)``, drawn from one seeded stream per sensor
        (a batch of one draws exactly what :meth:`reset` does)."""
        q0 = np.asarray(q0, dtype=float)
        if q0.ndim != 2 or q0.shape[1] != 6 or not np.all(np.isfinite(q0)):
            raise ConfigError(f"sensors: q0 must be (B, 6) finite states, got shape {q0.shape}")
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"sensors: seed must be an integer >= 0, got {seed!r}")
        enc, gyr, pos, acc = (
            np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(int(seed)).spawn(4)
        )
        B = q0.shape[0]
        g = self.gyro
        a = self.accelerometer
        self._run[:] = [
            _RunState(
                encoders=enc,
                gyro=gyr,
                pose=pos,
                accel=acc,
                gyro_bias=np.asarray(g.initial_bias + g.initial_bias_std * gyr.standard_normal(B), dtype=float),
                accel_bias=(a.initial_bias_std * acc.standard_normal((B, 2))) if a is not None else np.zeros((B, 2)),
            )
        ]

    def measure_batch(self, t: float, q: np.ndarray, wheel_angles: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`measure` for a batch: ``q`` ``(B, 6)``, ``wheel_angles`` ``(B, N)``; every value gains a
        leading axis of ``B``."""
        if not self._run:
            raise ConfigError("sensors: call reset(q0, seed=...) before measure()")
        run = self._run[0]
        t = float(t)
        q = np.asarray(q, dtype=float)
        phi = np.asarray(wheel_angles, dtype=float)
        B = run.gyro_bias.shape[0]
        if q.shape != (B, 6) or phi.ndim != 2 or phi.shape[0] != B:
            raise ConfigError(f"sensors: q must be ({B}, 6) and wheel_angles ({B}, N), got {q.shape}, {phi.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(phi)) and math.isfinite(t)):
            raise ConfigError("sensors: the time, state and wheel angles must be finite")
        if run.t_prev is not None and not t > run.t_prev:
            raise ConfigError(f"sensors: sample times must increase, got t = {t!r} after {run.t_prev!r}")
        dt = None if run.t_prev is None else t - run.t_prev
        out: dict[str, np.ndarray] = {"encoder_counts": self._encoders(run, phi)}
        out["gyro"] = self._gyro(run, dt, q[:, 5])[:, None]
        if self.pose is not None:
            out.update(self._pose(run, t, q))
        if self.accelerometer is not None:
            out["accel"] = self._accel(run, dt, q)
        run.t_prev = t
        return out

    def _encoders(self, run: _RunState, phi: np.ndarray) -> np.ndarray:
        enc = self.encoders
        if run.offset is None or run.missed is None:
            run.offset = run.encoders.uniform(0.0, 1.0, phi.shape)
            run.missed = np.zeros(phi.shape, dtype=np.int64)
        raw = np.floor(phi / enc.resolution + run.offset).astype(np.int64)
        if run.raw_prev is not None and enc.missed_count_probability > 0.0:
            step = raw - run.raw_prev
            lost = run.encoders.binomial(np.abs(step), enc.missed_count_probability)
            run.missed = run.missed + np.sign(step) * lost
        run.raw_prev = raw
        return raw - run.missed

    def _gyro(self, run: _RunState, dt: float | None, omega: np.ndarray) -> np.ndarray:
        g = self.gyro
        B = omega.shape[0]
        if dt is not None:
            run.gyro_bias = run.gyro_bias + g.bias_random_walk * math.sqrt(dt) * run.gyro.standard_normal(B)
        return (1.0 + g.scale_error) * omega + run.gyro_bias + g.reading_std * run.gyro.standard_normal(B)

    def _pose(self, run: _RunState, t: float, q: np.ndarray) -> dict[str, np.ndarray]:
        p = self.pose
        assert p is not None
        B = q.shape[0]
        if run.t_prev is None:
            run.next_frame = t
        if t >= run.next_frame - _TIME_TOL:  # a frame is captured on this sample
            noise = run.pose.standard_normal((B, 3)) * np.array([p.position_noise, p.position_noise, p.heading_noise])
            kept = np.asarray(run.pose.uniform(size=B) >= p.dropout_probability)
            reading = np.asarray(q[:, [0, 2, 4]] + noise)
            reading[:, 2] = wrap_angle(reading[:, 2])
            run.queue.append((t + p.latency, t, reading, kept))
            while run.next_frame <= t + _TIME_TOL:  # frames due before this sample are this one
                run.next_frame += 1.0 / p.rate
        arrived = [item for item in run.queue if item[0] <= t + _TIME_TOL]
        run.queue = [item for item in run.queue if item[0] > t + _TIME_TOL]
        pose = np.full((B, 3), np.nan)
        stamp = np.full((B, 1), np.nan)
        valid = np.zeros((B, 1), dtype=bool)
        for _, captured, reading, kept in arrived:  # the newest frame that arrived wins
            pose[kept] = reading[kept]
            stamp[kept] = captured
            valid[kept] = True
        return {"pose": pose, "pose_stamp": stamp, "pose_valid": valid}

    def _accel(self, run: _RunState, dt: float | None, q: np.ndarray) -> np.ndarray:
        a = self.accelerometer
        assert a is not None
        B = q.shape[0]
        v = q[:, [1, 3]]
        if dt is None or run.v_prev is None:
            world = np.zeros((B, 2))
        else:
            run.accel_bias = run.accel_bias + a.bias_random_walk * math.sqrt(dt) * run.accel.standard_normal((B, 2))
            world = (v - run.v_prev) / dt
        run.v_prev = v
        c, s = np.cos(q[:, 4]), np.sin(q[:, 4])
        body = np.stack([c * world[:, 0] + s * world[:, 1], -s * world[:, 0] + c * world[:, 1]], axis=1)
        return body + run.accel_bias + a.noise_density * math.sqrt(a.rate) * run.accel.standard_normal((B, 2))
