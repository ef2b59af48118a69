"""Scripted mutants of the numba kernels: each planted bug must make the tests fail.

A source-level mutation tool would recompile the kernels for every mutant (minutes each).
Here each mutant is one textual change to a temporary copy of the package, and the
relevant tests run against that copy with ``NUMBA_DISABLE_JIT=1``: the kernels then run
as the plain Python they are written in (same code, same arithmetic order), which is
slow but needs no compilation, so the tests chosen are the short step-by-step ones.
The unmutated copy runs first and must pass, so a "killed" mutant is killed by its bug.

Usage: ``python tools/mutants/kernel_mutants.py [--only NAME ...]``; exit status 1 when a
mutant survives or no longer applies (the kernel changed: update its text here).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
KERNELS = "omnilpv/sim/kernels.py"

#: The tests that see the kernels sample by sample (short enough without the JIT).
TESTS = ["tests/test_stepwise.py", "tests/test_oracles.py", "-k",
         "stepwise or compiled_loop or noise or seed or delay or fault or numpy_loop or sample_by_sample"]

#: (name, what the bug is, file, text, replacement)
MUTANTS = [
    ("sector-index", "the sector of theta rounded up instead of down", KERNELS,
     "region = int(math.floor(a / (_TWO_PI / n_regions)))", "region = int(math.ceil(a / (_TWO_PI / n_regions)))"),
    ("vertex-weight", "two vertices' multilinear weights exchanged", KERNELS,
     "g0, g1, g2, g3 = s0 * s1 * s2, s0 * s1 * t2, s0 * t1 * s2, s0 * t1 * t2",
     "g0, g1, g2, g3 = s0 * s1 * s2, s0 * t1 * s2, s0 * s1 * t2, s0 * t1 * t2"),
    ("box-clip", "the th2 coordinate not clipped to the box", KERNELS,
     "t1 = min(max((th2 - box_lo[1]) / (box_hi[1] - box_lo[1]), 0.0), 1.0)",
     "t1 = (th2 - box_lo[1]) / (box_hi[1] - box_lo[1])"),
    ("saturation-bound", "voltages clipped at 1.1 u_max", KERNELS,
     "    u_max = coef[8]\n    theta, omega = q[4], q[5]", "    u_max = 1.1 * coef[8]\n    theta, omega = q[4], q[5]"),
    ("delay-ignored", "the delayed input read from the current slot", KERNELS,
     "src = (k - delay) % (delay + 1)", "src = k % (delay + 1)"),
    ("partial-fault-stuck", "every partial loss of effectiveness turned into a dead wheel", KERNELS,
     "g = 1.0 + level * (faults[j, 2] - 1.0)", "g = 1.0 + level * (0.0 - 1.0)"),
    ("noise-scale", "measurement noise three times too large on x, y, theta", KERNELS,
     "qm[i] += std[i] * rad", "qm[i] += 3.0 * std[i] * rad"),
    ("noise-pairing", "the second normal of a Box-Muller pair drawn from the cosine", KERNELS,
     "qm[i + 1] += std[i + 1] * rad * math.sin(2.0 * math.pi * u2)",
     "qm[i + 1] += std[i + 1] * rad * math.cos(2.0 * math.pi * u2)"),
    ("feedforward-sign", "beta_x = ddp_x + f_x instead of - f_x", KERNELS, "r0 = d[3] - fx", "r0 = d[3] + fx"),
    ("rk4-weight", "one RK4 stage weighted 1 instead of 2 (the healthy robot's vx)", KERNELS,
     "u0, u1, u2, u3)\n    h6 = h / 6.0\n    q[0] = x + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)\n"
     "    q[1] = vx + h6 * (a1x + 2.0 * a2x + 2.0 * a3x + a4x)",
     "u0, u1, u2, u3)\n    h6 = h / 6.0\n    q[0] = x + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)\n"
     "    q[1] = vx + h6 * (a1x + 2.0 * a2x + a3x + a4x)"),
    ("substeps", "the robot stepped by dt in every substep", KERNELS,
     "        h = dt / substeps\n        for k in range(n):",
     "        h = dt\n        for k in range(n):"),
    ("sign-deadband", "sign() without its dead band (sign(0) = -1)", KERNELS,
     "    return 1.0 * (v > SIGN_DEADBAND) - 1.0 * (v < -SIGN_DEADBAND)",
     "    return 1.0 * (v > 0.0) - 1.0 * (v <= 0.0)"),
    ("reference-schedule", "the reference model scheduled on omega = 0", KERNELS,
     "rk4_held(coef, qr, ur, dt, s, c, omega, front, normal, sgn_w)\n                for sub in range(substeps):",
     "rk4_held(coef, qr, ur, dt, s, c, 0.0, front, normal, sgn_w)\n                for sub in range(substeps):"),
]


def run_tests(src: Path, log: Path) -> int:
    env = dict(os.environ, PYTHONPATH=f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               NUMBA_DISABLE_JIT="1", PYTHONDONTWRITEBYTECODE="1")
    check = subprocess.run([sys.executable, "-c", "import omnilpv; print(omnilpv.__file__)"], env=env,
                           capture_output=True, text=True, cwd=ROOT)
    if not check.stdout.strip().startswith(str(src)):
        raise SystemExit(f"the copy is not what Python imports: {check.stdout.strip()} {check.stderr.strip()}")
    with log.open("w") as out:
        return subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *TESTS],
                              env=env, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT).returncode


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="run only these mutants (names)")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.only or m[0] in args.only]
    work = Path(tempfile.mkdtemp(prefix="omnilpv-kernel-mutants-"))
    results = []
    try:
        src = work / "src"
        shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        start = time.perf_counter()
        if run_tests(src, work / "baseline.log") != 0:
            print((work / "baseline.log").read_text()[-3000:])
            print("the unmutated kernels fail the selected tests: fix that first")
            return 1
        print(f"baseline passes ({time.perf_counter() - start:.0f} s)")
        for name, what, rel, old, new in chosen:
            path = src / rel
            original = path.read_text()
            if original.count(old) != 1:
                results.append((name, what, "DOES NOT APPLY"))
                print(f"{name:20s} DOES NOT APPLY ({original.count(old)} matches): update the mutant's text")
                continue
            path.write_text(original.replace(old, new))
            start = time.perf_counter()
            code = run_tests(src, work / f"{name}.log")
            path.write_text(original)
            verdict = "killed" if code == 1 else ("SURVIVED" if code == 0 else f"ERROR (pytest exit {code})")
            results.append((name, what, verdict))
            print(f"{name:20s} {verdict:10s} {time.perf_counter() - start:5.0f} s  {what}")
            if verdict == "SURVIVED":
                print((work / f"{name}.log").read_text()[-1500:])
    finally:
        shutil.rmtree(work, ignore_errors=True)
    killed = sum(v == "killed" for _, _, v in results)
    print(f"kernel mutants killed: {killed} / {len(results)}")
    return 0 if killed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
