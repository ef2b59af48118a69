"""What this round's loops cost, each as a ratio against a baseline timed in the same run (interleaved medians):

- the loop with sensors and the certified LPV observer in its compiled kernel, against the same loop in the plain
  NumPy loop (the same splitmix sensor streams, so the same numbers to rounding);
- the controller hardware's timing (jitter, computation delay, PWM, a sagging battery) in the batch kernel,
  against the ideal hardware through the same kernel;
- the example bases of other layouts (three omni wheels, mecanum, RoboCup) in the compiled loop of any base,
  against the paper's ring in its own kernel, and the three-wheel base in the NumPy loop against the ring's.

``python benchmarks/sensing_timing.py`` measures (about a minute) and writes ``benchmarks/long/sensing_timing.md``,
which ``benchmarks/run.py`` carries into BENCHMARKS.md.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from pathlib import Path

import numpy as np
from numba import njit

import omnilpv
from omnilpv.estimation import Gyro, LPVObserver, PoseSensor
from omnilpv.sim.base_kernels import base_controller, base_rk4
from omnilpv.sim.compiled_sensing import SplitmixSensors
from omnilpv.sim.kernels import controller_step, rk4_held, robot_rk4
from omnilpv.sim.runs import base_control_arrays, base_plant_rows, control_arrays
from omnilpv.studies.experiment import Experiment

ROOT = Path(__file__).resolve().parents[1]
#: The example bases of other layouts, each run with its own design.
EXAMPLE_BASES = ("three_wheel", "mecanum", "robocup")


def interleaved(fns: dict, repeats: int) -> dict[str, float]:
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


# -- one step of each part, per call: where the general kernel's time goes ----------------------------------------

_Q0 = np.array([0.0, 0.1, 0.0, 0.2, 0.3, 0.5])
_DESIRED = np.array([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])


@njit(cache=True)
def _plant_base(pr, n_wheels, steps):  # type: ignore[no-untyped-def]
    q, u = _Q0.copy(), np.linspace(-3.0, 3.0, n_wheels)
    for _ in range(steps):
        base_rk4(pr, n_wheels, q, u, 1e-3, math.sin(q[4]), math.cos(q[4]), True)
    return q


@njit(cache=True)
def _plant_ring(pc, steps):  # type: ignore[no-untyped-def]
    q, u = _Q0.copy(), np.linspace(-3.0, 3.0, 4)
    for _ in range(steps):
        robot_rk4(pc, q, u, 1e-3, math.sin(q[4]), math.cos(q[4]), True)
    return q


@njit(cache=True)
def _controller_base(ctl, steps):  # type: ignore[no-untyped-def]
    qm, qr = _Q0.copy(), _Q0 + 0.01
    n = ctl.Bb.shape[1]
    d = np.empty(7)
    d[:6] = _DESIRED
    d[6] = 1e-3
    ur, u, f, th, K = np.empty(n), np.empty(n), np.empty(3), np.empty(5), np.empty(6 * n)
    L, gam = np.empty((3, 3)), np.empty(ctl.gains.shape[1] // (6 * n))
    total = 0.0
    for k in range(steps):
        qm[4] = 0.3 + k * 1e-5
        base_controller(ctl, n, d, math.sin(qm[4]), math.cos(qm[4]), qm, qr, ur, u, L, f, th, gam, K)
        total += u[0]
    return total


@njit(cache=True)
def _controller_ring(coef, lo, hi, offset, gains, steps):  # type: ignore[no-untyped-def]
    qm, qr = _Q0.copy(), _Q0 + 0.01
    ur, u = np.empty(4), np.empty(4)
    total = 0.0
    for k in range(steps):
        qm[4] = 0.3 + k * 1e-5
        _, s, c, omega, front, normal, sgn_w = controller_step(coef, lo, hi, offset, gains, _DESIRED, qm, qr, ur, u)
        rk4_held(coef, qr, ur, 1e-3, s, c, omega, front, normal, sgn_w)
        total += u[0]
    return total


def per_call(design, three, three_design) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Nanoseconds per call of the plant's RK4 step and of the controller's sample (with its reference step)."""
    steps = 200_000
    pc = design.params.coefficients().as_array()
    pr = base_plant_rows([three.params])[0]
    ring, ctl = control_arrays(design), base_control_arrays(three_design)
    fns = {
        "plant, ring": lambda: _plant_ring(pc, steps),
        "plant, three_wheel": lambda: _plant_base(pr, three.params.n_wheels, steps),
        "controller, ring": lambda: _controller_ring(
            ring.coef, ring.box_lo, ring.box_hi, ring.offset, ring.gains, steps
        ),
        "controller, three_wheel": lambda: _controller_base(ctl, steps),
    }
    for fn in fns.values():
        fn()
    return {k: v / steps * 1e9 for k, v in interleaved(fns, 5).items()}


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
    bases_of = {name: Experiment.from_toml(ROOT / "examples" / f"{name}.toml") for name in EXAMPLE_BASES}
    base_designs = {name: exp.make_design() for name, exp in bases_of.items()}
    for name, exp in bases_of.items():
        omnilpv.simulate(base_designs[name], circle, duration=0.01, plant=exp.params)  # compile or load
    runs = {"ring, compiled": lambda: omnilpv.simulate(design, circle)}
    for name, exp in bases_of.items():
        runs[f"{name}, compiled"] = lambda n=name, e=exp: omnilpv.simulate(base_designs[n], circle, plant=e.params)
    bases = interleaved(runs, 15)
    short = interleaved(
        {
            "ring, numpy": lambda: omnilpv.simulate(design, circle, duration=2.0, engine="numpy"),
            "three_wheel, numpy": lambda: omnilpv.simulate(
                base_designs["three_wheel"], circle, duration=2.0, plant=bases_of["three_wheel"].params, engine="numpy"
            ),
        },
        3,
    )
    ring = bases["ring, compiled"]
    parts = per_call(design, bases_of["three_wheel"], base_designs["three_wheel"])
    base_rows = [
        f"| {name} ({bases_of[name].params.n_wheels} wheels, {base_designs[name].gains.shape[1]} box vertices), "
        f"compiled loop of any base (20 s) | {bases[name + ', compiled'] * 1e3:.2f} ms | "
        f"{bases[name + ', compiled'] / ring:.2f} |"
        for name in EXAMPLE_BASES
    ]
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
        f"| `simulate()` of Section 5: the paper's ring, its own kernel (20 s) | {ring * 1e3:.2f} ms | 1 |",
        *base_rows,
        f"| three_wheel against mecanum: three wheels and four in the same loop of any base, the same box axes | "
        f"{bases['three_wheel, compiled'] * 1e3:.2f} ms | "
        f"{bases['three_wheel, compiled'] / bases['mecanum, compiled']:.2f} |",
        f"| the paper's ring, NumPy loop (2 s) | {short['ring, numpy'] * 1e3:.0f} ms | 1 |",
        f"| three omni wheels, NumPy loop (2 s) | {short['three_wheel, numpy'] * 1e3:.0f} ms | "
        f"{short['three_wheel, numpy'] / short['ring, numpy']:.2f} |",
        f"| one plant RK4 step, the ring's kernel | {parts['plant, ring']:.0f} ns | 1 |",
        f"| one plant RK4 step, three wheels in the general kernel | {parts['plant, three_wheel']:.0f} ns | "
        f"{parts['plant, three_wheel'] / parts['plant, ring']:.2f} |",
        f"| one controller sample with its reference step, the ring's kernel | {parts['controller, ring']:.0f} ns | 1 |",
        f"| the same, three wheels in the general kernel | {parts['controller, three_wheel']:.0f} ns | "
        f"{parts['controller, three_wheel'] / parts['controller, ring']:.2f} |",
        "",
        f"Measured by `python benchmarks/sensing_timing.py` on {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, "
        f"load average {load:.1f} at the start and {os.getloadavg()[0]:.1f} at the end. The bases' rows are `simulate()` "
        "of their own designs on their own circle-tracking runs, as ratios to the ring's `simulate()`: the target "
        '"a three-wheel simulate() costs no more per step than the four-wheel one" is met against a four-wheel base '
        "in the same loop (the three_wheel against mecanum row, at most 1), and not against the paper's ring in its "
        "own kernel (the three_wheel row). The per-call rows say where the time goes: the plant's step (the "
        "rim-speed model folded into a 3 x 3 back-EMF matrix and a held wrench) costs what the ring's does, the "
        "controller's sample about twice: its loops run over the wheels, the box axes and the vertices of a "
        "design known only at run time, where the ring's kernel is unrolled for four wheels and eight vertices. "
        "Closing the gap would take kernels specialised per (wheels, axes), generated like the C.",
    ]
    (ROOT / "benchmarks" / "long" / "sensing_timing.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
