"""What the commands share: options, the experiment from the options, writing a run's results."""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Iterator, Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from ..control.design import Design
from ..errors import ConfigError
from ..export.mcaplog import write_mcap
from ..export.rosbag2 import write_rosbag2
from ..extras import require
from ..io import check_output_file, write_json
from ..outputs import amend_folder, check_distinct, output_folder, same_file
from ..report import REPORT_NAME
from ..robot.params import RobotParams
from ..robot.trajectory import MAX_LENGTH, MAX_TIME, MIN_PERIOD, Circle
from ..sim.figures import animate_run, figure_errors, figure_inputs, figure_paths, figure_polytopes, save_figure
from ..sim.metrics import wrap_angle
from ..studies.experiment import Experiment, check_fields, parse_partition
from ..validate import number

DESIGN_DEFAULTS = {
    "params": None,
    "sigma": 0.1,
    "partition": "symmetric",
    "objective": "guaranteed_cost",
    "saturation": "ignore",
    "uncertainty": None,
    "lyapunov": "common",
}
SIM_DEFAULTS = {"radius": 2.0, "period": 20.0, "duration": 20.0, "rate": 1000.0}


def add_design_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        metavar="FILE",
        default=None,
        help="TOML file of robot parameters (Table 1 names: Kt, l, r, R, M, d, J, Bv, Bvn, Bw, "
        "Cv, Cvn, Cw, u_max); missing keys take the paper's values. Default: the paper's robot.",
    )
    p.add_argument(
        "--sigma",
        type=float,
        default=None,
        help="LMI region Re z < -sigma for the closed-loop poles, sigma >= 0 (default: 0.1, the paper's)",
    )
    p.add_argument(
        "--partition",
        default=None,
        help="switching regions of the heading: 'symmetric' (sectors that follow the base's symmetry; the "
        "paper's quadrants on its ring), 'quadrants' (the paper's), 'single' (one polytope; infeasible, shown "
        "for the record), or an integer N >= 3 of equal sectors (default: symmetric)",
    )
    p.add_argument(
        "--objective",
        default=None,
        choices=["guaranteed_cost", "min_gain", "feasibility"],
        help="what fixes the scale of the LMI solution: a guaranteed LQ cost (default), the smallest "
        "vertex gains, or the paper's bare feasibility problem with I <= X <= 1e6 I",
    )
    p.add_argument(
        "--saturation",
        default=None,
        choices=["ignore", "avoid", "allow"],
        help="the +-u_max limits: 'ignore' them (the paper's design, default), 'avoid' saturation inside "
        "a certified set, or 'allow' it there (generalised sector condition); the voltage budget is "
        "what the trajectory's feedforward leaves, and the certified set is written beside the gains",
    )
    p.add_argument(
        "--uncertainty",
        default=None,
        metavar="NAME=WIDTH,...",
        help="design for every robot of a box: relative half-widths of Table 1 parameters or (on the paper's "
        "ring) lumped coefficients, e.g. 'M=0.1,J=0.15,Bv=0.3' (each in [0, 1)); the design file then states "
        "what it promises (sets E, F and the time T) for the trajectory",
    )
    p.add_argument(
        "--lyapunov",
        default=None,
        choices=["common", "dilated", "parameter", "switched"],
        help="Lyapunov condition of the LMIs: one common X (default), or 'dilated' (common X with a slack "
        "G, objective min_gain or feasibility: a less conservative gain bound); the others are "
        "refused for the robot with the reason",
    )


def add_sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--radius", type=float, default=None, help="circle radius rho [m] (default: 2)")
    p.add_argument("--period", type=float, default=None, help="circle period T [s] (default: 20)")
    p.add_argument("--duration", type=float, default=None, help="simulated time [s] (default: 20)")
    p.add_argument("--rate", type=float, default=None, help="controller sample rate [Hz] (default: 1000)")
    p.add_argument(
        "--engine",
        default="compiled",
        choices=["compiled", "numpy", "c", "c-float"],
        help="closed-loop engine: compiled numba kernel (default), the plain NumPy loop, or the C code "
        "of `omnilpv export-c` compiled with the system's C compiler (c: double, c-float: float)",
    )


def add_config(p: argparse.ArgumentParser, *, required: bool = False, help: str | None = None) -> None:
    """``--config FILE``: the experiment file (``help``: what this command reads of it)."""
    p.add_argument(
        "--config",
        metavar="FILE",
        required=required,
        default=None,
        help=help
        or "TOML experiment file (robot, design, trajectory, simulation, checks; see examples/). "
        "It replaces the design and simulation options, which may then not be given.",
    )


def given(args: argparse.Namespace, names: Sequence[str]) -> list[str]:
    return [f"--{n}" for n in names if getattr(args, n, None) is not None]


def experiment_from_args(args: argparse.Namespace, *, with_sim: bool):
    """An Experiment from --config, or from the individual options (the paper's run by default)."""
    if getattr(args, "config", None) is not None:
        mixed = given(args, list(DESIGN_DEFAULTS) + (list(SIM_DEFAULTS) if with_sim else []))
        if mixed:
            raise ConfigError(f"--config replaces {', '.join(mixed)}: put those values in the config file")
        return Experiment.from_toml(args.config)
    opt = lambda name, defaults: defaults[name] if getattr(args, name, None) is None else getattr(args, name)  # noqa: E731
    # the options are checked here, by their names, before anything is read or designed
    check_fields({name: getattr(args, name, None) for name in ("sigma", "duration", "rate")}, lambda k: f"--{k}")
    if with_sim:
        check_fields({"duration": opt("duration", SIM_DEFAULTS), "rate": opt("rate", SIM_DEFAULTS)}, lambda k: f"--{k}")
        number("--radius", opt("radius", SIM_DEFAULTS), minimum=0.0, exclusive=True, maximum=MAX_LENGTH, unit="m")
        number("--period", opt("period", SIM_DEFAULTS), minimum=MIN_PERIOD, maximum=MAX_TIME, unit="s")
    partition = parse_partition(opt("partition", DESIGN_DEFAULTS), "--partition")
    params = RobotParams.paper() if getattr(args, "params", None) is None else RobotParams.from_toml(args.params)
    kw: dict[str, Any] = dict(
        params=params,
        sigma=opt("sigma", DESIGN_DEFAULTS),
        partition=partition,
        objective=opt("objective", DESIGN_DEFAULTS),
        saturation=opt("saturation", DESIGN_DEFAULTS),
        uncertainty=parse_uncertainty(getattr(args, "uncertainty", None)),
        lyapunov=opt("lyapunov", DESIGN_DEFAULTS),
    )
    if with_sim:
        kw.update(
            trajectory=Circle(radius=opt("radius", SIM_DEFAULTS), period=opt("period", SIM_DEFAULTS)),
            duration=opt("duration", SIM_DEFAULTS),
            rate=opt("rate", SIM_DEFAULTS),
            source="command line",
        )
    return Experiment(**kw)


def parse_uncertainty(text: str | None) -> dict[str, float] | None:
    """``--uncertainty 'M=0.1,J=0.15'`` as a mapping (the names and widths are checked by the design)."""
    if text is None:
        return None
    out: dict[str, float] = {}
    for item in (part.strip() for part in text.split(",")):
        name, sep, value = item.partition("=")
        try:
            width = float(value)
        except ValueError:
            width = None
        if not sep or not name.strip() or width is None or name.strip() in out:
            raise ConfigError(
                f"--uncertainty must be NAME=WIDTH pairs separated by commas, each name once "
                f"(e.g. 'M=0.1,J=0.15'), got {text!r}"
            )
        out[name.strip()] = width
    return out


def open_output_folder(args: argparse.Namespace, command: str, **inputs: Any):
    """:func:`omnilpv.outputs.output_folder` for ``--out``: checked, locked and given a manifest before long work.

    ``inputs``: the files the results depend on (``config=``, ``design=``, ``spec=``), hashed in the manifest.
    """
    return output_folder(
        args.out,
        command=command,
        argv=getattr(args, "cli_argv", None),
        inputs={k: v for k, v in inputs.items() if v is not None},
        writes=RUN_FILES,
    )


#: Files a run's folder holds (:func:`write_run`, :func:`save_design`): one that omnilpv did not write, or that
#: changed since, is refused before any work (any other name is refused when it is about to be written).
RUN_FILES = (
    "gains.json",
    "certified_set.json",
    "trajectory.csv",
    "trajectory.mcap",
    "trajectory_bag/metadata.yaml",
    "trajectory_bag/trajectory_bag.mcap",
    "metrics.json",
    *(
        f"{name}.{ext}"
        for name in ("fig2_polytopes", "fig3_paths", "fig4_errors", "fig5_inputs")
        for ext in ("png", "svg")
    ),
    "robot.gif",
)


def check_design_outputs(path: str | Path, saturation: str) -> Path:
    """Check ``--out`` of a design file (and the certified set beside it) before designing."""
    out = check_output_file(path)
    if saturation != "ignore":
        check_output_file(out.with_name("certified_set.json"), what="--out (its certified_set.json)")
    return out


def save_design(d: Design, path: Path) -> None:
    """The design file, and for a saturation-aware design its certified set beside it."""
    d.save(path)
    if "saturation" in d.extra:
        info = d.extra["saturation"]
        write_json(
            path.with_name("certified_set.json"),
            {
                "description": "E = {e : e^T X^-1 e <= 1}, e = q_r - q; invariant, and every error starting in E "
                f"converges at rate sigma = {d.sigma:g}"
                + (" without saturating any wheel" if info["mode"] == "avoid" else ""),
                "mode": info["mode"],
                "X": d.X.tolist(),
                "semi_axes": info["certified_set"],
                "error_box": info["error_box"],
                "box_scale": info["box_scale"],
                "headroom_V": info["headroom_V"],
                "certificate": info["certificate"],
            },
        )


LOG_FORMATS = ("csv", "mcap", "rosbag2")


def add_log_format(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--log-format",
        default="csv",
        metavar="FORMAT",
        help="trajectory log: csv (trajectory.csv, default), mcap (trajectory.mcap: JSON-schema channels "
        "for Foxglove, Lichtblick, Rerun, one message per sample), rosbag2 (trajectory_bag/: a ROS 2 bag of "
        "JointState, Imu, Odometry and the voltages, CDR in MCAP storage; the rosbag2 extra), or several, "
        "comma-separated (csv,rosbag2)",
    )


def log_formats(text: str) -> tuple[str, ...]:
    """``--log-format``: one or more of ``csv``, ``mcap``, ``rosbag2``, comma-separated (checked before any
    work, the rosbag2 extra included)."""
    formats = tuple(dict.fromkeys(f.strip() for f in str(text).split(",")))
    if not formats or any(f not in LOG_FORMATS for f in formats):
        raise ConfigError(f"--log-format must be csv, mcap or rosbag2, or several comma-separated, got {text!r}")
    if "rosbag2" in formats:
        require("rosbags", extra="rosbag2", feature="--log-format rosbag2")
    return formats


#: Which implementation of the controller each engine runs (the MuJoCo plant's loop runs the Python one).
CONTROLLER_OF_ENGINE = {
    "compiled": "numba kernel",
    "numpy": "Python Controller",
    "c": "exported C (double)",
    "c-float": "exported C (float)",
    "mujoco": "Python Controller",
}


def what_ran(result, exp) -> dict[str, Any]:
    """What a run's outputs record of what ran: the engine, the controller's implementation, the plant and the
    estimator (``"full state"`` without ``[sensors]``) and the controller hardware's timing."""
    return {
        "engine": result.engine,
        "controller": CONTROLLER_OF_ENGINE.get(result.engine, result.engine),
        "plant": "mujoco" if result.engine == "mujoco" else f"model ({exp.params.structure} structure)",
        "estimator": "full state" if result.q_hat is None else "extended Kalman filter",
        "timing": "ideal" if exp.timing is None or exp.timing.ideal else exp.timing.to_dict(),
    }


def write_run(
    design_obj,
    exp,
    result,
    out: Path,
    progress,
    extra: dict[str, Any],
    *,
    polytopes: bool,
    animation: bool,
    log_format: str = "csv",
) -> None:
    progress.set_description("writing results")
    formats = log_formats(log_format)
    if "csv" in formats:
        result.to_csv(out / "trajectory.csv")
    if "rosbag2" in formats:
        write_rosbag2(
            result,
            out / "trajectory_bag",
            params=exp.params,
            metadata={"design_sha256": str(design_obj.to_dict()["sha256"])},
        )
    if "mcap" in formats:
        write_mcap(
            result,
            out / "trajectory.mcap",
            u_max=exp.params.u_max,
            metadata={"design_sha256": str(design_obj.to_dict()["sha256"])},
        )
    metrics = dict(result.metrics)
    metrics["certificate"] = design_obj.certificate.to_dict()
    metrics["synthesis_time_s"] = design_obj.synthesis_time_s
    metrics["max_vertex_gain"] = design_obj.max_gain
    metrics["rate_hz"] = exp.rate
    metrics["trajectory"] = exp.trajectory.to_dict()
    metrics.update(what_ran(result, exp))
    if result.q_hat is not None:  # the errors above are the true state's; these are the estimate's
        gap = result.q_hat - result.q
        metrics["sensors"] = None if exp.sensors is None else exp.sensors.to_dict()
        metrics["estimate_position_rms_m"] = float(np.sqrt(np.mean(gap[:, 0] ** 2 + gap[:, 2] ** 2)))
        metrics["estimate_heading_rms_rad"] = float(np.sqrt(np.mean(wrap_angle(gap[:, 4]) ** 2)))
    metrics.update(extra)
    write_json(out / "metrics.json", metrics)
    progress.update()
    progress.set_description("drawing figures")
    if polytopes:
        save_figure(figure_polytopes(design_obj.partition), out / "fig2_polytopes")
    save_figure(figure_paths(result), out / "fig3_paths")
    save_figure(figure_errors(result), out / "fig4_errors")
    save_figure(figure_inputs(result, exp.params.u_max), out / "fig5_inputs")
    if animation:
        progress.set_description("animating")
        if exp.params.layout is None:
            animate_run(result, exp.params.d, out / "robot.gif")
        else:  # a base of its own: every wheel where it is
            layout = exp.params.layout
            positions = np.array([w.position for w in layout.wheels])
            drives = np.array([w.drive for w in layout.wheels])
            reach = float(np.max(np.hypot(positions[:, 0], positions[:, 1])))
            animate_run(result, reach, out / "robot.gif", wheels=(positions, drives))
    progress.update()
    m = result.metrics
    progress.write(
        f"final position error {m['final_position_error_m'] * 1e3:.3f} mm, heading error "
        f"{m['final_heading_error_rad'] * 1e3:.4f} mrad, reference within {m['max_reference_deviation_m'] * 1e3:.2e} mm "
        f"of the path, last saturation at {m['last_saturation_time_s']} s"
    )


def design_and_run(
    exp,
    out: Path,
    progress,
    *,
    animation: bool,
    engine: str = "compiled",
    log_format: str = "csv",
):
    progress.set_description("checking trajectory")
    check = exp.check()
    progress.update()
    progress.set_description("designing")
    start = time.perf_counter()
    d = exp.make_design()
    design_wall = time.perf_counter() - start
    save_design(d, out / "gains.json")
    progress.update()
    progress.set_description("simulating")
    result = exp.run(d, engine=engine)
    progress.update()
    write_run(
        d,
        exp,
        result,
        out,
        progress,
        {"design_wall_time_s": design_wall, "trajectory_check": check.to_dict()},
        polytopes=True,
        animation=animation,
        log_format=log_format,
    )
    return d, result


#: Options that name a file or folder a command writes, and options that name what it reads.
OUTPUT_OPTIONS = ("out", "json")
INPUT_OPTIONS = ("log", "config", "params", "design", "spec", "trajectories")


def check_output_paths(args: argparse.Namespace) -> None:
    """Before any work: no output path is an input path (links resolved, hard links by inode).

    A report's inputs are every file of its folder: ``--out`` may be an existing file there only if it
    is the folder's own ``report.html``.
    """
    outputs = {f"--{n}": getattr(args, n) for n in OUTPUT_OPTIONS if getattr(args, n, None) is not None}
    inputs = {f"--{n}": getattr(args, n) for n in INPUT_OPTIONS if getattr(args, n, None) is not None}
    if getattr(args, "command", None) == "report" and isinstance(getattr(args, "folder", None), str):
        inputs["DIR"] = args.folder
        if args.out is not None:
            _check_report_out(Path(args.folder), Path(args.out))
    check_distinct(outputs, inputs)  # an empty or NUL-bearing name is refused where it is used


def _check_report_out(folder: Path, out: Path) -> None:
    if not folder.is_dir() or not (out.exists() or out.is_symlink()):
        return
    default = folder / REPORT_NAME
    if same_file(out, default):
        return
    inside = Path(os.path.realpath(out)).is_relative_to(os.path.realpath(folder))
    if not inside:
        try:
            st = os.stat(out)
        except OSError:
            return
        inside = st.st_nlink > 1 and any(
            (e.stat(follow_symlinks=False).st_ino, e.stat(follow_symlinks=False).st_dev) == (st.st_ino, st.st_dev)
            for e in _files_below(folder)
        )
    if inside:
        raise ConfigError(
            f"--out {str(out)!r} is a file of DIR {str(folder)!r}, which the report reads: choose another --out "
            f"(the default is DIR/{REPORT_NAME})"
        )


def _files_below(folder: Path, most: int = 200_000) -> Iterator[os.DirEntry]:
    stack, seen = [folder], 0
    while stack and seen < most:
        try:
            entries = list(os.scandir(stack.pop()))
        except OSError:
            continue
        for entry in entries:
            seen += 1
            if entry.is_dir(follow_symlinks=False):
                stack.append(Path(entry.path))
            elif entry.is_file(follow_symlinks=False):
                yield entry


def report_folder(args: argparse.Namespace):
    """``omnilpv report``: the folder its page lands in, if omnilpv wrote it, lists the page (:func:`amend_folder`)."""
    if getattr(args, "command", None) != "report":
        return nullcontext()
    target = Path(args.folder) / REPORT_NAME if args.out is None else Path(args.out)
    return amend_folder(target.parent, command="report")


def report_beside(args: argparse.Namespace):
    """``--report`` of a command: ``DIR/report.html`` joins the manifest of the folder the command wrote."""
    if not getattr(args, "report", False) or getattr(args, "out", None) is None:
        return nullcontext()
    return amend_folder(Path(args.out), command="report")
