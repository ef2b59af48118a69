"""The fault-tolerant loop: nominal controller, detector, and a switch to a virtual actuator; once the detector has
isolated and estimated a fault, the loop switches to the certified virtual actuator of that wheel and class with
``x_D = 0``, the nominal controller sees ``q_r - (q + x_D)``, and refits after the switch may change the class
(docs/theory/fault-tolerance.md, "The fault-tolerant loop").
"""

from __future__ import annotations

import math
import warnings
from collections import namedtuple
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from ..control.design import Design, is_paper_model
from ..control.virtual_actuator import VA_KINDS, VirtualActuator, body_input_matrix
from ..errors import ConfigError
from ..robot.params import RobotParams
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import WheelFault
from ..sim.base_kernels import (
    base_controller,
    base_feedback,
    base_gain,
    base_rk4,
    base_run_start,
    reference_step,
)
from ..sim.batch import simulate_batch
from ..sim.kernels import (
    RunRecords,
    control_law,
    controller_step,
    delay_line,
    fault_levels,
    finite6,
    measure,
    plant_step,
    record_sample,
    rk4_held,
    run_parallel,
    run_start,
    tracking_errors,
    voltage_power,
)
from ..sim.runs import (
    BatchResult,
    Runs,
    base_control_arrays,
    base_plant_rows,
    control_arrays,
    kernel_array,
    run_arrays,
)
from ..sim.simulate import refuse_timing_with_ftc
from ._cache import drop_stale
from .detection import (
    C_D,
    C_KAPPA,
    DET_STATE_SIZE,
    KIND_NAMES,
    S_ALARMS,
    S_DECISIONS,
    S_DETECTED,
    S_GAMMA,
    S_KIND,
    S_MAXSTAT,
    S_TDET,
    S_VOLT,
    S_WHEEL,
    DetectorConfig,
    base_detector_update,
    detector_config_array,
    detector_model,
    detector_ring,
    detector_update,
    isolated,
)

_PACKAGE = Path(__file__).resolve().parents[1]
drop_stale(
    __file__,
    (
        str(_PACKAGE / "fault" / "detection.py"),
        str(_PACKAGE / "sim" / "kernels.py"),
        str(_PACKAGE / "sim" / "base_kernels.py"),
        str(_PACKAGE / "robot" / "model.py"),
    ),
)

__all__ = ["FTC", "FTC_METRICS", "DETECTION_COLUMNS", "FTCBatchResult", "simulate_ftc_batch", "BANK_ORDER"]

#: Order of the fault classes in the kernel's bank of gains.
BANK_ORDER = ("lost", "reversed", "partial")
_LOST, _REVERSED, _PARTIAL = 0, 1, 2
#: The class code of a stop (0 V on every wheel), after the bank's classes.
_STOP = len(BANK_ORDER)

FTC_METRICS = (
    "final_position_error_m",
    "final_heading_error_rad",
    "rms_position_error_after_m",
    "max_position_error_after_m",
    "time_in_saturation_s",
    "time_in_saturation_after_s",
    "peak_voltage_V",
    "control_effort_V2s",
    "status",
)
DETECTION_COLUMNS = (
    "detected",
    "detection_time_s",
    "wheel",
    "kind",
    "gamma",
    "voltage_V",
    "switch_time_s",
    "va_class",
    "alarms",
    "decisions",
    "max_statistic",
    "switches",
    "isolated",
)


_JIT = dict(cache=True, nogil=True, error_model="numpy")

# Compile time. numba's ``inline="always"`` copies and re-types the callee's IR at every call site. In the per-run
# loop (:func:`_run_one`, run side by side by :func:`omnilpv.sim.kernels.run_parallel`) the hot path stays inlined
# (the controller, at one call site for both modes, and the reference step: calls there cost run time), the virtual
# actuator's control law and the hiding matrix are calls, the plant step is :mod:`omnilpv.sim.kernels`' own
# compiled function. The same arithmetic either way, so the same numbers.


@njit(**_JIT)
def _control_call(coef, box_lo, box_hi, offset, gains, s, c, q, qr, ur, u):  # pragma: no cover - compiled
    return control_law(coef, box_lo, box_hi, offset, gains, s, c, q, qr, ur, u)


@njit(**_JIT)
def _hiding_matrix(body_B, j, g_use):  # pragma: no cover - compiled
    """``N = (B diag(g))^+ B`` for wheel ``j`` at effectiveness ``g_use`` (exact hiding, ``B_f N = B``)."""
    Bf = body_B.copy()
    for i in range(3):
        Bf[i, j] *= g_use
    return np.linalg.pinv(Bf) @ body_B


@njit(**_JIT)
def _bank_class(kind, g):  # pragma: no cover - compiled
    """The bank's class for an estimate (kind code, gamma): ``(class, gamma used in N, compensation)``.

    Compensation 2: a stuck wheel's voltage; 1: the braking a weakened wheel lost; 0: none.
    Class ``-1``: no reconfiguration needed (``gamma >= 0.9``).
    """
    if kind == 2:  # stuck: no command gets through, the voltage is known
        return _LOST, 0.0, 2
    if kind == 3 or g <= -0.5:
        return _REVERSED, -1.0, 0
    if g < 0.2:
        return _LOST, 0.0, 1
    if g < 0.9:
        return _PARTIAL, g, 1
    return -1, 1.0, 0


@njit(**_JIT)
def _wheel_speed(j, s, c, q, d):  # pragma: no cover - compiled
    fj = (0.0, -1.0, 0.0, 1.0)[j]
    nj = (1.0, 0.0, -1.0, 0.0)[j]
    ex, ey = c * fj - s * nj, s * fj + c * nj
    return ex * q[1] + ey * q[3] + d * q[5]


#: The fault-tolerant part of the loop (one packed argument): the bank's gains ``va_gains[wheel, class]``
#: and which are certified (``va_ready``), the body input matrix, the detector's settings
#: (:func:`~omnilpv.fault.detection.detector_config_array`), whether to switch (``ftc_on``), whether to stop on a
#: fault no actuator hides (``stop``) and per run the time from which the "after" metrics count (``t_after``).
FTCArrays = namedtuple("FTCArrays", ["va_gains", "va_ready", "body_B", "det_cfg", "ftc_on", "stop", "t_after"])

# The switch's state, one float array per run: whether a virtual actuator (or the stop) is active, its wheel, class,
# compensation kind, the estimates it uses, when the loop first switched and how often.
W_ACTIVE, W_WHEEL, W_CLASS, W_COMP, W_GAMMA, W_VOLT, W_TIME, W_COUNT = range(8)
# The "after" and effort sums of a run: squared error and span after t_after, largest error after, saturated time
# and saturated time after, peak voltage, control effort.
A_SUM, A_SPAN, A_MAX, A_SAT, A_SAT_AFTER, A_PEAK, A_EFFORT = range(7)


@njit(**_JIT)
def _switch_state():  # pragma: no cover - compiled
    """A run's switch state before any switch: nominal control, no wheel, no class."""
    sw = np.zeros(8)
    sw[W_WHEEL], sw[W_CLASS], sw[W_GAMMA], sw[W_TIME] = -1.0, -1.0, 1.0, np.nan
    return sw


@njit(**_JIT)
def _on_estimate(code, ds, sw, va_ready, stop, body_B, ghat, xd, tk, N):  # pragma: no cover - compiled
    """The switch on an estimate naming one wheel (``code`` 2) or a refit of it (3): to the certified virtual
    actuator of that wheel and class (``x_D`` restarts when it is another), or with ``stop`` to 0 V where the bank
    has none; the detector re-armed where no reconfiguration is needed. Returns the hiding matrix ``N``."""
    if not (code == 2 or code == 3) or sw[W_CLASS] == _STOP:
        return N
    j = int(ds[S_WHEEL])
    g = ds[S_GAMMA]
    new_cls, g_use, new_comp = _bank_class(int(ds[S_KIND]), g)
    if new_cls < 0:  # no reconfiguration needed (whichever wheel it names): re-arm after a first estimate
        if code == 2:
            keep0, keep1, keep2 = ds[S_ALARMS], ds[S_DECISIONS], ds[S_MAXSTAT]
            ds[:] = 0.0
            ds[S_ALARMS], ds[S_DECISIONS], ds[S_MAXSTAT] = keep0, keep1, keep2
        return N
    if not isolated(ds):  # the windows do not name one wheel: no switch until a refit does
        return N
    if va_ready[j, new_cls]:
        if not (sw[W_ACTIVE] > 0.0 and j == int(sw[W_WHEEL]) and new_cls == int(sw[W_CLASS])):
            for i in range(6):  # another virtual actuator: x_D restarts
                xd[i] = 0.0
            if sw[W_ACTIVE] == 0.0:
                sw[W_TIME] = tk
            sw[W_COUNT] += 1.0
        # the same one: its estimates (gamma, the stuck voltage) refreshed, x_D goes on
        sw[W_ACTIVE], sw[W_WHEEL], sw[W_CLASS], sw[W_COMP] = 1.0, j, new_cls, new_comp
        sw[W_GAMMA], sw[W_VOLT] = g, ds[S_VOLT]
        for i in range(ghat.shape[0]):
            ghat[i] = 1.0
        ghat[j] = g_use
        return _hiding_matrix(body_B, j, g_use)
    if stop:  # a fault the bank cannot hide: 0 V on every wheel from now on
        if sw[W_ACTIVE] == 0.0:
            sw[W_TIME] = tk
        sw[W_ACTIVE], sw[W_WHEEL], sw[W_CLASS] = 1.0, j, _STOP
        sw[W_COUNT] += 1.0
    return N


@njit(**_JIT)
def _hidden_input(N, uc, cj, wheel, vin):  # pragma: no cover - compiled
    """``vin = N (u_c - c)``, ``c`` the compensation ``cj`` on the faulty wheel only."""
    n = vin.shape[0]
    for i in range(n):
        acc = 0.0
        for l in range(n):
            acc += N[i, l] * (uc[l] - (cj if l == wheel else 0.0))
        vin[i] = acc


@njit(**_JIT)
def _gap_input(uc, ghat, u, cj, wheel, win):  # pragma: no cover - compiled
    """The input of ``x_D``: ``w = u_c - diag(ghat) u - c`` (what the virtual robot gets that the real one does not)."""
    for l in range(win.shape[0]):
        win[l] = uc[l] - ghat[l] * u[l]
    win[wheel] -= cj


@njit(**_JIT, inline="always")
def _sample_head(acc, desired_pos, k, n, dt, t_after, q, qm, noisy, rng_state, std):  # pragma: no cover - compiled
    """Sample ``k``'s tracking errors, its share of the "after" metrics (the last sample spans no interval) and its
    measurement ``qm`` (the noise stream of every loop); returns the errors and the stream's state."""
    e_pos, e_head = tracking_errors(desired_pos, k, q)
    if k * dt >= t_after:
        if e_pos > acc[A_MAX]:
            acc[A_MAX] = e_pos
        if k < n - 1:
            acc[A_SUM] += dt * e_pos * e_pos
            acc[A_SPAN] += dt
    return e_pos, e_head, measure(q, qm, noisy, rng_state, std)


@njit(**_JIT, inline="always")
def _interval(acc, dt, power, sat, after):  # pragma: no cover - compiled
    """An interval's effort and saturated time."""
    acc[A_EFFORT] += dt * power
    if sat:
        acc[A_SAT] += dt
        if after:
            acc[A_SAT_AFTER] += dt


@njit(**_JIT)
def _run_one(r, ctl, runs, ftc, out, out_det):  # pragma: no cover - compiled
    """Run ``r`` of a fault-tolerant batch (:func:`omnilpv.sim.kernels.run_parallel`): noise, faulty plant,
    controller, detector, the switch."""
    coef, box_lo, box_hi, offset, gains = ctl.coef, ctl.box_lo, ctl.box_hi, ctl.offset, ctl.gains
    va_gains, va_ready, body_B, det_cfg, ftc_on = ftc.va_gains, ftc.va_ready, ftc.body_B, ftc.det_cfg, ftc.ftc_on
    t_after = ftc.t_after[r]
    dt, desired, desired_pos = runs.dt, runs.desired, runs.desired_pos
    n = desired.shape[0]
    kappa, dlev = det_cfg[C_KAPPA], det_cfg[C_D]
    q, qr, qm, delay, history, ua, noisy, rng_state = run_start(r, runs)
    std = runs.noise_std[r]
    qm_prev = q.copy()
    ur, uc, u, u_prev = np.empty(4), np.empty(4), np.empty(4), np.zeros(4)
    vin, win, ghat = np.empty(4), np.empty(4), np.ones(4)
    xd, qrv, qv, tmp = np.zeros(6), np.empty(6), np.empty(6), np.empty(6)
    lev, ue = np.zeros(4), np.empty(4)
    ds = np.zeros(DET_STATE_SIZE)
    dw = detector_ring(det_cfg)
    N = np.eye(4)
    sw = _switch_state()
    acc = np.zeros(7)
    fr = runs.faults[r]
    pc = runs.plant_coefs[r]
    e_pos = e_head = 0.0
    status = 0
    for k in range(n):
        tk = k * dt
        if not (finite6(q) and finite6(qr) and finite6(xd)):
            status = 1
            break
        e_pos, e_head, rng_state = _sample_head(acc, desired_pos, k, n, dt, t_after, q, qm, noisy, rng_state, std)
        if k > 0:
            code = detector_update(det_cfg, coef, ds, dw, qm_prev, u_prev, qm, tk, tmp)
            if ftc_on:
                N = _on_estimate(code, ds, sw, va_ready, ftc.stop, body_B, ghat, xd, tk, N)
        cls = int(sw[W_CLASS])
        active = sw[W_ACTIVE] > 0.0 and cls != _STOP
        wheel = int(sw[W_WHEEL])
        if active:
            for i in range(6):
                qrv[i] = qr[i] - xd[i]
                qv[i] = qm[i] + xd[i]
        # one call site for both modes: the nominal controller on the virtual error (into u_c) or on
        # the robot's own (straight into u)
        sat, s, c, omega, front, normal, sgn_w = controller_step(
            coef, box_lo, box_hi, offset, gains, desired[k], qm, qrv if active else qr, ur, uc if active else u
        )
        if active:
            if sw[W_COMP] == 2.0:
                cj = sw[W_VOLT]
            elif sw[W_COMP] == 1.0:
                cj = (1.0 - abs(sw[W_GAMMA])) * kappa * _wheel_speed(wheel, s, c, qm, dlev)
            else:
                cj = 0.0
            _hidden_input(N, uc, cj, wheel, vin)
            sat = _control_call(coef, box_lo, box_hi, offset, va_gains[wheel, cls], s, c, qm, qv, vin, u)
            _gap_input(uc, ghat, u, cj, wheel, win)
        elif cls == _STOP:
            u[:] = 0.0
            sat = False
        # the input delay: the plant gets the voltages of `delay` samples ago (zero before the first
        # arrives), as in simulate_batch; the detector is given those it got
        delay_line(history, k, delay, u, ua)
        record_sample(out, r, k, runs.record_every, q, qr, ua, ur, sat)
        for j in range(4):
            acc[A_PEAK] = max(acc[A_PEAK], abs(ua[j]))
            u_prev[j] = ua[j]
        for i in range(6):
            qm_prev[i] = qm[i]
        if k < n - 1:
            _interval(acc, dt, voltage_power(ua), sat, tk >= t_after)
            rk4_held(coef, qr, ur, dt, s, c, omega, front, normal, sgn_w)
            if active:
                rk4_held(coef, xd, win, dt, s, c, omega, 0.0, 0.0, 0.0)
            plant_step(pc, q, ua, dt, s, c, not noisy, fr, tk, lev, ue)  # compiled once, called
    _ftc_outputs(out.metrics[r], out_det[r], ds, sw, acc, e_pos, e_head, status)


@njit(**_JIT)
def _ftc_outputs(m, det, ds, sw, acc, e_pos, e_head, status):  # pragma: no cover - compiled
    """A fault-tolerant run's :data:`FTC_METRICS` into ``m`` and its :data:`DETECTION_COLUMNS` into ``det``."""
    active = sw[W_ACTIVE] > 0.0
    m[0] = e_pos
    m[1] = e_head
    m[2] = math.sqrt(acc[A_SUM] / acc[A_SPAN]) if acc[A_SPAN] > 0.0 else np.nan
    m[3] = acc[A_MAX]
    m[4] = acc[A_SAT]
    m[5] = acc[A_SAT_AFTER]
    m[6] = acc[A_PEAK]
    m[7] = acc[A_EFFORT]
    m[8] = status
    det[0] = ds[S_DETECTED] if not active else 1.0
    det[1] = ds[S_TDET] if (ds[S_DETECTED] > 0.0 or active) else np.inf
    det[2] = ds[S_WHEEL] if ds[S_KIND] > 0.0 else -1.0
    det[3] = ds[S_KIND]
    det[4] = ds[S_GAMMA] if ds[S_KIND] > 0.0 else np.nan
    det[5] = ds[S_VOLT] if ds[S_KIND] == 2.0 else np.nan
    det[6] = sw[W_TIME]
    det[7] = sw[W_CLASS] if active else -1.0
    det[8] = ds[S_ALARMS]
    det[9] = ds[S_DECISIONS]
    det[10] = ds[S_MAXSTAT]
    det[11] = sw[W_COUNT]
    det[12] = 1.0 if ds[S_KIND] > 0.0 and isolated(ds) else 0.0  # the estimate names one wheel


#: The fault-tolerant part of the loop of any base: the bank's gains ``va_gains[wheel, class]`` (each as the rows of
#: ``BaseControl.gains``) and which are certified, the wheels' back-EMF voltages per body twist ``kappa_j G[:, j]``
#: (3, N), the detector's settings, whether to switch, whether to stop, and per run the start of the "after" metrics.
BaseFTCArrays = namedtuple("BaseFTCArrays", ["va_gains", "va_ready", "rimk", "det_cfg", "ftc_on", "stop", "t_after"])


@njit(**_JIT)
def _base_va_law(ctl, gains, nw, heading, s, c, L, th, gam, K, xd, vin, u):  # pragma: no cover - compiled
    """The virtual actuator's law on a base: ``u = sat(vin - K_va x_D)``, ``K_va`` scheduled as the nominal gain."""
    base_gain(ctl, gains, nw, heading, s, c, L, th, gam, K)
    return base_feedback(K, nw, ctl.model[12], xd[0], xd[1], xd[2], xd[3], xd[4], xd[5], vin, u)


@njit(**_JIT)
def _run_base_one(r, ctl, runs, ftc, out, out_det):  # pragma: no cover - compiled
    """Run ``r`` of a fault-tolerant batch on a base of its own: the loop of :func:`_run_one` with the base's
    controller (:func:`~omnilpv.sim.base_kernels.base_controller`), detector
    (:func:`~omnilpv.fault.detection.base_detector_update`), plant and held model, on ``N`` wheels."""
    va_gains, va_ready, rimk, det_cfg, ftc_on = ftc.va_gains, ftc.va_ready, ftc.rimk, ftc.det_cfg, ftc.ftc_on
    t_after = ftc.t_after[r]
    dt, desired, desired_pos = runs.dt, runs.desired, runs.desired_pos
    n = desired.shape[0]
    Bb = ctl.Bb
    nw = Bb.shape[1]
    q, qr, qm, delay, history, ua, noisy, rng_state, pr, fr, lev, faulty = base_run_start(r, runs, nw)
    std = runs.noise_std[r]
    qm_prev = q.copy()
    ur, uc, u, u_prev = np.empty(nw), np.empty(nw), np.empty(nw), np.zeros(nw)
    vin, win, ghat = np.empty(nw), np.empty(nw), np.ones(nw)
    xd, qrv, qr_rec, tmp = np.zeros(6), np.empty(6), np.empty(6), np.empty(6)
    L, f, Ld, fd = np.empty((3, 3)), np.empty(3), np.empty((3, 3)), np.empty(3)
    th = np.empty(5)
    gam = np.empty(ctl.gains.shape[1] // (6 * nw))
    K = np.empty(6 * nw)
    d = np.empty(7)
    d[6] = dt
    ds = np.zeros(DET_STATE_SIZE)
    dw = detector_ring(det_cfg)
    N = np.eye(nw)
    sw = _switch_state()
    acc = np.zeros(7)
    e_pos = e_head = 0.0
    status = 0
    for k in range(n):
        tk = k * dt
        if not (finite6(q) and finite6(qr) and finite6(xd)):
            status = 1
            break
        e_pos, e_head, rng_state = _sample_head(acc, desired_pos, k, n, dt, t_after, q, qm, noisy, rng_state, std)
        if k > 0:
            code = base_detector_update(det_cfg, ctl.model, Bb, rimk, ds, dw, qm_prev, u_prev, qm, tk, tmp, Ld, fd)
            if ftc_on:
                N = _on_estimate(code, ds, sw, va_ready, ftc.stop, Bb, ghat, xd, tk, N)
        cls = int(sw[W_CLASS])
        active = sw[W_ACTIVE] > 0.0 and cls != _STOP
        wheel = int(sw[W_WHEEL])
        for i in range(6):
            d[i] = desired[k, i]
            qrv[i] = qr[i] - xd[i] if active else qr[i]
            qr_rec[i] = qr[i]
        s, c = math.sin(qm[4]), math.cos(qm[4])
        # the nominal controller on the virtual error (into u_c) or on the robot's own (into u); it advances the
        # reference it is given one sample on the held model, which L and f keep
        sat = base_controller(ctl, nw, d, s, c, qm, qrv, ur, uc if active else u, L, f, th, gam, K)
        if not active:
            for i in range(6):
                qr[i] = qrv[i]
        else:
            reference_step(L, f, qr, dt)  # the reference itself, on the same held model
            if sw[W_COMP] == 2.0:
                cj = sw[W_VOLT]
            elif sw[W_COMP] == 1.0:
                front, normal = c * qm[1] + s * qm[3], -s * qm[1] + c * qm[3]
                rim = rimk[0, wheel] * front + rimk[1, wheel] * normal + rimk[2, wheel] * qm[5]
                cj = (1.0 - abs(sw[W_GAMMA])) * rim
            else:
                cj = 0.0
            _hidden_input(N, uc, cj, wheel, vin)
            sat = _base_va_law(ctl, va_gains[wheel, cls], nw, qm[4], s, c, L, th, gam, K, xd, vin, u)
            _gap_input(uc, ghat, u, cj, wheel, win)
        if cls == _STOP:
            u[:] = 0.0
            sat = False
        # the input delay: the plant gets the voltages of `delay` samples ago (zero before the first arrives)
        delay_line(history, k, delay, u, ua)
        record_sample(out, r, k, runs.record_every, q, qr_rec, ua, ur, sat)
        power = 0.0
        for j in range(nw):
            acc[A_PEAK] = max(acc[A_PEAK], abs(ua[j]))
            power += ua[j] * ua[j]
            u_prev[j] = ua[j]
        for i in range(6):
            qm_prev[i] = qm[i]
        if k < n - 1:
            _interval(acc, dt, power, sat, tk >= t_after)
            if active:  # x_D' = L x_D + T Bb w: the held model, no Coulomb term
                e0 = e1 = e2 = 0.0
                for j in range(nw):
                    e0 += Bb[0, j] * win[j]
                    e1 += Bb[1, j] * win[j]
                    e2 += Bb[2, j] * win[j]
                fd[0], fd[1], fd[2] = c * e0 - s * e1, s * e0 + c * e1, e2
                reference_step(L, fd, xd, dt)
            if faulty and fault_levels(fr, tk, lev):
                base_rk4(pr, nw, q, ua, dt, s, c, not noisy, fr, lev)
            else:
                base_rk4(pr, nw, q, ua, dt, s, c, not noisy)
    _ftc_outputs(out.metrics[r], out_det[r], ds, sw, acc, e_pos, e_head, status)


#: Old name of the FTC runs' result type: they are :class:`omnilpv.sim.runs.BatchResult` like every batch.
FTCBatchResult = BatchResult


@dataclass(frozen=True, eq=False)
class FTC:
    """Fault-tolerant control for ``simulate(..., ftc=FTC(bank))`` and ``simulate_batch(..., ftc=...)``.

    Parameters
    ----------
    bank
        Certified virtual actuators by ``(wheel, class)`` (:func:`omnilpv.control.virtual_actuator_bank`);
        ``None``: the nominal controller throughout (the detector still runs).
    detector
        The detector's settings (:class:`~omnilpv.fault.detection.DetectorConfig`; its defaults when None).
    reconfigure
        Switch to the bank's virtual actuators once a fault is isolated (``False``: detect only).
    stop
        Once a fault is isolated that no certified actuator of the bank hides (a lost wheel of three, say),
        command 0 V on every wheel from then on (the plant gets them after the input delay): a safe stop
        (``va_class`` "stop"). ``False``: the nominal controller goes on.
    metrics_after
        Time [s] from which the "after" metrics count: one for all runs or one per run; by default
        each run's first fault onset (0 without a fault).

    Notes
    -----
    The result's ``metrics`` hold :data:`FTC_METRICS`, its ``detection`` :data:`DETECTION_COLUMNS`
    (``kind`` as names of :data:`omnilpv.fault.detection.KIND_NAMES`, ``va_class`` the bank class
    switched to, ``""`` for none). An input delay acts on the plant and the detector is given the
    voltages the plant got; the virtual actuators are the ones designed without delay.
    """

    bank: Mapping[tuple[int, str], VirtualActuator] | None = None
    detector: DetectorConfig | None = None
    reconfigure: bool = True
    metrics_after: float | Sequence[float] | np.ndarray | None = None
    stop: bool = False

    def __post_init__(self) -> None:
        if self.detector is not None and not isinstance(self.detector, DetectorConfig):
            raise ConfigError(f"ftc.detector must be a DetectorConfig, got {type(self.detector).__name__}")
        if not isinstance(self.reconfigure, bool):
            raise ConfigError(f"ftc.reconfigure must be True or False, got {self.reconfigure!r}")
        if not isinstance(self.stop, bool):
            raise ConfigError(f"ftc.stop must be True or False, got {self.stop!r}")
        if self.stop and not self.reconfigure:
            raise ConfigError("ftc.stop needs reconfigure=True: a stop reconfigures the loop (0 V on every wheel)")

    def run_batch(self, design: Design, runs: Runs) -> BatchResult:
        """Every run of ``runs`` with the detector and, when ``reconfigure``, the switch (the FTC kernel)."""
        if runs.substeps != 1:
            raise ConfigError(
                f"substeps must be 1 with ftc (the FTC loop steps the plant once per sample), got {runs.substeps}"
            )
        refuse_timing_with_ftc(runs)  # the loop assumes the ideal hardware
        n, n_rec = runs.n_runs, runs.n_rec
        detector = DetectorConfig() if self.detector is None else self.detector
        if self.metrics_after is None:
            after = np.array([min((f.time for f in fs), default=0.0) for fs in runs.faults])
        else:
            try:
                after = np.array(np.broadcast_to(np.asarray(self.metrics_after, dtype=float), (n,)))
            except (TypeError, ValueError):
                after = np.full(n, np.nan)
            if np.any(np.isnan(after)):
                raise ConfigError(f"ftc.metrics_after must be a time [s] or {n} of them, got {self.metrics_after!r}")
        switch = bool(self.reconfigure and (self.bank or self.stop))
        va_gains, va_ready = _bank_arrays(design, self.bank if self.reconfigure else None)
        det_cfg = kernel_array(detector_config_array(detector, design.params, runs.rate, refit=True))
        nw = design.params.n_wheels
        out_metrics = np.zeros((n, len(FTC_METRICS)))
        out_det = np.zeros((n, len(DETECTION_COLUMNS)))
        out_q, out_qr = np.zeros((n, n_rec, 6)), np.zeros((n, n_rec, 6))
        out_u, out_ur = np.zeros((n, n_rec, nw)), np.zeros((n, n_rec, nw))
        out_sat = np.zeros((n, n_rec), dtype=np.bool_)
        records = RunRecords(out_metrics, out_q, out_qr, out_u, out_ur, out_sat)
        if is_paper_model(design.params):
            body_B = kernel_array(body_input_matrix(design.coefficients))
            ftc = FTCArrays(kernel_array(va_gains), va_ready, body_B, det_cfg, switch, self.stop, kernel_array(after))
            run_parallel(_run_one, control_arrays(design), run_arrays(runs), ftc, records, out_det)
        else:  # a base of its own: its controller, detector and plant rows; each bank entry as BaseControl.gains
            rows = va_gains.reshape(nw, len(BANK_ORDER), design.gains.shape[0], -1)
            rimk = detector_model(design.params)[2]
            ftc_base = BaseFTCArrays(
                kernel_array(rows), va_ready, kernel_array(rimk), det_cfg, switch, self.stop, kernel_array(after)
            )
            arrays = run_arrays(runs)._replace(plant_coefs=base_plant_rows(runs.plants))
            run_parallel(_run_base_one, base_control_arrays(design), arrays, ftc_base, records, out_det)
        metrics = {name: out_metrics[:, i].copy() for i, name in enumerate(FTC_METRICS)}
        detection: dict[str, np.ndarray] = {name: out_det[:, i].copy() for i, name in enumerate(DETECTION_COLUMNS)}
        detection["kind"] = np.array([KIND_NAMES[int(v)] for v in detection["kind"]])
        classes = (*BANK_ORDER, "stop")
        detection["va_class"] = np.array([classes[int(v)] if v >= 0 else "" for v in detection["va_class"]])
        detection["detected"] = detection["detected"] > 0
        detection["isolated"] = detection["isolated"] > 0
        detection["wheel"] = detection["wheel"].astype(int)
        return BatchResult(
            runs.t_recorded,
            out_q,
            out_qr,
            out_u,
            out_ur,
            runs.desired_recorded,
            out_sat,
            metrics,
            runs.rate,
            "compiled",
            detection,
        )


def _bank_arrays(design: Design, bank: Mapping[tuple[int, str], VirtualActuator] | None) -> tuple[np.ndarray, ...]:
    nw = design.params.n_wheels
    shape = (nw, len(BANK_ORDER)) + design.gains.shape
    gains = np.zeros(shape)
    ready = np.zeros((nw, len(BANK_ORDER)), dtype=np.bool_)
    for (wheel, kind), va in (bank or {}).items():
        if (
            kind not in BANK_ORDER
            or not isinstance(va, VirtualActuator)
            or isinstance(wheel, bool)
            or not isinstance(wheel, (int, np.integer))
            or va.wheel != wheel
            or not 0 <= wheel < nw
        ):
            raise ConfigError(
                f"bank entry {(wheel, kind)!r} must be a VirtualActuator of that wheel, kind among "
                f"{', '.join(BANK_ORDER)}, wheel 0 to {nw - 1}"
            )
        if tuple(va.gamma) != VA_KINDS[kind] or va.gains.shape != design.gains.shape or not va.loop.get("passed"):
            raise ConfigError(f"bank entry {(wheel, kind)!r} was not certified for this design and class")
        gains[wheel, BANK_ORDER.index(kind)] = va.gains
        ready[wheel, BANK_ORDER.index(kind)] = True
    return gains, ready


def simulate_ftc_batch(
    design: Design,
    bank: Mapping[tuple[int, str], VirtualActuator] | None,
    trajectory: Trajectory | None = None,
    *,
    faults: Sequence[Sequence[WheelFault] | WheelFault | None],
    params: Sequence[RobotParams] | None = None,
    duration: float = 20.0,
    rate: float = 1000.0,
    noise_std: np.ndarray | None = None,
    seeds: np.ndarray | None = None,
    detector: DetectorConfig | None = None,
    ftc: bool = True,
    metrics_after: np.ndarray | None = None,
    record_rate: float | None = None,
    initial_states: np.ndarray | None = None,
    delays: np.ndarray | None = None,
) -> BatchResult:
    """Deprecated: ``simulate_batch(design, trajectory, faults=..., ftc=FTC(bank, ...))`` (same numbers)."""
    warnings.warn(
        "simulate_ftc_batch is deprecated; use omnilpv.simulate_batch(..., ftc=omnilpv.fault.ftc.FTC(bank, ...))",
        DeprecationWarning,
        stacklevel=2,
    )
    return simulate_batch(
        design,
        trajectory,
        faults=faults,
        plant=params,
        duration=duration,
        rate=rate,
        noise_std=noise_std,
        seed=0 if seeds is None else seeds,
        record_rate=record_rate,
        initial_state=initial_states,
        delay=0 if delays is None else delays,
        ftc=FTC(bank, detector=detector, reconfigure=ftc, metrics_after=metrics_after),
    )
