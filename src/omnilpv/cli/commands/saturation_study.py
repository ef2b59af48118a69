"""``omnilpv saturation-study``: saturation-aware designs against the paper's."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...io import write_json
from ...studies.saturation_study import saturation_study
from ...validate import number
from ..common import open_output_folder

#: Most simulations from the boundary of the certified set (each keeps its recorded run in memory).
MAX_BOUNDARY_RUNS = 10_000

NAME = "saturation-study"
HELP = "saturation-aware designs against the paper's: tables and figures"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "For the paper's spec: the paper's, no-saturation and saturated designs (largest gain, "
        "certified set, saturation and settling on Section 5), the decay rate against the certified "
        "set and the gains, runs from the boundary of the certified set, and the reference governor "
        "against the paper's controller; CSV, Markdown and PNG/SVG into --out."
    )
    p.add_argument(
        "--out", metavar="DIR", default="results/saturation", help="output folder (default: results/saturation)"
    )
    p.add_argument(
        "--boundary-runs",
        type=int,
        default=200,
        metavar="N",
        help=f"simulations from the boundary of the certified set, 1 to {MAX_BOUNDARY_RUNS} (default: 200)",
    )


def run(args: argparse.Namespace, ui) -> None:
    n = int(number("--boundary-runs", args.boundary_runs, minimum=1, maximum=MAX_BOUNDARY_RUNS, integer=True))
    with open_output_folder(args, NAME) as folder, ui.progress(4, "saturation study") as progress:
        res = saturation_study(folder.path, n_boundary=n, progress=progress)
        write_json(Path(folder.path) / "boundary.json", res["boundary"])
    for mode, b in res["boundary"].items():
        print(
            f"{mode}: {b['runs']} runs from the boundary of the certified set: {b['diverged']} diverged, "
            f"{b['runs_with_saturation']} saturated, max V along the runs {b['max_V_along_runs']:.4f}"
        )
    print(f"results written to {args.out}/")
