"""``omnilpv simulate``: run a saved design (re-certified on load) or a config's design."""

from __future__ import annotations

import argparse
import dataclasses
import warnings

from ...control.design import Design
from ...errors import ConfigError
from ..common import (
    add_config,
    add_log_format,
    add_sim_options,
    experiment_from_args,
    log_formats,
    open_output_folder,
    write_run,
)

NAME = "simulate"
HELP = "simulate a design, write trajectory, metrics and figures"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Run the closed loop of a saved design (its certificate is checked again) or of a config's "
        "design, and write trajectory.csv, metrics.json and Figs. 3-5 into --out."
    )
    p.add_argument(
        "--design",
        metavar="FILE",
        default=None,
        help="design file written by `omnilpv design`; with --config, the config's robot is simulated "
        "with it (a warning if it is not the robot the design was made for)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    add_config(p)
    add_sim_options(p)
    add_log_format(p)


def run(args: argparse.Namespace, ui) -> None:
    if args.design is None and args.config is None:
        raise ConfigError("simulate needs --design FILE, --config FILE, or both")
    log_formats(args.log_format)  # a bad format is refused before any work
    exp = experiment_from_args(args, with_sim=True)
    with (
        open_output_folder(args, NAME, design=args.design, config=args.config) as folder,
        ui.progress(4, "loading design") as progress,
    ):
        out = folder.path
        if args.design is None:
            progress.write("no --design given: designing from the config")
            d = exp.make_design()
        else:
            d = Design.load(args.design)
            if args.config is not None and d.params != exp.params:
                message = (
                    f"design {args.design!r} was made for another robot (spec sha256 "
                    f"{d.spec_sha256[:12]}); simulating the config's robot with it"
                )
                warnings.warn(message, stacklevel=1)
        if args.config is None:
            exp = dataclasses.replace(exp, params=d.params)
        exp.check()
        progress.update()
        progress.set_description("simulating")
        result = exp.run(d, engine=args.engine)
        progress.update()
        write_run(d, exp, result, out, progress, {}, polytopes=True, animation=False, log_format=args.log_format)
    print(f"results written to {out}/")
