"""Open-loop excitation of the robot for identification, and the logs it produces.
Three multisines, one per body-frame motion (front, normal, spin), on disjoint sets of
frequencies (so the three motions are uncorrelated) with random phases, are mapped to the
wheels through the input structure of (2), (4), (6):
``u1 = s - f, u3 = s + f`` (front), ``u0 = s + n, u2 = s - n`` (normal). Every velocity
then crosses zero again and again (the Coulomb signs flip both ways), every coefficient of
:mod:`omnilpv.robot.identification` has its own regressor, and the voltages stay within
``+-u_max``. A weak pull towards the start (proportional to the body-frame position and to
the heading, a fraction of a volt per metre or radian) bounds the area covered; it is part of
the logged voltages, so the log stays an honest input-output record.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..control.controller import rk4_step
from ..errors import ConfigError
from ..robot.identification import Log
from ..robot.model import robot_derivative
from ..robot.params import Coefficients
from ..validate import number
from .mujoco_plant import MujocoPlant

__all__ = ["Excitation", "excite_model", "excite_mujoco", "add_noise"]


class Excitation:
    """Multisine voltages within ``+-u_max`` (module docstring); call it with ``(t, q)``."""

    def __init__(
        self,
        *,
        u_max: float = 12.0,
        seed: int = 0,
        band: tuple[float, float] = (0.1, 4.0),
        components: int = 12,
        amplitude: float = 0.45,
        pull: float = 1.5,
    ) -> None:
        self.u_max = number("u_max", u_max, minimum=0.0, exclusive=True, unit="V")
        self.amplitude = number("amplitude", amplitude, minimum=0.0, exclusive=True, maximum=0.5)
        self.pull = number("pull", pull, minimum=0.0, maximum=10.0, unit="V/m")
        rng = np.random.default_rng(seed)
        freqs = np.geomspace(band[0], band[1], 3 * components)
        # interleave: front, normal, spin take every third frequency
        self.freqs = [freqs[i::3] for i in range(3)]
        self.phases = [rng.uniform(0.0, 2.0 * math.pi, components) for _ in range(3)]
        # each multisine normalised to a peak of one (its crest over a long window)
        grid = np.linspace(0.0, 200.0, 20001)
        self.scale = [
            1.0 / np.max(np.abs(np.sin(2 * math.pi * np.outer(grid, f) + p).sum(axis=1)))
            for f, p in zip(self.freqs, self.phases, strict=False)
        ]

    def multisines(self, t: np.ndarray) -> np.ndarray:
        """The three multisines ``(front, normal, spin)`` at times ``t``, shape ``(len(t), 3)`` [V]."""
        t = np.asarray(t, dtype=float)
        level = self.amplitude * self.u_max
        return np.stack(
            [
                level * k * np.sin(2 * math.pi * np.outer(t, fr) + ph).sum(axis=1)
                for fr, ph, k in zip(self.freqs, self.phases, self.scale, strict=False)
            ],
            axis=1,
        )

    def voltages(self, sines: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Wheel voltages from the multisines at one sample and the pull towards the start."""
        f, n, s = sines
        c, si = math.cos(q[4]), math.sin(q[4])
        front, normal = c * q[0] + si * q[2], -si * q[0] + c * q[2]
        limit = 0.05 * self.u_max
        f -= min(max(self.pull * front, -limit), limit)
        n -= min(max(self.pull * normal, -limit), limit)
        s -= min(max(self.pull * 0.2 * q[4], -limit), limit)
        return np.clip(np.array([s + n, s - f, s - n, s + f]), -self.u_max, self.u_max)

    def __call__(self, t: float, q: np.ndarray) -> np.ndarray:
        return self.voltages(self.multisines(np.array([t]))[0], q)


def _run(
    step: Callable[[np.ndarray, float], np.ndarray],
    q0: np.ndarray,
    excitation: Excitation,
    duration: float,
    rate: float,
) -> Log:
    duration = number("duration", duration, minimum=0.0, exclusive=True, maximum=3600.0, unit="s")
    rate = number("rate", rate, minimum=1.0, maximum=1e5, unit="Hz")
    n = int(round(duration * rate))
    dt = 1.0 / rate
    t = np.arange(n + 1) * dt
    q = np.empty((n + 1, 6))
    u = np.empty((n + 1, 4))
    q[0] = q0
    sines = excitation.multisines(t)
    for k in range(n + 1):
        u[k] = excitation.voltages(sines[k], q[k])
        if k < n:
            q[k + 1] = step(u[k], dt)
    return Log(t, q, u)


def excite_model(
    co: Coefficients,
    *,
    duration: float = 60.0,
    rate: float = 1000.0,
    seed: int = 0,
    excitation: Excitation | None = None,
) -> Log:
    """Log of model (1)-(6) itself under the excitation (RK4 over each held sample)."""
    if not isinstance(co, Coefficients):
        raise ConfigError(f"co must be Coefficients, got {type(co).__name__}")
    excitation = Excitation(u_max=co.u_max, seed=seed) if excitation is None else excitation
    state = [np.zeros(6)]

    def step(u: np.ndarray, dt: float) -> np.ndarray:
        state[0] = rk4_step(lambda x: robot_derivative(x, u, co), state[0], dt)
        return state[0]

    return _run(step, np.zeros(6), excitation, duration, rate)


def excite_mujoco(
    plant: MujocoPlant,
    *,
    duration: float = 60.0,
    rate: float = 1000.0,
    seed: int = 0,
    excitation: Excitation | None = None,
    wheel_angles: list[np.ndarray] | None = None,
) -> Log:
    """Log of the MuJoCo robot under the excitation (state read from the free joint at every sample).

    ``wheel_angles``, a list, receives the wheel joints' angles of every sample (:meth:`MujocoPlant.wheel_angles`:
    what encoders on the physics engine's wheels count, slip included), for a log of what a robot measures.
    """
    if not isinstance(plant, MujocoPlant):
        raise ConfigError(f"plant must be a MujocoPlant, got {type(plant).__name__}")
    if wheel_angles is not None and not isinstance(wheel_angles, list):
        raise ConfigError(f"wheel_angles must be a list to fill, got {type(wheel_angles).__name__}")
    excitation = Excitation(u_max=plant.params.u_max, seed=seed) if excitation is None else excitation
    plant.reset()
    if wheel_angles is not None:
        wheel_angles.clear()
        wheel_angles.append(plant.wheel_angles().copy())

    def step(u: np.ndarray, dt: float) -> np.ndarray:
        plant.hold(u, dt)
        if wheel_angles is not None:
            wheel_angles.append(plant.wheel_angles().copy())
        return plant.state()

    return _run(step, plant.state(), excitation, duration, rate)


def add_noise(log: Log, std: np.ndarray | list[float], *, seed: int = 0) -> Log:
    """The log with white Gaussian noise of standard deviations ``std`` (6, one per state) on ``q``."""
    std = np.asarray(std, dtype=float)
    if std.shape != (6,) or not np.all(np.isfinite(std)) or np.any(std < 0):
        raise ConfigError(f"noise std must be 6 finite numbers >= 0 (x, vx, y, vy, theta, omega), got {std!r}")
    rng = np.random.default_rng(seed)
    return Log(log.t, log.q + rng.standard_normal(log.q.shape) * std, log.u)
