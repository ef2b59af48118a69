"""Compile (or load) the numba kernels once, in parallel processes, before the test workers start.

On a cold numba cache each kernel compiles for tens of seconds of CPU, and under
``pytest -n 2`` both workers reach the single-run kernel (and then the batch kernel)
within seconds of each other: both compile it. Here each kernel group is compiled by one
process, two groups at once, through the public calls the tests make (so the argument
types, hence the specialisations, are the tests'); numba's cache is on disk, so the
workers then load the machine code. On a warm cache this costs the two imports (~3 s).

``conftest.py`` calls :func:`warm_in_parallel` in the xdist controller only; set
``OMNILPV_NO_WARMUP=1`` to skip it. ``python tests/numba_warmup.py GROUP`` warms one group.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

#: Groups of about equal compile time, run at once. Each kernel both need is compiled by one of them first while the
#: other compiles something of its own, so that the other loads it from the cache: the faulty plant step by
#: "single", the detector by "batch".
GROUPS = ("single", "batch")


def _warm(group: str) -> None:
    import numpy as np

    import omnilpv
    from omnilpv.fault.detection import detect
    from omnilpv.robot.wheel_faults import WheelFault

    design = omnilpv.design(omnilpv.RobotParams.paper(), sigma=0.1, partition="quadrants")
    circle = omnilpv.Circle(radius=2.0, period=20.0)
    lost = [WheelFault(0, "lost", time=0.02)]
    if group == "single":
        omnilpv.simulate(design, circle, duration=0.05, faults=lost)  # plant_step first: the batch group needs it
        run = omnilpv.simulate(design, circle, duration=0.05)  # the healthy loop, compiled metrics, sampling helpers
        from omnilpv.export.c import find_c_compiler

        if find_c_compiler() is not None:  # the C engine's plant (export.c_runner._plant_hold)
            omnilpv.simulate(design, circle, duration=0.05, engine="c")
        # the loop of any base, which the tests of other bases would otherwise compile on both workers
        from omnilpv.studies.experiment import Experiment

        examples = Path(__file__).resolve().parents[1] / "examples"
        for name in ("three_wheel", "mecanum"):
            base = omnilpv.design(Experiment.from_toml(examples / f"{name}.toml").params, sigma=0.1)
            omnilpv.simulate(base, circle, duration=0.05)
            omnilpv.simulate_batch(base, circle, n_runs=2, duration=0.05, noise_std=np.full(6, 1e-4))
        detect(run.t, run.q, run.u, omnilpv.RobotParams.paper())  # compiled by the batch group meanwhile
        from omnilpv.fault.ftc import FTC

        # the fault-tolerant loop of any base, last: its controller and plant are the loop's, its detector the batch
        # group's by now
        omnilpv.simulate_batch(base, circle, faults=[None], duration=0.05, noise_std=np.full(6, 1e-4), ftc=FTC())
    elif group == "batch":
        run = omnilpv.simulate(design, circle, duration=0.05)  # (loaded or compiled at once by the other group)
        detect(run.t, run.q, run.u, omnilpv.RobotParams.paper())  # the detector first: the single group needs it
        omnilpv.simulate_batch(design, circle, n_runs=2, duration=0.05)  # batch_run, with plant_step by then cached
        from omnilpv.fault.ftc import FTC

        omnilpv.simulate_batch(design, circle, faults=[None], duration=0.05, noise_std=np.full(6, 1e-4), ftc=FTC())
        # the detector of any base (its own kernel: the base's held model), on a three-wheel log
        three = omnilpv.RobotParams.from_mapping({"ring": {"angles_deg": [90.0, 210.0, 330.0], "radius": 0.1}})
        detect(run.t, run.q, np.zeros((run.t.size, 3)), three)
        # the loop with sensors and the LPV observer (sensing_run) is left to the worker whose test needs it (the
        # slow tests): the default suite does not compile it
    else:
        raise SystemExit(f"numba_warmup: group must be one of {GROUPS}, got {group!r}")


def warm_in_parallel(log=print) -> None:  # type: ignore[no-untyped-def]
    """Run every group in its own process, all at once; a failure is reported, never raised."""
    start = time.perf_counter()
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    procs = {
        g: subprocess.Popen(
            [sys.executable, __file__, g],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=Path(__file__).resolve().parents[1],
        )
        for g in GROUPS
    }
    for group, proc in procs.items():
        out, _ = proc.communicate()
        if proc.returncode != 0:  # the tests then compile what they need themselves, and show the error
            log(f"numba warm-up of {group!r} failed (exit {proc.returncode}): {out.strip()[-500:]}")
    log(f"numba kernels compiled or loaded in {time.perf_counter() - start:.0f} s ({len(GROUPS)} processes)")


if __name__ == "__main__":
    _warm(sys.argv[1])
