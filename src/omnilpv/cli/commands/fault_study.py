"""``omnilpv fault-study``: the Section 5 circle with one wheel failing, nominal against fault-tolerant control."""

from __future__ import annotations

import argparse

from ...control.virtual_actuator import check_redundancy
from ...errors import ConfigError
from ...fault.study import fault_study, write_fault_study
from ...robot.params import RobotParams
from ...studies.experiment import Experiment
from ...validate import number
from ..common import open_output_folder

NAME = "fault-study"
HELP = "one wheel failing on a circle: the nominal controller against detection + virtual actuator"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "The Section 5 circle (or an experiment file's robot and path) with one wheel failing (loss of effectiveness 0.5, lost, stuck at 0 V, "
        "stuck at +6 V, reversed polarity), each run with the nominal controller and with the "
        "detector and the certified virtual actuator; fault_study.csv/.md/.json and error and "
        "voltage figures (PNG, SVG) into --out."
    )
    p.add_argument("--out", metavar="DIR", default="results/faults", help="output folder (default: results/faults)")
    p.add_argument("--wheel", type=int, default=0, metavar="J", help="the failing wheel, 0..N-1 (default: 0)")
    p.add_argument(
        "--time", type=float, default=8.0, metavar="T", help="fault onset [s], inside the 20 s run (default: 8)"
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of the measurement noise (default: 0)")
    p.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="an experiment file (as for `omnilpv run`): its robot, design, trajectory, duration and rate "
        "instead of the paper's Section 5 run",
    )


def run(args: argparse.Namespace, ui) -> None:
    exp = None if args.config is None else Experiment.from_toml(args.config)
    params = RobotParams.paper() if exp is None else exp.params
    duration = 20.0 if exp is None else exp.duration
    wheel = int(number("--wheel", args.wheel, minimum=0, maximum=params.n_wheels - 1, integer=True))
    onset = number("--time", args.time, minimum=0.0, exclusive=True, maximum=duration, unit="s")
    if not onset < duration:
        raise ConfigError(f"--time must lie inside the run (0, {duration:g}) s, got {args.time!r}")
    seed = int(number("--seed", args.seed, minimum=0, maximum=2**63 - 1, integer=True))
    check_redundancy(params, wheel)  # a base that cannot hide a lost wheel says so (and what it still can) first
    with open_output_folder(args, NAME, config=args.config) as folder, ui.progress(5, "fault study") as progress:
        options: dict = {}
        if exp is not None:
            progress.set_description("designing and certifying")
            exp.check()
            options = dict(design=exp.make_design(), trajectory=exp.trajectory, duration=duration, rate=exp.rate)
        progress.update()
        study = fault_study(wheel=wheel, onset=onset, seed=seed, progress=progress, **options)
        progress.set_description("tables and figures")
        write_fault_study(study, folder.path)
        progress.update()
    for r in study.rows:
        det = (
            f"detected after {r['detection_delay_s']:.3f} s, wheel {r['isolated_wheel']}, {r['estimated_kind']} "
            f"{r['estimate']:.3g}"
            if r["detected"]
            else "not detected"
        )
        print(
            f"{r['fault']:>11} {r['controller']:>8}: final error {1e3 * r['final_position_error_m']:8.2f} mm, "
            f"RMS after fault {1e3 * r['rms_position_error_after_fault_m']:8.2f} mm; {det}"
        )
    print(f"results written to {args.out}/")
