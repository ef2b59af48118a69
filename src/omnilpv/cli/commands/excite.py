"""``omnilpv excite``: drive the robot open loop with a multisine and write the log CSV."""

from __future__ import annotations

import argparse

from ...io import check_output_file
from ...robot.params import RobotParams
from ...studies.experiment import Experiment
from ...validate import count, number
from ..common import add_config

NAME = "excite"
HELP = "log the robot (MuJoCo or the model) under a multisine excitation, for `omnilpv identify`"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Drive the robot open loop with multisine voltages in its front, normal and spin directions "
        "(every lumped coefficient excited, voltages within +-u_max, a weak pull to the start bounding "
        "the area covered) and write the log t,x,vx,y,vy,theta,omega,u0..u3 as CSV."
    )
    p.add_argument(
        "--plant",
        choices=("mujoco", "model"),
        default="mujoco",
        help="the MuJoCo robot (default) or model (1)-(6) itself",
    )
    p.add_argument("--out", metavar="LOG.csv", required=True, help="log file to write")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="length of the log [s] (default: 60)")
    p.add_argument("--rate", type=float, default=1000.0, help="sample rate of the log [Hz] (default: 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the multisine phases (default: 0)")
    add_config(p, help="experiment file whose [robot] (and [robot.mechanics]) is driven (default: the paper's)")


def run(args: argparse.Namespace, ui) -> None:
    # MuJoCo takes a second to import: only the commands that use it load it
    from ...plants.excite import excite_model, excite_mujoco
    from ...plants.mujoco_plant import MujocoPlant
    from ...studies.model_validation import mechanics_from_config

    out = check_output_file(args.out)
    duration = number("--duration", args.duration, minimum=1.0, maximum=3600.0, unit="s")
    rate = number("--rate", args.rate, minimum=10.0, maximum=1e5, unit="Hz")
    seed = count("--seed", args.seed, minimum=0, maximum=2**32 - 1)
    params = RobotParams.paper() if args.config is None else Experiment.from_toml(args.config).params
    with ui.progress(1, f"exciting the {args.plant} for {duration:g} s") as progress:
        if args.plant == "model":
            log = excite_model(params.coefficients(), duration=duration, rate=rate, seed=seed)
        else:
            plant = MujocoPlant(params, mechanics=mechanics_from_config(args.config))
            log = excite_mujoco(plant, duration=duration, rate=rate, seed=seed)
        progress.update()
    log.to_csv(out)
    print(f"{log.t.size} samples written to {out}")
