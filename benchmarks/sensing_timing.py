"""What this round's loops cost, each as a ratio against a baseline timed in the same run (interleaved medians):

- the loop with sensors and the certified LPV observer in its compiled kernel, against the same loop in the plain
  NumPy loop (the same splitmix sensor streams, so the same numbers to rounding);
- the controller hardware's timing (jitter, computation delay, PWM, a sagging battery) in the batch kernel,
  against the ideal hardware through the same kernel;
- a base of its own (three omni wheels) in the NumPy loop, against the paper's ring in the same loop and in
  its compiled kernel.

``python benchmarks/sensing_timing.py`` measures (about a minute) and writes ``benchmarks/long/sensing_timing.md``,
which ``benchmarks/run.py`` carries into BENCHMARKS.md.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import numpy as np

import omnilpv
from omnilpv.estimation import Gyro, LPVObserver, PoseSensor
from omnilpv.sim.compiled_sensing import SplitmixSensors
from omnilpv.studies.experiment import Experiment

ROOT = Path(__file__).resolve().parents[1]


def interleaved(fns: dict, repeats: int) -> dict[str, float]:
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> int:
    load = os.getloadavg()[0]
    design = omnilpv.design()
    circle = omnilpv.Circle()
    sensors = SplitmixSensors(Gyro(), PoseSensor(rate=50.0, latency=0.02, dropout_probability=0.2))
    observer = LPVObserver(design.params, sigma=2.0)
    sensing = dict(duration=2.0, sensors=sensors, estimator=observer)
    omnilpv.simulate(design, circle, **sensing)  # compile or load
    loops = interleaved(
        {
            "compiled": lambda: omnilpv.simulate(design, circle, **sensing),
            "numpy": lambda: omnilpv.simulate(design, circle, engine="numpy", **sensing),
        },
        3,
    )
    timing = omnilpv.Timing(jitter=0.2, compute_delay=0.5, pwm_bits=10, battery_level=0.9, battery_resistance=0.2)
    omnilpv.simulate(design, circle, timing=timing)
    hardware = interleaved(
        {
            "ideal": lambda: omnilpv.simulate(design, circle, noise_std=np.zeros(6)),  # the same batch kernel
            "timed": lambda: omnilpv.simulate(design, circle, timing=timing),
        },
        15,
    )
    three = Experiment.from_toml(ROOT / "examples" / "three_wheel.toml")
    three_design = three.make_design()
    bases = interleaved(
        {
            "ring, compiled": lambda: omnilpv.simulate(design, circle, duration=2.0),
            "ring, numpy": lambda: omnilpv.simulate(design, circle, duration=2.0, engine="numpy"),
            "three wheels, numpy": lambda: omnilpv.simulate(three_design, circle, duration=2.0, plant=three.params),
        },
        3,
    )
    lines = [
        "## The loops of sensors, timing and other bases (one core)",
        "",
        "| loop | time | ratio to its baseline |",
        "|---|---|---|",
        f"| sensors + LPV observer, compiled kernel (2 s at 1 kHz) | {loops['compiled'] * 1e3:.1f} ms | 1 |",
        f"| the same in the NumPy loop (the baseline's numbers to rounding) | {loops['numpy'] * 1e3:.0f} ms | "
        f"{loops['numpy'] / loops['compiled']:.0f} |",
        f"| Section 5, ideal hardware, batch kernel (20 s at 1 kHz) | {hardware['ideal'] * 1e3:.2f} ms | 1 |",
        f"| the same with jitter, computation delay, 10-bit PWM and a sagging battery | "
        f"{hardware['timed'] * 1e3:.2f} ms | {hardware['timed'] / hardware['ideal']:.2f} |",
        f"| the paper's ring, compiled kernel (2 s) | {bases['ring, compiled'] * 1e3:.1f} ms | 1 |",
        f"| the paper's ring, NumPy loop (2 s) | {bases['ring, numpy'] * 1e3:.0f} ms | "
        f"{bases['ring, numpy'] / bases['ring, compiled']:.0f} |",
        f"| three omni wheels, NumPy loop (2 s; no kernel for other bases yet) | "
        f"{bases['three wheels, numpy'] * 1e3:.0f} ms | {bases['three wheels, numpy'] / bases['ring, compiled']:.0f} |",
        "",
        f"Measured by `python benchmarks/sensing_timing.py` on {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, "
        f'load average {load:.1f} at the start and {os.getloadavg()[0]:.1f} at the end. The target "a three-wheel '
        'simulate() costs no more per step than the four-wheel one" is not met: the three-wheel base runs '
        f"{bases['three wheels, numpy'] / bases['ring, numpy']:.2f}x the ring's NumPy loop (the general model, "
        "`robot.dynamics`, evaluated per RK4 stage) and far above the ring's kernel, until the kernels take N wheels.",
    ]
    (ROOT / "benchmarks" / "long" / "sensing_timing.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
