"""The LPV observer: its certificate, what the certificate implies, and its re-check on load.

What is asserted is what the certificate proves: every frozen ``A(theta) - L(theta) C`` of the box has its
poles left of ``-sigma``; and with ``V = e^T P e`` decreasing at ``2 sigma`` along the error dynamics, the
error of a robot without Coulomb friction (where those dynamics are exact) obeys
``||e(t)|| <= sqrt(cond X) exp(-sigma t) ||e(0)||``, checked on a closed-loop run from a wrong estimate.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

import omnilpv
from omnilpv.errors import CertificateError, ConfigError
from omnilpv.estimation import Gyro, LPVObserver, PoseSensor, SensorSuite
from omnilpv.robot import RobotParams

PAPER = RobotParams.paper()


@pytest.fixture(scope="module")
def observer() -> LPVObserver:
    return LPVObserver(PAPER, sigma=2.0)


def test_every_frozen_error_matrix_keeps_the_rate(observer, rng):
    q = rng.normal(size=(400, 6)) * np.array([1.0, 1.0, 1.0, 1.0, 3.0, 1.0])
    q[:, 5] = rng.uniform(-observer.omega_max, observer.omega_max, 400)
    worst = max(float(np.max(np.linalg.eigvals(observer.error_matrix(x)).real)) for x in q)
    assert worst < -observer.sigma
    assert float(np.max(np.linalg.norm(observer.L, ord=2, axis=(1, 2)))) <= observer.gain_bound * (1 + 1e-6)


class WrongStart(LPVObserver):
    """The observer started off the true state by ``offset``."""

    offset = np.array([0.05, -0.1, -0.04, 0.08, 0.02, 0.0])

    def reset(self, q0, *, rate):
        super().reset(np.asarray(q0) + self.offset, rate=rate)


def test_the_error_decays_within_the_certified_envelope(paper_design):
    """No Coulomb friction (so the error dynamics are exactly the certified LPV ones), exact pose and gyro at
    every sample: from a wrong start the error stays under ``sqrt(cond X) exp(-sigma t) ||e(0)||``, up to the
    O(h^4) of the integration."""
    smooth = RobotParams(**{**PAPER.to_dict(), "Cv": 0.0, "Cvn": 0.0, "Cw": 0.0})
    obs = WrongStart(smooth, sigma=2.0)
    sensors = SensorSuite(
        gyro=Gyro(noise_density=0.0, bias_random_walk=0.0, initial_bias_std=0.0, scale_error=0.0),
        pose=PoseSensor(rate=1000.0, latency=0.0, position_noise=0.0, heading_noise=0.0),
    )
    run = omnilpv.simulate(
        paper_design, omnilpv.Circle(), duration=2.0, plant=smooth, sensors=sensors, estimator=obs, rate=1000.0
    )
    error = np.linalg.norm(run.q_hat - run.q, axis=1)
    e0 = float(np.linalg.norm(WrongStart.offset))
    assert error[0] == pytest.approx(e0)
    envelope = obs.overshoot * np.exp(-obs.sigma * run.t) * e0 + 1e-9
    assert np.all(error <= envelope), float(np.max(error / envelope))
    assert error[-1] < 1e-3 * e0  # and it does converge
    assert obs.outside == 0


def test_the_certificate_is_checked_again_on_load(observer):
    doc = observer.to_dict()
    again = LPVObserver.from_dict(doc)
    assert np.array_equal(again.L, observer.L) and again.sigma == observer.sigma
    bad = copy.deepcopy(doc)
    bad["dual_gains"] = (-np.array(doc["dual_gains"])).tolist()  # the gains' sign flipped: unstable
    with pytest.raises(CertificateError, match="observer"):
        LPVObserver.from_dict(bad)
    faster = dict(doc, sigma=50.0)  # a claim the stored solution does not prove
    with pytest.raises(CertificateError, match="observer refused"):
        LPVObserver.from_dict(faster)
    lighter = dict(doc, robot={**doc["robot"], "M": 2 * doc["robot"]["M"]})  # another robot's vertex systems
    with pytest.raises(CertificateError):
        LPVObserver.from_dict(lighter)
    for broken, match in (
        ({k: v for k, v in doc.items() if k != "X"}, "expected the keys"),
        (dict(doc, X=[[1.0]]), "X must be 6x6"),
        (dict(doc, X="identity"), "arrays of numbers|X must be"),
        (dict(doc, sigma=-1.0), "sigma"),
    ):
        with pytest.raises((ConfigError, CertificateError), match=match):
            LPVObserver.from_dict(broken)


def test_the_rigid_structure_is_certified_for_every_spin(rng):
    rigid = RobotParams.from_mapping({**PAPER.to_dict(), "structure": "rigid"})
    obs = LPVObserver(rigid, sigma=2.0, omega_max=0.0)
    q = rng.normal(size=(100, 6))
    q[:, 5] = rng.uniform(-30.0, 30.0, 100)  # beyond any omega_max: the rigid A has no omega in it
    assert max(float(np.max(np.linalg.eigvals(obs.error_matrix(x)).real)) for x in q) < -2.0


def test_bad_observer_options_and_measurements_are_refused(observer):
    with pytest.raises(ConfigError, match="sigma"):
        LPVObserver(PAPER, sigma=0.0)
    with pytest.raises(ConfigError, match="omega_max"):
        LPVObserver(PAPER, omega_max=math.inf)
    observer.reset(np.zeros(6), rate=1000.0)
    with pytest.raises(ConfigError, match="reads 'pose' and 'gyro'"):
        observer.update(0.0, np.zeros(4), {"encoder_counts": np.zeros(4)})
    with pytest.raises(ConfigError, match="u_applied"):
        observer.update(0.0, np.zeros(3), {"pose": np.zeros(3), "gyro": np.zeros(1)})
    with pytest.raises(ConfigError, match="non-finite gyro"):
        observer.update(0.0, np.zeros(4), {"pose": np.zeros(3), "gyro": np.array([math.nan])})
