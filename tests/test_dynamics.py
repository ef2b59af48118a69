"""The general model of an omnidirectional base against the paper's equations and against the mechanics.

Every expected value here comes from the geometry or the equations: the paper's (1)-(6) as the project
implements them term by term (``robot_derivative``), the non-slip condition of a roller, frame invariance,
and closed forms of ``G G^T`` for rings of wheels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omnilpv.errors import ConfigError
from omnilpv.robot import RobotParams
from omnilpv.robot.dynamics import dynamics, wheel_coefficients
from omnilpv.robot.geometry import Wheel, WheelLayout
from omnilpv.robot.model import robot_derivative

PAPER = RobotParams.paper()
#: Friction the same in every body direction: viscous only (per-axis Coulomb terms are not rotation invariant).
ISOTROPIC = RobotParams(**{**PAPER.to_dict(), "Bvn": PAPER.Bv, "Cv": 0.0, "Cvn": 0.0})
#: Relative agreement of two orders of the same few-term sums: a few ulps of the largest term.
SUM_TOL = 64 * np.finfo(float).eps


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 6)) * np.array([1.0, 0.8, 1.0, 0.8, 3.0, 4.0])
    return q


def rotation(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def test_the_paper_ring_through_the_general_code_is_equations_1_to_6(rng):
    q = random_states(rng, 200)
    u = rng.uniform(-12, 12, size=(200, 4))
    co = PAPER.coefficients()
    want = np.array([robot_derivative(qk, uk, co) for qk, uk in zip(q, u, strict=True)])
    got = dynamics(PAPER, q, u)
    scale = np.abs(want).max(axis=0) + 1.0
    assert np.all(np.abs(got - want) <= 1e-12 * scale)


def test_vectorised_over_leading_axes(rng):
    q = random_states(rng, 12).reshape(3, 4, 6)
    u = rng.uniform(-12, 12, size=(3, 4, 4))
    got = dynamics(PAPER, q, u, structure="rigid")
    assert got.shape == (3, 4, 6)
    for i in range(3):
        for j in range(4):
            one = dynamics(PAPER, q[i, j], u[i, j], structure="rigid")
            # the same sums, in the order a matrix product of another shape takes: a few ulps apart
            np.testing.assert_allclose(got[i, j], one, rtol=SUM_TOL, atol=SUM_TOL)


def test_rigid_and_paper_differ_exactly_by_the_omega_v_terms(rng):
    layout = WheelLayout.ring([30.0, 150.0, 270.0], 0.1)
    q = random_states(rng, 100)
    u = rng.uniform(-12, 12, size=(100, 3))
    diff = dynamics(PAPER, q, u, layout=layout, structure="paper") - dynamics(
        PAPER, q, u, layout=layout, structure="rigid"
    )
    want = np.zeros_like(diff)
    want[:, 1] = -q[:, 5] * q[:, 3]
    want[:, 3] = q[:, 5] * q[:, 1]
    np.testing.assert_allclose(diff, want, rtol=0, atol=SUM_TOL * (np.abs(q).max() ** 2 + 100))


@pytest.mark.parametrize("layout", [WheelLayout.ring([0, 120, 240], 0.1), WheelLayout.ring([60, 129, 231, 300], 0.08)])
def test_the_rigid_model_is_frame_invariant(rng, layout):
    """Turning the world by alpha turns positions, velocities and accelerations by alpha (Newton's law)."""
    q = random_states(rng, 50)
    u = rng.uniform(-12, 12, size=(50, layout.n_wheels))
    for alpha in (0.3, -2.1):
        Rot = rotation(alpha)
        turned = q.copy()
        turned[:, [0, 2]] = q[:, [0, 2]] @ Rot.T
        turned[:, [1, 3]] = q[:, [1, 3]] @ Rot.T
        turned[:, 4] = q[:, 4] + alpha
        f, g = (
            dynamics(PAPER, q, u, layout=layout, structure="rigid"),
            dynamics(PAPER, turned, u, layout=layout, structure="rigid"),
        )
        np.testing.assert_allclose(g[:, [1, 3]], f[:, [1, 3]] @ Rot.T, rtol=0, atol=1e-11)
        np.testing.assert_allclose(g[:, 5], f[:, 5], rtol=0, atol=1e-11)


def test_rotating_a_ring_by_alpha_rotates_its_dynamics(rng):
    """With friction the same along both body axes, a ring turned by alpha on the body is the robot turned by alpha."""
    ring = WheelLayout.ring([10.0, 100.0, 230.0], 0.12)
    q = random_states(rng, 50)
    u = rng.uniform(-12, 12, size=(50, 3))
    for alpha in (25.0, -140.0):
        turned = q.copy()
        turned[:, 4] += math.radians(alpha)
        np.testing.assert_allclose(
            dynamics(ISOTROPIC, q, u, layout=ring.rotated(alpha), structure="rigid"),
            dynamics(ISOTROPIC, turned, u, layout=ring, structure="rigid"),
            rtol=0,
            atol=1e-10,
        )


@pytest.mark.parametrize("free_deg", [90.0, 45.0, -45.0, 60.0])
def test_the_rim_speed_is_what_the_rollers_allow(rng, free_deg):
    """The contact point's velocity minus the rim's motion lies along the free-rolling direction (no slip across it)."""
    w = Wheel(x=0.07, y=-0.05, drive_deg=33.0, free_deg=free_deg)
    for _ in range(20):
        nu = rng.normal(size=3)
        v_contact = nu[:2] + nu[2] * np.array([-w.y, w.x])
        rim = w.rim_row @ nu
        slip = v_contact - rim * w.drive
        a = math.radians(w.drive_deg + free_deg)
        free = np.array([math.cos(a), math.sin(a)])
        assert abs(slip @ np.array([-free[1], free[0]])) < 1e-12 * (1 + np.abs(nu).sum())


def test_back_emf_of_a_ring_is_its_closed_form():
    """Ring wheels drive along the tangent: g_j = (-sin a_j, cos a_j, rho); G G^T couples translation and rotation
    by rho * (-sum sin a_j, sum cos a_j), zero only for balanced angles."""
    rho = 0.08
    angles = np.radians([60.0, 129.0, 231.0, 300.0])
    G = WheelLayout.ring(np.degrees(angles).tolist(), rho).G
    want = np.array(
        [
            [np.sum(np.sin(angles) ** 2), -np.sum(np.sin(angles) * np.cos(angles)), -rho * np.sum(np.sin(angles))],
            [-np.sum(np.sin(angles) * np.cos(angles)), np.sum(np.cos(angles) ** 2), rho * np.sum(np.cos(angles))],
            [-rho * np.sum(np.sin(angles)), rho * np.sum(np.cos(angles)), 4 * rho**2],
        ]
    )
    np.testing.assert_allclose(G @ G.T, want, atol=1e-15)
    assert abs((G @ G.T)[1, 2]) > 1e-3  # the RoboCup-like layout couples vy and omega
    paper = WheelLayout.paper(PAPER.d).G
    np.testing.assert_allclose(paper @ paper.T, np.diag([2.0, 2.0, 4 * PAPER.d**2]), atol=1e-15)


def test_a_wheel_of_its_own_changes_only_its_own_terms():
    base = WheelLayout.paper(PAPER.d)
    own = WheelLayout(base.wheels[:1] + (Wheel(**{**base.wheels[1].__dict__, "R": 2 * PAPER.R}),) + base.wheels[2:])
    k_u, k_e = wheel_coefficients(PAPER, own)
    k_u0, k_e0 = wheel_coefficients(PAPER, base)
    np.testing.assert_allclose(k_u, k_u0 * np.array([1, 0.5, 1, 1]))
    np.testing.assert_allclose(k_e, k_e0 * np.array([1, 0.5, 1, 1]))


def test_a_mecanum_base_driven_sideways_moves_sideways():
    """Four mecanum wheels (rollers at +-45 deg, all driving forward): the voltages (+, -, +, -) in the X pattern
    make a pure sideways force: no forward force, no torque."""
    a, b = 0.1, 0.12
    layout = WheelLayout(
        (
            Wheel(x=a, y=b, drive_deg=0.0, free_deg=45.0),
            Wheel(x=a, y=-b, drive_deg=0.0, free_deg=-45.0),
            Wheel(x=-a, y=b, drive_deg=0.0, free_deg=-45.0),
            Wheel(x=-a, y=-b, drive_deg=0.0, free_deg=45.0),
        )
    )
    G = layout.G
    force = G @ np.array([-1.0, 1.0, 1.0, -1.0])
    assert abs(force[0]) < 1e-12 and abs(force[2]) < 1e-12 and abs(force[1]) > 1
    q = np.zeros(6)
    f = dynamics(PAPER, q, 6 * np.array([-1.0, 1.0, 1.0, -1.0]), layout=layout, structure="rigid")
    assert abs(f[1]) < 1e-12 and abs(f[5]) < 1e-12 and abs(f[3]) > 0.1


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: WheelLayout.ring([0, 180], 0.1), "3 to 8 wheels"),
        (lambda: WheelLayout.ring(list(range(0, 360, 40)), 0.1), "3 to 8 wheels"),
        (lambda: WheelLayout.ring([0, float("nan"), 200], 0.1), r"angles_deg\[1\]"),
        (
            lambda: WheelLayout((Wheel(0.1, 0, 90), Wheel(0.1, 0, 0), Wheel(-0.1, 0, 270))),
            r"wheels\[1\].x, y: at the same place",
        ),
        (
            lambda: WheelLayout((Wheel(0.1, 0, 90), Wheel(0, 0.1, 180, free_deg=0.0), Wheel(-0.1, 0, 270))),
            r"wheels\[1\].free_deg",
        ),
        (
            lambda: WheelLayout((Wheel(0.1, 0, 0), Wheel(0, 0.1, 0), Wheel(-0.1, 0, 0))),
            "cannot produce every body twist",
        ),
        (
            lambda: WheelLayout.from_mapping({"ring": {"angles_deg": [0, 120, 240], "radius": 0.1}, "wheels": []}),
            "not both",
        ),
        (
            lambda: WheelLayout.from_mapping({"wheels": [{"x": 0.1, "y": 0, "drive_deg": "north"}] * 3}),
            r"wheels\[0\].drive_deg",
        ),
        (lambda: WheelLayout.from_mapping({"wheels": []}), "3 to 8 wheels"),
        (
            lambda: WheelLayout.from_mapping({"wheels": [{"x": 0.1, "y": 0, "drive_deg": 0, "R": -1}] * 3}),
            r"wheels\[0\].R",
        ),
    ],
)
def test_bad_layouts_name_the_wheel_and_field(build, match):
    with pytest.raises(ConfigError, match=match):
        build()


def test_a_layout_missing_a_direction_says_which():
    """Three wheels all driving along body x (omni rollers): nothing drives sideways."""
    with pytest.raises(ConfigError, match=r"\(vx, vy, omega\) ~ \(0, 1, 0\)"):
        WheelLayout((Wheel(0.1, 0.0, 0.0), Wheel(0.0, 0.1, 0.0), Wheel(-0.1, -0.1, 0.0)))


def test_bad_arguments_of_dynamics():
    with pytest.raises(ConfigError, match="structure"):
        dynamics(PAPER, np.zeros(6), np.zeros(4), structure="newton")
    with pytest.raises(ConfigError, match="4 voltages"):
        dynamics(PAPER, np.zeros(6), np.zeros(3))
