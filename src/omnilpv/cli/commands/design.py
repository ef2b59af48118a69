"""``omnilpv design``: solve, certify and write a design file."""

from __future__ import annotations

import argparse
from ..common import add_config, add_design_options, check_design_outputs, experiment_from_args, save_design

NAME = "design"
HELP = "design and certify a controller, write its gains as JSON"


def register(p: argparse.ArgumentParser) -> None:
    p.description = ("Solve the LMIs (44)-(45), certify the result and write the design file "
                     "(default output: gains.json).")
    p.add_argument("--out", metavar="FILE", default="gains.json",
                   help="design file to write (JSON, omnilpv.design/1; default: gains.json)")
    add_config(p)
    add_design_options(p)


def run(args: argparse.Namespace, ui) -> None:  # type: ignore[no-untyped-def]
    exp = experiment_from_args(args, with_sim=False)
    out = check_design_outputs(args.out, exp.saturation)
    with ui.progress(1, "designing and certifying") as progress:
        d = exp.make_design()
        save_design(d, out)
        progress.update()
    c = d.certificate
    print(f"certified design written to {args.out}: max vertex gain {d.max_gain:.4g}, "
          f"margins (44) {c.max_eig_stability_lmi:.3g}, (45) {c.max_eig_region_lmi:.3g}, "
          f"sampled Re(lambda) <= {c.max_sampled_real_part:.4g}, rate >= {d.min_rate_hz:.0f} Hz")
