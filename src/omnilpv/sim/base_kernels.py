"""Compiled (numba) closed loop of any base: N wheels anywhere, the rigid or the paper's structure.

The plant is :func:`omnilpv.robot.dynamics` of each run's robot, from its rim-speed matrix ``G`` and per-wheel
``k_u, k_e`` (:data:`BASE_PLANT_COLUMNS`); the controller is :class:`omnilpv.control.Controller` for a base of its
own: the least-norm feedforward ``u^r = Bb^+ T(theta)^T beta`` (``A_ref = T Bb`` with ``T`` a rotation, so its
pseudo-inverse is ``Bb^+ T^T``), the multilinear schedule over the design's box axes and the sector's gains,
``u = sat(u^r - K e)``, and the base's reference model (7)-(12) on the held sample, one RK4 step in closed form.
One per-run loop serves :func:`omnilpv.simulate` (one run, every sample recorded) and
:func:`omnilpv.simulate_batch` (in parallel, the metrics on the fly), with measurement noise, an input delay, wheel
faults and the controller's timing as in the ring's kernels (:mod:`omnilpv.sim.kernels`, whose noise and jitter
streams, checks, metrics and PWM rounding it shares). The tests hold it to the NumPy loop.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .kernels import (
    JITTER_STREAM,
    KERNEL_OPTIONS,
    STATUS_NONFINITE,
    STATUS_OK,
    bridge_voltages,
    delay_line,
    fault_levels,
    finite6,
    held_update,
    measure,
    next_sample,
    record_sample,
    rotate_heading,
    run_metrics,
    sign_deadband,
    tracking_errors,
)

__all__ = [
    "BASE_MODEL_COLUMNS",
    "BASE_PLANT_COLUMNS",
    "BaseControl",
    "base_acc",
    "base_rk4",
    "base_run_start",
    "base_controller",
    "base_feedback",
    "base_gain",
    "base_hardware_voltages",
    "base_hold",
    "base_run",
    "reference_step",
    "velocity_block",
]

#: The scalar head of a plant row; then the back-EMF matrix ``D = G diag(k_e) G^T`` (3 x 3), the wrench per
#: volt ``G diag(k_u)`` (3 x N) and the rim-speed matrix ``G`` (3 x N), all row-major, and each wheel's back-EMF
#: constant ``kappa_j = Kt l / r`` (N) and armature resistance ``R_j`` (N).
BASE_PLANT_COLUMNS = ("M", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw", "paper")
#: The design model's row: the body-frame ``P`` (3 x 3, row-major), ``K`` (3), ``u_max`` and the structure flag.
BASE_MODEL_COLUMNS = tuple(f"P{i}{j}" for i in range(3) for j in range(3)) + ("K0", "K1", "K2", "u_max", "paper")

#: The design's control law for the base kernels: ``model`` (:data:`BASE_MODEL_COLUMNS`), ``Bb`` (3, N),
#: ``Bpinv`` (N, 3) its pseudo-inverse, ``axes`` (k,) the scheduling variables of the box, ``box_lo``, ``box_hi``
#: (k,), the partition's ``offset`` and the vertex gains ``gains`` (regions, 2^k * N * 6: each region's (2^k, N, 6)
#: gains in one row).
BaseControl = namedtuple("BaseControl", ["model", "Bb", "Bpinv", "axes", "box_lo", "box_hi", "offset", "gains"])

_TWO_PI = 2.0 * math.pi
# The small helpers (`sign_deadband`, `base_acc`, `velocity_block`, `_apply`, `reference_step`) are inlined by
# numba; the larger ones are compiled once and called. Left to LLVM's inliner, the small ones made the loop round
# differently compiled fresh than loaded from numba's cache (one ulp; tests/test_kernel_cache.py), and a call of the
# reference step cost a sixth of the controller's sample. Inlining the controller or everything was slower or cost
# minutes of compile (BENCHMARKS.md, "Compile-time and speed history").
_HEAD = len(BASE_PLANT_COLUMNS) + 9  # where the wrench per volt starts


@njit(**KERNEL_OPTIONS, inline="always")
def base_acc(pr, s, c, vx, vy, w, f0, f1, f2):
    """World-frame ``(vx', vy', omega')`` of the plant row ``pr`` at heading ``(s, c)`` under the motors' held body
    wrench ``(f0, f1, f2) = G (k_u u)``: :func:`omnilpv.robot.dynamics` with its back-EMF ``G diag(k_e) G^T nu``
    as the 3 x 3 product ``D nu``."""
    front = c * vx + s * vy
    normal = -s * vx + c * vy
    fx = f0 - (pr[9] * front + pr[10] * normal + pr[11] * w) - pr[2] * front - pr[5] * sign_deadband(front)
    fy = f1 - (pr[12] * front + pr[13] * normal + pr[14] * w) - pr[3] * normal - pr[6] * sign_deadband(normal)
    tq = f2 - (pr[15] * front + pr[16] * normal + pr[17] * w) - pr[4] * w - pr[7] * sign_deadband(w)
    ax = (c * fx - s * fy) / pr[0]
    ay = (s * fx + c * fy) / pr[0]
    if pr[8] != 0.0:  # the paper's (2), (4): the omega x v term
        ax = ax - w * vy
        ay = ay + w * vx
    return ax, ay, tq / pr[1]


@njit(**KERNEL_OPTIONS)
def base_rk4(pr, n, q, u, h, s, c, first_sc, fr=None, lev=None):
    """One RK4 step of the plant, in place on ``q``, with the voltages ``u`` held; each stage on its own state, the
    stages' headings rotated from the step's (:func:`~omnilpv.sim.kernels.rotate_heading`). ``first_sc``: ``(s, c)``
    are already those of ``q``'s heading. With the wheels' fault rows ``fr`` and levels ``lev``, the faulty plant:
    each stage driven by its own effective voltages (they follow the rim speeds); without, a compiled copy that holds
    no fault code."""
    f0 = f1 = f2 = 0.0
    if fr is None:
        for j in range(n):  # the motors' body wrench G (k_u u), held over the step
            f0 += pr[_HEAD + j] * u[j]
            f1 += pr[_HEAD + n + j] * u[j]
            f2 += pr[_HEAD + 2 * n + j] * u[j]
    x, vx, y, vy, th, w = q[0], q[1], q[2], q[3], q[4], q[5]
    h2 = 0.5 * h
    if first_sc:
        s1, c1 = s, c
    else:
        s1, c1 = math.sin(th), math.cos(th)
    if fr is not None:
        f0, f1, f2 = _faulty_wrench(pr, n, s1, c1, vx, vy, w, u, fr, lev)
    a1x, a1y, a1w = base_acc(pr, s1, c1, vx, vy, w, f0, f1, f2)
    vx2, vy2, w2 = vx + h2 * a1x, vy + h2 * a1y, w + h2 * a1w
    s2, c2 = rotate_heading(s1, c1, h2 * w)
    if fr is not None:
        f0, f1, f2 = _faulty_wrench(pr, n, s2, c2, vx2, vy2, w2, u, fr, lev)
    a2x, a2y, a2w = base_acc(pr, s2, c2, vx2, vy2, w2, f0, f1, f2)
    vx3, vy3, w3 = vx + h2 * a2x, vy + h2 * a2y, w + h2 * a2w
    s3, c3 = rotate_heading(s1, c1, h2 * w2)
    if fr is not None:
        f0, f1, f2 = _faulty_wrench(pr, n, s3, c3, vx3, vy3, w3, u, fr, lev)
    a3x, a3y, a3w = base_acc(pr, s3, c3, vx3, vy3, w3, f0, f1, f2)
    vx4, vy4, w4 = vx + h * a3x, vy + h * a3y, w + h * a3w
    s4, c4 = rotate_heading(s1, c1, h * w3)
    if fr is not None:
        f0, f1, f2 = _faulty_wrench(pr, n, s4, c4, vx4, vy4, w4, u, fr, lev)
    a4x, a4y, a4w = base_acc(pr, s4, c4, vx4, vy4, w4, f0, f1, f2)
    h6 = h / 6.0
    q[0] = x + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)
    q[1] = vx + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)
    q[2] = y + h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4)
    q[3] = vy + h6 * (a1y + 2.0 * a2y + 2.0 * a3y + a4y)
    q[4] = th + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4)
    q[5] = w + h6 * (a1w + 2.0 * a2w + 2.0 * a3w + a4w)


@njit(**KERNEL_OPTIONS)
def _faulty_wrench(pr, n, s, c, vx, vy, w, u, fr, lev):
    """The motors' body wrench ``G diag(k_u) u_e`` under the effective voltages of the faulty wheels,
    ``u_e = g u + s + (1 - m) kappa w_j`` (``w_j`` the rim speed ``G^T nu``; :mod:`omnilpv.robot.wheel_faults`)."""
    front = c * vx + s * vy
    normal = -s * vx + c * vy
    gk = _HEAD + 3 * n
    f0 = f1 = f2 = 0.0
    for j in range(n):
        ue = u[j]
        level = lev[j]
        if level != 0.0:
            rim = front * pr[gk + j] + normal * pr[gk + n + j] + w * pr[gk + 2 * n + j]
            g = 1.0 + level * (fr[j, 2] - 1.0)
            m = 1.0 + level * (fr[j, 3] - 1.0)
            ue = g * u[j] + level * fr[j, 4] + (1.0 - m) * fr[j, 5] * rim
        f0 += pr[_HEAD + j] * ue
        f1 += pr[_HEAD + n + j] * ue
        f2 += pr[_HEAD + 2 * n + j] * ue
    return f0, f1, f2


@njit(**KERNEL_OPTIONS, inline="always")
def velocity_block(mo, s, c, omega, L):
    """``L(theta, omega)``, the world-frame velocity block of the design model (``BaseModel.viscous``), into ``L``."""
    # the translation block is symmetric (P10 = P01): mo[3] is not read
    a11, a12, a13, a22, a23, a31, a32, a33 = mo[0], mo[1], mo[2], mo[4], mo[5], mo[6], mo[7], mo[8]
    spin = omega if mo[13] != 0.0 else 0.0
    cross = (a11 - a22) * s * c + a12 * (c * c - s * s)
    L[0, 0] = a11 * c * c + a22 * s * s - 2.0 * a12 * s * c
    L[0, 1] = cross - spin
    L[0, 2] = c * a13 - s * a23
    L[1, 0] = cross + spin
    L[1, 1] = a11 * s * s + a22 * c * c + 2.0 * a12 * s * c
    L[1, 2] = s * a13 + c * a23
    L[2, 0] = c * a31 - s * a32
    L[2, 1] = s * a31 + c * a32
    L[2, 2] = a33
    return cross


@njit(**KERNEL_OPTIONS, inline="always")
def _apply(L, x, y, z):
    return (
        L[0, 0] * x + L[0, 1] * y + L[0, 2] * z,
        L[1, 0] * x + L[1, 1] * y + L[1, 2] * z,
        L[2, 0] * x + L[2, 1] * y + L[2, 2] * z,
    )


@njit(**KERNEL_OPTIONS, inline="always")
def base_gain(ctl, gains, n, heading, s, c, L, th, gam, K):
    """The gain scheduled at the held model ``L`` (:func:`velocity_block`) and the heading, into ``K`` (6 N): the
    vertex gains ``gains`` (one row per region, as ``BaseControl.gains``) of the heading's region, blended by the
    multilinear coordinates of ``th = (th1, th2, th3, sin, cos)`` (:func:`~omnilpv.robot.errormodel.lpv_scheduling`)
    on the box's axes, clipped, built as ``Box.coordinates`` builds them (the first axis the most significant bit of
    a vertex's index). The nominal gains and a virtual actuator's are scheduled alike."""
    th[0], th[1], th[2], th[3], th[4] = L[0, 0], L[0, 1], L[1, 0], s, c
    gam[0] = 1.0
    size = 1
    for i in range(ctl.axes.shape[0]):
        ti = min(max((th[ctl.axes[i]] - ctl.box_lo[i]) / (ctl.box_hi[i] - ctl.box_lo[i]), 0.0), 1.0)
        for vtx in range(size - 1, -1, -1):
            g = gam[vtx]
            gam[2 * vtx] = g * (1.0 - ti)
            gam[2 * vtx + 1] = g * ti
        size *= 2
    n_vert = size
    n_regions = gains.shape[0]
    arc = heading - ctl.offset
    arc = arc - _TWO_PI * math.floor(arc / _TWO_PI)
    region = int(math.floor(arc / (_TWO_PI / n_regions)))
    if region < 0 or region >= n_regions:
        region = n_regions - 1
    # K = sum_v gamma_v K_v^(r), one contiguous sweep per vertex (the vertex gains of a region are one row of
    # n_vert * n * 6)
    gr = gains[region]
    size = n * 6
    for idx in range(size):
        K[idx] = 0.0
    for vtx in range(n_vert):
        g = gam[vtx]
        base = vtx * size
        for idx in range(size):
            K[idx] += g * gr[base + idx]


@njit(**KERNEL_OPTIONS, inline="always")
def base_feedback(K, n, u_max, e0, e1, e2, e3, e4, e5, ur, u):
    """``u = sat(ur - K e)`` per wheel (``K`` of :func:`base_gain`); True when a wheel saturated."""
    saturated = False
    for i in range(n):
        o = 6 * i
        du = K[o] * e0 + K[o + 1] * e1 + K[o + 2] * e2 + K[o + 3] * e3 + K[o + 4] * e4 + K[o + 5] * e5
        ui = ur[i] - du
        if ui > u_max:
            ui = u_max
            saturated = True
        elif ui < -u_max:
            ui = -u_max
            saturated = True
        u[i] = ui
    return saturated


@njit(**KERNEL_OPTIONS)
def base_controller(ctl, n, d, s, c, qm, qr, ur, u, L, f, th, gam, K):
    """Feedforward, schedule and ``u = sat(u^r - K e)`` at the measured ``qm`` (``s, c``: its heading's); the
    reference model then advanced one sample ``d[6]`` on the held ``qm``. Scratch: ``L`` and ``f`` get the held model
    (``v' = L v + f``), ``th`` (5,) the scheduling variables, ``gam`` (2^k,) the box coordinates, ``K`` (6 N,) the
    gain. True when a wheel saturated."""
    mo = ctl.model
    omega = qm[5]
    velocity_block(mo, s, c, omega, L)
    sf = sign_deadband(qm[1] * c + qm[3] * s)
    sn = sign_deadband(-qm[1] * s + qm[3] * c)
    cx = mo[9] * c * sf - mo[10] * s * sn
    cy = mo[9] * s * sf + mo[10] * c * sn
    cw = mo[11] * sign_deadband(omega)
    # beta = ddp - L dp - c(q), then u^r = Bb^+ T^T beta
    lx, ly, lw = _apply(L, d[0], d[1], d[2])
    bx, by, bw = d[3] - lx - cx, d[4] - ly - cy, d[5] - lw - cw
    b0, b1 = c * bx + s * by, -s * bx + c * by
    Bp = ctl.Bpinv
    for i in range(n):
        ur[i] = Bp[i, 0] * b0 + Bp[i, 1] * b1 + Bp[i, 2] * bw
    base_gain(ctl, ctl.gains, n, qm[4], s, c, L, th, gam, K)
    e0, e1, e2, e3, e4, e5 = qr[0] - qm[0], qr[1] - qm[1], qr[2] - qm[2], qr[3] - qm[3], qr[4] - qm[4], qr[5] - qm[5]
    saturated = base_feedback(K, n, mo[12], e0, e1, e2, e3, e4, e5, ur, u)
    # the reference model on the held sample: v' = L v + f, f = c(q) + T Bb u^r, one RK4 step in closed form
    Bb = ctl.Bb
    e0 = e1 = e2 = 0.0
    for i in range(n):
        e0 += Bb[0, i] * ur[i]
        e1 += Bb[1, i] * ur[i]
        e2 += Bb[2, i] * ur[i]
    f[0] = cx + c * e0 - s * e1
    f[1] = cy + s * e0 + c * e1
    f[2] = cw + e2
    reference_step(L, f, qr, d[6])
    return saturated


@njit(**KERNEL_OPTIONS, inline="always")
def reference_step(L, f, qr, h):
    """RK4 of ``p' = v, v' = L v + f`` over ``h``, collapsed (the model is linear with the schedule held)."""
    vx, vy, w = qr[1], qr[3], qr[5]
    lx, ly, lw = _apply(L, vx, vy, w)
    zx, zy, zw = lx + f[0], ly + f[1], lw + f[2]
    z1x, z1y, z1w = _apply(L, zx, zy, zw)
    z2x, z2y, z2w = _apply(L, z1x, z1y, z1w)
    z3x, z3y, z3w = _apply(L, z2x, z2y, z2w)
    held_update(qr, h, zx, zy, zw, z1x, z1y, z1w, z2x, z2y, z2w, z3x, z3y, z3w)


@njit(**KERNEL_OPTIONS)
def _peaks_and_power(ua, peak):
    """The peaks of the applied voltages ``ua`` updated; their power ``sum_j ua_j^2``."""
    power = 0.0
    for j in range(ua.shape[0]):
        peak[j] = max(peak[j], abs(ua[j]))
        power += ua[j] * ua[j]
    return power


@njit(**KERNEL_OPTIONS)
def base_hardware_voltages(tm, pr, n, q, u, out):
    """What the H-bridges apply for the commands ``u`` at the state ``q`` (the timing row ``tm``,
    :data:`~omnilpv.sim.kernels.TIMING_COLUMNS`); the bus voltage. As :func:`~omnilpv.sim.kernels.hardware_voltages`
    of the ring, with each wheel's back-EMF ``kappa_j`` times its rim speed and its own armature resistance
    ``R_j``: the bus ``V = V_oc - R_b I`` is a quadratic for each set of saturated wheels, iterated to its fixed
    point, then the voltages are clipped to it and rounded to the PWM's steps."""
    v_oc, rb = tm[3], tm[4]
    v = v_oc
    if rb > 0.0:
        s, c = math.sin(q[4]), math.cos(q[4])
        front, normal, w = c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]
        gk, kk, rk = _HEAD + 3 * n, _HEAD + 6 * n, _HEAD + 7 * n
        for _ in range(6):
            a = 1.0
            b = v_oc
            p_free = 0.0
            for j in range(n):
                ej = pr[kk + j] * (front * pr[gk + j] + normal * pr[gk + n + j] + w * pr[gk + 2 * n + j])
                res = pr[rk + j]
                if abs(u[j]) >= v:
                    a += rb / res
                    b += rb * (ej if u[j] > 0.0 else -ej) / res
                else:
                    p_free += u[j] * (u[j] - ej) / res
            disc = b * b - 4.0 * a * rb * p_free
            v_new = max(0.5 * (b + math.sqrt(max(disc, 0.0))) / a, 0.0)
            if v_new == v:
                break
            v = v_new
    bridge_voltages(v, tm[2], u, out)
    return v


@njit(**KERNEL_OPTIONS)
def base_hold(pr, n, q, volts, length, substeps, s, c, first_sc, fr, lev, faulty):
    """The plant over ``length`` with ``volts`` held, in ``substeps`` RK4 steps (faulty at the levels ``lev``)."""
    h = length / substeps
    for sub in range(substeps):
        if faulty:
            base_rk4(pr, n, q, volts, h, s, c, first_sc and sub == 0, fr, lev)
        else:
            base_rk4(pr, n, q, volts, h, s, c, first_sc and sub == 0)


@njit(**KERNEL_OPTIONS)
def _bridges(tm, pr, n, q, ucmd, ua, prev):
    """The timed sample's voltages: ``prev`` what the bridges applied over the last hold, ``ua`` (the command in)
    what they apply now (:func:`base_hardware_voltages`), ``ucmd`` kept for the next sample."""
    for j in range(n):
        prev[j] = ucmd[j]
        ucmd[j] = ua[j]
    base_hardware_voltages(tm, pr, n, q, ucmd, ua)
    for j in range(n):
        ucmd[j] = ua[j]


@njit(**KERNEL_OPTIONS)
def _timed_hold(tm, pr, n, q, prev, ua, t, dt, eps, jitter_state, substeps, s, c, first_sc, fr, lev, faulty):
    """The plant from the sample's true time ``t + eps`` to the next one (jittered from the run's stream): ``prev``
    until the computation is done, then ``ua``; faults at that true time. Returns the stream's state and the next
    sample's offset."""
    t_k = t + eps
    jitter_state, h_hold, eps = next_sample(tm, dt, eps, jitter_state)
    started = faulty and fault_levels(fr, t_k, lev)
    h1 = min(tm[1] * dt, h_hold)
    if h1 > 0.0:
        base_hold(pr, n, q, prev, h1, substeps, s, c, first_sc, fr, lev, started)
    if h_hold - h1 > 0.0:
        base_hold(pr, n, q, ua, h_hold - h1, substeps, s, c, first_sc and h1 <= 0.0, fr, lev, started)
    return jitter_state, eps


@njit(**KERNEL_OPTIONS, inline="always")
def base_run_start(r, runs, nw):
    """Run ``r``'s working state on ``nw`` wheels: ``q, qr``, the measurement ``qm``, the input delay and its line,
    the applied voltages (zero until the first command arrives), whether it is noisy, its noise stream's state, its
    plant row, fault rows and levels, and whether any wheel is faulty."""
    pr = runs.plant_coefs[r]
    fr = runs.faults[r]
    lev = np.zeros(nw)
    faulty = False
    for j in range(nw):
        if fr[j, 0] < math.inf:
            faulty = True
    q = runs.q0s[r].copy()
    qr = runs.qr0s[r].copy()
    qm = q.copy()
    noisy = False
    for i in range(6):
        if runs.noise_std[r, i] > 0.0:
            noisy = True
    delay = runs.delays[r]
    history = np.zeros((delay + 1, nw))
    ua = np.zeros(nw)
    return q, qr, qm, delay, history, ua, noisy, np.uint64(runs.seeds[r]), pr, fr, lev, faulty


@njit(**KERNEL_OPTIONS)
def base_run(r, ctl, runs, out):
    """Run ``r``: its states, metrics (:func:`~omnilpv.sim.kernels.batch_metric_names`, or with one metrics column
    its status alone) and records in row ``r`` of ``out``
    (:data:`omnilpv.sim.kernels.RunRecords`); ``runs`` is :data:`omnilpv.sim.kernels.RunArrays` with the plant rows
    of :data:`BASE_PLANT_COLUMNS` as ``plant_coefs``.

    Two specialisations of one loop, on whether the run's hardware is timed (a constant folded after inlining, as
    the ring's kernel does with its faults): the ideal run holds none of the timed code, which measured 1.4 times
    the loop's time when it was only an untaken branch."""
    if runs.timing[r][8] != 0.0:
        _base_loop(r, ctl, runs, out, True)
    else:
        _base_loop(r, ctl, runs, out, False)


@njit(**KERNEL_OPTIONS, inline="always")
def _base_loop(r, ctl, runs, out, timed):
    """The body of :func:`base_run`, with ``timed`` a constant at each of its two call sites."""
    n = runs.desired.shape[0]
    dt = runs.dt
    substeps = runs.substeps
    h = dt / substeps
    desired_pos = runs.desired_pos
    nw = ctl.Bb.shape[1]
    q, qr, qm, delay, history, ua, noisy, rng_state, pr, fr, lev, faulty = base_run_start(r, runs, nw)
    std = runs.noise_std[r]
    ur = np.empty(nw)
    u = np.empty(nw)
    peak = np.zeros(nw)
    L = np.empty((3, 3))
    f = np.empty(3)
    th = np.empty(5)
    gam = np.empty(ctl.gains.shape[1] // (6 * nw))
    K = np.empty(6 * nw)
    d = np.empty(7)
    d[6] = dt
    qr_rec = np.empty(6)  # the sample's reference, recorded after the controller advanced it
    e_first = math.hypot(desired_pos[0, 0] - q[0], desired_pos[0, 1] - q[2])
    threshold = 0.02 * max(e_first, 1e-12)
    last_outside = -1
    max_ref = max_pos = sum_pos2 = sum_head2 = sat_time = effort = 0.0
    last_sat = np.nan
    status = STATUS_OK
    e_pos = e_head = 0.0
    tm = runs.timing[r]
    ucmd = np.zeros(nw)
    prev = np.zeros(nw)
    jitter_state = np.uint64(runs.seeds[r]) ^ np.uint64(JITTER_STREAM)
    eps = 0.0  # this sample's offset from k dt [s]
    every = runs.record_every
    track = out.metrics.shape[1] > 1  # one column: the status alone (a fully recorded run, measured afterwards)
    for k in range(n):
        if not (finite6(q) and finite6(qr)):
            status = STATUS_NONFINITE
            break
        if track:
            e_pos, e_head = tracking_errors(desired_pos, k, q)
            ref_dev = math.hypot(qr[0] - desired_pos[k, 0], qr[2] - desired_pos[k, 1])
            max_ref = max(max_ref, ref_dev)
            max_pos = max(max_pos, e_pos)
            if e_pos > threshold:
                last_outside = k
        rng_state = measure(q, qm, noisy, rng_state, std)
        for i in range(6):
            d[i] = runs.desired[k, i]
        for i in range(6):
            qr_rec[i] = qr[i]
        s_k, c_k = math.sin(qm[4]), math.cos(qm[4])  # the sample's heading (the true one without noise)
        sat = base_controller(ctl, nw, d, s_k, c_k, qm, qr, ur, u, L, f, th, gam, K)
        delay_line(history, k, delay, u, ua)
        if timed:  # ua becomes what the bridges apply; prev, what they applied over the last hold
            _bridges(tm, pr, nw, q, ucmd, ua, prev)
        record_sample(out, r, k, every, q, qr_rec, ua, ur, sat)
        power = 0.0
        if track:
            power = _peaks_and_power(ua, peak)
            if sat:
                last_sat = k * dt
        if k == n - 1:
            break
        if track:
            if sat:
                sat_time += dt
            sum_pos2 += dt * e_pos * e_pos
            sum_head2 += dt * e_head * e_head
            effort += dt * power
        if timed:  # the hold from the sample's true time: the previous voltages until the computation is done
            jitter_state, eps = _timed_hold(
                tm, pr, nw, q, prev, ua, k * dt, dt, eps, jitter_state, substeps, s_k, c_k, not noisy, fr, lev, faulty
            )
            continue
        if faulty and fault_levels(fr, k * dt, lev):  # a fault's level held at the sample time, as the ring's
            for sub in range(substeps):
                base_rk4(pr, nw, q, ua, h, s_k, c_k, sub == 0 and not noisy, fr, lev)
            continue
        for sub in range(substeps):
            base_rk4(pr, nw, q, ua, h, s_k, c_k, sub == 0 and not noisy)
    row = out.metrics[r]
    if not track:
        row[0] = status
        return
    run_metrics(
        row, n, dt, e_pos, e_head, max_ref, sum_pos2, max_pos, sat_time, last_sat, effort, last_outside, sum_head2
    )
    for j in range(nw):
        row[10 + j] = peak[j]
    row[10 + nw] = status
