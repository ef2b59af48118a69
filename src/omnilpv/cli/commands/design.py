"""``omnilpv design``: solve, certify and write a design file (with ``--faults``, its virtual actuators)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...control.virtual_actuator import FAULT_SPEC_HELP, add_virtual_actuators, check_redundancy, parse_fault_spec
from ...errors import ConfigError
from ...studies.fault_feasibility import experiment_trajectories, feasibility_lines, hidden_fault_feasibility
from ..common import add_config, add_design_options, check_design_outputs, experiment_from_args, save_design

NAME = "design"
HELP = "design and certify a controller, write its gains as JSON"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Solve the LMIs (44)-(45), certify the result and write the design file (default output: gains.json)."
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        default="gains.json",
        help="design file to write (JSON, omnilpv.design/1; default: gains.json)",
    )
    add_config(p)
    add_design_options(p)
    p.add_argument(
        "--faults",
        metavar="SPEC",
        default=None,
        help="also design and certify the virtual actuators that hide these wheel faults from the "
        f"controller, written into the design file (section virtual_actuators, re-checked on load; "
        f"the fault-tolerant loop then needs no LMI solver). SPEC: {FAULT_SPEC_HELP}. Prints which "
        "faults keep the trajectory's feedforward within +-u_max",
    )
    p.add_argument(
        "--trajectories",
        metavar="CONFIG",
        nargs="+",
        default=None,
        help="with --faults: experiment files whose trajectories are checked under each hidden fault, "
        "with the design's robot (default: the design's own trajectory, --config's or the paper's "
        "circle)",
    )


def run(args: argparse.Namespace, ui) -> None:
    exp = experiment_from_args(args, with_sim=False)
    if args.trajectories is not None and args.faults is None:
        raise ConfigError("--trajectories needs --faults (the faults to check the trajectories under)")
    n_wheels = exp.params.n_wheels
    faults = (  # before any solve
        None if args.faults is None else parse_fault_spec(args.faults, what="--faults", n_wheels=n_wheels)
    )
    for wheel in sorted({w for w, k in faults or () if k == "lost"}):  # a base that cannot hide a loss says so first
        check_redundancy(exp.params, wheel)
    own = Path(args.config).stem if args.config is not None else "circle (paper, Section 5)"
    trajectories = (
        {own: (exp.trajectory, exp.duration)}
        if args.trajectories is None
        else experiment_trajectories(args.trajectories)
    )
    out = check_design_outputs(args.out, exp.saturation)
    with ui.progress(1 + len(faults or ()), "designing and certifying") as progress:
        d = exp.make_design()
        progress.update()
        if faults:
            d = add_virtual_actuators(d, faults=args.faults)
            progress.update(len(faults))
        save_design(d, out)
    c = d.certificate
    print(
        f"certified design written to {args.out}: max vertex gain {d.max_gain:.4g}, "
        f"margins (44) {c.max_eig_stability_lmi:.3g}, (45) {c.max_eig_region_lmi:.3g}, "
        f"sampled Re(lambda) <= {c.max_sampled_real_part:.4g}, rate >= {d.min_rate_hz:.0f} Hz"
    )
    if faults:
        va = d.extra["virtual_actuators"]["certificate"]
        print(
            f"virtual actuators ({va['n_actuators']}: {va['faults']}): combined-loop Re(lambda) <= "
            f"{va['max_real_part']:.4g} (required < {va['required_real_part']:g}), hiding residual <= "
            f"{va['max_hiding_residual']:.2g}"
        )
        print("feedforward under each hidden fault:")
        for line in feasibility_lines(hidden_fault_feasibility(d, trajectories, faults=args.faults)):
            print(f"  {line}")
