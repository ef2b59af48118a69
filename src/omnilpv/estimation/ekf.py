"""An extended Kalman filter on the robot's own model: the state ``q`` plus the gyro bias and the wheel angles the
encoders count, the applied voltages as inputs, encoder counts through the wheel matrix, the gyro, and the
external pose with its latency compensated by a buffer of past steps (the filter re-runs from the pose's stamp);
vectorised over a batch of runs for Monte Carlo (:class:`BatchEKF`) and wrapped for one run as the loop's
``Estimator`` (:class:`ExtendedKalmanFilter`); the equations and what is tested are in
``docs/theory/estimation.md``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..robot.angles import wrap_angle
from ..robot.geometry import WheelLayout
from ..robot.params import RobotParams
from ..validate import number
from .model import RobotModel
from .sensors import SensorSuite

__all__ = ["ProcessNoise", "BatchEKF", "ExtendedKalmanFilter", "Innovation", "N_MAIN"]

#: The states an estimate reports, ``q`` and the gyro bias, before the wheel angles.
N_MAIN = 7
_TIME_TOL = 1e-9


@dataclass(frozen=True)
class ProcessNoise:
    """What the model does not know, as white noise densities (the filter's tuning).

    Parameters
    ----------
    acceleration : float
        Unmodelled force on the body, per unit mass [m/s^2/sqrt(Hz)], on each world axis.
    angular_acceleration : float
        Unmodelled torque per inertia [rad/s^2/sqrt(Hz)].
    wheel_slip : float
        Slip of each wheel on the floor [rad/sqrt(s)] (random walk of the counted angle against the model's).
    """

    acceleration: float = 0.05
    angular_acceleration: float = 0.05
    wheel_slip: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("acceleration", "angular_acceleration", "wheel_slip"):
            object.__setattr__(
                self, name, number(f"process_noise.{name}", getattr(self, name), minimum=0.0, maximum=1e3)
            )


@dataclass(frozen=True)
class Innovation:
    """One measurement update of a batch: its kind, time, normalised innovation squared per run and its
    dimension (the NIS is chi-square with ``dim`` degrees of freedom when the filter is consistent)."""

    kind: str
    t: float
    nis: np.ndarray
    dim: int


@dataclass
class _Step:
    t: float
    u: np.ndarray  # voltages held over the interval that ends at t
    meas: dict[str, np.ndarray]
    x: np.ndarray
    P: np.ndarray


class BatchEKF:
    """The filter over a batch of ``B`` synchronous runs (same sample times, their own measurements).

    State ``(x, y, theta, v_f, v_n, omega, b, phi_0 .. phi_{N-1})``: the pose in the world frame, the twist in
    the body frame (:class:`~omnilpv.estimation.model.RobotModel`: the wheels and the gyro then cannot see the
    heading, at any linearisation point), the gyro bias and each wheel's angle since the first count (the
    encoders are read as angles, their quantisation as uniform noise of one count). :meth:`step` and
    :meth:`covariance` give the robot's part in the world frame, ``(x, vx, y, vy, theta, omega, b)``. The
    noise model of the measurements is the one of ``sensors``, the suite the filter assumes.

    Parameters
    ----------
    model : RobotModel
        The robot's model.
    sensors : SensorSuite
        The sensors the filter assumes (noise densities, resolution, pose noise and latency).
    process_noise : ProcessNoise, optional
        The model's uncertainty.
    initial_std : sequence of 6 floats, optional
        Std of the initial state guess (x [m], vx [m/s], y, vy, theta [rad], omega [rad/s]).
    record : bool
        Keep every update's :class:`Innovation` in :attr:`innovations` (for consistency tests).
    """

    def __init__(
        self,
        model: RobotModel,
        sensors: SensorSuite,
        *,
        process_noise: ProcessNoise | None = None,
        initial_std: Any = (0.01, 0.01, 0.01, 0.01, 0.01, 0.01),
        record: bool = False,
    ) -> None:
        if not isinstance(model, RobotModel):
            raise ConfigError(f"model must be a RobotModel, got {type(model).__name__}")
        if not isinstance(sensors, SensorSuite):
            raise ConfigError(f"sensors must be a SensorSuite, got {type(sensors).__name__}")
        self.model = model
        self.sensors = sensors
        self.noise = ProcessNoise() if process_noise is None else process_noise
        std = np.asarray(initial_std, dtype=float)
        if std.shape != (6,) or not np.all(np.isfinite(std)) or np.any(std < 0) or np.any(std > 1e3):
            raise ConfigError(f"initial_std must be 6 finite numbers in [0, 1000], got {initial_std!r}")
        self.initial_std = std
        self.record = record
        self.innovations: list[Innovation] = []
        self.n = N_MAIN + model.n_wheels
        g = sensors.gyro
        self._r_gyro = g.reading_std**2
        res = sensors.encoders.resolution
        self._r_enc = res**2 / 12.0
        self._keep = 1.0 - sensors.encoders.missed_count_probability
        pose = sensors.pose
        self._r_pose = (
            None if pose is None else np.array([pose.position_noise, pose.position_noise, pose.heading_noise]) ** 2
        )
        self.dropped_poses = 0
        self.rate = 0.0
        self._buffer: deque[_Step] = deque()

    # -- set-up ------------------------------------------------------------------------------------------
    def reset(self, q0: np.ndarray, *, rate: float) -> None:
        """Start from the guess ``q0`` ``(B, 6)`` at the control ``rate`` [Hz]."""
        q0 = np.atleast_2d(np.asarray(q0, dtype=float))
        if q0.ndim != 2 or q0.shape[1] != 6 or not np.all(np.isfinite(q0)):
            raise ConfigError(f"q0 must be (B, 6) finite states (x, vx, y, vy, theta, omega), got shape {q0.shape}")
        self.rate = number("estimator rate", rate, minimum=0.0, exclusive=True, maximum=1e6, unit="Hz")
        B, n = q0.shape[0], self.n
        self.x = np.zeros((B, n))
        self.x[:, :6] = self.model.to_filter(q0)
        g = self.sensors.gyro
        var = np.zeros(n)
        var[6] = g.initial_bias**2 + g.initial_bias_std**2
        var[N_MAIN:] = self._r_enc  # the first count's quantisation
        self.P = np.broadcast_to(np.diag(var), (B, n, n)).copy()
        T = self.model.filter_jacobian(q0)  # the prior, given in the world frame, in the filter's coordinates
        self.P[:, :6, :6] = (T * self.initial_std**2) @ np.swapaxes(T, 1, 2)
        self._counts0: np.ndarray | None = None
        self._t: float | None = None
        self._buffer.clear()
        self.innovations.clear()
        self.dropped_poses = 0
        pose = self.sensors.pose
        latency = 0.0 if pose is None else pose.latency
        self._horizon = latency + 2.0 / rate + 1e-6

    # -- the steps ---------------------------------------------------------------------------------------
    def _f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        out = np.zeros_like(x)
        out[:, :6] = self.model.derivative(x[:, :6], u)
        out[:, N_MAIN:] = self.model.wheel_speeds(x[:, :6])
        return out

    def _predict(self, x: np.ndarray, P: np.ndarray, u: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        k1 = self._f(x, u)
        k2 = self._f(x + 0.5 * h * k1, u)
        k3 = self._f(x + 0.5 * h * k2, u)
        k4 = self._f(x + h * k3, u)
        x_new = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        n = self.n
        J = np.zeros((x.shape[0], n, n))
        J[:, :6, :6] = self.model.jacobian(x[:, :6], u)
        J[:, N_MAIN:, 3:6] = self.model.wheel_rate
        Jh = J * h
        F = np.eye(n) + Jh + 0.5 * Jh @ Jh + Jh @ Jh @ Jh / 6.0
        Qc = np.zeros(n)
        Qc[[3, 4]] = self.noise.acceleration**2  # isotropic: the same density on the body axes as on the world's
        Qc[5] = self.noise.angular_acceleration**2
        Qc[6] = self.sensors.gyro.bias_random_walk**2
        Qc[N_MAIN:] = self.noise.wheel_slip**2
        JQ = J * Qc[None, None, :]
        Qd = np.diag(Qc) * h + (JQ + np.swapaxes(JQ, 1, 2)) * (h**2 / 2) + JQ @ np.swapaxes(J, 1, 2) * (h**3 / 3)
        P_new = F @ P @ np.swapaxes(F, 1, 2) + Qd
        return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))

    def _update(
        self,
        x: np.ndarray,
        P: np.ndarray,
        H: np.ndarray,
        resid: np.ndarray,
        R: np.ndarray,
        mask: np.ndarray | None,
        kind: str,
        t: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Joseph-form update with ``H`` ``(m, n)``, innovations ``(B, m)``, noise ``R`` ``(m,)``."""
        PHt = P @ H.T  # (B, n, m)
        S = H @ PHt + np.diag(R)
        K = np.linalg.solve(S, np.swapaxes(PHt, 1, 2))  # (B, m, n), K^T
        K = np.swapaxes(K, 1, 2)
        if self.record:
            nis = np.einsum("bi,bi->b", resid, np.linalg.solve(S, resid[..., None])[..., 0])
            self.innovations.append(Innovation(kind, t, nis if mask is None else np.where(mask, nis, np.nan), len(R)))
        IKH = np.eye(self.n) - K @ H
        x_new = x + np.einsum("bnm,bm->bn", K, resid)
        P_new = IKH @ P @ np.swapaxes(IKH, 1, 2) + (K * R[None, None, :]) @ np.swapaxes(K, 1, 2)
        P_new = 0.5 * (P_new + np.swapaxes(P_new, 1, 2))
        if mask is not None:
            x_new = np.where(mask[:, None], x_new, x)
            P_new = np.where(mask[:, None, None], P_new, P)
        return x_new, P_new

    def _odometry_update(
        self, x: np.ndarray, P: np.ndarray, meas: Mapping[str, np.ndarray], t: float
    ) -> tuple[np.ndarray, np.ndarray]:
        counts = np.asarray(meas["encoder_counts"], dtype=float).reshape(x.shape[0], -1)
        gyro = np.asarray(meas["gyro"], dtype=float).reshape(x.shape[0], 1)
        N = self.model.n_wheels
        if counts.shape[1] != N:
            raise ConfigError(f"measurement encoder_counts must hold {N} wheels, got {counts.shape[1]}")
        if self._counts0 is None:
            self._counts0 = counts.copy()
        z_enc = (counts - self._counts0) * self.sensors.encoders.resolution
        H = np.zeros((N + 1, self.n))
        H[:N, N_MAIN:] = self._keep * np.eye(N)
        H[N, 5] = H[N, 6] = 1.0
        pred = x @ H.T
        resid = np.concatenate([z_enc, gyro], axis=1) - pred
        R = np.concatenate([np.full(N, self._r_enc), [self._r_gyro]])
        return self._update(x, P, H, resid, R, None, "odometry", t)

    def _pose_update(
        self, x: np.ndarray, P: np.ndarray, pose: np.ndarray, valid: np.ndarray, t: float
    ) -> tuple[np.ndarray, np.ndarray]:
        assert self._r_pose is not None
        H = np.zeros((3, self.n))
        H[0, 0] = H[1, 1] = H[2, 2] = 1.0
        safe = np.where(valid[:, None], pose, 0.0)
        resid = safe - x @ H.T
        resid[:, 2] = wrap_angle(resid[:, 2])
        return self._update(x, P, H, resid, self._r_pose, valid, "pose", t)

    def step(self, t: float, u_applied: np.ndarray, measurement: Mapping[str, np.ndarray]) -> np.ndarray:
        """Advance to the sample at ``t`` [s] with the voltages ``u_applied`` ``(B, N)`` held since the previous
        sample (ignored on the first), and fuse its measurement; returns the estimates ``(B, 7 + N)``."""
        if self.rate == 0.0:
            raise ConfigError("estimator: call reset(q0, rate=...) before update()")
        t = float(t)
        B = self.x.shape[0]
        u = np.asarray(u_applied, dtype=float).reshape(B, -1)
        if u.shape[1] != self.model.n_wheels or not np.all(np.isfinite(u)):
            raise ConfigError(f"u_applied must be {self.model.n_wheels} finite voltages per run, got {u_applied!r}")
        x, P = self.x, self.P
        if self._t is not None:
            h = t - self._t
            if not h > 0.0:
                raise ConfigError(f"estimator: sample times must increase, got t = {t!r} after {self._t!r}")
            x, P = self._predict(x, P, u, h)
        meas = {k: np.asarray(v) for k, v in measurement.items()}
        x, P = self._odometry_update(x, P, meas, t)
        self._buffer.append(_Step(t, u, meas, x, P))
        while self._buffer and self._buffer[0].t < t - self._horizon:
            self._buffer.popleft()
        if self._r_pose is not None and "pose_valid" in meas:
            valid = np.asarray(meas["pose_valid"], dtype=bool).reshape(B)
            if np.any(valid):
                x, P = self._fuse_delayed(meas, valid, x, P)
        self.x, self.P, self._t = x, P, t
        return self.estimate()

    def estimate(self) -> np.ndarray:
        """The current estimates ``(B, 7 + N)``: ``(x, vx, y, vy, theta, omega)`` in the world frame, the gyro
        bias and the wheel angles."""
        out = self.x.copy()
        out[:, :6] = self.model.to_world(self.x[:, :6])
        return out

    def covariance(self) -> np.ndarray:
        """Covariance of ``(x, vx, y, vy, theta, omega, b)`` ``(B, 7, 7)``, carried into the world frame by the
        Jacobian of the change of coordinates at the estimate."""
        T = np.zeros((self.x.shape[0], N_MAIN, N_MAIN))
        T[:, :6, :6] = self.model.world_jacobian(self.x[:, :6])
        T[:, 6, 6] = 1.0
        P = self.P[:, :N_MAIN, :N_MAIN]
        return T @ P @ np.swapaxes(T, 1, 2)

    def _fuse_delayed(
        self, meas: Mapping[str, np.ndarray], valid: np.ndarray, x: np.ndarray, P: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The pose update at its stamp, then the buffered steps re-run up to now."""
        B = valid.shape[0]
        stamps = np.asarray(meas["pose_stamp"], dtype=float).reshape(B)[valid]
        if np.ptp(stamps) > _TIME_TOL:
            raise ConfigError("BatchEKF: the runs of a batch must share their pose stamps")
        stamp = float(stamps[0])
        steps = list(self._buffer)
        at = [i for i, s in enumerate(steps) if s.t <= stamp + _TIME_TOL]
        if not at:
            self.dropped_poses += 1  # older than the buffer: cannot be placed
            return x, P
        i0 = at[-1]
        pose = np.asarray(meas["pose"], dtype=float).reshape(B, 3)
        first = steps[i0]
        xs, Ps = self._pose_update(first.x, first.P, pose, valid, first.t)
        first.x, first.P = xs, Ps
        record, self.record = self.record, False  # a re-run's odometry innovations were recorded already
        try:
            previous = first
            for s in steps[i0 + 1 :]:
                xs, Ps = self._predict(xs, Ps, s.u, s.t - previous.t)
                xs, Ps = self._odometry_update(xs, Ps, s.meas, s.t)
                s.x, s.P = xs, Ps
                previous = s
        finally:
            self.record = record
        return xs, Ps


@dataclass
class ExtendedKalmanFilter:
    """The filter of one run, as the closed loop's ``Estimator``: ``reset(q0, rate=...)``, then
    ``update(t, u_applied, measurement) -> q_hat (6,)``.

    Parameters
    ----------
    params : RobotParams
        The robot the filter models.
    sensors : SensorSuite
        The sensors it assumes (the same suite the loop measures with, or a nominal one).
    layout : WheelLayout, optional
        The wheels (the paper's ring by default).
    structure : {"paper", "rigid"}
        The model's structure (as :func:`omnilpv.robot.dynamics`).
    process_noise : ProcessNoise, optional
    initial_std : 6 floats
        Std of the initial guess (x [m], vx [m/s], y, vy, theta [rad], omega [rad/s]).
    """

    params: RobotParams
    sensors: SensorSuite = field(default_factory=SensorSuite.realistic)
    layout: WheelLayout | None = None
    structure: str = "paper"
    process_noise: ProcessNoise | None = None
    initial_std: tuple[float, ...] = (0.01, 0.01, 0.01, 0.01, 0.01, 0.01)

    def __post_init__(self) -> None:
        self._filter = BatchEKF(
            RobotModel(self.params, self.layout, self.structure),
            self.sensors,
            process_noise=self.process_noise,
            initial_std=self.initial_std,
        )

    def reset(self, q0: np.ndarray, *, rate: float) -> None:
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (6,):
            raise ConfigError(f"q0 must be 6 numbers (x, vx, y, vy, theta, omega), got shape {q0.shape}")
        self._filter.reset(q0[None], rate=rate)

    def update(self, t: float, u_applied: np.ndarray, measurement: Mapping[str, np.ndarray]) -> np.ndarray:
        return self._filter.step(t, np.asarray(u_applied, dtype=float)[None], measurement)[0, :6].copy()

    @property
    def gyro_bias(self) -> float:
        """The current estimate of the gyro bias [rad/s]."""
        return float(self._filter.x[0, 6])

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of ``(q, b)``, ``(7, 7)``."""
        return self._filter.covariance()[0]

    @property
    def dropped_poses(self) -> int:
        """Poses that arrived older than the filter's buffer (never when the latency is as configured)."""
        return self._filter.dropped_poses
