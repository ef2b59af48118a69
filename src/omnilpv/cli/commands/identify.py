"""``omnilpv identify``: the lumped coefficients of model (1)-(6) from a log, as a robot file."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...errors import ConfigError
from ...export.rosbag2 import log_from_rosbag2
from ...io import check_output_file, write_json
from ...robot.identification import COEFFICIENT_NAMES, identify
from ...robot.params import LIMITS
from ...validate import number

#: ``--u-max`` [V]: the range of ``[robot] u_max``.
U_MAX_RANGE = LIMITS["u_max"]

NAME = "identify"
HELP = "identify the model's lumped coefficients from a log (CSV or rosbag2); write a robot file"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Least-squares estimate (Huber loss) of A11, A22, A33, b, b3, K11, K22, K33 from a log with the "
        "header t,x,vx,y,vy,theta,omega,u0,u1,u2,u3 (SI units; voltages held over the sample that "
        "starts at t), by integrating the model's equations over windows of the log. Writes the "
        "lumped [robot] form (design, simulate and campaigns take it) and prints each coefficient "
        "with its 95 % interval and the held-out NRMSE of each equation."
    )
    p.add_argument(
        "--log",
        metavar="LOG",
        required=True,
        help="the log: a CSV (e.g. from `omnilpv excite`), or a rosbag2 folder whose voltages, joint states "
        "and gyro stand in for the full state (the paper's wheels; the rosbag2 extra)",
    )
    p.add_argument("--out", metavar="robot.toml", required=True, help="robot file to write")
    p.add_argument(
        "--u-max",
        type=float,
        default=12.0,
        help=f"motor voltage saturation written into the file [V], {U_MAX_RANGE[0]:g} to {U_MAX_RANGE[1]:g} "
        "(default: 12)",
    )
    p.add_argument("--window", type=float, default=0.05, help="integration window [s] (default: 0.05)")
    p.add_argument("--json", metavar="FILE", default=None, help="also write the estimate, intervals and NRMSE as JSON")
    p.add_argument(
        "--structure",
        default="paper",
        metavar="{paper,rigid,auto}",
        help="the equations fitted: paper ((2), (4), (6) as published; what design takes, the default), rigid "
        "(a rigid body's), or auto (both; the one that predicts the held-out log better is kept and reported)",
    )


def run(args: argparse.Namespace, ui) -> None:
    out = check_output_file(args.out)
    extra = None if args.json is None else check_output_file(args.json, what="--json")
    u_max = number("--u-max", args.u_max, minimum=U_MAX_RANGE[0], maximum=U_MAX_RANGE[1], unit="V")
    window = number("--window", args.window, minimum=0.0, exclusive=True, maximum=10.0, unit="s")
    if args.structure not in ("paper", "rigid", "auto"):
        raise ConfigError(f"--structure must be 'paper', 'rigid' or 'auto', got {args.structure!r}")
    with ui.progress(1, "identifying") as progress:
        log = args.log
        if Path(log).is_dir():  # a rosbag2 folder: voltages, encoders and gyro in place of the full state
            if not (Path(log) / "metadata.yaml").is_file():
                raise ConfigError(f"log {log!r} is a directory, but not a rosbag2 folder (no metadata.yaml)")
            log = log_from_rosbag2(log)
        result = identify(log, u_max=u_max, window=window, structure=args.structure)
        progress.update()
    result.to_toml(out)
    if extra is not None:
        write_json(extra, result.to_dict())
    co = result.coefficients
    for n in COEFFICIENT_NAMES:
        print(f"{n:>4} = {getattr(co, n):+.6g}  +- {result.ci95[n]:.2g} (95 %)")
    print("held-out NRMSE: " + ", ".join(f"{k} {v:.3g}" for k, v in result.nrmse.items()))
    if result.structure_nrmse:
        scores = ", ".join(f"{k} {v:.3g}" for k, v in result.structure_nrmse.items())
        refused = "; ".join(f"{k} ruled out ({v})" for k, v in result.extra.get("structure_refused", {}).items())
        print(
            f"structure: {result.structure} (held-out NRMSE of the translation: {scores}{'; ' + refused if refused else ''})"
        )
    if result.structure != "paper":
        print(
            f"note: design takes the paper structure of this base for now; the robot file records {result.structure!r}"
        )
    print(f"robot file written to {out}")
