"""Dynamic model (1)-(6) of the four-wheeled omnidirectional robot.
State ``q = (x, vx, y, vy, theta, omega)`` in the inertial frame; input ``u`` the
four motor voltages ``(u0, u1, u2, u3)``. Wheels 1 and 3 push along the robot's
front axis, wheels 0 and 2 along its normal, all at lever arm ``d``.
This is the plain NumPy path of the model, written term by term after the
equations; the compiled kernel in :mod:`omnilpv.kernels` is tested against it.
"""

from __future__ import annotations

import numpy as np

from .params import Coefficients

__all__ = ["SIGN_DEADBAND", "coulomb_sign", "input_matrix", "velocity_accelerations", "robot_derivative"]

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
