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

import itertools
import math
import threading
from collections import namedtuple
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from numba import njit

from ..robot.model import SIGN_DEADBAND

__all__ = [
    "KERNEL_OPTIONS",
    "STATUS_OK",
    "STATUS_NONFINITE",
    "closed_loop",
    "circle_sample",
    "CIRCLE_PATH",
    "BATCH_METRICS",
    "batch_metric_names",
    "fault_levels",
    "effective_voltages",
    "plant_step",
    "sign_deadband",
    "batch_run",
    "splitmix64",
    "add_noise",
    "NoiseStream",
    "rk4_held",
    "held_update",
    "robot_rk4",
    "rotate_heading",
    "control_law",
    "controller_step",
    "wrap_pi",
    "run_parallel",
    "ControlArrays",
    "RunArrays",
    "RunRecords",
    "run_start",
    "finite6",
    "measure",
    "delay_line",
    "tracking_errors",
    "voltage_power",
    "record_sample",
    "run_metrics",
    "TIMING_COLUMNS",
    "JITTER_STREAM",
    "hardware_voltages",
    "bridge_voltages",
    "timed_advance",
    "next_sample",
]

STATUS_OK = 0
STATUS_NONFINITE = 1

_TWO_PI = 2.0 * math.pi

#: Compiler options of every kernel. ``error_model="numpy"``: a division by zero gives
#: inf/nan instead of a Python exception, so numba drops the zero check (and the branch)
#: from every division; the loops already watch for non-finite states and return a status.
#: ``fastmath``: fused multiply-add (``contract``), reciprocals (``arcp``) and sign-of-zero
#: (``nsz``). Left out on purpose: ``nnan``/``ninf`` (they would let LLVM delete the
#: ``isfinite`` checks), ``afn`` (libm accuracy for sin and cos) and ``reassoc``: with it
#: the code compiled fresh and the code loaded from numba's cache round differently (measured:
#: 3e-13 apart), so a campaign's workers would disagree with each other. The results move
#: by a few ulps against a strict IEEE build; the tests hold the kernels to the NumPy path.
#: ``nogil``: :func:`run_parallel` runs the per-run loops of a batch on threads, side by side.
_COMPILE = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract", "arcp", "nsz"})
#: The compiler options above, for the kernels of the other modules (one set of flags for every loop).
KERNEL_OPTIONS = _COMPILE

# Inlining. numba's own inlining (``inline="always"``) copies the callee's IR into the caller
# before type inference: a function inlined at n places is typed and lowered n times, and the
# compiler's passes grow faster than linearly with the caller's size. The faulty plant step (its two RK4 copies) is
# therefore compiled once and called (:func:`plant_step`, from here and from the FTC kernel), which
# halves the cold compile. The hot path stays inlined: the controller, the reference step and the
# healthy robot's RK4 (calls there slow the paper's run down; BENCHMARKS.md, "Compile-time and
# speed history"). Everything else is compiled once and called: the noise draw, the measurement, the
# delay line, the records, the metrics, the fault levels and effective voltages (same numbers, bit for
# bit; a third less cold compile, and no slower).


@njit(**_COMPILE, inline="always")
def sign_deadband(v):
    """:func:`omnilpv.robot.model.coulomb_sign` of one number, without a branch.

    Branch-free on purpose: numba copies an inlined function's whole variable scope once per basic block, so the
    branches of this helper, inlined dozens of times per loop, cost most of the cold compile (BENCHMARKS.md,
    "Cold compile"). A NaN gives 0 here (the loop stops on it anyway).
    """
    return 1.0 * (v > SIGN_DEADBAND) - 1.0 * (v < -SIGN_DEADBAND)


@njit(**_COMPILE, inline="always")
def _velocity_matrix(coef, s, c, omega):
    """``[[m00, m01], [m10, m11]]``: how (vx, vy) drive their own accelerations in (2), (4).

    ``m00, m01, m10`` are the scheduling parameters ``th1, th2, th3`` of (13).
    """
    A11, A22 = coef[0], coef[1]
    cross = (A11 - A22) * s * c
    return A11 * c * c + A22 * s * s, cross - omega, cross + omega, A11 * s * s + A22 * c * c


@njit(**_COMPILE, inline="always")
def _acc(coef, s, c, omega, front, normal, sgn_w, vx, vy, w, u0, u1, u2, u3):
    """(2), (4), (6) / (8), (10), (12) with the schedule (s, c, omega, signs) given.

    Term-by-term sums, like the model's equations; with fused multiply-adds (``contract``)
    the wheel terms of a symmetric input such as (-12, -12, 12, 12) cancel only to
    rounding (about 1e-15), which the Coulomb sign's dead band absorbs.
    """
    A33, b, b3, K11, K22, K33 = coef[2], coef[3], coef[4], coef[5], coef[6], coef[7]
    m00, m01, m10, m11 = _velocity_matrix(coef, s, c, omega)
    # B21 = B14 = b, B12 = B23 = -b
    ax = m00 * vx + m01 * vy + K11 * c * front - K22 * s * normal - b * s * u0 - b * c * u1 + b * s * u2 + b * c * u3
    ay = m10 * vx + m11 * vy + K11 * s * front + K22 * c * normal + b * c * u0 - b * s * u1 - b * c * u2 + b * s * u3
    aw = A33 * w + b3 * u0 + b3 * u1 + b3 * u2 + b3 * u3 + K33 * sgn_w
    return ax, ay, aw


@njit(**_COMPILE, inline="always")
def _robot_acc(coef, s, c, vx, vy, w, u0, u1, u2, u3):
    """Robot accelerations (2), (4), (6): scheduled on its own state (``s, c`` of its heading)."""
    return _acc(
        coef,
        s,
        c,
        w,
        sign_deadband(vx * c + vy * s),
        sign_deadband(-vx * s + vy * c),
        sign_deadband(w),
        vx,
        vy,
        w,
        u0,
        u1,
        u2,
        u3,
    )


@njit(**_COMPILE, inline="always")
def rotate_heading(s, c, delta):
    """``sin, cos`` of ``theta + delta`` from those of ``theta`` (angle addition).

    For ``|delta| < 0.03`` the sine and cosine of ``delta`` come from their Taylor
    series to the ``delta^7`` and ``delta^8`` terms (the first term left out is below
    ``1e-19``, far under one ulp), else from libm.
    """
    if abs(delta) < 0.03:
        d2 = delta * delta
        sd = delta * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)))
        return s * cd + c * sd, c * cd - s * sd
    sd, cd = math.sin(delta), math.cos(delta)
    return s * cd + c * sd, c * cd - s * sd


@njit(**_COMPILE, inline="always")
def robot_rk4(coef, q, u, h, s, c, first_sc, faults=None, lev=None, ue=None):
    """One RK4 step of the robot (1)-(6), in place on ``q``, with the input ``u`` held.

    Each stage is scheduled on its own state. The stages' headings differ from the
    step's by ``h/2 w``, ``h/2 w2`` and ``h w3`` (small): their sines and cosines come
    from rotating the step's (:func:`rotate_heading`), exact to rounding and cheaper than libm.
    ``first_sc``: ``(s, c)`` are already those of ``q``'s heading (the sample's).
    With ``faults`` (4, 7) and the levels ``lev`` (:func:`fault_levels`), the faulty robot:
    each stage is driven by its own effective voltages (they follow the wheel speeds), into
    ``ue``; without, a compiled copy that holds no fault code.
    """
    u0, u1, u2, u3 = u[0], u[1], u[2], u[3]
    x, vx, y, vy, th, w = q[0], q[1], q[2], q[3], q[4], q[5]
    h2 = 0.5 * h
    if first_sc:
        s1, c1 = s, c
    else:
        s1, c1 = math.sin(th), math.cos(th)
    if faults is not None:
        u0, u1, u2, u3 = effective_voltages(faults, lev, s1, c1, vx, vy, w, u, ue)
    a1x, a1y, a1w = _robot_acc(coef, s1, c1, vx, vy, w, u0, u1, u2, u3)
    vx2, vy2, w2 = vx + h2 * a1x, vy + h2 * a1y, w + h2 * a1w
    s2, c2 = rotate_heading(s1, c1, h2 * w)
    if faults is not None:
        u0, u1, u2, u3 = effective_voltages(faults, lev, s2, c2, vx2, vy2, w2, u, ue)
    a2x, a2y, a2w = _robot_acc(coef, s2, c2, vx2, vy2, w2, u0, u1, u2, u3)
    vx3, vy3, w3 = vx + h2 * a2x, vy + h2 * a2y, w + h2 * a2w
    s3, c3 = rotate_heading(s1, c1, h2 * w2)
    if faults is not None:
        u0, u1, u2, u3 = effective_voltages(faults, lev, s3, c3, vx3, vy3, w3, u, ue)
    a3x, a3y, a3w = _robot_acc(coef, s3, c3, vx3, vy3, w3, u0, u1, u2, u3)
    vx4, vy4, w4 = vx + h * a3x, vy + h * a3y, w + h * a3w
    s4, c4 = rotate_heading(s1, c1, h * w3)
    if faults is not None:
        u0, u1, u2, u3 = effective_voltages(faults, lev, s4, c4, vx4, vy4, w4, u, ue)
    a4x, a4y, a4w = _robot_acc(coef, s4, c4, vx4, vy4, w4, u0, u1, u2, u3)
    h6 = h / 6.0
    q[0] = x + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)
    q[1] = vx + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
    q[2] = y + h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4)
    q[3] = vy + h6 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
    q[4] = th + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
    q[5] = w + h6 * (a1w + 2.0 * a2w + 2.0 * a3w + a4w)


@njit(**_COMPILE, inline="always")
def rk4_held(coef, q, u, h, s, c, omega, front, normal, sgn_w):
    """One RK4 step of the reference model (7)-(12) on the held schedule, in closed form.

    With the schedule held, the accelerations are affine in the velocities,
    ``v' = M v + f``, and the four RK4 stages collapse to
    ``v+ = v + h z + h^2/2 M z + h^3/6 M^2 z + h^4/24 M^3 z`` and
    ``p+ = p + h v + h^2/2 z + h^3/6 M z + h^4/24 M^2 z`` with ``z = M v + f``: the same
    numbers as the staged form up to rounding, with a much shorter dependency chain.
    """
    A33 = coef[2]
    vx, vy, w = q[1], q[3], q[5]
    m00, m01, m10, m11 = _velocity_matrix(coef, s, c, omega)
    zx, zy, zw = _acc(coef, s, c, omega, front, normal, sgn_w, vx, vy, w, u[0], u[1], u[2], u[3])
    z1x, z1y, z1w = m00 * zx + m01 * zy, m10 * zx + m11 * zy, A33 * zw  # M z
    z2x, z2y, z2w = m00 * z1x + m01 * z1y, m10 * z1x + m11 * z1y, A33 * z1w  # M^2 z
    z3x, z3y, z3w = m00 * z2x + m01 * z2y, m10 * z2x + m11 * z2y, A33 * z2w  # M^3 z
    held_update(q, h, zx, zy, zw, z1x, z1y, z1w, z2x, z2y, z2w, z3x, z3y, z3w)


@njit(**_COMPILE, inline="always")
def held_update(q, h, zx, zy, zw, z1x, z1y, z1w, z2x, z2y, z2w, z3x, z3y, z3w):
    """The closed-form RK4 step of ``p' = v, v' = M v + f`` from ``z = M v + f`` and ``M z``, ``M^2 z``, ``M^3 z``:
    ``v+ = v + h z + h^2/2 M z + h^3/6 M^2 z + h^4/24 M^3 z``, ``p+ = p + h v + h^2/2 z + h^3/6 M z
    + h^4/24 M^2 z``, in place on ``q`` (the reference model of the ring and of any base)."""
    vx, vy, w = q[1], q[3], q[5]
    h2, h3, h4 = h * h / 2.0, h * h * h / 6.0, h * h * h * h / 24.0
    q[0] += h * vx + h2 * zx + h3 * z1x + h4 * z2x
    q[1] = vx + h * zx + h2 * z1x + h3 * z2x + h4 * z3x
    q[2] += h * vy + h2 * zy + h3 * z1y + h4 * z2y
    q[3] = vy + h * zy + h2 * z1y + h3 * z2y + h4 * z3y
    q[4] += h * w + h2 * zw + h3 * z1w + h4 * z2w
    q[5] = w + h * zw + h2 * z1w + h3 * z2w + h4 * z3w


# Wheel faults (omnilpv.robot.wheel_faults): the faulty plant is the nominal one driven by the
# effective voltages u_eff_j = g u_j + s + (1 - m) kappa w_j on the nominal columns, with
# w_j = e_j . v + d omega the wheel's rolling speed. One row of ``faults`` per wheel:
# (onset, ramp, g, m, s, kappa, d) (KERNEL_FAULT_COLUMNS); onset = inf: a healthy wheel.


@njit(**_COMPILE)
def fault_levels(faults, t, lev):
    """Level (0 healthy .. 1 fully faulty) of each wheel's fault at ``t``, into ``lev``; True if any started."""
    started = False
    for j in range(faults.shape[0]):  # four on the paper's ring, the base's own number elsewhere
        onset, ramp = faults[j, 0], faults[j, 1]
        if t < onset:
            lev[j] = 0.0
        else:
            started = True
            lev[j] = min((t - onset) / ramp, 1.0) if ramp > 0.0 else 1.0
    return started


@njit(**_COMPILE)
def effective_voltages(faults, lev, s, c, vx, vy, w, u, ue):
    """``ue = g u + s + (1 - m) kappa w`` per wheel at heading ``(s, c)``, the healthy wheels' ``u`` as it is.

    Returns ``ue``'s four entries."""
    for j in range(4):
        level = lev[j]
        if level == 0.0:
            ue[j] = u[j]
            continue
        # drive direction e_j at angle theta + (j + 1) pi / 2 (the columns of B over b)
        if j == 0:
            ex, ey = -s, c
        elif j == 1:
            ex, ey = -c, -s
        elif j == 2:
            ex, ey = s, -c
        else:
            ex, ey = c, s
        speed = ex * vx + ey * vy + faults[j, 6] * w
        g = 1.0 + level * (faults[j, 2] - 1.0)
        m = 1.0 + level * (faults[j, 3] - 1.0)
        ue[j] = g * u[j] + level * faults[j, 4] + (1.0 - m) * faults[j, 5] * speed
    return ue[0], ue[1], ue[2], ue[3]


@njit(**_COMPILE)
def plant_step(coef, q, u, h, s, c, first_sc, faults, t, lev, ue):
    """One RK4 step of the robot, faulty from each fault's onset on (the level held at the sample time ``t``)."""
    if fault_levels(faults, t, lev):
        robot_rk4(coef, q, u, h, s, c, first_sc, faults, lev, ue)
    else:
        robot_rk4(coef, q, u, h, s, c, first_sc)


@njit(**_COMPILE, inline="always")
def _feedforward(coef, s, c, omega, front, normal, sgn_w, d, ur):
    """(23)-(26): ``u^r = A_ref^T (A_ref A_ref^T)^-1 beta`` with ``d = (dp, ddp)`` the desired rates.

    ``A_ref`` has full row rank; the 3x3 Gram matrix is inverted by cofactors.
    """
    b, b3 = coef[3], coef[4]
    # beta = ddp - accelerations(q, dp, u = 0)
    fx, fy, fw = _acc(coef, s, c, omega, front, normal, sgn_w, d[0], d[1], d[2], 0.0, 0.0, 0.0, 0.0)
    r0 = d[3] - fx
    r1 = d[4] - fy
    r2 = d[5] - fw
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


@njit(**_COMPILE, inline="always")
def control_law(coef, box_lo, box_hi, offset, gains, s, c, q, qr, ur, u):
    """(28), (43): ``u = sat(u^r - K(gamma) e)`` with the multilinear schedule and sector switching.

    Returns True when at least one wheel saturated.
    """
    u_max = coef[8]
    theta, omega = q[4], q[5]
    th1, th2, th3, _ = _velocity_matrix(coef, s, c, omega)
    t0 = min(max((th1 - box_lo[0]) / (box_hi[0] - box_lo[0]), 0.0), 1.0)
    t1 = min(max((th2 - box_lo[1]) / (box_hi[1] - box_lo[1]), 0.0), 1.0)
    t2 = min(max((th3 - box_lo[2]) / (box_hi[2] - box_lo[2]), 0.0), 1.0)
    n_regions = gains.shape[0]
    # the sector of theta: CirclePartition.region_of, with floor instead of Python's float %
    # and // (which numba builds from fmod and sign fix-ups); the two may differ within
    # rounding of a sector boundary, where either neighbour's gains are certified
    a = theta - offset
    a = a - _TWO_PI * math.floor(a / _TWO_PI)
    region = int(math.floor(a / (_TWO_PI / n_regions)))
    if region < 0 or region >= n_regions:  # a a hair below 0 or at 2 pi: the last sector, as region_of
        region = n_regions - 1
    # vertex v = (bit 2: th1, bit 1: th2, bit 0: th3), the itertools.product order
    s0, s1, s2 = 1.0 - t0, 1.0 - t1, 1.0 - t2
    g0, g1, g2, g3 = s0 * s1 * s2, s0 * s1 * t2, s0 * t1 * s2, s0 * t1 * t2
    g4, g5, g6, g7 = t0 * s1 * s2, t0 * s1 * t2, t0 * t1 * s2, t0 * t1 * t2
    G = gains[region]
    # the interpolated gain, entry by entry, times the error e = q_r - q (scalar indexing:
    # a view per vertex would cost a reference count each)
    for i in range(4):
        k_e = 0.0
        for j in range(6):
            k_ij = (
                g0 * G[0, i, j]
                + g1 * G[1, i, j]
                + g2 * G[2, i, j]
                + g3 * G[3, i, j]
                + g4 * G[4, i, j]
                + g5 * G[5, i, j]
                + g6 * G[6, i, j]
                + g7 * G[7, i, j]
            )
            k_e += k_ij * (qr[j] - q[j])
        u[i] = ur[i] - k_e
    saturated = False
    for j in range(4):
        if u[j] > u_max:
            u[j] = u_max
            saturated = True
        elif u[j] < -u_max:
            u[j] = -u_max
            saturated = True
    return saturated


@njit(**_COMPILE, inline="always")
def controller_step(coef, box_lo, box_hi, offset, gains, d, qm, qr, ur, u):
    """Feedforward and control law at the measured state ``qm``; returns the saturation flag and the schedule."""
    s = math.sin(qm[4])
    c = math.cos(qm[4])
    omega = qm[5]
    front = sign_deadband(qm[1] * c + qm[3] * s)
    normal = sign_deadband(-qm[1] * s + qm[3] * c)
    sgn_w = sign_deadband(omega)
    _feedforward(coef, s, c, omega, front, normal, sgn_w, d, ur)
    sat = control_law(coef, box_lo, box_hi, offset, gains, s, c, qm, qr, ur, u)
    return sat, s, c, omega, front, normal, sgn_w


#: Entries of the ``path`` of a circle sampled inside the loop (:func:`circle_sample`): its radius, angular rate,
#: the heading's rate, half the sample time and the three products of (14)-(21) as NumPy's ``Circle.planar``
#: forms them, so that the loop's samples are its numbers.
CIRCLE_PATH = ("rho", "w", "heading_rate", "half_dt", "-rho w", "rho w", "-rho w^2")


@njit(**_COMPILE, inline="always")
def circle_sample(path, t, pos, d):
    """The circle (14)-(21) at the sample ``t``: ``x_d, y_d`` into ``pos[0:2]``, and the desired rates at the
    hold's mid-point ``t + dt/2`` into ``d`` (returned), each a product of a sine or cosine and a constant.

    Only products (and the one sum ``t + dt/2``, of a loaded time and a given half step), each as NumPy forms
    it: the numbers are those of :meth:`omnilpv.robot.trajectory.Circle.evaluate` wherever NumPy's sine is libm's.
    The rates then meet the feedforward's subtractions; a compiler that fused one of those products into them
    (``contract`` allows it; LLVM does not do it here) would move the run by an ulp, and
    ``tests/test_simulate.py`` holds the run to the loop on NumPy's samples bit for bit.
    """
    w = path[1]
    wt = w * t
    pos[0] = path[0] * math.cos(wt)
    pos[1] = path[0] * math.sin(wt)
    wm = w * (t + path[3])
    sm, cm = math.sin(wm), math.cos(wm)
    d[0] = path[4] * sm
    d[1] = path[5] * cm
    d[2] = path[2]
    d[3] = path[6] * cm
    d[4] = path[6] * sm
    d[5] = 0.0
    return d


def _loop_kernel(faulty: bool):
    """The compiled loop of :func:`closed_loop`, one copy per value of ``faulty`` (a constant of each copy).

    ``faulty`` is a closure constant, so numba prunes the branch it decides before it inlines anything: the healthy
    copy holds no fault code at all (a runtime test per step, or even an untaken call of :func:`plant_step`,
    costs a large share of the kernel: BENCHMARKS.md, speed history), and the faulty copy no inlined healthy RK4.
    """

    def loop(
        coef,
        plant_coef,
        box_lo,
        box_hi,
        offset,
        gains,
        dt,
        substeps,
        desired,
        q0,
        qr0,
        out_q,
        out_qr,
        out_u,
        out_ur,
        out_sat,
        path,
        grid,
        out_pos,
        faults,
    ):
        n = out_q.shape[0]
        sampled = path.size > 0  # the circle sampled here (circle_path), else the rows of desired
        d_k = np.empty(6)
        q = q0.copy()
        qr = qr0.copy()
        ur = np.empty(4)
        u = np.empty(4)
        lev = np.zeros(4)
        ue = np.empty(4)
        h = dt / substeps
        for k in range(n):
            for i in range(6):
                if not math.isfinite(q[i]) or not math.isfinite(qr[i]):
                    return STATUS_NONFINITE
                out_q[k, i] = q[i]
                out_qr[k, i] = qr[i]
            if sampled:
                d = circle_sample(path, grid[k], out_pos[k], d_k)
            else:
                d = desired[k]
            sat, s, c, omega, front, normal, sgn_w = controller_step(
                coef, box_lo, box_hi, offset, gains, d, q, qr, ur, u
            )
            if k < n - 1:
                # Reference model on the held sample (the Coulomb terms then cancel exactly): one step of length dt.
                rk4_held(coef, qr, ur, dt, s, c, omega, front, normal, sgn_w)
                for sub in range(substeps):
                    if faulty:
                        plant_step(plant_coef, q, u, h, s, c, sub == 0, faults, k * dt, lev, ue)
                    else:
                        robot_rk4(plant_coef, q, u, h, s, c, sub == 0)
            for j in range(4):
                out_u[k, j] = u[j]
                out_ur[k, j] = ur[j]
            out_sat[k] = sat
        return STATUS_OK

    loop.__name__ = loop.__qualname__ = "closed_loop_faulty" if faulty else "closed_loop_healthy"
    return njit(**_COMPILE)(loop)


_CLOSED_LOOP = {False: _loop_kernel(False), True: _loop_kernel(True)}


def closed_loop(*args):
    """The whole sampled-data loop of Section 5, sample by sample; returns a status code.

    Arguments: ``coef, plant_coef, box_lo, box_hi, offset, gains, dt, substeps, desired, q0, qr0, out_q, out_qr,
    out_u, out_ur, out_sat, path, grid, out_pos, faults``.

    ``coef`` is the design model (feedforward, reference model, scheduling);
    ``plant_coef`` the robot actually driven (the same for the paper's run).
    ``desired[k] = (x_d', y_d', theta_d', x_d'', y_d'', theta_d'')`` at ``t_k + dt/2``
    (the mid-point of the hold interval, so the held feedforward is second-order
    accurate). Row ``k`` of the outputs holds the state at ``t_k`` and the input
    applied on ``[t_k, t_{k+1})``. With a ``path`` (:data:`CIRCLE_PATH`), the loop samples the circle itself at
    the times ``grid`` instead (``desired`` is not read), and writes ``x_d, y_d`` into the first two columns of
    ``out_pos``; an empty ``path`` reads ``desired``. ``faults`` (4, 7): the wheels' faults
    (:func:`omnilpv.robot.wheel_faults.kernel_faults`; ``onset = inf`` for none): a run with none runs the copy
    of the loop that holds no fault code.
    """
    faults = args[-1]
    return _CLOSED_LOOP[bool(np.any(faults[:, 0] < math.inf))](*args)


def batch_metric_names(n_wheels: int) -> tuple[str, ...]:
    """Columns of the per-run metrics of a batch kernel for a base of ``n_wheels`` wheels (one peak each)."""
    return (
        "final_position_error_m",
        "final_heading_error_rad",
        "max_reference_deviation_m",
        "rms_position_error_m",
        "max_position_error_m",
        "time_in_saturation_s",
        "last_saturation_time_s",
        "control_effort_V2s",
        "settling_time_s",
        "rms_heading_error_rad",
        *(f"peak_voltage_{j}_V" for j in range(n_wheels)),
        "status",
    )


#: Columns of the per-run metrics written by :func:`batch_run`.
BATCH_METRICS = batch_metric_names(4)


@njit(**_COMPILE)
def wrap_pi(a):
    return a - _TWO_PI * math.floor((a + math.pi) / _TWO_PI)


@njit(**_COMPILE)
def splitmix64(state):
    """splitmix64: the next state and a uniform number in [0, 1) (per-run, thread-independent streams)."""
    state = (state + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = state
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = z ^ (z >> np.uint64(31))
    return state, float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(**_COMPILE)
def add_noise(state, std, qm):
    """Add Gaussian measurement noise of standard deviations ``std`` (6,) to ``qm`` in place; the next state.

    Box-Muller: each pair of states ``(x, vx)``, ``(y, vy)``, ``(theta, omega)`` takes two normals
    from two uniforms of the splitmix64 stream (:func:`splitmix64`) started at the run's seed. Every
    plant's loop draws from here (:class:`NoiseStream` for the Python loops), so one seed gives one
    noise sequence everywhere.
    """
    for i in range(0, 6, 2):
        state, u1 = splitmix64(state)
        state, u2 = splitmix64(state)
        rad = math.sqrt(-2.0 * math.log(1.0 - u1))
        qm[i] += std[i] * rad * math.cos(2.0 * math.pi * u2)
        qm[i + 1] += std[i + 1] * rad * math.sin(2.0 * math.pi * u2)
    return state


class NoiseStream:
    """The measurement noise of one run for the Python loops: the kernels' stream (:func:`add_noise`).

    Parameters
    ----------
    seed
        The run's seed (an integer in ``[0, 2**64)``).
    std
        Six standard deviations ``(x, vx, y, vy, theta, omega)``; all zero: no draw at all, as in the kernels.
    """

    def __init__(self, seed: int, std: np.ndarray) -> None:
        self.state = np.uint64(seed)
        self.std = np.array(std, dtype=np.float64, order="C")
        self.active = bool(np.any(self.std > 0.0))

    def measure(self, q: np.ndarray) -> np.ndarray:
        """``q`` plus the next noise sample (a new array; ``q`` itself when there is no noise)."""
        if not self.active:
            return q
        qm = np.array(q, dtype=np.float64, order="C")
        self.state = np.uint64(add_noise(self.state, self.std, qm))
        return qm


#: The design's control law as the batch loops read it (one packed argument): the coefficients,
#: the scheduling box, the partition's offset and the vertex gains of every region.
ControlArrays = namedtuple("ControlArrays", ["coef", "box_lo", "box_hi", "offset", "gains"])

#: The runs' inputs (one packed argument): per run ``r`` its plant ``plant_coefs[r]``, initial states
#: ``q0s[r]``, ``qr0s[r]``, noise ``noise_std[r]`` from the stream of ``seeds[r]``, input delay
#: ``delays[r]`` [samples], wheel faults ``faults[r]`` (4, 7) and the controller hardware's timing
#: ``timing[r]`` (:data:`TIMING_COLUMNS`); shared: ``dt``, ``substeps``, the
#: desired rates ``desired`` at the hold mid-points, the desired poses ``desired_pos`` at the samples
#: and ``record_every`` (every that many samples is recorded while the records have room).
RunArrays = namedtuple(
    "RunArrays",
    [
        "plant_coefs",
        "dt",
        "substeps",
        "desired",
        "desired_pos",
        "q0s",
        "qr0s",
        "noise_std",
        "seeds",
        "delays",
        "faults",
        "record_every",
        "timing",
    ],
)

#: What a batch loop writes, row ``r`` per run: its ``metrics`` and the recorded states ``q``, ``qr``,
#: the applied voltages ``u``, the feedforward ``ur`` and the saturation flags ``sat``.
RunRecords = namedtuple("RunRecords", ["metrics", "q", "qr", "u", "ur", "sat"])


# The per-run loop's pieces, shared by batch_run and the fault-tolerant loop (omnilpv.fault.ftc):
# compiled once and called (a call costs nothing measurable once per sample; inlined, they were typed
# and lowered again in every loop).


@njit(**_COMPILE)
def run_start(r, runs):
    """Run ``r``'s working state: ``q, qr``, the measurement ``qm``, its delay line and applied
    voltages (zero until the first command arrives), whether it is noisy, its noise stream's state."""
    q = runs.q0s[r].copy()
    qr = runs.qr0s[r].copy()
    qm = q.copy()
    delay = runs.delays[r]
    history = np.zeros((delay + 1, 4))
    ua = np.zeros(4)
    noisy = False
    for i in range(6):
        if runs.noise_std[r, i] > 0.0:
            noisy = True
    return q, qr, qm, delay, history, ua, noisy, np.uint64(runs.seeds[r])


@njit(**_COMPILE)
def finite6(a):
    """All six entries of ``a`` finite."""
    for i in range(6):
        if not math.isfinite(a[i]):
            return False
    return True


@njit(**_COMPILE)
def measure(q, qm, noisy, state, std):
    """``qm = q`` plus, when ``noisy``, the next measurement noise (:func:`add_noise`); the stream's next state."""
    for i in range(6):
        qm[i] = q[i]
    if noisy:
        state = add_noise(state, std, qm)
    return state


@njit(**_COMPILE)
def delay_line(history, k, delay, u, ua):
    """Sample ``k``'s command ``u`` into the line; ``ua`` becomes the command of ``delay`` samples ago
    (left as it is, zero, before the first arrives)."""
    slot = k % (delay + 1)
    for j in range(u.shape[0]):  # four on the paper's ring, the base's own number elsewhere
        history[slot, j] = u[j]
    if k >= delay:
        src = (k - delay) % (delay + 1)
        for j in range(u.shape[0]):
            ua[j] = history[src, j]


#: Columns of a run's timing row (:class:`omnilpv.sim.timing.Timing`): sample jitter and computation delay
#: (fractions of the period), PWM levels per polarity (0: none), the battery's open-circuit voltage [V] and
#: internal resistance [Ohm], the plant's back-EMF constant [V s/m], wheel distance [m] and armature
#: resistance [Ohm], and whether any of it departs from the ideal hardware (1.0) or not (0.0).
TIMING_COLUMNS = (
    "jitter",
    "compute_delay",
    "pwm_levels",
    "battery_voltage",
    "battery_resistance",
    "emf_constant",
    "wheel_distance",
    "armature_resistance",
    "active",
)
#: XOR-ed into a run's seed for its sample-jitter stream, so the jitter never shifts the noise stream.
JITTER_STREAM = 0xD1B54A32D192ED03


@njit(**_COMPILE)
def hardware_voltages(tm, q, u, out):
    """What the H-bridges apply for the commands ``u`` at the state ``q``; the bus voltage.

    The bus sags under the wheels' current: ``V = V_oc - R_b I`` with the battery current
    ``I = sum_j (u_j / V) i_j`` and the armature currents ``i_j = (u_j - kappa w_j) / R``; a wheel whose
    command exceeds the bus gets ``+-V``. That is a quadratic in ``V`` for each set of saturated wheels
    (docs/theory/timing.md); the set is iterated to its fixed point. The applied voltages are then
    rounded to the PWM's ``levels`` steps of ``V`` per polarity.
    """
    v_oc, rb = tm[3], tm[4]
    v = v_oc
    if rb > 0.0:
        kappa, d, res = tm[5], tm[6], tm[7]
        s, c = math.sin(q[4]), math.cos(q[4])
        vx, vy, wd = q[1], q[3], d * q[5]
        # the wheels' back-EMF: kappa times the rolling speed e_j . v + d omega, e_j at theta + (j + 1) pi / 2
        e0 = kappa * (-s * vx + c * vy + wd)
        e1 = kappa * (-c * vx - s * vy + wd)
        e2 = kappa * (s * vx - c * vy + wd)
        e3 = kappa * (c * vx + s * vy + wd)
        for _ in range(6):
            n_sat = 0
            sum_se = 0.0
            p_free = 0.0
            for j in range(4):
                ej = e0 if j == 0 else (e1 if j == 1 else (e2 if j == 2 else e3))
                if abs(u[j]) >= v:
                    n_sat += 1
                    sum_se += ej if u[j] > 0.0 else -ej
                else:
                    p_free += u[j] * (u[j] - ej) / res
            a = 1.0 + rb * n_sat / res
            b = v_oc + rb * sum_se / res
            disc = b * b - 4.0 * a * rb * p_free
            v_new = 0.5 * (b + math.sqrt(max(disc, 0.0))) / a
            v_new = max(v_new, 0.0)
            if v_new == v:
                break
            v = v_new
    bridge_voltages(v, tm[2], u, out)
    return v


@njit(**_COMPILE)
def bridge_voltages(v, levels, u, out):
    """The commands ``u`` as the bridges apply them on a bus of ``v``: clipped to it and rounded to the PWM's
    ``levels`` steps of ``v`` per polarity (0: exact), into ``out``."""
    for j in range(u.shape[0]):
        x = min(max(u[j], -v), v)
        if levels > 0.0:
            step = v / levels
            x = math.copysign(math.floor(abs(x) / step + 0.5) * step, x) if step > 0.0 else 0.0
        out[j] = x


@njit(**_COMPILE, inline="always")
def next_sample(tm, dt, eps, jitter_state):
    """The hold from this sample (offset ``eps`` from ``k dt``) to the next, jittered by the timing row ``tm`` from
    the run's jitter stream: the stream's next state, the hold's length and the next sample's offset."""
    h_hold = dt
    if tm[0] > 0.0:
        jitter_state, uniform = splitmix64(jitter_state)
        eps_next = tm[0] * dt * (2.0 * uniform - 1.0)
        h_hold = dt + eps_next - eps
        eps = eps_next
    return jitter_state, h_hold, eps


@njit(**_COMPILE)
def timed_advance(pc, q, prev, ua, h_hold, compute, substeps, s, c, first_sc, fr, t, lev, ue):
    """The robot over one hold of length ``h_hold`` whose new voltages ``ua`` arrive after the computation
    time ``compute`` (the previous ``prev`` until then), ``substeps`` RK4 steps for each part."""
    h1 = min(compute, h_hold)
    h2 = h_hold - h1
    if h1 > 0.0:
        for sub in range(substeps):
            plant_step(pc, q, prev, h1 / substeps, s, c, first_sc and sub == 0, fr, t, lev, ue)
        first_sc = False
    if h2 > 0.0:
        for sub in range(substeps):
            plant_step(pc, q, ua, h2 / substeps, s, c, first_sc and sub == 0, fr, t, lev, ue)


@njit(**_COMPILE)
def tracking_errors(desired_pos, k, q):
    """Position and (wrapped, absolute) heading errors of ``q`` against the desired pose of sample ``k``."""
    e_pos = math.hypot(desired_pos[k, 0] - q[0], desired_pos[k, 1] - q[2])
    e_head = abs(wrap_pi(desired_pos[k, 2] - q[4]))
    return e_pos, e_head


@njit(**_COMPILE)
def voltage_power(ua):
    """``sum_j ua_j^2``, the integrand of the control effort."""
    return ua[0] * ua[0] + ua[1] * ua[1] + ua[2] * ua[2] + ua[3] * ua[3]


@njit(**_COMPILE)
def record_sample(out, r, k, every, q, qr, ua, ur, sat):
    """Sample ``k`` of run ``r`` into the records when it is an ``every``-th one and they have room."""
    if k % every == 0 and k // every < out.q.shape[1]:
        m = k // every
        for i in range(6):
            out.q[r, m, i] = q[i]
            out.qr[r, m, i] = qr[i]
        for j in range(ua.shape[0]):
            out.u[r, m, j] = ua[j]
            out.ur[r, m, j] = ur[j]
        out.sat[r, m] = sat


@njit(**_COMPILE)
def run_metrics(
    m, n, dt, e_pos, e_head, max_ref, sum_pos2, max_pos, sat_time, last_sat, effort, last_outside, sum_head2
):
    """The first ten of :data:`BATCH_METRICS` into ``m`` from a run's sums over its ``n`` samples of ``dt``."""
    total = dt * (n - 1)
    m[0] = e_pos
    m[1] = e_head
    m[2] = max_ref
    m[3] = math.sqrt(sum_pos2 / total) if total > 0 else 0.0
    m[4] = max_pos
    m[5] = sat_time
    m[6] = last_sat
    m[7] = effort
    if last_outside < 0:
        m[8] = 0.0
    elif last_outside == n - 1:
        m[8] = np.nan
    else:
        m[8] = (last_outside + 1) * dt
    m[9] = math.sqrt(sum_head2 / total) if total > 0 else 0.0


@njit(**_COMPILE)
def batch_run(r, ctl, runs, out):
    """Run ``r`` of a batch (:func:`run_parallel`): its states, metrics and records in row ``r`` of ``out``.

    ``ctl`` (:data:`ControlArrays`), ``runs`` (:data:`RunArrays`), ``out`` (:data:`RunRecords`). The
    controller sees the measured state (the run's own noise stream: the same numbers on any thread);
    the plant, after the input delay, and the metrics use the true one. Metrics follow
    :func:`omnilpv.sim.metrics.tracking_metrics`, in the order of :data:`BATCH_METRICS`.
    """
    n = runs.desired.shape[0]
    dt = runs.dt
    substeps = runs.substeps
    desired_pos = runs.desired_pos
    q, qr, qm, delay, history, ua, noisy, rng_state = run_start(r, runs)
    std = runs.noise_std[r]
    ur = np.empty(4)
    u = np.empty(4)
    pc = runs.plant_coefs[r]
    fr = runs.faults[r]
    faulty = False  # a healthy run steps the inlined RK4, a faulty one calls plant_step
    for j in range(4):
        if fr[j, 0] < math.inf:
            faulty = True
    lev = np.zeros(4)
    ue = np.empty(4)
    tm = runs.timing[r]
    timed = tm[8] != 0.0  # the ideal hardware takes none of the branches below
    ucmd = np.zeros(4)
    prev = np.zeros(4)
    jitter_state = np.uint64(runs.seeds[r]) ^ np.uint64(JITTER_STREAM)
    eps = 0.0  # this sample's offset from k dt [s]
    e_first = math.hypot(desired_pos[0, 0] - q[0], desired_pos[0, 1] - q[2])
    threshold = 0.02 * max(e_first, 1e-12)
    last_outside = -1
    max_ref = 0.0
    max_pos = 0.0
    sum_pos2 = 0.0
    sum_head2 = 0.0
    sat_time = 0.0
    last_sat = np.nan
    effort = 0.0
    peak0 = peak1 = peak2 = peak3 = 0.0
    status = STATUS_OK
    e_pos = 0.0
    e_head = 0.0
    h = dt / substeps
    for k in range(n):
        if not (finite6(q) and finite6(qr)):
            status = STATUS_NONFINITE
            break
        e_pos, e_head = tracking_errors(desired_pos, k, q)
        ref_dev = math.hypot(qr[0] - desired_pos[k, 0], qr[2] - desired_pos[k, 1])
        if ref_dev > max_ref:
            max_ref = ref_dev
        if e_pos > max_pos:
            max_pos = e_pos
        if e_pos > threshold:
            last_outside = k
        rng_state = measure(q, qm, noisy, rng_state, std)
        # u, u^r at t_k from the measurement, before the hold interval advances q and q_r
        sat, s, c, omega, front, normal, sgn_w = controller_step(
            ctl.coef, ctl.box_lo, ctl.box_hi, ctl.offset, ctl.gains, runs.desired[k], qm, qr, ur, u
        )
        delay_line(history, k, delay, u, ua)
        if timed:  # ua becomes what the bridges apply; prev, what they applied over the last hold
            for j in range(4):
                prev[j] = ucmd[j]
                ucmd[j] = ua[j]
            hardware_voltages(tm, q, ucmd, ua)
            for j in range(4):
                ucmd[j] = ua[j]
        record_sample(out, r, k, runs.record_every, q, qr, ua, ur, sat)
        peak0 = max(peak0, abs(ua[0]))
        peak1 = max(peak1, abs(ua[1]))
        peak2 = max(peak2, abs(ua[2]))
        peak3 = max(peak3, abs(ua[3]))
        if sat:
            last_sat = k * dt
        if k < n - 1:
            sum_pos2 += dt * e_pos * e_pos
            sum_head2 += dt * e_head * e_head
            effort += dt * voltage_power(ua)
            if sat:
                sat_time += dt
            # reference model on the held (measured) sample, robot on the applied voltages
            rk4_held(ctl.coef, qr, ur, dt, s, c, omega, front, normal, sgn_w)
            if timed:
                t_k = k * dt + eps  # the sample's true time; the controller's clock says k dt
                jitter_state, h_hold, eps = next_sample(tm, dt, eps, jitter_state)
                timed_advance(pc, q, prev, ua, h_hold, tm[1] * dt, substeps, s, c, not noisy, fr, t_k, lev, ue)
                continue
            for sub in range(substeps):
                if faulty:
                    plant_step(pc, q, ua, h, s, c, sub == 0 and not noisy, fr, k * dt, lev, ue)
                else:
                    robot_rk4(pc, q, ua, h, s, c, sub == 0 and not noisy)
    m = out.metrics[r]
    run_metrics(
        m, n, dt, e_pos, e_head, max_ref, sum_pos2, max_pos, sat_time, last_sat, effort, last_outside, sum_head2
    )
    m[10] = peak0
    m[11] = peak1
    m[12] = peak2
    m[13] = peak3
    m[14] = status


def run_parallel(per_run, *args) -> None:
    """``per_run(r, *args)`` for every run ``r`` of ``args[1]`` (a :data:`RunArrays`), on numba's thread count.

    The per-run loops release the GIL (``nogil``), so Python threads run them side by side, each taking the next
    run when it is done with one. Every run draws its own noise stream, so its numbers do not depend on the thread
    that ran it. A ``parallel=True`` kernel around the loop would cost a cold compile of its own (numba's parfor
    passes, and LLVM optimising the whole linked loop again: BENCHMARKS.md, "Cold compile"); the runs are long
    and independent, so threads run them as fast.
    """
    options = getattr(per_run, "targetoptions", None)  # None: NUMBA_DISABLE_JIT, a plain Python function
    if options is not None and not options.get("nogil"):
        raise TypeError(f"run_parallel: {per_run.__name__} must be compiled with nogil=True, or its runs take turns")
    n = int(args[1].q0s.shape[0])
    threads = min(numba.get_num_threads(), n)
    if threads <= 1:
        for r in range(n):
            per_run(r, *args)
        return
    runs = itertools.count()  # next() under the GIL: each run is taken by one thread
    stop = threading.Event()

    def work() -> None:
        while not stop.is_set():
            r = next(runs)
            if r >= n:
                return
            try:
                per_run(r, *args)
            except BaseException:
                stop.set()
                raise

    with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="omnilpv-run") as pool:
        futures = [pool.submit(work) for _ in range(threads)]
        try:
            for f in futures:
                f.result()
        finally:
            stop.set()
