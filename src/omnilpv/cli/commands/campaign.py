"""``omnilpv campaign``: robustness campaigns on Dask, and ``campaign rerun DIR --run ID``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ...errors import ConfigError
from ...io import raise_if_interrupted, read_json, write_json
from ...outputs import MANIFEST_NAME, output_folder
from ...robot.params import RobotParams
from ...sim.figures import figure_errors, figure_inputs, figure_paths, save_figure
from ...sim.simulate import Result
from ...studies.campaign import CampaignSpec, campaign_figures, check_scheduler, rerun, run_campaign
from ...validate import number

NAME = "campaign"
HELP = "a robustness campaign on Dask (or `campaign rerun DIR --run ID`)"
#: Most workers of a local cluster (each is a process with its own compiled kernels).
MAX_WORKERS = 256


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Run (or resume) a robustness campaign from a TOML spec: thousands of closed loops with "
        "uncertain parameters, noise, rates, delays and faults, chunked over a Dask cluster; results "
        "stream to DIR/runs/*.parquet, then summary.json and figures. `omnilpv campaign rerun DIR "
        "--run ID` reproduces one run with its figures."
    )
    p.add_argument(
        "action",
        nargs="*",
        metavar="rerun DIR",
        help="`rerun DIR` to reproduce one run of the campaign in DIR (with --run)",
    )
    p.add_argument("--spec", metavar="FILE", default=None, help="campaign spec (TOML; see examples/campaign_*.toml)")
    p.add_argument("--out", metavar="DIR", default=None, help="campaign folder (created; resumed if it exists)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="host:port of an existing dask.distributed scheduler (default: in this process)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="run the chunks on a local Dask cluster of N processes (default: in this process, "
        "each chunk's batch kernel on all cores: the fastest on one machine)",
    )
    p.add_argument("--in-process", action="store_true", help="no Dask: run the chunks in this process (the default)")
    p.add_argument("--run", type=int, default=None, metavar="ID", help="with `rerun`: the run to reproduce")


def _check_campaign_folder(out: Path) -> None:
    """``rerun`` reads a campaign folder: refuse anything else before simulating."""
    if not (out / "spec.json").is_file():
        raise ConfigError(f"{str(out)!r} is not a campaign folder (no spec.json)")
    if (out / MANIFEST_NAME).exists():
        manifest = read_json(out / MANIFEST_NAME, f"{str(out)!r}: its manifest")
        if not isinstance(manifest, dict) or manifest.get("command") != NAME:
            command = manifest.get("command") if isinstance(manifest, dict) else None
            raise ConfigError(f"{str(out)!r} holds the results of `omnilpv {command}`, not of a campaign")


def _rerun(out: Path, run_id: int, argv: list[str] | None) -> None:
    _check_campaign_folder(out)
    number("--run", run_id, minimum=0, integer=True)
    target = out / "reruns" / f"run-{run_id:06d}"
    with output_folder(target, command=f"{NAME} rerun", argv=argv, what="rerun folder"):
        _write_rerun(out, run_id, target)


def _write_rerun(out: Path, run_id: int, target: Path) -> None:
    d, trajectory, batch = rerun(out, run_id)
    # feedforward and saturation flags are not recorded by the batch kernel: shown as zero
    result = Result(
        batch.t_recorded,
        batch.q[0],
        batch.qr[0],
        batch.u[0],
        np.zeros_like(batch.u[0]),
        np.ascontiguousarray(trajectory.evaluate(batch.t_recorded)[0].T),
        np.zeros(len(batch.t_recorded), dtype=bool),
        {},
        d["rate_hz"],
        "compiled",
    )
    save_figure(figure_paths(result), target / "paths")
    save_figure(figure_errors(result), target / "errors")
    save_figure(figure_inputs(result, RobotParams.from_mapping(d["params"]).u_max), target / "inputs")
    write_json(
        target / "run.json",
        {
            **{k: v for k, v in d.items() if k != "params"},
            "params": d["params"],
            "metrics": {k: float(v[0]) for k, v in batch.metrics.items()},
        },
    )
    print(
        f"run {run_id} (seed {d['seed']}) reproduced: final position error "
        f"{batch.metrics['final_position_error_m'][0]:.4g} m; figures in {target}/"
    )


def run(args: argparse.Namespace, ui) -> None:
    if args.action:
        if len(args.action) != 2 or args.action[0] != "rerun" or args.run is None:
            raise ConfigError("use `omnilpv campaign rerun DIR --run ID` or `omnilpv campaign --spec F --out DIR`")
        if not args.action[1]:
            raise ConfigError("campaign rerun DIR: DIR is empty")
        _rerun(Path(args.action[1]), args.run, getattr(args, "cli_argv", None))
        return
    if args.spec is None or args.out is None:
        raise ConfigError("campaign needs --spec FILE and --out DIR")
    if args.workers is not None:
        number("--workers", args.workers, minimum=1, maximum=MAX_WORKERS, integer=True)
    spec = CampaignSpec.from_toml(args.spec)
    if args.scheduler is not None and not args.in_process:
        check_scheduler(args.scheduler)  # a malformed address before the folder is created
    # resume: the chunks of an interrupted campaign into this folder are kept (and listed in the manifest)
    with (
        output_folder(
            args.out, command=NAME, argv=getattr(args, "cli_argv", None), inputs={"spec": args.spec}, resume=True
        ),
        ui.progress(spec.runs, "running the campaign", unit="runs") as progress,
    ):

        def report(done: int, total: int, elapsed: float) -> None:
            raise_if_interrupted()  # each chunk a checkpoint (the bar's count is set, not stepped)
            progress.total = total
            progress.n = done
            progress.refresh()

        summary = run_campaign(
            spec, args.out, scheduler=args.scheduler, workers=args.workers, in_process=args.in_process, progress=report
        )
        progress.set_description("drawing figures")
        campaign_figures(args.out)
    print(
        f"{summary['runs_done']} of {summary['runs_total']} runs done, success rate {summary['success_rate']:.3f} "
        f"(final position error < {summary['success_threshold_m']:g} m); failed chunks: "
        f"{summary['failed_chunks'] or 'none'}; summary in {args.out}/summary.json"
    )
    if "certificate" in summary:  # a robust design: its promise checked against the rows
        cert = summary["certificate"]
        broken = ", ".join(f"run {b['run']} (seed {b['seed']})" for b in cert["broken_runs"][:5])
        print(
            f"certificate: {cert['runs_covered']} runs covered ({cert['runs_covered_noise_free']} noise-free), "
            f"{cert['covered_broken']} of them broke the promise{': ' + broken if broken else ''}"
        )
