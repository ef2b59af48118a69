"""Two tanks in cascade, the upper one conical: a switching polytopic design over the level range.

A pump (voltage ``u``) fills tank 1, which drains through an orifice into tank 2, which drains out
(Torricelli). Tank 1 is a cone widening upwards, cross-section ``S1(h) = pi (R0 + h tan a)^2``;
tank 2 is a cylinder of section ``S2``:

    ``S1(h1) h1' = k u - a1 sqrt(2 g h1)``,   ``S2 h2' = a1 sqrt(2 g h1) - a2 sqrt(2 g h2)``.

**Exact LPV error model.** Around a set point ``(h1*, h2*, u*)`` (``a1^2 h1* = a2^2 h2*``,
``k u* = a2 sqrt(2 g h2*)``), ``sqrt(h) - sqrt(h*) = (h - h*) / (sqrt(h) + sqrt(h*))`` turns the
square roots into products, with no approximation: for ``e = h - h*``, ``v = u - u*``,

    ``e1' = -a1 sqrt(2g) p e1 + k beta v``,
    ``e2' = (a1 sqrt(2g) / S2) rho1 e1 - (a2 sqrt(2g) / S2) rho2 e2``,

    ``rho_i = 1 / (sqrt(h_i) + sqrt(h_i*))``,  ``beta = 1 / S1(h1)``,  ``p = beta rho1``.

``A`` is affine in ``(p, rho1, rho2)``: a box, whose vertices the gain is scheduled on. ``B``
holds ``beta``, which the synthesis cannot schedule the gain on (``B(delta)``, module
:mod:`omnilpv.lpv.synthesis`): one gain must serve every ``beta`` of its region. Over the whole
range ``beta`` spans ``S1(20) / S1(2) = 10.6`` to one, and a single gain cannot be both fast enough
in the wide top of the cone and not too fast in its narrow bottom.

**Switching regions of the level.** Splitting the range of ``h1`` into regions gives each its own
box and its own two ``B`` vertices (``beta`` at the region's ends), with one common ``X`` (so
``V = e^T X^-1 e`` falls at rate ``2 sigma`` across switches too, no dwell time needed). The pole
region is ``Re z < -sigma`` and ``|z| < r`` (no pole faster than ``r``).

**What the math says about the numbers.**

* *Switching can only help*: a single-box design, restricted to a region, is a switching design
  (its gain is multilinear, reproduced exactly by the region's coordinates, and every vertex LMI
  of the region is a convex combination of the single box's). So ``sigma_switch >= sigma_single``.
* *An upper bound from the frozen poles*: at one ``A`` vertex the gain ``K`` is fixed while ``beta``
  runs over ``[beta_lo, beta_hi]``; the trace of ``A_cl`` is ``-tau - c beta`` (``tau = -tr A_i``,
  ``c = -k K_1``), and two poles with ``Re z < -sigma`` and ``|z| < r`` need ``-2 r < tr < -2 sigma``
  at both ends of ``beta``, hence ``sigma < ((2 r - tau) beta_lo / beta_hi + tau) / 2`` at every vertex
  of every region: :func:`sigma_upper_bound`.

The script finds the largest ``sigma`` (bisection) for one region and for three, designs the
switching gains of least norm at 90 % of the switching optimum, certifies them on frozen levels and simulates
the nonlinear tanks (square roots, cone) through a set-point step from ``h2* = 6`` to ``12`` cm.

Run: ``.venv/bin/python examples/lpv/two_tank_switching.py``
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from omnilpv.errors import InfeasibleDesignError
from omnilpv.lpv import (
    Box,
    FrozenSamples,
    LMIRegion,
    PolytopicRegion,
    SwitchingPolytopicSystem,
    certify,
    synthesize,
)


@dataclass(frozen=True)
class TwoTanks:
    """Laboratory-sized numbers, in cm, s and V: orifices ``a1``, ``a2`` [cm^2], pump ``k`` [cm^3/(V s)]."""

    R0: float = 1.5  # radius of the cone at the bottom [cm]
    tan_a: float = 0.25  # widening of the cone: radius grows 0.25 cm per cm of level
    S2: float = 32.0  # section of tank 2 [cm^2]
    a1: float = 0.071
    a2: float = 0.057
    k: float = 3.33
    g: float = 981.0
    h_min: float = 2.0  # operating range of both levels and set points [cm]
    h_max: float = 20.0

    def S1(self, h: float) -> float:
        return math.pi * (self.R0 + h * self.tan_a) ** 2

    def equilibrium(self, h2_star: float) -> tuple[np.ndarray, float]:
        """Levels and pump voltage at rest with ``h2 = h2_star``."""
        h1_star = (self.a2 / self.a1) ** 2 * h2_star
        return np.array([h1_star, h2_star]), self.a2 * math.sqrt(2 * self.g * h2_star) / self.k

    def A(self, p: float, rho1: float, rho2: float) -> np.ndarray:
        q = math.sqrt(2 * self.g)
        return np.array([[-self.a1 * q * p, 0.0], [self.a1 * q / self.S2 * rho1, -self.a2 * q / self.S2 * rho2]])

    def B(self, beta: float) -> np.ndarray:
        return np.array([[self.k * beta], [0.0]])

    def rhs(self, h: np.ndarray, u: float) -> np.ndarray:
        """The nonlinear model (levels clipped at zero only to keep the square roots real)."""
        q = math.sqrt(2 * self.g)
        out1, out2 = self.a1 * q * math.sqrt(max(h[0], 0.0)), self.a2 * q * math.sqrt(max(h[1], 0.0))
        return np.array([(self.k * u - out1) / self.S1(h[0]), (out1 - out2) / self.S2])


def region_box(tanks: TwoTanks, h1_lo: float, h1_hi: float) -> tuple[Box, np.ndarray]:
    """Box of ``(p, rho1, rho2)`` and the two values of ``beta`` for ``h1`` in ``[h1_lo, h1_hi]``.

    The set points range over the whole operating range, so ``rho1`` and ``rho2`` take their
    extremes with ``h* = h_max`` and ``h_min``; ``p = beta rho1`` is the product of two positive
    intervals.
    """
    s_lo, s_hi = math.sqrt(tanks.h_min), math.sqrt(tanks.h_max)
    beta = np.array([1.0 / tanks.S1(h1_hi), 1.0 / tanks.S1(h1_lo)])
    rho1 = (1.0 / (math.sqrt(h1_hi) + s_hi), 1.0 / (math.sqrt(h1_lo) + s_lo))
    rho2 = (1.0 / (2 * s_hi), 1.0 / (2 * s_lo))
    return Box(np.array([beta[0] * rho1[0], rho1[0], rho2[0]]), np.array([beta[1] * rho1[1], rho1[1], rho2[1]])), beta


def switching_system(tanks: TwoTanks, edges: list[float]) -> tuple[SwitchingPolytopicSystem, list[Box], list]:
    """One region per interval of ``h1`` between consecutive ``edges``."""
    boxes, betas, regions = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=False):
        box, beta = region_box(tanks, lo, hi)
        boxes.append(box)
        betas.append(beta)
        regions.append(
            PolytopicRegion(np.array([tanks.A(*v) for v in box.vertices()]), np.array([tanks.B(b) for b in beta]))
        )
    return SwitchingPolytopicSystem(tuple(regions)), boxes, betas


def pole_region(sigma: float, radius: float) -> LMIRegion:
    return LMIRegion.halfplane(sigma).intersect(LMIRegion.disk(center=0.0, radius=radius))


def max_sigma(system: SwitchingPolytopicSystem, radius: float, *, tol: float = 1e-4) -> float:
    """Largest ``sigma`` with the LMIs for ``Re z < -sigma``, ``|z| < radius`` feasible (bisection)."""
    lo, hi = 0.0, radius
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        try:
            synthesize(system, pole_region(mid, radius), objective="feasibility")
            lo = mid
        except InfeasibleDesignError:
            hi = mid
    return lo


def sigma_upper_bound(system: SwitchingPolytopicSystem, betas: list[np.ndarray], radius: float) -> float:
    """The frozen-pole bound of the module docstring: the smallest over every region and ``A`` vertex."""
    bound = math.inf
    for region, beta in zip(system.regions, betas, strict=False):
        ratio = beta[0] / beta[1]
        for A_i in region.A:
            tau = -float(np.trace(A_i))
            bound = min(bound, 0.5 * ((2 * radius - tau) * ratio + tau))
    return bound


def region_of(edges: list[float], h1: float) -> int:
    return int(np.clip(np.searchsorted(edges, h1, side="right") - 1, 0, len(edges) - 2))


def main(
    *,
    edges: tuple[float, ...] = (2.0, 5.0, 10.0, 20.0),
    radius: float = 0.1,
    step: tuple[float, float] = (6.0, 12.0),
    t_end: float = 300.0,
    verbose: bool = True,
) -> dict:
    tanks = TwoTanks()
    edges = list(edges)
    single, _, single_betas = switching_system(tanks, [tanks.h_min, tanks.h_max])
    system, boxes, betas = switching_system(tanks, edges)
    sigma_single = max_sigma(single, radius)
    sigma_switch = max_sigma(system, radius)
    sigma = 0.9 * sigma_switch
    region = pole_region(sigma, radius)
    # the smallest gains that meet the region: the pump's voltage is what limits a real rig
    design = synthesize(system, region, objective="min_gain")

    # frozen levels on a grid of every region (set points too), the plant's own A and B there
    h_grid = np.linspace(tanks.h_min, tanks.h_max, 13)
    rows = []
    for h1 in h_grid:
        r = region_of(edges, h1)
        beta = 1.0 / tanks.S1(h1)
        for h1s in h_grid:
            for h2, h2s in ((a, b) for a in h_grid[::3] for b in h_grid[::3]):
                rho1, rho2 = 1 / (math.sqrt(h1) + math.sqrt(h1s)), 1 / (math.sqrt(h2) + math.sqrt(h2s))
                rows.append(
                    (
                        r,
                        boxes[r].coordinates(np.array([beta * rho1, rho1, rho2])),
                        tanks.A(beta * rho1, rho1, rho2),
                        tanks.B(beta),
                    )
                )
    samples = FrozenSamples(
        region=np.array([r[0] for r in rows]),
        gamma=np.array([r[1] for r in rows]),
        A=np.array([r[2] for r in rows]),
        B=np.array([r[3] for r in rows]),
    )
    cert = certify(system, region, design.X, design.gains, samples=samples)
    K_sched = np.einsum("si,simn->smn", samples.gamma, np.array([design.gains[r] for r in samples.region]))
    frozen_poles = np.linalg.eigvals(samples.A + samples.B @ K_sched)

    start, _ = tanks.equilibrium(step[0])
    h_star, u_star = tanks.equilibrium(step[1])

    def control(h: np.ndarray) -> float:
        r = region_of(edges, h[0])
        rho1 = 1 / (math.sqrt(max(h[0], 0.0)) + math.sqrt(h_star[0]))
        rho2 = 1 / (math.sqrt(max(h[1], 0.0)) + math.sqrt(h_star[1]))
        gamma = boxes[r].coordinates(np.array([rho1 / tanks.S1(h[0]), rho1, rho2]))
        return u_star + float((np.einsum("i,imn->mn", gamma, design.gains[r]) @ (h - h_star))[0])

    t = np.linspace(0.0, t_end, 601)
    run = solve_ivp(
        lambda _t, h: tanks.rhs(h, control(h)), (0.0, t_end), start, t_eval=t, rtol=1e-9, atol=1e-11, max_step=0.5
    )
    e = run.y - h_star[:, None]
    P = np.linalg.inv(design.X)
    V = np.einsum("it,ij,jt->t", e, P, e)
    pump = np.array([control(h) for h in run.y.T])
    out = {
        "edges": edges,
        "radius": radius,
        "sigma_single": sigma_single,
        "sigma_switch": sigma_switch,
        "sigma_bound_single": sigma_upper_bound(single, single_betas, radius),
        "sigma_bound_switch": sigma_upper_bound(system, betas, radius),
        "sigma": sigma,
        "design": design,
        "certificate": cert,
        "frozen_poles": frozen_poles,
        "t": run.t,
        "h": run.y,
        "h_star": h_star,
        "V": V,
        "pump": pump,
        "regions_visited": sorted({region_of(edges, h1) for h1 in run.y[0]}),
    }
    if verbose:
        print(
            f"|z| < {radius}: largest sigma with one region {sigma_single:.4f} 1/s (frozen-pole bound "
            f"{out['sigma_bound_single']:.4f}); with {len(edges) - 1} regions of h1 {sigma_switch:.4f} 1/s "
            f"(bound {out['sigma_bound_switch']:.4f})"
        )
        print(
            f"switching design for {region.description}: certificate passed {cert.passed}, "
            f"{cert.n_samples} frozen plants, sampled pole margin {cert.max_sampled_pole_margin:.3g}"
        )
        print(
            f"step h2* {step[0]:g} -> {step[1]:g} cm: levels in [{run.y.min():.2f}, {run.y.max():.2f}] cm, "
            f"regions visited {out['regions_visited']}, pump {pump.min():.2f}..{pump.max():.2f} V, "
            f"|e(T)| = {np.linalg.norm(e[:, -1]):.1e} cm, V(T)/V(0) = {V[-1] / V[0]:.1e} "
            f"<= e^(-2 sigma T) = {math.exp(-2 * sigma * t_end):.1e}"
        )
    return out


if __name__ == "__main__":
    main()
