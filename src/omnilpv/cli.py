"""Command-line interface: a thin ``main(argv) -> int`` over the public API.

Exit status: 0 on success, 2 on bad input (one line on stderr naming the field),
1 when a run fails for another reason (solver trouble, a diverging loop).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

from .errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, OmnilpvError

__all__ = ["main", "entry_point"]


def _add_design_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", default=None,
                   help="TOML file of robot parameters (Table 1 names: Kt, l, r, R, M, d, J, Bv, Bvn, Bw, "
                        "Cv, Cvn, Cw, u_max); missing keys take the paper's values. Default: the paper's robot.")
    p.add_argument("--sigma", type=float, default=0.1,
                   help="LMI region Re z < -sigma for the closed-loop poles, sigma >= 0 (default: 0.1, the paper's)")
    p.add_argument("--partition", default="quadrants",
                   help="switching regions of the heading: 'quadrants' (the paper's), 'single' (one polytope; "
                        "infeasible, shown for the record), or an integer N >= 3 of equal sectors (default: quadrants)")
    p.add_argument("--objective", default="guaranteed_cost", choices=["guaranteed_cost", "min_gain", "feasibility"],
                   help="what fixes the scale of the LMI solution: a guaranteed LQ cost (default), the smallest "
                        "vertex gains, or the paper's bare feasibility problem with I <= X <= 1e6 I")


def _add_sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--radius", type=float, default=2.0, help="circle radius rho [m] (default: 2)")
    p.add_argument("--period", type=float, default=20.0, help="circle period T [s] (default: 20)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated time [s] (default: 20)")
    p.add_argument("--rate", type=float, default=1000.0, help="controller sample rate [Hz] (default: 1000)")
    p.add_argument("--engine", default="compiled", choices=["compiled", "numpy"],
                   help="closed-loop engine: compiled numba kernel (default) or the plain NumPy loop")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="omnilpv",
        description="Design, certify and simulate the switching quasi-LPV tracking controller of the "
                    "four-wheeled omnidirectional robot (Rotondo, Nejjari, Puig).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser("reproduce", help="run the whole of Section 5: design, certificate, simulation, figures",
                         description="Reproduce Section 5 of the paper: design and certify the controller, run the "
                                     "20 s circle experiment at 1 kHz, and write gains.json, trajectory.csv, "
                                     "metrics.json and Figs. 2-5 (PNG and SVG) into --out.")
    rep.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    _add_design_options(rep)
    _add_sim_options(rep)

    des = sub.add_parser("design", help="design and certify a controller, write its gains as JSON",
                         description="Solve the LMIs (44)-(45), certify the result and write the design file.")
    des.add_argument("--out", required=True, metavar="FILE", help="design file to write (JSON, omnilpv.design/1)")
    _add_design_options(des)

    sim = sub.add_parser("simulate", help="simulate a saved design on the circle, write trajectory, metrics, figures",
                         description="Load a design file (its certificate is checked again), run the closed loop "
                                     "and write trajectory.csv, metrics.json and Figs. 3-5 into --out.")
    sim.add_argument("--design", required=True, metavar="FILE", help="design file written by `omnilpv design`")
    sim.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    _add_sim_options(sim)
    return parser


def _design_from_args(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from .design import design
    from .params import RobotParams

    params = RobotParams.paper() if args.params is None else RobotParams.from_toml(args.params)
    partition: str | int = args.partition
    if isinstance(partition, str) and partition.isdigit():
        partition = int(partition)
    return design(params, sigma=args.sigma, partition=partition, objective=args.objective)


def _simulate_and_write(design_obj, args: argparse.Namespace, out: Path, progress, extra: dict) -> None:  # type: ignore[no-untyped-def]
    from .io import write_json
    from .plots import figure_errors, figure_inputs, figure_paths, figure_polytopes, save_figure
    from .simulate import simulate
    from .trajectory import Circle

    progress.set_description("simulating")
    result = simulate(design_obj, Circle(radius=args.radius, period=args.period), duration=args.duration,
                      rate=args.rate, engine=args.engine)
    progress.update()
    progress.set_description("writing results")
    result.to_csv(out / "trajectory.csv")
    metrics = dict(result.metrics)
    metrics["certificate"] = design_obj.certificate.to_dict()
    metrics["synthesis_time_s"] = design_obj.synthesis_time_s
    metrics["max_vertex_gain"] = design_obj.max_gain
    metrics["rate_hz"] = args.rate
    metrics.update(extra)
    write_json(out / "metrics.json", metrics)
    progress.update()
    progress.set_description("drawing figures")
    save_figure(figure_polytopes(design_obj.partition), out / "fig2_polytopes")
    save_figure(figure_paths(result), out / "fig3_paths")
    save_figure(figure_errors(result), out / "fig4_errors")
    save_figure(figure_inputs(result, design_obj.params.u_max), out / "fig5_inputs")
    progress.update()
    m = result.metrics
    progress.write(
        f"final position error {m['final_position_error_m'] * 1e3:.3f} mm, heading error "
        f"{m['final_heading_error_rad'] * 1e3:.4f} mrad, reference within {m['max_reference_deviation_m'] * 1e3:.2e} mm "
        f"of the path, last saturation at {m['last_saturation_time_s']} s"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    from tqdm import tqdm

    args = build_parser().parse_args(argv)
    try:
        if args.command == "reproduce":
            out = Path(args.out)
            with tqdm(total=5, desc="designing", unit="step", file=sys.stderr) as progress:
                start = time.perf_counter()
                d = _design_from_args(args)
                progress.update()
                progress.set_description("saving design")
                d.save(out / "gains.json")
                progress.update()
                _simulate_and_write(d, args, out, progress, {"design_wall_time_s": time.perf_counter() - start})
            print(f"results written to {out}/")
        elif args.command == "design":
            with tqdm(total=1, desc="designing and certifying", unit="step", file=sys.stderr) as progress:
                d = _design_from_args(args)
                d.save(args.out)
                progress.update()
            c = d.certificate
            print(f"certified design written to {args.out}: max vertex gain {d.max_gain:.4g}, "
                  f"margins (44) {c.max_eig_stability_lmi:.3g}, (45) {c.max_eig_region_lmi:.3g}, "
                  f"sampled Re(lambda) <= {c.max_sampled_real_part:.4g}")
        elif args.command == "simulate":
            from .design import Design

            out = Path(args.out)
            with tqdm(total=4, desc="loading design", unit="step", file=sys.stderr) as progress:
                d = Design.load(args.design)
                progress.update()
                _simulate_and_write(d, args, out, progress, {})
            print(f"results written to {out}/")
    except (ConfigError, DesignFileError, InfeasibleDesignError, CertificateError) as exc:
        print(f"omnilpv: error: {exc}", file=sys.stderr)
        return 2
    except OmnilpvError as exc:
        print(f"omnilpv: failed: {exc}", file=sys.stderr)
        return 1
    return 0


def entry_point() -> None:
    sys.exit(main())
