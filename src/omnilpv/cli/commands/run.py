"""``omnilpv run``: a whole experiment from a TOML file."""

from __future__ import annotations

import argparse

from ..common import add_config, add_log_format, design_and_run, experiment_from_args, log_formats, open_output_folder

NAME = "run"
HELP = "a whole experiment from a TOML file: design, checks, simulation, figures"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Design and certify, check the trajectory (feedforward within the saturation, |omega| within "
        "the polytope), simulate, and write gains.json, trajectory.csv, metrics.json, Figs. 2-5 and an "
        "animation (robot.gif) into --out (default: results/)."
    )
    add_config(p, required=True)
    p.add_argument("--out", metavar="DIR", default="results", help="output folder (default: results)")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF animation")
    add_log_format(p)


def run(args: argparse.Namespace, ui) -> None:
    log_formats(args.log_format)  # a bad format is refused before any work
    exp = experiment_from_args(args, with_sim=True)
    with open_output_folder(args, NAME, config=args.config) as folder, ui.progress(5, "starting") as progress:
        design_and_run(exp, folder.path, progress, animation=not args.no_animation, log_format=args.log_format)
    print(f"results written to {folder.path}/")
