"""``omnilpv validate``: the experiment on model (1)-(6) and on the MuJoCo robot, side by side."""

from __future__ import annotations

import argparse

from ...export.mcaplog import write_mcap
from ...export.rosbag2 import write_rosbag2
from ...studies.experiment import Experiment
from ...validate import count, number
from ..common import add_config, add_log_format, log_formats, open_output_folder

NAME = "validate"
HELP = "run the experiment on the model and on the MuJoCo robot; identify, redesign, compare"

_STAGES = 9


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Validate the loop on the MuJoCo robot built from the config's robot and [robot.mechanics]: "
        "the same design on model (1)-(6) and on MuJoCo, then an excitation log of the MuJoCo robot, "
        "identification of the lumped coefficients, a design on them and its run on MuJoCo; physics "
        "checks (mass, inertia, steady states, contacts, roller ripple). Writes robot.xml (open it "
        "with `python -m mujoco.viewer --mjcf robot.xml`), trajectory_*.csv, excitation_log.csv, "
        "robot_identified.toml, steady_states.csv, ripple.csv, metrics.json and Figs. 3-5 with "
        "every run into --out."
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    add_config(
        p,
        help="TOML experiment file, with an optional [robot.mechanics] table (default: the paper's "
        "Section 5 run on the default mechanics)",
    )
    p.add_argument(
        "--identify-duration",
        type=float,
        default=40.0,
        metavar="S",
        help="length of the excitation log identified from [s] (default: 40)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the excitation's phases (default: 0)")
    p.add_argument("--no-checks", action="store_true", help="skip the physics checks and the ripple study")
    p.add_argument(
        "--no-animation",
        action="store_true",
        help="skip the animation (robot_mujoco.gif rendered offscreen, or robot.gif from matplotlib)",
    )
    add_log_format(p)  # mcap and rosbag2 add trajectory_*.mcap, trajectory_*_bag/ beside the CSVs it always writes


def run(args: argparse.Namespace, ui) -> None:
    # MuJoCo takes a second to import: only the commands that use it load it
    from ...plants.mjcf import robot_mjcf
    from ...plants.mujoco_plant import steps_per_sample
    from ...studies.model_validation import mechanics_from_config, validate

    formats = log_formats(args.log_format)
    duration = number("--identify-duration", args.identify_duration, minimum=10.0, maximum=600.0, unit="s")
    seed = count("--seed", args.seed, minimum=0, maximum=2**32 - 1)
    exp = Experiment() if args.config is None else Experiment.from_toml(args.config)
    mechanics = mechanics_from_config(args.config)
    robot_mjcf(exp.params, mechanics)  # mechanics that cannot keep M and J, or close the rim: refused before work
    steps_per_sample(mechanics.timestep, 1.0 / exp.rate)
    exp.check()
    with (
        open_output_folder(args, NAME, config=args.config) as folder,
        ui.progress(_STAGES, "building the MuJoCo robot") as progress,
    ):
        first = [True]

        def stage(message: str) -> None:
            if not first[0]:
                progress.update()
            first[0] = False
            progress.set_description(message)

        result = validate(
            exp,
            mechanics,
            folder.path,
            identify_duration=duration,
            seed=seed,
            checks=not args.no_checks,
            animation=not args.no_animation,
            progress=stage,
        )
        if "mcap" in formats:
            for name, run_result in result.runs.items():
                write_mcap(run_result, folder.path / f"trajectory_{name}.mcap", u_max=exp.params.u_max)
        if "rosbag2" in formats:  # the joint states are the rolling of each run's state
            for name, run_result in result.runs.items():
                write_rosbag2(run_result, folder.path / f"trajectory_{name}_bag", params=exp.params)
        progress.update()
    tracking = result.metrics["tracking"]
    for name, row in tracking.items():
        print(
            f"{name}: final position error {row['final_position_error_m'] * 1e3:.2f} mm, "
            f"heading {row['final_heading_error_rad'] * 1e3:.2f} mrad"
        )
    print(f"results written to {folder.path}/")
