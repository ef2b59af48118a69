"""Lyapunov conditions compared on the robot's robust design problem.

For uncertainty half-widths 0, 5, 10, 20, 30 % on the mass M and the front viscous friction Bv
(they move A11, A22 and the input gain b), over the Section 5 box with the omega bound of the
uncertainty box, for each condition of :func:`omnilpv.lpv.synthesize_robust`:

* the largest decay rate sigma certified over the whole box with every vertex gain held to
  ``||K||_2 <= 200`` V per unit error (bisection on a problem built once, :func:`robust_max_sigma`);
* the largest vertex gain ``max ||K_i||_2`` at sigma = 0.1 (objective ``"min_gain"``);
* the time of one solve: the min-gain problem at sigma = 0.1, built and solved (wall clock).

Every answer is re-checked by :func:`omnilpv.lpv.certify_robust` (a column says whether it passed).
The extended forms use one slack scalar ``eps = 0.01`` (a time constant below the robot's fastest
closed-loop modes; 0.1 is infeasible there) and a coarser bisection (``tol = 0.04``) than the common
ones (``tol = 0.01``): their solves take 5-25 s each. The whole run took 1,034 s wall on the shared
2-core machine at load 6-10 (about 5 minutes of one core's work by that load; not measured quietly). ``"switched"`` uses ``mu = 2``; the quadrants are relabellings of one another, so it keeps
one matrix (see :mod:`omnilpv.lpv.robust`) and its dwell time is reported beside the heading's.
Prints Markdown tables; not a test.

Run: ``.venv/bin/python benchmarks/robust_conditions.py [--widths 0,0.1]``
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import omnilpv
from omnilpv.control.design import make_partition
from omnilpv.errors import InfeasibleDesignError, SolverError
from omnilpv.lpv import LMIRegion, certify_robust, robust_max_sigma, synthesize_robust
from omnilpv.robot.errormodel import ParameterUncertainty, theta_box, uncertain_system

GAIN_BOUND = 200.0
WIDTHS = (0.0, 0.05, 0.10, 0.20, 0.30)
CONDITIONS = ("common", "dilated", "parameter", "switched")
EPS = 0.01
MU = 2.0
SIGMA_GAIN = 0.1
#: Strictness of the min-gain LMIs: the minimiser sits on their boundary, and with ``X`` up to ~1e5
#: the default 1e-6 leaves the solver's answer a rounding away from failing the re-check.
GAIN_MARGIN = 1e-4


def _certify(system, sigma: float, sol) -> bool:  # type: ignore[no-untyped-def]
    return certify_robust(
        system,
        LMIRegion.halfplane(sigma),
        sol.X,
        sol.gains,
        G=sol.G,
        eps=sol.eps,
        lyapunov=sol.lyapunov,
        mu=sol.mu if sol.lyapunov == "switched" else float("nan"),
        raise_on_failure=False,
    ).passed


def _largest_gain(sol) -> float:  # type: ignore[no-untyped-def]
    return max(float(np.max(np.linalg.norm(K, ord=2, axis=(1, 2)))) for K in sol.gains)


def row(system, lyapunov: str) -> dict[str, object]:  # type: ignore[no-untyped-def]
    extended = lyapunov in ("dilated", "parameter")
    tol = 0.04 if extended else 0.01
    start = time.perf_counter()
    sigma, sol = robust_max_sigma(system, lyapunov=lyapunov, upper=0.8, tol=tol, gain_bound=GAIN_BOUND, eps=EPS, mu=MU)
    sigma_ok = _certify(system, sigma, sol)
    single = time.perf_counter()
    try:
        at = synthesize_robust(
            system,
            LMIRegion.halfplane(SIGMA_GAIN),
            lyapunov=lyapunov,
            objective="min_gain",
            eps=EPS,
            mu=MU,
            margin=GAIN_MARGIN,
        )
        gain, gain_ok = _largest_gain(at), _certify(system, SIGMA_GAIN, at)
    except (InfeasibleDesignError, SolverError):
        gain, gain_ok = math.inf, False
    per_solve = time.perf_counter() - single
    return {
        "sigma": sigma,
        "sigma_ok": sigma_ok,
        "gain": gain,
        "gain_ok": gain_ok,
        "per_solve": per_solve,
        "wall": time.perf_counter() - start,
        "solution": sol,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--widths", default=",".join(str(w) for w in WIDTHS))
    widths = [float(w) for w in parser.parse_args().widths.split(",")]
    params = omnilpv.RobotParams.paper()
    co = params.coefficients()
    part = make_partition("quadrants")
    print(
        "| width (M, Bv) | condition | largest certified sigma (1/s) | largest vertex gain at sigma = 0.1 | "
        "s per solve | re-checked |"
    )
    print("|---|---|---|---|---|---|")
    notes, walls = [], []
    begin = time.perf_counter()
    for w in widths:
        box_widths = ParameterUncertainty(params, {"M": w, "Bv": w})
        omega = box_widths.omega_bar_max(co.u_max)
        system = uncertain_system(co, theta_box(co, omega_max=omega), part, box_widths)
        for lyapunov in CONDITIONS:
            try:
                r = row(system, lyapunov)
            except InfeasibleDesignError:
                print(f"| ±{100 * w:g} % | {lyapunov} | infeasible at sigma = 0 | | | |", flush=True)
                continue
            ok = "yes" if r["sigma_ok"] and r["gain_ok"] else f"sigma {r['sigma_ok']}, gain {r['gain_ok']}"
            print(
                f"| ±{100 * w:g} % | {lyapunov} | {r['sigma']:.3f} | {r['gain']:.1f} | {r['per_solve']:.2f} | {ok} |",
                flush=True,
            )
            walls.append(r["wall"])
            if lyapunov == "switched":
                sol = r["solution"]
                cert = certify_robust(
                    system,
                    LMIRegion.halfplane(r["sigma"]),
                    sol.X,
                    sol.gains,
                    lyapunov="switched",
                    mu=sol.mu,
                    raise_on_failure=False,
                )
                heading = (2 * math.pi / part.n_regions) / omega
                notes.append(
                    f"±{100 * w:g} %: switched jump bound {cert.jump_bound:.4f} (dwell needed "
                    f"{cert.dwell_time_s:.3f} s); the heading at |omega| <= {omega:.1f} rad/s dwells "
                    f"{heading:.3f} s between different boundaries, 0 s at one boundary"
                )
    print()
    for note in notes:
        print(f"- {note}")
    print(f"- total {time.perf_counter() - begin:.0f} s (rows {min(walls):.0f}-{max(walls):.0f} s)")


if __name__ == "__main__":
    main()
