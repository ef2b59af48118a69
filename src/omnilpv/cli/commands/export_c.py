"""``omnilpv export-c``: the design as a C99 controller (header, source, example, Makefile, README)."""

from __future__ import annotations

import argparse

from ...control.design import Design
from ...errors import ConfigError
from ...estimation.observer import LPVObserver
from ...export.c import MAX_RATE, MIN_RATE, export_c, export_folder
from ...validate import number

NAME = "export-c"
HELP = "generate the C99 controller of a design (equal to the simulated loop)"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Write omnilpv_controller.h/.c (gain tables as static const data, sector switching, the "
        "multilinear gain (43), the reference model (7)-(12), the feedforward (23)-(26), the "
        "saturation), example_main.c (the Section 5 run against a plant in C), a Makefile and a "
        "README into --out. The design file is certified again before anything is written. With "
        "--observer-sigma, the certified LPV observer too (omnilpv_estimator.h/.c)."
    )
    p.add_argument("--design", metavar="FILE", required=True, help="design file written by `omnilpv design`")
    p.add_argument(
        "--out",
        metavar="DIR",
        required=True,
        help="output folder (created if missing; one holding other files needs --force)",
    )
    p.add_argument(
        "--precision",
        default="double",
        metavar="{double,float}",
        help="arithmetic of the generated code: double (default) or float (single-precision FPUs)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=1000.0,
        help="controller rate [Hz] the reference model is stepped at, 1 to 1e6 (default: 1000)",
    )
    p.add_argument(
        "--observer-sigma",
        type=float,
        default=None,
        metavar="S",
        help="also write the LMI-certified LPV observer (pose + gyro, error decay rate S [1/s], e.g. 2) as "
        "omnilpv_estimator.h/.c beside the controller, in (0, 1e4]",
    )
    p.add_argument(
        "--observer-omega-max",
        type=float,
        default=5.0,
        metavar="W",
        help="the spin [rad/s] up to which the observer is certified, in [0, 1e4] (default: 5)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into a folder that holds other files (left as they are; a file omnilpv did not write, or "
        "one edited since, is never replaced)",
    )


def run(args: argparse.Namespace, ui) -> None:
    if args.precision not in ("double", "float"):  # checked before the design is loaded and certified
        raise ConfigError(f"--precision must be 'double' or 'float', got {args.precision!r}")
    rate = number("--rate", args.rate, minimum=MIN_RATE, maximum=MAX_RATE, unit="Hz")
    if args.observer_sigma is not None:
        number("--observer-sigma", args.observer_sigma, minimum=0.0, exclusive=True, maximum=1e4, unit="1/s")
    number("--observer-omega-max", args.observer_omega_max, minimum=0.0, maximum=1e4, unit="rad/s")
    with (
        export_folder(args.out, force=args.force, inputs={"design": args.design}, argv=getattr(args, "cli_argv", None)),
        ui.progress(3, "loading and certifying the design") as progress,
    ):
        d = Design.load(args.design)
        progress.update()
        observer = None
        if args.observer_sigma is not None:
            progress.set_description("designing and certifying the observer")
            observer = LPVObserver(d.params, sigma=args.observer_sigma, omega_max=args.observer_omega_max)
        progress.update()
        progress.set_description("generating C")
        result = export_c(d, args.out, args.precision, rate=rate, force=args.force, observer=observer)
        progress.update()
    print(
        f"{args.precision} controller of design {result.design_sha256[:12]} at {result.rate_hz:g} Hz written to "
        f"{result.out_dir}/ ({', '.join(p.name for p in result.files)}); build with `make -C {result.out_dir}`"
    )
