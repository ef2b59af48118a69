"""Robust and sampled-data synthesis with omnilpv.lpv on a plant that is not a robot.

A mass on a spring, ``x'' = -x - c x' + b u``, with a damping ``c in [0.2, 0.6]`` and an input gain
``b in [0.5, 1.5]`` known only to lie in those intervals (constant, unknown):

1. one state feedback for every plant of the box, poles in ``Re z < -0.5``
   (common quadratic Lyapunov matrix), checked again in NumPy and on 500 random plants;
2. the largest decay rate reachable with ``|K| <= 4`` (bisection on a problem built once);
3. the sampled-data loop: the rate from which the zero-order-hold loop is *proven* to contract
   over the whole box, against the exact vertex discretisations.

Run: ``.venv/bin/python examples/lpv/robust_mass_spring.py``
"""

from __future__ import annotations

import numpy as np

from omnilpv.lpv import (
    LMIRegion,
    UncertainRegion,
    UncertainSwitchingSystem,
    certified_min_rate,
    certify_robust,
    robust_max_sigma,
    synthesize_robust,
)


def mass_spring(c_range=(0.2, 0.6), b_range=(0.5, 1.5)) -> UncertainSwitchingSystem:
    """One region, one scheduled vertex; the uncertainty vertices pair an A-perturbation with a B-multiplier."""
    c0 = float(np.mean(c_range))
    A = np.array([[[0.0, 1.0], [-1.0, -c0]]])
    B = np.array([[[0.0], [1.0]]])
    dA = [np.array([[0.0, 0.0], [0.0, c0 - c]]) for c in c_range for _ in b_range]
    T = [np.diag([1.0, b]) for _ in c_range for b in b_range]
    return UncertainSwitchingSystem((UncertainRegion(A, B, np.array(dA), np.array(T)),))


def main() -> dict[str, float]:
    system = mass_spring()
    sigma = 0.5
    sol = synthesize_robust(system, LMIRegion.halfplane(sigma), objective="min_gain")
    cert = certify_robust(system, LMIRegion.halfplane(sigma), sol.X, sol.gains)
    K = sol.gains[0][0]
    rng = np.random.default_rng(0)
    worst = max(
        np.max(np.linalg.eigvals(np.array([[0.0, 1.0], [-1.0 + b * K[0, 0], -c + b * K[0, 1]]])).real)
        for c, b in zip(rng.uniform(0.2, 0.6, 500), rng.uniform(0.5, 1.5, 500), strict=False)
    )
    best_sigma, _ = robust_max_sigma(system, upper=10.0, tol=1e-3, gain_bound=4.0)
    region = system.regions[0]
    # the vertex closed loops A + dA_u + T_u B K and their open loops A + dA_u (one A, one B vertex here)
    open_loop = region.A[0] + region.dA
    closed = open_loop + region.T @ region.B[0] @ sol.gains[0][0]
    proven = certified_min_rate(open_loop, closed - open_loop, sol.X)
    exact = certified_min_rate(open_loop, closed - open_loop, sol.X, exact=True)
    print(
        f"gain K = {K.ravel()}, certified decay rate over the box {cert.decay_rate:.3f} 1/s "
        f"(asked {sigma}); largest Re(lambda) on 500 random plants: {worst:.3f}"
    )
    print(f"largest sigma with |K| <= 4: {best_sigma:.3f} 1/s")
    print(f"sampled loop: proven to contract from {proven:.1f} Hz; exact vertex discretisations from {exact:.1f} Hz")
    return {
        "decay_rate": cert.decay_rate,
        "worst_real_part": worst,
        "max_sigma_gain_4": best_sigma,
        "proven_min_rate_hz": proven,
        "vertex_min_rate_hz": exact,
    }


if __name__ == "__main__":
    main()
