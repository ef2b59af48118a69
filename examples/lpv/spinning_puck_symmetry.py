"""A spinning puck with body-fixed thrusters: switching sectors, symmetry reduction, sampled-data proof.

A puck of mass ``m`` slides on an air table with viscous drag ``d``; two thrusters fixed to its
body push along its own axes, and the puck spins (heading ``phi``, measured, varying as it
likes). In the table's frame

    ``p'' = -(d / m) p' + R(phi) u / m``,   ``R(phi) = [[cos phi, -sin phi], [sin phi, cos phi]]``,

so ``x = (p, p')`` has a constant ``A`` and an input matrix linear in ``(sin phi, cos phi)``, a point
of the unit circle.

* **One polytope fails, by the math.** The square ``[-1, 1]^2`` around the circle (``CirclePartition.single()``)
  holds ``(0, 0)``, where ``B = 0``; the gain does not follow ``B``'s coordinates, so it must
  stabilise ``A`` itself there, whose eigenvalues ``0, 0, -d/m, -d/m`` are not in ``Re z < -sigma``:
  the LMIs are infeasible.
* **Four sectors work** (``CirclePartition.sectors_of(4)``): each triangle holds its quarter arc
  and not the origin.
* **Symmetry.** Turning the heading by a quarter turn relabels the thrusters:
  ``R(phi + pi/2) = R(phi) P`` with the signed permutation ``P = R(pi/2) = [[0, -1], [1, 0]]``, so
  sector ``r``'s vertex systems are sector 0's with ``B^(r) = B^(0) P^r``.
  :func:`~omnilpv.lpv.find_region_symmetry` finds this, and :func:`~omnilpv.lpv.synthesize`
  solves sector 0 alone: the same optimum (``P^T R P = R`` for ``R = I``, see
  :mod:`omnilpv.lpv.symmetry`), and the other gains follow as ``K^(r) = (P^r)^T K^(0)``.
* **Sampled data.** A controller that samples at ``f`` Hz and holds its output gives
  ``x_(k+1) = Phi x_k``; :func:`~omnilpv.lpv.sampled_data_certificate` bounds ``||Phi||_P`` over the
  whole polytope from its vertices and bisects the lowest rate at which that bound proves
  ``V = x^T X^-1 x`` contracts at every sample, whatever the heading does between samples, beside the
  rate at which the exact vertex discretisations alone contract (evidence, not proof).
* **Or design in discrete time.** Here ``A`` is constant, so the exact discretisation
  ``A_d = e^(A h)``, ``B_d = Lambda B(sin phi, cos phi)`` is *affine* in the heading pair: the hull of
  the discretised polygon vertices (:func:`~omnilpv.lpv.zoh_vertices`) holds the discretisation
  at every heading, which is not true in general (``e^(A h)`` is not affine in ``A``).
  :func:`~omnilpv.lpv.discrete_min_radius` finds the smallest disk ``|z| < rho`` that one gain of
  sector 0 reaches with a common ``X`` (de Oliveira-Bernussou-Geromel's dilated LMI,
  ``Phi X Phi^T < rho^2 X``, so ``V`` shrinks by ``rho^2`` at every sample), under the same bound on
  ``||K||`` as the continuous design; the symmetry carries it to the other sectors,
  ``K^(r) = (P^r)^T K^(0)``, with the same ``X`` (the relabelled closed loops are the same matrices).

Run: ``.venv/bin/python examples/lpv/spinning_puck_symmetry.py``
"""

from __future__ import annotations

import time

import numpy as np

from omnilpv.errors import InfeasibleDesignError
from omnilpv.lpv import (
    CirclePartition,
    LMIRegion,
    PolytopicRegion,
    SwitchingPolytopicSystem,
    certify_discrete,
    discrete_min_radius,
    find_region_symmetry,
    sampled_data_certificate,
    synthesize,
    zoh_vertices,
)

MASS, DRAG = 0.5, 0.1  # [kg], [N s/m]
QUARTER_TURN = np.array([[0.0, -1.0], [1.0, 0.0]])  # R(pi/2)


def A_matrix() -> np.ndarray:
    A = np.zeros((4, 4))
    A[:2, 2:] = np.eye(2)
    A[2:, 2:] = -DRAG / MASS * np.eye(2)
    return A


def B_matrix(sin_phi: float, cos_phi: float) -> np.ndarray:
    """``[[0], [R / m]]``, linear in ``(sin phi, cos phi)`` (also off the circle, at polygon vertices)."""
    B = np.zeros((4, 2))
    B[2:] = np.array([[cos_phi, -sin_phi], [sin_phi, cos_phi]]) / MASS
    return B


def puck_system(partition: CirclePartition) -> SwitchingPolytopicSystem:
    """One region per sector: the constant ``A`` and ``B`` at the vertices of the sector's polygon."""
    return SwitchingPolytopicSystem(
        tuple(
            PolytopicRegion(A_matrix()[None], np.array([B_matrix(*v) for v in sector.polygon.vertices]))
            for sector in partition.sectors
        )
    )


def vertex_closed_loops(
    system: SwitchingPolytopicSystem, gains: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """``A_i`` and ``B_w K_i`` at every vertex pair of every region, as two stacks ``(S, n, n)``."""
    A, BK = [], []
    for region, K in zip(system.regions, gains, strict=False):
        for A_i, K_i in zip(region.A, K, strict=False):
            for B_w in region.B:
                A.append(A_i)
                BK.append(B_w @ K_i)
    return np.array(A), np.array(BK)


def main(*, sigma: float = 0.5, rate_hz: float = 50.0, verbose: bool = True) -> dict:
    region = LMIRegion.halfplane(sigma)
    try:
        synthesize(puck_system(CirclePartition.single()), region, objective="feasibility")
        single_feasible = True
    except InfeasibleDesignError:
        single_feasible = False

    quadrants = CirclePartition.sectors_of(4)
    system = puck_system(quadrants)
    symmetry = find_region_symmetry(system)
    start = time.perf_counter()
    reduced = synthesize(system, region)
    reduced_s = time.perf_counter() - start
    start = time.perf_counter()
    full = synthesize(system, region, use_symmetry=False)
    full_s = time.perf_counter() - start

    A, BK = vertex_closed_loops(system, reduced.gains)
    sampled = sampled_data_certificate(A, BK, reduced.X, rate_hz)

    sector0 = system.regions[0]
    A_d, B_d = zoh_vertices(np.broadcast_to(sector0.A[0], (sector0.B.shape[0], 4, 4)), sector0.B, 1.0 / rate_hz)
    radius, discrete = discrete_min_radius(A_d, B_d, lyapunov="common", gain_bound=reduced.gain_bound)
    discrete_cert = certify_discrete(A_d, B_d, discrete)
    discrete_gains = tuple(P.T @ discrete.K for P in symmetry.transforms)
    out = {
        "sigma": sigma,
        "rate_hz": rate_hz,
        "single_feasible": single_feasible,
        "symmetry": symmetry,
        "reduced": reduced,
        "full": full,
        "cost_reduced": float(np.trace(np.linalg.inv(reduced.X))),
        "cost_full": float(np.trace(np.linalg.inv(full.X))),
        "reduced_s": reduced_s,
        "full_s": full_s,
        "sampled": sampled,
        "system": system,
        "discrete": discrete,
        "discrete_radius": radius,
        "discrete_certificate": discrete_cert,
        "discrete_gains": discrete_gains,
    }
    if verbose:
        print(
            f"one polytope around the circle for {region.description}: "
            f"{'feasible' if single_feasible else 'infeasible (B = 0 inside it)'}"
        )
        print(
            f"quadrants: representatives {symmetry.representatives}, sources {symmetry.source}; "
            f"solved {reduced.solved_regions} region(s) in {reduced_s * 1e3:.0f} ms, all four in "
            f"{full_s * 1e3:.0f} ms; guaranteed cost trace(X^-1) {out['cost_reduced']:.6f} vs "
            f"{out['cost_full']:.6f}"
        )
        print(
            f"sampled at {rate_hz:g} Hz: ||Phi||_P <= {sampled.proven_contraction:.4f} over the whole polytope "
            f"(vertices exactly: {sampled.vertex_contraction:.4f}); proof holds from "
            f"{sampled.proven_min_rate_hz:.1f} Hz, the vertex discretisations contract from "
            f"{sampled.vertex_min_rate_hz:.1f} Hz; discrete decay rate {sampled.discrete_decay_rate:.3f} 1/s"
        )
        print(
            f"designed in discrete time at {rate_hz:g} Hz with ||K|| <= {reduced.gain_bound:.3f}: |z| < "
            f"{radius:.4f} (certified {discrete_cert.passed}), decay rate {-np.log(radius) * rate_hz:.3f} 1/s"
        )
    return out


if __name__ == "__main__":
    main()
