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
from ..robot.params import RobotParams
from ..robot.wheel_faults import back_emf_constant
from ..sim.kernels import rk4_held
from ..validate import number
from ._cache import drop_stale

_PACKAGE = Path(__file__).resolve().parents[1]
drop_stale(__file__, (str(_PACKAGE / "sim" / "kernels.py"), str(_PACKAGE / "robot" / "model.py")))

__all__ = [
    "DetectorConfig",
    "Detection",
    "detect",
    "KIND_NAMES",
    "detector_config_array",
    "detector_ring",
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
# layout of the state array
S_COUNT, S_SUM = 0, 1  # sums 1..3
S_VAR = 4  # 4..6
S_BIAS = 7  # 7..9
S_U = 10  # 10..13
S_KW = 14  # 14..17
S_DETECTED, S_TDET, S_NWIN, S_DONE, S_WHEEL, S_KIND, S_GAMMA, S_VOLT = 18, 19, 20, 21, 22, 23, 24, 25
S_MAXSTAT, S_ALARMS, S_DECISIONS, S_TEST = 26, 27, 28, 29
S_ROUND, S_NPOST = 30, 31  # refits done after the first estimate; windows since the last one
DET_STATE_SIZE = 32
# columns of a stored window: mean residual (3), effective sigma (3), mean u (4), mean kappa w (4)
W_COLS = 14
# body-frame columns of the wheels over b: (front, normal)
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

    Hence the stated delay, conditional on the load: a lost wheel whose mean armature voltage
    over the first whole window after the onset is at least this is detected when that window
    closes, at most two windows after the onset, with probability at least ``power``.
    """
    power = number("power", power, minimum=0.0, exclusive=True, maximum=1.0)
    rate = number("rate", rate, minimum=0.0, exclusive=True, unit="Hz")
    co = params.coefficients()
    dt = 1.0 / rate
    sw = max(config.noise_std[5], config.floor)
    sigma = math.sqrt(2.0 * sw * sw + config.window * (dt * co.A33 * sw) ** 2)
    lam = float(chndtrinc(config.threshold, 3, 1.0 - power))
    return math.sqrt(lam) * sigma / (co.b3 * config.window * dt)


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
    """One interval of the detector: ``qm0`` measured at ``t_{k-1}``, ``u0`` applied over it, ``qm1`` at ``t1``.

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
    # the window closes: one decision
    n_win = ds[S_COUNT]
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
            for j in range(4):
                dw[k, 6 + j] = ds[S_U + j] / n_win
                dw[k, 10 + j] = ds[S_KW + j] / n_win
            ds[S_NWIN] += 1.0
            if ds[S_DONE] == 0.0:
                if ds[S_NWIN] >= n_est:
                    fit = _isolate_and_estimate(coef, ds, dw, k + 1, n_est)
                    if fit <= cfg[C_FIT] or ds[S_NWIN] >= cfg[C_MAXWIN]:
                        ds[S_DONE] = 1.0
                        code = 2
            else:
                ds[S_NPOST] += 1.0
                if ds[S_NPOST] >= n_est:  # a refit over the last 2 n_estimate windows
                    ds[S_NPOST] = 0.0
                    ds[S_ROUND] += 1.0
                    keep0, keep1, keep2, keep3 = ds[S_WHEEL], ds[S_KIND], ds[S_GAMMA], ds[S_VOLT]
                    fit = _isolate_and_estimate(coef, ds, dw, k + 1, dw.shape[0], True)
                    if fit <= cfg[C_FIT2]:
                        code = 3
                    else:  # no hypothesis fits the span (the fault still developing): keep the estimate
                        # (scalars, not a slice: a slice assignment compiles numba's shape-error path)
                        ds[S_WHEEL], ds[S_KIND], ds[S_GAMMA], ds[S_VOLT] = keep0, keep1, keep2, keep3
    for i in range(S_DETECTED):
        ds[i] = 0.0
    return code


@njit(**_COMPILE)
def _isolate_and_estimate(coef, ds, dw, end, n, refit=False):
    """Isolate and estimate from the ``n`` windows of the ring ``dw`` before position ``end``; returns the fit.

    A ``refit`` keeps the isolated wheel, changes the kind only when another fits clearly better
    (by ``_STUCK_MARGIN``) and gamma only when the windows determine it (standard error <= 0.1).
    """
    rows = np.empty(n, dtype=np.int64)
    for i in range(n):
        rows[i] = (end - 1 - i) % dw.shape[0]
    return _estimate_rows(coef, ds, dw[rows], refit)


@njit(**_COMPILE)
def _estimate_rows(coef, ds, dw, refit):
    n = dw.shape[0]
    b, b3 = coef[3], coef[4]
    best_j, best_cost = 0, np.inf
    # a refit keeps the wheel: after the switch the healthy wheels carry larger voltages, and with
    # the parameter spread their prediction errors would compete with the faulty wheel's column
    j_lo, j_hi = (int(ds[S_WHEEL]), int(ds[S_WHEEL]) + 1) if refit else (0, 4)
    for j in range(j_lo, j_hi):
        col0, col1, col2 = b * _FN[j, 0], b * _FN[j, 1], b3
        cost = 0.0
        for k in range(n):
            w0, w1, w2 = 1.0 / dw[k, 3] ** 2, 1.0 / dw[k, 4] ** 2, 1.0 / dw[k, 5] ** 2
            den = col0 * col0 * w0 + col1 * col1 * w1 + col2 * col2 * w2
            dk = (col0 * dw[k, 0] * w0 + col1 * dw[k, 1] * w1 + col2 * dw[k, 2] * w2) / den
            cost += (
                w0 * (dw[k, 0] - col0 * dk) ** 2 + w1 * (dw[k, 1] - col1 * dk) ** 2 + w2 * (dw[k, 2] - col2 * dk) ** 2
            )
        if cost < best_cost:
            best_cost, best_j = cost, j
    j = best_j
    col0, col1, col2 = b * _FN[j, 0], b * _FN[j, 1], b3
    # deficits and their weights
    sxx = sxd = s1 = sdu = 0.0
    dks = np.empty(n)
    wts = np.empty(n)
    for k in range(n):
        w0, w1, w2 = 1.0 / dw[k, 3] ** 2, 1.0 / dw[k, 4] ** 2, 1.0 / dw[k, 5] ** 2
        den = col0 * col0 * w0 + col1 * col1 * w1 + col2 * col2 * w2
        dks[k] = (col0 * dw[k, 0] * w0 + col1 * dw[k, 1] * w1 + col2 * dw[k, 2] * w2) / den
        wts[k] = den
        x = dw[k, 6 + j] - dw[k, 10 + j]
        sxx += den * x * x
        sxd += den * x * dks[k]
        s1 += den
        sdu += den * (dks[k] + dw[k, 6 + j])
    a = sxd / sxx if sxx > 0.0 else 0.0
    gamma = min(max(1.0 + a, -1.0), 1.0)
    volt = sdu / s1
    cost_eff = cost_stuck = cost_rev = 0.0
    for k in range(n):
        u, kw = dw[k, 6 + j], dw[k, 10 + j]
        m = abs(gamma)
        cost_eff += wts[k] * (dks[k] - ((gamma - 1.0) * u + (1.0 - m) * kw)) ** 2
        cost_stuck += wts[k] * (dks[k] - (volt - u)) ** 2
        cost_rev += wts[k] * (dks[k] + 2.0 * u) ** 2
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
def _detect_run(cfg, coef, t, qm, u, out_stats):
    ds = np.zeros(DET_STATE_SIZE)
    dw = detector_ring(cfg)
    tmp = np.empty(6)
    n_dec = 0
    for k in range(1, qm.shape[0]):
        code = detector_update(cfg, coef, ds, dw, qm[k - 1], u[k - 1], qm[k], t[k], tmp)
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
    ``n_estimate`` windows after the alarm were seen (``wheel = -1`` before). ``statistics``:
    every window's test statistic; ``alarms``, ``decisions``: counts (all windows when not latched).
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

    def delay_s(self, onset: float) -> float:
        """Detection delay after a fault's onset (``inf`` when never detected)."""
        return self.time_s - onset if self.detected else math.inf


def detect(
    t: np.ndarray,
    q_measured: np.ndarray,
    u: np.ndarray,
    params: RobotParams,
    *,
    config: DetectorConfig | None = None,
    latch: bool = True,
) -> Detection:
    """Run the detector over a recorded run: times ``(N,)``, measured states ``(N, 6)``, applied voltages ``(N, 4)``.

    Row ``k`` of ``u`` is the voltage applied on ``[t_k, t_{k+1})`` (as in :class:`omnilpv.Result`).
    With ``latch=False`` every window is a decision and the run never stops at an alarm
    (for counting false alarms).
    """
    if not is_paper_model(params):
        raise ConfigError(
            f"detect: the residual detector predicts with the paper's ring of four wheels; this robot has "
            f"{params.n_wheels} wheels ({params.structure} structure), and its log cannot be checked by it"
        )
    config = DetectorConfig() if config is None else config
    t = np.ascontiguousarray(t, dtype=float)
    qm = np.ascontiguousarray(q_measured, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    if t.ndim != 1 or qm.shape != (t.size, 6) or u.shape != (t.size, 4) or t.size < 2:
        raise ConfigError(
            f"detect: t (N,), q_measured (N, 6) and u (N, 4) must agree, got {t.shape}, {qm.shape}, {u.shape}"
        )
    dts = np.diff(t)
    if not np.allclose(dts, dts[0], rtol=1e-9, atol=0.0) or dts[0] <= 0:
        raise ConfigError("detect: t must be evenly spaced and increasing (one controller sample per row)")
    cfg = detector_config_array(config, params, 1.0 / dts[0], latch=latch)
    stats = np.zeros(t.size // config.window + 1)
    ds, n_dec = _detect_run(cfg, np.array(params.coefficients().as_array()), t, qm, u, stats)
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
    )
