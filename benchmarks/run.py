"""Benchmarks of omnilpv: each fast path against its baseline, measured in the same run.

Run with ``make bench``; writes ``BENCHMARKS.md`` at the repository root. These are
not tests: nothing here asserts a time.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from export_c import bench_export_c  # benchmarks/export_c.py (this folder is sys.path[0])
from mujoco_bench import bench_mujoco  # benchmarks/mujoco_bench.py

import omnilpv
from omnilpv.control.design import bryson_weights, certify_design
from omnilpv.lpv import CirclePartition, DecayRateFamily, LMIRegion, certify, synthesize
from omnilpv.lpv.certificate import _workers as certificate_workers
from omnilpv.robot.errormodel import polytopic_system, theta_box
from omnilpv.sim.metrics import tracking_metrics, tracking_metrics_compiled
from omnilpv.sim.runs import circle_path
from omnilpv.sim.simulate import _run_compiled, _run_numpy, desired_positions, desired_rates

ROOT = Path(__file__).resolve().parents[1]
#: Said in the header when other jobs kept the cores busy: the absolute times (and the absolute
#: targets) are then the loaded machine's, the ratios still compare paths under the same load.
LOADED = (
    " **The cores were busy with other jobs during this run: absolute times are several times a quiet "
    "machine's, so this run does not judge the absolute targets below; the ratios hold.**"
)
IVP_SECONDS = 0.1  # solve_ivp crawls through the Coulomb switching: a short stretch, scaled


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def interleaved_medians(fns: dict, repeats: int) -> dict:
    """Median time of each function, the functions called in turn ``repeats`` times.

    The machine is shared: load comes and goes, and interleaving makes each ratio compare
    two paths measured under the same load.
    """
    times: dict = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(v) for name, v in times.items()}


def loop_inputs(design, duration: float, rate: float = 1000.0):
    traj = omnilpv.Circle()
    dt = 1.0 / rate
    t = np.arange(int(round(duration * rate)) + 1) * dt
    _, dp, ddp = traj.evaluate(t + dt / 2)
    return dt, np.ascontiguousarray(np.vstack([dp, ddp]).T), np.zeros(6), traj.initial_reference_state()


def solve_ivp_loop(design, duration: float, rate: float = 1000.0) -> None:
    """The same sampled-data loop with the plant integrated by scipy's solve_ivp (RK45) per hold interval."""
    from scipy.integrate import solve_ivp

    from omnilpv.robot.model import robot_derivative
    from omnilpv.robot.reference import feedforward, reference_derivative

    co = design.coefficients
    schedule = design.schedule
    dt, rates, q, qr = loop_inputs(design, duration, rate)
    for k in range(rates.shape[0] - 1):
        ur = feedforward(q, rates[k, :3], rates[k, 3:], co)
        u = np.clip(ur - schedule.gain(q, co) @ (qr - q), -co.u_max, co.u_max)
        held = q.copy()
        qr = solve_ivp(
            lambda _t, x, held=held, ur=ur: reference_derivative(x, held, ur, co), (0, dt), qr, rtol=1e-8, atol=1e-10
        ).y[:, -1]
        q = solve_ivp(lambda _t, x, u=u: robot_derivative(x, u, co), (0, dt), q, rtol=1e-8, atol=1e-10).y[:, -1]


def peak_memory_of_batch(n_runs: int) -> tuple[float, float]:
    code = f"""
import resource, time, numpy as np, omnilpv, json, sys
d = omnilpv.Design.load(sys.argv[1])
omnilpv.simulate_batch(d, n_runs=2, duration=0.01)
start = time.perf_counter()
omnilpv.simulate_batch(d, n_runs={n_runs}, duration=20.0)
el = time.perf_counter() - start
print(json.dumps({{"maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "seconds": el}}))
"""
    path = ROOT / "benchmarks" / ".design.json"
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    data = json.loads(out.stdout.strip().splitlines()[-1])
    return data["maxrss_kib"] / 1024.0, data["seconds"]


def campaign_benchmark(log) -> dict:  # type: ignore[no-untyped-def]
    """The paper's campaign example against ``simulate_batch`` on the same runs, with a breakdown.

    ``OMNILPV_BENCH_CAMPAIGN_RUNS`` (default 10,000, the example's) sets the size.
    """
    import dataclasses
    import tempfile

    import pyarrow as pa
    import pyarrow.parquet as pq

    from omnilpv.control.robust_saturation import promise_of
    from omnilpv.fault.campaign_faults import faults_of
    from omnilpv.studies.campaign import STATE_NAMES, CampaignSpec, draw_run, run_campaign, run_chunk
    from omnilpv.studies.campaign.draws import sensing_of
    from omnilpv.studies.campaign.spec import timing_of

    spec = CampaignSpec.from_toml(ROOT / "examples" / "campaign_paper.toml")
    spec = dataclasses.replace(spec, runs=int(os.environ.get("OMNILPV_BENCH_CAMPAIGN_RUNS", spec.runs)))
    design = spec.make_design()
    start = time.perf_counter()
    draws = [draw_run(spec, design.params, r) for r in range(spec.runs)]
    t_draws = time.perf_counter() - start
    start = time.perf_counter()
    plants = [omnilpv.RobotParams.from_mapping(d["params"]) for d in draws]
    t_params = time.perf_counter() - start
    steps = sum(d["rate_hz"] * spec.duration for d in draws)

    if promise_of(design) is not None:  # run_chunk then records at its own rate and adds the certificate's columns
        raise SystemExit(
            "campaign benchmark: the example's design carries a promise; this mirror of run_chunk has none"
        )

    def batch() -> None:
        """The same runs, one simulate_batch call per controller rate and path (what a campaign does per chunk)."""
        for rate, index in sorted({(d["rate_hz"], d["trajectory"]) for d in draws}):
            idx = [i for i, d in enumerate(draws) if d["rate_hz"] == rate and d["trajectory"] == index]
            g = [draws[i] for i in idx]
            omnilpv.simulate_batch(
                design,
                spec.make_trajectory(index),
                initial_state=np.array([[d[f"q0_{n}"] for n in STATE_NAMES] for d in g]),
                plant=[plants[i] for i in idx],
                faults=[faults_of(d, plants[i].u_max, spec.duration) for d, i in zip(g, idx, strict=True)],
                duration=spec.duration,
                rate=rate,
                noise_std=np.array([np.array(spec.noise_std) * d["noise_level"] for d in g]),
                seed=np.array([d["noise_seed"] for d in g], dtype=np.uint64),
                delay=np.array([d["delay_samples"] for d in g], dtype=np.int64),
                timing=[timing_of(d) for d in g],
                **sensing_of(spec, design, g),
            )

    omnilpv.simulate_batch(design, n_runs=2, duration=0.01)
    with tempfile.TemporaryDirectory() as tmp:
        folders = iter(range(100))

        def campaign(**kw) -> None:  # type: ignore[no-untyped-def]
            run_campaign(spec, Path(tmp) / f"c{next(folders)}", **kw)

        def cluster() -> None:
            from dask.distributed import Client, LocalCluster

            with (
                LocalCluster(
                    n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True, dashboard_address=None
                ) as c,
                Client(c) as client,
            ):
                client.run(lambda d: omnilpv.simulate_batch(d, n_runs=1, duration=0.01), design)

        times = interleaved_medians(
            {
                "batch": batch,
                "in_process": lambda: campaign(),
                "dask": lambda: campaign(workers=os.cpu_count() or 1),
                "cluster": cluster,
            },
            2,
        )
        rows = run_chunk(spec, design, 0)
        start = time.perf_counter()
        for c in range(spec.n_chunks):  # as many chunk files as the campaign writes
            pq.write_table(pa.Table.from_pylist(rows), Path(tmp) / f"chunk-{c:05d}.parquet")
        t_parquet = time.perf_counter() - start
    b = times["batch"]
    log(
        f"## Campaign: the paper's example, {spec.runs:,} runs ({steps:.3g} closed-loop steps, rates "
        f"{'/'.join(f'{r:g}' for r in spec.rates)} Hz, chunks of {spec.chunk_size}) on {os.cpu_count()} cores\n"
    )
    log("Medians of 2 interleaved repeats of each end-to-end path (the machine is shared; load varies):\n")
    log("| path | time | closed-loop steps per second | ratio to simulate_batch |")
    log("|---|---|---|---|")
    for name, label in (
        ("batch", "`simulate_batch` on the same runs (drawn beforehand), one call per rate"),
        ("in_process", "`run_campaign` (default: in process, the batch kernel on all cores)"),
        (
            "dask",
            f"`run_campaign(workers={os.cpu_count()})`: a local Dask cluster of "
            f"{os.cpu_count()} processes, one kernel thread each",
        ),
    ):
        log(f"| {label} | {times[name]:.2f} s | {steps / times[name]:.3g} | {times[name] / b:.2f} |")
    log("\nWhere a campaign's time goes besides the batch kernel (each part timed alone, once):\n")
    log("| part | time | share of simulate_batch's time |")
    log("|---|---|---|")
    for label, value in (
        (f"drawing the runs' inputs (`draw_run`, {spec.runs:,} streams)", t_draws),
        ("the robots' parameters checked (`RobotParams.from_mapping`)", t_params),
        (f"writing the {spec.n_chunks} chunks as Parquet", t_parquet),
        (
            "starting and stopping the local Dask cluster (workers import omnilpv, load the compiled kernels)",
            times["cluster"],
        ),
    ):
        log(f"| {label} | {value:.2f} s | {value / b:.2f} |")
    log("")
    return {"runs": spec.runs, **times}


def main() -> int:
    rows: list[str] = []
    log = lambda s: (print(s, flush=True), rows.append(s))  # noqa: E731
    params = omnilpv.RobotParams.paper()
    co = params.coefficients()

    load_at_start = os.getloadavg()[0]
    print("designing (guaranteed cost, direct Clarabel) ...", flush=True)
    start = time.perf_counter()
    design = omnilpv.design(params)
    design_direct = time.perf_counter() - start
    design.save(ROOT / "benchmarks" / ".design.json")

    # -- closed loop ---------------------------------------------------------------
    dt, rates, q0, qr0 = loop_inputs(design, 20.0)
    _run_compiled(design, params, dt, 1, rates, q0, qr0)  # compile / load cache
    run = omnilpv.simulate(design)
    grid = run.t
    circle = omnilpv.Circle()
    path, circle_desired = circle_path(circle, grid, dt)
    loop = interleaved_medians(
        {
            "kernel": lambda: _run_compiled(design, params, dt, 1, None, q0, qr0, circle=(path, grid, circle_desired)),
            "kernel_arrays": lambda: _run_compiled(design, params, dt, 1, rates, q0, qr0),
            "simulate": lambda: omnilpv.simulate(design),
            "rates": lambda: desired_rates(circle, grid, dt),
            "positions": lambda: desired_positions(circle, grid),
            "metrics": lambda: tracking_metrics_compiled(run.t, run.q, run.qr, run.desired, run.u, run.saturated),
            "metrics_numpy": lambda: tracking_metrics(run.t, run.q, run.qr, run.desired, run.u, run.saturated),
        },
        60,
    )
    t_kernel, t_simulate = loop["kernel"], loop["simulate"]
    short = 2.0
    dt_s, rates_s, _, _ = loop_inputs(design, short)
    t_numpy = median_time(lambda: _run_numpy(design, params, dt_s, 1, rates_s, q0, qr0), 3) * (20.0 / short)
    t_ivp = median_time(lambda: solve_ivp_loop(design, IVP_SECONDS), 1) * (20.0 / IVP_SECONDS)

    log("## Closed loop: the Section 5 run (20 s at 1 kHz, 20,000 samples, one core)\n")
    log("| engine | time per run | ratio to compiled kernel |")
    log("|---|---|---|")
    log(f"| compiled kernel (numba), sampling the circle itself: what `simulate` runs | {t_kernel * 1e3:.2f} ms | 1 |")
    log(
        f"| compiled kernel on the desired rates sampled beforehand (any other path) | "
        f"{loop['kernel_arrays'] * 1e3:.2f} ms | {loop['kernel_arrays'] / t_kernel:.2f} |"
    )
    log(
        f"| `omnilpv.simulate` (kernel + trajectory sampling + metrics) | {t_simulate * 1e3:.2f} ms | "
        f"{t_simulate / t_kernel:.2f} |"
    )
    log(f"| plain NumPy loop (measured on {short:g} s, scaled) | {t_numpy:.2f} s | {t_numpy / t_kernel:.0f} |")
    log(
        f"| NumPy model + `scipy.integrate.solve_ivp` per hold interval (measured on {IVP_SECONDS:g} s, scaled) | "
        f"{t_ivp:.1f} s | {t_ivp / t_kernel:.0f} |"
    )
    log(
        f"\nKernel: {t_kernel / 20000 * 1e9:.0f} ns per closed-loop sample (two RK4 steps, feedforward, schedule, "
        "and the circle at the sample and at the hold's mid-point: the numbers of `Circle.evaluate`, bit for bit).\n"
    )
    log("Where `simulate()` spends the time around its kernel (medians of 60 interleaved repeats):\n")
    log("| part | time | share of the kernel's time |")
    log("|---|---|---|")
    for name, label in (
        ("rates", "desired rates at the hold mid-points, for any other path (one `evaluate`, compiled transpose)"),
        ("positions", "desired positions at the samples, for any other path (one `evaluate`)"),
        ("metrics", "metrics, one compiled pass"),
        ("metrics_numpy", "metrics, the NumPy reference path (not used by the compiled engine)"),
    ):
        log(f"| {label} | {loop[name] * 1e3:.2f} ms | {loop[name] / t_kernel:.2f} |")
    log(
        f"| the rest: `simulate` less the kernel and the compiled metrics (validation, the headings, the result, "
        f"the parts slower inside `simulate` than alone) | "
        f"{(t_simulate - t_kernel - loop['metrics']) * 1e3:.2f} ms | - |\n"
    )

    # -- batch --------------------------------------------------------------------
    n_batch = 200
    omnilpv.simulate_batch(design, n_runs=2, duration=0.01)
    t_batch = median_time(lambda: omnilpv.simulate_batch(design, n_runs=n_batch, duration=20.0), 3)
    t_singles = median_time(lambda: [_run_compiled(design, params, dt, 1, rates, q0, qr0) for _ in range(20)], 1) * (
        n_batch / 20
    )
    steps = n_batch * 20000
    log(f"## Batch: {n_batch} closed loops of 20 s at 1 kHz on {os.cpu_count()} cores\n")
    log("| path | time | closed-loop steps per second | ratio |")
    log("|---|---|---|---|")
    log(
        f"| `simulate_batch` (the per-run loop on 2 threads, metrics on the fly) | {t_batch:.3f} s | {steps / t_batch:.3g} | 1 |"
    )
    log(
        f"| {n_batch} single compiled runs, one after another | {t_singles:.3f} s | {steps / t_singles:.3g} | "
        f"{t_singles / t_batch:.2f} |"
    )
    rss, t_10k = peak_memory_of_batch(10_000)
    log(
        f"\n10,000-run batch (20 s each, 2e8 steps): {t_10k:.1f} s, {2e8 / t_10k:.3g} steps/s, "
        f"peak resident memory of the process {rss:.0f} MiB.\n"
    )

    # -- campaign -----------------------------------------------------------------
    campaign = campaign_benchmark(log)

    # -- synthesis ------------------------------------------------------------------
    box = theta_box(co)
    system = polytopic_system(co, box, CirclePartition.sectors_of(4))
    region = LMIRegion.halfplane(0.1)
    synthesize(system, region, objective="feasibility")
    t_direct = median_time(lambda: synthesize(system, region, objective="feasibility"), 15)
    t_direct_full = median_time(lambda: synthesize(system, region, objective="feasibility", use_symmetry=False), 7)
    t_cvxpy = median_time(
        lambda: synthesize(system, region, objective="feasibility", formulation="cvxpy", use_symmetry=False), 3
    )
    sol = synthesize(system, region, objective="feasibility")
    t_cert = median_time(
        lambda: certify_design(params, 0.1, CirclePartition.sectors_of(4), box, sol.X, np.array(sol.gains)), 15
    )
    t_cert_lmi = median_time(lambda: certify(system, region, sol.X, sol.gains), 15)
    family = DecayRateFamily(system, objective="feasibility")
    t_family = median_time(lambda: family.solve(0.1), 15)
    Q, R = bryson_weights(co.u_max)
    t_gc_cvxpy = median_time(
        lambda: synthesize(system, region, state_weight=Q, input_weight=R, formulation="cvxpy", use_symmetry=False), 1
    )
    t_gc_full = median_time(lambda: synthesize(system, region, state_weight=Q, input_weight=R, use_symmetry=False), 1)
    t_gc_direct = median_time(lambda: synthesize(system, region, state_weight=Q, input_weight=R), 3)

    log("## Synthesis (paper's spec: 4 quadrants, 8 box vertices, 3 triangle vertices, Re z < -0.1)\n")
    log("The quadrants are one quadrant and three wheel relabellings (`omnilpv.lpv.symmetry`): by default")
    log("one quadrant's LMIs go to the solver and the certificate checks all four.\n")
    log("| problem | path | time | ratio to cvxpy |")
    log("|---|---|---|---|")
    log(
        f"| paper's LMIs (45), 96 LMIs 6x6, 789 variables | cvxpy + Clarabel, all four quadrants | "
        f"{t_cvxpy * 1e3:.0f} ms | 1 |"
    )
    log(
        f"| same | direct Clarabel form, all four quadrants | {t_direct_full * 1e3:.0f} ms | "
        f"{t_direct_full / t_cvxpy:.3f} |"
    )
    log(
        f"| same | direct Clarabel form, one quadrant solved (default: 24 LMIs, 213 variables) | "
        f"{t_direct * 1e3:.1f} ms | {t_direct / t_cvxpy:.3f} |"
    )
    log(f"| same | built once (`DecayRateFamily`), solved again | {t_family * 1e3:.1f} ms | {t_family / t_cvxpy:.3f} |")
    log(f"| certificate: X > 0 and the 96 vertex LMIs | NumPy | {t_cert_lmi * 1e3:.2f} ms | - |")
    log(
        f"| certificate: the same + 18,000 frozen closed loops (eigenvalues and Lyapunov), "
        f"{certificate_workers()} threads | NumPy | {t_cert * 1e3:.0f} ms | - |"
    )
    log(
        f"| default design: guaranteed cost, 96 LMIs 13x13 | cvxpy + Clarabel, all four quadrants | "
        f"{t_gc_cvxpy:.2f} s | 1 |"
    )
    log(f"| same | direct Clarabel form, all four quadrants | {t_gc_full:.2f} s | {t_gc_full / t_gc_cvxpy:.2f} |")
    log(f"| same | direct Clarabel form, one quadrant solved | {t_gc_direct:.2f} s | {t_gc_direct / t_gc_cvxpy:.2f} |")
    log(f"\n`omnilpv.design()` end to end (guaranteed cost, certificate included): {design_direct:.2f} s.\n")

    log("## Synthesis time against the number of regions (feasibility objective, direct Clarabel)\n")
    log("| sectors | vertex LMIs | variables | solved sectors | build + solve | all sectors solved | certificate |")
    log("|---|---|---|---|---|---|---|")
    for n_sec in (4, 8, 16, 32):
        part = CirclePartition.sectors_of(n_sec)
        sysn = polytopic_system(co, box, part)
        t_n = median_time(lambda sysn=sysn: synthesize(sysn, region, objective="feasibility"), 3)
        t_full = median_time(lambda sysn=sysn: synthesize(sysn, region, objective="feasibility", use_symmetry=False), 3)
        s_n = synthesize(sysn, region, objective="feasibility")
        t_c = median_time(
            lambda part=part, s_n=s_n: certify_design(params, 0.1, part, box, s_n.X, np.array(s_n.gains)), 3
        )
        log(
            f"| {n_sec} | {sysn.n_lmis} | {21 + n_sec * 8 * 24} | {s_n.solved_regions} | {t_n * 1e3:.0f} ms | "
            f"{t_full * 1e3:.0f} ms | {t_c * 1e3:.0f} ms |"
        )
    log("")

    log("## Against the targets of the speed issue\n")
    log("| target | measured | met |")
    log("|---|---|---|")
    targets = [
        ("Section 5 run (20 s at 1 kHz) in the compiled kernel <= 5 ms", f"{t_kernel * 1e3:.2f} ms", t_kernel <= 5e-3),
        (
            "batch throughput >= 6e6 closed-loop steps/s on this machine",
            f"{steps / t_batch:.3g} steps/s",
            steps / t_batch >= 6e6,
        ),
        ("peak memory of a 10,000-run batch <= 1 GiB", f"{rss:.0f} MiB", rss <= 1024),
        (
            "`simulate()` end to end within 1.25x of its compiled kernel",
            f"{t_simulate / t_kernel:.2f}x",
            t_simulate <= 1.25 * t_kernel,
        ),
        (
            f"a campaign within 1.5x of `simulate_batch` for the same runs ({campaign['runs']:,} runs)",
            f"{campaign['in_process'] / campaign['batch']:.2f}x by default (in process); "
            f"{campaign['dask'] / campaign['batch']:.2f}x on a local Dask cluster",
            campaign["in_process"] <= 1.5 * campaign["batch"],
        ),
        (
            "paper's LMI problem solved and certified <= 50 ms (certificate with the 18,000 frozen closed loops)",
            f"{(t_direct + t_cert) * 1e3:.0f} ms ({t_direct * 1e3:.0f} ms build + solve, {t_cert * 1e3:.0f} ms "
            "certificate)",
            t_direct + t_cert <= 0.05,
        ),
        (
            "the same, certificate of X and the 96 vertex LMIs only",
            f"{(t_direct + t_cert_lmi) * 1e3:.0f} ms",
            t_direct + t_cert_lmi <= 0.05,
        ),
    ]
    for name, value, met in targets:
        log(f"| {name} | {value} | {'yes' if met else 'no'} |")
    log("")

    bench_export_c(log)
    log("")

    bench_mujoco(log)
    log("")

    import clarabel
    import cvxpy  # noqa: E401
    import numba
    import scipy

    header = [
        "# Benchmarks",
        "",
        f"Measured by `make bench` on {time.strftime('%Y-%m-%d')}: {platform.platform()}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; Python {platform.python_version()}, "
        f"NumPy {np.__version__}, SciPy {scipy.__version__}, numba {numba.__version__}, cvxpy {cvxpy.__version__}, "
        f"Clarabel {clarabel.__version__}. Medians over repeats; every ratio compares two paths measured in this run. "
        "The machine is shared and its load varies: the closed loop and the campaign are timed with interleaved "
        "repeats (each path in turn), so that a ratio compares two paths under the same load. "
        f"Load average (1 min) {load_at_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, "
        f"on {os.cpu_count()} cores."
        + (LOADED if max(load_at_start, os.getloadavg()[0]) > (os.cpu_count() or 1) else ""),
        "",
    ]
    # the long measurements (robust synthesis: a quarter of an hour) are run by their own scripts and kept in
    # benchmarks/long/*.md, each saying how and when it was measured; they are carried over, not re-measured
    for extra in sorted((ROOT / "benchmarks" / "long").glob("*.md")):
        rows += ["", extra.read_text(encoding="utf-8").rstrip()]
    (ROOT / "BENCHMARKS.md").write_text("\n".join(header + rows) + "\n", encoding="utf-8")
    (ROOT / "benchmarks" / ".design.json").unlink(missing_ok=True)
    print("wrote BENCHMARKS.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
