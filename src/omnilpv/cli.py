"""Command-line interface: a thin ``main(argv) -> int`` over the public API.

Exit status: 0 on success, 2 on bad input (one line on stderr naming the field),
1 when a run fails for another reason (solver trouble, a diverging loop).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import time
import warnings
from pathlib import Path
from typing import Any, Sequence

from .errors import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError, OmnilpvError

__all__ = ["main", "entry_point", "build_parser"]

_DESIGN_DEFAULTS = {"params": None, "sigma": 0.1, "partition": "quadrants", "objective": "guaranteed_cost",
                    "saturation": "ignore"}
_SIM_DEFAULTS = {"radius": 2.0, "period": 20.0, "duration": 20.0, "rate": 1000.0}


def _add_design_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="FILE", default=None,
                   help="TOML file of robot parameters (Table 1 names: Kt, l, r, R, M, d, J, Bv, Bvn, Bw, "
                        "Cv, Cvn, Cw, u_max); missing keys take the paper's values. Default: the paper's robot.")
    p.add_argument("--sigma", type=float, default=None,
                   help="LMI region Re z < -sigma for the closed-loop poles, sigma >= 0 (default: 0.1, the paper's)")
    p.add_argument("--partition", default=None,
                   help="switching regions of the heading: 'quadrants' (the paper's), 'single' (one polytope; "
                        "infeasible, shown for the record), or an integer N >= 3 of equal sectors (default: quadrants)")
    p.add_argument("--objective", default=None, choices=["guaranteed_cost", "min_gain", "feasibility"],
                   help="what fixes the scale of the LMI solution: a guaranteed LQ cost (default), the smallest "
                        "vertex gains, or the paper's bare feasibility problem with I <= X <= 1e6 I")
    p.add_argument("--saturation", default=None, choices=["ignore", "avoid", "allow"],
                   help="the +-u_max limits: 'ignore' them (the paper's design, default), 'avoid' saturation inside "
                        "a certified set, or 'allow' it there (generalised sector condition); the voltage budget is "
                        "what the trajectory's feedforward leaves, and the certified set is written beside the gains")


def _add_sim_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--radius", type=float, default=None, help="circle radius rho [m] (default: 2)")
    p.add_argument("--period", type=float, default=None, help="circle period T [s] (default: 20)")
    p.add_argument("--duration", type=float, default=None, help="simulated time [s] (default: 20)")
    p.add_argument("--rate", type=float, default=None, help="controller sample rate [Hz] (default: 1000)")
    p.add_argument("--engine", default="compiled", choices=["compiled", "numpy"],
                   help="closed-loop engine: compiled numba kernel (default) or the plain NumPy loop")


def _add_config(p: argparse.ArgumentParser, *, required: bool = False) -> None:
    p.add_argument("--config", metavar="FILE", required=required, default=None,
                   help="TOML experiment file (robot, design, trajectory, simulation, checks; see examples/). "
                        "It replaces the design and simulation options, which may then not be given.")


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
                         description="Solve the LMIs (44)-(45), certify the result and write the design file "
                                     "(default output: gains.json).")
    des.add_argument("--out", metavar="FILE", default="gains.json",
                     help="design file to write (JSON, omnilpv.design/1; default: gains.json)")
    _add_config(des)
    _add_design_options(des)

    sim = sub.add_parser("simulate", help="simulate a design, write trajectory, metrics and figures",
                         description="Run the closed loop of a saved design (its certificate is checked again) or "
                                     "of a config's design, and write trajectory.csv, metrics.json and Figs. 3-5 "
                                     "into --out.")
    sim.add_argument("--design", metavar="FILE", default=None,
                     help="design file written by `omnilpv design`; with --config, the config's robot is simulated "
                          "with it (a warning if it is not the robot the design was made for)")
    sim.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    _add_config(sim)
    _add_sim_options(sim)

    run = sub.add_parser("run", help="a whole experiment from a TOML file: design, checks, simulation, figures",
                         description="Design and certify, check the trajectory (feedforward within the saturation, "
                                     "|omega| within the polytope), simulate, and write gains.json, trajectory.csv, "
                                     "metrics.json, Figs. 2-5 and an animation (robot.gif) into --out (default: "
                                     "results/).")
    _add_config(run, required=True)
    run.add_argument("--out", metavar="DIR", default="results", help="output folder (default: results)")
    run.add_argument("--no-animation", action="store_true", help="skip the GIF animation")

    camp = sub.add_parser("campaign", help="a robustness campaign on Dask (or `campaign rerun DIR --run ID`)",
                          description="Run (or resume) a robustness campaign from a TOML spec: thousands of closed "
                                      "loops with uncertain parameters, noise, rates, delays and faults, chunked over "
                                      "a Dask cluster; results stream to DIR/runs/*.parquet, then summary.json and "
                                      "figures. `omnilpv campaign rerun DIR --run ID` reproduces one run with its "
                                      "figures.")
    camp.add_argument("action", nargs="*", metavar="rerun DIR",
                      help="`rerun DIR` to reproduce one run of the campaign in DIR (with --run)")
    camp.add_argument("--spec", metavar="FILE", default=None, help="campaign spec (TOML; see examples/campaign_*.toml)")
    camp.add_argument("--out", metavar="DIR", default=None, help="campaign folder (created; resumed if it exists)")
    camp.add_argument("--scheduler", metavar="ADDRESS", default=None,
                      help="address of an existing dask.distributed scheduler (default: a local cluster)")
    camp.add_argument("--workers", type=int, default=None, metavar="N",
                      help="workers of the local cluster (default: the number of cores)")
    camp.add_argument("--in-process", action="store_true", help="no Dask: run the chunks in this process")
    camp.add_argument("--run", type=int, default=None, metavar="ID", help="with `rerun`: the run to reproduce")

    study = sub.add_parser("saturation-study", help="saturation-aware designs against the paper's: tables and figures",
                           description="For the paper's spec: the paper's, no-saturation and saturated designs "
                                       "(largest gain, certified set, saturation and settling on Section 5), the "
                                       "decay rate against the certified set and the gains, runs from the boundary "
                                       "of the certified set, and the reference governor against the paper's "
                                       "controller; CSV, Markdown and PNG/SVG into --out.")
    study.add_argument("--out", metavar="DIR", default="results/saturation",
                       help="output folder (default: results/saturation)")
    study.add_argument("--boundary-runs", type=int, default=200, metavar="N",
                       help="simulations from the boundary of the certified set (default: 200)")
    return parser


def _given(args: argparse.Namespace, names: Sequence[str]) -> list[str]:
    return [f"--{n}" for n in names if getattr(args, n, None) is not None]


def _experiment_from_args(args: argparse.Namespace, *, with_sim: bool):  # type: ignore[no-untyped-def]
    """An Experiment from --config, or from the individual options (the paper's run by default)."""
    from .experiment import Experiment
    from .params import RobotParams
    from .trajectory import Circle

    if getattr(args, "config", None) is not None:
        mixed = _given(args, list(_DESIGN_DEFAULTS) + (list(_SIM_DEFAULTS) if with_sim else []))
        if mixed:
            raise ConfigError(f"--config replaces {', '.join(mixed)}: put those values in the config file")
        return Experiment.from_toml(args.config)
    opt = lambda name, defaults: defaults[name] if getattr(args, name, None) is None else getattr(args, name)  # noqa: E731
    params = RobotParams.paper() if getattr(args, "params", None) is None else RobotParams.from_toml(args.params)
    partition: Any = opt("partition", _DESIGN_DEFAULTS)
    if isinstance(partition, str) and partition.isdigit():
        partition = int(partition)
    kw: dict[str, Any] = dict(params=params, sigma=opt("sigma", _DESIGN_DEFAULTS), partition=partition,
                              objective=opt("objective", _DESIGN_DEFAULTS),
                              saturation=opt("saturation", _DESIGN_DEFAULTS))
    if with_sim:
        kw.update(trajectory=Circle(radius=opt("radius", _SIM_DEFAULTS), period=opt("period", _SIM_DEFAULTS)),
                  duration=opt("duration", _SIM_DEFAULTS), rate=opt("rate", _SIM_DEFAULTS),
                  source="command line")
    return Experiment(**kw)


def _save_design(d, path: Path) -> None:  # type: ignore[no-untyped-def]
    """The design file, and for a saturation-aware design its certified set beside it."""
    from .io import write_json

    d.save(path)
    if "saturation" in d.extra:
        info = d.extra["saturation"]
        write_json(path.with_name("certified_set.json"), {
            "description": "E = {e : e^T X^-1 e <= 1}, e = q_r - q; invariant, and every error starting in E "
                           f"converges at rate sigma = {d.sigma:g}" + (" without saturating any wheel"
                                                                       if info["mode"] == "avoid" else ""),
            "mode": info["mode"], "X": d.X.tolist(), "semi_axes": info["certified_set"],
            "error_box": info["error_box"], "box_scale": info["box_scale"], "headroom_V": info["headroom_V"],
            "certificate": info["certificate"],
        })


def _write_run(design_obj, exp, result, out: Path, progress, extra: dict[str, Any], *,  # type: ignore[no-untyped-def]
               polytopes: bool, animation: bool) -> None:
    from .io import write_json
    from .plots import animate_run, figure_errors, figure_inputs, figure_paths, figure_polytopes, save_figure

    progress.set_description("writing results")
    result.to_csv(out / "trajectory.csv")
    metrics = dict(result.metrics)
    metrics["certificate"] = design_obj.certificate.to_dict()
    metrics["synthesis_time_s"] = design_obj.synthesis_time_s
    metrics["max_vertex_gain"] = design_obj.max_gain
    metrics["rate_hz"] = exp.rate
    metrics["trajectory"] = exp.trajectory.to_dict()
    metrics.update(extra)
    write_json(out / "metrics.json", metrics)
    progress.update()
    progress.set_description("drawing figures")
    if polytopes:
        save_figure(figure_polytopes(design_obj.partition), out / "fig2_polytopes")
    save_figure(figure_paths(result), out / "fig3_paths")
    save_figure(figure_errors(result), out / "fig4_errors")
    save_figure(figure_inputs(result, exp.params.u_max), out / "fig5_inputs")
    if animation:
        progress.set_description("animating")
        animate_run(result, exp.params.d, out / "robot.gif")
    progress.update()
    m = result.metrics
    progress.write(
        f"final position error {m['final_position_error_m'] * 1e3:.3f} mm, heading error "
        f"{m['final_heading_error_rad'] * 1e3:.4f} mrad, reference within {m['max_reference_deviation_m'] * 1e3:.2e} mm "
        f"of the path, last saturation at {m['last_saturation_time_s']} s"
    )


def _design_and_run(exp, out: Path, progress, *, animation: bool, engine: str = "compiled"):  # type: ignore[no-untyped-def]
    progress.set_description("checking trajectory")
    check = exp.check()
    progress.update()
    progress.set_description("designing")
    start = time.perf_counter()
    d = exp.make_design()
    design_wall = time.perf_counter() - start
    _save_design(d, out / "gains.json")
    progress.update()
    progress.set_description("simulating")
    result = exp.run(d, engine=engine)
    progress.update()
    _write_run(d, exp, result, out, progress, {"design_wall_time_s": design_wall, "trajectory_check": check.to_dict()},
               polytopes=True, animation=animation)
    return d, result


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    from tqdm import tqdm

    args = build_parser().parse_args(argv)
    bar = lambda total, desc: tqdm(total=total, desc=desc, unit="step", file=sys.stderr)  # noqa: E731
    try:
        if args.command in ("reproduce", "run"):
            exp = _experiment_from_args(args, with_sim=True)
            out = Path(args.out)
            with bar(5, "starting") as progress:
                _design_and_run(exp, out, progress, animation=args.command == "run" and not args.no_animation,
                                engine=getattr(args, "engine", "compiled"))
            print(f"results written to {out}/")
        elif args.command == "campaign":
            _campaign(args, bar)
        elif args.command == "saturation-study":
            from .io import write_json
            from .study import saturation_study

            if args.boundary_runs < 1:
                raise ConfigError(f"--boundary-runs must be >= 1, got {args.boundary_runs}")
            with bar(4, "saturation study") as progress:
                res = saturation_study(args.out, n_boundary=args.boundary_runs, progress=progress)
            write_json(Path(args.out) / "boundary.json", res["boundary"])
            for mode, b in res["boundary"].items():
                print(f"{mode}: {b['runs']} runs from the boundary of the certified set: {b['diverged']} diverged, "
                      f"{b['runs_with_saturation']} saturated, max V along the runs {b['max_V_along_runs']:.4f}")
            print(f"results written to {args.out}/")
        elif args.command == "design":
            exp = _experiment_from_args(args, with_sim=False)
            with bar(1, "designing and certifying") as progress:
                d = exp.make_design()
                _save_design(d, Path(args.out))
                progress.update()
            c = d.certificate
            print(f"certified design written to {args.out}: max vertex gain {d.max_gain:.4g}, "
                  f"margins (44) {c.max_eig_stability_lmi:.3g}, (45) {c.max_eig_region_lmi:.3g}, "
                  f"sampled Re(lambda) <= {c.max_sampled_real_part:.4g}, rate >= {d.min_rate_hz:.0f} Hz")
        elif args.command == "simulate":
            from .design import Design

            if args.design is None and args.config is None:
                raise ConfigError("simulate needs --design FILE, --config FILE, or both")
            exp = _experiment_from_args(args, with_sim=True)
            out = Path(args.out)
            with bar(4, "loading design") as progress:
                if args.design is None:
                    progress.write("no --design given: designing from the config")
                    d = exp.make_design()
                else:
                    d = Design.load(args.design)
                    if args.config is not None and d.params != exp.params:
                        message = (f"design {args.design!r} was made for another robot (spec sha256 "
                                   f"{d.spec_sha256[:12]}); simulating the config's robot with it")
                        warnings.warn(message, stacklevel=1)
                        progress.write(f"omnilpv: warning: {message}")
                if args.config is None:
                    exp = dataclasses.replace(exp, params=d.params)
                exp.check()
                progress.update()
                progress.set_description("simulating")
                result = exp.run(d, engine=args.engine)
                progress.update()
                _write_run(d, exp, result, out, progress, {}, polytopes=True, animation=False)
            print(f"results written to {out}/")
    except (ConfigError, DesignFileError, InfeasibleDesignError, CertificateError) as exc:
        print(f"omnilpv: error: {exc}", file=sys.stderr)
        return 2
    except OmnilpvError as exc:
        print(f"omnilpv: failed: {exc}", file=sys.stderr)
        return 1
    return 0


def _campaign(args: argparse.Namespace, bar) -> None:  # type: ignore[no-untyped-def]
    from .campaign import CampaignSpec, campaign_figures, rerun, run_campaign

    if args.action:
        if len(args.action) != 2 or args.action[0] != "rerun" or args.run is None:
            raise ConfigError("use `omnilpv campaign rerun DIR --run ID` or `omnilpv campaign --spec F --out DIR`")
        from .plots import figure_errors, figure_inputs, figure_paths, save_figure
        from .simulate import Result

        out = Path(args.action[1])
        d, trajectory, batch = rerun(out, args.run)
        # feedforward and saturation flags are not recorded by the batch kernel: shown as zero
        result = Result(batch.t_recorded, batch.q[0], batch.qr[0], batch.u[0], np.zeros_like(batch.u[0]),
                        np.ascontiguousarray(trajectory.evaluate(batch.t_recorded)[0].T),
                        np.zeros(len(batch.t_recorded), dtype=bool), {}, d["rate_hz"], "compiled")
        target = out / "reruns" / f"run-{args.run:06d}"
        save_figure(figure_paths(result), target / "paths")
        save_figure(figure_errors(result), target / "errors")
        save_figure(figure_inputs(result, 12.0), target / "inputs")
        from .io import write_json

        write_json(target / "run.json", {**{k: v for k, v in d.items() if k != "params"}, "params": d["params"],
                                         "metrics": {k: float(v[0]) for k, v in batch.metrics.items()}})
        print(f"run {args.run} (seed {d['seed']}) reproduced: final position error "
              f"{batch.metrics['final_position_error_m'][0]:.4g} m; figures in {target}/")
        return
    if args.spec is None or args.out is None:
        raise ConfigError("campaign needs --spec FILE and --out DIR")
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    spec = CampaignSpec.from_toml(args.spec)
    with bar(spec.runs, "runs") as progress:
        def report(done: int, total: int, elapsed: float) -> None:
            progress.total = total
            progress.n = done
            progress.set_postfix_str(f"{done / max(elapsed, 1e-9):.0f} runs/s")
            progress.refresh()

        summary = run_campaign(spec, args.out, scheduler=args.scheduler, workers=args.workers,
                               in_process=args.in_process, progress=report)
    campaign_figures(args.out)
    print(f"{summary['runs_done']} of {summary['runs_total']} runs done, success rate {summary['success_rate']:.3f} "
          f"(final position error < {summary['success_threshold_m']:g} m); failed chunks: "
          f"{summary['failed_chunks'] or 'none'}; summary in {args.out}/summary.json")


def entry_point() -> None:
    sys.exit(main())
