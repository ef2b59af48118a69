"""The robot model (1)-(6): energy, wheel layout, Coulomb dead-band."""

import numpy as np
import pytest

from omnilpv.robot.model import SIGN_DEADBAND, coulomb_sign, robot_derivative


def kinetic_energy(q, p):
    return 0.5 * p.M * (q[1] ** 2 + q[3] ** 2) + 0.5 * p.J * q[5] ** 2


def test_zero_input_robot_loses_kinetic_energy(paper_params, co, rng):
    """With the motors short-circuited the robot must slow down: this fails for the transcribed +A11."""
    u = np.zeros(4)
    for _ in range(20):
        q = rng.normal(size=6) * np.array([1, 2, 1, 2, 3, 5])
        # Exact power balance: d/dt (v^T v / 2) = v^T R diag(A11, A22) R^T v + Coulomb power <= 0.
        dq = robot_derivative(q, u, co)
        power = q[1] * dq[1] + q[3] * dq[3]
        assert power < 0
        assert q[5] * dq[5] < 0
        # And along a trajectory (RK4, 1 ms): monotone decrease.
        energy = kinetic_energy(q, paper_params)
        for _ in range(300):
            k1 = robot_derivative(q, u, co)
            k2 = robot_derivative(q + 5e-4 * k1, u, co)
            k3 = robot_derivative(q + 5e-4 * k2, u, co)
            k4 = robot_derivative(q + 1e-3 * k3, u, co)
            q = q + 1e-3 / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            new = kinetic_energy(q, paper_params)
            assert new <= energy + 1e-12
            energy = new


def test_front_wheels_push_along_the_front_axis(co):
    theta = 0.7
    q = np.array([0, 0, 0, 0, theta, 0.0])
    dq = robot_derivative(q, np.array([0.0, -1.0, 0.0, 1.0]), co)  # u3 - u1 = 2 V
    front = np.array([np.cos(theta), np.sin(theta)])
    acc = np.array([dq[1], dq[3]])
    assert acc == pytest.approx(2 * co.b * front, abs=1e-12)
    assert dq[5] == pytest.approx(0.0, abs=1e-12)


def test_normal_wheels_push_along_the_normal(co):
    theta = -1.2
    q = np.array([0, 0, 0, 0, theta, 0.0])
    dq = robot_derivative(q, np.array([1.0, 0.0, -1.0, 0.0]), co)  # u0 - u2 = 2 V
    normal = np.array([-np.sin(theta), np.cos(theta)])
    assert np.array([dq[1], dq[3]]) == pytest.approx(2 * co.b * normal, abs=1e-12)
    assert dq[5] == pytest.approx(0.0, abs=1e-12)


def test_equal_voltages_only_turn_the_robot(co):
    dq = robot_derivative(np.zeros(6), np.full(4, 2.0), co)
    assert dq[1] == pytest.approx(0) and dq[3] == pytest.approx(0)
    assert dq[5] == pytest.approx(8.0 * co.b3)


def test_coulomb_friction_opposes_the_front_velocity(co):
    theta = 0.3
    v = 0.5 * np.array([np.cos(theta), np.sin(theta)])
    dq = robot_derivative(np.array([0, v[0], 0, v[1], theta, 0]), np.zeros(4), co)
    viscous = co.A11 * v  # along the front axis
    friction = np.array([dq[1], dq[3]]) - viscous
    assert friction == pytest.approx(co.K11 * np.array([np.cos(theta), np.sin(theta)]), abs=1e-12)


def test_sign_dead_band():
    assert coulomb_sign(0.0) == 0.0
    assert coulomb_sign(1.8e-15) == 0.0
    assert coulomb_sign(-SIGN_DEADBAND) == 0.0
    assert coulomb_sign(10 * SIGN_DEADBAND) == 1.0
    assert coulomb_sign(-1e-6) == -1.0
    np.testing.assert_array_equal(coulomb_sign(np.array([-1.0, 0.0, 1e-20, 2.0])), [-1.0, 0.0, 0.0, 1.0])
