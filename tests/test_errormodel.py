"""The quasi-LPV error model (13) is exact: it equals the difference of the two nonlinear models."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omnilpv.lpv import CirclePartition
from omnilpv.robot.errormodel import (
    error_matrices,
    input_matrix_lpv,
    polytopic_system,
    scheduling_parameters,
    theta_box,
)
from omnilpv.robot.model import robot_derivative
from omnilpv.robot.params import RobotParams
from omnilpv.robot.reference import reference_derivative

CO = RobotParams.paper().coefficients()
finite = st.floats(-5, 5, allow_nan=False)


def _error_derivatives(q, qr, u, ur):
    lhs = reference_derivative(qr, q, ur, CO) - robot_derivative(q, u, CO)
    A, B = error_matrices(scheduling_parameters(q, CO), CO)
    return lhs, A @ (qr - q) + B @ (ur - u)


def test_error_model_is_exact_at_random_states(rng):
    for _ in range(500):
        q = rng.normal(size=6) * 3
        qr = rng.normal(size=6) * 3
        u, ur = rng.uniform(-12, 12, size=4), rng.uniform(-12, 12, size=4)
        lhs, rhs = _error_derivatives(q, qr, u, ur)
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(finite, min_size=6, max_size=6),
    st.lists(finite, min_size=6, max_size=6),
    st.lists(st.floats(-12, 12), min_size=4, max_size=4),
    st.lists(st.floats(-12, 12), min_size=4, max_size=4),
)
def test_error_model_is_exact_property(q, qr, u, ur):
    lhs, rhs = _error_derivatives(np.array(q), np.array(qr), np.array(u), np.array(ur))
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10)


def test_scheduling_parameters_definition():
    theta, omega = 0.4, -1.3
    th = scheduling_parameters(np.array([0, 0, 0, 0, theta, omega]), CO)
    s, c = np.sin(theta), np.cos(theta)
    assert th == pytest.approx(
        [CO.A11 * c * c + CO.A22 * s * s, (CO.A11 - CO.A22) * s * c - omega, (CO.A11 - CO.A22) * s * c + omega, s, c]
    )


def test_input_matrix_loses_rank_only_at_the_origin():
    assert np.linalg.matrix_rank(input_matrix_lpv(0.0, 0.0, CO)) == 1  # (40)
    for a in np.linspace(0, 2 * np.pi, 37):
        assert np.linalg.matrix_rank(input_matrix_lpv(np.sin(a), np.cos(a), CO)) == 3


def test_theta_box_of_section_5():
    box = theta_box(CO)
    assert box.lower == pytest.approx([-3.43676, -29.1692, -29.1692], abs=1e-4)
    assert box.upper == pytest.approx([-3.36048, 29.1692, 29.1692], abs=1e-4)


def test_vertex_systems_reproduce_the_model_inside_each_region(rng):
    """A(gamma) = sum gamma_i A_i exactly, and B on the arc is a convex combination of the polygon's B_w."""
    box = theta_box(CO)
    part = CirclePartition.sectors_of(4)
    system = polytopic_system(CO, box, part)
    for _ in range(200):
        theta = rng.uniform(0, 2 * np.pi)
        omega = rng.uniform(-CO.omega_bar, CO.omega_bar)
        th = scheduling_parameters(np.array([0, 0, 0, 0, theta, omega]), CO)
        A, B = error_matrices(th, CO)
        r = part.region_of(theta)
        gamma = box.coordinates(th[:3], clip=False)
        assert np.all(gamma >= -1e-12) and gamma.sum() == pytest.approx(1.0)
        np.testing.assert_allclose(np.tensordot(gamma, system.regions[r].A, axes=1), A, atol=1e-10)
        # barycentric coordinates of (sin, cos) in the region's triangle
        V = part.sectors[r].polygon.vertices
        delta = np.linalg.solve(np.vstack([V.T, np.ones(3)]), np.array([th[3], th[4], 1.0]))
        assert np.all(delta >= -1e-12)
        np.testing.assert_allclose(np.tensordot(delta, system.regions[r].B, axes=1), B, atol=1e-12)


def test_a_quarter_turn_relabels_the_wheels_so_the_quadrants_are_one_problem(rng):
    """Wheels 90 degrees apart: B(theta + pi/2) = B(theta) C, C the cyclic wheel shift (wheel j+1 takes j's role).

    So the LMIs of quadrant r are those of quadrant 0 with Gamma relabelled, and the
    synthesis solves one quadrant (lpv.symmetry); the box (A vertices) is the same for all.
    """
    C = np.roll(np.eye(4), 1, axis=0)  # C[j + 1, j] = 1
    for theta in rng.uniform(0, 2 * np.pi, 20):
        B0 = input_matrix_lpv(np.sin(theta), np.cos(theta), CO)
        B1 = input_matrix_lpv(np.sin(theta + np.pi / 2), np.cos(theta + np.pi / 2), CO)
        np.testing.assert_allclose(B1, B0 @ C, atol=1e-15)
    from omnilpv.lpv import find_region_symmetry

    sym = find_region_symmetry(polytopic_system(CO, theta_box(CO), CirclePartition.sectors_of(4)))
    assert sym.representatives == (0,)
    for r, P in enumerate(sym.transforms):
        np.testing.assert_array_equal(P, np.linalg.matrix_power(C, r))
    # 8 sectors: a quarter turn maps sector k to k + 2, so two sectors are solved
    assert find_region_symmetry(polytopic_system(CO, theta_box(CO), CirclePartition.sectors_of(8))).representatives == (
        0,
        1,
    )
