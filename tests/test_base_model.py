"""The lumped model of any base (:class:`BaseModel`) and its quasi-LPV form, against the mechanics.

The oracle is :func:`omnilpv.robot.dynamics`, the rigid-body model written from the wheels' forces (itself
tested against the paper's equations and the non-slip condition in ``test_dynamics.py``); for the paper's
ring the lumped model must be the coefficients under equation (6) and the error model (13) exactly. The
angular-speed bound is checked against the steady state of the mechanics under the largest torque.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from omnilpv.robot import RobotParams
from omnilpv.robot.dynamics import dynamics
from omnilpv.robot.errormodel import (
    error_matrices,
    lpv_box,
    lpv_coordinates,
    lpv_full,
    lpv_matrices,
    lpv_scheduling,
    lpv_state_matrix,
    scheduling_parameters,
    theta_box,
)
from omnilpv.robot.model import base_model, robot_derivative

PAPER = RobotParams.paper()
BODY = {k: v for k, v in PAPER.to_dict().items()}
THREE = {"ring": {"angles_deg": [90.0, 210.0, 330.0], "radius": 0.1}}
ROBOCUP = {"ring": {"angles_deg": [60.0, 129.0, 231.0, 300.0], "radius": 0.08}}
MECANUM = {
    "wheels": [
        {"x": 0.1, "y": 0.12, "drive_deg": 0.0, "free_deg": 45.0},
        {"x": 0.1, "y": -0.12, "drive_deg": 0.0, "free_deg": -45.0},
        {"x": -0.1, "y": 0.12, "drive_deg": 0.0, "free_deg": -45.0},
        {"x": -0.1, "y": -0.12, "drive_deg": 0.0, "free_deg": 45.0},
    ]
}
BASES = {"three": THREE, "robocup": ROBOCUP, "mecanum": MECANUM}
#: Two orders of the same sums of a few terms agree to a few ulps of the largest term.
SUM_TOL = 1e-12


def robot(name: str, structure: str) -> RobotParams:
    return RobotParams.from_mapping({**BODY, **BASES[name], "structure": structure})


def states(rng: np.random.Generator, n: int, omega_max: float = 4.0) -> np.ndarray:
    q = rng.normal(size=(n, 6)) * np.array([1.0, 0.8, 1.0, 0.8, 3.0, 1.0])
    q[:, 5] = rng.uniform(-omega_max, omega_max, n)
    return q


def close(a: np.ndarray, b: np.ndarray) -> bool:
    scale = max(1.0, float(np.max(np.abs(b))))
    return bool(np.max(np.abs(a - b)) <= SUM_TOL * scale)


def test_the_paper_ring_is_the_coefficients_under_equation_6():
    co = PAPER.coefficients()
    model = base_model(PAPER)
    assert np.array_equal(model.P, np.diag([co.A11, co.A22, co.A33]))
    assert np.array_equal(model.K, [co.K11, co.K22, co.K33]) and model.u_max == co.u_max
    assert model.omega_bar == co.omega_bar and model.structure == "paper" and not model.coupled


def test_the_paper_ring_accelerations_are_equations_1_to_6(rng):
    model, co = base_model(PAPER), PAPER.coefficients()
    for q, u in zip(states(rng, 50), rng.uniform(-6, 6, (50, 4)), strict=True):
        assert close(model.accelerations(q, q[[1, 3, 5]], u), robot_derivative(q, u, co)[[1, 3, 5]])


def test_the_paper_ring_error_model_is_13_exactly(rng):
    model, co = base_model(PAPER), PAPER.coefficients()
    q = states(rng, 20)
    th = lpv_scheduling(q, model)
    assert np.array_equal(th, scheduling_parameters(q, co))
    A, B = lpv_matrices(th, model)
    A13, B13 = error_matrices(th, co)
    assert np.allclose(A, A13, rtol=0, atol=SUM_TOL * np.max(np.abs(A13)))
    assert np.allclose(B, B13, rtol=0, atol=SUM_TOL * np.max(np.abs(B13)))
    box, box13 = lpv_box(model), theta_box(co)
    assert lpv_coordinates(model) == (0, 1, 2)
    assert np.allclose(box.lower, box13.lower, rtol=1e-12) and np.allclose(box.upper, box13.upper, rtol=1e-12)


@pytest.mark.parametrize("structure", ["rigid", "paper"])
@pytest.mark.parametrize("name", sorted(BASES))
def test_any_base_is_the_mechanics(rng, name, structure):
    """``BaseModel.accelerations`` and the quasi-LPV form ``A(theta(q)) q + B(theta) u + coulomb(q)`` are both
    the rigid-body model of the wheels' forces, at random states and voltages."""
    params = robot(name, structure)
    model = base_model(params)
    n = params.n_wheels
    assert model.n_wheels == n and model.structure == structure
    for q, u in zip(states(rng, 40), rng.uniform(-6, 6, (40, n)), strict=True):
        f = dynamics(params, q, u)
        assert close(model.accelerations(q, q[[1, 3, 5]], u), f[[1, 3, 5]])
        A, B = lpv_matrices(lpv_scheduling(q, model), model)
        coulomb = np.zeros(6)
        coulomb[[1, 3, 5]] = model.coulomb(q)
        assert close(A @ q + B @ u + coulomb, f)


def test_unequal_angles_couple_translation_and_rotation_and_equal_ones_do_not():
    """The back-EMF ``G diag(k_e) G^T`` has translation-rotation entries ``rho (-sum sin a, sum cos a)``: zero for
    three wheels at 120 deg, not for the RoboCup angles."""
    assert not base_model(robot("three", "rigid")).coupled
    robocup = base_model(robot("robocup", "rigid"))
    assert robocup.coupled
    a = np.radians(ROBOCUP["ring"]["angles_deg"])
    rho, params = ROBOCUP["ring"]["radius"], robot("robocup", "rigid")
    k_e = (params.Kt * params.l / params.r) ** 2 / params.R
    expected = k_e * rho * np.array([-np.sum(np.sin(a)), np.sum(np.cos(a))])
    assert np.allclose(-robocup.P[:2, 2] * params.M, expected, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(BASES))
def test_the_box_holds_every_state_the_bound_allows(rng, name):
    """Each scheduling variable of every state with ``|omega| <= omega_bar`` lies in the box, on the box's axes;
    the axes left out are constant (or equal, ``th3 = th2`` for the rigid structure), so ``lpv_full`` of the
    projected point gives the state's own matrix."""
    for structure in ("rigid", "paper"):
        model = base_model(robot(name, structure))
        box, axes = lpv_box(model), lpv_coordinates(model)
        q = states(rng, 400, omega_max=model.omega_bar)
        th = lpv_scheduling(q, model)
        point = th[:, axes]
        tol = 1e-12 * np.maximum(1.0, np.abs(box.upper))
        assert np.all(point >= box.lower - tol) and np.all(point <= box.upper + tol)
        assert np.allclose(lpv_state_matrix(lpv_full(point, model), model), lpv_state_matrix(th, model), atol=1e-12)
        if structure == "rigid":
            assert 2 not in axes  # no omega: the rigid polytope has fewer vertices than the paper's


def test_the_rigid_polytope_is_smaller_than_the_papers():
    for name in sorted(BASES):
        rigid, paper = (base_model(robot(name, s)) for s in ("rigid", "paper"))
        assert len(lpv_coordinates(rigid)) < len(lpv_coordinates(paper))


def test_the_angular_speed_bound_is_the_steady_state_under_the_largest_torque():
    """Three wheels at 120 deg: rotation is decoupled, and the largest torque (every wheel at ``u_max`` with its
    torque's sign) spins the robot up to the root of ``omega' = 0`` of the mechanics, which is ``omega_bar``."""
    params = robot("three", "rigid")
    model = base_model(params)
    u = params.u_max * np.sign(model.Bb[2])

    def spin(w: float) -> float:
        return float(dynamics(params, np.array([0, 0, 0, 0, 0, w]), u)[5])

    steady = brentq(spin, 1e-6, 1e4, xtol=1e-14, rtol=1e-14)
    assert model.omega_bar == pytest.approx(steady, rel=1e-10)
