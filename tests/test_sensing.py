"""Sensors and estimators in the loop: the default pair reproduces the full-state loop bit for bit, the wheel
angles the loop integrates are the analytic ones on a constant-twist run, and what cannot run is refused by name."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import omnilpv
from omnilpv import ConfigError, Estimator, FullState, Passthrough, Sensors, WheelFault, simulate, simulate_batch
from omnilpv.robot.model import robot_derivative
from omnilpv.sim.kernels import NoiseStream

EPS = np.finfo(float).eps


class Recording(FullState):
    """Full-state sensors that keep every ``(t, wheel_angles)`` they are given."""

    def __init__(self, noise_std=None):
        super().__init__(noise_std)
        self.seen: list[tuple[float, np.ndarray]] = []

    def measure(self, t, q, wheel_angles):
        self.seen.append((t, np.array(wheel_angles)))
        return super().measure(t, q, wheel_angles)


class Late(Passthrough):
    """Passthrough that keeps the voltages it is given, to check they are those of the previous hold."""

    def __init__(self):
        self.u: list[np.ndarray] = []

    def update(self, t, u_applied, measurement):
        self.u.append(np.array(u_applied))
        return super().update(t, u_applied, measurement)


def test_the_defaults_are_the_protocols_and_exported():
    assert isinstance(FullState(), Sensors) and isinstance(Passthrough(), Estimator)
    assert omnilpv.sim.FullState is FullState and omnilpv.sim.Passthrough is Passthrough
    assert omnilpv.sim.Sensors is Sensors and omnilpv.sim.Estimator is Estimator


def test_full_state_and_passthrough_are_the_numpy_loop_bit_for_bit(paper_design):
    """Noise, delay, a fault and two substeps: the same states, voltages and reference, and ``q_hat`` is the
    measurement of the noise stream of the run's seed."""
    std, seed = np.array([1e-3, 2e-3, 1e-3, 2e-3, 5e-4, 1e-3]), 2**63 + 11
    kw = dict(
        duration=0.3,
        noise_std=std,
        seed=seed,
        delay=2,
        substeps=2,
        faults=[WheelFault(1, "effectiveness", gamma=0.5, time=0.1)],
        initial_state=np.array([0.1, 0.0, -0.1, 0.0, 0.05, 0.0]),
    )
    plain = simulate(paper_design, engine="numpy", **kw)
    est = Late()
    sensed = simulate(paper_design, sensors=FullState(), estimator=est, **kw)
    assert sensed.engine == "numpy" and plain.q_hat is None
    for name in ("q", "qr", "u", "ur", "saturated"):
        np.testing.assert_array_equal(getattr(sensed, name), getattr(plain, name), err_msg=name)
    stream = NoiseStream(seed, std)
    np.testing.assert_array_equal(sensed.q_hat, np.array([stream.measure(q) for q in plain.q]))
    # the estimator is given what the plant received over the previous hold: zero first, then u[k - 1]
    np.testing.assert_array_equal(np.array(est.u), np.vstack([np.zeros(4), plain.u[:-1]]))
    # either one alone brings in the other's default
    alone = simulate(paper_design, estimator=Passthrough(), **kw)
    np.testing.assert_array_equal(alone.q, plain.q)


def test_a_batch_with_sensors_is_its_single_runs(paper_design):
    kw = dict(duration=0.1, noise_std=np.full(6, 1e-3))
    batch = simulate_batch(paper_design, n_runs=2, seed=5, sensors=FullState(), record_rate=1000.0, **kw)
    assert batch.q_hat.shape == (2, 101, 6)
    for r in range(2):
        one = simulate(paper_design, seed=5 + r, sensors=FullState(), **kw)
        np.testing.assert_array_equal(batch.q[r], one.q)
        np.testing.assert_array_equal(batch.q_hat[r], one.q_hat)
    assert simulate_batch(paper_design, n_runs=1, duration=0.05).q_hat is None


def _steady(params, voltages, axis):
    """The state at which the robot driven by constant ``voltages`` keeps its twist: the root, in the velocity
    component ``axis`` of q (3: vy, 5: omega), of that component's derivative, the others at rest."""
    co = params.coefficients()

    def accel(v):
        q = np.zeros(6)
        q[axis] = v
        return robot_derivative(q, voltages, co)[axis]

    v = brentq(accel, 1e-6, 1e3, xtol=1e-300, rtol=4 * EPS, maxiter=500)
    q = np.zeros(6)
    q[axis] = v
    return q


@pytest.mark.parametrize("case", ["spin", "slide"])
def test_wheel_angles_are_the_analytic_ones_on_a_constant_twist_run(paper_design, case):
    """Every wheel stuck at a constant voltage from t = 0 and the robot started at the twist those voltages
    keep: all four at u0 spin it in place (each rim speed ``d omega``); wheels 0 and 2 at +-u0, 1 and 3 at
    0 V, slide it along wheel 0's drive direction (rim speeds ``v, 0, -v, 0``: wheels 1 and 3 roll
    freely across it). The wheel angles are then ``rim speed * t / r``, whatever the controller commands.

    Bound: the rates are constant to rounding, so the RK4 sums are exact but for about 8 roundings of the
    angle per step, ``8 n eps max|phi|``, plus the steady state's own root to ``4 eps``."""
    params = paper_design.params
    u0 = 3.0
    if case == "spin":
        volts = np.full(4, u0)
        q0 = _steady(params, volts, 5)
        rim = np.full(4, params.d * q0[5])
    else:
        volts = np.array([u0, 0.0, -u0, 0.0])
        q0 = _steady(params, volts, 3)  # heading 0: wheel 0 drives along +y
        rim = np.array([q0[3], 0.0, -q0[3], 0.0])
    faults = [WheelFault(j, "stuck", voltage=float(volts[j])) for j in range(4)]
    sensors = Recording()
    duration, rate = 0.5, 1000.0
    res = simulate(paper_design, duration=duration, rate=rate, initial_state=q0, faults=faults, sensors=sensors)
    np.testing.assert_allclose(res.q[:, [1, 3, 5]], np.tile(q0[[1, 3, 5]], (res.t.size, 1)), rtol=1e-12, atol=1e-12)
    t = np.array([s[0] for s in sensors.seen])
    phi = np.array([s[1] for s in sensors.seen])
    np.testing.assert_array_equal(t, res.t)
    expected = np.outer(t, rim / params.r)
    n = t.size
    bound = 8 * n * EPS * np.max(np.abs(expected)) + 4 * EPS * np.max(np.abs(expected))
    assert np.max(np.abs(phi - expected)) <= bound, (np.max(np.abs(phi - expected)), bound)
    assert np.max(np.abs(expected)) > 1.0  # a wheel turned through more than a radian
    assert math.isclose(np.max(np.abs(phi[-1])), np.max(np.abs(rim)) * duration / params.r, rel_tol=1e-9)


def test_what_cannot_run_with_sensors_is_refused_by_name(paper_design):
    class Bad:
        pass

    class Wrong(Passthrough):
        def update(self, t, u_applied, measurement):
            return np.zeros(5)

    with pytest.raises(ConfigError, match="sensors must have"):
        simulate(paper_design, duration=0.05, sensors=Bad())
    with pytest.raises(ConfigError, match="estimator must have"):
        simulate(paper_design, duration=0.05, estimator=Bad())
    with pytest.raises(ConfigError, match="engine must be one of"):
        simulate(paper_design, duration=0.05, sensors=FullState(), engine="gpu")
    with pytest.raises(ConfigError, match="ftc"):
        from omnilpv.fault.ftc import FTC

        simulate(paper_design, duration=0.05, sensors=FullState(), ftc=FTC())
    with pytest.raises(ConfigError, match="noise_std"):
        simulate(paper_design, duration=0.05, sensors=FullState(np.zeros(6)), noise_std=np.full(6, 1e-3))
    with pytest.raises(ConfigError, match="q_hat"):
        simulate(paper_design, duration=0.05, estimator=Wrong())
    with pytest.raises(ConfigError, match="noise_std"):
        FullState([1.0, -1.0, 0, 0, 0, 0])
