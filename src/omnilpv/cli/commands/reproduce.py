"""``omnilpv reproduce``: Section 5 of the paper end to end."""

from __future__ import annotations

import argparse

from ..common import add_design_options, add_sim_options, design_and_run, experiment_from_args, open_output_folder

NAME = "reproduce"
HELP = "run the whole of Section 5: design, certificate, simulation, figures"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Reproduce Section 5 of the paper: design and certify the controller, run the 20 s circle "
        "experiment at 1 kHz, and write gains.json, trajectory.csv, metrics.json and Figs. 2-5 "
        "(PNG and SVG) into --out."
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    add_design_options(p)
    add_sim_options(p)


def run(args: argparse.Namespace, ui) -> None:
    exp = experiment_from_args(args, with_sim=True)
    with open_output_folder(args, NAME, params=args.params) as folder, ui.progress(5, "starting") as progress:
        design_and_run(exp, folder.path, progress, animation=False, engine=args.engine)
    print(f"results written to {folder.path}/")
