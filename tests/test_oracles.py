"""The README's guarantees, each against an oracle that shares no code with what it checks.

- the circle's feedforward, solved by hand from the model (1)-(6);
- measurement noise, input delay and a wheel fault of the batch kernel, read off its
  recorded voltages through a read-out controller (u = K q_measured, derived below);
- the bisection's largest sigma, bracketed from both sides;
- the ``allow`` design: runs from its set's boundary that saturate and still converge;
- the joined and rounded-rectangle paths differentiated numerically at their knots, with
  tolerances from the truncation error of the central difference;
- the symmetry reduction's optimum equal to the full problem's on the robot.
"""

import dataclasses
import math
import re

import numpy as np
import pytest
from scipy import stats

import omnilpv
from omnilpv import Circle, InfeasibleDesignError
from omnilpv.control.design import bryson_weights
from omnilpv.lpv import DecayRateFamily, LMIRegion, synthesize
from omnilpv.robot.errormodel import polytopic_system, theta_box
from omnilpv.robot.reference import feedforward
from omnilpv.robot.trajectory import JoinedTrajectory, RoundedRectangle, Trajectory

EPS = np.finfo(float).eps


# --- the circle's feedforward in closed form ----------------------------------------------------------


def circle_feedforward_by_hand(co, rho, w, delta, signs=(0.0, 1.0, 1.0)):
    """u^r on the paper's circle, robot on the path at phase theta, desired rates at phase theta + delta.

    Projected on the robot's front f = (c, s) and normal n = (-s, c), the accelerations of
    (2), (4), (6) read
    a.f = A11 v_f - omega v_n + K11 sgn(v_f) + b (u3 - u1),
    a.n = A22 v_n + omega v_f + K22 sgn(v_n) + b (u0 - u2),
    omega' = A33 omega + K33 sgn(omega) + b3 (u0 + u1 + u2 + u3)
    (the velocity matrix of (2), (4) is R diag(A11, A22) R^T + omega [[0, -1], [1, 0]] and the
    rotation commutes with R; B's columns are b times the wheels' drive directions).
    The desired velocity at phase theta + delta, seen from the robot
    at theta, is rho w (-sin delta, cos delta); its acceleration rho w^2 (-cos delta, -sin delta).
    The robot on the path has v_f = 0 (sign 0 in the dead band), v_n = rho w > 0, omega = w > 0.
    beta = desired acceleration - (model at the desired velocities, u = 0), and the least-norm
    u with b (u3 - u1) = beta_f, b (u0 - u2) = beta_n, b3 sum u = beta_w is
    u = (beta_n / 2b + beta_w / 4b3, -beta_f / 2b + ..., -beta_n / 2b + ..., beta_f / 2b + ...).
    ``signs``: the Coulomb signs (front, normal, angular) of the robot's own velocities.
    """
    s_f, s_n, s_w = signs
    vf, vn = -rho * w * math.sin(delta), rho * w * math.cos(delta)
    af, an = -rho * w**2 * math.cos(delta), -rho * w**2 * math.sin(delta)
    beta_f = af - (co.A11 * vf - w * vn + co.K11 * s_f)
    beta_n = an - (co.A22 * vn + w * vf + co.K22 * s_n)
    beta_w = -(co.A33 * w + co.K33 * s_w)
    common = beta_w / (4 * co.b3)
    return np.array(
        [
            beta_n / (2 * co.b) + common,
            -beta_f / (2 * co.b) + common,
            -beta_n / (2 * co.b) + common,
            beta_f / (2 * co.b) + common,
        ]
    )


def test_circle_feedforward_equals_the_hand_solution_on_the_path(co):
    circle = Circle(radius=2.0, period=20.0)
    for t in np.linspace(0.0, 20.0, 41):
        q = circle.state(t)
        _, dp, ddp = circle.evaluate(np.asarray(t))
        expected = circle_feedforward_by_hand(co, 2.0, 2 * np.pi / 20.0, 0.0)
        np.testing.assert_allclose(feedforward(q, dp, ddp, co), expected, rtol=0, atol=1e-12)
    # on the path the feedforward is constant: (4.48, 0.546, -3.39, 0.546) V with Table 1
    assert expected == pytest.approx([4.4801, 0.5458, -3.3885, 0.5458], abs=1e-4)


def test_compiled_loop_applies_the_hand_feedforward(paper_design, co):
    """The kernel's first sample: robot on the path at t = 0, desired rates at the hold's mid-point."""
    rate = 1000.0
    circle = Circle(radius=2.0, period=20.0)
    r = omnilpv.simulate(
        paper_design, circle, duration=2.0 / rate, rate=rate, initial_state=circle.initial_reference_state()
    )
    w = 2 * np.pi / 20.0
    np.testing.assert_allclose(r.ur[0], circle_feedforward_by_hand(co, 2.0, w, 0.5 * w / rate), rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.u[0], r.ur[0], rtol=0, atol=1e-12)  # no error, no feedback


# --- noise, delay and faults of the batch kernel, read off its recorded voltages -------------------------


class Standstill(Trajectory):
    """The path that stays at the origin."""

    def evaluate(self, t):
        z = np.zeros((3,) + np.shape(t))
        return z, z.copy(), z.copy()

    def to_dict(self):
        return {"kind": "standstill"}


def readout_design(paper_design, rows, scale=1.0):
    """A design whose controller applies ``u = scale * q_measured[rows]``.

    With the Coulomb friction of the design model set to zero and a path at rest, the
    feedforward is 0 (beta = 0 - viscous(0) = 0), the reference model stays at 0, and
    u = u^r - K (q_r - q_m) = K q_m for a gain K that is the same at every vertex and region.
    """
    params = dataclasses.replace(paper_design.params, Cv=0.0, Cvn=0.0, Cw=0.0)
    K = np.zeros((4, 6))
    K[np.arange(4), rows] = scale
    gains = np.broadcast_to(K, paper_design.gains.shape).copy()
    return dataclasses.replace(paper_design, params=params, gains=gains)


def measured_noise(paper_design, rows, *, n_runs, duration, rate, noise_std, seeds):
    """Measurement minus state, (runs, samples, 4), through a read-out controller ``u = -q_m[rows]``.

    The minus sign keeps the loop stable (``u = +theta_m`` on every wheel would spin the robot up
    into saturation within seconds, and a clipped voltage no longer shows the measurement).
    """
    design = readout_design(paper_design, rows, scale=-1.0)
    b = omnilpv.simulate_batch(
        design,
        Standstill(),
        n_runs=n_runs,
        duration=duration,
        rate=rate,
        record_rate=rate,
        noise_std=noise_std,
        seed=seeds,
        initial_state=np.zeros((n_runs, 6)),
    )
    assert np.all(b.status == 0) and np.max(np.abs(b.u)) < 0.5 * design.params.u_max
    return -b.u - b.q[:, :, rows]


def test_measurement_noise_has_the_asked_statistics(paper_design):
    """Mean 0 and standard deviation noise_std per state, Gaussian, independent across states, time and runs.

    With M samples the sample mean has standard deviation sigma / sqrt(M) and the sample
    standard deviation a relative one of 1 / sqrt(2 M); a correlation between independent
    series has standard deviation 1 / sqrt(M). Bounds at 5 of those (two-sided 6e-7 each).
    """
    std = np.array([0.002, 0.01, 0.003, 0.02, 0.005, 0.04])
    n_runs, rate, duration = 6, 500.0, 4.0
    noise = np.concatenate(
        [
            measured_noise(
                paper_design,
                rows,
                n_runs=n_runs,
                duration=duration,
                rate=rate,
                noise_std=std,
                seeds=np.arange(100, 100 + n_runs),
            )[..., keep]
            for rows, keep in (([0, 1, 2, 3], [0, 1, 2, 3]), ([4, 5, 4, 5], [0, 1]))
        ],
        axis=-1,
    )  # (runs, samples, 6)
    flat = noise.reshape(-1, 6)
    M = flat.shape[0]
    np.testing.assert_array_less(np.abs(flat.mean(axis=0)), 5 * std / np.sqrt(M))
    np.testing.assert_array_less(np.abs(flat.std(axis=0) / std - 1), 5 / np.sqrt(2 * M))
    z = flat / std
    corr = np.corrcoef(z.T)
    assert np.max(np.abs(corr - np.eye(6))) < 5 / np.sqrt(M)  # between states
    lag = np.mean(z[:-1] * z[1:], axis=0)  # one sample apart, within a run's stream (rows are run-major)
    assert np.max(np.abs(lag)) < 5 / np.sqrt(M)
    runs = noise[:, :, 0].reshape(n_runs, -1) / std[0]
    between = np.corrcoef(runs)
    assert np.max(np.abs(between - np.eye(n_runs))) < 5 / np.sqrt(runs.shape[1])  # between runs
    for i in range(6):
        assert stats.kstest(z[:, i], "norm").pvalue > 1e-6


def test_the_same_seed_gives_the_same_noise_and_another_seed_other_noise(paper_design):
    kw = dict(n_runs=3, duration=0.2, rate=500.0, noise_std=np.full(6, 0.01))
    a = measured_noise(paper_design, [0, 1, 2, 3], seeds=np.array([7, 7, 8]), **kw)
    np.testing.assert_array_equal(a[0], a[1])
    assert np.max(np.abs(a[0] - a[2])) > 0.01


def test_a_delayed_input_is_the_command_of_delay_samples_earlier(paper_design):
    """u_k = K q_{k-D} with the read-out controller, zero before the first command arrives."""
    rows = [0, 1, 2, 3]
    d = readout_design(paper_design, rows, scale=2.0)
    start = np.array([[0.3, -0.2, 0.1, 0.4, 0.0, 0.0]] * 3)
    b = omnilpv.simulate_batch(
        d,
        Standstill(),
        initial_state=start,
        duration=0.5,
        rate=200.0,
        record_rate=200.0,
        delay=np.array([0, 1, 4]),
    )
    for r, D in enumerate((0, 1, 4)):
        u, q = b.u[r], b.q[r]
        np.testing.assert_array_equal(u[:D], 0.0)
        np.testing.assert_allclose(u[D:], 2.0 * q[: len(q) - D, :4], rtol=0, atol=1e-12)
    assert not np.allclose(b.q[0], b.q[2])  # the delay changed the run


def test_a_partial_wheel_fault_is_a_scaled_column_of_B(paper_design, paper_params):
    """An attenuated wheel j (gain g, braking whole): the robot moves as if B's column j were g times B's column j.

    With the read-out controller the command is known in closed form from the recorded state;
    the plant is integrated here by RK4 with that column scaled, independently of the kernel.
    """
    from omnilpv.robot.model import input_matrix, velocity_accelerations

    rows = [0, 1, 2, 3]
    d = readout_design(paper_design, rows, scale=-3.0)
    co = d.coefficients
    rate, g, wheel, onset = 200.0, 0.35, 2, 0.1
    start = np.array([[0.3, 0.5, -0.2, 0.4, 0.2, 0.3]])
    b = omnilpv.simulate_batch(
        d,
        Standstill(),
        initial_state=start,
        duration=0.6,
        rate=rate,
        record_rate=rate,
        faults=[[omnilpv.WheelFault(wheel, "attenuated", gamma=g, time=onset)]],
    )
    q = start[0].copy()
    dt = 1.0 / rate
    for k in range(b.q.shape[1]):
        np.testing.assert_allclose(b.q[0, k], q, rtol=0, atol=1e-10)
        u = -3.0 * q[:4]
        column = np.ones(4)
        if k * dt >= onset:
            column[wheel] = g

        def f(x, column=column, u=u):
            acc = velocity_accelerations(x, x[[1, 3, 5]], np.zeros(4), co) + input_matrix(x[4], co) @ (column * u)
            return np.array([x[1], acc[0], x[3], acc[1], x[5], acc[2]])

        k1 = f(q)
        k2 = f(q + 0.5 * dt * k1)
        k3 = f(q + 0.5 * dt * k2)
        k4 = f(q + dt * k3)
        q = q + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


# --- the largest sigma within a gain bound, from both sides ------------------------------------------


def test_the_bisected_sigma_is_feasible_and_a_little_more_is_not(paper_params):
    with pytest.raises(InfeasibleDesignError, match=r"largest sigma found within that bound is") as exc:
        omnilpv.design(paper_params, sigma=3.0, max_gain=100.0, objective="feasibility")
    reported = float(re.search(r"bound is ([0-9.e+-]+)", str(exc.value)).group(1))
    co = paper_params.coefficients()
    family = DecayRateFamily(
        polytopic_system(co, theta_box(co), omnilpv.design(paper_params).partition),
        objective="feasibility",
        gain_bound=100.0,
    )
    tol = 3e-3  # the tolerance design() bisects to for sigma = 3: 1e-3 * max(sigma, 1)
    family.solve(reported * (1 - 1e-3))  # below (the message rounds to 4 digits)
    with pytest.raises(InfeasibleDesignError):
        family.solve(reported * (1 + 1e-3) + tol)  # above: the bisection's upper end is within tol of its answer
    d = omnilpv.design(paper_params, sigma=reported * (1 - 1e-3), max_gain=100.0, objective="feasibility")
    assert d.certificate.passed and np.max(np.linalg.norm(d.gains, ord=2, axis=(2, 3))) <= 100.0 * (1 + 1e-6)


# --- the allow design saturates inside its set and converges ------------------------------------------


def test_allow_runs_that_saturate_from_the_boundary_of_their_set_converge(allow_design, rng):
    """Starts on V(e) = 1 whose first command exceeds u_max: saturated from the start, yet V decays.

    Candidates: random points of the boundary, and for every vertex gain row k the points
    e = -+ X k^T / sqrt(k X k^T), where |k e| is largest on E (its support function).
    """
    d, circle = allow_design, Circle()
    X_inv = np.linalg.inv(d.X)
    L = np.linalg.cholesky(d.X)
    z = rng.normal(size=(2000, 6))
    rows = d.gains.reshape(-1, 6)
    support = (d.X @ rows.T / np.sqrt(np.einsum("ij,jk,ik->i", rows, d.X, rows))).T
    e0 = np.vstack([(L @ (z / np.linalg.norm(z, axis=1, keepdims=True)).T).T, support, -support])
    np.testing.assert_allclose(np.einsum("ri,ij,rj->r", e0, X_inv, e0), 1.0, rtol=1e-9)  # all on the boundary
    qr0 = circle.initial_reference_state()
    starts = qr0 - e0
    _, dp, ddp = circle.evaluate(np.asarray(0.5e-3))
    co = d.coefficients
    first = np.max(np.abs([feedforward(q, dp, ddp, co) - d.schedule.gain(q, co) @ (qr0 - q) for q in starts]), axis=1)
    order = np.argsort(-first)[:8]
    assert np.all(first[order] > co.u_max)
    chosen = starts[order]
    b = omnilpv.simulate_batch(d, circle, initial_state=chosen, duration=20.0, record_rate=50.0)
    assert np.all(b.status == 0)
    assert np.all(b.metrics["time_in_saturation_s"] > 0)
    e = b.qr - b.q
    V = np.einsum("rki,ij,rkj->rk", e, X_inv, e)
    assert np.all(V <= 1.0 + 1e-3)  # E is invariant, saturated or not
    assert np.all(V[:, -1] <= 1.05 * np.exp(-2 * d.sigma * 20.0))  # and the decay rate holds


# --- numerical derivatives at the knots -------------------------------------------------------------


def central_difference_bound(h, third, jump=0.0, scale=1.0):
    """Error bound of (f(t+h) - f(t-h)) / 2h against f'(t).

    Taylor with remainder on each side: h^2/6 sup|f'''| when f is C^3 around t; when f''
    jumps by J at t, the halves do not cancel and h J / 4 remains. Plus the rounding of
    the two values, 2 eps |f| / (2h), doubled for the evaluation's own rounding.
    """
    return h**2 / 6 * third + h * abs(jump) / 4 + 4 * EPS * scale / h


def test_joined_trajectory_is_c2_at_its_join_and_starts_at_the_given_state():
    base = Circle(radius=2.0, period=20.0)
    start = np.array([-1.0, 0.4, 0.5, -0.3, 2.0, 0.2])
    T = 3.0
    j = JoinedTrajectory(base, start, T)
    p0, dp0, _ = j.evaluate(np.asarray(0.0))
    np.testing.assert_allclose([p0[0], dp0[0], p0[1], dp0[1], dp0[2]], start[[0, 1, 2, 3, 5]], atol=1e-14)
    assert math.remainder(p0[2] - start[4], 2 * math.pi) == pytest.approx(0.0, abs=1e-14)
    op, ov = j.offsets
    rho, w = 2.0, 2 * math.pi / 20.0
    # sup of the blends' derivatives on [0, 1]: |h0'''| <= 60, |h0''''| <= 360, |h1'''| <= 36, |h1''''| <= 192
    third = rho * w**3 + 60 * np.abs(op) / T**3 + 36 * np.abs(ov) / T**2
    fourth = rho * w**4 + 360 * np.abs(op) / T**4 + 192 * np.abs(ov) / T**3
    # at s = 1 the blend's third derivative is h0'''(1) = -60, h1'''(1) = -24; the base goes on smoothly
    jump3 = np.abs(-60 * op / T**3 - 24 * ov / T**2)
    h = 1e-4
    for t in (0.7, 1.9, T, T + 0.4):
        at = t == T
        p, dp, ddp = j.evaluate(np.asarray(t))
        pp, dpp, _ = j.evaluate(np.asarray(t + h))
        pm, dpm, _ = j.evaluate(np.asarray(t - h))
        tol_p = central_difference_bound(h, third, scale=np.abs(p) + 1)
        tol_v = central_difference_bound(h, fourth, jump3 if at else 0.0, scale=np.abs(dp) + 1)
        assert np.all(np.abs((pp - pm) / (2 * h) - dp) <= tol_p), t
        assert np.all(np.abs((dpp - dpm) / (2 * h) - ddp) <= tol_v), t
    # from the join on, the path is the base's, exactly
    for t in (T, T + 1.0):
        np.testing.assert_array_equal(j.evaluate(np.asarray(t))[0], base.evaluate(np.asarray(t))[0])


def test_rounded_rectangle_is_c3_at_the_corner_knots():
    """Position, velocity, acceleration and jerk continuous where straights meet corners.

    The corner's curvature is kappa(u) = (pi / L) sin^2(pi u), so |kappa| <= pi/L,
    |kappa'| <= (pi/L)^2, |kappa''| <= 2 (pi/L)^3 (per unit length); with speed v the
    path's third derivative is v^3 (kappa' n - kappa^2 t), bounded by 2 v^3 (pi/L)^2, and
    its fourth by v^4 (|kappa''| + 3 |kappa kappa'| + kappa^3) <= 6 v^4 (pi/L)^3, which jumps
    by v^4 kappa''(0) = 2 v^4 (pi/L)^3 at a knot (0 on the straight).
    """
    rect = RoundedRectangle(width=3.0, height=2.0, corner_radius=0.5, speed=0.4)
    v, L = rect.speed, rect.corner_length
    k = math.pi / L
    straight = rect.width / 2 - rect.corner_radius
    knots = []
    s = straight
    for side in (rect.height, rect.width, rect.height, rect.width):  # corner entries and exits around the lap
        knots += [s, s + L]
        s += L + side - 2 * rect.corner_radius
    h = 1e-4
    # f = xy: f''' = d3, bounded by 2 v^3 k^2; f'' = d2 is continuous (kappa = 0 at a knot)
    tol_xy = central_difference_bound(h, 2 * v**3 * k**2, scale=rect.width + 1)
    # f = d1: f''' = d4, bounded by 6 v^4 k^3; f'' = d3 is continuous (kappa' = 0 at a knot)
    tol_d1 = central_difference_bound(h, 6 * v**4 * k**3, scale=v)
    # f = d2: f'' = d4 jumps by 2 v^4 k^3; f''' = d5 bounded by v^5 (|kappa'''| + 6 kappa^2 |kappa'|
    # + 4 |kappa kappa''| + kappa^4 + 3 kappa'^2) <= 22 v^5 k^4
    tol_d2 = central_difference_bound(h, 22 * v**5 * k**4, jump=2 * v**4 * k**3, scale=v**2 * k)
    worst = np.zeros(3)
    for s_knot in knots:
        t = s_knot / v
        xy, d1, d2, d3 = rect.planar(np.array([t - h, t, t + h]))
        err = [np.max(np.abs((f[:, 2] - f[:, 0]) / (2 * h) - df[:, 1])) for f, df in ((xy, d1), (d1, d2), (d2, d3))]
        worst = np.maximum(worst, err)
    assert np.all(worst <= [tol_xy, tol_d1, tol_d2]), (worst, tol_xy, tol_d1, tol_d2)


# --- the symmetry reduction on the robot -------------------------------------------------------------


def test_one_quadrant_solved_gives_the_whole_problems_optimum(paper_params):
    co = paper_params.coefficients()
    system = polytopic_system(co, theta_box(co), omnilpv.design(paper_params).partition)
    Q, R = bryson_weights(co.u_max)
    region = LMIRegion.halfplane(0.1)
    reduced = synthesize(system, region, state_weight=Q, input_weight=R)
    full = synthesize(system, region, state_weight=Q, input_weight=R, use_symmetry=False)
    assert (reduced.solved_regions, full.solved_regions) == (1, 4)
    assert np.trace(np.linalg.inv(reduced.X)) == pytest.approx(np.trace(np.linalg.inv(full.X)), rel=1e-4)
