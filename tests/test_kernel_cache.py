"""The compiled loops give the same numbers compiled fresh as loaded from numba's cache.

A campaign's workers may compile a kernel or load it from the cache on disk; a test that compares a run with a
stored one may do either. Two processes share one empty cache folder: the first compiles every kernel it runs
(and writes the cache), the second loads them. Their records must be equal bit for bit: same machine, same inputs,
so any difference is the compiler's (an optimisation decided differently on the two paths), never rounding the
tests may tolerate. Slow: the first process compiles the loops cold (about 40 s of CPU).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# Each configuration runs its own specialisation of the loop: noise and delay; a stuck wheel; the timed loop with
# a lost wheel; PWM alone; the threaded batch. A digest of the records of each, printed as JSON.
SCRIPT = r"""
import hashlib, json, sys
import numpy as np
import omnilpv
from omnilpv.robot.wheel_faults import WheelFault
from omnilpv.studies.experiment import Experiment

def digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()

out = {}
for name, path in json.loads(sys.argv[1]).items():
    exp = Experiment.from_toml(path[0])
    d = omnilpv.Design.load(path[1])
    kw = dict(duration=0.3, rate=exp.rate, substeps=2, seed=7)
    timing = omnilpv.Timing(jitter=0.2, compute_delay=0.5, pwm_bits=10, battery_level=0.7, battery_resistance=0.3)
    cases = {
        "noise": dict(noise_std=np.full(6, 1e-3), delay=2),
        "stuck": dict(faults=[WheelFault(0, "stuck", voltage=-5.0, time=0.05, ramp=0.1)]),
        "timed": dict(timing=timing, faults=[WheelFault(1, "lost", time=0.1)]),
        "pwm": dict(timing=omnilpv.Timing(pwm_bits=10)),
    }
    for case, extra in cases.items():
        r = omnilpv.simulate(d, exp.trajectory, **kw, **extra)
        assert r.engine == "compiled"
        out[f"{name}/{case}"] = digest(r.q, r.u, r.qr)
    b = omnilpv.simulate_batch(d, exp.trajectory, n_runs=3, seed=[1, 2, 3], noise_std=np.full(6, 1e-3),
                               duration=0.3, record_rate=exp.rate)
    out[f"{name}/batch"] = digest(b.q, b.u)
print(json.dumps(out))
"""


@pytest.mark.slow
def test_a_loop_compiled_fresh_equals_the_one_loaded_from_the_cache(tmp_path):
    cases = {}
    for name in ("three_wheel", "paper"):
        exp = Experiment.from_toml(EXAMPLES / f"{name}.toml")
        design_file = exp.make_design().save(tmp_path / f"{name}.json")
        cases[name] = [str(EXAMPLES / f"{name}.toml"), str(design_file)]
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"), PYTHONDONTWRITEBYTECODE="1")
    runs = []
    for _ in range(2):  # the first compiles and writes the cache; the second loads it
        done = subprocess.run(
            [sys.executable, "-c", SCRIPT, json.dumps(cases)], env=env, capture_output=True, text=True, check=False
        )
        assert done.returncode == 0, done.stderr[-2000:]
        runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert any((tmp_path / "numba-cache").rglob("*.nbi"))  # the second process had a cache to load
    fresh, cached = runs
    assert len(fresh) == 10
    differ = sorted(k for k in fresh if fresh[k] != cached[k])
    assert not differ, f"compiled fresh and loaded from the cache, these runs differ: {differ}"
