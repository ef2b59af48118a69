"""Which trajectories stay feasible under which hidden fault (saturation).
With a wheel hidden by its virtual actuator, the other wheels do its work: the plant gets
``N (u^r - c)`` instead of the feedforward ``u^r`` (23)-(26), with ``N = (B0 diag gamma)^+ B0``
and ``c`` the faulty wheel's extra voltage (:func:`omnilpv.fault.study.fault_feasibility`).
A trajectory is feasible under a fault when that voltage stays within ``+-u_max`` on every
wheel along the whole path, as :func:`omnilpv.robot.feasibility.check_trajectory` demands of
the nominal feedforward. The ``partial`` class (``gamma`` in [0.2, 1]) is checked at
``n_gamma`` values of ``gamma`` and reports the worst; a lost wheel's actuator also hides a
stuck one, whose voltage adds to ``c`` and is not covered here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..control.design import Design
from ..control.virtual_actuator import VA_KINDS, format_fault_spec, parse_fault_spec
from ..errors import ConfigError
from ..fault.study import fault_feasibility
from ..robot.trajectory import Trajectory
from ..robot.wheel_faults import WheelFault
from ..validate import number
from .experiment import Experiment

__all__ = ["hidden_fault_feasibility", "experiment_trajectories", "feasibility_lines"]


def _faults_of(wheel: int, kind: str, n_gamma: int) -> list[WheelFault]:
    if kind == "partial":
        lo, hi = VA_KINDS["partial"]
        return [WheelFault(wheel, "effectiveness", gamma=float(g)) for g in np.linspace(lo, hi, n_gamma)]
    return [WheelFault(wheel, kind)]


def hidden_fault_feasibility(
    design: Design,
    trajectories: Mapping[str, tuple[Trajectory, float]],
    *,
    faults: str = "all",
    rate: float = 200.0,
    n_gamma: int = 9,
) -> list[dict[str, Any]]:
    """One row per trajectory and fault (and one for the healthy robot): peak voltages against ``u_max``.

    Parameters
    ----------
    design
        Its robot gives the feedforward (the gains play no part).
    trajectories
        ``name: (trajectory, duration [s])``.
    faults
        A fault specification (:func:`omnilpv.control.virtual_actuator.parse_fault_spec`).

    Returns
    -------
    list of dict
        ``trajectory, fault ("none" or "kind@wheel"), peak_V (per wheel), max_peak_V, worst_wheel,
        u_max_V, feasible``.
    """
    if not isinstance(design, Design):
        raise ConfigError(f"design must be an omnilpv Design, got {type(design).__name__}")
    pairs = parse_fault_spec(faults, what="faults", n_wheels=design.params.n_wheels)
    rate = number("rate", rate, minimum=1.0, maximum=1e4, unit="Hz")
    if isinstance(n_gamma, bool) or not isinstance(n_gamma, int) or not 2 <= n_gamma <= 101:
        raise ConfigError(f"n_gamma must be an integer in [2, 101], got {n_gamma!r}")
    u_max = design.params.u_max
    rows = []
    for name, (trajectory, duration) in trajectories.items():
        if not isinstance(trajectory, Trajectory):
            raise ConfigError(f"trajectories[{name!r}] must be (Trajectory, duration), got {type(trajectory).__name__}")
        duration = number(
            f"trajectories[{name!r}] duration", duration, minimum=0.0, exclusive=True, maximum=1e5, unit="s"
        )
        # gamma = 1 leaves N = I and c = 0: the nominal feedforward, for reference
        cases = [("none", [WheelFault(0, "effectiveness", gamma=1.0)])]
        cases += [(format_fault_spec([(w, k)]), _faults_of(w, k, n_gamma)) for w, k in pairs]
        for label, fault_list in cases:
            peaks = np.max(
                [fault_feasibility(trajectory, design, f, duration=duration, rate=rate)["peak_V"] for f in fault_list],
                axis=0,
            )
            rows.append(
                {
                    "trajectory": name,
                    "fault": label,
                    "peak_V": peaks.tolist(),
                    "max_peak_V": float(np.max(peaks)),
                    "worst_wheel": int(np.argmax(peaks)),
                    "u_max_V": u_max,
                    "feasible": bool(np.all(peaks <= u_max)),
                }
            )
    return rows


def experiment_trajectories(paths: Sequence[str | Path]) -> dict[str, tuple[Trajectory, float]]:
    """``name: (trajectory, duration)`` of experiment files (the name is the file's stem)."""
    out: dict[str, tuple[Trajectory, float]] = {}
    for path in paths:
        exp = Experiment.from_toml(path)
        out[Path(path).stem if Path(path).stem not in out else str(path)] = (exp.trajectory, exp.duration)
    return out


def feasibility_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per trajectory: the faults under which its feedforward stays within ``+-u_max``, and the others."""
    lines = []
    for name in dict.fromkeys(r["trajectory"] for r in rows):
        mine = [r for r in rows if r["trajectory"] == name]
        ok = [r for r in mine if r["feasible"] and r["fault"] != "none"]
        bad = [r for r in mine if not r["feasible"] and r["fault"] != "none"]
        nominal = next(r for r in mine if r["fault"] == "none")
        line = f"{name}: |u| <= {nominal['u_max_V']:g} V; healthy peak {nominal['max_peak_V']:.2f} V; within under " + (
            ", ".join(f"{r['fault']} ({r['max_peak_V']:.2f} V)" for r in ok) or "no fault"
        )
        if bad:
            line += "; beyond under " + ", ".join(
                f"{r['fault']} ({r['max_peak_V']:.2f} V on wheel {r['worst_wheel']})" for r in bad
            )
        lines.append(line)
    return lines
