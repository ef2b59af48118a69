"""Feedforward (23)-(26) and the reference model (7)-(12)."""

import numpy as np
import pytest

from omnilpv import Circle
from omnilpv.robot.model import coulomb_sign, input_matrix
from omnilpv.robot.reference import feedforward, feedforward_rhs, reference_derivative


def corrected_beta(q, t, rho, T, co):
    """(25) derived again by hand for the circle (docs/theory/model.md, "Correction 3"), written out in scalars."""
    w = 2 * np.pi / T
    st, ct = np.sin(w * t), np.cos(w * t)
    _, vx, _, vy, theta, omega = q
    s, c = np.sin(theta), np.cos(theta)
    th1 = co.A11 * c**2 + co.A22 * s**2
    th2 = (co.A11 - co.A22) * s * c - omega
    th3 = (co.A11 - co.A22) * s * c + omega
    sf, sn = coulomb_sign(vx * c + vy * s), coulomb_sign(-vx * s + vy * c)
    b1 = rho * w * (st * th1 - ct * (th2 + w)) - co.K11 * c * sf + co.K22 * s * sn  # + on K22: the fix
    b2 = rho * w * (st * (th3 - w) - ct * (co.A11 * s**2 + co.A22 * c**2)) - co.K11 * s * sf - co.K22 * c * sn
    b3 = -co.A33 * w - co.K33 * coulomb_sign(omega)
    return np.array([b1, b2, b3])


def test_feedforward_rhs_equals_the_corrected_25(co, rng):
    traj = Circle(radius=2.0, period=20.0)
    for _ in range(200):
        q = rng.normal(size=6) * 2
        t = rng.uniform(0, 20)
        _, dp, ddp = traj.evaluate(np.array(t))
        np.testing.assert_allclose(feedforward_rhs(q, dp, ddp, co), corrected_beta(q, t, 2.0, 20.0, co), atol=1e-12)


def test_pseudo_inverse_solves_23_exactly(co, rng):
    for _ in range(100):
        q = rng.normal(size=6)
        dp, ddp = rng.normal(size=3), rng.normal(size=3)
        ur = feedforward(q, dp, ddp, co)
        np.testing.assert_allclose(input_matrix(q[4], co) @ ur, feedforward_rhs(q, dp, ddp, co), atol=1e-12)
        # least norm: orthogonal to the null space of A_ref
        null = np.linalg.svd(input_matrix(q[4], co))[2][-1]
        assert abs(null @ ur) < 1e-10


def _drive_reference(beta_fn, co, rng, *, seconds=20.0, dt=1e-3):
    """Run the reference model alone, scheduled on an arbitrary wandering 'robot' state held per sample."""
    traj = Circle(radius=2.0, period=20.0)
    qr = traj.initial_reference_state()
    q = np.array([0.0, 0.3, 0.0, -0.2, 0.5, 0.4])
    worst = 0.0
    for k in range(int(seconds / dt)):
        t = k * dt
        q = q + rng.normal(size=6) * np.array([0, 0.05, 0, 0.05, 0.02, 0.05])  # robot wanders, signs flip
        _, dp, ddp = traj.evaluate(np.array(t + dt / 2))
        ur = np.linalg.pinv(input_matrix(q[4], co)) @ beta_fn(q, t + dt / 2, dp, ddp)
        f = lambda x, q=q, ur=ur: reference_derivative(x, q, ur, co)  # noqa: E731
        k1 = f(qr)
        k2 = f(qr + dt / 2 * k1)
        k3 = f(qr + dt / 2 * k2)
        k4 = f(qr + dt * k3)  # noqa: E702
        qr = qr + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        pd = traj.state(t + dt)
        worst = max(worst, np.hypot(qr[0] - pd[0], qr[2] - pd[2]))
    return worst


def test_reference_stays_on_the_circle_whatever_the_robot_does(co):
    worst = _drive_reference(
        lambda q, t, dp, ddp: feedforward_rhs(q, dp, ddp, co), co, np.random.default_rng(1), seconds=10.0
    )
    assert worst < 1e-6


@pytest.mark.slow  # 3.4 s: a 20 s run of the transcription error (docs/theory/model.md)
def test_the_transcribed_25_would_leave_the_circle(co):
    """With the K22 sign of the transcription the same run drifts: the test above can fail."""

    def transcribed(q, t, dp, ddp):
        beta = feedforward_rhs(q, dp, ddp, co)
        s, c = np.sin(q[4]), np.cos(q[4])
        sn = coulomb_sign(-q[1] * s + q[3] * c)
        beta[0] -= 2 * co.K22 * s * sn  # flip the K22 term back to the transcription's sign
        return beta

    worst = _drive_reference(transcribed, co, np.random.default_rng(1), seconds=10.0)
    assert worst > 1e-2


def test_circle_derivatives_are_consistent():
    traj = Circle(radius=1.5, period=7.0, heading_offset=0.3)
    t = np.linspace(0, 7, 50)
    h = 1e-6
    p, dp, ddp = traj.evaluate(t)
    pp, dpp, _ = traj.evaluate(t + h)
    pm, dpm, _ = traj.evaluate(t - h)
    # derived bounds (an absolute 1e-6 was 1000 times the real error): the truncation h^2/6 sup|f'''|
    # (rho w^3 for the position, rho w^4 for the velocity) plus the rounding (tests/test_oracles.py)
    from test_oracles import central_difference_bound

    w = 2 * np.pi / 7.0
    assert np.all(np.abs((pp - pm) / (2 * h) - dp) <= central_difference_bound(h, 1.5 * w**3, scale=np.abs(p) + 1))
    assert np.all(np.abs((dpp - dpm) / (2 * h) - ddp) <= central_difference_bound(h, 1.5 * w**4, scale=np.abs(dp) + 1))
    assert np.hypot(p[0], p[1]) == pytest.approx(1.5)


@pytest.mark.parametrize(
    "kw", [{"radius": 0}, {"period": -1}, {"radius": float("nan")}, {"heading_offset": float("inf")}]
)
def test_bad_circles_are_refused(kw):
    from omnilpv import ConfigError

    with pytest.raises(ConfigError):
        Circle(**kw)


def test_batched_feedforward_equals_one_by_one(co, rng):
    from omnilpv.robot.reference import feedforward_batch

    q, dp, ddp = rng.normal(size=(20, 6)), rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    batch = feedforward_batch(q, dp, ddp, co)
    for k in range(20):
        np.testing.assert_allclose(batch[k], feedforward(q[k], dp[k], ddp[k], co), atol=1e-12)


def reference_model_by_hand(qr, q, ur, co):
    """(7)-(12) term by term (with the corrected transcription of docs/theory/model.md): scheduled on the robot's heading, angular speed
    and velocity signs, propagating the reference's own velocities, driven by u^r."""
    _, vxr, _, vyr, _, wr = qr
    _, vx, _, vy, theta, omega = q
    s, c = np.sin(theta), np.cos(theta)
    sf, sn, sw = np.sign(vx * c + vy * s), np.sign(-vx * s + vy * c), np.sign(omega)
    B21 = B14 = co.b
    B12 = B23 = -co.b
    u0, u1, u2, u3 = ur
    ax = (
        (co.A11 * c**2 + co.A22 * s**2) * vxr
        + ((co.A11 - co.A22) * s * c - omega) * vyr
        + co.K11 * c * sf
        - co.K22 * s * sn
        - B21 * s * u0
        + B12 * c * u1
        - B23 * s * u2
        + B14 * c * u3
    )
    ay = (
        ((co.A11 - co.A22) * s * c + omega) * vxr
        + (co.A11 * s**2 + co.A22 * c**2) * vyr
        + co.K11 * s * sf
        + co.K22 * c * sn
        + B21 * c * u0
        + B12 * s * u1
        + B23 * c * u2
        + B14 * s * u3
    )
    aw = co.A33 * wr + co.K33 * sw + co.b3 * (u0 + u1 + u2 + u3)
    return np.array([vxr, ax, vyr, ay, wr, aw])


def test_reference_model_is_7_to_12_term_by_term(co, rng):
    """The right-hand side the feedforward and the reference share, against the equations written out."""
    for _ in range(200):
        q, qr = rng.normal(size=6) * [3, 1, 3, 1, 4, 2], rng.normal(size=6) * [3, 1, 3, 1, 4, 2]
        ur = rng.uniform(-12, 12, size=4)
        np.testing.assert_allclose(
            reference_derivative(qr, q, ur, co), reference_model_by_hand(qr, q, ur, co), rtol=1e-13, atol=1e-12
        )
