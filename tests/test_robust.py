"""Robust synthesis over parameter uncertainty: the generic layer on toy plants, the robot's design and promise.

Oracles: eigenvalues and Lyapunov inequalities computed directly; the nonlinear robot and
reference models (1)-(12) for the mismatch; a switching signal that makes a pair of stable
matrices diverge (so no common quadratic Lyapunov function exists); closed-loop simulations
of sampled robots from the boundary of the certified set.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.linalg import expm

import omnilpv
from omnilpv import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError
from omnilpv.control.robust_design import certify_uncertainty, mismatch_directions
from omnilpv.lpv.lmiregion import LMIRegion
from omnilpv.lpv.robust import (
    UncertainRegion,
    UncertainSwitchingSystem,
    certify_robust,
    robust_max_sigma,
    synthesize_invariant_set,
    synthesize_robust,
    vertex_closed_loops,
)
from omnilpv.robot.errormodel import (
    UNCERTAIN_COEFFICIENTS,
    ParameterUncertainty,
    coefficient_vector,
    coefficients_from_vector,
    true_error_matrices,
    uncertainty_vertices,
)
from omnilpv.robot.model import robot_derivative
from omnilpv.robot.reference import feedforward, reference_derivative

# -- the generic layer, on toy plants ---------------------------------------------------------------


def _mass_spring(b_range=(0.5, 1.5), c_range=(0.2, 0.6)):
    """x'' = -k x - c x' + b u with unknown constant c and b: dA over c, T over b (one region, one A vertex)."""
    A = np.array([[[0.0, 1.0], [-1.0, -np.mean(c_range)]]])
    B = np.array([[[0.0], [1.0]]])
    dA, T = [], []
    for c in c_range:
        for b in b_range:
            dA.append(np.array([[0.0, 0.0], [0.0, np.mean(c_range) - c]]))
            T.append(np.diag([1.0, b]))
    return UncertainSwitchingSystem((UncertainRegion(A, B, np.array(dA), np.array(T)),))


def test_vertex_closed_loops_are_the_plants_at_the_corners():
    system = _mass_spring()
    K = np.array([[[-2.0, -1.5]]])
    closed = vertex_closed_loops(system.regions[0], K)
    assert closed.shape == (1, 1, 4, 2, 2)
    for u, (c, b) in enumerate([(0.2, 0.5), (0.2, 1.5), (0.6, 0.5), (0.6, 1.5)]):
        direct = np.array([[0.0, 1.0], [-1.0 + b * -2.0, -c + b * -1.5]])
        np.testing.assert_allclose(closed[0, 0, u], direct, atol=1e-14)


def test_robust_design_places_every_plant_of_the_box_in_the_region(rng):
    system = _mass_spring()
    sigma = 0.5
    sol = synthesize_robust(system, LMIRegion.halfplane(sigma), objective="min_gain")
    cert = certify_robust(system, LMIRegion.halfplane(sigma), sol.X, sol.gains)
    assert cert.passed and cert.decay_rate >= sigma * (1 - 1e-6)
    K = sol.gains[0][0]
    for c, b in zip(rng.uniform(0.2, 0.6, 500), rng.uniform(0.5, 1.5, 500), strict=False):
        A_cl = np.array([[0.0, 1.0], [-1.0 + b * K[0, 0], -c + b * K[0, 1]]])
        assert np.max(np.linalg.eigvals(A_cl).real) < -sigma
        M = A_cl @ sol.X
        assert np.max(np.linalg.eigvalsh(M + M.T + 2 * sigma * sol.X)) < 0  # the common Lyapunov decrease


def test_a_nominal_design_can_fail_where_the_robust_one_holds():
    """A gain tuned for b = 1 with c = 0.4 at the edge of its region leaves it for b = 0.5 (smaller input gain)."""
    nominal = UncertainSwitchingSystem(
        (
            UncertainRegion(
                np.array([[[0.0, 1.0], [-1.0, -0.4]]]), np.array([[[0.0], [1.0]]]), np.zeros((1, 2, 2)), np.eye(2)[None]
            ),
        )
    )
    sigma, _ = 2.0, None
    nominal_sol = synthesize_robust(nominal, LMIRegion.halfplane(sigma), objective="min_gain")
    K = nominal_sol.gains[0][0]
    weak = np.array([[0.0, 1.0], [-1.0 + 0.5 * K[0, 0], -0.2 + 0.5 * K[0, 1]]])
    assert np.max(np.linalg.eigvals(weak).real) > -sigma  # min-gain sits at the region's edge for b = 1
    robust = _mass_spring()
    sol = synthesize_robust(robust, LMIRegion.halfplane(sigma), objective="min_gain")
    K = sol.gains[0][0]
    weak = np.array([[0.0, 1.0], [-1.0 + 0.5 * K[0, 0], -0.2 + 0.5 * K[0, 1]]])
    assert np.max(np.linalg.eigvals(weak).real) < -sigma


def test_robust_max_sigma_bisects_to_the_analytic_limit_of_a_scalar_plant():
    """x' = a x + b u, b in [0.5, 1], |K| <= g: the best sigma is -(a + 0.5 g)... at b = 0.5, so with a = 1, g = 4:
    sigma_max = 0.5 * 4 - 1 = 1 (the slowest plant with the largest allowed gain)."""
    region = UncertainRegion(
        np.array([[[1.0]]]), np.array([[[1.0]]]), np.zeros((2, 1, 1)), np.array([[[0.5]], [[1.0]]])
    )
    best, sol = robust_max_sigma(UncertainSwitchingSystem((region,)), upper=5.0, tol=1e-4, gain_bound=4.0)
    assert best == pytest.approx(1.0, abs=2e-3)
    assert abs(sol.gains[0][0, 0, 0]) <= 4.0 + 1e-6


def _switching_pair():
    """Two stable spirals with crossed ellipses: every convex combination is Hurwitz (a constant
    parameter), but a switching between them diverges, so no common quadratic Lyapunov function exists."""
    A0 = np.array([[-0.1, 1.0], [-2.0, -0.1]])
    A1 = np.array([[-0.1, 2.0], [-1.0, -0.1]])
    mid = 0.5 * (A0 + A1)
    region = UncertainRegion(mid[None], np.zeros((1, 2, 1)), np.array([A0 - mid, A1 - mid]), np.array([np.eye(2)] * 2))
    return A0, A1, UncertainSwitchingSystem((region,))


def test_no_common_quadratic_lyapunov_function_exists_for_the_pair():
    A0, A1, _ = _switching_pair()
    for mu in np.linspace(0.0, 1.0, 101):
        assert np.max(np.linalg.eigvals((1 - mu) * A0 + mu * A1).real) < 0
    x = np.array([1.0, 0.0])
    step0, step1 = expm(A0 * 0.01), expm(A1 * 0.01)
    for _ in range(3000):  # follow whichever matrix makes |x| grow faster: the norm grows without bound
        x = step0 @ x if x @ A0 @ x > x @ A1 @ x else step1 @ x
    assert np.linalg.norm(x) > 10.0


def test_parameter_dependent_lyapunov_certifies_what_the_common_one_cannot():
    A0, A1, system = _switching_pair()
    with pytest.raises(InfeasibleDesignError):
        synthesize_robust(system, LMIRegion.halfplane(0.0), objective="feasibility")
    sol = synthesize_robust(system, LMIRegion.halfplane(0.0), lyapunov="parameter")
    cert = certify_robust(system, LMIRegion.halfplane(0.0), sol.X, sol.gains, G=sol.G, eps=sol.eps)
    assert cert.passed and sol.X.shape == (2, 2, 2)
    for mu in np.linspace(0.0, 1.0, 51):  # each constant plant has its own Lyapunov matrix X(mu)
        A, X = (1 - mu) * A0 + mu * A1, (1 - mu) * sol.X[0] + mu * sol.X[1]
        assert np.max(np.linalg.eigvalsh(A @ X + X @ A.T)) < 0 and np.min(np.linalg.eigvalsh(X)) > 0
    tampered = sol.X.copy()
    tampered[1] = tampered[0]
    with pytest.raises(CertificateError):
        certify_robust(system, LMIRegion.halfplane(0.0), tampered, sol.gains, G=sol.G, eps=sol.eps)


def _two_region_pair():
    """The crossed spirals of :func:`_switching_pair` as two switching regions (no input)."""
    A0, A1, _ = _switching_pair()
    regions = tuple(
        UncertainRegion(A[None], np.zeros((1, 2, 1)), np.zeros((1, 2, 2)), np.eye(2)[None]) for A in (A0, A1)
    )
    return A0, A1, UncertainSwitchingSystem(regions)


def test_switched_lyapunov_matrices_certify_a_dwell_time_switching_the_common_one_cannot():
    """No common quadratic function exists (the switching diverges, test above), but per-region X_r with
    X_r <= mu X_s prove every switching that dwells tau > ln(mu) / (2 sigma): checked along an adversarial
    switching (it jumps to the faster-growing matrix as soon as the dwell time allows) against
    V(t) <= mu^N(t) e^(-2 sigma t) V(0)."""
    A0, A1, system = _two_region_pair()
    sigma = 0.05
    region = LMIRegion.halfplane(sigma)
    with pytest.raises(InfeasibleDesignError):
        synthesize_robust(system, LMIRegion.halfplane(0.0), objective="feasibility")
    sol = synthesize_robust(system, region, lyapunov="switched", mu=np.linspace(1.1, 4.0, 30))
    cert = certify_robust(system, region, sol.X, sol.gains, lyapunov="switched", mu=sol.mu)
    assert cert.passed and sol.X.shape == (2, 2, 2) and cert.jump_bound <= sol.mu * (1 + 1e-9)
    assert cert.dwell_time_s == pytest.approx(np.log(cert.jump_bound) / (2 * cert.decay_rate))
    tau, dt = 1.1 * cert.dwell_time_s, 1e-2
    mats, P = (A0, A1), [np.linalg.inv(X) for X in sol.X]
    steps = [expm(A * dt) for A in mats]
    x, r, since, jumps = np.array([1.0, 0.0]), 0, 0.0, 0
    V0 = x @ P[0] @ x
    for k in range(int(60 * tau / dt)):
        other = 1 - r
        if since >= tau and x @ mats[other] @ x > x @ mats[r] @ x:
            r, since, jumps = other, 0.0, jumps + 1
        x, since = steps[r] @ x, since + dt
        t = (k + 1) * dt
        assert x @ P[r] @ x <= cert.jump_bound**jumps * np.exp(-2 * cert.decay_rate * t) * V0 * (1 + 1e-9)
    assert jumps >= 20 and np.linalg.norm(x) < 0.5
    swapped = sol.X[::-1].copy()  # each region with the other's matrix: its LMI fails
    with pytest.raises(CertificateError):
        certify_robust(system, region, swapped, sol.gains, lyapunov="switched", mu=sol.mu)
    assert not certify_robust(
        system, region, sol.X, sol.gains, lyapunov="switched", mu=1.0001, raise_on_failure=False
    ).passed  # the matrices need a larger jump bound


def test_switched_matrices_on_relabelled_regions_are_one_common_matrix():
    """Region 1 is region 0 with its input reversed (B -> -B): averaging over the relabelling makes any switched
    solution a common one, so the switched condition reaches exactly the common sigma, with X_0 = X_1."""
    A = np.array([[[0.0, 1.0], [-1.0, -0.4]]])
    B = np.array([[[0.0], [1.0]]])
    regions = tuple(UncertainRegion(A, s * B, np.zeros((1, 2, 2)), np.eye(2)[None]) for s in (1.0, -1.0))
    system = UncertainSwitchingSystem(regions)
    common, _ = robust_max_sigma(system, upper=10.0, tol=1e-3, gain_bound=3.0)
    switched, sol = robust_max_sigma(system, lyapunov="switched", mu=2.0, upper=10.0, tol=1e-3, gain_bound=3.0)
    assert switched == pytest.approx(common, abs=2e-3)
    np.testing.assert_array_equal(sol.X[0], sol.X[1])
    np.testing.assert_allclose(sol.gains[1], -sol.gains[0])


def test_dilated_condition_reaches_the_analytic_limit_and_its_x_is_a_common_lyapunov_matrix():
    """x' = x + b u, b in [0.5, 1], |K| <= 4: sigma_max = 0.5 * 4 - 1 = 1 for the dilated form too; on the
    mass-spring its gain bound reaches at least the common sigma, and its X is a common quadratic Lyapunov
    matrix of the closed loop (the projection of the extended LMI), checked by the common certificate."""
    scalar = UncertainSwitchingSystem(
        (UncertainRegion(np.array([[[1.0]]]), np.array([[[1.0]]]), np.zeros((2, 1, 1)), np.array([[[0.5]], [[1.0]]])),)
    )
    best, sol = robust_max_sigma(scalar, lyapunov="dilated", upper=5.0, tol=1e-4, gain_bound=4.0)
    assert best == pytest.approx(1.0, abs=2e-3) and abs(sol.gains[0][0, 0, 0]) <= 4.0 + 1e-6
    system = _mass_spring(b_range=(0.3, 1.5), c_range=(0.0, 1.0))
    common, _ = robust_max_sigma(system, upper=10.0, tol=0.01, gain_bound=3.0)
    dilated, sol = robust_max_sigma(system, lyapunov="dilated", upper=10.0, tol=0.01, gain_bound=3.0)
    assert dilated >= common - 0.01 and sol.X.shape == (2, 2)
    region = LMIRegion.halfplane(dilated)
    assert certify_robust(system, region, sol.X, sol.gains, G=sol.G, eps=sol.eps).lyapunov == "dilated"
    assert certify_robust(system, region, sol.X, sol.gains).decay_rate >= dilated * (1 - 1e-6)
    assert np.max(np.linalg.norm(sol.gains[0], ord=2, axis=(1, 2))) <= 3.0 + 1e-6


def test_robust_max_scale_bisects_to_the_analytic_box_on_a_problem_built_once():
    """x' = x + b u, b = 1 +- 0.8 s, |K| <= 4, sigma = 1: feasible while b_min g - a >= sigma, i.e.
    1 - 0.8 s >= 0.5, s <= 0.625."""
    from omnilpv.lpv.robust import robust_max_scale, scale_uncertainty

    region = UncertainRegion(
        np.array([[[1.0]]]), np.array([[[1.0]]]), np.zeros((2, 1, 1)), np.array([[[0.2]], [[1.8]]])
    )
    system = UncertainSwitchingSystem((region,))
    np.testing.assert_allclose(scale_uncertainty(system, 0.5).regions[0].T[:, 0, 0], [0.6, 1.4])
    s, sol = robust_max_scale(system, LMIRegion.halfplane(1.0), tol=1e-3, gain_bound=4.0)
    assert s == pytest.approx(0.625, abs=2e-3)
    assert certify_robust(scale_uncertainty(system, s), LMIRegion.halfplane(1.0), sol.X, sol.gains).passed


def test_invariant_set_scale_family_matches_a_rebuild_at_its_answer():
    """The bisection on a problem built once (the bound s^2 Q folded into nu) agrees with rebuilding the
    invariant-set LMIs at the scale it returns, and a slightly larger box misses the level."""
    from omnilpv.lpv.robust import invariant_set_max_scale, scale_uncertainty

    system = _mass_spring(b_range=(0.2, 1.8), c_range=(0.0, 0.8))
    Q = np.diag([0.0, 0.5**2])
    s, gamma = invariant_set_max_scale(
        system, alpha=1.0, headroom=np.array([3.0]), disturbance_bound=Q, level_limit=0.5, tol=1e-3
    )
    assert 0 < s < 1 and gamma < 0.5
    _, rebuilt = synthesize_invariant_set(
        scale_uncertainty(system, s), alpha=1.0, headroom=np.array([3.0]), disturbance_bound=s**2 * Q
    )
    assert rebuilt == pytest.approx(gamma, rel=1e-3)
    try:
        _, above = synthesize_invariant_set(
            scale_uncertainty(system, s + 0.01),
            alpha=1.0,
            headroom=np.array([3.0]),
            disturbance_bound=(s + 0.01) ** 2 * Q,
        )
    except InfeasibleDesignError:
        above = np.inf
    assert above >= 0.5 * (1 - 1e-3)


def test_discrete_dilated_lmi_reaches_the_exact_robust_radius_of_a_scalar_plant():
    """x+ = 2 x + b u with b in {1, 2} and one gain k: max(|2 + k|, |2 + 2 k|) is smallest at k = -4/3,
    radius 2/3 (de Oliveira-Bernussou-Geromel is exact for a scalar plant with X per vertex)."""
    from omnilpv.lpv.discrete import certify_discrete, discrete_min_radius

    A, B = np.array([[[2.0]], [[2.0]]]), np.array([[[1.0]], [[2.0]]])
    radius, fb = discrete_min_radius(A, B, tol=1e-5)
    assert radius == pytest.approx(2.0 / 3.0, abs=1e-4) and fb.K[0, 0] == pytest.approx(-4.0 / 3.0, abs=1e-3)
    assert certify_discrete(A, B, fb).passed
    bad = type(fb)(fb.K + 0.05, fb.X, fb.G, fb.center, fb.radius, fb.lyapunov, fb.status, fb.solve_time_s)
    with pytest.raises(CertificateError):
        certify_discrete(A, B, bad)


def test_discrete_condition_gives_the_spectral_radius_not_the_norm():
    """For one matrix the condition is necessary and sufficient: the smallest disk about c holding the
    eigenvalues 0.5 and 0.3 of a non-normal matrix (||A|| = 1.15) has radius 0.5 about 0 and 0.3 about 0.2;
    and the ZOH of the double integrator is [[1, h], [0, 1]], [h^2/2, h]."""
    from omnilpv.lpv.discrete import discrete_min_radius, synthesize_discrete, zoh_vertices

    A = np.array([[0.5, 1.0], [0.0, 0.3]])
    assert np.linalg.norm(A, 2) > 1.1
    for center, exact in ((0.0, 0.5), (0.2, 0.3)):
        radius, _ = discrete_min_radius(A, np.zeros((2, 1)), center=center, tol=1e-5)
        assert radius == pytest.approx(exact, abs=1e-4)
    with pytest.raises(InfeasibleDesignError):
        synthesize_discrete(A, np.zeros((2, 1)), radius=0.49)
    h = 0.1
    A_d, B_d = zoh_vertices(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), h)
    np.testing.assert_allclose(A_d[0], [[1.0, h], [0.0, 1.0]], atol=1e-14)
    np.testing.assert_allclose(B_d[0], [[h**2 / 2], [h]], atol=1e-14)
    with pytest.raises(ConfigError, match="unit disk"):
        synthesize_discrete(A, np.zeros((2, 1)), center=0.5, radius=0.6)


def test_invariant_set_bounds_a_simulated_disturbance(rng):
    """x'' = -x' ... + b u + w, |w| <= 0.2: V(t) <= gamma + (V0 - gamma) e^(-alpha t) along a simulation."""
    system = _mass_spring()
    Q = np.diag([0.0, 0.2**2])
    sol, gamma = synthesize_invariant_set(system, alpha=1.0, headroom=np.array([5.0]), disturbance_bound=Q)
    assert 0 < gamma < 1
    P, K = np.linalg.inv(sol.X), sol.gains[0][0]
    x = np.linalg.cholesky(sol.X) @ np.array([0.6, 0.8])  # V(x0) = 1
    c, b, dt = 0.25, 0.7, 1e-3
    for k in range(8000):
        w = 0.2 * np.sign(np.sin(3.0 * k * dt))
        u = K @ x
        assert abs(u[0]) <= 5.0 + 1e-9 or x @ P @ x > 1.0
        x = x + dt * np.array([x[1], -x[0] - c * x[1] + b * u[0] + w])
        bound = gamma + (1.0 - gamma) * np.exp(-(k + 1) * dt)
        assert x @ P @ x <= bound * 1.01 + 1e-9


def test_uncertain_region_refuses_bad_shapes():
    with pytest.raises(ConfigError, match="dA and T"):
        UncertainRegion(np.zeros((1, 2, 2)), np.zeros((1, 2, 1)), np.zeros((2, 2, 2)), np.zeros((3, 2, 2)))
    with pytest.raises(ConfigError, match="one stack per scheduling vertex"):  # dA per vertex: one per A vertex
        UncertainRegion(np.zeros((1, 2, 2)), np.zeros((1, 2, 1)), np.zeros((2, 3, 2, 2)), np.zeros((3, 2, 2)))
    with pytest.raises(ConfigError, match="lyapunov_index"):
        UncertainRegion(
            np.zeros((1, 2, 2)), np.zeros((1, 2, 1)), np.zeros((2, 2, 2)), np.zeros((2, 2, 2)), np.array([0, 2])
        )


# -- the robot's uncertainty box -----------------------------------------------------------------------


def test_coefficient_hull_of_a_mass_uncertainty_is_analytic(paper_params):
    box = ParameterUncertainty(paper_params, {"M": 0.1})
    co = paper_params.coefficients()
    names = list(UNCERTAIN_COEFFICIENTS)
    b = co.b
    assert box.lower[names.index("b")] == pytest.approx(b / 1.1, rel=1e-12)
    assert box.upper[names.index("b")] == pytest.approx(b / 0.9, rel=1e-12)
    # A11 = -(emf M + Bv) / M scales as 1/M
    assert box.lower[0] == pytest.approx(co.A11 / 0.9, rel=1e-12)
    assert box.upper[0] == pytest.approx(co.A11 / 1.1, rel=1e-12)
    assert box.lower[2] == box.upper[2] == pytest.approx(co.A33)  # the mass does not enter the rotation


def test_sampled_robots_lie_in_the_hull(paper_params):
    box = ParameterUncertainty(paper_params, {"M": 0.2, "J": 0.15, "Bv": 0.3, "Cw": 0.3, "K22": 0.1})
    samples = box.coefficient_samples(box.sample_factors(500, seed=3))
    assert np.all(samples >= box.lower - 1e-12) and np.all(samples <= box.upper + 1e-12)


@pytest.mark.parametrize(
    "widths, match",
    [
        ({"Mass": 0.1}, "unknown parameter"),
        ({"M": -0.1}, "'M'|M"),
        ({"M": 1.0}, "\\[0, 1\\)"),
        ({"M": float("nan")}, "M"),
        ({"J": True}, "J"),
        ({"u_max": 0.1}, "unknown"),
        ("M", "table"),
    ],
)
def test_bad_uncertainty_is_a_config_error_naming_the_field(paper_params, widths, match):
    with pytest.raises(ConfigError, match=match):
        ParameterUncertainty(paper_params, widths)


def test_error_model_of_a_mismatched_robot_matches_the_nonlinear_models(paper_params, rng):
    """e' from the robot (true coefficients) and the reference model (nominal) equals
    A_true e + B_true du + w, with w = -G d from :func:`mismatch_directions`, at random states."""
    co_n = paper_params.coefficients()
    box = ParameterUncertainty(
        paper_params, {"M": 0.2, "J": 0.2, "Bv": 0.3, "Bvn": 0.3, "Bw": 0.3, "Cv": 0.3, "Cvn": 0.3, "Cw": 0.3}
    )
    for vector in box.coefficient_samples(box.sample_factors(20, seed=5, max_corners=4)):
        co_p = coefficients_from_vector(vector, co_n.u_max)
        q = rng.normal(size=6)
        dp, ddp = rng.normal(size=3), rng.normal(size=3)
        qr = q + rng.normal(size=6)
        qr[[1, 3, 5]] = dp  # the reference on the path: its velocities are the desired ones
        e = qr - q
        ur = feedforward(q, dp, ddp, co_n)
        du = rng.normal(size=4)
        e_dot = reference_derivative(qr, q, ur, co_n) - robot_derivative(q, ur - du, co_p)
        A, B, _ = true_error_matrices(q, co_n, co_p)
        signs = np.sign([q[1] * np.cos(q[4]) + q[3] * np.sin(q[4]), -q[1] * np.sin(q[4]) + q[3] * np.cos(q[4]), q[5]])
        G = mismatch_directions(np.array([q[4]]), np.array([q[5]]), signs[None], dp[None], ddp[None], co_n)[0]
        w = np.zeros(6)
        w[[1, 3, 5]] = -G @ (vector - coefficient_vector(co_n))
        np.testing.assert_allclose(e_dot, A @ e + B @ du + w, atol=1e-10)


def test_true_matrices_lie_in_the_uncertainty_polytope(paper_params, rng):
    """A_true - A(theta_nominal) and B_true = T B(theta): inside the hull of the vertices (checked by LP-free
    coordinates: the velocity block is m I + [[p, q], [q, -p]] with m, p, q within the vertices' ranges)."""
    co_n = paper_params.coefficients()
    box = ParameterUncertainty(paper_params, {"M": 0.2, "J": 0.2, "Bv": 0.3, "Bw": 0.3})
    dA, T, index = uncertainty_vertices(co_n, box)
    m_v, p_v, q_v = 0.5 * (dA[:, 1, 1] + dA[:, 3, 3]), 0.5 * (dA[:, 1, 1] - dA[:, 3, 3]), dA[:, 1, 3]
    for vector in box.coefficient_samples(box.sample_factors(50, seed=1)):
        co_p = coefficients_from_vector(vector, co_n.u_max)
        q = np.zeros((8, 6))
        q[:, 4], q[:, 5] = rng.uniform(0, 2 * np.pi, 8), rng.uniform(-5, 5, 8)
        A_true, B_true, th_n = true_error_matrices(q, co_n, co_p)
        from omnilpv.robot.errormodel import error_matrices

        A_nom, B_nom = error_matrices(th_n, co_n)
        D = A_true - A_nom
        m, p, qq = 0.5 * (D[:, 1, 1] + D[:, 3, 3]), 0.5 * (D[:, 1, 1] - D[:, 3, 3]), D[:, 1, 3]
        assert np.all(m >= m_v.min() - 1e-12) and np.all(m <= m_v.max() + 1e-12)
        assert np.all(np.abs(p) <= p_v.max() + 1e-12) and np.all(np.abs(qq) <= q_v.max() + 1e-12)
        assert np.all((D[:, 5, 5] >= dA[:, 5, 5].min() - 1e-12) & (D[:, 5, 5] <= dA[:, 5, 5].max() + 1e-12))
        ratio = B_true[:, 5, 0] / B_nom[:, 5, 0]
        assert np.all((ratio >= T[:, 5, 5].min() - 1e-12) & (ratio <= T[:, 5, 5].max() + 1e-12))
    assert index.max() + 1 == len(dA) // 4  # the square's four corners share each constant corner's index


# -- the robot's robust design and its promise -----------------------------------------------------------

WIDTHS = {"M": 0.1, "Cw": 0.1}


@pytest.fixture(scope="module")
def robust(paper_params):
    return omnilpv.design(paper_params, uncertainty=WIDTHS)


def test_robust_design_states_its_promise_in_numbers(robust):
    info = robust.extra["uncertainty"]
    pr = info["promise"]
    assert info["widths"] == WIDTHS and robust.certificate.passed and info["certificate"]["passed"]
    assert 0 < pr["attraction_level"] < pr["level_F"] < 1.0 and pr["time_T_s"] > 0
    assert pr["F"]["x_m"] < pr["E"]["x_m"] and "within T =" in pr["statement"]
    assert info["certificate"]["n_robots"] == 2000 and info["certificate"]["n_frozen_samples"] == 32000


def test_robust_design_file_is_rechecked_on_load(robust, tmp_path):
    path = robust.save(tmp_path / "robust.json")
    loaded = omnilpv.Design.load(path)
    assert loaded.extra["uncertainty"]["certificate"]["passed"]
    np.testing.assert_array_equal(loaded.gains, robust.gains)
    doc = json.loads(path.read_text())
    doc["uncertainty"]["promise"]["time_T_s"] *= 0.5
    path.write_text(json.dumps(doc))
    with pytest.raises(CertificateError, match="checksum"):
        omnilpv.Design.load(path)


@pytest.mark.parametrize("edit", ["short_T", "small_Q", "wide_spread", "wider_box"])
def test_the_section_checker_refuses_a_promise_that_does_not_follow(robust, edit):
    """The checker recomputes every bound: a stored claim it cannot rederive is refused."""
    info = json.loads(json.dumps(robust.extra["uncertainty"]))
    if edit == "short_T":
        info["promise"]["time_T_s"] *= 0.5
    elif edit == "small_Q":
        info["Q"] = (0.5 * np.asarray(info["Q"])).tolist()
    elif edit == "wide_spread":
        info["heading_spread_rad"] = 0.5 * info["promise"]["E"]["heading_rad"]  # E would leave it
    else:
        info["widths"] = {k: 3 * v for k, v in info["widths"].items()}
    tampered = omnilpv.Design(
        robust.params,
        robust.sigma,
        robust.partition,
        robust.box,
        robust.X,
        robust.gains,
        robust.certificate,
        extra={"uncertainty": info},
    )
    with pytest.raises(CertificateError):
        certify_uncertainty(tampered)


def test_sampled_robots_from_the_boundary_of_E_keep_the_promise(robust, rng):
    """Closed-loop runs of robots of the box (its corners and inside), from errors on the boundary of E:
    V(t) stays under gamma + (1 - gamma) e^(-alpha t), enters F by T, stays, and never saturates."""
    info = robust.extra["uncertainty"]
    pr = info["promise"]
    box = ParameterUncertainty(robust.params, info["widths"])
    factors = box.sample_factors(8, seed=11, max_corners=4)
    P = np.linalg.inv(robust.X)
    L = np.linalg.cholesky(robust.X)
    circle = omnilpv.Circle()
    duration = max(3.0, 3 * pr["time_T_s"])
    for f in factors:
        plant = box.robot(f)
        z = rng.normal(size=6)
        e0 = 0.999 * L @ (z / np.linalg.norm(z))
        run = omnilpv.simulate(
            robust,
            circle,
            duration=duration,
            rate=1000.0,
            plant=plant,
            initial_state=circle.initial_reference_state() - e0,
        )
        V = np.einsum("ti,ij,tj->t", run.errors, P, run.errors)
        bound = pr["attraction_level"] + (1.0 - pr["attraction_level"]) * np.exp(-pr["alpha"] * run.t)
        assert np.all(V <= bound * 1.02 + 1e-6)
        assert np.all(V[run.t >= pr["time_T_s"]] <= pr["level_F"])
        assert not np.any(run.saturated)


def test_robust_design_refuses_bad_options(paper_params):
    with pytest.raises(ConfigError, match="unknown parameter"):
        omnilpv.design(paper_params, uncertainty={"mass": 0.1})
    with pytest.raises(ConfigError, match="lyapunov"):
        omnilpv.design(paper_params, uncertainty=WIDTHS, lyapunov="parameter")
    with pytest.raises(ConfigError, match="objective"):
        omnilpv.design(paper_params, uncertainty=WIDTHS, objective="min_gain")
    with pytest.raises(ConfigError, match="heading_spread"):
        omnilpv.design(paper_params, uncertainty=WIDTHS, heading_spread=0.0)
    with pytest.raises(ConfigError, match="formulation"):
        omnilpv.design(paper_params, uncertainty=WIDTHS, formulation="cvxpy")
    with pytest.raises(ConfigError, match="no width > 0"):
        omnilpv.design(paper_params, uncertainty={"M": 0.0})


@pytest.mark.slow
def test_too_much_uncertainty_names_the_largest_box_with_a_promise(paper_params):
    """The refusal names a box (found on one problem built once); the design at that box keeps its promise."""
    import ast

    wide = {name: 0.3 for name in ("M", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")}
    with pytest.raises(InfeasibleDesignError, match="largest box.*built once|largest box.*one problem") as info:
        omnilpv.design(paper_params, uncertainty=wide)
    named = ast.literal_eval(str(info.value)[str(info.value).rindex("{") :])
    assert set(named) == set(wide) and all(0 < v < 0.3 for v in named.values())
    assert omnilpv.design(paper_params, uncertainty=named).extra["uncertainty"]["certificate"]["passed"]


def test_designfile_without_checker_is_refused(robust, tmp_path, monkeypatch):
    import importlib

    design_module = importlib.import_module("omnilpv.control.design")
    path = robust.save(tmp_path / "r.json")
    monkeypatch.delitem(design_module.SECTION_CERTIFIERS, "uncertainty")
    with pytest.raises(DesignFileError, match="no checker"):
        omnilpv.Design.load(path)


# -- the sampled-data loop -----------------------------------------------------------------------------


def test_zoh_of_a_scalar_loop_and_its_exact_minimum_rate():
    """x' = a x + b u, u = k x_k: Phi = e^(a h) + (e^(a h) - 1) b k / a; with a = -1, b k = -10,
    |Phi| < 1 exactly for h < ln(11/9): the minimum rate is 1 / ln(11/9) = 4.983 Hz."""
    from omnilpv.lpv.sampled import certified_min_rate, proven_contraction, zoh_closed_loops

    A, BK, X = np.array([[[-1.0]]]), np.array([[[-10.0]]]), np.array([[1.0]])
    for h in (1e-3, 0.05, 0.3):
        phi = zoh_closed_loops(A, BK, h)[0, 0, 0]
        assert phi == pytest.approx(np.exp(-h) + (np.exp(-h) - 1.0) * 10.0, rel=1e-13)
    exact = certified_min_rate(A, BK, X, exact=True, rtol=1e-6)
    assert exact == pytest.approx(1.0 / np.log(11.0 / 9.0), rel=1e-5)
    proven = certified_min_rate(A, BK, X, rtol=1e-6)
    assert proven >= exact  # a bound: never below the exact limit
    assert proven_contraction(A, BK, X, 1.0 / (1.01 * proven)) < 1.0


def test_proven_contraction_bounds_every_discretisation_inside_the_polytope(rng):
    """The bound from the vertices holds for exact discretisations of interior plants (a 2-state polytope)."""
    from omnilpv.lpv.sampled import p_norms, proven_contraction, zoh_closed_loops

    system = _mass_spring()
    sol = synthesize_robust(system, LMIRegion.halfplane(0.5), objective="min_gain")
    closed = vertex_closed_loops(system.regions[0], sol.gains[0]).reshape(-1, 2, 2)
    open_loop = np.broadcast_to(
        system.regions[0].A[:, None, None] + system.regions[0].dA[None, None], (1, 1, 4, 2, 2)
    ).reshape(-1, 2, 2)
    K = sol.gains[0][0]
    for h in (0.01, 0.05):
        bound = proven_contraction(open_loop, closed - open_loop, sol.X, h)
        c, b = rng.uniform(0.2, 0.6, 300), rng.uniform(0.5, 1.5, 300)
        A = np.zeros((300, 2, 2))
        A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = 1.0, -1.0, -c
        BK = np.zeros((300, 2, 2))
        BK[:, 1, :] = b[:, None] * K[0]
        assert np.max(p_norms(zoh_closed_loops(A, BK, h), sol.X)) <= bound + 1e-12


def test_robust_design_proves_its_sampled_loop_and_raises_min_rate(robust):
    from omnilpv.control.robust_design import sampled_data

    sd = robust.extra["uncertainty"]["certificate"]["sampled_data"]
    assert sd["proven"] and sd["proven_contraction"] < 1.0 <= sd["rate_hz"] / sd["proven_min_rate_hz"] * 1.0
    assert sd["vertex_min_rate_hz"] <= sd["proven_min_rate_hz"]
    assert robust.min_rate_hz >= sd["proven_min_rate_hz"]
    below = sampled_data(robust, 0.9 * sd["proven_min_rate_hz"])
    assert below.proven_contraction >= 1.0  # below its minimum rate the proof fails, as documented
    with pytest.raises(ConfigError, match="too low"):
        omnilpv.simulate(robust, duration=1.0, rate=0.9 * sd["proven_min_rate_hz"])


# -- files and the command line ------------------------------------------------------------------------


def test_experiment_file_takes_a_design_uncertainty_table(tmp_path):
    from omnilpv.studies.experiment import Experiment

    path = tmp_path / "robust.toml"
    path.write_text("[design]\nsigma = 0.1\n[design.uncertainty]\nM = 0.1\nCw = 0.1\n")
    exp = Experiment.from_toml(path)
    assert exp.uncertainty == {"M": 0.1, "Cw": 0.1}
    path.write_text("[design.uncertainty]\nmass = 0.1\n")
    with pytest.raises(ConfigError, match=r"\[design.uncertainty\].*unknown parameter"):
        Experiment.from_toml(path)
    # saturation = "avoid"/"allow" with [design.uncertainty] designs now (tests/test_robust_saturation.py)


@pytest.mark.parametrize("text", ["M", "M=x", "=0.1", "M=0.1,M=0.2"])
def test_cli_uncertainty_option_refuses_malformed_pairs(text):
    from omnilpv.cli.common import parse_uncertainty

    with pytest.raises(ConfigError, match="--uncertainty"):
        parse_uncertainty(text)
    assert parse_uncertainty(" M=0.1, J=0.15") == {"M": 0.1, "J": 0.15}


@pytest.mark.slow
def test_cli_designs_a_robust_controller(tmp_path):
    from omnilpv.cli.main import main

    out = tmp_path / "gains.json"
    assert main(["design", "--uncertainty", "M=0.1,Cw=0.1", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert (
        doc["uncertainty"]["widths"] == {"M": 0.1, "Cw": 0.1}
        and "within T" in doc["uncertainty"]["promise"]["statement"]
    )
    assert main(["design", "--uncertainty", "M=1.0", "--out", str(tmp_path / "bad.json")]) == 2


def test_parameter_dependent_design_respects_a_gain_bound_and_reaches_further():
    """With ||K|| <= g, the parameter-dependent condition certifies at least the common one's sigma."""
    system = _mass_spring(b_range=(0.3, 1.5), c_range=(0.0, 1.0))
    common, _ = robust_max_sigma(system, upper=10.0, tol=0.01, gain_bound=3.0)
    sol = synthesize_robust(system, LMIRegion.halfplane(common), lyapunov="parameter", gain_bound=3.0)
    assert np.max(np.linalg.norm(sol.gains[0], ord=2, axis=(1, 2))) <= 3.0 + 1e-6
    assert certify_robust(system, LMIRegion.halfplane(common), sol.X, sol.gains, G=sol.G, eps=sol.eps).passed


def test_lpv_example_script_runs_and_its_claims_hold():
    """examples/lpv/robust_mass_spring.py: the robust gain meets its region on random plants, and the
    proven sampled-data rate is never below the exact vertex rate."""
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "lpv" / "robust_mass_spring.py"
    out = runpy.run_path(str(script))["main"]()
    assert out["decay_rate"] >= 0.5 * (1 - 1e-6) and out["worst_real_part"] < -0.5
    assert out["max_sigma_gain_4"] > 0.5  # the min-gain design at sigma = 0.5 has |K| < 4, so more is reachable
    assert out["proven_min_rate_hz"] >= out["vertex_min_rate_hz"] > 0


def test_robust_spec_hash_names_the_box(robust, paper_design):
    assert robust.spec["uncertainty"]["widths"] == WIDTHS
    assert robust.spec_sha256 != paper_design.spec_sha256
    assert "uncertainty" not in paper_design.spec


def test_campaign_refuses_a_rate_below_the_proven_one_before_any_run(robust):
    """A campaign of the robust design at a rate where its sampled-data proof fails is refused up front."""
    from omnilpv.studies.campaign import CampaignSpec

    low = 0.8 * robust.extra["uncertainty"]["certificate"]["sampled_data"]["proven_min_rate_hz"]
    assert low > robust.certificate.max_sampled_abs_eig  # the old rule of thumb would have let it through
    spec = CampaignSpec.from_dict(
        {"runs": 4, "chunk_size": 2, "design": {"uncertainty": dict(WIDTHS)}, "rates": {"values": [low, 1000.0]}},
        source="test",
    )
    with pytest.raises(ConfigError, match="rates"):
        spec.check_runs(robust)
