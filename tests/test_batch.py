"""simulate_batch: the same numbers as N single runs, in parallel, without holding N trajectories."""

import dataclasses

import numpy as np
import pytest

import omnilpv
from omnilpv import ConfigError, simulate_batch


def test_batch_metrics_equal_single_runs(paper_design, rng):
    q0 = rng.normal(size=(4, 6)) * np.array([0.5, 0.2, 0.5, 0.2, 0.3, 0.2])
    plants = [dataclasses.replace(paper_design.params, M=paper_design.params.M * f, Cw=paper_design.params.Cw * g)
              for f, g in [(1.0, 1.0), (1.1, 0.9), (0.9, 1.2), (1.05, 1.0)]]
    batch = simulate_batch(paper_design, omnilpv.Circle(), initial_states=q0, params=plants, duration=5.0,
                           record_rate=100.0)
    assert batch.n_runs == 4 and np.all(batch.status == 0)
    for i in range(4):
        single = omnilpv.simulate(paper_design, omnilpv.Circle(), initial_state=q0[i], plant=plants[i], duration=5.0)
        for name, values in batch.metrics.items():
            if name == "status":
                continue
            if name.startswith("peak_voltage_"):
                expected = single.metrics["peak_voltage_V"][int(name[len("peak_voltage_")])]
            else:
                expected = single.metrics[name]
            expected = np.nan if expected is None else expected
            assert values[i] == pytest.approx(expected, abs=1e-9, nan_ok=True), name
        np.testing.assert_allclose(batch.q[i], single.q[::10], atol=1e-12)
        np.testing.assert_allclose(batch.u[i], single.u[::10], atol=1e-12)
    np.testing.assert_allclose(batch.t_recorded, np.arange(501) * 0.01, atol=1e-12)


def test_batch_without_recording_holds_no_trajectories(paper_design):
    batch = simulate_batch(paper_design, n_runs=3, duration=1.0)
    assert batch.q.shape == (3, 0, 6) and batch.metrics["final_position_error_m"].shape == (3,)


@pytest.mark.parametrize("kw,match", [
    ({"n_runs": 0}, "at least one"), ({"initial_states": np.zeros((2, 5))}, "shape"),
    ({"n_runs": 2, "initial_states": np.zeros((3, 6))}, "disagree"), ({}, "disagree"),
    ({"n_runs": 1, "record_rate": 300.0}, "divide"), ({"n_runs": 1, "duration": -1.0}, "duration"),
])
def test_bad_batch_options(paper_design, kw, match):
    with pytest.raises(ConfigError, match=match):
        simulate_batch(paper_design, **kw)
