"""Identification of the model's lumped coefficients ``(A11, A22, A33, b, b3, K11, K22, K33)`` from a log of states
and voltages: (2), (4), (6) in the robot's frame are linear in them once the velocity signs are read from the log,
each equation is integrated over windows (no derivatives), and a Huber-weighted least-squares fit gives the
estimate, 95 % intervals and the held-out NRMSE; ``structure="rigid"`` fits a rigid body's equations instead, and
``structure="auto"`` fits both and keeps the one that predicts the held-out log better (docs/theory/identification.md,
and docs/theory/model.md on the ``omega J v`` term).
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..io import atomic_write, read_text, write_text
from ..validate import number
from .model import coulomb_sign
from .params import LIMITS, LUMPED, Coefficients, RobotParams
from .trajectory import MAX_ANGLE, MAX_LENGTH, MAX_SPEED, MAX_TIME, MAX_TURN_RATE

__all__ = ["LOG_COLUMNS", "COEFFICIENT_NAMES", "Log", "read_log", "Identification", "identify"]

LOG_COLUMNS = ("t", "x", "vx", "y", "vy", "theta", "omega", "u0", "u1", "u2", "u3")
COEFFICIENT_NAMES = LUMPED
_TRANSLATION = ("A11", "A22", "b", "K11", "K22")
_ROTATION = ("A33", "b3", "K33")

#: Fewest windows of a fit (and of the held-out part) accepted.
MIN_WINDOWS = 40
#: Relative standard error above which a coefficient counts as not excited by the log.
POOR_EXCITATION = 0.10
#: A log whose |omega| never exceeds this never excites rotation [rad/s].
MIN_ROTATION = 0.05
#: Most columns of a log (the eleven of :data:`LOG_COLUMNS` and any others, which are ignored).
MAX_LOG_COLUMNS = 10_000
#: Largest magnitude of each column of a log, and its unit: far beyond any robot's (the bounds of a
#: trajectory, and of ``[robot] u_max`` for the voltages), so that a value past them is a broken log.
LOG_BOUNDS: dict[str, tuple[float, str]] = {
    "t": (MAX_TIME, "s"),
    "x": (MAX_LENGTH, "m"),
    "y": (MAX_LENGTH, "m"),
    "vx": (MAX_SPEED, "m/s"),
    "vy": (MAX_SPEED, "m/s"),
    "theta": (MAX_ANGLE, "rad"),
    "omega": (MAX_TURN_RATE, "rad/s"),
    **{f"u{j}": (LIMITS["u_max"][1], "V") for j in range(4)},
}
#: A velocity or heading sample further than this many robust standard deviations from the median of
#: its four neighbours (and further than half the column's interquartile range) is a gross outlier:
#: no velocity jumps and comes back within one sample. The windows holding it are left out of the fit.
SPIKE_SIGMAS = 50.0
#: Held-out NRMSE above which an equation predicts the held-out log no better than the mean of its
#: changes: a warning, written into the robot file and the JSON (the intervals are widened meanwhile).
POOR_FIT_NRMSE = 1.0


@dataclass(frozen=True, eq=False)
class Log:
    """A log: ``t (N,)``, ``q (N, 6)``, ``u (N, 4)`` (voltages held on ``[t_k, t_k+1)``)."""

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        q = np.asarray(self.q, dtype=float)
        u = np.asarray(self.u, dtype=float)
        if t.ndim != 1 or q.shape != (t.size, 6) or u.shape != (t.size, 4):
            raise ConfigError(
                f"log: t, q, u must have shapes (N,), (N, 6), (N, 4), got {t.shape}, {q.shape}, {u.shape}"
            )
        for name, column in zip(LOG_COLUMNS, np.column_stack([t, q, u]).T, strict=False):
            bad = np.flatnonzero(~np.isfinite(column))
            if bad.size:
                raise ConfigError(f"log: column {name!r} is not finite at row {bad[0] + 1} ({column[bad[0]]!r})")
            bound, unit = LOG_BOUNDS[name]
            beyond = np.flatnonzero(np.abs(column) > bound)
            if beyond.size:
                raise ConfigError(
                    f"log: column {name!r} at row {beyond[0] + 1} is {column[beyond[0]]:g}, beyond the physical "
                    f"bound of {bound:g} {unit} (|{name}| <= {bound:g}); check the log's units"
                )
        if t.size < 3:
            raise ConfigError(f"log: too short ({t.size} rows); at least {2 * MIN_WINDOWS} windows are needed")
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            row = int(np.flatnonzero(steps <= 0.0)[0]) + 2
            raise ConfigError(f"log: column 't' must increase strictly; row {row} does not ({t[row - 1]!r})")
        dt = float(np.median(steps))
        worst = int(np.argmax(np.abs(steps - dt)))
        if abs(steps[worst] - dt) > 0.01 * dt:
            raise ConfigError(
                f"log: column 't' must be evenly sampled (within 1 %); the step at row {worst + 2} is "
                f"{steps[worst]:g} s against {dt:g} s"
            )
        for name, a in (("t", t), ("q", q), ("u", u)):
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))

    def to_csv(self, path: str | Path) -> Path:
        """Write the log atomically with the header :data:`LOG_COLUMNS`."""
        table = np.column_stack([self.t, self.q, self.u])
        return atomic_write(
            path, lambda p: np.savetxt(p, table, delimiter=",", header=",".join(LOG_COLUMNS), comments="", fmt="%.17g")
        )


def read_log(path: str | Path) -> Log:
    """Read a log CSV (header :data:`LOG_COLUMNS` in any order; other columns are ignored)."""
    path = Path(path)
    # capped and regular files (or pipes) only: `--log /dev/zero` once read a header line forever
    text = read_text(path, "log")
    try:
        header = next(csv.reader(io.StringIO(text, newline="")), None)
    except csv.Error as exc:  # a header field over the csv module's limit
        raise ConfigError(f"log {str(path)!r}, line 1: {exc}") from None
    if not header:
        raise ConfigError(f"log {str(path)!r}: empty file; expected the header {','.join(LOG_COLUMNS)}")
    if len(header) > MAX_LOG_COLUMNS:
        raise ConfigError(f"log {str(path)!r}: {len(header)} columns, more than the {MAX_LOG_COLUMNS} a log may have")
    header = [h.strip() for h in header]
    duplicated = sorted(name for name, n in Counter(header).items() if n > 1)
    if duplicated:
        raise ConfigError(f"log {str(path)!r}: duplicated column(s) {', '.join(map(repr, duplicated))}")
    missing = [c for c in LOG_COLUMNS if c not in header]
    if missing:
        raise ConfigError(
            f"log {str(path)!r}: missing column(s) {', '.join(map(repr, missing))}; expected {','.join(LOG_COLUMNS)}"
        )
    try:
        data = np.genfromtxt(io.StringIO(text), delimiter=",", skip_header=1, dtype=float, invalid_raise=True, ndmin=2)
    except ValueError as exc:
        raise ConfigError(f"log {str(path)!r}: rows of the wrong length or unreadable numbers ({exc})") from None
    if data.size == 0:
        raise ConfigError(f"log {str(path)!r}: no rows after the header")
    if data.shape[1] != len(header):
        raise ConfigError(f"log {str(path)!r}: {data.shape[1]} values per row, {len(header)} columns in the header")
    position = {name: k for k, name in enumerate(header)}
    col = [position[c] for c in LOG_COLUMNS]
    try:
        return Log(data[:, col[0]], data[:, col[1:7]], data[:, col[7:]])
    except ConfigError as exc:
        raise ConfigError(f"log {str(path)!r}: {str(exc).removeprefix('log: ')}") from None


@dataclass(frozen=True, eq=False)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    coefficients : Coefficients
        The estimate (``u_max`` as given to :func:`identify`).
    stderr, ci95 : dict
        Standard error and 95 % half-width of every coefficient.
    nrmse : dict
        NRMSE of the integrated equations ``x``, ``y``, ``omega`` on the held-out part of the log.
    poorly_excited : tuple of str
        Coefficients whose relative standard error exceeds :data:`POOR_EXCITATION`.
    windows : int
        Windows used in the fit.
    warnings : tuple of str
        What the fit found wrong with the log (gross outliers left out, a poor held-out fit);
        written into the robot file and the JSON too.
    structure : str
        The equations fitted: ``"paper"`` ((2), (4), (6) as published) or ``"rigid"`` (a rigid body's).
    structure_nrmse : dict
        With ``structure="auto"``: each structure's held-out NRMSE of the translation equations (the mean
        of ``x`` and ``y``; the rotation equation is the same in both), by which the structure was chosen. A
        structure whose fit is no physical robot is left out, and ``extra["structure_refused"]`` says why.
    """

    coefficients: Coefficients
    stderr: dict
    ci95: dict
    nrmse: dict
    poorly_excited: tuple
    windows: int
    window_s: float
    extra: dict = field(default_factory=dict)
    warnings: tuple = ()
    structure: str = "paper"
    structure_nrmse: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        co = self.coefficients
        return {
            "coefficients": {n: getattr(co, n) for n in COEFFICIENT_NAMES},
            "u_max": co.u_max,
            "stderr": self.stderr,
            "ci95": self.ci95,
            "nrmse_holdout": self.nrmse,
            "poorly_excited": list(self.poorly_excited),
            "windows": self.windows,
            "window_s": self.window_s,
            "warnings": list(self.warnings),
            "structure": self.structure,
            "structure_nrmse_holdout": dict(self.structure_nrmse),
        }

    def to_toml(self, path: str | Path) -> Path:
        """A robot file in the lumped form (``[robot]`` with ``A11 = ...``, ``u_max = ...``)."""
        co = self.coefficients
        lines = [
            "# Lumped coefficients of model (1)-(6), identified by omnilpv from a log;",
            "# each with its 95 % interval half-width in the comment.",
            *(f"# warning: {w}" for w in self.warnings),
            "[robot]",
        ]
        for n in COEFFICIENT_NAMES:
            lines.append(f"{n} = {getattr(co, n)!r}  # +- {self.ci95[n]:.3g}")
        lines.append(f"u_max = {co.u_max!r}")
        if self.structure != "paper":
            chosen = (
                " (chosen by the held-out fit: NRMSE "
                + ", ".join(f"{k} {v:.4g}" for k, v in self.structure_nrmse.items())
                + ")"
                if self.structure_nrmse
                else ""
            )
            lines.append(f'structure = "{self.structure}"  # the equations the coefficients were fitted in{chosen}')
        return write_text(path, "\n".join(lines) + "\n")


def _trapezoid_windows(values: np.ndarray, dt: float, edges: np.ndarray) -> np.ndarray:
    """Integral over each window ``[edges[i], edges[i+1]]`` of samples ``values (N, ...)`` (trapezoid)."""
    mid = 0.5 * (values[1:] + values[:-1]) * dt  # per sample interval
    cum = np.concatenate([np.zeros((1,) + mid.shape[1:]), np.cumsum(mid, axis=0)])
    return cum[edges[1:]] - cum[edges[:-1]]


def _window_min(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Smallest value of each window (samples ``edges[i] .. edges[i+1]``, both ends)."""
    return np.array([values[a : b + 1].min() for a, b in zip(edges[:-1], edges[1:], strict=False)])


def _regressors(log: Log, edges: np.ndarray, newton: bool = False) -> tuple[np.ndarray, ...]:
    """Rows of the integrated equations, per window.

    Returns ``Phi_front, y_front, Phi_normal, y_normal`` (columns ``A11, A22, b, K11, K22``),
    ``Phi_rotation, y_rotation`` (columns ``A33, b3, K33``) and the smallest ``|v_f|``,
    ``|v_n|``, ``|omega|`` of every window.
    """
    q, u, dt = log.q, log.u, log.dt
    vx, vy, theta, omega = q[:, 1], q[:, 3], q[:, 4], q[:, 5]
    c, s = np.cos(theta), np.sin(theta)
    v_f, v_n = c * vx + s * vy, -s * vx + c * vy

    def held(values: np.ndarray) -> np.ndarray:  # exact integral of a voltage held over each sample
        cum = np.concatenate([[0.0], np.cumsum(values[:-1] * dt)])
        return cum[edges[1:]] - cum[edges[:-1]]

    def integral(values: np.ndarray) -> np.ndarray:
        return _trapezoid_windows(values, dt, edges)

    def change(values: np.ndarray) -> np.ndarray:
        return values[edges[1:]] - values[edges[:-1]]

    zero = np.zeros(edges.size - 1)
    phi_f = np.stack(
        [integral(v_f), zero, held(u[:, 3] - u[:, 1]), integral(np.asarray(coulomb_sign(v_f))), zero], axis=1
    )
    phi_n = np.stack(
        [zero, integral(v_n), held(u[:, 0] - u[:, 2]), zero, integral(np.asarray(coulomb_sign(v_n)))], axis=1
    )
    phi_r = np.stack([integral(omega), held(u.sum(axis=1)), integral(np.asarray(coulomb_sign(omega)))], axis=1)
    minimum = [_window_min(np.abs(v), edges) for v in (v_f, v_n, omega)]
    y_f, y_n = change(v_f), change(v_n)
    if newton:  # the body-frame Coriolis terms +omega v_n, -omega v_f, known: to the left-hand side
        y_f, y_n = y_f - integral(omega * v_n), y_n + integral(omega * v_f)
    return phi_f, y_f, phi_n, y_n, phi_r, change(omega), *minimum


def _huber_fit(phi: np.ndarray, y: np.ndarray, *, robust: bool, iterations: int = 30) -> tuple[np.ndarray, ...]:
    """Huber IRLS (threshold 1.345 robust sigmas); returns ``(p, covariance, weights)``."""
    w = np.ones(y.size)
    p = np.linalg.lstsq(phi, y, rcond=None)[0]
    for _ in range(iterations if robust else 0):
        r = y - phi @ p
        sigma = 1.4826 * np.median(np.abs(r - np.median(r)))
        if sigma <= 0.0:
            break
        k = 1.345 * sigma
        w_new = np.minimum(1.0, k / np.maximum(np.abs(r), 1e-300))
        sw = np.sqrt(w_new)
        p_new = np.linalg.lstsq(phi * sw[:, None], y * sw, rcond=None)[0]
        done = np.allclose(p_new, p, rtol=1e-10, atol=1e-14)
        p, w = p_new, w_new
        if done:
            break
    r = y - phi @ p
    dof = max(y.size - phi.shape[1], 1)
    s2 = float(np.sum(w * r * r) / dof)
    normal = phi.T @ (phi * w[:, None])
    cov = s2 * np.linalg.pinv(normal)
    return p, cov, w


def _spikes(values: np.ndarray) -> np.ndarray:
    """Samples of one column that are gross outliers (:data:`SPIKE_SIGMAS`): a boolean mask."""
    n = values.size
    if n < 5:
        return np.zeros(n, dtype=bool)
    padded = np.pad(values, 2, mode="edge")
    local = np.median(np.lib.stride_tricks.sliding_window_view(padded, 5), axis=1)
    departure = np.abs(values - local)
    sigma = 1.4826 * float(np.median(departure))
    q1, q3 = np.percentile(values, [25.0, 75.0])
    return departure > max(SPIKE_SIGMAS * sigma, 0.5 * float(q3 - q1), 1e-12 * float(np.max(np.abs(values))))


def _spiked_windows(log: Log, edges: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Windows holding a gross outlier of a velocity or the heading, and one line per column that has any."""
    hit = np.zeros(edges.size - 1, dtype=bool)
    notes = []
    for name, k in (("vx", 1), ("vy", 3), ("theta", 4), ("omega", 5)):
        rows = np.flatnonzero(_spikes(log.q[:, k]))
        if rows.size:
            # sample r lies in window i when edges[i] <= r <= edges[i+1] (windows share their end samples)
            first = np.clip(np.searchsorted(edges, rows, side="left") - 1, 0, hit.size - 1)
            last = np.clip(np.searchsorted(edges, rows, side="right") - 1, 0, hit.size - 1)
            for a, b in zip(first, last, strict=True):
                hit[a : b + 1] = True
            notes.append(
                f"{rows.size} sample(s) of column {name!r} (first at row {rows[0] + 1}: {log.q[rows[0], k]:g}) jump "
                "away from their neighbours and back: gross outliers, their windows left out"
            )
    return hit, notes


def _nrmse(phi: np.ndarray, y: np.ndarray, p: np.ndarray) -> float:
    spread = np.linalg.norm(y - y.mean())
    return float(np.linalg.norm(y - phi @ p) / spread) if spread > 0 else math.inf


def identify(
    log: Log | str | Path,
    *,
    u_max: float = 12.0,
    window: float = 0.05,
    holdout: float = 0.2,
    min_speed: float = 0.03,
    min_spin: float = 0.1,
    robust: bool = True,
    structure: str = "paper",
) -> Identification:
    """Least-squares estimate of the lumped coefficients of model (1)-(6) from a log.

    Parameters
    ----------
    log
        A :class:`Log` or the path of a log CSV (:func:`read_log`).
    u_max
        Saturation written into the result (not identifiable from motion) [V].
    window
        Length of the integration windows [s] (module docstring).
    holdout
        Share of the log, at its end, kept out of the fit for the NRMSE.
    min_speed, min_spin
        Windows in which the front or normal speed (translation) or the spin rate (rotation)
        comes closer to zero than this are left out: there the velocity's sign, and with it the
        Coulomb term, is not known (a velocity within noise of zero, a sign flip inside the
        window, or the model's Coulomb chattering while the robot sticks) [m/s, rad/s].
    robust
        Huber loss (default) or plain least squares.
    structure
        ``"paper"``: the equations of (2), (4), (6) as they are (default); ``"rigid"``: the same
        coefficients in a rigid body's equations ``v_b' = ... - omega J v_b`` (module docstring), the
        structure a rigid body obeys; ``"auto"``: both, keeping the one whose translation equations predict
        the held-out part of the log better (``holdout`` must be > 0), and reporting both NRMSEs.
    """
    if structure == "auto":
        if not (isinstance(holdout, (int, float)) and holdout > 0):
            raise ConfigError(f'structure "auto" chooses by the held-out fit: holdout must be > 0, got {holdout!r}')
        options = dict(u_max=u_max, window=window, holdout=holdout, min_speed=min_speed, min_spin=min_spin)
        log = read_log(log) if isinstance(log, (str, Path)) else log
        fits, said, refused = {}, {}, {}
        for kind in ("paper", "rigid"):
            with warnings.catch_warnings(record=True) as caught:  # said once, for the structure kept
                warnings.simplefilter("always")
                try:
                    fits[kind] = identify(log, robust=robust, structure=kind, **options)
                except ConfigError as exc:  # its coefficients are no physical robot: that structure is ruled out
                    refused[kind] = str(exc)
            said[kind] = list(caught)
        if not fits:
            raise ConfigError(f"identify: neither structure describes the log: {refused['paper']}")
        score = {kind: 0.5 * (fit.nrmse["x"] + fit.nrmse["y"]) for kind, fit in fits.items()}
        best = min(score, key=lambda kind: score[kind])
        for w in said[best]:
            warnings.warn(w.message, w.category, stacklevel=2)
        kept = fits[best]
        extra = dict(kept.extra, structure_refused=refused) if refused else kept.extra
        return replace(kept, structure_nrmse={s: float(v) for s, v in score.items()}, extra=extra)
    log = read_log(log) if isinstance(log, (str, Path)) else log
    if not isinstance(log, Log):
        raise ConfigError(f"log must be a Log or a CSV path, got {type(log).__name__}")
    u_max = number("u_max", u_max, minimum=0.0, exclusive=True, unit="V")
    holdout = number("holdout", holdout, minimum=0.0, maximum=0.5)
    dt = log.dt
    window = number("window", window, minimum=dt, maximum=10.0, unit="s")
    m = max(1, int(round(window / dt)))
    n_windows = (log.t.size - 1) // m
    n_hold = int(round(holdout * n_windows))
    if n_windows - n_hold < MIN_WINDOWS or (holdout > 0 and n_hold < MIN_WINDOWS // 4):
        need = int(math.ceil((MIN_WINDOWS / (1.0 - holdout) if holdout < 1 else MIN_WINDOWS) * m * dt))
        raise ConfigError(
            f"log: too short ({log.t[-1] - log.t[0]:g} s gives {n_windows} windows of {m * dt:g} s); "
            f"at least about {need} s are needed"
        )
    if np.max(np.abs(log.q[:, 5])) < MIN_ROTATION:
        raise ConfigError(
            f"log: column 'omega' never exceeds {MIN_ROTATION:g} rad/s: the log never excites rotation, "
            "so A33, b3 and K33 cannot be identified (drive the wheels with a common voltage too)"
        )
    edges = np.arange(n_windows + 1) * m
    min_speed = number("min_speed", min_speed, minimum=0.0, unit="m/s")
    min_spin = number("min_spin", min_spin, minimum=0.0, unit="rad/s")
    if structure not in ("paper", "rigid"):
        raise ConfigError(f"structure must be 'paper', 'rigid' or 'auto', got {structure!r}")
    phi_f, y_f, phi_n, y_n, phi_r, y_r, speed_f, speed_n, spin = _regressors(log, edges, structure == "rigid")
    spiked, notes = _spiked_windows(log, edges) if robust else (np.zeros(n_windows, dtype=bool), [])
    fit = n_windows - n_hold
    rows = {}
    for name, (phi, y, level, limit) in {
        "x": (phi_f, y_f, speed_f, min_speed),
        "y": (phi_n, y_n, speed_n, min_speed),
        "omega": (phi_r, y_r, spin, min_spin),
    }.items():
        use = (level > limit) & ~spiked
        if use[:fit].sum() < MIN_WINDOWS or (n_hold and use[fit:].sum() < MIN_WINDOWS // 4):
            what = {"x": "front speed", "y": "normal speed", "omega": "spin rate"}[name]
            raise ConfigError(
                f"log: too few windows whose {what} stays away from zero (a known velocity sign): "
                f"{int(use[:fit].sum())} to fit, {int(use[fit:].sum())} held out; need {MIN_WINDOWS} "
                f"and {MIN_WINDOWS // 4} (a longer or livelier log)"
            )
        rows[name] = (phi, y, np.flatnonzero(use[:fit]), fit + np.flatnonzero(use[fit:]))
    fx, fy = rows["x"][2], rows["y"][2]
    pt, cov_t, _ = _huber_fit(np.vstack([phi_f[fx], phi_n[fy]]), np.concatenate([y_f[fx], y_n[fy]]), robust=robust)
    fr = rows["omega"][2]
    pr, cov_r, _ = _huber_fit(phi_r[fr], y_r[fr], robust=robust)
    values = dict(zip(_TRANSLATION, pt, strict=False)) | dict(zip(_ROTATION, pr, strict=False))
    stderr = dict(zip(_TRANSLATION, np.sqrt(np.diag(cov_t)), strict=False)) | dict(
        zip(_ROTATION, np.sqrt(np.diag(cov_r)), strict=False)
    )
    nrmse = {
        name: (_nrmse(phi[hold], y[hold], pr if name == "omega" else pt) if n_hold else math.nan)
        for name, (phi, y, _, hold) in rows.items()
    }
    # the intervals of the fit's noise, widened by how much worse the model predicts the held-out log
    for names, equations, p in ((_TRANSLATION, ("x", "y"), pt), (_ROTATION, ("omega",), pr)):
        widen = math.sqrt(max(1.0, _held_out_ratio([rows[e] for e in equations], p)))
        for n in names:
            stderr[n] = stderr[n] * widen
    stderr = {n: float(stderr[n]) for n in COEFFICIENT_NAMES}
    ci95 = {n: 1.959964 * stderr[n] for n in COEFFICIENT_NAMES}
    for n in ("K11", "K22", "K33"):  # a Coulomb friction within its interval of zero is zero: a log of a robot
        if 0.0 < values[n] <= ci95[n]:  # without one (MuJoCo's without bearings) gives it within noise
            notes.append(f"{n} = {values[n]:.3g} is zero within its 95 % interval (+- {ci95[n]:.3g}): written as 0")
            values[n] = 0.0
    _check_physical(values)
    for name, value in nrmse.items():
        if value > POOR_FIT_NRMSE:
            notes.append(
                f"the {name} equation predicts the held-out log no better than the mean of its changes (NRMSE "
                f"{value:.3g} > {POOR_FIT_NRMSE:g}): a damaged log, or a robot this model does not describe; its "
                "intervals are widened, but do not trust its coefficients"
            )
    poor = tuple(n for n in COEFFICIENT_NAMES if not stderr[n] <= POOR_EXCITATION * max(abs(values[n]), 1e-12))
    if poor:
        warnings.warn(
            f"identify: the log barely excites {', '.join(poor)} (relative standard error above "
            f"{POOR_EXCITATION:.0%}); excite those motions more, or do not trust those coefficients",
            stacklevel=2,
        )
    co = Coefficients(**{n: float(values[n]) for n in COEFFICIENT_NAMES}, u_max=u_max)
    try:  # the ranges [robot] enforces: what identify writes, design reads
        RobotParams.from_coefficients(co, source="identify")
    except ConfigError as exc:
        raise ConfigError(
            f"{exc}; the log does not describe a physical robot (check its units and the order of its columns)"
        ) from None
    for note in notes:
        warnings.warn(f"identify: {note}", stacklevel=2)
    return Identification(
        co,
        stderr,
        ci95,
        nrmse,
        poor,
        int(fx.size + fy.size + fr.size),
        m * dt,
        {
            "windows_per_equation": {name: int(r[2].size) for name, r in rows.items()},
            "windows_with_outliers": int(spiked.sum()),
        },
        tuple(notes),
        structure,
    )


def _held_out_ratio(equations: list[tuple[np.ndarray, ...]], p: np.ndarray) -> float:
    """Mean squared residual of the held-out windows over that of the fitted ones (1 without a held-out part)."""
    fitted = np.concatenate([y[f] - phi[f] @ p for phi, y, f, _ in equations])
    held = np.concatenate([y[h] - phi[h] @ p for phi, y, _, h in equations])
    if held.size == 0 or fitted.size == 0:
        return 1.0
    inside = float(np.mean(fitted**2))
    return float(np.mean(held**2)) / inside if inside > 0.0 else 1.0


#: Coefficients of a physical robot, their sign, and what a log that breaks it most likely holds.
_SIGNS = {
    "A11": ("< 0", "damping of the front speed"),
    "A22": ("< 0", "damping of the normal speed"),
    "A33": ("< 0", "damping of the spin"),
    "b": ("> 0", "push of the wheels' voltages on the translation"),
    "b3": ("> 0", "push of the wheels' voltages on the spin"),
    "K11": ("<= 0", "Coulomb friction of the front speed"),
    "K22": ("<= 0", "Coulomb friction of the normal speed"),
    "K33": ("<= 0", "Coulomb friction of the spin"),
}


def _check_physical(values: dict) -> None:
    """Refuse coefficients of an impossible robot, naming the coefficient and the log's likely fault."""
    for n, (sign, meaning) in _SIGNS.items():
        v = float(values[n])
        ok = {"< 0": v < 0.0, "> 0": v > 0.0, "<= 0": v <= 0.0}[sign]
        if ok:
            continue
        if n in ("b", "b3"):
            cause = (
                "are the voltage columns u0..u3 swapped or their signs flipped? (a positive voltage must push forward)"
            )
        else:
            cause = "is the log time-reversed (its rows reversed, t relabelled), or are its voltage columns swapped?"
        raise ConfigError(
            f"identify: coefficient {n} = {v:.4g} ({meaning}) must be {sign} for a physical robot; {cause}"
        )
