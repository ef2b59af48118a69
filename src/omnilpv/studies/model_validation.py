"""Validation of the loop on a robot that is not its own model: the MuJoCo robot.
:func:`validate` runs an experiment (the paper's Section 5 by default) twice with the same
design, once on model (1)-(6) and once on the MuJoCo robot, then logs the MuJoCo robot under
an open-loop excitation, identifies the lumped coefficients from that log, designs on them
and runs that design on the MuJoCo robot too. Beside the runs it checks the physics of the
MuJoCo robot against Table 1 and the model: mass and vertical inertia, steady speeds under
constant voltages at two headings, contact of every wheel at every step, and the roller
polygon effect (chassis-height and heading-rate ripple) against the roller count and shape.
Everything lands in one folder: ``robot.xml``, CSVs, ``metrics.json``, figures (PNG, SVG).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..control.design import design
from ..errors import ConfigError
from ..extras import require
from ..io import atomic_write, read_toml, write_json
from ..plants.excite import excite_mujoco
from ..plants.mjcf import Mechanics, joint_friction
from ..plants.mujoco_plant import MujocoPlant, simulate_mujoco
from ..plants.render import render_gif
from ..robot.identification import COEFFICIENT_NAMES, identify
from ..robot.params import RobotParams
from ..sim.figures import animate_run, finish_plane, pyplot, save_figure
from ..sim.metrics import wrap_angle
from ..sim.simulate import Result
from .experiment import Experiment

mujoco = require("mujoco", extra="mujoco", feature="the validation study")

__all__ = ["mechanics_from_config", "physics_checks", "ripple_study", "validate", "Validation"]

Progress = Callable[[str], None]


def mechanics_from_config(path: str | Path | None) -> Mechanics:
    """The ``[robot.mechanics]`` table of an experiment file (defaults when absent)."""
    if path is None:
        return Mechanics()
    data = read_toml(path, "experiment file")
    robot = data.get("robot", {})
    table = robot.get("mechanics", {}) if isinstance(robot, dict) else {}
    return Mechanics.from_mapping(table, source=f"{path}: [robot.mechanics]")


def composed_inertia(plant: MujocoPlant) -> tuple[float, float]:
    """Total mass and vertical inertia about the chassis origin, as MuJoCo composes the bodies."""
    model, data = plant.model, plant.data
    mujoco.mj_forward(model, data)
    centre = data.xpos[plant.chassis]
    inertia = 0.0
    for body in range(1, model.nbody):
        rot = data.ximat[body].reshape(3, 3)
        dx, dy = data.xipos[body][:2] - centre[:2]
        inertia += (rot @ np.diag(model.body_inertia[body]) @ rot.T)[2, 2] + model.body_mass[body] * (dx * dx + dy * dy)
    return float(model.body_subtreemass[plant.chassis]), float(inertia)


def _steady(
    plant: MujocoPlant, u: np.ndarray, theta: float, settle: float = 2.0, average: float = 0.5, monitor: bool = False
) -> tuple[np.ndarray, bool]:
    plant.reset(np.array([0.0, 0.0, 0.0, 0.0, theta, 0.0]))
    plant.hold(u, settle)
    samples, touching = [], []
    for _ in range(10):
        plant.hold(u, average / 10, monitor=(lambda: touching.append(plant.wheels_in_contact())) if monitor else None)
        samples.append(plant.state())
    q = np.mean(samples, axis=0)
    c, s = math.cos(q[4]), math.sin(q[4])
    body = np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])
    return body, bool(np.all(touching)) if monitor else True


def physics_checks(
    params: RobotParams,
    mechanics: Mechanics,
    *,
    voltages: tuple[float, ...] = (3.0, 6.0, 9.0),
    headings: tuple[float, ...] = (0.0, math.pi / 4),
) -> dict[str, Any]:
    """Mass, inertia and steady states of the MuJoCo robot against Table 1 and model (1)-(6)."""
    plant = MujocoPlant(params, mechanics=mechanics)
    mass, inertia = composed_inertia(plant)
    co = params.coefficients()
    motor = params.l**2 * params.Kt**2 / (params.r**2 * params.R)  # one shorted motor at the rim [N s/m]
    rows = []
    all_touching = True
    for motion in ("front", "normal", "spin"):
        for v in voltages:
            for theta in headings:
                if motion == "front":
                    u, k, model = np.array([0.0, -v, 0.0, v]), 0, -(co.b * 2 * v + co.K11) / co.A11
                elif motion == "normal":
                    u, k, model = np.array([v, 0.0, -v, 0.0]), 1, -(co.b * 2 * v + co.K22) / co.A22
                else:
                    u, k, model = np.full(4, v), 2, -(co.b3 * 4 * v + co.K33) / co.A33
                body, touching = _steady(plant, u, theta, monitor=True)
                all_touching &= touching
                if motion == "spin" and mechanics.bearing_friction:
                    # the hinges carry d^2 (Bv + Bvn) and d (Cv + Cvn) in rotation (omnilpv.plants.mjcf)
                    drive = 4 * params.d * params.l * params.Kt * v / (params.r * params.R)
                    wheel_level = (drive - params.d * (params.Cv + params.Cvn)) / (
                        4 * params.d**2 * motor + params.d**2 * (params.Bv + params.Bvn)
                    )
                else:
                    wheel_level = model
                rows.append(
                    {
                        "motion": motion,
                        "volts": v,
                        "heading_rad": theta,
                        "mujoco": float(body[k]),
                        "model": float(model),
                        "relative_difference": float(body[k] / model - 1.0),
                        "wheel_level_prediction": float(wheel_level),
                        "difference_to_wheel_level": float(body[k] / wheel_level - 1.0),
                        "cross_motion": float(np.linalg.norm(np.delete(body, k))),
                    }
                )
    damping, frictionloss = joint_friction(params)
    return {
        "mass_kg": {"mujoco": mass, "table1": params.M, "relative_difference": mass / params.M - 1.0},
        "vertical_inertia_kgm2": {
            "mujoco": inertia,
            "table1": params.J,
            "relative_difference": inertia / params.J - 1.0,
        },
        "steady_states": rows,
        "every_wheel_touches_at_every_step": all_touching,
        "wheel_hinges": {
            "damping_Nms": damping.tolist(),
            "frictionloss_Nm": frictionloss.tolist(),
            "rotation_viscous_Nms": params.d**2 * (params.Bv + params.Bvn),
            "paper_Bw": params.Bw,
            "rotation_coulomb_Nm": params.d * (params.Cv + params.Cvn),
            "paper_Cw": params.Cw,
        },
        "explanation": (
            "Front and normal motion: the wheel hinges carry the paper's Bv, Bvn, Cv, Cvn, so MuJoCo should match "
            "the model up to the rim's rolling resistance (roller transitions under soft contacts, a few tenths of "
            "a newton) and the wheels' inertia (transients only). Spin: wheel bearings cannot give three "
            "independent body-level frictions; in rotation they give d^2 (Bv + Bvn) viscous and d (Cv + Cvn) "
            "Coulomb friction instead of the paper's Bw and Cw (2.6 times Cw), so the spin rate is lower than the "
            "model's, most at low voltage; 'wheel_level_prediction' is the force balance with that friction."
        ),
    }


def ripple_study(
    params: RobotParams,
    mechanics: Mechanics,
    *,
    counts: tuple[int, ...] = (16, 24, 32),
    shapes: tuple[Literal["ellipsoid", "capsule"], ...] = ("ellipsoid", "capsule"),
    volts: float = 6.0,
) -> list[dict[str, Any]]:
    """Chassis-height and heading-rate ripple in steady front motion, per roller count and shape."""
    rows = []
    for shape in shapes:
        for n in counts:
            mech = replace(mechanics, roller_count=n, roller_shape=shape, roller_radius=None)
            plant = MujocoPlant(params, mechanics=mech)
            plant.reset()
            u = np.array([0.0, -volts, 0.0, volts])
            plant.hold(u, 1.5)
            heights: list[float] = []
            rates: list[float] = []

            def monitor(heights: list[float] = heights, rates: list[float] = rates, plant: MujocoPlant = plant) -> None:
                heights.append(plant.chassis_height())
                rates.append(plant.data.qvel[5])

            t0 = time.perf_counter()
            plant.hold(u, 0.5, monitor=monitor)
            elapsed = time.perf_counter() - t0
            q = plant.state()
            rows.append(
                {
                    "roller_shape": shape,
                    "roller_count": n,
                    "height_ripple_mm": float(np.ptp(heights) * 1e3),
                    "heading_rate_ripple_rad_s": float(np.ptp(rates)),
                    "front_speed_m_s": float(q[1]),
                    "steps_per_second": len(heights) / elapsed,
                    "real_time_factor": len(heights) * plant.timestep / elapsed,
                }
            )
    return rows


def _tracking(result: Result) -> dict[str, Any]:
    keep = (
        "final_position_error_m",
        "final_heading_error_rad",
        "rms_position_error_after_settle_window_m",
        "max_position_error_after_settle_window_m",
        "settling_time_s",
        "time_in_saturation_s",
        "control_effort_V2s",
        "mujoco_steps_per_second",
        "mujoco_real_time_factor",
    )
    return {k: result.metrics[k] for k in keep if k in result.metrics}


def _mismatch(a: Result, b: Result) -> dict[str, float]:
    distance = np.hypot(a.q[:, 0] - b.q[:, 0], a.q[:, 2] - b.q[:, 2])
    heading = np.abs(wrap_angle(a.q[:, 4] - b.q[:, 4]))
    return {
        "max_path_distance_m": float(distance.max()),
        "rms_path_distance_m": float(np.sqrt(np.mean(distance**2))),
        "final_path_distance_m": float(distance[-1]),
        "max_heading_difference_rad": float(heading.max()),
        "rms_voltage_difference_V": float(np.sqrt(np.mean((a.u - b.u) ** 2))),
    }


_STYLES = {
    "model": ("b-", "model (1)-(6)"),
    "mujoco": ("m-", "MuJoCo, paper's design"),
    "mujoco_identified": ("g-", "MuJoCo, design on identified coefficients"),
}


def _figures(runs: dict[str, Result], u_max: float, out: Path) -> list[Path]:
    plt = pyplot()
    written: list[Path] = []
    first = next(iter(runs.values()))
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(first.desired[:, 0], first.desired[:, 1], "k-", lw=2.5, label="desired")
    for name, r in runs.items():
        style, label = _STYLES[name]
        ax.plot(r.q[:, 0], r.q[:, 2], style, lw=1.0, label=label)
    finish_plane(ax, xlabel="x [m]", ylabel="y [m]", title="Fig. 3: model and MuJoCo robot")
    written += save_figure(fig, out / "fig3_paths")
    fig, axes = plt.subplots(3, 2, figsize=(9, 7), sharex=True)
    labels = ("e1 [m]", "e2 [m/s]", "e3 [m]", "e4 [m/s]", "e5 [rad]", "e6 [rad/s]")
    for i, ax in enumerate(axes.T.ravel()):
        for name, r in runs.items():
            style, label = _STYLES[name]
            ax.plot(r.t, r.errors[:, i], style, lw=0.8, label=label)
        ax.set_ylabel(labels[i], fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 4: tracking errors, model and MuJoCo")
    fig.tight_layout()
    written += save_figure(fig, out / "fig4_errors")
    fig, axes = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
    for j, ax in enumerate(axes):
        for name, r in runs.items():
            style, label = _STYLES[name]
            ax.plot(r.t, r.u[:, j], style, lw=0.8, label=label)
        for level in (-u_max, u_max):
            ax.axhline(level, color="r", ls="--", lw=0.8)
        ax.set_ylabel(f"u{j} [V]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"Fig. 5: control inputs, model and MuJoCo (saturation at ±{u_max:g} V)")
    fig.tight_layout()
    written += save_figure(fig, out / "fig5_inputs")
    return written


def _csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    header = list(rows[0])

    def write(p: Path) -> None:
        with open(p, "w", encoding="utf-8") as fh:
            fh.write(",".join(header) + "\n")
            for row in rows:
                cells = (f"{row[k]:.10g}" if isinstance(row[k], float) else str(row[k]) for k in header)
                fh.write(",".join(cells) + "\n")

    return atomic_write(path, write)


@dataclass(frozen=True, eq=False)
class Validation:
    """What :func:`validate` measured; ``metrics`` is what ``metrics.json`` holds."""

    runs: dict
    metrics: dict
    files: list


def validate(
    exp: Experiment,
    mechanics: Mechanics,
    out: str | Path,
    *,
    identify_duration: float = 40.0,
    seed: int = 0,
    checks: bool = True,
    animation: bool = True,
    progress: Progress | None = None,
) -> Validation:
    """Run the validation study of the module docstring, writing into the folder ``out``."""
    if not isinstance(exp, Experiment):
        raise ConfigError(f"exp must be an Experiment, got {type(exp).__name__}")
    if not isinstance(mechanics, Mechanics):
        raise ConfigError(f"mechanics must be a Mechanics, got {type(mechanics).__name__}")
    say = progress or (lambda _msg: None)
    out = Path(out)
    plant = MujocoPlant(exp.params, mechanics=mechanics)
    files = [plant.write_xml(out / "robot.xml")]
    say("designing on the model")
    d = exp.make_design()
    say("simulating the model")
    runs = {"model": exp.run(d)}
    say("simulating the MuJoCo robot (paper's design)")
    sim: dict[str, Any] = dict(duration=exp.duration, rate=exp.rate, initial_state=np.array(exp.initial_state))
    frames: list[np.ndarray] = []
    runs["mujoco"] = simulate_mujoco(d, exp.trajectory, plant=plant, frames=frames, frame_period=0.2, **sim)
    say(f"exciting the MuJoCo robot for {identify_duration:g} s")
    log = excite_mujoco(plant, duration=identify_duration, rate=exp.rate, seed=seed)
    files.append(log.to_csv(out / "excitation_log.csv"))
    say("identifying the coefficients")
    ident = identify(log, u_max=exp.params.u_max)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a diagnostic fit: its warnings would repeat the first one's
        newton = identify(log, u_max=exp.params.u_max, structure="rigid")
    files.append(ident.to_toml(out / "robot_identified.toml"))
    identified = RobotParams.from_coefficients(ident.coefficients, like=exp.params)
    say("designing on the identified coefficients")
    d_id = design(
        identified, sigma=exp.sigma, partition=exp.partition, objective=exp.objective, omega_max=exp.omega_max
    )
    say("simulating the MuJoCo robot (identified design)")
    runs["mujoco_identified"] = simulate_mujoco(d_id, exp.trajectory, plant=plant, **sim)
    for name, r in runs.items():
        files.append(r.to_csv(out / f"trajectory_{name}.csv"))
    nominal = exp.params.coefficients()
    metrics: dict[str, Any] = {
        "mechanics": mechanics.to_dict(),
        "tracking": {name: _tracking(r) for name, r in runs.items()},
        "mismatch_model_vs_mujoco": _mismatch(runs["model"], runs["mujoco"]),
        "identification": ident.to_dict()
        | {
            "relative_to_nominal": {
                n: getattr(ident.coefficients, n) / getattr(nominal, n) - 1.0 for n in COEFFICIENT_NAMES
            },
            "log_s": identify_duration,
            "newton_structure": {
                "nrmse_holdout": newton.nrmse,
                "coefficients": newton.to_dict()["coefficients"],
                "note": "the same coefficients in a rigid body's equations (no omega J v term "
                "of (2), (4)); a lower NRMSE here is evidence of that model term",
            },
        },
        "targets": {
            "paper_design_final_position_error_m<=0.02": runs["mujoco"].metrics["final_position_error_m"] <= 0.02,
            "paper_design_final_heading_error_rad<=0.01": runs["mujoco"].metrics["final_heading_error_rad"] <= 0.01,
            "identified_design_final_position_error_m<=0.01": runs["mujoco_identified"].metrics[
                "final_position_error_m"
            ]
            <= 0.01,
        },
    }
    if checks:
        say("checking the physics (mass, inertia, steady states, contacts, ripple)")
        metrics["physics"] = physics_checks(exp.params, mechanics)
        files.append(_csv(out / "steady_states.csv", metrics["physics"]["steady_states"]))
        ripple = ripple_study(exp.params, mechanics)
        metrics["ripple"] = ripple
        files.append(_csv(out / "ripple.csv", ripple))
    say("writing figures and the animation")
    files += _figures(runs, exp.params.u_max, out)
    gif, reason = render_gif(plant, frames, out / "robot_mujoco.gif") if animation else (None, "")
    if not animation:
        metrics["animation"] = None
    elif gif is None:  # the matplotlib top view instead, and one line saying why
        warnings.warn(
            f"validate: MuJoCo animation not rendered, {reason}; robot.gif is the matplotlib top view", stacklevel=2
        )
        gif = animate_run(runs["mujoco"], exp.params.d, out / "robot.gif")
        metrics["animation"] = {"file": gif.name, "renderer": "matplotlib", "reason": reason}
    else:
        metrics["animation"] = {"file": gif.name, "renderer": "mujoco offscreen", "frames": len(frames)}
    if gif is not None:
        files.append(gif)
    files.append(write_json(out / "metrics.json", metrics))
    return Validation(runs, metrics, files)
