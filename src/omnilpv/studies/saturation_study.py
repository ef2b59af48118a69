"""The saturation study in one call: ``saturation_study(out_dir)`` writes, for the paper's spec (Section 5 circle),
the designs compared (``designs.csv``/``.md``: largest vertex gain, certified set, time in saturation, settling
time), the decay rate against the set's size and the gain (``tradeoff.csv``, ``tradeoff.png/.svg``), the certified
ellipse over error trajectories from its boundary (``ellipse.png/.svg``), and the governor against the paper's
controller (``governor.csv``/``.md``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..control.design import Design, design
from ..control.governor import certified_set, govern
from ..control.saturation import saturation_design
from ..io import atomic_write
from ..robot.feasibility import check_trajectory
from ..robot.trajectory import Circle, Trajectory
from ..sim.batch import simulate_batch
from ..sim.figures import finish_plane, pyplot, save_figure
from ..sim.simulate import simulate

__all__ = ["saturation_study", "set_size", "compare"]


def set_size(d: Design, circle: Circle, duration: float) -> dict[str, float]:
    """Certified set of any design: semi-axes in the position plane, heading extent, box scale."""
    cs = certified_set(d, circle, duration=duration)
    plane = np.sqrt(cs.level * np.linalg.eigvalsh(d.X[np.ix_([0, 2], [0, 2])]))
    return {
        "position_semi_axis_min_m": float(plane[0]),
        "position_semi_axis_max_m": float(plane[1]),
        "heading_semi_axis_rad": float(np.sqrt(cs.level * d.X[4, 4])),
    }


def _write_table(rows: Sequence[dict[str, Any]], stem: Path) -> None:
    keys = list(rows[0])
    atomic_write(stem.with_suffix(".csv"), lambda p: _csv(p, keys, rows))
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else ("" if v is None else str(v))  # noqa: E731
    md = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    md += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]

    def _md(p: Path) -> None:
        p.write_text("\n".join(md) + "\n", encoding="utf-8")

    atomic_write(stem.with_suffix(".md"), _md)


def _csv(path: Path, keys: list[str], rows: Sequence[dict[str, Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def saturation_study(
    out_dir: str | Path, *, sigmas: Sequence[float] = (0.05, 0.1, 0.2, 0.4), n_boundary: int = 200, progress: Any = None
) -> dict[str, Any]:
    """Run the whole study and write its tables and figures into ``out_dir``; returns the tables."""
    out = Path(out_dir)
    circle, duration = Circle(), 20.0
    step = (
        (lambda msg: progress.set_description(msg) or progress.update()) if progress is not None else (lambda m: None)
    )

    step("designs at sigma = 0.1")
    designs = {
        "paper (ignore)": design(),
        "no saturation (avoid)": saturation_design(mode="avoid"),
        "saturated (allow)": saturation_design(mode="allow"),
    }
    table = []
    for name, d in designs.items():
        r = simulate(d, circle, duration=duration)
        table.append(
            {
                "design": name,
                "max_vertex_gain": d.max_gain,
                **set_size(d, circle, duration),
                "time_in_saturation_s": r.metrics["time_in_saturation_s"],
                "settling_time_s": r.metrics["settling_time_s"],
                "final_position_error_m": r.metrics["final_position_error_m"],
            }
        )
    _write_table(table, out / "designs")

    step("trade-off sweep")
    trade = []
    for sigma in sigmas:
        for name, make in (
            ("paper (ignore)", lambda s: design(sigma=s)),
            ("no saturation (avoid)", lambda s: saturation_design(mode="avoid", sigma=s)),
            ("saturated (allow)", lambda s: saturation_design(mode="allow", sigma=s)),
        ):
            try:
                d = make(sigma)
            except Exception as exc:  # noqa: BLE001 - an infeasible sigma is a data point, not a failure
                trade.append(
                    {
                        "sigma": sigma,
                        "design": name,
                        "max_vertex_gain": None,
                        "position_semi_axis_min_m": None,
                        "heading_semi_axis_rad": None,
                        "note": str(exc)[:80],
                    }
                )
                continue
            size = set_size(d, circle, duration)
            trade.append(
                {
                    "sigma": sigma,
                    "design": name,
                    "max_vertex_gain": d.max_gain,
                    "position_semi_axis_min_m": size["position_semi_axis_min_m"],
                    "heading_semi_axis_rad": size["heading_semi_axis_rad"],
                    "note": "",
                }
            )
    _write_table(trade, out / "tradeoff")
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    styles = {"paper (ignore)": "o-", "no saturation (avoid)": "s--", "saturated (allow)": "^:"}
    for name in designs:  # distinct markers and lines: avoid and allow may coincide on the left
        rows = [r for r in trade if r["design"] == name and r["max_vertex_gain"] is not None]
        ax1.semilogy(
            [r["sigma"] for r in rows],
            [r["position_semi_axis_min_m"] for r in rows],
            styles[name],
            label=name,
            ms=7 if "avoid" in name else 5,
        )
        ax2.semilogy([r["sigma"] for r in rows], [r["max_vertex_gain"] for r in rows], styles[name], label=name)
    ax1.set_xlabel("guaranteed decay rate σ [1/s]")
    ax1.set_ylabel("certified set: smallest position semi-axis [m]")
    ax2.set_xlabel("guaranteed decay rate σ [1/s]")
    ax2.set_ylabel("largest vertex gain [V per unit error]")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Decay rate against certified set and gain (Section 5 circle, ±12 V)")
    fig.tight_layout()
    save_figure(fig, out / "tradeoff")

    step("boundary runs")

    boundary: dict[str, Any] = {}
    trajectories: dict[str, np.ndarray] = {}
    for key, name in (("avoid", "no saturation (avoid)"), ("allow", "saturated (allow)")):
        d = designs[name]
        rng = np.random.default_rng(0)
        L = np.linalg.cholesky(d.X)
        z = rng.normal(size=(n_boundary, 6))
        e0 = (L @ (z / np.linalg.norm(z, axis=1, keepdims=True)).T).T
        batch = simulate_batch(
            d, circle, initial_state=circle.initial_reference_state() - e0, duration=duration, record_rate=20.0
        )
        e = batch.qr - batch.q
        V = np.einsum("rki,ij,rkj->rk", e, np.linalg.inv(d.X), e)
        boundary[key] = {
            "runs": n_boundary,
            "max_V_along_runs": float(V.max()),
            "max_V_at_end": float(V[:, -1].max()),
            "bound_at_end": float(np.exp(-2 * d.sigma * duration)),
            "runs_with_saturation": int(np.sum(batch.metrics["time_in_saturation_s"] > 0)),
            "diverged": int(np.sum(batch.status != 0)),
        }
        trajectories[key] = e
    avoid = designs["no saturation (avoid)"]
    e = trajectories["avoid"]
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    a = np.linspace(0, 2 * np.pi, 300)
    P = avoid.X[np.ix_([0, 2], [0, 2])]
    Lp = np.linalg.cholesky(P)
    ring = Lp @ np.vstack([np.cos(a), np.sin(a)])
    for k in range(min(n_boundary, 60)):
        ax.plot(e[k, :, 0], e[k, :, 2], "b-", lw=0.5, alpha=0.6)
    ax.plot(ring[0], ring[1], "r-", lw=2, label="certified set E (projection)")
    ax.plot(e[:60, 0, 0], e[:60, 0, 2], "k.", ms=3, label="starts on the boundary of E")
    finish_plane(
        ax,
        xlabel="e1 = x_r - x [m]",
        ylabel="e3 = y_r - y [m]",
        legend_loc="lower left",
        title="No-saturation design: error trajectories from the boundary of E",
    )
    save_figure(fig, out / "ellipse")

    step("governor")
    fast = Circle(radius=2.0, period=7.0)
    gov_rows = compare(
        designs["paper (ignore)"],
        avoid,
        circle,
        {
            "paper start (2 m off)": np.zeros(6),
            "far (6 m off)": np.array([-4.0, 0, 0, 0, 0, 0]),
            "heading error pi - 0.2": np.array([2.0, 0, 0, 0, np.pi - 0.2, 0]),
        },
        duration=40.0,
    )
    fast_avoid = saturation_design(trajectory=fast, duration=14.0, mode="avoid")
    peak = max(check_trajectory(fast, designs["paper (ignore)"].params, duration=7.0).peak_feedforward_V)
    fast_rows = compare(
        design(),
        fast_avoid,
        fast,
        {f"fast circle (T = 7 s, feedforward up to {peak:.1f} V), from rest at the origin": np.zeros(6)},
        duration=14.0,
    )
    gov_rows += fast_rows
    _write_table(gov_rows, out / "governor")
    return {"designs": table, "tradeoff": trade, "boundary": boundary, "governor": gov_rows}


def compare(
    design_paper: Design,
    design_governed: Design,
    trajectory: Trajectory,
    starts: dict[str, np.ndarray],
    *,
    duration: float,
) -> list[dict[str, Any]]:
    """The paper's controller (reference at the desired start) against the governed one, start by start."""

    rows = []
    for name, q0 in starts.items():
        plain = simulate(design_paper, trajectory, duration=duration, initial_state=q0)
        g = govern(design_governed, trajectory, q0, duration=duration)
        governed = simulate(design_governed, g.trajectory, duration=duration, initial_state=q0)
        for label, r in (("paper", plain), ("governed", governed)):
            m = r.metrics
            # errors against the desired path itself (the governed run's reference follows a joining path)
            p_d = trajectory.evaluate(r.t)[0]
            err = np.hypot(p_d[0] - r.q[:, 0], p_d[1] - r.q[:, 2])
            head = np.abs((p_d[2] - r.q[:, 4] + math.pi) % (2 * math.pi) - math.pi)
            rows.append(
                {
                    "start": name,
                    "controller": label,
                    "final_position_error_m": float(err[-1]),
                    "final_heading_error_rad": float(head[-1]),
                    "max_position_error_m": float(err.max()),
                    "time_in_saturation_s": m["time_in_saturation_s"],
                    "join_time_s": g.join_time if label == "governed" else None,
                    "lambda": g.fraction if label == "governed" else None,
                }
            )
    return rows
