"""Fault detection, isolation and estimation from the measured state and the applied voltages: the residual of the
nominal model's velocity increment in the robot's frame, summed over windows and tested against a chi-square
threshold of a stated false-alarm rate, then the wheel and the fault kind (effectiveness, stuck, reversed) fitted
to the windows that follow; the per-sample update is one numba function shared by :func:`detect` and the
fault-tolerant loop (derivation: docs/theory/fault-tolerance.md, "Detection, isolation and estimation").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit
from scipy.special import chdtri, chndtrinc

from ..control.design import is_paper_model
from ..errors import ConfigError
from ..robot.geometry import MAX_WHEELS
from ..robot.model import base_model
from ..robot.params import RobotParams
from ..robot.wheel_faults import back_emf_constant, back_emf_constants
from ..sim.base_kernels import reference_step, velocity_block
from ..sim.kernels import rk4_held
from ..validate import number
from ._cache import drop_stale

_PACKAGE = Path(__file__).resolve().parents[1]
drop_stale(
    __file__,
    tuple(str(_PACKAGE / name) for name in ("sim/kernels.py", "sim/base_kernels.py", "robot/model.py")),
)

__all__ = [
    "DetectorConfig",
    "Detection",
    "detect",
    "KIND_NAMES",
    "detector_config_array",
    "detector_ring",
    "isolated",
    "detector_model",
    "base_detector_update",
    "DET_STATE_SIZE",
    "detectable_load",
]

_COMPILE = dict(cache=True, error_model="numpy")

#: Fault kinds the estimator tells apart (index = code in the kernels).
KIND_NAMES = ("none", "effectiveness", "stuck", "reversed")

# layout of the configuration array
(
    C_DT,
    C_WINDOW,
    C_THRESHOLD,
    C_SV,
    C_SW,
    C_STH,
    C_KSIG,
    C_NEST,
    C_KAPPA,
    C_D,
    C_UNC,
    C_LATCH,
    C_FIT,
    C_MAXWIN,
    C_REEST,
    C_FIT2,
) = range(16)
N_CFG = 16
# layout of the state array: the window's sums first (cleared when it closes), one slot per wheel up to MAX_WHEELS
S_COUNT, S_SUM = 0, 1  # sums 1..3
S_VAR = 4  # 4..6
S_BIAS = 7  # 7..9
S_U = 10  # 10 .. 10 + MAX_WHEELS - 1
S_KW = S_U + MAX_WHEELS
S_DETECTED = S_KW + MAX_WHEELS
S_TDET, S_NWIN, S_DONE, S_WHEEL, S_KIND, S_GAMMA, S_VOLT = range(S_DETECTED + 1, S_DETECTED + 8)
S_MAXSTAT, S_ALARMS, S_DECISIONS, S_TEST = range(S_DETECTED + 8, S_DETECTED + 12)
S_ROUND, S_NPOST = S_DETECTED + 12, S_DETECTED + 13  # refits done after the first estimate; windows since the last
S_CAND = S_DETECTED + 14  # the wheels the estimate cannot tell apart, as a bit mask (one bit: isolated)
DET_STATE_SIZE = S_DETECTED + 15
# columns of a stored window: mean residual (3), effective sigma (3), mean u (N), mean back-EMF voltage (N)
W_U = 6
W_KW = W_U + MAX_WHEELS
W_COLS = W_KW + MAX_WHEELS
# body-frame columns of the ring's wheels over b: (front, normal)
#: How much better (in weighted squares) "stuck" must fit than the other hypotheses.
_STUCK_MARGIN = 10.83
_FN = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the residual detector.

    Parameters
    ----------
    noise_std
        Standard deviations of the measured ``(x, vx, y, vy, theta, omega)`` (the noise model).
        Zero noise is allowed only with a positive ``floor``.
    false_alarm_rate
        ``alpha``: probability of an alarm in one fault-free window (one decision).
    window
        Samples per decision.
    n_estimate
        Windows after the first alarm used to isolate and estimate: the last ``n_estimate``
        windows, once the best hypothesis fits them (weighted squares below the chi-square
        0.999 quantile: a fault still ramping in does not), or after ``max_windows``.
    max_windows
        Most windows after the alarm before the estimate is taken as it is.
    coulomb_sigmas
        A velocity component within this many noise deviations of zero has an unknown Coulomb sign.
    model_uncertainty
        Relative uncertainty of every predicted term (the plant's parameters against the design's).
    floor
        Smallest standard deviation of a measured velocity [m/s, rad/s] (rounding, unmodelled effects).
    refits
        In the fault-tolerant loop (:mod:`omnilpv.fault.ftc`), after the first estimate: every
        ``n_estimate`` windows the isolation and estimate are refitted over the last
        ``2 n_estimate`` windows, at most ``refits`` times (0: never). The first refit spans the
        switch to the virtual actuator, which changes the faulty wheel's command: a stuck wheel
        (its voltage independent of the command) then no longer looks like a weakened or
        reversed one, as it can while the command barely moves; a fault that was still ramping
        in is re-estimated at its full size.
    """

    noise_std: tuple[float, ...] = (0.002, 0.01, 0.002, 0.01, 0.005, 0.02)
    false_alarm_rate: float = 1e-6
    window: int = 50
    n_estimate: int = 4
    max_windows: int = 30
    coulomb_sigmas: float = 5.0
    model_uncertainty: float = 0.0
    floor: float = 1e-4
    refits: int = 8

    def __post_init__(self) -> None:
        std = np.asarray(self.noise_std, dtype=float)
        if std.shape != (6,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ConfigError(f"detector noise_std must be 6 standard deviations >= 0, got {self.noise_std!r}")
        object.__setattr__(self, "noise_std", tuple(float(v) for v in std))
        number("detector false_alarm_rate", self.false_alarm_rate, minimum=0.0, exclusive=True, maximum=0.5)
        for name in ("window", "n_estimate", "max_windows"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 100_000:
                raise ConfigError(f"detector {name} must be an integer >= 1, got {v!r}")
        if (
            isinstance(self.refits, bool)
            or not isinstance(self.refits, (int, np.integer))
            or not 0 <= self.refits <= 100_000
        ):
            raise ConfigError(f"detector refits must be an integer >= 0, got {self.refits!r}")
        number("detector coulomb_sigmas", self.coulomb_sigmas, minimum=0.0)
        number("detector model_uncertainty", self.model_uncertainty, minimum=0.0, maximum=1.0)
        number("detector floor", self.floor, minimum=0.0, exclusive=True, unit="(m/s or rad/s)")

    @property
    def threshold(self) -> float:
        """The chi-square (3 degrees of freedom) quantile ``1 - alpha`` a window's statistic is held to."""
        return float(chdtri(3, self.false_alarm_rate))


def detectable_load(
    config: DetectorConfig, params: RobotParams, *, rate: float = 1000.0, power: float = 0.999
) -> float:
    """Armature voltage [V] a lost wheel must carry for one window to raise the alarm with probability ``power``.

    A lost wheel takes away its armature voltage ``a = u_j - kappa w_j`` (its current times R),
    whatever it is. Every wheel drives the rotation with ``b3``, so over a window of ``T =
    window / rate`` the rotation channel's residual sum gains ``b3 a T``, against the noise of
    the window's two end samples, ``sigma^2 = 2 sigma_omega^2`` (plus the prediction noise
    accumulated inside, ``window (dt A33 sigma_omega)^2``). The window's statistic is then
    non-central chi-square(3) with ``lambda >= (b3 a T / sigma)^2``; the alarm is raised with
    probability ``power`` once ``lambda`` reaches the non-centrality at which the chi-square
    threshold of ``alpha`` is crossed that often. The answer holds where the rotation channel
    has no bound active (``|omega|`` beyond ``coulomb_sigmas`` noise deviations,
    ``model_uncertainty = 0``); the translational channels only add to ``lambda``.

    On any other base wheel ``j`` drives the rotation with ``Bb[2, j]``, and the answer is the
    largest over the wheels (``inf`` where one has no lever arm); the rotation channel's noise
    inside the window is ``dt^2 (P20^2 sv^2 + P21^2 sv^2 + P22^2 sw^2)`` per sample
    (:func:`base_detector_update`), which holds as stated where the rotation is decoupled from the
    translation (``P[2, :2] = 0``, any base at equal angles) and otherwise at low speed. There the
    rotation channel's bound is inactive where ``|omega| > coulomb_sigmas sigma_w + dt |omega'|``
    (the band also covers a sign that can change within the step).

    Hence the stated delay, conditional on the load: a lost wheel whose mean armature voltage
    over the first whole window after the onset is at least this is detected when that window
    closes, at most two windows after the onset, with probability at least ``power``.
    """
    if not isinstance(config, DetectorConfig):
        raise ConfigError(f"detectable_load: config must be a DetectorConfig, got {type(config).__name__}")
    if not isinstance(params, RobotParams):
        raise ConfigError(f"detectable_load: params must be RobotParams, got {type(params).__name__}")
    power = number("power", power, minimum=0.0, exclusive=True, maximum=1.0)
    rate = number("rate", rate, minimum=0.0, exclusive=True, unit="Hz")
    dt = 1.0 / rate
    sw = max(config.noise_std[5], config.floor)
    lam = float(chndtrinc(config.threshold, 3, 1.0 - power))
    if is_paper_model(params):
        co = params.coefficients()
        sigma = math.sqrt(2.0 * sw * sw + config.window * (dt * co.A33 * sw) ** 2)
        return math.sqrt(lam) * sigma / (co.b3 * config.window * dt)
    sv = max(config.noise_std[1], config.noise_std[3], config.floor)
    model = base_model(params)
    (p0, p1, p2) = model.P[2]
    sigma = math.sqrt(2.0 * sw * sw + config.window * dt * dt * ((p0 * p0 + p1 * p1) * sv * sv + p2 * p2 * sw * sw))
    lever = float(np.min(np.abs(model.Bb[2])))
    return math.inf if lever == 0.0 else math.sqrt(lam) * sigma / (lever * config.window * dt)


def detector_config_array(
    cfg: DetectorConfig, params: RobotParams, rate: float, *, latch: bool = True, refit: bool = False
) -> np.ndarray:
    """The detector's settings as the float array of the kernels (``refit``: with ``cfg.refits``, the FTC loop's)."""
    std = np.asarray(cfg.noise_std)
    out = np.zeros(N_CFG)
    out[C_DT] = 1.0 / rate
    out[C_WINDOW] = cfg.window
    out[C_THRESHOLD] = cfg.threshold
    out[C_SV] = max(std[1], std[3], cfg.floor)
    out[C_SW] = max(std[5], cfg.floor)
    out[C_STH] = std[4]
    out[C_KSIG] = cfg.coulomb_sigmas
    out[C_NEST] = cfg.n_estimate
    out[C_KAPPA] = back_emf_constant(params)
    out[C_D] = params.d
    out[C_UNC] = cfg.model_uncertainty
    out[C_LATCH] = 1.0 if latch else 0.0
    out[C_FIT] = float(chdtri(max(cfg.n_estimate - 1, 1), 1e-3))
    out[C_MAXWIN] = max(cfg.max_windows, cfg.n_estimate)
    out[C_REEST] = cfg.refits if refit else 0
    out[C_FIT2] = float(chdtri(2 * cfg.n_estimate - 1, 1e-3))
    return out


@njit(**_COMPILE)
def detector_ring(cfg):  # pragma: no cover - compiled
    """The ring of stored windows :func:`detector_update` fills: the last ``2 n_estimate`` of them."""
    return np.zeros((2 * max(int(cfg[C_NEST]), 1), W_COLS))


@njit(**_COMPILE, inline="always")
def _dead_sign(v, band):
    if abs(v) <= band:
        return 0.0
    return 1.0 if v > 0.0 else -1.0


@njit(**_COMPILE)
def detector_update(cfg, coef, ds, dw, qm0, u0, qm1, t1, tmp):
    """One interval of the paper's ring's detector: ``qm0`` measured at ``t_{k-1}``, ``u0`` applied over it, ``qm1``
    at ``t1``.

    Returns 0, or 1 when this interval closed a window that raised the first alarm, or 2
    when it completed the estimate (``ds[S_WHEEL]``, ``ds[S_KIND]``, ``ds[S_GAMMA]``, ``ds[S_VOLT]``),
    or 3 when a refit (``cfg[C_REEST]`` of them) replaced it. ``dw``: :func:`detector_ring`.
    """
    if ds[S_DONE] > 0.0 and ds[S_ROUND] >= cfg[C_REEST]:
        return 0
    dt = cfg[C_DT]
    sv, sw, sth = cfg[C_SV], cfg[C_SW], cfg[C_STH]
    ksig, kappa, d, unc = cfg[C_KSIG], cfg[C_KAPPA], cfg[C_D], cfg[C_UNC]
    A11, A22, A33, b, b3, K11, K22, K33 = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5], coef[6], coef[7]
    th, vx, vy, w = qm0[4], qm0[1], qm0[3], qm0[5]
    s, c = math.sin(th), math.cos(th)
    vf, vn = c * vx + s * vy, -s * vx + c * vy
    front, normal, sgn_w = _dead_sign(vf, ksig * sv), _dead_sign(vn, ksig * sv), _dead_sign(w, ksig * sw)
    for i in range(6):
        tmp[i] = qm0[i]
    rk4_held(coef, tmp, u0, dt, s, c, w, front, normal, sgn_w)  # the predicted state at t1
    rx, ry, rw = qm1[1] - tmp[1], qm1[3] - tmp[3], qm1[5] - tmp[5]
    ds[S_SUM] += c * rx + s * ry
    ds[S_SUM + 1] += -s * rx + c * ry
    ds[S_SUM + 2] += rw
    # prediction noise of this step: dt times the noise of the predicted acceleration
    a_m = max(abs(A11), abs(A22))
    usum = abs(u0[0]) + abs(u0[1]) + abs(u0[2]) + abs(u0[3])
    var_t = dt * dt * (a_m * a_m * sv * sv + (vx * vx + vy * vy) * sw * sw + w * w * sv * sv + (b * usum * sth) ** 2)
    ds[S_VAR] += var_t
    ds[S_VAR + 1] += var_t
    ds[S_VAR + 2] += dt * dt * A33 * A33 * sw * sw
    # what the model cannot predict: a Coulomb term of unknown sign, relative parameter errors
    ds[S_BIAS] += dt * (abs(K11) * (1.0 - abs(front)) + unc * (abs(a_m * vf) + abs(w * vn) + abs(K11) + b * usum))
    ds[S_BIAS + 1] += dt * (abs(K22) * (1.0 - abs(normal)) + unc * (abs(a_m * vn) + abs(w * vf) + abs(K22) + b * usum))
    ds[S_BIAS + 2] += dt * (abs(K33) * (1.0 - abs(sgn_w)) + unc * (abs(A33 * w) + abs(K33) + b3 * usum))
    for j in range(4):
        ex, ey = c * _FN[j, 0] - s * _FN[j, 1], s * _FN[j, 0] + c * _FN[j, 1]
        ds[S_U + j] += u0[j]
        ds[S_KW + j] += kappa * (ex * vx + ey * vy + d * w)
    ds[S_COUNT] += 1.0
    if ds[S_COUNT] < cfg[C_WINDOW]:
        return 0
    cols = np.empty((3, 4))  # the wheels' body-frame accelerations per volt, for the estimate
    for j in range(4):
        cols[0, j], cols[1, j], cols[2, j] = b * _FN[j, 0], b * _FN[j, 1], b3
    return _close_window(cfg, cols, ds, dw, t1, False)  # the ring's rule: no ties


@njit(**_COMPILE)
def base_detector_update(cfg, mo, cols, rimk, ds, dw, qm0, u0, qm1, t1, tmp, L, f):
    """One interval of the detector of any base (as :func:`detector_update`; the same codes): the prediction is the
    base's model ``mo`` (:data:`~omnilpv.sim.base_kernels.BASE_MODEL_COLUMNS`) on the held schedule, ``cols`` (3, N)
    its ``Bb``, ``rimk`` (3, N) the back-EMF voltage per body twist of each wheel (``kappa_j G[:, j]``). Scratch:
    ``tmp`` (6,), ``L`` (3, 3), ``f`` (3,). Derivation: docs/theory/fault-tolerance.md, "Any base"."""
    if ds[S_DONE] > 0.0 and ds[S_ROUND] >= cfg[C_REEST]:
        return 0
    n = cols.shape[1]
    dt = cfg[C_DT]
    sv, sw, sth = cfg[C_SV], cfg[C_SW], cfg[C_STH]
    ksig, unc = cfg[C_KSIG], cfg[C_UNC]
    th, vx, vy, w = qm0[4], qm0[1], qm0[3], qm0[5]
    s, c = math.sin(th), math.cos(th)
    vf, vn = c * vx + s * vy, -s * vx + c * vy
    velocity_block(mo, s, c, w, L)
    e0 = e1 = e2 = 0.0  # the body-frame acceleration of the voltages, Bb u, and its terms' sizes
    m0 = m1 = m2 = 0.0
    for j in range(n):
        b0, b1, b2 = cols[0, j] * u0[j], cols[1, j] * u0[j], cols[2, j] * u0[j]
        e0, e1, e2 = e0 + b0, e1 + b1, e2 + b2
        m0, m1, m2 = m0 + abs(b0), m1 + abs(b1), m2 + abs(b2)
    # a Coulomb sign is unknown within the noise's band, and where the velocity can cross zero inside the step:
    # its size at most dt times the acceleration's (every term but the Coulomb one, plus its full size)
    spin = 1.0 if mo[13] != 0.0 else 0.0
    pv0 = mo[0] * vf + mo[1] * vn + mo[2] * w  # the body-frame velocity terms P nu
    pv1 = mo[3] * vf + mo[4] * vn + mo[5] * w
    pv2 = mo[6] * vf + mo[7] * vn + mo[8] * w
    g0 = abs(pv0 + e0 - spin * w * vn) + abs(mo[9])
    g1 = abs(pv1 + e1 + spin * w * vf) + abs(mo[10])
    g2 = abs(pv2 + e2) + abs(mo[11])
    sf, sn = _dead_sign(vf, ksig * sv + dt * g0), _dead_sign(vn, ksig * sv + dt * g1)
    sg = _dead_sign(w, ksig * sw + dt * g2)
    k0, k1, k2 = mo[9] * sf, mo[10] * sn, mo[11] * sg
    f[0] = c * (e0 + k0) - s * (e1 + k1)
    f[1] = s * (e0 + k0) + c * (e1 + k1)
    f[2] = e2 + k2
    for i in range(6):
        tmp[i] = qm0[i]
    reference_step(L, f, tmp, dt)  # the predicted state at t1
    rx, ry, rw = qm1[1] - tmp[1], qm1[3] - tmp[3], qm1[5] - tmp[5]
    ds[S_SUM] += c * rx + s * ry
    ds[S_SUM + 1] += -s * rx + c * ry
    ds[S_SUM + 2] += rw
    dt2 = dt * dt  # (spin: the paper's omega x v, in the body frame (-omega vn, omega vf))
    # body-frame velocity terms P nu, and their change with the heading (d nu / d theta = (vn, -vf, 0))
    for ch in range(3):
        p0, p1, p2 = mo[3 * ch], mo[3 * ch + 1], mo[3 * ch + 2]
        turn = p0 * vn - p1 * vf
        var = p0 * p0 * sv * sv + p1 * p1 * sv * sv + p2 * p2 * sw * sw + turn * turn * sth * sth
        size = abs(p0 * vf) + abs(p1 * vn) + abs(p2 * w)
        if ch < 2:
            var += spin * ((vx * vx + vy * vy) * sw * sw + w * w * sv * sv)
            size += spin * abs(w * (vf if ch == 1 else vn))
        ds[S_VAR + ch] += dt2 * var
        sign = sf if ch == 0 else (sn if ch == 1 else sg)
        kc = abs(mo[9 + ch])
        used = m0 if ch == 0 else (m1 if ch == 1 else m2)
        ds[S_BIAS + ch] += dt * (kc * (1.0 - abs(sign)) + unc * (size + kc + used))
    # the measured heading turns the predicted translational acceleration: |a_xy| sth per step
    ax = pv0 + e0 + k0 - spin * w * vn
    ay = pv1 + e1 + k1 + spin * w * vf
    turned = (ax * ax + ay * ay) * sth * sth
    ds[S_VAR] += dt2 * turned
    ds[S_VAR + 1] += dt2 * turned
    for j in range(n):
        ds[S_U + j] += u0[j]
        ds[S_KW + j] += rimk[0, j] * vf + rimk[1, j] * vn + rimk[2, j] * w
    ds[S_COUNT] += 1.0
    if ds[S_COUNT] < cfg[C_WINDOW]:
        return 0
    return _close_window(cfg, cols, ds, dw, t1, True)


@njit(**_COMPILE)
def _close_window(cfg, cols, ds, dw, t1, ties):
    """The window's decision, and after an alarm its storage, the estimate and the refits; the sums cleared.
    ``ties``: wheels whose column fits are within the margin are told apart by their kinds' fits, and the estimate
    lists them all (any base); without, the best column fit names the wheel alone (the paper's ring, whose
    numbers are kept)."""
    n = cols.shape[1]
    n_win = ds[S_COUNT]
    dt = cfg[C_DT]
    sv, sw = cfg[C_SV], cfg[C_SW]
    span = n_win * dt
    stat = 0.0
    sig = np.empty(3)
    for ch in range(3):
        end = 2.0 * (sv * sv if ch < 2 else sw * sw)
        sig[ch] = math.sqrt(end + ds[S_VAR + ch])
        z = max(abs(ds[S_SUM + ch]) - ds[S_BIAS + ch], 0.0) / sig[ch]
        stat += z * z
    ds[S_DECISIONS] += 1.0
    ds[S_TEST] = stat
    if stat > ds[S_MAXSTAT]:
        ds[S_MAXSTAT] = stat
    alarm = stat > cfg[C_THRESHOLD]
    if alarm:
        ds[S_ALARMS] += 1.0
    code = 0
    if cfg[C_LATCH] > 0.0:
        if ds[S_DETECTED] == 0.0:
            if alarm:
                ds[S_DETECTED] = 1.0
                ds[S_TDET] = t1
                ds[S_NWIN] = 0.0
                code = 1
        else:
            n_est = int(cfg[C_NEST])
            k = int(ds[S_NWIN]) % dw.shape[0]  # a ring of the last 2 n_estimate windows
            for ch in range(3):
                dw[k, ch] = ds[S_SUM + ch] / span
                dw[k, 3 + ch] = math.sqrt(sig[ch] ** 2 + ds[S_BIAS + ch] ** 2) / span
            for j in range(n):
                dw[k, W_U + j] = ds[S_U + j] / n_win
                dw[k, W_KW + j] = ds[S_KW + j] / n_win
            ds[S_NWIN] += 1.0
            if ds[S_DONE] == 0.0:
                if ds[S_NWIN] >= n_est:
                    fit = _isolate_and_estimate(cols, ds, dw, k + 1, n_est, False, ties)
                    if fit <= cfg[C_FIT] or ds[S_NWIN] >= cfg[C_MAXWIN]:
                        ds[S_DONE] = 1.0
                        code = 2
            else:
                ds[S_NPOST] += 1.0
                if ds[S_NPOST] >= n_est:  # a refit over the last 2 n_estimate windows
                    ds[S_NPOST] = 0.0
                    ds[S_ROUND] += 1.0
                    keep0, keep1, keep2, keep3 = ds[S_WHEEL], ds[S_KIND], ds[S_GAMMA], ds[S_VOLT]
                    keep4 = ds[S_CAND]
                    fit = _isolate_and_estimate(cols, ds, dw, k + 1, dw.shape[0], True, ties)
                    if fit <= cfg[C_FIT2]:
                        code = 3
                    else:  # no hypothesis fits the span (the fault still developing): keep the estimate
                        # (scalars, not a slice: a slice assignment compiles numba's shape-error path)
                        ds[S_WHEEL], ds[S_KIND], ds[S_GAMMA], ds[S_VOLT] = keep0, keep1, keep2, keep3
                        ds[S_CAND] = keep4
    for i in range(S_DETECTED):
        ds[i] = 0.0
    return code


@njit(**_COMPILE)
def _isolate_and_estimate(cols, ds, dw, end, n, refit, ties):
    """Isolate and estimate from the ``n`` windows of the ring ``dw`` before position ``end``; returns the fit.

    A ``refit`` keeps the isolated wheel, changes the kind only when another fits clearly better
    (by ``_STUCK_MARGIN``) and gamma only when the windows determine it (standard error <= 0.1).
    """
    rows = np.empty(n, dtype=np.int64)
    for i in range(n):
        rows[i] = (end - 1 - i) % dw.shape[0]
    return _estimate_rows(cols, ds, dw[rows], refit, ties)


@njit(**_COMPILE, inline="always")
def isolated(ds):
    """True when the estimate in ``ds`` names one wheel: no other wheel's hypothesis fits the windows as well."""
    m = int(ds[S_CAND])
    return m != 0 and (m & (m - 1)) == 0


@njit(**_COMPILE)
def _column_cost(cols, j, dw):
    """Weighted squares of the windows' residual means off wheel ``j``'s column (its deficit free)."""
    col0, col1, col2 = cols[0, j], cols[1, j], cols[2, j]
    cost = 0.0
    for k in range(dw.shape[0]):
        w0, w1, w2 = 1.0 / dw[k, 3] ** 2, 1.0 / dw[k, 4] ** 2, 1.0 / dw[k, 5] ** 2
        den = col0 * col0 * w0 + col1 * col1 * w1 + col2 * col2 * w2
        dk = (col0 * dw[k, 0] * w0 + col1 * dw[k, 1] * w1 + col2 * dw[k, 2] * w2) / den
        cost += w0 * (dw[k, 0] - col0 * dk) ** 2 + w1 * (dw[k, 1] - col1 * dk) ** 2 + w2 * (dw[k, 2] - col2 * dk) ** 2
    return cost


@njit(**_COMPILE)
def _kind_fit(cols, j, dw, out):
    """Wheel ``j``'s deficits (volts, one per window) fitted by the three kinds: ``out`` gets gamma (the
    effectiveness fit, clipped to [-1, 1]), the stuck voltage, ``sxx`` (the effectiveness fit's information) and the
    weighted squares of the effectiveness, stuck and reversed hypotheses."""
    n = dw.shape[0]
    col0, col1, col2 = cols[0, j], cols[1, j], cols[2, j]
    sxx = sxd = s1 = sdu = 0.0
    dks = np.empty(n)
    wts = np.empty(n)
    for k in range(n):
        w0, w1, w2 = 1.0 / dw[k, 3] ** 2, 1.0 / dw[k, 4] ** 2, 1.0 / dw[k, 5] ** 2
        den = col0 * col0 * w0 + col1 * col1 * w1 + col2 * col2 * w2
        dks[k] = (col0 * dw[k, 0] * w0 + col1 * dw[k, 1] * w1 + col2 * dw[k, 2] * w2) / den
        wts[k] = den
        x = dw[k, W_U + j] - dw[k, W_KW + j]
        sxx += den * x * x
        sxd += den * x * dks[k]
        s1 += den
        sdu += den * (dks[k] + dw[k, W_U + j])
    a = sxd / sxx if sxx > 0.0 else 0.0
    gamma = min(max(1.0 + a, -1.0), 1.0)
    volt = sdu / s1
    cost_eff = cost_stuck = cost_rev = 0.0
    for k in range(n):
        u, kw = dw[k, W_U + j], dw[k, W_KW + j]
        m = abs(gamma)
        cost_eff += wts[k] * (dks[k] - ((gamma - 1.0) * u + (1.0 - m) * kw)) ** 2
        cost_stuck += wts[k] * (dks[k] - (volt - u)) ** 2
        cost_rev += wts[k] * (dks[k] + 2.0 * u) ** 2
    out[0], out[1], out[2], out[3], out[4], out[5] = gamma, volt, sxx, cost_eff, cost_stuck, cost_rev


@njit(**_COMPILE)
def _estimate_rows(cols, ds, dw, refit, ties):
    n_wheels = cols.shape[1]
    fit = np.empty(6)
    if refit and not isolated(ds):
        refit = False  # the wheel was not isolated: every refit chooses again, as the first estimate did
    if refit:
        # a refit keeps the wheel: after the switch the healthy wheels carry larger voltages, and with
        # the parameter spread their prediction errors would compete with the faulty wheel's column
        j = int(ds[S_WHEEL])
    else:
        best_j, best_cost = 0, np.inf
        costs = np.empty(n_wheels)
        for j in range(n_wheels):
            costs[j] = _column_cost(cols, j, dw)
            if costs[j] < best_cost:
                best_cost, best_j = costs[j], j
        j = best_j
        # wheels whose columns fit about as well (within the chi-square 1-dof 0.999 quantile: the columns of a
        # mecanum base differ in one small translational entry) are told apart by how well their deficits fit
        # one of the three kinds: the hypothesis with the smallest whole weighted squares
        close = 0
        for i in range(n_wheels):
            if costs[i] <= best_cost + _STUCK_MARGIN:
                close += 1
        mask = 2.0**j
        if ties and close > 1:
            totals = np.full(n_wheels, np.inf)
            best_total = np.inf
            for i in range(n_wheels):
                if costs[i] <= best_cost + _STUCK_MARGIN:
                    _kind_fit(cols, i, dw, fit)
                    totals[i] = costs[i] + min(fit[3], fit[4], fit[5])
                    if totals[i] < best_total:
                        best_total, j = totals[i], i
            # the wheels whose whole hypotheses fit as well as the best one (within the margin): not told apart
            mask = 0.0
            for i in range(n_wheels):
                if totals[i] <= best_total + _STUCK_MARGIN:
                    mask += 2.0**i
        ds[S_CAND] = mask
    _kind_fit(cols, j, dw, fit)
    gamma, volt, sxx, cost_eff, cost_stuck, cost_rev = fit[0], fit[1], fit[2], fit[3], fit[4], fit[5]
    # a command that barely moves makes the hypotheses look alike (a lost wheel is "stuck at its
    # back-EMF voltage"): "stuck" must then fit clearly better, by the chi-square (1 dof) 0.999 quantile
    kind = 1
    if cost_rev <= cost_eff:  # equal when gamma was clipped at -1: the same model
        kind = 3
        gamma = -1.0
    if cost_stuck + _STUCK_MARGIN < min(cost_eff, cost_rev):
        kind = 2
    if refit:
        now = int(ds[S_KIND])
        cost_now = cost_stuck if now == 2 else (cost_rev if now == 3 else cost_eff)
        cost_new = cost_stuck if kind == 2 else (cost_rev if kind == 3 else cost_eff)
        if kind != now and not cost_new + _STUCK_MARGIN < cost_now:
            kind = now  # the windows do not tell the two apart better than the first estimate did
        if kind == 1 and not (sxx > 0.0 and 1.0 / math.sqrt(sxx) <= 0.1):
            gamma = ds[S_GAMMA]  # the command barely moved: gamma undetermined, the first estimate stays
        elif kind == 3:
            gamma = -1.0
    ds[S_WHEEL] = j
    ds[S_KIND] = kind
    ds[S_GAMMA] = gamma if kind != 2 else 0.0
    ds[S_VOLT] = volt if kind == 2 else np.nan
    return cost_stuck if kind == 2 else (cost_rev if kind == 3 else cost_eff)


@njit(**_COMPILE)
def _detect_run(cfg, coef, mo, cols, rimk, ring, t, qm, u, out_stats):
    """The detector over a log: the ring's update (``coef``) where ``ring``, else that of any base (``mo``, ``cols``,
    ``rimk`` of :func:`detector_model`). Stops at the estimate when latched."""
    ds = np.zeros(DET_STATE_SIZE)
    dw = detector_ring(cfg)
    tmp, L, f = np.empty(6), np.empty((3, 3)), np.empty(3)
    n_dec = 0
    for k in range(1, qm.shape[0]):
        if ring:
            code = detector_update(cfg, coef, ds, dw, qm[k - 1], u[k - 1], qm[k], t[k], tmp)
        else:
            code = base_detector_update(cfg, mo, cols, rimk, ds, dw, qm[k - 1], u[k - 1], qm[k], t[k], tmp, L, f)
        if ds[S_COUNT] == 0.0 and n_dec < out_stats.shape[0]:  # a window just closed
            out_stats[n_dec] = ds[S_TEST]
            n_dec += 1
        if code == 2:
            break
    return ds, n_dec


@dataclass(frozen=True)
class Detection:
    """What the detector found in one run.

    ``detected``: an alarm was raised; ``time_s``: the first alarm; ``wheel``, ``kind``
    (:data:`KIND_NAMES`), ``gamma`` and ``voltage`` (a stuck wheel's): the estimate, once
    ``n_estimate`` windows after the alarm were seen (``wheel = -1`` before). ``candidates``: the wheels
    whose hypotheses fit the windows as well as the estimate's (within the chi-square 1-dof 0.999 quantile);
    ``(wheel,)`` when the wheel is isolated, more where the windows cannot tell them apart (``()`` before the
    estimate). ``statistics``: every window's test statistic; ``alarms``, ``decisions``: counts (all windows
    when not latched).
    """

    detected: bool
    time_s: float
    wheel: int
    kind: str
    gamma: float
    voltage: float
    alarms: int
    decisions: int
    threshold: float
    statistics: np.ndarray
    candidates: tuple[int, ...] = ()

    def delay_s(self, onset: float) -> float:
        """Detection delay after a fault's onset (``inf`` when never detected)."""
        return self.time_s - onset if self.detected else math.inf


def detector_model(params: RobotParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the detector of any base predicts with: the row of its :class:`~omnilpv.robot.model.BaseModel`
    (:data:`~omnilpv.sim.base_kernels.BASE_MODEL_COLUMNS`), the wheels' body-frame accelerations per volt ``Bb``
    (3, N) and their back-EMF voltages per body twist ``kappa_j G[:, j]`` (3, N)."""
    if not isinstance(params, RobotParams):
        raise ConfigError(f"detector_model: params must be RobotParams, got {type(params).__name__}")
    model = base_model(params)
    row = np.concatenate([model.P.ravel(), model.K, [model.u_max, 1.0 if model.structure == "paper" else 0.0]])
    rimk = params.wheels.G * back_emf_constants(params)
    return row, np.ascontiguousarray(model.Bb, dtype=float), np.ascontiguousarray(rimk, dtype=float)


def detect(
    t: np.ndarray,
    q_measured: np.ndarray,
    u: np.ndarray,
    params: RobotParams,
    *,
    config: DetectorConfig | None = None,
    latch: bool = True,
) -> Detection:
    """Run the detector over a recorded run: times ``(N,)``, measured states ``(N, 6)``, applied voltages
    ``(N, n_wheels)``, on the paper's ring or any base (its own model, :func:`detector_model`).

    Row ``k`` of ``u`` is the voltage applied on ``[t_k, t_{k+1})`` (as in :class:`omnilpv.Result`).
    With ``latch=False`` every window is a decision and the run never stops at an alarm
    (for counting false alarms).
    """
    if not isinstance(params, RobotParams):
        raise ConfigError(f"detect: params must be RobotParams, got {type(params).__name__}")
    config = DetectorConfig() if config is None else config
    if not isinstance(config, DetectorConfig):
        raise ConfigError(f"detect: config must be a DetectorConfig, got {type(config).__name__}")
    n = params.n_wheels
    t = np.ascontiguousarray(t, dtype=float)
    qm = np.ascontiguousarray(q_measured, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    if t.ndim != 1 or qm.shape != (t.size, 6) or u.shape != (t.size, n) or t.size < 2:
        raise ConfigError(
            f"detect: t (N,), q_measured (N, 6) and u (N, {n}: one voltage per wheel of this robot) must agree, "
            f"got {t.shape}, {qm.shape}, {u.shape}"
        )
    for name, a in (("t", t), ("q_measured", qm), ("u", u)):
        bad = np.flatnonzero(~np.all(np.isfinite(a.reshape(t.size, -1)), axis=1))
        if bad.size:
            raise ConfigError(f"detect: {name} must be finite; row {int(bad[0])} is not")
    dts = np.diff(t)
    if not np.allclose(dts, dts[0], rtol=1e-9, atol=0.0) or dts[0] <= 0:
        raise ConfigError("detect: t must be evenly spaced and increasing (one controller sample per row)")
    cfg = detector_config_array(config, params, 1.0 / dts[0], latch=latch)
    stats = np.zeros(t.size // config.window + 1)
    ring = is_paper_model(params)
    coef = np.array(params.coefficients().as_array()) if ring else np.zeros(8)  # the ring's lumped coefficients
    ds, n_dec = _detect_run(cfg, coef, *detector_model(params), ring, t, qm, u, stats)
    done = ds[S_DONE] > 0.0
    return Detection(
        detected=bool(ds[S_DETECTED] > 0.0),
        time_s=float(ds[S_TDET]) if ds[S_DETECTED] > 0.0 else math.inf,
        wheel=int(ds[S_WHEEL]) if done else -1,
        kind=KIND_NAMES[int(ds[S_KIND])] if done else "none",
        gamma=float(ds[S_GAMMA]) if done else math.nan,
        voltage=float(ds[S_VOLT]) if done else math.nan,
        alarms=int(ds[S_ALARMS]),
        decisions=int(ds[S_DECISIONS]),
        threshold=config.threshold,
        statistics=stats[:n_dec].copy(),
        candidates=tuple(j for j in range(n) if int(ds[S_CAND]) >> j & 1) if done else (),
    )
