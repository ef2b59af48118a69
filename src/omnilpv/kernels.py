"""Compiled (numba) kernels of the sampled-data closed loop.

They take plain arrays and scalars, allocate nothing per step, and return a
status code that :mod:`omnilpv.simulate` turns into an exception. Inputs are
validated on the Python side before the call, never here.

The arithmetic is written as explicit sums, term by term; the plain NumPy path
(:mod:`omnilpv.robot`, :mod:`omnilpv.reference`, :mod:`omnilpv.controller`) uses
matrix products instead, and the tests compare the two.

Layout of ``coef``: ``(A11, A22, A33, b, b3, K11, K22, K33, u_max)``, see
:meth:`omnilpv.params.Coefficients.as_array`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .robot import SIGN_DEADBAND

__all__ = ["STATUS_OK", "STATUS_NONFINITE", "closed_loop"]

STATUS_OK = 0
STATUS_NONFINITE = 1

_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def _sgn(v):
    if abs(v) <= SIGN_DEADBAND:
        return 0.0
    return 1.0 if v > 0.0 else -1.0


@njit(cache=True)
def _accelerations(coef, theta, omega, vx_s, vy_s, vx, vy, w, u0, u1, u2, u3, out):
    """(2), (4), (6) / (8), (10), (12): scheduled on (theta, omega, vx_s, vy_s), propagating (vx, vy, w)."""
    A11, A22, A33, b, b3, K11, K22, K33 = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5], coef[6], coef[7]
    s = math.sin(theta)
    c = math.cos(theta)
    front = _sgn(vx_s * c + vy_s * s)
    normal = _sgn(-vx_s * s + vy_s * c)
    cross = (A11 - A22) * s * c
    # B21 = B14 = b, B12 = B23 = -b
    out[0] = ((A11 * c * c + A22 * s * s) * vx + (cross - omega) * vy
              + K11 * c * front - K22 * s * normal
              - b * s * u0 - b * c * u1 + b * s * u2 + b * c * u3)
    out[1] = ((cross + omega) * vx + (A11 * s * s + A22 * c * c) * vy
              + K11 * s * front + K22 * c * normal
              + b * c * u0 - b * s * u1 - b * c * u2 + b * s * u3)
    out[2] = A33 * w + b3 * u0 + b3 * u1 + b3 * u2 + b3 * u3 + K33 * _sgn(omega)


@njit(cache=True)
def _robot_rhs(coef, q, u, acc, dq):
    _accelerations(coef, q[4], q[5], q[1], q[3], q[1], q[3], q[5], u[0], u[1], u[2], u[3], acc)
    dq[0] = q[1]
    dq[1] = acc[0]
    dq[2] = q[3]
    dq[3] = acc[1]
    dq[4] = q[5]
    dq[5] = acc[2]


@njit(cache=True)
def _reference_rhs(coef, qr, qs, u, acc, dq):
    _accelerations(coef, qs[4], qs[5], qs[1], qs[3], qr[1], qr[3], qr[5], u[0], u[1], u[2], u[3], acc)
    dq[0] = qr[1]
    dq[1] = acc[0]
    dq[2] = qr[3]
    dq[3] = acc[1]
    dq[4] = qr[5]
    dq[5] = acc[2]


@njit(cache=True)
def _rk4_step(coef, x, held, u, h, is_reference, k1, k2, k3, k4, tmp, acc):
    """One classical RK4 step of the robot (or, with ``is_reference``, of the reference model)."""
    if is_reference:
        _reference_rhs(coef, x, held, u, acc, k1)
    else:
        _robot_rhs(coef, x, u, acc, k1)
    for i in range(6):
        tmp[i] = x[i] + 0.5 * h * k1[i]
    if is_reference:
        _reference_rhs(coef, tmp, held, u, acc, k2)
    else:
        _robot_rhs(coef, tmp, u, acc, k2)
    for i in range(6):
        tmp[i] = x[i] + 0.5 * h * k2[i]
    if is_reference:
        _reference_rhs(coef, tmp, held, u, acc, k3)
    else:
        _robot_rhs(coef, tmp, u, acc, k3)
    for i in range(6):
        tmp[i] = x[i] + h * k3[i]
    if is_reference:
        _reference_rhs(coef, tmp, held, u, acc, k4)
    else:
        _robot_rhs(coef, tmp, u, acc, k4)
    for i in range(6):
        x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def _feedforward(coef, q, d, acc, ur):
    """(23)-(26): ``u^r = A_ref^T (A_ref A_ref^T)^-1 beta`` with ``d = (dp, ddp)`` the desired rates.

    ``A_ref`` has full row rank; the 3x3 Gram matrix is inverted by cofactors.
    """
    b, b3 = coef[3], coef[4]
    theta = q[4]
    s = math.sin(theta)
    c = math.cos(theta)
    # beta = ddp - accelerations(q, dp, u = 0)
    _accelerations(coef, theta, q[5], q[1], q[3], d[0], d[1], d[2], 0.0, 0.0, 0.0, 0.0, acc)
    r0 = d[3] - acc[0]
    r1 = d[4] - acc[1]
    r2 = d[5] - acc[2]
    # Rows of A_ref (24).
    a00, a01, a02, a03 = -b * s, -b * c, b * s, b * c
    a10, a11, a12, a13 = b * c, -b * s, -b * c, b * s
    a20, a21, a22, a23 = b3, b3, b3, b3
    g00 = a00 * a00 + a01 * a01 + a02 * a02 + a03 * a03
    g01 = a00 * a10 + a01 * a11 + a02 * a12 + a03 * a13
    g02 = a00 * a20 + a01 * a21 + a02 * a22 + a03 * a23
    g11 = a10 * a10 + a11 * a11 + a12 * a12 + a13 * a13
    g12 = a10 * a20 + a11 * a21 + a12 * a22 + a13 * a23
    g22 = a20 * a20 + a21 * a21 + a22 * a22 + a23 * a23
    c00 = g11 * g22 - g12 * g12
    c01 = g02 * g12 - g01 * g22
    c02 = g01 * g12 - g02 * g11
    c11 = g00 * g22 - g02 * g02
    c12 = g01 * g02 - g00 * g12
    c22 = g00 * g11 - g01 * g01
    det = g00 * c00 + g01 * c01 + g02 * c02
    y0 = (c00 * r0 + c01 * r1 + c02 * r2) / det
    y1 = (c01 * r0 + c11 * r1 + c12 * r2) / det
    y2 = (c02 * r0 + c12 * r1 + c22 * r2) / det
    ur[0] = a00 * y0 + a10 * y1 + a20 * y2
    ur[1] = a01 * y0 + a11 * y1 + a21 * y2
    ur[2] = a02 * y0 + a12 * y1 + a22 * y2
    ur[3] = a03 * y0 + a13 * y1 + a23 * y2


@njit(cache=True)
def _control(coef, box_lo, box_hi, offset, gains, q, qr, ur, u):
    """(28), (43): ``u = sat(u^r - K(gamma) e)`` with the multilinear schedule and sector switching.

    Returns True when at least one wheel saturated.
    """
    A11, A22, u_max = coef[0], coef[1], coef[8]
    theta, omega = q[4], q[5]
    s = math.sin(theta)
    c = math.cos(theta)
    cross = (A11 - A22) * s * c
    th0 = A11 * c * c + A22 * s * s
    th1 = cross - omega
    th2 = cross + omega
    t0 = min(max((th0 - box_lo[0]) / (box_hi[0] - box_lo[0]), 0.0), 1.0)
    t1 = min(max((th1 - box_lo[1]) / (box_hi[1] - box_lo[1]), 0.0), 1.0)
    t2 = min(max((th2 - box_lo[2]) / (box_hi[2] - box_lo[2]), 0.0), 1.0)
    n_regions = gains.shape[0]
    width = _TWO_PI / n_regions
    rel = (theta - offset) % _TWO_PI
    region = int(rel // width)
    if region >= n_regions:
        region = n_regions - 1
    saturated = False
    for j in range(4):
        acc = 0.0
        for v in range(8):
            # vertex v = (bit2 of th0, bit1 of th1, bit0 of th2), itertools.product order
            g0 = t0 if (v >> 2) & 1 else 1.0 - t0
            g1 = t1 if (v >> 1) & 1 else 1.0 - t1
            g2 = t2 if v & 1 else 1.0 - t2
            gam = g0 * g1 * g2
            ke = 0.0
            for i in range(6):
                ke += gains[region, v, j, i] * (qr[i] - q[i])
            acc += gam * ke
        value = ur[j] - acc
        if value > u_max:
            value = u_max
            saturated = True
        elif value < -u_max:
            value = -u_max
            saturated = True
        u[j] = value
    return saturated


@njit(cache=True)
def closed_loop(coef, plant_coef, box_lo, box_hi, offset, gains, dt, substeps, desired, q0, qr0,
                out_q, out_qr, out_u, out_ur, out_sat):
    """The whole sampled-data loop of Section 5, sample by sample.

    ``coef`` is the design model (feedforward, reference model, scheduling);
    ``plant_coef`` the robot actually driven (the same for the paper's run).

    ``desired[k] = (x_d', y_d', theta_d', x_d'', y_d'', theta_d'')`` at ``t_k + dt/2``
    (the mid-point of the hold interval, so the held feedforward is second-order
    accurate). Row ``k`` of the outputs holds the state at ``t_k`` and the input
    applied on ``[t_k, t_{k+1})``. Returns a status code.
    """
    n = out_q.shape[0]
    q = q0.copy()
    qr = qr0.copy()
    qs = np.empty(6)
    ur = np.empty(4)
    u = np.empty(4)
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    tmp = np.empty(6)
    acc = np.empty(3)
    h = dt / substeps
    for k in range(n):
        for i in range(6):
            if not math.isfinite(q[i]) or not math.isfinite(qr[i]):
                return STATUS_NONFINITE
        _feedforward(coef, q, desired[k], acc, ur)
        sat = _control(coef, box_lo, box_hi, offset, gains, q, qr, ur, u)
        for i in range(6):
            out_q[k, i] = q[i]
            out_qr[k, i] = qr[i]
            qs[i] = q[i]
        for j in range(4):
            out_u[k, j] = u[j]
            out_ur[k, j] = ur[j]
        out_sat[k] = sat
        if k == n - 1:
            break
        # Reference model on the held sample (PAPER-NOTES §7): one step of length dt.
        _rk4_step(coef, qr, qs, ur, dt, True, k1, k2, k3, k4, tmp, acc)
        for _ in range(substeps):
            _rk4_step(plant_coef, q, qs, u, h, False, k1, k2, k3, k4, tmp, acc)
    return STATUS_OK
