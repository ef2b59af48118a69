"""Cold compile: the CPU time numba takes to compile the test suite's kernels from an empty cache, against a
baseline commit measured in the same run.

Each source tree (the baseline, from ``git archive``, and this checkout) gets its own empty ``NUMBA_CACHE_DIR``.
In it, one process after the other, each timed by the CPU its child process used (``RUSAGE_CHILDREN``):

* the test warm-up's two groups (``tests/numba_warmup.py single``, then ``batch``, as each tree has them): the
  ring's single-run loops, the detector, the batch loop, the fault-tolerant loop and the C engine's plant (and, in
  this checkout, the loop of any base);
* ``bases``: the kernels the default suite compiles outside the warm-up, the loop of any base (the three-wheel and
  the mecanum examples: a run, a run with a stuck wheel, a batch with noise).

Each part gives the CPU of its whole process (start, imports, designs included) and the CPU numba spent
compiling in it (its compile events, outermost only); the ratio compares the compiling. The trees are measured in
turn, ``--rounds`` times each (the machine is shared: interleaving makes the ratio compare the two under the same
load); the minimum per part is reported. Prints Markdown; asserts nothing.
Run: ``.venv/bin/python benchmarks/cold_compile.py [--baseline 77a50fd] [--rounds 1]``
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The suite's kernels outside the warm-up, through the public calls its tests make.
BASES = r"""
import numpy as np
import omnilpv
from omnilpv.robot.wheel_faults import WheelFault
from omnilpv.studies.experiment import Experiment

for name in ("three_wheel", "mecanum"):
    exp = Experiment.from_toml(f"examples/{name}.toml")
    d = omnilpv.design(exp.params, sigma=0.1)
    circle = omnilpv.Circle(radius=1.0, period=20.0)
    omnilpv.simulate(d, circle, duration=0.05)
    omnilpv.simulate(d, circle, duration=0.05, faults=[WheelFault(0, "stuck", time=0.02, voltage=1.0)])
    omnilpv.simulate_batch(d, circle, n_runs=2, duration=0.05, noise_std=np.full(6, 1e-4))
"""


#: Run in each child before its work: numba's compile events, outermost only, summed into CPU seconds and printed
#: as the last line when the process exits.
METER = r"""
import atexit, sys, time
from numba.core import event

class _Meter(event.Listener):
    depth, start, total = 0, 0.0, 0.0
    def on_start(self, ev):
        if self.depth == 0:
            self.start = time.process_time()
        self.depth += 1
    def on_end(self, ev):
        self.depth -= 1
        if self.depth == 0:
            self.total += time.process_time() - self.start

_meter = _Meter()
event.register("numba:compile", _meter)
atexit.register(lambda: print(f"numba-compile-cpu {_meter.total:.3f}"))
"""


def _cpu(code: str, env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """CPU seconds (user + system) of a process running ``code``, and of numba compiling in it."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run([sys.executable, "-c", METER + code], env=env, cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"cold_compile: a child failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    compiling = float(done.stdout.strip().splitlines()[-1].split()[-1])
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), compiling


def measure(tree: Path) -> dict[str, tuple[float, float]]:
    """(process CPU, compile CPU) seconds of each part, from an empty numba cache, for the sources under ``tree``."""
    with tempfile.TemporaryDirectory(prefix="omnilpv-cold-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(tree / "src"), PYTHONDONTWRITEBYTECODE="1")
        parts = {}
        for group in ("single", "batch"):
            warm = f"sys.path.insert(0, 'tests'); import numba_warmup; numba_warmup._warm({group!r})"
            parts[group] = _cpu(warm, env, tree)
        parts["bases"] = _cpu(BASES, env, tree)
    return parts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="77a50fd", help="the git commit to compare with (default %(default)s)")
    parser.add_argument("--rounds", type=int, default=1, help="rounds of the two trees, in turn")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="omnilpv-baseline-") as old:
        archive = subprocess.run(
            ["git", "archive", args.baseline, "src", "tests/numba_warmup.py", "examples"], cwd=ROOT, capture_output=True
        )
        if archive.returncode != 0:
            raise SystemExit(f"cold_compile: git archive {args.baseline} failed: {archive.stderr.decode()}")
        subprocess.run(["tar", "-x", "-C", old], input=archive.stdout, check=True)
        trees = {"baseline": Path(old), "this checkout": ROOT}
        runs: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                runs[name].append(measure(tree))
    best = {
        name: {part: tuple(min(r[part][i] for r in rs) for i in (0, 1)) for part in rs[0]} for name, rs in runs.items()
    }
    load = os.getloadavg()[0]
    print(f"Cold numba compile, CPU seconds (min of {args.rounds} round(s); load average {load:.1f} at the end)\n")
    print(f"| part | baseline ({args.baseline}): process / compiling | this checkout: process / compiling | ratio |")
    print("|---|---|---|---|")
    for part in ("single", "batch", "bases", "all"):
        if part == "all":
            old_s, new_s = (tuple(sum(v[i] for v in best[n].values()) for i in (0, 1)) for n in trees)
        else:
            old_s, new_s = best["baseline"][part], best["this checkout"][part]
        print(
            f"| {part} | {old_s[0]:.1f} s / {old_s[1]:.1f} s | {new_s[0]:.1f} s / {new_s[1]:.1f} s | "
            f"{new_s[1] / old_s[1]:.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
