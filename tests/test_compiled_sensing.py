"""The loop with sensors and the LPV observer in the compiled kernels (omnilpv.sim.sensing_kernels).

The compiled run is held to the NumPy loop (the Python LPVObserver, SplitmixSensors drawing from the same
splitmix64 streams) within the rounding bound of ``run_tolerances``; the kernel's own gyro and pose functions
to the sensors' definitions (chi-square and binomial bands); a batch run to the single run of its seed; and the
Section 5 loop on a late pose to the lag that the pose's age implies.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from run_tolerances import state_bound, voltage_bound

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.estimation import Gyro, LPVObserver, PoseSensor, SensorSuite
from omnilpv.sim.compiled_sensing import SplitmixSensors
from omnilpv.sim.sensing_kernels import GYRO_STREAM, POSE_STREAM, gyro_reading, normal_pair, pose_reading
from omnilpv.studies.campaign import CampaignSpec, load_results, rerun, run_campaign

CIRCLE = omnilpv.Circle(radius=2.0, period=20.0)
#: A pose with latency and dropouts (Section 5's 50 Hz and 20 ms, 20 % of the frames lost).
LATE = PoseSensor(rate=50.0, latency=0.02, dropout_probability=0.2)


@pytest.fixture(scope="module")
def observer(paper_design):
    return LPVObserver(paper_design.params, sigma=2.0)


@pytest.fixture(scope="module")
def pair(paper_design, observer):
    """The same 2 s Section 5 run, compiled and in the NumPy loop."""
    kw = dict(duration=2.0, sensors=SplitmixSensors(Gyro(), LATE), estimator=observer, seed=7)
    return omnilpv.simulate(paper_design, CIRCLE, **kw), omnilpv.simulate(paper_design, CIRCLE, engine="numpy", **kw)


@pytest.mark.slow  # compiles the sensing kernel (13-24 s cold): make test-slow
def test_the_compiled_loop_is_the_numpy_loop_to_rounding(paper_design, pair):
    compiled, numpy_loop = pair
    assert compiled.engine == "compiled" and numpy_loop.engine == "numpy"
    steps = compiled.q.shape[0]
    dq = state_bound(numpy_loop.q, steps)
    assert np.max(np.abs(compiled.q - numpy_loop.q)) <= dq
    assert np.max(np.abs(compiled.q_hat - numpy_loop.q_hat)) <= state_bound(numpy_loop.q_hat, steps)
    assert np.max(np.abs(compiled.u - numpy_loop.u)) <= voltage_bound(paper_design, dq)
    # the estimate is not the state: the sensors' noise and the late pose are in it
    assert np.max(np.abs(compiled.q_hat[:, 0] - compiled.q[:, 0])) > 1e-4


@pytest.mark.slow  # compiles the sensing kernel (13-24 s cold): make test-slow
def test_a_suite_in_the_compiled_path_is_its_model_on_the_splitmix_streams(paper_design, observer):
    suite = SensorSuite(pose=LATE)
    kw = dict(duration=0.5, estimator=observer, seed=3)
    a = omnilpv.simulate(paper_design, CIRCLE, sensors=suite, **kw)
    b = omnilpv.simulate(paper_design, CIRCLE, sensors=SplitmixSensors(suite.gyro, suite.pose), **kw)
    assert a.engine == "compiled" and np.array_equal(a.q_hat, b.q_hat)
    assert omnilpv.simulate(paper_design, CIRCLE, sensors=suite, engine="numpy", **kw).engine == "numpy"
    # a timing goes to the NumPy loop, so does a subclass of the observer
    timed = omnilpv.simulate(paper_design, CIRCLE, sensors=suite, timing=omnilpv.Timing(jitter=0.1), **kw)
    assert timed.engine == "numpy"


@pytest.mark.slow  # compiles the sensing kernel (13-24 s cold): make test-slow
def test_a_batch_run_is_the_single_run_of_its_seed(paper_design, observer):
    kw = dict(duration=0.5, estimator=observer, delay=1)
    sensors = SplitmixSensors(Gyro(), LATE)
    batch = omnilpv.simulate_batch(paper_design, CIRCLE, n_runs=3, seed=11, sensors=sensors, record_rate=1000.0, **kw)
    assert batch.engine == "compiled" and batch.q_hat.shape == (3, 501, 6)
    for r in range(3):
        one = omnilpv.simulate(paper_design, CIRCLE, seed=11 + r, sensors=sensors, **kw)
        assert np.array_equal(batch.q[r], one.q) and np.array_equal(batch.q_hat[r], one.q_hat)
    assert not np.array_equal(batch.q_hat[0], batch.q_hat[1])  # each run its own streams


def _gyro_readings(row, seed, n, dt, omega):
    state, z, _ = normal_pair(np.uint64(seed) ^ np.uint64(GYRO_STREAM))
    bias = row[2] + row[3] * z
    out = np.empty(n)
    for k in range(n):
        state, bias, out[k] = gyro_reading(np.uint64(state), row, omega, bias, k == 0, dt)
    return out


def test_the_kernels_gyro_has_its_defined_statistics():
    """White noise of std ``noise_density sqrt(rate)``; a turn-on bias of std ``initial_bias_std`` around
    ``initial_bias``; increments of the bias walk of std ``bias_random_walk sqrt(dt)``; a scale ``1 + error``.
    Each: ``sum z^2`` of n standardised values is chi-square(n), accepted within 5 sqrt(2 n) of n, and the mean
    within 5 / sqrt(n) standard deviations (both fail by chance with probability below 1e-6)."""
    n, dt = 4000, 1e-3

    def chi2_and_mean(z):
        assert abs(float(np.sum(z**2)) - z.size) <= 5 * math.sqrt(2 * z.size)
        assert abs(float(np.mean(z))) <= 5 / math.sqrt(z.size)

    white = SplitmixSensors(Gyro(bias_random_walk=0.0, initial_bias_std=0.0, scale_error=0.0), LATE)
    chi2_and_mean(_gyro_readings(white.row(), 5, n, dt, 0.0) / white.gyro.reading_std)
    turn_on = SplitmixSensors(Gyro(noise_density=0.0, bias_random_walk=0.0, initial_bias=0.01, scale_error=0.0))
    biases = np.array([_gyro_readings(turn_on.row(), s, 1, dt, 0.0)[0] for s in range(400)])
    chi2_and_mean((biases - 0.01) / turn_on.gyro.initial_bias_std)
    walk = SplitmixSensors(Gyro(noise_density=0.0, initial_bias_std=0.0, scale_error=0.0))
    steps = np.diff(_gyro_readings(walk.row(), 9, n, dt, 0.0))
    chi2_and_mean(steps / (walk.gyro.bias_random_walk * math.sqrt(dt)))
    scaled = SplitmixSensors(Gyro(noise_density=0.0, bias_random_walk=0.0, initial_bias_std=0.0, scale_error=0.01))
    assert np.all(_gyro_readings(scaled.row(), 1, 10, dt, 2.0) == pytest.approx(2.02, abs=1e-15))


def test_the_kernels_pose_has_its_defined_statistics():
    """Frames at 1 / rate, each arriving ``latency`` after its capture; position and heading noise of their
    stds (chi-square as for the gyro); kept with probability ``1 - p``: the count of kept frames is
    binomial, accepted within 5 of its standard deviations."""
    pose = PoseSensor(rate=50.0, latency=0.02, position_noise=2e-3, heading_noise=0.01, dropout_probability=0.3)
    sensors = SplitmixSensors(Gyro(), pose)
    row, dt, n = sensors.row(), 1e-3, 40_000
    q = np.array([0.3, 0.0, -0.2, 0.0, 3.1, 0.0])  # a heading near pi: the noise wraps it
    state = np.uint64(4) ^ np.uint64(POSE_STREAM)
    clock, slots = np.zeros(2), np.zeros(2, dtype=np.int64)
    queue = np.empty((sensors.frames_in_flight(1 / dt), 6))
    times, readings = [], []
    for k in range(n):
        state, valid, px, py, pth = pose_reading(np.uint64(state), row, k * dt, q, k == 0, clock, queue, slots)
        if valid:
            times.append(k * dt)
            readings.append((px, py, pth))
    times, readings = np.array(times), np.array(readings)
    frames = n // 20 - 1  # captured at 0, 20, 40 ... ms; the last one arrives after the run
    kept, p = times.size, pose.dropout_probability
    assert abs(kept - frames * (1 - p)) <= 5 * math.sqrt(frames * p * (1 - p))
    # every arrival is a capture time plus the latency (to the sample): 20 ms, 40 ms, ...
    capture = times - pose.latency
    assert np.allclose(capture / 0.02, np.round(capture / 0.02), atol=1e-6) and capture.min() >= -1e-9
    heading = np.remainder(readings[:, 2] - q[4] + np.pi, 2 * np.pi) - np.pi
    assert np.all(np.abs(readings[:, 2]) <= np.pi)
    for z in ((readings[:, 0] - q[0]) / 2e-3, (readings[:, 1] - q[2]) / 2e-3, heading / 0.01):
        assert abs(float(np.sum(z**2)) - z.size) <= 5 * math.sqrt(2 * z.size)
        assert abs(float(np.mean(z))) <= 5 / math.sqrt(z.size)


@pytest.fixture(scope="module")
def section5(paper_design, observer):
    """The whole Section 5 run (20 s) on the realistic suite: a 50 Hz pose, 20 ms late (60 ms compiled)."""
    return omnilpv.simulate(paper_design, CIRCLE, duration=20.0, sensors=SensorSuite.realistic(), estimator=observer)


def _errors(run):
    e = np.hypot(run.desired[:, 0] - run.q[:, 0], run.desired[:, 1] - run.q[:, 2])
    return e[-1], float(np.sqrt(np.mean(e[run.t >= run.metrics["settling_time_s"]] ** 2)))


@pytest.mark.slow  # compiles the sensing kernel (13-24 s cold): make test-slow
def test_the_late_pose_lags_the_estimate_by_its_age(section5):
    """The observer takes a pose as current (it reads no stamp) and holds it between frames: its estimate lags
    the robot by the pose's mean age, ``latency + 1 / (2 rate)`` = 30 ms, times the speed ``2 pi R / T`` (0.63
    m/s): 18.8 mm, within three standard deviations of the pose's noise."""
    assert section5.engine == "compiled"
    pose = SensorSuite.realistic().pose
    lag = 2 * math.pi * CIRCLE.radius / CIRCLE.period * (pose.latency + 0.5 / pose.rate)
    gap = math.hypot(section5.q_hat[-1, 0] - section5.q[-1, 0], section5.q_hat[-1, 2] - section5.q[-1, 2])
    assert abs(gap - lag) <= 3 * pose.position_noise
    final, _ = _errors(section5)
    assert final <= lag + 3 * pose.position_noise  # the loop tracks its estimate: the robot ends that far off


@pytest.mark.slow  # compiles the sensing kernel (13-24 s cold): make test-slow
@pytest.mark.xfail(
    strict=True,
    reason="the LPV observer takes the 20 ms-late pose as current: the lag of its age (18.8 mm) exceeds 1 cm",
)
def test_section5_target_pose_50hz_20ms_latency(section5):
    final, rms = _errors(section5)
    assert final <= 0.01 and rms <= 0.005


CAMPAIGN = {
    "seed": 5,
    "runs": 4,
    "chunk_size": 2,
    "duration": 1.0,
    "design": {"sigma": 0.1},
    "uncertainty": {"levels": [0.0, 0.05]},
    "delay": {"samples": [0, 1]},
    "sensors": {
        "observer_sigma": 2.0,
        "pose": {"rate": [50.0, 100.0], "latency": [0.0, 0.02], "dropout_probability": [0.0, 0.2]},
        "gyro": {"scale_error": [0.0, 0.01]},
    },
}


@pytest.mark.slow  # compiles the sensing kernel (13-24 s cold): make test-slow
def test_a_campaign_with_sensors_runs_the_compiled_kernel_and_reruns(tmp_path):
    spec = CampaignSpec.from_dict(CAMPAIGN)
    summary = run_campaign(spec, tmp_path / "c", in_process=True)
    assert summary["runs_done"] == 4 and summary["failed_chunks"] == []
    rows = load_results(tmp_path / "c").to_pylist()
    for row in rows:
        assert row["status"] == 0 and row["pose_rate"] in (50.0, 100.0) and row["gyro_scale_error"] in (0.0, 0.01)
        assert row["pose_position_noise"] == PoseSensor().position_noise  # not given: the realistic value
    d, _, batch = rerun(tmp_path / "c", 3)
    assert batch.engine == "compiled" and batch.q_hat is not None
    assert batch.metrics["final_position_error_m"][0] == rows[3]["final_position_error_m"]
    # a spec without [sensors] draws what it always did, and keeps its identity
    plain = CampaignSpec.from_dict({k: v for k, v in CAMPAIGN.items() if k != "sensors"})
    assert "sensors" not in plain.identity()


@pytest.mark.parametrize(
    "change,match",
    [
        ({"pose": {"latency": [2.0]}}, r"\[sensors\] pose latency"),
        ({"gyro": {"rate": [0.0]}}, r"\[sensors\] gyro rate"),
        ({"observer_sigma": 0.0}, r"\[sensors\] observer_sigma"),
        ({"pose": {"dropout_probability": 0.2}}, r"\[sensors\] pose dropout_probability"),
        ({"accelerometer": {}}, "unknown key"),
    ],
)
def test_bad_sensor_values_are_refused_by_name(change, match):
    with pytest.raises(ConfigError, match=match):
        CampaignSpec.from_dict({**CAMPAIGN, "sensors": change})


def test_sensors_are_refused_with_what_the_kernel_does_not_run():
    with pytest.raises(ConfigError, match=r"\[sensors\] runs without a \[noise\] std"):
        CampaignSpec.from_dict({**CAMPAIGN, "noise": {"std": [0.01] * 6}})
    with pytest.raises(ConfigError, match=r"\[sensors\] runs without \[timing\]"):
        CampaignSpec.from_dict({**CAMPAIGN, "timing": {"jitter": [0.1]}})
