"""Compiled (numba) kernels of the closed loop with sensors: a gyro and an external pose measured, the certified LPV
observer (:class:`omnilpv.estimation.LPVObserver`) turning them into the estimate the controller reads.

The loop is its own per-run function (:func:`sensing_run`, run side by side by
:func:`~omnilpv.sim.kernels.run_parallel`), beside :func:`omnilpv.sim.kernels.batch_run`: the loop without sensors
keeps its code, its compile time and its numbers.
It reuses that loop's inlined pieces (:func:`~omnilpv.sim.kernels.run_start`, ``controller_step``, ``rk4_held``,
``robot_rk4``, ``plant_step``, ``delay_line``, ``record_sample`` ...), so the controller, the reference model and the
plant are the same arithmetic in both.

The sensors are those of :class:`omnilpv.estimation.SensorSuite` for the gyro and the pose (``_gyro``, ``_pose``:
the same model, event by event), their noise drawn from splitmix64 streams of the run's seed XOR-ed with
:data:`GYRO_STREAM` and :data:`POSE_STREAM` (the measurement-noise and jitter streams are left untouched). Normals
come in Box-Muller pairs of two uniforms (:func:`normal_pair`):

- gyro: at reset one pair, its first normal the turn-on bias; at each sample one pair, the first the bias's
  random-walk step (unused at the first sample, which has no step), the second the white noise;
- pose, on each captured frame: a pair for the x and y noise, a pair whose first normal is the heading noise,
  then one uniform for the dropout (the frame is kept when it is ``>= dropout_probability``).

The observer is :meth:`LPVObserver.update` written out as in ``omnilpv_estimator.c`` (the exported C): the
measurement (heading unwrapped next to the last, a sample without a valid pose keeps the last pose), one RK4 step
over the hold of ``q' = A q + B u + c(q) + L (y - C q)``, ``A, B, L`` scheduled on the measured heading and spin,
the measurement interpolated linearly over the hold. Unlike the C it does not wrap the estimate's heading (the
Python observer does not).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from .kernels import (
    KERNEL_OPTIONS,
    STATUS_NONFINITE,
    STATUS_OK,
    controller_step,
    delay_line,
    finite6,
    plant_step,
    record_sample,
    rk4_held,
    run_start,
    sign_deadband,
    splitmix64,
    tracking_errors,
    voltage_power,
)

__all__ = [
    "GYRO_STREAM",
    "POSE_STREAM",
    "SENSOR_COLUMNS",
    "POSE_TIME_TOL",
    "SensorArrays",
    "ObserverArrays",
    "normal_pair",
    "gyro_reading",
    "pose_reading",
    "sensing_run",
]

#: XOR-ed into a run's seed for its gyro's stream (the measurement-noise stream is the seed itself, the jitter's
#: :data:`omnilpv.sim.kernels.JITTER_STREAM`).
GYRO_STREAM = 0x2545F4914F6CDD1D
#: XOR-ed into a run's seed for its pose sensor's stream.
POSE_STREAM = 0x9FB21C651E98DF25

#: Columns of a run's sensor row: the gyro's std of one reading (``noise_density sqrt(rate)``) [rad/s], its bias
#: random walk [rad/s^2/sqrt(Hz)], initial bias and its run-to-run std [rad/s] and scale error; the pose's frame
#: period ``1 / rate`` [s], latency [s], position and heading noise [m, rad] and dropout probability.
SENSOR_COLUMNS = (
    "gyro_reading_std",
    "gyro_bias_random_walk",
    "gyro_initial_bias",
    "gyro_initial_bias_std",
    "gyro_scale_error",
    "pose_period",
    "pose_latency",
    "pose_position_noise",
    "pose_heading_noise",
    "pose_dropout_probability",
)

#: Two event times closer than this count as one instant [s] (as in :class:`omnilpv.estimation.SensorSuite`).
POSE_TIME_TOL = 1e-9

#: The runs' sensors (one packed argument): ``rows`` (N, :data:`SENSOR_COLUMNS`) and ``queue_size``, room for
#: the frames in flight at once (captured, not yet arrived), the largest of any run.
SensorArrays = namedtuple("SensorArrays", ["rows", "queue_size"])

#: The LPV observer (one packed argument), as in ``omnilpv_estimator.c``: the body-frame velocity block ``P``
#: (3, 3) [1/s], the input accelerations per volt ``Bb`` (3, 4), the Coulomb accelerations ``K`` (3,), ``flags``
#: (spin in A, skewed damping, coupled) as 1.0 / 0.0, the box ``box_lo``, ``box_hi`` over the scheduling
#: variables ``axes`` (int64, of ``(th1, ..., th5)``) and the vertex gains ``L`` (V, 6, 4).
ObserverArrays = namedtuple("ObserverArrays", ["P", "Bb", "K", "flags", "box_lo", "box_hi", "axes", "L"])

_TWO_PI = 2.0 * math.pi

#: The options of every kernel of :mod:`omnilpv.sim.kernels` (see there: no ``reassoc``, no ``nnan``/``ninf``;
#: ``nogil``, so that :func:`~omnilpv.sim.kernels.run_parallel` runs the runs side by side).
_COMPILE = KERNEL_OPTIONS


@njit(**_COMPILE, inline="always")
def normal_pair(state):
    """Two independent standard normals from two uniforms of the splitmix64 stream (Box-Muller); the next state."""
    state, u1 = splitmix64(state)
    state, u2 = splitmix64(state)
    rad = math.sqrt(-2.0 * math.log(1.0 - u1))
    return state, rad * math.cos(_TWO_PI * u2), rad * math.sin(_TWO_PI * u2)


# -- the observer ------------------------------------------------------------------------------------------------


@njit(**_COMPILE)
def _schedule(obs, theta, omega, row, G):
    """``lpv_scheduling`` and ``LPVObserver.gain`` at the measured heading ``theta`` and spin ``omega``: the
    scheduling variables into ``row[:5]`` (``row[5:]``: the box coordinates), ``L(theta)`` (6, 4) into ``G``."""
    P = obs.P
    s = math.sin(theta)
    c = math.cos(theta)
    a11, a12, a22 = P[0, 0], P[0, 1], P[1, 1]
    th0 = a11 * (c * c) + a22 * (s * s)
    cross = (a11 - a22) * s * c
    if a12 != 0.0:
        th0 = th0 - 2.0 * a12 * s * c
        cross = cross + a12 * (c * c - s * s)
    row[0] = th0
    if obs.flags[0] != 0.0:
        row[1] = cross - omega
        row[2] = cross + omega
    else:
        row[1] = cross
        row[2] = cross
    row[3] = s
    row[4] = c
    n_axes = obs.axes.shape[0]
    for k in range(n_axes):  # Box.coordinates(clip=True): t_k into row[5 + k]
        t = (row[obs.axes[k]] - obs.box_lo[k]) / (obs.box_hi[k] - obs.box_lo[k])
        row[5 + k] = min(max(t, 0.0), 1.0)
    for i in range(6):
        for j in range(4):
            G[i, j] = 0.0
    for v in range(obs.L.shape[0]):  # the vertex weights, first axis most significant
        g = 1.0
        for k in range(n_axes):
            t = row[5 + k]
            g = g * (t if (v >> (n_axes - 1 - k)) & 1 else 1.0 - t)
        for i in range(6):
            for j in range(4):
                G[i, j] += g * obs.L[v, i, j]


@njit(**_COMPILE)
def _derivative(obs, row, G, q, u, y, out):
    """``LPVObserver._derivative``: ``A q + B u + L (y - C q)`` on the schedule ``row`` (its ``L`` is ``G``), plus
    the Coulomb friction at the estimate ``q`` itself."""
    th0, th1, th2, s, c = row[0], row[1], row[2], row[3], row[4]
    P, Bb, K = obs.P, obs.Bb, obs.K
    aq1 = th0 * q[1] + th1 * q[3]
    aq3 = th2 * q[1] + ((P[0, 0] + P[1, 1]) - th0) * q[3]
    aq5 = P[2, 2] * q[5]
    if obs.flags[2] != 0.0:
        aq1 += (c * P[0, 2] - s * P[1, 2]) * q[5]
        aq3 += (s * P[0, 2] + c * P[1, 2]) * q[5]
        aq5 += (c * P[2, 0] - s * P[2, 1]) * q[1] + (s * P[2, 0] + c * P[2, 1]) * q[3]
    bu1 = 0.0
    bu3 = 0.0
    bu5 = 0.0
    for j in range(4):
        bu1 += (c * Bb[0, j] - s * Bb[1, j]) * u[j]
        bu3 += (s * Bb[0, j] + c * Bb[1, j]) * u[j]
        bu5 += Bb[2, j] * u[j]
    e0, e1, e2, e3 = y[0] - q[0], y[1] - q[2], y[2] - q[4], y[3] - q[5]
    for i in range(6):
        out[i] = G[i, 0] * e0 + G[i, 1] * e1 + G[i, 2] * e2 + G[i, 3] * e3
    out[0] += q[1]
    out[1] += aq1 + bu1
    out[2] += q[3]
    out[3] += aq3 + bu3
    out[4] += q[5]
    out[5] += aq5 + bu5
    sq = math.sin(q[4])
    cq = math.cos(q[4])
    front = sign_deadband(q[1] * cq + q[3] * sq)
    normal = sign_deadband(-q[1] * sq + q[3] * cq)
    out[1] += K[0] * cq * front - K[1] * sq * normal
    out[3] += K[0] * sq * front + K[1] * cq * normal
    out[5] += K[2] * sign_deadband(q[5])


@njit(**_COMPILE)
def _observer_update(obs, sched, gains, work, q, u, started, h, valid, px, py, pth, gyro):
    """``LPVObserver.update`` in place on the estimate ``q``: the measurement (the pose ``px, py, pth`` when
    ``valid``, the gyro), then, from the second sample on, RK4 over the hold ``h`` with ``u`` held. ``work`` rows:
    0-3 the stages, 4 a stage's state, 5 the last measurement ``y0``, 6 the mid-point ``ym``, 7 this one ``y1``;
    ``sched``/``gains`` slot 0 is the schedule of ``y0``, 1 of ``ym``, 2 of ``y1``."""
    y0, ym, y1 = work[5], work[6], work[7]
    ref = y0[2] if started else q[4]
    if valid:
        y1[0] = px
        y1[1] = py
        y1[2] = ref + ((pth - ref + math.pi) % _TWO_PI) - math.pi
    elif started:
        y1[0], y1[1], y1[2] = y0[0], y0[1], y0[2]
    else:
        y1[0], y1[1], y1[2] = q[0], q[2], q[4]
    y1[3] = gyro
    if started:
        for i in range(4):
            ym[i] = 0.5 * (y0[i] + y1[i])
        _schedule(obs, ym[2], ym[3], sched[1], gains[1])
        _schedule(obs, y1[2], y1[3], sched[2], gains[2])
        k1, k2, k3, k4, stage = work[0], work[1], work[2], work[3], work[4]
        half = 0.5 * h
        _derivative(obs, sched[0], gains[0], q, u, y0, k1)
        for i in range(6):
            stage[i] = q[i] + half * k1[i]
        _derivative(obs, sched[1], gains[1], stage, u, ym, k2)
        for i in range(6):
            stage[i] = q[i] + half * k2[i]
        _derivative(obs, sched[1], gains[1], stage, u, ym, k3)
        for i in range(6):
            stage[i] = q[i] + h * k3[i]
        _derivative(obs, sched[2], gains[2], stage, u, y1, k4)
        sixth = h / 6.0
        for i in range(6):
            q[i] = q[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(10):  # y1 is the next hold's y0
            sched[0, i] = sched[2, i]
        for i in range(6):
            for j in range(4):
                gains[0, i, j] = gains[2, i, j]
    else:
        _schedule(obs, y1[2], y1[3], sched[0], gains[0])
    for i in range(4):
        y0[i] = y1[i]


# -- the sensors --------------------------------------------------------------------------------------------------


@njit(**_COMPILE, inline="always")
def gyro_reading(state, row, omega, bias, first, dt):
    """``SensorSuite._gyro``: the bias's random-walk step over ``dt`` (none at the ``first`` sample), then the
    reading; the stream's next state, the bias, the reading."""
    state, z_walk, z_white = normal_pair(state)
    if not first:
        bias = bias + row[1] * math.sqrt(dt) * z_walk
    return state, bias, (1.0 + row[4]) * omega + bias + row[0] * z_white


@njit(**_COMPILE)
def pose_reading(state, row, t, q, first, clock, queue, slots):
    """``SensorSuite._pose`` at ``t``: capture a frame when one is due (into the FIFO ``queue``, rows ``(arrival,
    stamp, x, y, heading, kept)``), then take the frames that have arrived, the newest kept one winning.

    ``clock`` (2,): the next frame's time and nothing else; ``slots`` (2,) int64: the queue's head and length.
    Returns the stream's next state, whether a pose arrived and the pose."""
    if first:
        clock[0] = t
    cap = queue.shape[0]
    if t >= clock[0] - POSE_TIME_TOL:
        state, nx, ny = normal_pair(state)
        state, nth, _ = normal_pair(state)
        state, uniform = splitmix64(state)
        slot = (slots[0] + slots[1]) % cap
        queue[slot, 0] = t + row[6]
        queue[slot, 1] = t
        queue[slot, 2] = q[0] + nx * row[7]
        queue[slot, 3] = q[2] + ny * row[7]
        heading = q[4] + nth * row[8]
        queue[slot, 4] = -(((-heading + math.pi) % _TWO_PI) - math.pi)  # wrap_angle: into (-pi, pi]
        queue[slot, 5] = 1.0 if uniform >= row[9] else 0.0
        slots[1] += 1
        while clock[0] <= t + POSE_TIME_TOL:
            clock[0] += row[5]
    valid = False
    px = py = pth = math.nan
    while slots[1] > 0 and queue[slots[0], 0] <= t + POSE_TIME_TOL:
        head = slots[0]
        if queue[head, 5] != 0.0:
            valid = True
            px, py, pth = queue[head, 2], queue[head, 3], queue[head, 4]
        slots[0] = (head + 1) % cap
        slots[1] -= 1
    return state, valid, px, py, pth


# -- the metrics, accumulated sample by sample (the order of BATCH_METRICS) ---------------------------------------
# acc: 0 the last position error, 1 the last heading error, 2 the largest reference deviation, 3 the sum of
# dt e_pos^2, 4 the largest position error, 5 the time in saturation, 6 the last saturation, 7 the effort,
# 8 the last sample outside the settling band, 9 the sum of dt e_head^2, 10-13 the peak voltages, 14 the band.


@njit(**_COMPILE, inline="always")
def _metrics_start(acc, desired_pos, q):
    for i in range(15):
        acc[i] = 0.0
    acc[6] = math.nan
    acc[8] = -1.0
    acc[14] = 0.02 * max(math.hypot(desired_pos[0, 0] - q[0], desired_pos[0, 1] - q[2]), 1e-12)


@njit(**_COMPILE, inline="always")
def _metrics_state(acc, desired_pos, k, q, qr):
    e_pos, e_head = tracking_errors(desired_pos, k, q)
    acc[0] = e_pos
    acc[1] = e_head
    acc[2] = max(acc[2], math.hypot(qr[0] - desired_pos[k, 0], qr[2] - desired_pos[k, 1]))
    acc[4] = max(acc[4], e_pos)
    if e_pos > acc[14]:
        acc[8] = k


@njit(**_COMPILE, inline="always")
def _metrics_input(acc, k, dt, last, ua, sat):
    for j in range(4):
        acc[10 + j] = max(acc[10 + j], abs(ua[j]))
    if sat:
        acc[6] = k * dt
    if not last:
        acc[3] += dt * acc[0] * acc[0]
        acc[9] += dt * acc[1] * acc[1]
        acc[7] += dt * voltage_power(ua)
        if sat:
            acc[5] += dt


@njit(**_COMPILE, inline="always")
def _metrics_write(m, acc, n, dt, status):
    total = dt * (n - 1)
    for i in range(14):
        m[i] = acc[i]
    m[3] = math.sqrt(acc[3] / total) if total > 0 else 0.0
    m[9] = math.sqrt(acc[9] / total) if total > 0 else 0.0
    outside = int(acc[8])
    m[8] = 0.0 if outside < 0 else (math.nan if outside == n - 1 else (outside + 1) * dt)
    m[14] = status


@njit(**_COMPILE)
def _control(ctl, d, qm, qr, ur, u):
    """:func:`~omnilpv.sim.kernels.controller_step` at the estimate ``qm``, compiled on its own (called, not
    inlined: the sensing loop's compile time)."""
    return controller_step(ctl.coef, ctl.box_lo, ctl.box_hi, ctl.offset, ctl.gains, d, qm, qr, ur, u)


# -- the loop -----------------------------------------------------------------------------------------------------


@njit(**_COMPILE)
def sensing_run(r, ctl, runs, sens, obs, out, q_hat):
    """Run ``r`` of a batch with sensors (:func:`~omnilpv.sim.kernels.run_parallel`); the order of
    ``omnilpv.sim.simulate._run_numpy`` with sensors: at ``t_k`` the sensors read the true state, the observer takes
    them with the voltages of the hold that ended, the controller reads its estimate; the plant then gets the
    (delayed) voltages over the hold."""
    n = runs.desired.shape[0]
    dt = runs.dt
    substeps = runs.substeps
    desired_pos = runs.desired_pos
    q, qr, qm, delay, history, ua, _, seed = run_start(r, runs)  # qm: the estimate
    ur = np.empty(4)
    u = np.empty(4)
    pc = runs.plant_coefs[r]
    fr = runs.faults[r]
    lev = np.zeros(4)
    ue = np.empty(4)
    row = sens.rows[r]
    gyro_state = seed ^ np.uint64(GYRO_STREAM)
    gyro_state, z_bias, _ = normal_pair(gyro_state)
    bias = row[2] + row[3] * z_bias
    pose_state = seed ^ np.uint64(POSE_STREAM)
    queue = np.empty((max(sens.queue_size, 1), 6))
    slots = np.zeros(2, dtype=np.int64)
    clock = np.zeros(2)
    sched = np.empty((3, 10))
    gains = np.empty((3, 6, 4))
    work = np.zeros((8, 6))
    acc = np.empty(15)
    _metrics_start(acc, desired_pos, q)
    status = STATUS_OK
    h = dt / substeps
    t_prev = 0.0
    for k in range(n):
        if not (finite6(q) and finite6(qr)):
            status = STATUS_NONFINITE
            break
        _metrics_state(acc, desired_pos, k, q, qr)
        t = k * dt
        first = k == 0
        gyro_state, bias, gyro = gyro_reading(gyro_state, row, q[5], bias, first, t - t_prev)
        pose_state, valid, px, py, pth = pose_reading(pose_state, row, t, q, first, clock, queue, slots)
        _observer_update(obs, sched, gains, work, qm, ua, not first, t - t_prev, valid, px, py, pth, gyro)
        t_prev = t
        if not finite6(qm):
            status = STATUS_NONFINITE
            break
        sat, s, c, omega, front, normal, sgn_w = _control(ctl, runs.desired[k], qm, qr, ur, u)
        delay_line(history, k, delay, u, ua)
        record_sample(out, r, k, runs.record_every, q, qr, ua, ur, sat)
        if k % runs.record_every == 0 and k // runs.record_every < q_hat.shape[1]:
            for i in range(6):
                q_hat[r, k // runs.record_every, i] = qm[i]
        _metrics_input(acc, k, dt, k == n - 1, ua, sat)
        if k < n - 1:
            rk4_held(ctl.coef, qr, ur, dt, s, c, omega, front, normal, sgn_w)
            # plant_step is called, not inlined (this loop compiles fast), with the types batch_run gives it, so
            # that its compiled code is shared: first_sc (s, c are the estimate's heading's, never q's) is a
            # runtime False, not the literal, which numba would compile another specialisation for
            for sub in range(substeps):
                plant_step(pc, q, ua, h, s, c, sub < 0, fr, t, lev, ue)
    _metrics_write(out.metrics[r], acc, n, dt, status)
