"""What a robot's sensors read: each noise model against its definition, by statistics with bands from the
chi-square and binomial laws; the ``[sensors]`` table's presets, round trip and refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom, chi2

from omnilpv.errors import ConfigError
from omnilpv.estimation import Encoders, Gyro, PoseSensor, SensorSuite
from omnilpv.sim import wrap_angle

RATE = 1000.0


def std_band(n: int, sigma: float, level: float = 0.999) -> tuple[float, float]:
    """The band of the sample std of ``n`` normal draws of std ``sigma``."""
    a = (1.0 - level) / 2.0
    return sigma * math.sqrt(chi2.ppf(a, n) / n), sigma * math.sqrt(chi2.ppf(1.0 - a, n) / n)


def readings(suite: SensorSuite, q: np.ndarray, n: int, seed: int = 3, runs: int = 1):
    suite.reset_batch(np.broadcast_to(q, (runs, 6)), seed=seed)
    out = []
    for k in range(n):
        out.append(suite.measure_batch(k / RATE, np.broadcast_to(q, (runs, 6)), np.zeros((runs, 4))))
    return out


def test_a_gyro_reading_has_the_white_noise_of_its_density():
    """Bias fixed (no drift, no turn-on spread): the std of the readings is ``density sqrt(rate)``."""
    gyro = Gyro(bias_random_walk=0.0, initial_bias=0.01, initial_bias_std=0.0, scale_error=0.0, rate=RATE)
    q = np.array([0, 0, 0, 0, 0, 0.5])
    z = np.array([m["gyro"][0, 0] for m in readings(SensorSuite(gyro=gyro, pose=None), q, 20000)])
    lo, hi = std_band(z.size, gyro.noise_density * math.sqrt(RATE))
    assert lo < np.std(z) < hi
    assert abs(np.mean(z) - 0.51) < 5 * gyro.noise_density * math.sqrt(RATE) / math.sqrt(z.size)


def test_the_gyro_bias_is_a_random_walk_of_its_density_and_scale_error_scales():
    """Over 400 runs the bias at time T has std ``brw sqrt(T)`` (white noise and turn-on spread off)."""
    brw = 1e-3
    gyro = Gyro(noise_density=0.0, bias_random_walk=brw, initial_bias_std=0.0, scale_error=0.02, rate=RATE)
    q = np.array([0, 0, 0, 0, 0, 1.0])
    out = readings(SensorSuite(gyro=gyro, pose=None), q, 1001, runs=400)
    bias = out[-1]["gyro"][:, 0] - 1.02
    assert np.allclose(out[0]["gyro"][:, 0], 1.02)  # the scale factor, with no bias yet
    lo, hi = std_band(400, brw * math.sqrt(1.0))
    assert lo < np.std(bias) < hi


def test_encoder_counts_are_the_angle_quantised_with_a_random_zero():
    """``count = floor(phi / resolution + offset)``: the count times the resolution is within one count of the
    angle, and the counts change by exactly the angle's increment in counts, to one."""
    enc = Encoders(counts_per_rev=2048)
    suite = SensorSuite(encoders=enc, pose=None)
    suite.reset(np.zeros(6), seed=1)
    phi = np.linspace(0, 10, 4001)[:, None] * np.array([1.0, -0.5, 2.0, 0.1])
    counts = np.array([suite.measure(k / RATE, np.zeros(6), p)["encoder_counts"] for k, p in enumerate(phi)])
    assert counts.dtype == np.int64
    assert np.all(np.abs(counts * enc.resolution - phi) <= enc.resolution)
    steps = np.diff(counts, axis=0) - np.diff(phi, axis=0) / enc.resolution
    assert np.all(np.abs(steps) < 1.0)


def test_missed_counts_are_lost_at_their_probability():
    enc = Encoders(counts_per_rev=2048, missed_count_probability=0.1)
    suite = SensorSuite(encoders=enc, pose=None)
    suite.reset(np.zeros(6), seed=2)
    phi = np.linspace(0, 20, 2001)[:, None] * np.ones(4)
    counts = np.array([suite.measure(k / RATE, np.zeros(6), p)["encoder_counts"] for k, p in enumerate(phi)])
    moved = int(round(20 / enc.resolution))
    lost = moved - (counts[-1] - counts[0])
    lo, hi = binom.ppf(0.0005, moved, 0.1), binom.ppf(0.9995, moved, 0.1)
    assert np.all((lost >= lo - 1) & (lost <= hi + 1)), (lost, lo, hi)


def test_a_pose_arrives_after_its_latency_with_its_capture_stamp():
    pose = PoseSensor(rate=50.0, latency=0.02, position_noise=0.0, heading_noise=0.0)
    suite = SensorSuite(pose=pose)
    suite.reset(np.zeros(6), seed=0)
    arrivals = []
    for k in range(300):
        t = k / RATE
        q = np.array([t, 1.0, -t, -1.0, 4.0 * t, 4.0])
        m = suite.measure(t, q, np.zeros(4))
        if m["pose_valid"][0]:
            arrivals.append((t, m["pose_stamp"][0], m["pose"]))
    assert [round(t, 6) for t, _, _ in arrivals[:3]] == [0.02, 0.04, 0.06]
    for t, stamp, reading in arrivals:
        assert stamp == pytest.approx(t - 0.02, abs=1e-9)
        assert reading == pytest.approx([stamp, -stamp, wrap_angle(4.0 * stamp)], abs=1e-12)
    assert len(arrivals) == 14  # frames captured at 0, 20, ..., 260 ms arrive by 280 ms


def test_dropouts_lose_frames_at_their_probability():
    suite = SensorSuite(pose=PoseSensor(rate=100.0, latency=0.0, dropout_probability=0.3))
    suite.reset(np.zeros(6), seed=5)
    got = sum(bool(suite.measure(k / RATE, np.zeros(6), np.zeros(4))["pose_valid"][0]) for k in range(20000))
    frames = 2000
    assert binom.ppf(0.0005, frames, 0.7) <= got <= binom.ppf(0.9995, frames, 0.7)


def test_one_seed_gives_the_same_readings_and_adding_a_pose_leaves_the_gyro_alone():
    q = np.array([0, 0.1, 0, 0.2, 0, 0.3])
    a = [m["gyro"] for m in readings(SensorSuite(pose=None), q, 50)]
    b = [m["gyro"] for m in readings(SensorSuite(), q, 50)]
    c = [m["gyro"] for m in readings(SensorSuite(), q, 50, seed=4)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_the_sensors_table():
    assert SensorSuite.from_mapping({}) == SensorSuite.realistic()
    assert SensorSuite.from_mapping({"preset": "odometry"}).pose is None
    custom = SensorSuite.from_mapping({"encoders": {"counts_per_rev": 4096}, "pose": False})
    assert custom.encoders.counts_per_rev == 4096 and custom.pose is None
    assert SensorSuite.from_mapping(custom.to_dict()) == custom
    for table, match in (
        ({"gyro": {"noise_density": -1.0}}, r"sensors\.gyro\.noise_density"),
        ({"encoders": {"counts_per_rev": 0}}, r"sensors\.encoders\.counts_per_rev"),
        ({"pose": {"latency": 2.0}}, r"sensors\.pose\.latency"),
        ({"gyro": {"nosie_density": 1e-4}}, r"nosie_density"),
        ({"preset": "lidar"}, r"sensors\.preset"),
        ({"encoders": 5}, r"sensors\.encoders must be a table"),
    ):
        with pytest.raises(ConfigError, match=match):
            SensorSuite.from_mapping(table)
