"""The least-norm feedforward (23)-(26) of any base: the voltages of smallest norm that give the reference its
desired accelerations. Oracles: the paper's own (23)-(26) on its ring; the general model
(:func:`omnilpv.robot.dynamics`) driven by them reproduces the desired accelerations exactly; with more than three
wheels the voltages are orthogonal to every voltage that moves nothing (the least-norm condition)."""

from __future__ import annotations

import numpy as np
import pytest
from test_base_model import BASES, BODY, SUM_TOL

import omnilpv
from omnilpv.robot import RobotParams
from omnilpv.robot.dynamics import dynamics
from omnilpv.robot.model import base_model
from omnilpv.robot.reference import feedforward_batch

SIX = {"ring": {"angles_deg": [0.0, 60.0, 120.0, 180.0, 240.0, 300.0], "radius": 0.12}}


def path_states(n: int = 200):
    t = np.linspace(0.0, 20.0, n)
    p, dp, ddp = omnilpv.Circle(radius=2.0, period=20.0).evaluate(t)
    q = np.stack([p[0], dp[0], p[1], dp[1], p[2], dp[2]])
    return q, np.asarray(dp), np.asarray(ddp)


def test_the_paper_ring_gives_equations_23_to_26():
    params = RobotParams.paper()
    q, dp, ddp = path_states()
    general = base_model(params).feedforward(q, dp, ddp)
    paper = feedforward_batch(q.T, dp.T, ddp.T, params.coefficients()).T
    assert np.allclose(general, paper, rtol=0, atol=SUM_TOL * np.max(np.abs(paper)))


@pytest.mark.parametrize("name", ["three", "robocup", "mecanum", "six"])
@pytest.mark.parametrize("structure", ["rigid", "paper"])
def test_the_robot_driven_by_them_has_the_desired_accelerations(name, structure):
    params = RobotParams.from_mapping({**BODY, **(SIX if name == "six" else BASES[name]), "structure": structure})
    model = base_model(params)
    q, dp, ddp = path_states()
    u = model.feedforward(q, dp, ddp)
    assert u.shape == (params.n_wheels, q.shape[1])
    achieved = dynamics(params, q.T, u.T)[:, [1, 3, 5]].T
    assert np.allclose(achieved, ddp, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(u)))))
    if params.n_wheels > 3:  # least norm: orthogonal to the null space of the input matrix at each heading
        for k in range(0, q.shape[1], 37):
            A_ref = model.world_input_matrix(q[4, k])
            null = np.linalg.svd(A_ref)[2][3:]
            assert np.allclose(null @ u[:, k], 0.0, atol=1e-10 * max(1.0, float(np.linalg.norm(u[:, k]))))
