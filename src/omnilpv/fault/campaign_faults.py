"""Faults in robustness campaigns: the ``[faults]`` options of every fault kind, and the FTC columns.
Used by :mod:`omnilpv.studies.campaign`. With ``kinds`` in ``[faults]``, a faulty run draws its
kind among them (``effectiveness`` with gamma uniform in ``effectiveness``, ``lost``,
``stuck`` with a voltage uniform in ``stuck_voltage``, ``reversed``), its wheel, its onset in
``time`` and its ramp in ``ramp``. With ``ftc = true`` every run is simulated a second time
with the detector and the virtual actuators (:mod:`omnilpv.fault.ftc`), and its row gains the
``ftc_*`` metrics and the detector's findings (``det_*``); the summary then has the success
with and without FTC, the false alarms (fault-free runs with an alarm) and the missed
detections (faulty runs without one).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..control.design import Design
from ..control.virtual_actuator import VirtualActuator, virtual_actuator_bank
from ..errors import ConfigError
from ..robot.params import RobotParams
from ..robot.reference import feedforward_batch
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import FAULT_KINDS, WheelFault
from ..schema import FAULT_RAMP, FAULT_VOLTAGE, Field, Table
from ..sim.batch import simulate_batch
from .detection import DetectorConfig
from .ftc import FTC
from .study import fault_feasibility

__all__ = [
    "FAULT_OPTIONS",
    "FAULT_OPTION_KEYS",
    "FAULT_OPTION_FIELDS",
    "parse_fault_options",
    "draw_fault",
    "faults_of",
    "ftc_rows",
    "summarize_ftc",
    "bank_for",
]


def _kinds(what: str, kinds: Any) -> tuple[str, ...]:
    if not isinstance(kinds, list) or not kinds or any(not isinstance(k, str) or k not in FAULT_KINDS for k in kinds):
        raise ConfigError(f"{what} must be a list of {', '.join(FAULT_KINDS)}, got {kinds!r}")
    return tuple(kinds)


#: The ``[faults]`` options of a campaign besides the legacy ``probability``, ``stuck_probability``,
#: ``effectiveness``, ``time``; the voltages, onsets and ramps have the ranges of a ``[[faults]]`` table.
FAULT_OPTIONS = Table(
    {
        "kinds": Field("custom", parse_with=_kinds, expects=f"a list of {', '.join(FAULT_KINDS)}", default=()),
        "stuck_voltage": FAULT_VOLTAGE.many(length=2, pair=True, default=(0.0, 0.0)),
        "ramp": FAULT_RAMP.many(length=2, pair=True, default=(0.0, 0.0)),
        "ftc": Field("flag", default=False),
        "false_alarm_rate": Field("number", minimum=0.0, exclusive=True, maximum=0.5, default=1e-6),
        "model_uncertainty": Field("number", minimum=0.0, maximum=1.0, default=0.0),
    }
)
#: Keys of :data:`FAULT_OPTIONS`.
FAULT_OPTION_KEYS = set(FAULT_OPTIONS.fields)
#: The campaign spec's field of each key of :data:`FAULT_OPTIONS`.
FAULT_OPTION_FIELDS = {
    "kinds": "fault_kinds",
    "stuck_voltage": "stuck_voltage",
    "ramp": "fault_ramp",
    "ftc": "ftc",
    "false_alarm_rate": "false_alarm_rate",
    "model_uncertainty": "detector_model_uncertainty",
}

_BANKS: dict[str, dict[tuple[int, str], VirtualActuator]] = {}


def parse_fault_options(source: str, table: Mapping[str, Any], *, delays: Sequence[int]) -> dict[str, Any]:
    """The campaign spec's fields from the ``[faults]`` keys of :data:`FAULT_OPTIONS`, validated.

    ``delays`` (the ``[delay] samples``): every input delay goes with ``ftc = true`` (the
    fault-tolerant loop applies it as the batch kernel does).
    """
    options = {k: v for k, v in table.items() if k in FAULT_OPTIONS.fields}
    kw = {FAULT_OPTION_FIELDS[k]: v for k, v in FAULT_OPTIONS.parse(options, where=f"{source}: [faults]").items()}
    if kw.get("ftc") and "kinds" not in table:
        raise ConfigError(f"{source}: [faults] ftc = true needs kinds (the fault kinds to draw)")
    return kw


def draw_fault(
    rng: np.random.Generator,
    *,
    kinds: Sequence[str],
    effectiveness: tuple[float, float],
    stuck_voltage: tuple[float, float],
    ramp: tuple[float, float],
) -> dict[str, Any]:
    """The kind, gamma, voltage and ramp of a run's fault (drawn for every run, used by the faulty ones)."""
    kind = str(kinds[int(rng.integers(len(kinds)))])
    gamma = {"lost": 0.0, "reversed": -1.0, "stuck": 0.0}.get(kind, float(rng.uniform(*effectiveness)))
    voltage = float(rng.uniform(*stuck_voltage))
    ramp_s = float(rng.uniform(*ramp))
    return {
        "fault_kind": kind,
        "fault_gamma": gamma,
        "fault_voltage_V": voltage if kind == "stuck" else 0.0,
        "fault_ramp_s": ramp_s,
    }


def faults_of(row: Mapping[str, Any], u_max: float, duration: float) -> tuple[WheelFault, ...]:
    """The run's faults from its drawn row (none when ``fault_wheel < 0`` or the onset is after the run).

    A row drawn without ``kinds`` (no ``fault_kind``) holds the campaign's original fault: a wheel
    driven at ``fault_gain`` of its voltage, its back-EMF braking whole, i.e. ``"attenuated"``.
    """
    if row["fault_wheel"] < 0 or row["fault_time_s"] >= duration:
        return ()
    if "fault_kind" not in row:
        return (WheelFault(int(row["fault_wheel"]), "attenuated", gamma=row["fault_gain"], time=row["fault_time_s"]),)
    voltage = min(max(row["fault_voltage_V"], -u_max), u_max)
    return (
        WheelFault(
            int(row["fault_wheel"]),
            row["fault_kind"],
            gamma=row["fault_gamma"],
            voltage=voltage,
            time=row["fault_time_s"],
            ramp=row["fault_ramp_s"],
        ),
    )


def bank_for(design: Design) -> dict[tuple[int, str], VirtualActuator]:
    """The certified virtual actuators of every wheel and class, designed once per design and process; for a wheel
    whose loss the other wheels cannot hide (any wheel of three omni wheels) the reversed and partial ones only."""
    key = design.spec_sha256 + hashlib.sha256(design.gains.tobytes()).hexdigest()
    if key not in _BANKS:
        layout = design.params.wheels
        hidden = tuple(j for j in range(layout.n_wheels) if layout.twist_lost_without(j) is None)
        others = tuple(j for j in range(layout.n_wheels) if j not in hidden)
        bank = virtual_actuator_bank(design, wheels=hidden) if hidden else {}
        if others:  # wheels whose loss the others cannot hide: their weakened and reversed classes
            bank = {**bank, **virtual_actuator_bank(design, wheels=others, kinds=("reversed", "partial"))}
        _BANKS[key] = bank
    return _BANKS[key]


def ftc_rows(
    design: Design,
    trajectory: Trajectory,
    rows: Sequence[Mapping[str, Any]],
    *,
    plant: Sequence[RobotParams],
    faults: Sequence[Sequence[WheelFault]],
    initial_state: np.ndarray,
    noise_std: np.ndarray,
    seed: np.ndarray,
    duration: float,
    rate: float,
    nominal_noise_std: np.ndarray,
    false_alarm_rate: float,
    model_uncertainty: float,
    threshold_m: float,
) -> list[dict[str, Any]]:
    """The ``ftc_*`` and ``det_*`` columns of each run of a group (one rate, one trajectory).

    The detector's noise model is the campaign's ``[noise] std`` times the run's level, so its
    threshold follows the sensors of the run.
    """
    res_by_level: dict[float, Any] = {}
    levels = [float(r["noise_level"]) for r in rows]
    for level in sorted(set(levels)):
        idx = [k for k, v in enumerate(levels) if v == level]
        det = DetectorConfig(
            noise_std=tuple(np.asarray(nominal_noise_std) * level),
            false_alarm_rate=false_alarm_rate,
            model_uncertainty=model_uncertainty,
        )
        res_by_level[level] = (
            idx,
            simulate_batch(
                design,
                trajectory,
                faults=[faults[k] for k in idx],
                plant=[plant[k] for k in idx],
                duration=duration,
                rate=rate,
                noise_std=noise_std[idx],
                seed=seed[idx],
                initial_state=initial_state[idx],
                delay=np.array([int(rows[k]["delay_samples"]) for k in idx], dtype=np.int64),
                ftc=FTC(bank_for(design), detector=det, metrics_after=0.0),
            ),
        )
    cols: list[dict[str, Any]] = [{} for _ in rows]
    needed = _voltages_needed(design, trajectory, faults, duration)
    for idx, res in res_by_level.values():
        for pos, k in enumerate(idx):
            m, d = res.metrics, res.detection
            cols[k] = {
                "ftc_final_position_error_m": float(m["final_position_error_m"][pos]),
                "ftc_time_in_saturation_s": float(m["time_in_saturation_s"][pos]),
                "ftc_status": float(m["status"][pos]),
                "ftc_success": bool(m["status"][pos] == 0 and m["final_position_error_m"][pos] < threshold_m),
                "det_detected": bool(d["detected"][pos]),
                "det_time_s": float(d["detection_time_s"][pos]),
                "det_wheel": int(d["wheel"][pos]),
                "det_isolated": bool(d["isolated"][pos]),
                "det_kind": str(d["kind"][pos]),
                "det_gamma": float(d["gamma"][pos]),
                "det_voltage_V": float(d["voltage_V"][pos]),
                "det_switch_time_s": float(d["switch_time_s"][pos]),
                "det_va_class": str(d["va_class"][pos]),
                "ftc_voltage_needed_V": needed[k],
                "ftc_feasible": bool(needed[k] <= design.params.u_max),
            }
    return cols


def _voltages_needed(
    design: Design, trajectory: Trajectory, faults: Sequence[Sequence[WheelFault]], duration: float
) -> list[float]:
    """Per run, the largest voltage that hiding its fault asks for along the path (:func:`fault_feasibility`,
    on the nominal robot, from the fault's onset on; the nominal feedforward's peak for a healthy run)."""
    cache: dict[Any, float] = {}
    out = []
    for fs in faults:
        if not fs:
            key: Any = None
        else:
            f = fs[0]
            key = (f.wheel, f.kind, round(float(f.gamma), 12), round(float(f.voltage), 12), round(float(f.time), 12))
        if key not in cache:
            if not fs:
                t = np.linspace(0.0, duration, max(2, int(np.ceil(duration * 200.0)) + 1))
                p, dp, ddp = trajectory.evaluate(t)
                q = np.column_stack([p[0], dp[0], p[1], dp[1], p[2], dp[2]])
                cache[key] = float(np.max(np.abs(feedforward_batch(q, dp.T, ddp.T, design.coefficients))))
            else:
                found = fault_feasibility(trajectory, design, fs[0], duration=duration, start=fs[0].time)
                cache[key] = float(max(found["peak_V"]))
        out.append(cache[key])
    return out


def summarize_ftc(cols: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Success with and without FTC, false alarms and missed detections, delays, isolation."""
    faulty = cols["fault_wheel"] >= 0
    healthy = ~faulty
    detected = cols["det_detected"].astype(bool)
    with np.errstate(invalid="ignore"):  # inf - inf on the runs without fault or alarm
        delay = cols["det_time_s"] - cols["fault_time_s"]
    right_wheel = detected & faulty & (cols["det_wheel"] == cols["fault_wheel"])
    if "det_isolated" in cols:  # an estimate naming several wheels is not an isolation (older folders lack it)
        right_wheel &= cols["det_isolated"].astype(bool)
    mean = lambda x: float(np.mean(x)) if x.size else None  # noqa: E731
    failing = faulty & ~cols["ftc_success"].astype(bool) if "ftc_feasible" in cols else np.zeros(0, dtype=bool)
    feasibility: dict[str, Any] = {}
    if "ftc_feasible" in cols:  # a folder written before these columns has none
        feasible = cols["ftc_feasible"].astype(bool)
        feasibility = {
            "success_rate_ftc_feasible": mean(cols["ftc_success"][feasible]),
            "infeasible_runs": int(np.sum(faulty & ~feasible)),
            "failing_ftc_runs": int(np.sum(failing)),
            "failing_ftc_runs_infeasible": int(np.sum(failing & ~feasible)),
        }
    return {
        **feasibility,
        "success_rate_nominal": mean(cols["success"]),
        "success_rate_ftc": mean(cols["ftc_success"]),
        "faulty_runs": int(np.sum(faulty)),
        "success_rate_faulty_nominal": mean(cols["success"][faulty]),
        "success_rate_faulty_ftc": mean(cols["ftc_success"][faulty]),
        "false_alarms": int(np.sum(detected & healthy)),
        "fault_free_runs": int(np.sum(healthy)),
        "missed_detections": int(np.sum(~detected & faulty)),
        "missed_detections_where_nominal_failed": int(np.sum(~detected & faulty & ~cols["success"].astype(bool))),
        "isolated_correctly": int(np.sum(right_wheel)),
        "detection_delay_s": (
            {f"p{p}": float(np.percentile(delay[detected & faulty], p)) for p in (50, 95)}
            if np.any(detected & faulty)
            else {}
        ),
        "by_kind": {
            str(k): {
                "runs": int(np.sum(faulty & (cols["fault_kind"] == k))),
                "nominal": mean(cols["success"][faulty & (cols["fault_kind"] == k)]),
                "ftc": mean(cols["ftc_success"][faulty & (cols["fault_kind"] == k)]),
            }
            for k in np.unique(cols["fault_kind"][faulty])
        }
        if np.any(faulty)
        else {},
    }
