"""Virtual actuators: exact hiding where the rank allows, certified M(vartheta), refused when tampered."""

from __future__ import annotations

import numpy as np
import pytest

from omnilpv.control.virtual_actuator import (VirtualActuator, certify_virtual_actuator, design_virtual_actuator,
                                              hiding_matrix)
from omnilpv.errors import CertificateError, ConfigError
from omnilpv.robot.errormodel import error_matrices, scheduling_parameters


def _gamma(wheel, value):
    g = np.ones(4)
    g[wheel] = value
    return g


@pytest.mark.parametrize("wheel", range(4))
@pytest.mark.parametrize("value", [0.0, -1.0, 0.5])
def test_one_faulty_wheel_is_hidden_exactly_at_every_heading(co, rng, wheel, value):
    g = _gamma(wheel, value)
    N, residual = hiding_matrix(g, co)
    assert residual < 1e-12
    for theta in rng.uniform(-np.pi, np.pi, 20):
        q = np.array([0, 0, 0, 0, theta, rng.normal()])
        _, B = error_matrices(scheduling_parameters(q, co), co)  # B(theta) of (13), 6 x 4
        np.testing.assert_allclose((B * g) @ N, B, atol=1e-12)


def test_a_lost_wheel_is_replaced_by_the_other_three(co):
    """Opposite wheels push in opposite directions with the same torque: B_0 = B_1 - B_2 + B_3."""
    N, _ = hiding_matrix(_gamma(0, 0.0), co)
    np.testing.assert_allclose(N[:, 0], [0.0, 1.0, -1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(N[:, 1:], np.eye(4)[:, 1:], atol=1e-12)


@pytest.mark.parametrize("lost", [(0, 2), (1, 3), (0, 1)])
def test_two_lost_wheels_cannot_be_hidden(co, lost):
    g = np.ones(4)
    g[list(lost)] = 0.0
    _, residual = hiding_matrix(g, co)
    assert residual > 0.1  # rank 2: some acceleration direction is out of reach


@pytest.fixture(scope="module")
def lost_wheel_va(paper_design):
    return design_virtual_actuator(paper_design, 0, 0.0)


def test_lost_wheel_virtual_actuator_is_certified(paper_design, lost_wheel_va, rng):
    va = lost_wheel_va
    assert va.certificate.passed and va.loop["passed"]
    assert np.all(va.gains[:, :, 0, :] == 0.0)  # the lost wheel gets no command
    # independent check: frozen A + B_f M at random points of the true parameter set
    co, design = paper_design.coefficients, paper_design
    g = _gamma(0, 0.0)
    for _ in range(300):
        q = np.array([0, 0, 0, 0, rng.uniform(0, 2 * np.pi), rng.uniform(-co.omega_bar, co.omega_bar)])
        th = scheduling_parameters(q, co)
        A, B = error_matrices(th, co)
        region = design.partition.region_of(q[4])
        coords = design.box.coordinates(th[:3])
        M = np.einsum("i,imn->mn", coords, va.gains[region])
        assert np.max(np.linalg.eigvals(A + (B * g) @ M).real) < -design.sigma


def test_tampered_virtual_actuator_is_refused(paper_design, lost_wheel_va):
    va = lost_wheel_va
    weak = VirtualActuator(va.wheel, va.gamma, va.X, 0.01 * va.gains, va.certificate)
    with pytest.raises(CertificateError, match="refused"):
        certify_virtual_actuator(paper_design, weak)


def test_bad_virtual_actuator_arguments(paper_design, co):
    with pytest.raises(ConfigError, match="wheel"):
        design_virtual_actuator(paper_design, 4)
    with pytest.raises(ConfigError, match="both signs"):
        design_virtual_actuator(paper_design, 0, (-0.5, 0.5))
    with pytest.raises(ConfigError, match="gamma"):
        hiding_matrix(np.array([1.0, 1.0, 2.0, 1.0]), co)


@pytest.mark.slow
def test_partial_and_reversed_virtual_actuators_are_certified(paper_design):
    for wheel, gamma in ((1, -1.0), (2, (0.2, 1.0))):
        va = design_virtual_actuator(paper_design, wheel, gamma)
        assert va.certificate.passed and va.loop["passed"] and va.loop["max_hiding_residual"] < 1e-12
