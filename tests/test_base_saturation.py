"""Saturation-aware designs of a base of its own: a budget per wheel, certified sets, and what the robot does there.

The certificate's promise, checked on the robot rather than on the LMIs: from anywhere on the boundary of the
certified set ``E = {e^T X^-1 e <= 1}`` the error never leaves ``E`` and decays at the design's rate, and with
``mode="avoid"`` no wheel ever saturates. The runs are the base's compiled loop, whose plant is
:func:`omnilpv.robot.dynamics` (the model every engine is tested against), not the quasi-LPV model the LMIs saw.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from test_design_file_attacks import rebuild_checksum
from test_saturation import assert_governed_run_stays_in_its_set

import omnilpv
from omnilpv.control.saturation import saturation_design, voltage_budget
from omnilpv.errors import CertificateError, DesignFileError
from omnilpv.robot import dynamics
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def three_wheel():
    return Experiment.from_toml(EXAMPLES / "three_wheel.toml")


#: The example's circle with its heading turned by 0.5 rad: on the paper's heading the front velocity stays at zero,
#: where the Coulomb sign flips within a sample and the plant's friction is not the one the controller cancelled;
#: here the velocities' signs never change, so the error model is exact but for the sampled hold.
CIRCLE = omnilpv.Circle(radius=1.0, period=20.0, heading_offset=0.5)


@pytest.fixture(scope="module")
def designs(three_wheel):
    params, sigma = three_wheel.params, three_wheel.sigma
    return {mode: saturation_design(params, CIRCLE, mode=mode, sigma=sigma) for mode in ("avoid", "allow")}


def accelerations(params, theta, v):
    """``(vx', vy', omega')`` of :func:`omnilpv.robot.dynamics` at heading ``theta``, world velocities ``v`` and no
    voltage."""
    return dynamics(params, np.array([0.0, v[0], 0.0, v[1], theta, v[2]]), np.zeros(params.n_wheels))[[1, 3, 5]]


def feedforward_by_the_dynamics(params, theta, dp, ddp, direction):
    """The voltages of least norm that give the robot the path's accelerations ``ddp`` at its rates ``dp``, with the
    Coulomb friction of a robot moving along ``direction``, from :func:`omnilpv.robot.dynamics` alone. The rigid
    body's world-frame accelerations are ``V v + C(sign) + B(theta) u``, linear in the velocity but for the Coulomb
    term, which only the signs set; so ``V dp = a(2 dp) - a(dp)``, ``C = 2 a(eps d) - a(2 eps d)``, and ``B``'s
    columns are the response to each wheel's volt."""
    n = params.n_wheels
    viscous = accelerations(params, theta, 2.0 * dp) - accelerations(params, theta, dp)
    eps = 1e-3 * np.asarray(direction)
    coulomb = 2.0 * accelerations(params, theta, eps) - accelerations(params, theta, 2.0 * eps)
    q = np.array([0.0, 0.0, 0.0, 0.0, theta, 0.0])
    rest = dynamics(params, q, np.zeros(n))[[1, 3, 5]]
    B = np.stack([dynamics(params, q, np.eye(n)[j])[[1, 3, 5]] - rest for j in range(n)], axis=1)
    return np.linalg.lstsq(B, ddp - viscous - coulomb, rcond=None)[0]


def test_the_budget_of_three_wheels_is_what_the_dynamics_leave_to_the_feedback(three_wheel):
    """On the circle, with no spread: each wheel's budget is ``u_max`` less the largest voltage the dynamics need to
    follow the path, over every sign of the robot's front and normal velocities (and of its spin where the path
    does not turn), which choose the Coulomb terms."""
    params, circle = three_wheel.params, three_wheel.trajectory
    # every 400th of the budget's own samples: on this circle the path is the same in the robot's frame all the way
    # round (constant speed and turn), so any sample holds the worst case
    t = np.linspace(0.0, 20.0, 4001)[::400]
    p, dp, ddp = circle.evaluate(t)
    worst = np.zeros(params.n_wheels)
    for k in range(t.size):
        th = p[2, k]
        c, s = np.cos(th), np.sin(th)
        for sf in (1.0, -1.0):
            for sn in (1.0, -1.0):
                for sw in (1.0, -1.0):
                    spin = np.sign(dp[2, k]) if abs(dp[2, k]) >= 1e-9 else sw
                    direction = (sf * c - sn * s, sf * s + sn * c, spin)
                    u = feedforward_by_the_dynamics(params, th, dp[:, k], ddp[:, k], direction)
                    worst = np.maximum(worst, np.abs(u))
    budget = voltage_budget(circle, params, duration=20.0, heading_spread=1e-12, omega_spread=1e-12)
    np.testing.assert_allclose(budget, params.u_max - worst, rtol=0.0, atol=1e-6)
    wider = voltage_budget(circle, params, duration=20.0, heading_spread=1.0, omega_spread=1.0)
    assert np.all(wider <= budget + 1e-9) and np.all(wider > 0)


@pytest.mark.parametrize("mode", ["avoid", "allow"])
def test_a_saturation_aware_design_of_three_wheels_is_certified_and_reloads(designs, mode):
    d = designs[mode]
    info = copy.deepcopy(d.extra["saturation"])
    assert d.certificate.passed and d.objective == f"saturation_{mode}" and d.gains.shape[2] == 3
    assert len(info["headroom_V"]) == 3 and info["certificate"]["max_input_use"] < 1.0
    if mode == "avoid":
        h = np.asarray(info["headroom_V"])
        use = np.einsum("rijn,nk,rijk->rij", d.gains, d.X, d.gains)  # max over E of |K_j e| is sqrt(K_j X K_j^T)
        assert np.all(use < h[None, None, :] ** 2)
    else:
        assert np.asarray(info["S"]).shape == (3,) and info["certificate"]["max_eig_sector_lmi"] < 0
    ext = np.sqrt(np.diag(d.X))
    assert ext[4] < info["heading_spread_rad"] and ext[5] < info["omega_spread_rad_s"]
    again = omnilpv.Design.from_dict(json.loads(json.dumps(d.to_dict())))  # through JSON, re-certified
    assert np.array_equal(again.gains, d.gains) and again.extra["saturation"]["box_scale"] == info["box_scale"]
    edited = d.to_dict()
    edited["saturation"]["headroom_V"][2] *= 1.5
    with pytest.raises(CertificateError, match="stored headroom .* is not what its trajectory leaves"):
        omnilpv.Design.from_dict(rebuild_checksum(edited))
    four = d.to_dict()
    four["saturation"]["headroom_V"] = four["saturation"]["headroom_V"] + [1.0]
    with pytest.raises(DesignFileError, match=r"saturation\.headroom_V must have shape \(3,\), got \(4,\)"):
        omnilpv.Design.from_dict(rebuild_checksum(four))
    assert d.extra["saturation"]["headroom_V"] == info["headroom_V"] == again.extra["saturation"]["headroom_V"]
    robust = d.to_dict()
    robust["saturation"]["uncertainty"] = {"widths": {"M": 0.1}}  # a robust subsection grafted on, with no proof
    robust["objective"] = f"robust_saturation_{mode}"  # and the objective that goes with it
    robust.pop("spec"), robust.pop("spec_sha256")  # the readers' copy of the inputs, dropped as an editor would
    with pytest.raises(DesignFileError, match=r"saturation\.(uncertainty lacks the field|S must have shape \(6, 3\))"):
        omnilpv.Design.from_dict(rebuild_checksum(robust))


@pytest.mark.parametrize("mode", ["avoid", "allow"])
def test_from_the_boundary_of_its_set_a_three_wheel_robot_stays_in_it(designs, mode, rng):
    d, circle = designs[mode], CIRCLE
    L = np.linalg.cholesky(d.X)
    z = rng.normal(size=(16, 6))
    e0 = (L @ (z / np.linalg.norm(z, axis=1, keepdims=True)).T).T  # V(e0) = 1
    starts = np.vstack([circle.initial_reference_state() - e0, circle.initial_reference_state()])  # last: on it
    batch = omnilpv.simulate_batch(d, circle, initial_state=starts, duration=20.0, record_rate=20.0)
    assert batch.engine == "compiled" and np.all(batch.status == 0)
    X_inv = np.linalg.inv(d.X)
    e = batch.qr - batch.q
    V = np.einsum("rki,ij,rkj->rk", e, X_inv, e)
    assert np.all(V <= 1.0 + 1e-3)  # the error never leaves E
    # sqrt(V) decays at least like exp(-sigma t) from V(e0) = 1 (a little room for the sampled loop), up to the
    # floor the sampled loop leaves from no initial error at all (the triangle inequality in the X^-1 norm)
    floor = float(np.sqrt(np.max(V[-1])))  # measured 2.6e-5
    assert 0.0 < floor < 1e-3
    bound = 1.025 * np.exp(-d.sigma * batch.t) + floor  # measured: at most 1.019 exp(-sigma t)
    assert np.all(np.sqrt(V[:-1]) <= bound[None, :])
    if mode == "avoid":
        assert np.all(batch.metrics["time_in_saturation_s"] == 0.0)


def test_the_governor_starts_a_three_wheel_reference_inside_its_set(designs):
    """From a start the set does not hold, the reference governor joins the path so that the error stays in E
    and no wheel saturates, on a base of three wheels as on the paper's ring."""
    from omnilpv.control.governor import certified_set

    avoid = designs["avoid"]
    qd0 = CIRCLE.initial_reference_state()
    far = qd0 - 3.0 * np.sqrt(np.diag(avoid.X)) * np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # three extents away
    assert certified_set(avoid, CIRCLE, duration=20.0).value(qd0 - far) > 1.0  # the desired start is not certified
    assert_governed_run_stays_in_its_set(avoid, CIRCLE, far)


def test_the_cli_designs_a_saturation_aware_base(tmp_path):
    from omnilpv.cli import main

    config = tmp_path / "base.toml"
    text = (EXAMPLES / "three_wheel.toml").read_text().replace("[design]\n", '[design]\nsaturation = "avoid"\n')
    config.write_text(text)
    assert main(["design", "--config", str(config), "--out", str(tmp_path / "d.json")]) == 0
    loaded = omnilpv.Design.load(tmp_path / "d.json")
    assert loaded.objective == "saturation_avoid" and loaded.params.n_wheels == 3
