"""The exported C in the loop with what a robot has: the C controller and the C estimator with sensors, and the C
controller with noise, delay and the controller hardware's timing, each against the Python loop (the same sensor
streams) within the rounding bound of ``run_tolerances``."""

from __future__ import annotations

import numpy as np
import pytest
from run_tolerances import state_bound

import omnilpv
from omnilpv import Timing
from omnilpv.errors import ConfigError
from omnilpv.estimation import Gyro, LPVObserver, PoseSensor, SensorSuite
from omnilpv.export import export_observer_c
from omnilpv.export.c import find_c_compiler

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (cc, gcc or clang) on PATH")

#: 1024 Hz: the hold 2^-10 s is exact, so the Python observer's ``t_k - t_(k-1)`` is the C's fixed hold.
RATE = 1024.0


@pytest.fixture(scope="module")
def observer(paper_design):
    return LPVObserver(paper_design.params, sigma=2.0)


@pytest.fixture(scope="module")
def c_estimator(observer, tmp_path_factory):
    from omnilpv.export.c_runner import CEstimator

    return CEstimator(export_observer_c(observer, tmp_path_factory.mktemp("est") / "e", "double", rate=RATE))


def _sensors():
    return SensorSuite(gyro=Gyro(rate=RATE), pose=PoseSensor(rate=RATE, latency=0.0, dropout_probability=0.3))


def test_the_c_controller_and_estimator_close_the_loop_as_python_does(paper_design, observer, c_estimator):
    python = omnilpv.simulate(  # the NumPy loop: the suite's numpy.random streams, as the C engine's loop draws
        paper_design, duration=0.5, rate=RATE, sensors=_sensors(), estimator=observer, seed=3, engine="numpy"
    )
    c = omnilpv.simulate(
        paper_design, duration=0.5, rate=RATE, sensors=_sensors(), estimator=c_estimator, seed=3, engine="c"
    )
    assert python.engine == "numpy" and c.engine == "c"
    steps = python.q.shape[0]
    # two implementations of each of the controller and the estimator: their roundings add up, N eps max|q| each
    assert np.max(np.abs(python.q - c.q)) <= 2 * state_bound(python.q, steps)
    heading = np.remainder(python.q_hat[:, 4] - c.q_hat[:, 4] + np.pi, 2 * np.pi) - np.pi  # the C's is wrapped
    rest = np.abs(python.q_hat - c.q_hat)[:, [0, 1, 2, 3, 5]]
    assert max(np.max(np.abs(heading)), np.max(rest)) <= 2 * state_bound(python.q_hat, steps)
    assert c_estimator.outside == observer.outside  # the samples flagged beyond omega_max, the same in both
    # the loop closes on the estimate: the true robot approaches the circle it starts 2 m from
    start = float(np.hypot(python.desired[0, 0] - python.q[0, 0], python.desired[0, 1] - python.q[0, 2]))
    assert python.metrics["final_position_error_m"] < 0.8 * start


def test_the_c_controller_takes_noise_delay_and_timing(paper_design):
    timing = Timing(jitter=0.2, pwm_bits=10, battery_level=0.9, battery_resistance=0.2)
    kw = dict(duration=0.5, timing=timing, noise_std=np.full(6, 1e-3), delay=2, seed=4)
    c = omnilpv.simulate(paper_design, engine="c", **kw)
    python = omnilpv.simulate(paper_design, engine="numpy", **kw)
    assert c.engine == "c"
    assert np.max(np.abs(c.q - python.q)) <= state_bound(python.q, python.q.shape[0])
    batch = omnilpv.simulate_batch(paper_design, engine="c", n_runs=2, record_rate=1000.0, **kw)
    assert np.array_equal(batch.q[0], c.q)  # run 0 of the batch is the single run of its seed


def test_the_c_estimator_runs_only_at_its_exported_rate(paper_design, c_estimator):
    with pytest.raises(ConfigError, match="exported for 1024 Hz"):
        omnilpv.simulate(paper_design, duration=0.1, rate=1000.0, sensors=_sensors(), estimator=c_estimator)
    with pytest.raises(ConfigError, match="EstimatorExport"):
        from omnilpv.export.c_runner import CEstimator

        CEstimator("omnilpv_estimator.c")  # type: ignore[arg-type]
