"""Quasi-LPV pendulum: polytopic embedding, LMI-region state feedback, certificate and simulation.

A pendulum held upright by a torque ``u`` (angle ``theta`` from the upward vertical,
rate ``omega``),

    ``theta'' = (g / l) sin(theta) - (c / (m l^2)) omega + u / (m l^2)``,

is *exactly* linear in the state once ``rho = sin(theta) / theta`` (``rho = 1`` at 0) is
taken as a parameter (a quasi-LPV embedding):

    ``x' = A(rho) x + B u``,  ``A(rho) = [[0, 1], [(g / l) rho, -c / (m l^2)]]``,  ``B = [0, 1 / (m l^2)]^T``.

On ``|theta| <= theta_max`` the parameter stays in ``[sin(theta_max) / theta_max, 1]`` (sin t / t
falls on ``[0, pi]``), a :class:`~omnilpv.lpv.Box` with two vertices; ``A`` is affine in ``rho``,
so the vertex systems cover every angle of the range exactly.

The gain ``K(rho) = gamma_1 K_1 + gamma_2 K_2`` (``gamma`` the box coordinates of ``rho``) is
designed so that every frozen closed loop ``A(rho) + B K(rho)`` has its poles in the
intersection of three LMI regions (Chilali and Gahinet, IEEE TAC 41(3), 1996):

* the half-plane ``Re z < -sigma``  (decay rate; here ``sigma = 6.5`` 1/s),
* the disk ``|z| < r``               (no pole faster than ``r = 9`` rad/s: bounded gains, sampled-data friendly),
* the sector ``|arg(-z)| < phi``      (damping ratio at least ``cos(phi)``; ``phi = 30`` degrees, ``0.866``).

All three shape the design: drop any one and the guaranteed-cost gains put a frozen pole outside
the full region (the test checks this).

One common ``X`` serves every vertex. The half-plane block of (45) then says
``He(A_cl(rho) X) + 2 sigma X < 0`` for *every* ``rho`` of the box, so ``V = x^T X^-1 x``
falls at least as ``e^(-2 sigma t)`` along any trajectory whose ``rho(t)`` stays in the box, even a
fast-varying one; the level set ``V <= theta_max^2 / X_11`` lies inside ``|theta| <= theta_max``, so a
trajectory started there never leaves the range where the embedding holds: the nonlinear
pendulum is stabilised with that rate, not only its linearisation.

The script designs the gain, certifies it (:func:`~omnilpv.lpv.certify` on 201 frozen
parameters), lists the frozen poles at the two vertices, and simulates the nonlinear pendulum
(``sin(theta)`` itself, SciPy's ``solve_ivp``) from the edge of that level set.

Run: ``.venv/bin/python examples/lpv/pendulum_lmi_region.py``
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from omnilpv.lpv import (
    Box,
    FrozenSamples,
    LMIRegion,
    PolytopicRegion,
    StateFeedback,
    SwitchingPolytopicSystem,
    certify,
    synthesize,
)


@dataclass(frozen=True)
class Pendulum:
    """A point mass ``m`` [kg] on a massless rod ``l`` [m], viscous friction ``c`` [N m s] at the pivot."""

    m: float = 0.2
    l: float = 0.5
    c: float = 0.01
    g: float = 9.81

    @property
    def inertia(self) -> float:
        return self.m * self.l**2

    def A(self, rho: float) -> np.ndarray:
        """``A(rho)``, affine in ``rho = sin(theta) / theta``."""
        return np.array([[0.0, 1.0], [self.g / self.l * rho, -self.c / self.inertia]])

    @property
    def B(self) -> np.ndarray:
        return np.array([[0.0], [1.0 / self.inertia]])

    def rhs(self, x: np.ndarray, u: float) -> np.ndarray:
        """The nonlinear model itself (``sin(theta)``, not the embedding)."""
        theta, omega = x
        return np.array([omega, self.g / self.l * math.sin(theta) - self.c / self.inertia * omega + u / self.inertia])


def sinc_range(theta_max: float) -> Box:
    """The box of ``rho = sin(theta) / theta`` over ``|theta| <= theta_max`` (``0 < theta_max < pi``)."""
    return Box(np.array([math.sin(theta_max) / theta_max]), np.array([1.0]))


def pole_region(*, sigma: float, radius: float, half_angle: float) -> LMIRegion:
    """``Re z < -sigma``, ``|z| < radius`` and ``|arg(-z)| < half_angle``, as one LMI region."""
    return (
        LMIRegion.halfplane(sigma)
        .intersect(LMIRegion.disk(center=0.0, radius=radius))
        .intersect(LMIRegion.sector(half_angle))
    )


def pendulum_system(plant: Pendulum, box: Box) -> SwitchingPolytopicSystem:
    """One region, the two vertices ``A(rho_min)``, ``A(1)``, the one ``B``."""
    return SwitchingPolytopicSystem(
        (PolytopicRegion(np.array([plant.A(rho) for rho in box.vertices()[:, 0]]), plant.B[None]),)
    )


def design_for(system: SwitchingPolytopicSystem, region: LMIRegion) -> StateFeedback:
    """Guaranteed cost with Bryson's rule: 0.1 rad of angle, 1 rad/s of rate and 1 N m of torque weigh alike."""
    return synthesize(system, region, state_weight=np.diag([100.0, 1.0]), input_weight=np.eye(1))


def scheduled_gain(gains: np.ndarray, box: Box, rho: float) -> np.ndarray:
    """``K(rho) = sum_i gamma_i(rho) K_i``."""
    return np.einsum("i,imn->mn", box.coordinates(np.array([rho])), gains)


def main(
    *,
    theta_max: float = 2.0 * math.pi / 3.0,
    sigma: float = 6.5,
    radius: float = 9.0,
    half_angle: float = math.pi / 6.0,
    t_end: float = 3.0,
    verbose: bool = True,
) -> dict:
    plant = Pendulum()
    box = sinc_range(theta_max)
    system = pendulum_system(plant, box)
    region = pole_region(sigma=sigma, radius=radius, half_angle=half_angle)
    design = design_for(system, region)
    gains = design.gains[0]

    rhos = np.linspace(box.lower[0], box.upper[0], 201)
    samples = FrozenSamples(
        region=np.zeros(rhos.size, dtype=np.int64),
        gamma=box.coordinates(rhos[:, None]),
        A=np.array([plant.A(r) for r in rhos]),
        B=np.broadcast_to(plant.B, (rhos.size, 2, 1)),
    )
    cert = certify(system, region, design.X, design.gains, samples=samples)
    frozen_poles = np.array([np.linalg.eigvals(plant.A(r) + plant.B @ scheduled_gain(gains, box, r)) for r in rhos])

    # The largest start (theta0, 0) inside the level set V <= theta_max^2 / X_11 (module docstring).
    P = np.linalg.inv(design.X)
    level = theta_max**2 / design.X[0, 0]
    theta0 = 0.999 * math.sqrt(level / P[0, 0])

    def closed_loop(_t: float, x: np.ndarray) -> np.ndarray:
        rho = math.sin(x[0]) / x[0] if x[0] != 0.0 else 1.0
        return plant.rhs(x, float((scheduled_gain(gains, box, rho) @ x)[0]))

    t = np.linspace(0.0, t_end, 401)
    run = solve_ivp(closed_loop, (0.0, t_end), [theta0, 0.0], t_eval=t, rtol=1e-10, atol=1e-12)
    V = np.einsum("it,ij,jt->t", run.y, P, run.y)
    torque = np.array(
        [
            float((scheduled_gain(gains, box, math.sin(a) / a if a else 1.0) @ x)[0])
            for a, x in zip(run.y[0], run.y.T, strict=False)
        ]
    )
    out = {
        "theta_max": theta_max,
        "sigma": sigma,
        "radius": radius,
        "half_angle": half_angle,
        "gains": gains,
        "X": design.X,
        "rho_range": (float(box.lower[0]), float(box.upper[0])),
        "rhos": rhos,
        "frozen_poles": frozen_poles,
        "certificate": cert,
        "theta0": theta0,
        "t": run.t,
        "x": run.y,
        "V": V,
        "torque": torque,
    }
    if verbose:
        print(f"rho = sin(theta)/theta in [{box.lower[0]:.4f}, 1] for |theta| <= {math.degrees(theta_max):.0f} deg")
        print(f"region: {region.description}")
        for rho, K in zip(box.vertices()[:, 0], gains, strict=False):
            poles = np.linalg.eigvals(plant.A(rho) + plant.B @ K)
            print(f"  vertex rho = {rho:.4f}: K = {np.round(K.ravel(), 3)}, poles {np.round(poles, 3)}")
        print(
            f"certificate passed: {cert.passed} (max eig (45) = {cert.max_eig_region_lmi:.3g}, "
            f"sampled pole margin {cert.max_sampled_pole_margin:.3g} on {cert.n_samples} frozen rho)"
        )
        print(
            f"nonlinear run from theta0 = {math.degrees(theta0):.1f} deg: |theta| <= "
            f"{math.degrees(np.max(np.abs(run.y[0]))):.1f} deg, theta({t_end:g} s) = {run.y[0, -1]:.2e} rad, "
            f"V(T)/V(0) = {V[-1] / V[0]:.2e} <= e^(-2 sigma T) = {math.exp(-2 * sigma * t_end):.2e}, "
            f"peak torque {np.max(np.abs(torque)):.2f} N m"
        )
    return out


if __name__ == "__main__":
    main()
