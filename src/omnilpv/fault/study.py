"""The fault study: the Section 5 circle with one wheel failing, nominal against fault-tolerant control.
For each fault kind (``gamma = 0.5``, lost, stuck at 0 V, stuck at +6 V, reversed polarity)
the same run twice, with realistic measurement noise: the nominal controller alone, and the
nominal controller with the detector and the switch to the certified virtual actuator. A table
(``fault_study.csv``, ``fault_study.md``) with the final, RMS and largest position error after
the fault, the time in saturation after it, and what the detector found (detected, when, which
wheel, the estimate, the delay); error and voltage figures (PNG and SVG). Before any run, the
feedforward under each fault is checked against the saturation (:func:`fault_feasibility`).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..control.design import Design, is_paper_model
from ..control.design import design as make_design
from ..control.virtual_actuator import (
    VirtualActuator,
    check_redundancy,
    design_body_matrix,
    hiding_matrix,
    virtual_actuator_bank,
)
from ..errors import ConfigError
from ..io import atomic_write, write_json
from ..robot.feasibility import feedforward_model
from ..robot.reference import feedforward_batch
from ..robot.trajectory import Circle, Trajectory
from ..robot.wheel_faults import WheelFault, back_emf_constant, back_emf_constants
from ..sim.batch import simulate_batch
from ..sim.figures import pyplot, save_figure
from ..sim.runs import BatchResult
from ..validate import number
from .detection import DetectorConfig
from .ftc import FTC

__all__ = [
    "STUDY_NOISE",
    "study_faults",
    "fault_feasibility",
    "FaultStudy",
    "fault_study",
    "write_fault_study",
]

#: Realistic sensors (as the campaign examples): 2 mm and 5 mrad on pose, 1 cm/s and 0.02 rad/s on velocities.
STUDY_NOISE = (0.002, 0.01, 0.002, 0.01, 0.005, 0.02)


def study_faults(wheel: int = 0, onset: float = 8.0) -> tuple[tuple[str, WheelFault], ...]:
    """The five faults of the study, by label."""
    return (
        ("gamma 0.5", WheelFault(wheel, "effectiveness", gamma=0.5, time=onset)),
        ("lost", WheelFault(wheel, "lost", time=onset)),
        ("stuck 0 V", WheelFault(wheel, "stuck", voltage=0.0, time=onset)),
        ("stuck +6 V", WheelFault(wheel, "stuck", voltage=6.0, time=onset)),
        ("reversed", WheelFault(wheel, "reversed", time=onset)),
    )


def fault_feasibility(
    trajectory: Trajectory,
    design: Design,
    fault: WheelFault,
    *,
    duration: float,
    rate: float = 200.0,
    start: float = 0.0,
) -> dict[str, Any]:
    """Peak voltages the hidden fault asks for along the path: ``|N (u^r - c)|`` per wheel, against ``u_max``.
    Feasible only where ``N`` hides the fault exactly (the other wheels span the body twists).

    The robot is taken on the path (heading, angular speed and velocity signs the path's) from ``start`` [s]
    to ``duration``; ``u^r`` is the feedforward (23)-(26), ``N`` and ``c`` those of the virtual actuator for
    the fault (:mod:`omnilpv.fault.ftc`). Feasible when every peak stays within the saturation.
    """
    params = design.params
    start = min(max(float(start), 0.0), float(duration))
    t = np.linspace(start, duration, max(2, int(np.ceil((duration - start) * rate)) + 1))
    p, dp, ddp = trajectory.evaluate(t)
    q = np.column_stack([p[0], dp[0], p[1], dp[1], p[2], dp[2]])
    g = np.ones(params.n_wheels)
    g[fault.wheel] = 0.0 if fault.kind in ("stuck", "lost") or abs(fault.gamma) < 0.2 else fault.gamma
    N, residual = hiding_matrix(g, design_body_matrix(params))
    if is_paper_model(params):
        ur = feedforward_batch(q, dp.T, ddp.T, params.coefficients())
        angle = p[2] + (fault.wheel + 1) * np.pi / 2.0
        speed = np.cos(angle) * dp[0] + np.sin(angle) * dp[1] + params.d * dp[2]
        kappa = back_emf_constant(params)
    else:  # any base: its least-norm feedforward, the wheel's rim speed g_j . nu and its own kappa_j
        ur = feedforward_model(params).feedforward(q.T, dp, ddp).T
        s, c_ = np.sin(p[2]), np.cos(p[2])
        nu = np.stack([c_ * dp[0] + s * dp[1], -s * dp[0] + c_ * dp[1], dp[2]], axis=1)
        speed = nu @ params.wheels.G[:, fault.wheel]
        kappa = float(back_emf_constants(params)[fault.wheel])
    c = np.zeros_like(ur)
    c[:, fault.wheel] = fault.voltage if fault.kind == "stuck" else (1.0 - abs(fault.gamma)) * kappa * speed
    if fault.kind == "reversed":
        c[:, fault.wheel] = 0.0
    uf = (ur - c) @ N.T
    peak = np.max(np.abs(uf), axis=0)
    return {
        "fault": fault.describe(),
        "peak_V": peak.tolist(),
        "u_max": params.u_max,
        # a fault the other wheels cannot hide (a lost wheel of three) is never feasible, whatever the voltages
        "feasible": bool(np.all(peak <= params.u_max) and residual < 1e-9),
        "hiding_residual": residual,
    }


@dataclass(frozen=True, eq=False)
class FaultStudy:
    """The runs of the study: ``rows`` (one per fault and controller), the two batches, the feasibility checks."""

    rows: list[dict[str, Any]]
    nominal: BatchResult
    ftc: BatchResult
    labels: tuple[str, ...]
    faults: tuple[WheelFault, ...]
    feasibility: list[dict[str, Any]]
    u_max: float


def fault_study(
    design: Design | None = None,
    *,
    wheel: int = 0,
    onset: float = 8.0,
    duration: float = 20.0,
    rate: float = 1000.0,
    trajectory: Trajectory | None = None,
    noise_std: Sequence[float] = STUDY_NOISE,
    seed: int = 0,
    bank: Mapping[tuple[int, str], VirtualActuator] | None = None,
    progress: Any = None,
) -> FaultStudy:
    """Run the study (see the module docstring); ``design`` defaults to the paper's."""
    step: Callable[[str], None] = (
        (lambda msg: progress.set_description(msg) or progress.update()) if progress is not None else (lambda m: None)
    )
    if not 0.0 < onset < duration:
        raise ConfigError(f"onset must lie inside the run (0, {duration:g}) s, got {onset!r}")
    design = make_design() if design is None else design
    wheel = int(number("wheel", wheel, minimum=0, maximum=design.params.n_wheels - 1, integer=True))
    check_redundancy(design.params, wheel)  # a base that cannot hide a lost wheel says so, before any work
    trajectory = Circle() if trajectory is None else trajectory
    step("virtual actuators (LMIs and certificates)")
    bank = virtual_actuator_bank(design, wheels=(wheel,)) if bank is None else bank
    labelled = study_faults(wheel, onset)
    labels = tuple(lab for lab, _ in labelled)
    faults = tuple(f for _, f in labelled)
    feasibility = [fault_feasibility(trajectory, design, f, duration=duration) for f in faults]
    noise = np.asarray(noise_std, dtype=float)
    detector = DetectorConfig(noise_std=tuple(noise))
    kw: dict[str, Any] = dict(
        faults=list(faults),
        duration=duration,
        rate=rate,
        noise_std=noise,
        seed=np.full(len(faults), seed),
        record_rate=min(rate, 100.0),
    )
    step("nominal controller")
    nominal = simulate_batch(design, trajectory, ftc=FTC(bank, detector=detector, reconfigure=False), **kw)
    step("nominal controller + detection + virtual actuator")
    ftc = simulate_batch(design, trajectory, ftc=FTC(bank, detector=detector), **kw)
    rows = []
    for i, (label, fault) in enumerate(labelled):
        for name, res in (("nominal", nominal), ("ftc", ftc)):
            m, d = res.metrics, res.detection
            estimate = d["voltage_V"][i] if d["kind"][i] == "stuck" else d["gamma"][i]
            rows.append(
                {
                    "fault": label,
                    "controller": name,
                    "wheel": fault.wheel,
                    "onset_s": fault.time,
                    "final_position_error_m": float(m["final_position_error_m"][i]),
                    "rms_position_error_after_fault_m": float(m["rms_position_error_after_m"][i]),
                    "max_position_error_after_fault_m": float(m["max_position_error_after_m"][i]),
                    "time_in_saturation_after_fault_s": float(m["time_in_saturation_after_s"][i]),
                    "diverged": bool(m["status"][i] != 0),
                    "detected": bool(d["detected"][i]),
                    "detection_time_s": float(d["detection_time_s"][i]),
                    "detection_delay_s": float(d["detection_time_s"][i] - fault.time)
                    if d["detected"][i]
                    else float("inf"),
                    "isolated_wheel": int(d["wheel"][i]),
                    "isolated": bool(d["isolated"][i]),
                    "estimated_kind": str(d["kind"][i]),
                    "estimate": float(estimate),
                    "switch_time_s": float(d["switch_time_s"][i]),
                    "virtual_actuator": str(d["va_class"][i]) or "-",
                    "feedforward_feasible_under_fault": feasibility[i]["feasible"],
                }
            )
    return FaultStudy(rows, nominal, ftc, labels, faults, feasibility, design.params.u_max)


def _markdown(rows: list[dict[str, Any]]) -> str:
    head = (
        "| fault | controller | final error [mm] | RMS after [mm] | max after [mm] | sat. after [s] | detected "
        "| delay [s] | wheel | kind | estimate | VA |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r['fault']} | {r['controller']} | {1e3 * r['final_position_error_m']:.2f} | "
            f"{1e3 * r['rms_position_error_after_fault_m']:.2f} | {1e3 * r['max_position_error_after_fault_m']:.2f} | "
            f"{r['time_in_saturation_after_fault_s']:.3f} | {'yes' if r['detected'] else 'no'} | "
            f"{r['detection_delay_s']:.3f} | {r['isolated_wheel']} | {r['estimated_kind']} | {r['estimate']:.3f} | "
            f"{r['virtual_actuator']} |"
        )
    return "\n".join(lines) + "\n"


def write_fault_study(study: FaultStudy, out_dir: str | Path) -> list[Path]:
    """``fault_study.csv``, ``fault_study.md``, ``fault_study.json`` and the figures into ``out_dir``."""
    out = Path(out_dir)
    rows = study.rows
    paths = []

    def write_csv(p: Path) -> None:
        with open(p, "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)

    paths.append(atomic_write(out / "fault_study.csv", write_csv))
    md = (
        "# Fault study: one wheel failing\n\n"
        + _markdown(rows)
        + "\nFeedforward under each hidden fault (peak |N (u^r - c)| per wheel, V):\n\n"
        + "".join(
            f"- {f['fault']}: {', '.join(f'{v:.2f}' for v in f['peak_V'])} "
            f"({'within' if f['feasible'] else 'beyond'} +-{f['u_max']:g} V)\n"
            for f in study.feasibility
        )
    )
    paths.append(atomic_write(out / "fault_study.md", lambda p: Path(p).write_text(md, encoding="utf-8")))
    paths.append(write_json(out / "fault_study.json", {"rows": rows, "feasibility": study.feasibility}))
    plt = pyplot()
    for what, ylabel in (("errors", "position error [m]"), ("voltages", "voltage [V]")):
        fig, axes = plt.subplots(
            len(study.labels), 2, figsize=(10, 2.2 * len(study.labels)), sharex=True, squeeze=False
        )
        for i, label in enumerate(study.labels):
            for col, (name, res) in enumerate((("nominal", study.nominal), ("nominal + FTC", study.ftc))):
                ax = axes[i, col]
                t = res.t
                if what == "errors":
                    err = np.hypot(res.desired[:, 0] - res.q[i, :, 0], res.desired[:, 1] - res.q[i, :, 2])
                    ax.semilogy(t, np.maximum(err, 1e-5), lw=1.0)
                else:
                    for j in range(res.u.shape[2]):
                        ax.plot(t, res.u[i, :, j], lw=0.8, label=f"u{j}")
                    ax.axhline(study.u_max, color="k", lw=0.5, ls=":")
                    ax.axhline(-study.u_max, color="k", lw=0.5, ls=":")
                ax.axvline(study.faults[i].time, color="r", lw=0.6, ls="--")
                det = res.detection
                if det["detected"][i]:
                    ax.axvline(det["detection_time_s"][i], color="g", lw=0.6, ls="--")
                ax.set_title(f"{label}: {name}", fontsize=9)
                ax.set_ylabel(ylabel, fontsize=8)
        axes[0, 1].legend(fontsize=7, loc="upper right") if what == "voltages" else None
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        fig.tight_layout()
        paths += save_figure(fig, out / f"fault_{what}")
        plt.close(fig)
    return paths
