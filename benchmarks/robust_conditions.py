"""Lyapunov conditions compared on the robot's robust design problem (issue 12, section 2).

For uncertainty half-widths 0, 5, 10, 20, 30 % on the mass M and the front viscous friction Bv
(they move A11, A22 and the input gain b), with every vertex gain held to ``||K||_2 <= 200`` V per
unit error: the largest decay rate sigma certified over the whole box (bisection), by the common
quadratic Lyapunov matrix and by the parameter-dependent one (``omnilpv.lpv.synthesize_robust``,
``lyapunov="parameter"``), and the time of one solve. Prints a Markdown table; not a test.

Run: ``.venv/bin/python benchmarks/robust_conditions.py``
"""

from __future__ import annotations

import time

import omnilpv
from omnilpv.control.design import make_partition
from omnilpv.errors import InfeasibleDesignError
from omnilpv.lpv import LMIRegion, robust_max_sigma, synthesize_robust
from omnilpv.robot.errormodel import ParameterUncertainty, theta_box, uncertain_system

GAIN_BOUND = 200.0
WIDTHS = (0.0, 0.05, 0.10, 0.20, 0.30)


def parameter_max_sigma(system, upper: float, tol: float) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Bisection on sigma with the parameter-dependent condition (rebuilt for each sigma); seconds per solve."""
    lo, hi, solves, elapsed = 0.0, upper, 0, 0.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        start = time.perf_counter()
        try:
            synthesize_robust(system, LMIRegion.halfplane(mid), lyapunov="parameter", gain_bound=GAIN_BOUND)
            lo = mid
        except InfeasibleDesignError:
            hi = mid
        elapsed += time.perf_counter() - start
        solves += 1
    return lo, elapsed / max(solves, 1)


def main() -> None:
    params = omnilpv.RobotParams.paper()
    co = params.coefficients()
    part = make_partition("quadrants")
    print(f"| width (M, Bv) | uncertainty vertices | common X: largest sigma | s per solve | "
          f"X(mu): largest sigma | s per solve (eps grid) |")
    print("|---|---|---|---|---|---|")
    for w in WIDTHS:
        box_widths = ParameterUncertainty(params, {"M": w, "Bv": w})
        box = theta_box(co, omega_max=box_widths.omega_bar_max(co.u_max))
        system = uncertain_system(co, box, part, box_widths)
        start = time.perf_counter()
        common, _ = robust_max_sigma(system, upper=20.0, tol=0.05, gain_bound=GAIN_BOUND)
        common_time = (time.perf_counter() - start) / 11  # 2 builds, about 9 solves
        parameter, per_solve = parameter_max_sigma(system, upper=max(2 * common, 1.0), tol=0.05)
        print(f"| ±{100 * w:g} % | {system.regions[0].n_uncertain} | {common:.3f} | {common_time:.2f} | "
              f"{parameter:.3f} | {per_solve:.2f} |", flush=True)


if __name__ == "__main__":
    main()
