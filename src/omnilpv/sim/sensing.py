"""What the controller reads: the seams between the robot and the controller, a :class:`Sensors` object that turns the
true state into measurements and an :class:`Estimator` that turns measurements into the state estimate ``q_hat``
the controller is fed. The defaults reproduce the full-state loop: :class:`FullState` measures ``q`` with the run's
noise from its splitmix64 stream, and :class:`Passthrough` hands that measurement on. :class:`WheelOdometry`
integrates the wheel rotation angles the loop offers every sensor, from the rim speeds ``g_j . nu`` of the body
twist ``nu`` (:mod:`omnilpv.robot.geometry`) over the RK4 stages of the plant's own step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ConfigError
from ..robot.geometry import WheelLayout
from ..robot.params import RobotParams
from .kernels import NoiseStream

__all__ = [
    "sensing_pair",
    "Sensors",
    "Estimator",
    "FullState",
    "Passthrough",
    "WheelOdometry",
    "wheel_rates",
    "body_twist",
]


@runtime_checkable
class Sensors(Protocol):
    """A robot's sensors: ``measure`` is called once per controller sample, before the controller runs.

    ``reset(q0, seed=...)`` starts a run (``seed``: the run's, for any noise the sensors draw);
    ``measure(t, q, wheel_angles)`` gives the measurements at ``t`` [s] of the true state ``q`` (6,) and the
    wheel rotation angles (n_wheels,) [rad], as named arrays (``{"q": ...}``, ``{"encoders": ...}``, ...).
    """

    def reset(self, q0: np.ndarray, *, seed: int) -> None:
        """Start a run from the true state ``q0``."""
        ...

    def measure(self, t: float, q: np.ndarray, wheel_angles: np.ndarray) -> Mapping[str, np.ndarray]:
        """The measurements at sample time ``t``."""
        ...


@runtime_checkable
class Estimator(Protocol):
    """From measurements to the state estimate ``q_hat`` (6,) that the controller reads, once per sample.

    ``reset(q0, rate=...)`` starts a run (``rate``: the controller rate [Hz]); ``update(t, u_applied,
    measurement)`` is given the voltages the plant received over the previous hold interval (zero at the
    first sample) and this sample's measurements, and returns ``q_hat``.
    """

    def reset(self, q0: np.ndarray, *, rate: float) -> None:
        """Start a run from the initial state ``q0``."""
        ...

    def update(self, t: float, u_applied: np.ndarray, measurement: Mapping[str, np.ndarray]) -> np.ndarray:
        """``q_hat`` at sample time ``t``."""
        ...


class FullState:
    """The full state ``q`` as if it were measured, plus Gaussian noise: ``measure`` gives ``{"q": q + n}``.

    Parameters
    ----------
    noise_std
        Six standard deviations ``(x, vx, y, vy, theta, omega)``; ``None`` (default): the run's ``noise_std``
        (``simulate(..., noise_std=...)``). The noise comes from the splitmix64 stream of the run's seed, the
        stream of every engine, so ``FullState()`` reproduces the loop without sensors number for number.
    """

    def __init__(self, noise_std: np.ndarray | None = None) -> None:
        if noise_std is not None:
            std = np.asarray(noise_std, dtype=float)
            if std.shape != (6,) or not np.all(np.isfinite(std)) or np.any(std < 0.0):
                raise ConfigError(f"FullState noise_std must be six finite numbers >= 0, got {noise_std!r:.80}")
            noise_std = std
        self.noise_std = noise_std
        self.run_noise_std = np.zeros(6)
        self._stream = NoiseStream(0, self.run_noise_std if noise_std is None else noise_std)

    def __repr__(self) -> str:
        return f"FullState(noise_std={None if self.noise_std is None else self.noise_std.tolist()})"

    def use_run_noise(self, noise_std: np.ndarray) -> None:
        """The run's ``noise_std``, given by the loop before :meth:`reset`; used when ``noise_std`` is None."""
        self.run_noise_std = np.array(noise_std, dtype=float)

    def reset(self, q0: np.ndarray, *, seed: int) -> None:
        """Restart the noise stream at ``seed``."""
        self._stream = NoiseStream(seed, self.run_noise_std if self.noise_std is None else self.noise_std)

    def measure(self, t: float, q: np.ndarray, wheel_angles: np.ndarray) -> Mapping[str, np.ndarray]:
        """``{"q": q + noise}`` (``q`` itself when there is no noise)."""
        return {"q": self._stream.measure(q)}


class Passthrough:
    """The estimate is the measured state: ``q_hat = measurement["q"]``."""

    def __repr__(self) -> str:
        return "Passthrough()"

    def reset(self, q0: np.ndarray, *, rate: float) -> None:
        """Nothing to reset."""

    def update(self, t: float, u_applied: np.ndarray, measurement: Mapping[str, np.ndarray]) -> np.ndarray:
        """``measurement["q"]`` (a ConfigError naming the key when the sensors do not give it)."""
        if "q" not in measurement:
            raise ConfigError(
                f"estimator Passthrough needs a measurement 'q' (sensors FullState), got {sorted(measurement)}"
            )
        return measurement["q"]


def wheel_rates(layout: WheelLayout, radii: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Wheel rotation rates [rad/s] at state ``q``: the rim speeds ``G^T nu`` over the wheel radii.

    ``nu = (R(theta)^T (vx, vy), omega)`` is the body twist; ``G`` the layout's rim-speed matrix.
    """
    return (layout.G.T @ body_twist(q)) / radii


def body_twist(q: np.ndarray) -> np.ndarray:
    """``nu = (R(theta)^T (vx, vy), omega)``: the velocity in the body frame and the turn rate."""
    c, s = math.cos(q[4]), math.sin(q[4])
    return np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])


class WheelOdometry:
    """The wheel rotation angles of a run, integrated by the loop over each RK4 step of the plant.

    The angle rate ``g_j . nu / r_j`` is a function of the state alone, so the angles ride on the plant's RK4
    step as extra states: the same four stages, ``phi += h/6 (w(x1) + 2 w(x2) + 2 w(x3) + w(x4))``, fourth
    order like the plant. The angles start at zero.
    """

    def __init__(self, params: RobotParams) -> None:
        layout = params.layout if params.layout is not None else WheelLayout.paper(params.d)
        self.layout = layout
        self._G_T = np.ascontiguousarray(layout.G.T)
        self.radii = layout.per_wheel("r", params.r)
        self.angles = np.zeros(layout.n_wheels)

    def rates(self, q: np.ndarray) -> np.ndarray:
        """Wheel rotation rates [rad/s] at state ``q`` (:func:`wheel_rates`)."""
        return (self._G_T @ body_twist(q)) / self.radii

    def rk4_step(self, f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float) -> np.ndarray:
        """One RK4 step of ``x' = f(x)`` (the arithmetic of :func:`omnilpv.control.controller.rk4_step`, to the
        bit), the wheel angles advanced on the same stages."""
        k1 = f(x)
        x2 = x + 0.5 * h * k1
        k2 = f(x2)
        x3 = x + 0.5 * h * k2
        k3 = f(x3)
        x4 = x + h * k3
        k4 = f(x4)
        self.angles = self.angles + h / 6.0 * (
            self.rates(x) + 2.0 * self.rates(x2) + 2.0 * self.rates(x3) + self.rates(x4)
        )
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def sensing_pair(
    sensors: Sensors | None, estimator: Estimator | None, noise_std: np.ndarray
) -> tuple[Sensors, Estimator]:
    """What a loop with sensors reads: ``sensors`` (default :class:`FullState` with the run's ``noise_std``) and
    ``estimator`` (default :class:`Passthrough`); the run's ``noise_std`` belongs to the default sensors only."""
    if sensors is None:
        sensors = FullState()
    if isinstance(sensors, FullState) and sensors.noise_std is None:
        sensors.use_run_noise(noise_std)
    elif np.any(np.asarray(noise_std) > 0.0):
        raise ConfigError(
            "noise_std is the noise of the default FullState sensors; with sensors= give the noise to the "
            "sensors (e.g. FullState(noise_std=...))"
        )
    return sensors, Passthrough() if estimator is None else estimator


def read_estimate(
    sensors: Sensors, estimator: Estimator, t: float, q: np.ndarray, wheel_angles: np.ndarray, u_applied: np.ndarray
) -> np.ndarray:
    """One sample of a loop with sensors: the sensors measure the true state ``q`` and the wheel angles at
    ``t``, the estimator takes that with the voltages of the hold that ended, and returns ``q_hat`` (checked
    ``(6,)``); every loop that reads sensors (the NumPy engine, the MuJoCo plant) runs this."""
    measurement = sensors.measure(t, q.copy(), np.array(wheel_angles, dtype=float))
    q_hat = np.asarray(estimator.update(t, u_applied.copy(), measurement), dtype=float)
    if q_hat.shape != (6,):
        raise ConfigError(f"estimator.update must return q_hat of shape (6,), got shape {q_hat.shape}")
    return q_hat
