"""What the MuJoCo robot costs: closed-loop steps per second and real-time factor against the roller count.

Called by ``benchmarks/run.py`` (``make bench``); runnable alone: ``python benchmarks/mujoco_bench.py``.

The Section 5 loop (paper's design, 1 kHz controller) runs on the MuJoCo robot for a few
seconds at each roller count (ellipsoid rollers, 0.5 ms steps, two MuJoCo steps per sample).
Reported: MuJoCo steps per second of stepping alone, its real-time factor, and the whole
loop's (controller in NumPy included). The baseline, measured in the same run and interleaved
with it, is the compiled model kernel on the same samples (``_run_compiled``: the same
controller plus the model's RK4).
"""

from __future__ import annotations

import statistics
import time

import omnilpv
from omnilpv.plants import Mechanics, MujocoPlant, simulate_mujoco

SECONDS = 3.0  # simulated per roller count and repeat
COUNTS = (16, 24, 32, 48)


def bench_mujoco(log, repeats: int = 3) -> None:  # type: ignore[no-untyped-def]
    params = omnilpv.RobotParams.paper()
    d = omnilpv.design(params)
    omnilpv.simulate(d, duration=SECONDS)  # compile and cache the kernel
    plants = {n: MujocoPlant(params, mechanics=Mechanics(roller_count=n)) for n in COUNTS}
    kernel: list[float] = []
    rows: dict = {n: {"steps_per_s": [], "rtf": [], "loop_rtf": []} for n in COUNTS}
    for _ in range(repeats):
        start = time.perf_counter()
        omnilpv.simulate(d, duration=SECONDS)
        kernel.append(time.perf_counter() - start)
        for n, plant in plants.items():
            start = time.perf_counter()
            result = simulate_mujoco(d, plant=plant, duration=SECONDS)
            wall = time.perf_counter() - start
            rows[n]["steps_per_s"].append(result.metrics["mujoco_steps_per_second"])
            rows[n]["rtf"].append(result.metrics["mujoco_real_time_factor"])
            rows[n]["loop_rtf"].append(SECONDS / wall)
    t_kernel = statistics.median(kernel)
    log("\n## The MuJoCo robot\n")
    log(
        f"Section 5 loop, {SECONDS:g} s at 1 kHz, MuJoCo step 0.5 ms (ellipsoid rollers, `implicitfast`); medians "
        f"of {repeats} interleaved repeats. Baseline: the compiled model kernel on the same samples, "
        f"{t_kernel * 1e3:.2f} ms (real-time factor {SECONDS / t_kernel:,.0f}).\n"
    )
    log(
        "| rollers per wheel | degrees of freedom | MuJoCo steps/s | MuJoCo real-time factor | whole loop real-time "
        "factor | whole loop vs compiled model kernel |"
    )
    log("|---|---|---|---|---|---|")
    for n, plant in plants.items():
        loop = statistics.median(rows[n]["loop_rtf"])
        log(
            f"| {n} | {plant.model.nv} | {statistics.median(rows[n]['steps_per_s']):,.0f} | "
            f"{statistics.median(rows[n]['rtf']):.2f} | {loop:.2f} | {SECONDS / t_kernel / loop:,.0f}x slower |"
        )


if __name__ == "__main__":
    bench_mujoco(print)
