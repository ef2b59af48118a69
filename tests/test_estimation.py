"""State from encoders and a gyro: the extended Kalman filter is consistent, its gyro bias converges, and it closes
the Section 5 loop.

The truth here is simulated by the test itself: RK4 on :func:`omnilpv.robot.dynamics` (the rigid-body model
of the wheels' forces, checked against the paper's equations in ``test_dynamics.py``) with the wheel angles
integrated from the rim speeds ``G^T nu / r``. Consistency is the textbook one (Bar-Shalom, Li and
Kirubarajan, *Estimation with Applications to Tracking and Navigation*, Section 5.4): over ``B``
independent runs, ``B`` times the run-averaged NEES of an ``n``-state estimate is chi-square with ``n B``
degrees of freedom, and the same for the NIS of each update; the bands come from ``scipy.stats.chi2``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.estimation import (
    BatchEKF,
    ExtendedKalmanFilter,
    Gyro,
    PoseSensor,
    ProcessNoise,
    RobotModel,
    SensorSuite,
)
from omnilpv.robot import RobotParams
from omnilpv.robot.dynamics import dynamics
from omnilpv.sim import wrap_angle

PAPER = RobotParams.paper()
RATE = 1000.0
#: The prior of the initial state (x [m], vx [m/s], y, vy, theta [rad], omega [rad/s]) the runs are drawn from.
PRIOR_STD = np.array([0.01, 0.01, 0.01, 0.01, 0.01, 0.01])
#: Voltages held constant: the robot settles into a steady twist with every body velocity away from zero, so no
#: Coulomb sign flips (the one term the filter's Jacobian leaves out) during the runs.
U = np.array([3.0, 4.0, -1.0, 1.0])


def wheel_rates(params: RobotParams, q: np.ndarray) -> np.ndarray:
    c, s = np.cos(q[..., 4]), np.sin(q[..., 4])
    nu = np.stack([c * q[..., 1] + s * q[..., 3], -s * q[..., 1] + c * q[..., 3], q[..., 5]], axis=-1)
    return nu @ params.wheels.G / params.r


def truth_step(params: RobotParams, q: np.ndarray, phi: np.ndarray, u: np.ndarray, h: float):
    """One RK4 step of the state and the wheel angles (the same stages for both)."""

    def f(x):
        return np.concatenate([dynamics(params, x[..., :6], u), wheel_rates(params, x[..., :6])], axis=-1)

    x = np.concatenate([q, phi], axis=-1)
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[..., :6], x[..., 6:]


def steady_state() -> np.ndarray:
    q, phi = np.zeros(6), np.zeros(4)
    for _ in range(8000):
        q, phi = truth_step(PAPER, q, phi, U, 1e-3)
    return q


@pytest.fixture(scope="module")
def q_steady() -> np.ndarray:
    q = steady_state()
    c, s = math.cos(q[4]), math.sin(q[4])
    body = np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])
    assert np.all(np.abs(body) > 0.05)  # away from the Coulomb kinks
    q = q.copy()
    q[[0, 2, 4]] = 0.0
    return q


def batch_run(q_mean: np.ndarray, *, runs: int, duration: float, sensors: SensorSuite, seed: int):
    """``runs`` runs from the prior around ``q_mean``; the filter's estimates and covariances at every sample,
    with the true state and gyro bias."""
    rng = np.random.default_rng(seed)
    q = q_mean + PRIOR_STD * rng.standard_normal((runs, 6))
    phi = np.zeros((runs, 4))
    ekf = BatchEKF(
        RobotModel(PAPER, None, "paper"),
        sensors,
        process_noise=ProcessNoise(acceleration=0.0, angular_acceleration=0.0, wheel_slip=0.0),
        initial_std=PRIOR_STD,
        record=True,
    )
    ekf.reset(np.broadcast_to(q_mean, (runs, 6)), rate=RATE)
    sensors.reset_batch(q, seed=seed)
    n = int(round(duration * RATE))
    errors, covariances = [], []
    for k in range(n):
        t = k / RATE
        meas = sensors.measure_batch(t, q, phi)
        x = ekf.step(t, np.broadcast_to(U, (runs, 4)), meas)
        truth = np.concatenate([ekf.model.to_filter(q), sensors._run[0].gyro_bias[:, None]], axis=1)
        e = truth - ekf.x[:, :7]  # in the filter's own coordinates (x, y, theta, v_f, v_n, omega, b)
        e[:, 2] = wrap_angle(e[:, 2])
        errors.append(e)
        covariances.append(ekf.P[:, :7, :7].copy())
        assert np.allclose(x[:, :6], ekf.model.to_world(ekf.x[:, :6]))
        q, phi = truth_step(PAPER, q, phi, U, 1.0 / RATE)
    return np.array(errors), np.array(covariances), ekf


def band(dim: int, runs: int, level: float) -> tuple[float, float]:
    a = (1.0 - level) / 2.0
    return chi2.ppf(a, dim * runs) / runs, chi2.ppf(1.0 - a, dim * runs) / runs


@pytest.fixture(scope="module")
def consistency(q_steady):
    sensors = SensorSuite(gyro=Gyro(scale_error=0.0), pose=PoseSensor(latency=0.02))
    return batch_run(q_steady, runs=200, duration=1.0, sensors=sensors, seed=7)


def test_nees_stays_in_its_chi_square_band_over_200_runs(consistency):
    """The run-averaged NEES of the filter's ``(x, y, theta, v_f, v_n, omega, b)`` at 20 instants of the second
    half second: inside the 95 % band of
    chi-square(7 B) / B at 17 of them or more (a consistent filter is outside it one time in twenty: four or
    more of twenty happen with probability 1.6 %), and never outside the 99.9 % band.

    The first half second is left out, and measured in ``docs/theory/estimation.md``: there the NEES reaches
    1.4 times its mean, the twist and the gyro bias being overconfident while the encoders alone separate
    them, because a count's quantisation is correlated from sample to sample and the filter takes it as
    white noise of one count."""
    errors, P, _ = consistency
    runs = errors.shape[1]
    picks = np.linspace(int(0.5 * RATE), errors.shape[0] - 1, 20).astype(int)
    nees = np.array(
        [
            np.mean(np.einsum("bi,bi->b", e, np.linalg.solve(p, e[..., None])[..., 0]))
            for e, p in zip(errors[picks], P[picks], strict=True)
        ]
    )
    lo, hi = band(7, runs, 0.95)
    lo3, hi3 = band(7, runs, 0.999)
    inside = (nees >= lo) & (nees <= hi)
    assert np.sum(inside) >= 17, (nees, lo, hi)
    assert np.all((nees >= lo3) & (nees <= hi3)), (nees, lo3, hi3)


def test_nis_of_every_kind_of_update_stays_in_its_band(consistency):
    """The run-averaged NIS of the odometry updates (4 encoders and the gyro) and of the delayed pose updates of
    the second half second: inside the 95 % band of chi-square(m B) / B at 90 % of them or more."""
    _, _, ekf = consistency
    for kind, dim in (("odometry", 5), ("pose", 3)):
        updates = [i for i in ekf.innovations if i.kind == kind]
        assert updates and all(i.dim == dim for i in updates)
        runs = len(updates[0].nis)
        lo, hi = band(dim, runs, 0.95)
        means = np.array([np.nanmean(i.nis) for i in updates if i.t >= 0.5])
        assert np.mean((means >= lo) & (means <= hi)) >= 0.9, (kind, np.quantile(means, [0.05, 0.5, 0.95]), lo, hi)


def test_the_gyro_bias_converges(consistency):
    """From the turn-on spread (0.5 deg/s) the bias error shrinks by far more than ten times in a second, and
    the filter's own variance of it says the same."""
    errors, P, _ = consistency
    start, end = np.std(errors[0, :, 6]), np.std(errors[-1, :, 6])
    assert start > math.radians(0.3)
    assert end < start / 10.0
    assert math.sqrt(np.mean(P[-1, :, 6, 6])) < start / 10.0


def test_the_filter_closes_the_section5_loop(paper_design):
    """Encoders, the MEMS gyro and a 50 Hz pose with 20 ms latency in place of the full state: the loop still
    tracks, the estimate stays within a few pose-noise standard deviations of the truth, and no pose is lost."""
    sensors = SensorSuite.realistic()
    ekf = ExtendedKalmanFilter(PAPER, sensors)
    run = omnilpv.simulate(
        paper_design, omnilpv.Circle(radius=2.0, period=20.0), duration=2.0, rate=RATE, sensors=sensors, estimator=ekf
    )
    full = omnilpv.simulate(paper_design, omnilpv.Circle(radius=2.0, period=20.0), duration=2.0, rate=RATE)
    assert run.q_hat is not None and run.q_hat.shape == run.q.shape
    position = np.hypot(run.q_hat[:, 0] - run.q[:, 0], run.q_hat[:, 2] - run.q[:, 2])
    assert np.max(position[200:]) < 5 * sensors.pose.position_noise
    # the loop on the estimate follows the full-state loop to within the estimate's own error
    gap = np.hypot(run.q[-1, 0] - full.q[-1, 0], run.q[-1, 2] - full.q[-1, 2])
    assert gap < 10 * sensors.pose.position_noise
    assert ekf.dropped_poses == 0


def test_bad_filter_inputs_are_refused_by_name():
    with pytest.raises(ConfigError, match="initial_std"):
        BatchEKF(RobotModel(PAPER), SensorSuite(), initial_std=(1.0, 2.0))
    with pytest.raises(ConfigError, match="process_noise.acceleration"):
        ProcessNoise(acceleration=-1.0)
    ekf = ExtendedKalmanFilter(PAPER)
    with pytest.raises(ConfigError, match="reset"):
        ekf.update(0.0, np.zeros(4), {"encoder_counts": np.zeros(4), "gyro": np.zeros(1)})
    ekf.reset(np.zeros(6), rate=RATE)
    with pytest.raises(ConfigError, match="u_applied"):
        ekf.update(0.0, np.zeros(3), {"encoder_counts": np.zeros(4), "gyro": np.zeros(1)})
    with pytest.raises(ConfigError, match="encoder_counts"):
        ekf.update(0.0, np.zeros(4), {"encoder_counts": np.zeros(3), "gyro": np.zeros(1)})


@pytest.mark.parametrize("structure", ["paper", "rigid"])
def test_the_filter_model_is_the_dynamics_in_its_coordinates(rng, structure):
    """By the chain rule ``s' = (ds/dq) q'``: the filter's derivative is :func:`dynamics` carried into
    ``(x, y, theta, v_f, v_n, omega)``; its Jacobian is the central difference of it; and neither the twist's
    dynamics nor the wheel speeds depend on the heading (the structure that keeps the filter consistent)."""
    params = RobotParams.from_mapping({**PAPER.to_dict(), "structure": structure})
    model = RobotModel(params, None, structure)
    q = rng.normal(size=(30, 6)) * np.array([1.0, 0.8, 1.0, 0.8, 3.0, 2.0])
    u = rng.uniform(-6, 6, (30, 4))
    s = model.to_filter(q)
    assert np.allclose(model.to_world(s), q, rtol=0, atol=1e-12)
    expected = np.einsum("bij,bj->bi", model.filter_jacobian(q), dynamics(params, q, u))
    assert np.allclose(model.derivative(s, u), expected, rtol=0, atol=1e-11)
    J = model.jacobian(s, u)
    h = 1e-6
    for i in range(6):
        ds = np.zeros(6)
        ds[i] = h
        numeric = (model.derivative(s + ds, u) - model.derivative(s - ds, u)) / (2 * h)
        assert np.allclose(J[:, :, i], numeric, rtol=0, atol=1e-6)
    assert np.all(J[:, 3:6, 2] == 0.0) and np.all(J[:, 3:6, :3] == 0.0)
    assert np.allclose(model.wheel_speeds(s), model.twist(q) @ model.wheel_rate.T, rtol=0, atol=1e-12)
    T = model.world_jacobian(s)
    assert np.allclose(np.einsum("bij,bjk->bik", T, model.filter_jacobian(q)), np.eye(6), atol=1e-12)


def test_an_experiment_with_a_sensors_table_runs_the_filter_and_logs_both_states(paper_design, tmp_path):
    """``[sensors]`` empty is the realistic suite; the run reads the EKF's estimate; ``trajectory.csv`` keeps the
    true state in ``x ... omega`` and adds ``x_hat ... omega_hat``."""
    from omnilpv.studies.experiment import Experiment

    exp = Experiment.from_dict({"simulation": {"duration": 0.3}, "sensors": {}}, source="exp.toml")
    assert exp.sensors == SensorSuite.realistic()
    run = exp.run(paper_design)
    assert run.q_hat is not None and run.engine == "numpy"
    path = run.to_csv(tmp_path / "trajectory.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[1:7] == ["x", "vx", "y", "vy", "theta", "omega"]
    assert header[-6:] == ["x_hat", "vx_hat", "y_hat", "vy_hat", "theta_hat", "omega_hat"]
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert np.allclose(table[:, 1:7], run.q, rtol=1e-11, atol=1e-12)
    assert np.allclose(table[:, -6:], run.q_hat, rtol=1e-11, atol=1e-12)
    assert not np.allclose(run.q_hat, run.q)  # an estimate, not the state
    plain = omnilpv.simulate(paper_design, omnilpv.Circle(), duration=0.3, rate=RATE)
    assert plain.q_hat is None and len(plain.columns()) == 24


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"sensors": {"gyro": {"noise_density": -1.0}}}, r"exp\.toml: sensors\.gyro\.noise_density"),
        ({"sensors": {"lidar": {}}}, r"lidar"),
        ({"sensors": [1]}, r"sensors must be a table"),
        ({"sensors": {}, "simulation": {"plant": "mujoco"}}, r"\[sensors\] runs on plant = 'model'"),
    ],
)
def test_a_bad_sensors_table_is_refused_by_name(data, match):
    from omnilpv.studies.experiment import Experiment

    with pytest.raises(ConfigError, match=match):
        Experiment.from_dict(data, source="exp.toml")
