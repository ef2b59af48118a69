"""examples/lpv/*.py: each script's main() runs, and its numbers agree with the math.

The checks do not trust the package's own certificate: frozen poles are recomputed here from
the plant's equations and tested against the regions' plain formulas, simulations are compared
with the Lyapunov bound they must obey, and margins with their closed forms.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from omnilpv.lpv import LMIRegion

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "lpv"


def load(name: str):
    """Import ``examples/lpv/<name>.py`` as a module (registered, so its dataclasses resolve)."""
    spec = importlib.util.spec_from_file_location(f"lpv_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def run(name: str):
    """The example module and what its ``main()`` returns (quietly)."""
    module = load(name)
    return module, module.main(verbose=False)


def in_region(z: np.ndarray, *, sigma: float, radius: float | None = None, half_angle: float | None = None) -> bool:
    """``Re z < -sigma``, ``|z| < radius``, ``|Im z| < tan(half_angle) (-Re z)``: the regions' definitions."""
    ok = np.all(z.real < -sigma)
    if radius is not None:
        ok &= np.all(np.abs(z) < radius)
    if half_angle is not None:
        ok &= np.all(np.abs(z.imag) < math.tan(half_angle) * (-z.real))
    return bool(ok)


# -- 1. quasi-LPV pendulum -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def pendulum():
    return run("pendulum_lmi_region")


def test_pendulum_parameter_range_is_sinc_of_the_angle_range(pendulum):
    _, out = pendulum
    theta_max = out["theta_max"]  # 120 degrees: sin(2 pi / 3) / (2 pi / 3) = 3 sqrt(3) / (4 pi)
    assert out["rho_range"][0] == pytest.approx(3 * math.sqrt(3) / (4 * math.pi), rel=1e-12)
    assert out["rho_range"][1] == 1.0
    grid = np.linspace(1e-6, theta_max, 10_001)
    assert np.min(np.sin(grid) / grid) == pytest.approx(out["rho_range"][0], rel=1e-9)


def test_pendulum_frozen_poles_lie_in_disk_halfplane_and_sector(pendulum):
    """Poles of A(rho) + B K(rho), rebuilt here from the pendulum's equations, on a fine grid of rho."""
    module, out = pendulum
    p = module.Pendulum()
    lo, hi = out["rho_range"]
    K_lo, K_hi = out["gains"]  # vertex order: rho = lo, then hi
    for rho in np.linspace(lo, hi, 1001):
        t = (rho - lo) / (hi - lo)
        K = (1 - t) * K_lo + t * K_hi
        A = np.array([[0.0, 1.0], [p.g / p.l * rho, -p.c / (p.m * p.l**2)]])
        B = np.array([[0.0], [1.0 / (p.m * p.l**2)]])
        poles = np.linalg.eigvals(A + B @ K)
        assert in_region(poles, sigma=out["sigma"], radius=out["radius"], half_angle=out["half_angle"]), (rho, poles)
    # the open loop is unstable at every rho: the feedback is doing the work
    assert np.linalg.eigvals(np.array([[0.0, 1.0], [p.g / p.l * lo, -p.c / (p.m * p.l**2)]])).real.max() > 0


def test_pendulum_every_part_of_the_region_shapes_the_design(pendulum):
    """Designed for any two of the three regions, some frozen pole leaves the third: the
    intersection is doing the work (the poles checked from the eigenvalues, as above)."""
    module, out = pendulum
    p = module.Pendulum()
    box = module.sinc_range(out["theta_max"])
    system = module.pendulum_system(p, box)
    parts = {
        "halfplane": LMIRegion.halfplane(out["sigma"]),
        "disk": LMIRegion.disk(center=0.0, radius=out["radius"]),
        "sector": LMIRegion.sector(out["half_angle"]),
    }
    for dropped in parts:
        kept = [region for name, region in parts.items() if name != dropped]
        design = module.design_for(system, kept[0].intersect(kept[1]))
        poles = np.array(
            [
                np.linalg.eigvals(p.A(rho) + p.B @ module.scheduled_gain(design.gains[0], box, rho))
                for rho in np.linspace(box.lower[0], 1.0, 201)
            ]
        )
        assert not in_region(poles, sigma=out["sigma"], radius=out["radius"], half_angle=out["half_angle"]), dropped


def test_pendulum_nonlinear_run_obeys_the_lyapunov_decay_and_stays_in_range(pendulum):
    """V = x^T X^-1 x falls at least as e^(-2 sigma t) on the nonlinear pendulum, which never leaves
    |theta| <= theta_max (so rho stays in the box the vertices were built for)."""
    module, out = pendulum
    P = np.linalg.inv(out["X"])
    p = module.Pendulum()
    lo, hi = out["rho_range"]

    def rhs(_t, x):  # the pendulum again, written here: sin(theta) itself
        rho = math.sin(x[0]) / x[0] if x[0] else 1.0
        t = (rho - lo) / (hi - lo)
        u = float((((1 - t) * out["gains"][0] + t * out["gains"][1]) @ x)[0])
        return [x[1], p.g / p.l * math.sin(x[0]) - p.c / (p.m * p.l**2) * x[1] + u / (p.m * p.l**2)]

    run = solve_ivp(rhs, (0.0, out["t"][-1]), [out["theta0"], 0.0], t_eval=out["t"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(run.y, out["x"], atol=1e-6)
    V = np.einsum("it,ij,jt->t", run.y, P, run.y)
    assert out["theta0"] > math.radians(60)  # a large start, far from the linearisation
    assert np.all(np.abs(run.y[0]) <= out["theta_max"])
    assert np.all(V <= V[0] * np.exp(-2 * out["sigma"] * run.t) * (1 + 1e-6) + 1e-14)
    assert abs(run.y[0, -1]) < 1e-6


# -- 2. two tanks, switching -------------------------------------------------------------------


@pytest.fixture(scope="module")
def tanks():
    return run("two_tank_switching")


def single_region_bound(t, radius: float) -> float:
    """Frozen-pole bound of one region over the whole range (module docstring), from the physics:
    the bound grows with tau = -tr A, so the slowest vertex (smallest p and rho2) decides it."""
    q = math.sqrt(2 * t.g)
    ratio = t.S1(t.h_min) / t.S1(t.h_max)  # beta_lo / beta_hi
    rho_min = 1 / (2 * math.sqrt(t.h_max))
    tau = t.a1 * q * rho_min / t.S1(t.h_max) + t.a2 * q * rho_min / t.S2
    return 0.5 * ((2 * radius - tau) * ratio + tau)


def test_switching_reaches_a_rate_that_no_single_region_design_can(tanks):
    module, out = tanks
    bound = single_region_bound(module.TwoTanks(), out["radius"])
    assert bound == pytest.approx(out["sigma_bound_single"], rel=1e-9)
    assert out["sigma_single"] <= bound
    assert out["sigma_switch"] <= out["sigma_bound_switch"]
    assert out["sigma_switch"] >= out["sigma_single"] - 1e-4  # a single-region design is a switching one
    assert out["sigma_switch"] > bound  # beyond any single-region design of these LMIs (the trace bound)


def test_switching_design_frozen_poles_from_the_tank_equations(tanks):
    """Random levels and set points: poles of the exact error model's A + B K in Re z < -sigma, |z| < r."""
    module, out = tanks
    t = module.TwoTanks()
    q = math.sqrt(2 * t.g)
    _, boxes, _ = module.switching_system(t, out["edges"])
    rng = np.random.default_rng(12)
    for h1, h1s, h2, h2s in rng.uniform(t.h_min, t.h_max, (500, 4)):
        r = int(np.searchsorted(out["edges"], h1, side="right") - 1)
        r = min(r, len(out["edges"]) - 2)
        rho1, rho2, beta = 1 / (math.sqrt(h1) + math.sqrt(h1s)), 1 / (math.sqrt(h2) + math.sqrt(h2s)), 1 / t.S1(h1)
        A = np.array([[-t.a1 * q * beta * rho1, 0.0], [t.a1 * q * rho1 / t.S2, -t.a2 * q * rho2 / t.S2]])
        B = np.array([[t.k * beta], [0.0]])
        gamma = boxes[r].coordinates(np.array([beta * rho1, rho1, rho2]))
        K = np.einsum("i,imn->mn", gamma, out["design"].gains[r])
        assert in_region(np.linalg.eigvals(A + B @ K), sigma=out["sigma"], radius=out["radius"]), (h1, h1s, h2, h2s)


def test_tank_set_point_step_obeys_the_common_lyapunov_decay(tanks):
    _, out = tanks
    h, V, tt = out["h"], out["V"], out["t"]
    assert np.all((h >= 2.0) & (h <= 20.0))  # the range the error model was built for
    assert out["regions_visited"] == [0, 1, 2]  # the step crosses every switching region
    assert np.all(V <= V[0] * np.exp(-2 * out["sigma"] * tt) * (1 + 1e-6) + 1e-12)
    assert np.all((out["pump"] >= 0.0) & (out["pump"] <= 12.0))  # a real pump's range, never saturated
    assert np.linalg.norm(h[:, -1] - out["h_star"]) < 1e-2


# -- 3. quadratic stability margin against its closed form ---------------------------------------


@pytest.fixture(scope="module")
def margins():
    module, out = run("quadratic_stability_margin")
    return module, out["rows"]


def test_quadratic_margin_is_two_zeta_sqrt_one_minus_zeta_squared(margins):
    _, rows = margins
    for r in rows:
        zeta = r["zeta"]
        exact = 2 * zeta * math.sqrt(1 - zeta**2) if zeta < 1 / math.sqrt(2) else 1.0
        assert r["frequency_grid"] == pytest.approx(exact, abs=1e-6)
        assert r["quadratic_lmi"] <= exact  # a proof beyond k* would contradict the KYP lemma
        assert r["quadratic_lmi"] == pytest.approx(exact, abs=3e-4)  # bisection to 1e-4 plus the LMI margin
        assert r["max_scale_lmi"] == pytest.approx(exact, abs=3e-4)  # the same margin, problem built once
        # the bisection counts a scale only when certify_robust accepts its numbers, so the answer is a proof
        # and can never pass the exact margin (at zeta = 0.8 the solver's "optimal" at s = 1 is refused)
        assert r["max_scale_certified"] and r["max_scale_lmi"] <= exact


def test_quadratic_decay_rate_is_zeta_minus_k_over_twice_the_damped_frequency(margins):
    """At k = k*/2 the shifted poles -(zeta - sigma) -+ j sqrt(1 - zeta^2) must give 2 a b = k."""
    _, rows = margins
    for r in rows:
        zeta = r["zeta"]
        k = 0.5 * (2 * zeta * math.sqrt(1 - zeta**2) if zeta < 1 / math.sqrt(2) else 1.0)
        exact = zeta - k / (2 * math.sqrt(1 - zeta**2))
        if zeta < 1 / math.sqrt(2):
            assert exact == pytest.approx(zeta / 2, rel=1e-12)
        assert r["decay_closed_form"] == pytest.approx(exact, rel=1e-12)
        assert r["decay_grid"] == pytest.approx(exact, abs=1e-5)
        assert r["decay_lmi"] == pytest.approx(exact, abs=1e-4)
        # what the returned X certifies can never beat the exact rate
        assert exact - 1e-3 <= r["decay_certified"] <= exact + 1e-9


def test_parameter_dependent_margin_sits_between_the_quadratic_and_the_frozen_one(margins):
    _, rows = margins
    for r in rows:
        # the extended LMI contains the common-X condition (G = X_u = X, small eps); at theta = -1 the
        # vertex is singular, so no proof can reach k = 1
        assert r["quadratic_lmi"] - 1e-4 <= r["parameter_lmi"] < 1.0
    assert rows[0]["parameter_lmi"] > 3 * rows[0]["quadratic_lmi"]  # zeta = 0.1: time variation costs most


def test_margin_lmi_is_refused_beyond_the_closed_form(margins):
    module, _ = margins
    zeta = 0.25
    exact = 2 * zeta * math.sqrt(1 - zeta**2)
    assert module.quadratically_stable(zeta, 0.99 * exact)
    assert not module.quadratically_stable(zeta, 1.01 * exact)


# -- 4. spinning puck: sectors, symmetry, sampled data --------------------------------------------


@pytest.fixture(scope="module")
def puck():
    return run("spinning_puck_symmetry")


def test_one_polytope_is_infeasible_and_the_quadrants_are_one_region_relabelled(puck):
    _, out = puck
    assert not out["single_feasible"]  # B = 0 at the centre of the square, A has poles at 0
    assert out["symmetry"].source == (0, 0, 0, 0)
    for r, P in enumerate(out["symmetry"].transforms):
        np.testing.assert_allclose(P, np.linalg.matrix_power(np.array([[0.0, -1.0], [1.0, 0.0]]), r), atol=1e-12)
    assert out["reduced"].solved_regions == 1 and out["full"].solved_regions == 4
    assert out["cost_reduced"] == pytest.approx(out["cost_full"], rel=1e-5)  # same optimum


def test_puck_frozen_poles_at_every_heading_and_quarter_turn_invariance(puck):
    module, out = puck
    sigma = out["sigma"]
    A = module.A_matrix()
    gains = out["reduced"].gains
    for phi in np.random.default_rng(3).uniform(0.0, 2 * math.pi, 400):
        r = int(phi // (math.pi / 2)) % 4
        B = module.B_matrix(math.sin(phi), math.cos(phi))
        poles = np.sort_complex(np.linalg.eigvals(A + B @ gains[r][0]))
        assert in_region(poles, sigma=sigma)
        # a quarter turn later, in the next sector: the very same closed loop (B P with P^T K)
        phi2 = phi + math.pi / 2
        B2 = module.B_matrix(math.sin(phi2), math.cos(phi2))
        np.testing.assert_allclose(A + B2 @ gains[(r + 1) % 4][0], A + B @ gains[r][0], atol=1e-9)


def puck_zoh(module, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``e^(A h)`` and ``Lambda = int_0^h e^(A s) ds`` of ``p'' = -a p'`` in closed form (``a = d / m``),
    per axis ``[[1, (1 - e^(-a h)) / a], [0, e^(-a h)]]`` and ``[[h, (h - (1 - e^(-a h)) / a) / a],
    [0, (1 - e^(-a h)) / a]]``: no matrix exponential involved."""
    a = module.DRAG / module.MASS
    f = -math.expm1(-a * h) / a  # (1 - e^(-a h)) / a
    eye = np.eye(2)
    Ad = np.block([[eye, f * eye], [0 * eye, math.exp(-a * h) * eye]])
    Lam = np.block([[h * eye, (h - f) / a * eye], [0 * eye, f * eye]])
    return Ad, Lam


def test_puck_sampled_data_proof_against_the_exact_discretisation_at_random_headings(puck):
    """The proven rate is never below the vertex rate, and just above it the exact zero-order-hold
    loop (the plant's closed-form solution, not the package's exponential) contracts V at every
    heading of the circle; at the design rate no heading exceeds the proven contraction."""
    module, out = puck
    sampled, X = out["sampled"], out["reduced"].X
    assert sampled.proven and sampled.proven_contraction >= sampled.vertex_contraction
    assert sampled.proven_min_rate_hz >= sampled.vertex_min_rate_hz * 0.98  # bisection to 1 % in log h
    L = np.linalg.cholesky(X)
    L_inv = np.linalg.inv(L)
    phis = np.random.default_rng(4).uniform(0.0, 2 * math.pi, 300)
    gains = out["reduced"].gains
    BK = np.array(
        [module.B_matrix(math.sin(phi), math.cos(phi)) @ gains[int(phi // (math.pi / 2)) % 4][0] for phi in phis]
    )
    for rate, bound in ((1.05 * sampled.proven_min_rate_hz, 1.0), (out["rate_hz"], sampled.proven_contraction)):
        Ad, Lam = puck_zoh(module, 1.0 / rate)
        Phi = Ad + Lam @ BK
        worst = np.max(np.linalg.norm(L_inv @ Phi @ L, 2, axis=(1, 2)))
        assert worst < bound
    # the closed form is the exponential: check it once against SciPy at one heading
    Ad, Lam = puck_zoh(module, 0.02)
    F = np.zeros((8, 8))
    F[:4, :4], F[:4, 4:] = module.A_matrix(), np.eye(4)
    E = expm(F * 0.02)
    np.testing.assert_allclose(E[:4, :4], Ad, atol=1e-12)
    np.testing.assert_allclose(E[:4, 4:], Lam, atol=1e-12)


def test_puck_discrete_design_contracts_at_every_heading_in_every_sector(puck):
    """B_d = Lambda B(sin, cos) is affine in the heading pair, so the design on sector 0's discretised
    vertices, relabelled to the other sectors, gives Phi X Phi^T < rho^2 X at every heading."""
    module, out = puck
    rho, X = out["discrete_radius"], out["discrete"].X[0]
    assert out["discrete_certificate"].passed and 0 < rho < 1
    assert all(np.linalg.norm(K, 2) <= out["reduced"].gain_bound * (1 + 1e-6) for K in out["discrete_gains"])
    L = np.linalg.cholesky(X)
    L_inv = np.linalg.inv(L)
    Ad, Lam = puck_zoh(module, 1.0 / out["rate_hz"])
    for phi in np.random.default_rng(5).uniform(0.0, 2 * math.pi, 400):
        K = out["discrete_gains"][int(phi // (math.pi / 2)) % 4]
        Phi = Ad + Lam @ module.B_matrix(math.sin(phi), math.cos(phi)) @ K
        assert np.linalg.norm(L_inv @ Phi @ L, 2) < rho
        assert np.max(np.abs(np.linalg.eigvals(Phi))) < rho
