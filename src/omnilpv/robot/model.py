"""Dynamic model (1)-(6) of the four-wheeled omnidirectional robot, and the lumped model of any base.
State ``q = (x, vx, y, vy, theta, omega)`` in the inertial frame; input ``u`` the
four motor voltages ``(u0, u1, u2, u3)``. Wheels 1 and 3 push along the robot's
front axis, wheels 0 and 2 along its normal, all at lever arm ``d``.
This is the plain NumPy path of the model, written term by term after the
equations; the compiled kernel in :mod:`omnilpv.kernels` is tested against it.
:class:`BaseModel` (from :func:`base_model`) is the same model for any wheel layout and structure.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..lpv.symmetry import signed_permutation
from .geometry import WheelLayout
from .params import Coefficients, RobotParams

__all__ = [
    "SIGN_DEADBAND",
    "coulomb_sign",
    "input_matrix",
    "velocity_accelerations",
    "robot_derivative",
    "BaseModel",
    "base_model",
    "wheel_coefficients",
    "wheel_matrices",
]

#: Values within this distance of zero count as zero in ``sign()``.
#: Two arithmetic orders of the same sum differ by a few ulps of its terms
#: (volts times 3.6 1/s^2, about 1e-14); a velocity that small after one step is
#: 1e-17. Treating |v| <= 1e-12 as zero makes the Coulomb term independent of the
#: summation order, while any physical velocity (well above 1e-12 m/s) keeps its sign.
SIGN_DEADBAND = 1e-12


def coulomb_sign(v: float | np.ndarray) -> float | np.ndarray:
    """``sign(v)`` with a dead-band of :data:`SIGN_DEADBAND` around zero.

    Used by the plant, the reference model and the feedforward alike, so the
    Coulomb terms of (2), (4), (6), (8), (10), (12) and (25) always agree.
    """
    v = np.asarray(v, dtype=float)
    out = np.where(np.abs(v) <= SIGN_DEADBAND, 0.0, np.sign(v))
    return out if out.ndim else float(out)


def input_matrix(theta: float, co: Coefficients) -> np.ndarray:
    """Input matrix of the accelerations ``(vx', vy', omega')`` in (2), (4), (6).

    Rows are the x-, y- and angular acceleration; columns the wheels 0..3.
    The first two rows are also rows 2 and 4 of ``A_ref`` in (24) and of ``B`` in (13).
    """
    s, c = np.sin(theta), np.cos(theta)
    b3 = np.full_like(s, co.b3)  # broadcast, so a stack of headings gives shape (3, 4, N)
    return np.array(
        [
            [-co.B21 * s, co.B12 * c, -co.B23 * s, co.B14 * c],
            [co.B21 * c, co.B12 * s, co.B23 * c, co.B14 * s],
            [b3, b3, b3, b3],
        ]
    )


def coulomb_accelerations(q: np.ndarray, co: Coefficients) -> np.ndarray:
    """Coulomb friction terms of (2), (4), (6), scheduled on the robot's own state ``q``."""
    _, vx, _, vy, theta, omega = q
    s, c = np.sin(theta), np.cos(theta)
    front = coulomb_sign(vx * c + vy * s)  # velocity along the robot's front axis
    normal = coulomb_sign(-vx * s + vy * c)  # velocity along its normal
    return np.array(
        [
            co.K11 * c * front - co.K22 * s * normal,
            co.K11 * s * front + co.K22 * c * normal,
            co.K33 * coulomb_sign(omega),
        ]
    )


def velocity_accelerations(q: np.ndarray, velocities: np.ndarray, u: np.ndarray, co: Coefficients) -> np.ndarray:
    """Accelerations ``(vx', vy', omega')`` of (2), (4), (6) and of (8), (10), (12).

    The robot model and the reference model share this right-hand side: both are
    scheduled on the *robot's* heading, angular speed and velocity signs ``q``,
    and differ only in the velocities they propagate and the input they receive.

    Parameters
    ----------
    q : array of shape (6,)
        Robot state that schedules the model (theta, omega and Coulomb signs).
    velocities : array of shape (3,)
        ``(vx, vy, omega)`` being propagated: the robot's, or the reference's.
    u : array of shape (4,)
        Motor voltages: the applied ones, or the reference inputs ``u^r``.
    """
    theta, omega = q[4], q[5]
    s, c = np.sin(theta), np.cos(theta)
    vx, vy, w = velocities
    viscous = np.array(
        [
            (co.A11 * c**2 + co.A22 * s**2) * vx + ((co.A11 - co.A22) * s * c - omega) * vy,
            ((co.A11 - co.A22) * s * c + omega) * vx + (co.A11 * s**2 + co.A22 * c**2) * vy,
            co.A33 * w,
        ]
    )
    # einsum: one state, or a stack of states along the last axis (batched feedforward checks)
    return (
        viscous
        + coulomb_accelerations(q, co)
        + np.einsum("ij...,j...->i...", input_matrix(theta, co), np.asarray(u, dtype=float))
    )


def robot_derivative(q: np.ndarray, u: np.ndarray, co: Coefficients) -> np.ndarray:
    """Right-hand side of the robot model (1)-(6): ``q' = f(q, u)``."""
    q = np.asarray(q, dtype=float)
    acc = velocity_accelerations(q, q[[1, 3, 5]], u, co)
    return np.array([q[1], acc[0], q[3], acc[1], q[5], acc[2]])


def wheel_coefficients(params: RobotParams, layout: WheelLayout) -> tuple[np.ndarray, np.ndarray]:
    """Per wheel, the force per volt ``k_u = l Kt / (r R)`` [N/V] and the back-EMF drag ``k_e = (Kt l / r)^2 / R``
    [N s/m], from the wheel's own ``Kt, l, r, R`` where it has them and the robot's otherwise."""
    Kt = layout.per_wheel("Kt", params.Kt)
    gear = layout.per_wheel("l", params.l)
    radius = layout.per_wheel("r", params.r)
    R = layout.per_wheel("R", params.R)
    return gear * Kt / (radius * R), (Kt * gear / radius) ** 2 / R


def wheel_matrices(params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """The wheels of a robot as two matrices of its rim-speed matrix ``G``: the body wrench per volt
    ``G diag(k_u)`` (3, N) and the back-EMF drag ``G diag(k_e) G^T`` (3, 3) [N s/m] (:func:`wheel_coefficients`)."""
    G = params.wheels.G
    k_u, k_e = wheel_coefficients(params, params.wheels)
    return G * k_u, (G * k_e) @ G.T


#: Entries of a base's lumped matrices below this fraction of their largest are rounding (``cos 90 deg``).
_ROUNDING = 1e-12


@dataclass(frozen=True, eq=False)
class BaseModel:
    """The lumped model of any base, in the body frame: ``nu' = P nu + Bb u + K sign(nu)``.

    ``nu = (front, normal, omega)`` is the body twist. In the world frame the velocity block of the
    model is ``T(theta) P T(theta)^T`` (``T = blockdiag(R(theta), 1)``), plus ``omega x v`` for the
    paper's structure; the derivation is in ``docs/theory/wheel-layouts.md``. :func:`base_model` builds
    it from a robot; for the paper's ring its entries are the coefficients under equation (6) exactly.

    Attributes
    ----------
    P : ndarray (3, 3)
        Viscous friction and back-EMF [1/s]; its translation block is symmetric.
    Bb : ndarray (3, N)
        Body-frame accelerations per volt of each wheel.
    K : ndarray (3,)
        Coulomb accelerations along front, normal and rotation (``<= 0``).
    u_max : float
        Saturation of every motor voltage [V].
    structure : {"paper", "rigid"}
    omega_bar : float
        Bound on ``|omega|`` under saturation [rad/s].
    """

    P: np.ndarray
    Bb: np.ndarray
    K: np.ndarray
    u_max: float
    structure: str
    omega_bar: float

    @property
    def n_wheels(self) -> int:
        return int(self.Bb.shape[1])

    @property
    def coupled(self) -> bool:
        """True where translation and rotation are coupled (``P`` not block diagonal)."""
        return bool(np.any(self.P[:2, 2] != 0.0) or np.any(self.P[2, :2] != 0.0))

    @property
    def isotropic(self) -> bool:
        """True where the translation damping is the same in every direction."""
        return bool(self.P[0, 1] == 0.0 and self.P[0, 0] == self.P[1, 1])

    def rotation_order(self, *, rtol: float = 1e-9) -> int:
        """The largest ``k`` in 1..8 such that turning the base by ``2 pi / k`` only relabels its wheels: the
        rotated inputs ``T(2 pi / k) Bb`` are the columns of ``Bb`` permuted, each up to its sign (compared to
        ``rtol`` times the largest entry). Then ``B(theta + 2 pi / k) = B(theta) P`` for a signed permutation
        ``P``, and heading sectors that far apart have the same LMIs up to the relabelling."""
        Bb = self.Bb
        atol = rtol * max(float(np.max(np.abs(Bb))), 1e-300)
        for k in range(8, 1, -1):
            c, s = math.cos(2.0 * math.pi / k), math.sin(2.0 * math.pi / k)
            turned = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ Bb
            if signed_permutation(Bb[None], turned[None], atol) is not None:
                return k
        return 1

    def world_input_matrix(self, theta: Any) -> np.ndarray:
        """World-frame accelerations ``(vx', vy', omega')`` per volt, shape ``(3, N)`` (``(3, N, ...)`` for a
        stack of headings): the ``A_ref`` of (24) for any base."""
        s, c = np.sin(theta), np.cos(theta)
        bx, by, bw = self.Bb
        s_, c_ = np.asarray(s)[..., None], np.asarray(c)[..., None]
        rows = np.stack(np.broadcast_arrays(c_ * bx - s_ * by, s_ * bx + c_ * by, bw + 0.0 * s_), axis=0)
        return np.moveaxis(rows, -1, 1)  # (3, N, ...)

    def viscous(self, q: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """``L(theta, omega) v``: the world-frame velocity block at the robot state ``q`` times ``velocities``."""
        theta, omega = q[4], q[5]
        s, c = np.sin(theta), np.cos(theta)
        vx, vy, w = velocities
        (a11, a12, a13), (_, a22, a23), (a31, a32, a33) = self.P
        th1 = a11 * c**2 + a22 * s**2
        th4 = a11 * s**2 + a22 * c**2
        cross = (a11 - a22) * s * c
        if a12 != 0.0:
            th1 = th1 - 2.0 * a12 * s * c
            th4 = th4 + 2.0 * a12 * s * c
            cross = cross + a12 * (c**2 - s**2)
        spin = omega if self.structure == "paper" else 0.0
        rows = [th1 * vx + (cross - spin) * vy, (cross + spin) * vx + th4 * vy, a33 * w]
        if self.coupled:
            rows[0] = rows[0] + (c * a13 - s * a23) * w
            rows[1] = rows[1] + (s * a13 + c * a23) * w
            rows[2] = rows[2] + (c * a31 - s * a32) * vx + (s * a31 + c * a32) * vy
        return np.array(rows)

    def coulomb(self, q: np.ndarray) -> np.ndarray:
        """Coulomb friction in the world frame, scheduled on the robot's own state ``q``."""
        _, vx, _, vy, theta, omega = q
        s, c = np.sin(theta), np.cos(theta)
        front = coulomb_sign(vx * c + vy * s)
        normal = coulomb_sign(-vx * s + vy * c)
        kx, ky, kw = self.K
        return np.array([kx * c * front - ky * s * normal, kx * s * front + ky * c * normal, kw * coulomb_sign(omega)])

    def accelerations(self, q: np.ndarray, velocities: np.ndarray, u: np.ndarray) -> np.ndarray:
        """World-frame ``(vx', vy', omega')`` of the velocities being propagated under input ``u``, scheduled
        on the robot state ``q`` (the robot model and the reference model of any base share it)."""
        return (
            self.viscous(q, velocities)
            + self.coulomb(q)
            + np.einsum("ij...,j...->i...", self.world_input_matrix(q[4]), np.asarray(u, dtype=float))
        )

    def feedforward(self, q: np.ndarray, dp: np.ndarray, ddp: np.ndarray) -> np.ndarray:
        """The least-norm voltages ``u^r = A_ref^+ beta_ref`` of (23)-(26) for any base: the ``N`` voltages of
        smallest norm that give the desired accelerations ``ddp`` to the reference on the path (state ``q``,
        rates ``dp``), ``beta_ref = ddp - L(theta, omega) dp - c(q)``. ``A_ref`` (:meth:`world_input_matrix`)
        has rank 3 at every heading (a base whose wheels span every twist), so ``A_ref u^r = beta_ref`` holds
        exactly; with more than three wheels ``u^r`` is orthogonal to the voltages that move nothing. ``q``
        ``(6,)`` or ``(6, ...)``, ``dp, ddp`` ``(3,)`` or ``(3, ...)``; returns ``(N,)`` or ``(N, ...)``."""
        q, dp, ddp = (np.asarray(a, dtype=float) for a in (q, dp, ddp))
        beta = ddp - self.accelerations(q, dp, np.zeros((self.n_wheels, *q.shape[1:])))
        A_ref = np.moveaxis(self.world_input_matrix(q[4]), (0, 1), (-2, -1))  # (..., 3, N)
        u = np.linalg.pinv(A_ref) @ np.moveaxis(beta, 0, -1)[..., None]
        return np.moveaxis(u[..., 0], -1, 0)


def _clean(a: np.ndarray) -> np.ndarray:
    scale = float(np.max(np.abs(a))) if a.size else 0.0
    return np.where(np.abs(a) <= _ROUNDING * scale, 0.0, a) + 0.0


def base_model(params: RobotParams) -> BaseModel:
    """The :class:`BaseModel` of a robot: from its wheels, or, for the paper's ring, from the coefficients under
    equation (6) (``P = diag(A11, A22, A33)``, ``Bb`` of ``b`` and ``b3``, ``K = (K11, K22, K33)``), exactly."""
    if params.is_paper_ring:
        co = params.coefficients_table1()
        b, b3 = co.b, co.b3
        return BaseModel(
            P=np.diag([co.A11, co.A22, co.A33]),
            Bb=np.array([[0.0, -b, 0.0, b], [b, 0.0, -b, 0.0], [b3, b3, b3, b3]]),
            K=np.array([co.K11, co.K22, co.K33]),
            u_max=co.u_max,
            structure=params.structure,
            omega_bar=co.omega_bar,
        )
    wrench, drag = wheel_matrices(params)
    inertia = np.array([params.M, params.M, params.J])
    D = drag + np.diag([params.Bv, params.Bvn, params.Bw])
    D = _clean(0.5 * (D + D.T))
    P = -D / inertia[:, None]
    Bb = _clean(wrench / inertia[:, None])
    K = -np.array([params.Cv, params.Cvn, params.Cw]) / inertia
    coupled = bool(np.any(D[:2, 2] != 0.0))
    if not coupled:  # the rotation alone: omega' = P33 omega + sum_j Bb_3j u_j + K3 sign(omega)
        omega_bar = abs((float(np.sum(np.abs(Bb[2]))) * params.u_max + K[2]) / P[2, 2])
    else:  # kinetic energy: it falls wherever |nu|_M > |f|_{M^-1} / lambda_min(M^-1/2 D M^-1/2)
        scaled = D / np.sqrt(np.outer(inertia, inertia))
        lam = float(np.linalg.eigvalsh(scaled)[0])
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=params.n_wheels))) * params.u_max
        force = corners @ wrench.T  # (2^N, 3): the wheels' generalized force
        reach = float(np.sqrt(np.max(np.sum(force**2 / inertia, axis=1)))) / lam
        omega_bar = reach / math.sqrt(params.J)
    return BaseModel(P=P, Bb=Bb, K=K, u_max=params.u_max, structure=params.structure, omega_bar=omega_bar)
