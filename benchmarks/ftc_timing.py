"""The fault-tolerant loop's cost per run against the nominal loop of the same robot, measured in the same run.

For the paper's ring (its own kernels) and the three example bases (the loop of any base and its fault-tolerant
loop), a batch of runs with realistic noise and one wheel failing at 8 s on a 20 s circle: ``simulate_batch``
without ``ftc`` (the nominal loop) against ``simulate_batch(..., ftc=FTC(bank))`` (the detector every sample, the
switch to the wheel's virtual actuator once it is isolated). Medians of interleaved repeats; "per run" is a
batch's wall time over its runs, on as many threads as numba has (the batch runs its runs on Python threads), so
a throughput. Prints Markdown; asserts nothing. Run: ``.venv/bin/python benchmarks/ftc_timing.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from pathlib import Path

import numpy as np

import omnilpv
from omnilpv.control.virtual_actuator import virtual_actuator_bank
from omnilpv.fault import DetectorConfig
from omnilpv.fault.ftc import FTC
from omnilpv.robot.wheel_faults import WheelFault
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NOISE = np.array([0.002, 0.01, 0.002, 0.01, 0.005, 0.02])
RUNS = 8


def _robots() -> dict[str, tuple[omnilpv.Design, omnilpv.Trajectory, tuple[str, ...]]]:
    paper = omnilpv.design(omnilpv.RobotParams.paper())
    out = {"paper's ring": (paper, omnilpv.Circle(), ("lost", "reversed", "partial"))}
    for name in ("three_wheel", "mecanum", "robocup"):
        exp = Experiment.from_toml(EXAMPLES / f"{name}.toml")
        kinds = ("reversed", "partial") if name == "three_wheel" else ("lost", "reversed", "partial")
        out[name] = (exp.make_design(), omnilpv.Circle(heading_offset=0.5), kinds)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    lines = [
        "## The fault-tolerant loop against the nominal loop, per run",
        "",
        f"{RUNS} runs of 20 s at 1 kHz, realistic noise, wheel 0 failing at 8 s (a weakened wheel, gamma 0.5; the "
        "three-wheel base cannot hide a loss), medians of interleaved repeats:",
        "",
        "| robot | nominal loop, per run | fault-tolerant loop, per run | ratio | switched |",
        "|---|---|---|---|---|",
    ]
    for name, (design, path, kinds) in _robots().items():
        bank = virtual_actuator_bank(design, wheels=(0,), kinds=kinds)
        kw = dict(
            faults=[WheelFault(0, "effectiveness", gamma=0.5, time=8.0)] * RUNS,
            duration=20.0,
            noise_std=NOISE,
            seed=np.arange(RUNS),
            initial_state=path.initial_reference_state(),
        )
        ftc = FTC(bank, detector=DetectorConfig(noise_std=tuple(NOISE)))
        calls = {
            "nominal": functools.partial(omnilpv.simulate_batch, design, path, **kw),
            "ftc": functools.partial(omnilpv.simulate_batch, design, path, ftc=ftc, **kw),
        }
        for fn in calls.values():
            fn()  # compile or load
        times: dict[str, list[float]] = {k: [] for k in calls}
        last = None
        for _ in range(max(args.repeats, 1)):
            for key, fn in calls.items():
                t0 = time.perf_counter()
                res = fn()
                times[key].append(time.perf_counter() - t0)
                if key == "ftc":
                    last = res
        nominal, tolerant = (statistics.median(times[k]) / RUNS for k in ("nominal", "ftc"))
        switched = int(np.sum(last.detection["va_class"] != "")) if last is not None else 0
        lines.append(
            f"| {name} | {nominal * 1e3:.2f} ms | {tolerant * 1e3:.2f} ms | {tolerant / nominal:.2f} | "
            f"{switched} of {RUNS} |"
        )
    print("\n".join(lines + [""]))


if __name__ == "__main__":
    main()
