"""An LPV observer whose error dynamics are certified by LMIs: the certificate's choice between a statistical
promise (the EKF) and a proof.

The robot's model in quasi-LPV form, ``q' = A(theta) q + B(theta) u + c(q)`` (:mod:`omnilpv.robot.errormodel`:
the scheduling variables depend on the heading and the spin only), is observed from ``y = C q = (x, y, theta,
omega)``: a pose and the gyro. The observer ``q_hat' = A q_hat + B u + c(q_hat) + L(theta) (y - C q_hat)``,
scheduled on the *measured* heading and spin, has the error dynamics ``e' = (A(theta) - L(theta) C) e`` (plus
the Coulomb mismatch ``c(q) - c(q_hat)``, zero for a robot without Coulomb friction). Its vertex gains
``L_i`` come from the dual of the controller's LMIs (``A^T + C^T K``, ``L = -K^T``) with one common Lyapunov
matrix, so every frozen ``A(theta) - L(theta) C`` of the box has its poles left of ``-sigma``. The
certificate is checked again, independently, on construction and on load (:meth:`LPVObserver.from_dict`),
and ``||e(t)|| <= sqrt(cond X) exp(-sigma t) ||e(0)||`` follows (``docs/theory/estimation.md``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import CertificateError, ConfigError
from ..lpv import LMIRegion, PolytopicRegion, SwitchingPolytopicSystem, certify, synthesize
from ..robot.errormodel import lpv_box, lpv_coordinates, lpv_full, lpv_matrices, lpv_scheduling, lpv_state_matrix
from ..robot.model import BaseModel, base_model
from ..robot.params import RobotParams
from ..validate import number

__all__ = ["LPVObserver", "MEASURED"]

#: The states the observer measures: x, y (the pose's position), theta (its heading) and omega (the gyro).
MEASURED = (0, 2, 4, 5)


def _dual(model: BaseModel, omega_max: float) -> tuple[SwitchingPolytopicSystem, Any]:
    box = lpv_box(model, omega_max=omega_max)
    A = lpv_state_matrix(lpv_full(box.vertices(), model), model)
    C = np.zeros((len(MEASURED), 6))
    C[np.arange(len(MEASURED)), MEASURED] = 1.0
    return SwitchingPolytopicSystem((PolytopicRegion(np.swapaxes(A, 1, 2), C.T[None]),)), box


class LPVObserver:
    """The certified LPV observer of a robot, as the closed loop's ``Estimator``.

    Parameters
    ----------
    params : RobotParams
        The robot (any base; its :attr:`~RobotParams.structure`).
    sigma : float
        Decay rate the error dynamics are certified for [1/s]: every frozen pole left of ``-sigma``.
    gain_bound : float
        Largest spectral norm of a vertex gain (keeps the noise the observer passes on bounded).
    omega_max : float
        The spin [rad/s] the certificate covers, for the published structure, whose ``A`` carries
        ``omega``: the box of the scheduling variables spans ``|omega| <= omega_max``. The default, 5 rad/s,
        covers Section 5 (0.31 rad/s) with room. The saturation bound (29 rad/s on the paper's robot) needs
        gains of 5,000 and more. :attr:`outside` counts the samples whose measured spin left it. The rigid
        structure has no ``omega`` in ``A``: its certificate covers every spin.

    Notes
    -----
    It reads ``"pose"`` ``(3,)`` and ``"gyro"`` ``(1,)`` of :class:`~omnilpv.estimation.SensorSuite`. A sample
    without a valid pose keeps the last one, so it suits a pose at the control rate (a localisation filter's
    output, or motion capture at a high rate).
    """

    def __init__(
        self, params: RobotParams, *, sigma: float = 2.0, gain_bound: float = 500.0, omega_max: float = 5.0
    ) -> None:
        if not isinstance(params, RobotParams):
            raise ConfigError(f"params must be a RobotParams, got {type(params).__name__}")
        self.params = params
        self.sigma = number("observer sigma [1/s]", sigma, minimum=0.0, exclusive=True, maximum=1e4)
        self.gain_bound = number("observer gain_bound", gain_bound, minimum=0.0, exclusive=True, maximum=1e9)
        self.omega_max = number("observer omega_max [rad/s]", omega_max, minimum=0.0, maximum=1e4)
        self.model = base_model(params)
        self._dual, self.box = _dual(self.model, self.omega_max)
        region = LMIRegion.halfplane(self.sigma)
        fb = synthesize(self._dual, region, objective="feasibility", gain_bound=self.gain_bound)
        self._install(fb.X, fb.gains[0])

    def _install(self, X: np.ndarray, K: np.ndarray) -> None:
        """Check ``(X, K)`` of the dual independently, then keep ``L_i = -K_i^T``; raises when it fails."""
        self.certificate = certify(self._dual, LMIRegion.halfplane(self.sigma), X, [K])
        self.X = np.array(X, dtype=float)
        self.dual_gains = np.array(K, dtype=float)
        self.L = -np.swapaxes(self.dual_gains, 1, 2)  # (V, 6, 4)
        eig = np.linalg.eigvalsh(0.5 * (self.X + self.X.T))
        self.overshoot = float(np.sqrt(eig[-1] / eig[0]))
        """``sqrt(cond X)``: the dual's ``X`` is the error's Lyapunov matrix (``(A - LC)^T X + X (A - LC) <
        -2 sigma X``), so ``||e(t)|| <= overshoot exp(-sigma t) ||e(0)||``."""
        self._axes = list(lpv_coordinates(self.model))
        self._q = np.zeros(6)
        self._y: np.ndarray | None = None
        self._t: float | None = None
        self.outside = 0

    # -- the file -------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The observer as JSON-ready data: the robot, sigma, the bound and the LMI solution."""
        return {
            "robot": self.params.to_dict(),
            "sigma": self.sigma,
            "gain_bound": self.gain_bound,
            "omega_max": self.omega_max,
            "X": self.X.tolist(),
            "dual_gains": self.dual_gains.tolist(),
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], *, source: str = "observer") -> LPVObserver:
        """An observer from :meth:`to_dict`'s data, its certificate checked again from the robot it names
        (nothing the data claims is believed: the vertex systems are rebuilt, the LMIs re-checked)."""
        keys = {"robot", "sigma", "gain_bound", "omega_max", "X", "dual_gains"}
        if not isinstance(doc, Mapping) or set(doc) != keys:
            raise ConfigError(f"{source}: expected the keys {', '.join(sorted(keys))}")
        obs = cls.__new__(cls)
        obs.params = RobotParams.from_mapping(doc["robot"], source=f"{source}: robot")
        obs.sigma = number(f"{source}: sigma", doc["sigma"], minimum=0.0, exclusive=True, maximum=1e4)
        obs.gain_bound = number(f"{source}: gain_bound", doc["gain_bound"], minimum=0.0, exclusive=True, maximum=1e9)
        obs.omega_max = number(f"{source}: omega_max", doc["omega_max"], minimum=0.0, maximum=1e4)
        obs.model = base_model(obs.params)
        obs._dual, obs.box = _dual(obs.model, obs.omega_max)
        try:
            X = np.array(doc["X"], dtype=float)
            K = np.array(doc["dual_gains"], dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: X and dual_gains must be arrays of numbers") from None
        n_v = obs.box.n_vertices
        if (
            X.shape != (6, 6)
            or K.shape != (n_v, len(MEASURED), 6)
            or not (np.all(np.isfinite(X)) and np.all(np.isfinite(K)))
        ):
            raise ConfigError(f"{source}: X must be 6x6 and dual_gains {n_v}x{len(MEASURED)}x6, finite")
        if float(np.max(np.linalg.norm(K, ord=2, axis=(1, 2)))) > obs.gain_bound * (1 + 1e-6):
            raise CertificateError(f"{source}: a vertex gain exceeds the stated gain_bound {obs.gain_bound:g}")
        try:
            obs._install(X, K)
        except CertificateError as exc:
            raise CertificateError(f"{source}: observer refused: {exc}") from None
        return obs

    # -- the frozen error dynamics ----------------------------------------------------------------------------
    def gain(self, q: np.ndarray) -> np.ndarray:
        """``L(theta)`` ``(6, 4)`` at the scheduling of the state ``q`` (its heading and spin)."""
        th = lpv_scheduling(np.asarray(q, dtype=float), self.model)
        gamma = self.box.coordinates(th[self._axes], clip=True)
        return np.tensordot(gamma, self.L, axes=1)

    def error_matrix(self, q: np.ndarray) -> np.ndarray:
        """``A(theta) - L(theta) C`` at the state ``q``: the frozen error dynamics the certificate is about."""
        A, _ = lpv_matrices(lpv_scheduling(np.asarray(q, dtype=float), self.model), self.model)
        LC = np.zeros((6, 6))
        LC[:, list(MEASURED)] = self.gain(q)
        return A - LC

    # -- the Estimator interface -----------------------------------------------------------------------------
    def reset(self, q0: np.ndarray, *, rate: float) -> None:
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise ConfigError(f"q0 must be 6 finite numbers (x, vx, y, vy, theta, omega), got {q0!r}")
        number("observer rate [Hz]", rate, minimum=0.0, exclusive=True, maximum=1e6)
        self._q, self._y, self._t = q0.copy(), None, None
        self.outside = 0

    def _derivative(self, q: np.ndarray, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        scheduled = q.copy()
        scheduled[4], scheduled[5] = y[2], y[3]  # the measured heading and spin
        A, B = lpv_matrices(lpv_scheduling(scheduled, self.model), self.model)
        out = A @ q + B @ u + self.gain(scheduled) @ (y - q[list(MEASURED)])
        out[[1, 3, 5]] += self.model.coulomb(q)
        return out

    def _measured(self, measurement: Mapping[str, np.ndarray], last: np.ndarray | None) -> np.ndarray:
        """``y = (x, y, theta, omega)`` of a measurement (heading unwrapped next to the last; a sample without a
        valid pose keeps the last pose)."""
        pose = np.asarray(measurement["pose"], dtype=float).reshape(-1)
        valid = bool(np.asarray(measurement.get("pose_valid", [True])).reshape(-1)[0]) and bool(
            pose.shape == (3,) and np.all(np.isfinite(pose))
        )
        gyro = float(np.asarray(measurement["gyro"], dtype=float).reshape(-1)[0])
        if not np.isfinite(gyro):
            raise ConfigError("the LPV observer got a non-finite gyro reading")
        if self.model.structure == "paper" and abs(gyro) > self.omega_max:
            self.outside += 1
        ref = self._q[4] if last is None else last[2]
        if valid:
            return np.array([pose[0], pose[1], ref + np.remainder(pose[2] - ref + np.pi, 2 * np.pi) - np.pi, gyro])
        if last is not None:
            return np.array([last[0], last[1], last[2], gyro])
        return np.array([self._q[0], self._q[2], self._q[4], gyro])

    def update(self, t: float, u_applied: np.ndarray, measurement: Mapping[str, np.ndarray]) -> np.ndarray:
        """Advance over the hold that ends at ``t`` (RK4, the measurement interpolated linearly from the
        previous sample's to this one's, the voltages held), and return the estimate at ``t``."""
        u = np.asarray(u_applied, dtype=float)
        if u.shape != (self.model.n_wheels,) or not np.all(np.isfinite(u)):
            raise ConfigError(f"u_applied must be {self.model.n_wheels} finite voltages, got {u_applied!r}")
        if "gyro" not in measurement or "pose" not in measurement:
            raise ConfigError(f"the LPV observer reads 'pose' and 'gyro', got {sorted(measurement)}")
        y1 = self._measured(measurement, self._y)
        if self._t is not None and self._y is not None:
            h = float(t) - self._t
            if not h > 0.0:
                raise ConfigError(f"observer: sample times must increase, got t = {t!r} after {self._t!r}")
            y0, q = self._y, self._q
            ym = 0.5 * (y0 + y1)
            k1 = self._derivative(q, u, y0)
            k2 = self._derivative(q + 0.5 * h * k1, u, ym)
            k3 = self._derivative(q + 0.5 * h * k2, u, ym)
            k4 = self._derivative(q + h * k3, u, y1)
            self._q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._y, self._t = y1, float(t)
        return self._q.copy()
