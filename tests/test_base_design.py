"""The LMI design of any base: vertex gains for N wheels, the independent certificate, and the frozen poles of
the true scheduled system at random states, for three-wheel and mecanum bases.

The frozen check is the definition of what the design promises (every frozen closed loop
``A(theta(q)) + B(theta) K(theta(q))`` has its poles left of ``-sigma``), evaluated at states the design
never saw, with the matrices of the quasi-LPV form that ``test_base_model.py`` checks against the mechanics.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_base_model import robot

from omnilpv.lpv import CirclePartition, LMIRegion, certify, synthesize
from omnilpv.robot.errormodel import lpv_box, lpv_coordinates, lpv_matrices, lpv_scheduling, lpv_system
from omnilpv.robot.model import base_model

PARTITION = CirclePartition.sectors_of(4)
GAIN_BOUND = 200.0


def frozen_abscissa(model, box, gains, q):
    """The largest real part of the frozen closed-loop poles at the robot states ``q``."""
    th = lpv_scheduling(q, model)
    A, B = lpv_matrices(th, model)
    axes = lpv_coordinates(model)
    worst = -np.inf
    for k in range(q.shape[0]):
        region = PARTITION.region_of(float(q[k, 4]))
        gamma = box.coordinates(th[k, list(axes)], clip=False)
        K = np.tensordot(gamma, gains[region], axes=1)
        worst = max(worst, float(np.max(np.linalg.eigvals(A[k] + B[k] @ K).real)))
    return worst


@pytest.mark.parametrize(
    ("name", "structure", "sigma"),
    [("three", "rigid", 1.0), ("mecanum", "rigid", 1.0), ("three", "paper", 0.1)],
)
def test_any_base_gets_certified_gains_whose_frozen_poles_keep_the_rate(rng, name, structure, sigma):
    params = robot(name, structure)
    model = base_model(params)
    box = lpv_box(model)
    system = lpv_system(model, box, PARTITION)
    region = LMIRegion.halfplane(sigma)
    fb = synthesize(system, region, objective="feasibility", gain_bound=GAIN_BOUND)
    assert all(K.shape == (box.n_vertices, params.n_wheels, 6) for K in fb.gains)
    assert fb.gain_bound <= GAIN_BOUND * (1 + 1e-6)
    certify(system, region, fb.X, fb.gains)  # the independent check of the vertex LMIs; raises on a failure
    q = rng.normal(size=(300, 6)) * np.array([1.0, 0.8, 1.0, 0.8, 3.0, 1.0])
    q[:, 5] = rng.uniform(-model.omega_bar, model.omega_bar, 300)
    assert frozen_abscissa(model, box, fb.gains, q) < -sigma * (1 - 1e-9)
