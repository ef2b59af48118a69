"""simulate_batch: the same numbers as N single runs, in parallel, without holding N trajectories."""

import dataclasses

import numpy as np
import pytest

import omnilpv
from omnilpv import ConfigError, simulate_batch

EPS = np.finfo(float).eps


def test_batch_metrics_equal_single_runs(paper_design, rng):
    """Every sample and every metric of 4 batch runs against 4 single runs, to derived rounding bounds.

    The states are recorded at the controller rate, so the bound asserted on them holds at
    every sample the metrics are made of (tests/run_tolerances.py derives both).
    """
    from run_tolerances import metric_tolerance, state_bound, voltage_bound

    q0 = rng.normal(size=(4, 6)) * np.array([0.5, 0.2, 0.5, 0.2, 0.3, 0.2])
    plants = [
        dataclasses.replace(paper_design.params, M=paper_design.params.M * f, Cw=paper_design.params.Cw * g)
        for f, g in [(1.0, 1.0), (1.1, 0.9), (0.9, 1.2), (1.05, 1.0)]
    ]
    duration, rate = 5.0, 1000.0
    batch = simulate_batch(
        paper_design, omnilpv.Circle(), initial_state=q0, plant=plants, duration=duration, rate=rate, record_rate=rate
    )
    assert batch.n_runs == 4 and np.all(batch.status == 0)
    np.testing.assert_allclose(batch.t, np.arange(5001) / rate, rtol=0, atol=5000 * EPS * duration)
    for i in range(4):
        single = omnilpv.simulate(
            paper_design, omnilpv.Circle(), initial_state=q0[i], plant=plants[i], duration=duration, rate=rate
        )
        dq = state_bound(single.q, int(duration * rate))
        du = voltage_bound(paper_design, dq)
        np.testing.assert_allclose(batch.q[i], single.q, rtol=0, atol=dq)
        np.testing.assert_allclose(batch.qr[i], single.qr, rtol=0, atol=dq)
        np.testing.assert_allclose(batch.u[i], single.u, rtol=0, atol=du)
        for name, values in batch.metrics.items():
            if name == "status":
                continue
            if name.startswith("peak_voltage_"):
                expected = single.metrics["peak_voltage_V"][int(name[len("peak_voltage_")])]
            else:
                expected = single.metrics[name]
            if expected is None:
                assert np.isnan(values[i]), name
                continue
            tol = metric_tolerance(
                name, expected, dq=dq, du=du, duration=duration, rate=rate, u_max=paper_design.params.u_max
            )
            assert abs(values[i] - expected) <= tol, (name, values[i], expected, tol)


def test_batch_without_recording_holds_no_trajectories(paper_design):
    batch = simulate_batch(paper_design, n_runs=3, duration=1.0)
    assert batch.q.shape == (3, 0, 6) and batch.metrics["final_position_error_m"].shape == (3,)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"n_runs": 0}, r"n_runs must be an integer in \[1, 1000000\], got 0"),
        ({"initial_state": np.zeros((2, 5))}, "shape"),
        ({"n_runs": 2, "initial_state": np.zeros((3, 6))}, "disagree"),
        ({}, "disagree"),
        ({"n_runs": 1, "record_rate": 300.0}, "divide"),
        ({"n_runs": 1, "duration": -1.0}, "duration"),
    ],
)
def test_bad_batch_options(paper_design, kw, match):
    with pytest.raises(ConfigError, match=match):
        simulate_batch(paper_design, **kw)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"n_runs": 2.5}, "n_runs must be an integer"),
        ({"n_runs": True}, "n_runs"),
        ({"n_runs": 2, "seed": [-1, 3]}, r"seed must be an integer in \[0, .* or 2 of them"),
        ({"n_runs": 2, "seed": [1.5, 3]}, "seed"),
        ({"n_runs": 2, "seed": 1.5}, "seed"),
        ({"n_runs": 1, "delay": [0.5]}, "delay"),
        ({"n_runs": 2, "delay": [1, -1]}, r"delay must be an integer in \[0, "),
        ({"n_runs": 2, "faults": [None]}, "disagree"),
        ({"n_runs": 1, "noise_std": ["a"] * 6}, "noise_std"),
        ({"n_runs": 1, "noise_std": [-1.0] * 6}, "noise_std"),
        ({"n_runs": 1, "rate": 1e308}, r"duration \* rate"),
        ({"n_runs": 1, "substeps": 1.5}, "substeps"),
        ({"initial_state": "abcdef"}, "initial_state"),
        ({"plant": 3}, "plant must be a sequence"),
        ({"n_runs": 1, "trajectory": "nan_path"}, "trajectory: its position is not finite at t = 0 s"),
        ({"n_runs": 1, "trajectory": "circle"}, r"trajectory must be an omnilpv Trajectory object \(Circle"),
    ],
)
def test_bad_batch_inputs_name_the_argument_and_the_range(paper_design, nan_path, kw, match):
    kw = dict(kw)
    traj = kw.pop("trajectory", None)
    traj = nan_path if traj == "nan_path" else traj
    with pytest.raises(ConfigError, match=match):
        simulate_batch(paper_design, traj, duration=0.1, **kw)


def test_numpy_scalars_and_large_seeds_are_accepted(paper_design):
    noise = np.full(6, 1e-3)
    a = simulate_batch(
        paper_design,
        n_runs=np.int64(2),
        rate=np.int64(1000),
        duration=np.float32(0.5),
        noise_std=noise,
        seed=[2**64 - 1, 5],
    )
    b = simulate_batch(
        paper_design,
        n_runs=2,
        rate=1000.0,
        duration=0.5,
        noise_std=noise,
        seed=np.array([2**64 - 1, 5], dtype=np.uint64),
    )
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name], err_msg=name)
    assert np.all(a.status == 0)


def test_the_old_fault_arguments_are_gone_and_their_fault_is_a_wheel_fault_kind(paper_design):
    """``fault_wheel/fault_time/fault_gain`` are refused; their fault, a wheel driven at ``gamma`` of its voltage
    with its back-EMF braking whole, is ``WheelFault(kind="attenuated")``: the kernel's terms
    ``(g, m, s) = (gamma, 1, 0)``. Gamma 1 is the healthy robot to rounding (the faulty plant step computes the
    same voltages another way); gamma 0 is a wheel stuck at 0 V, bit for bit (the same terms)."""
    from run_tolerances import state_bound

    from omnilpv import WheelFault

    for old in ("fault_wheel", "fault_time", "fault_gain"):
        with pytest.raises(TypeError, match=old):
            simulate_batch(paper_design, n_runs=1, duration=0.1, **{old: [0]})
    kw = dict(duration=0.5, record_rate=1000.0)
    healthy = simulate_batch(paper_design, n_runs=2, **kw)
    one = simulate_batch(
        paper_design,
        faults=[[WheelFault(0, "attenuated", gamma=1.0)], [WheelFault(1, "attenuated", gamma=1.0, time=0.1)]],
        **kw,
    )
    np.testing.assert_allclose(one.q, healthy.q, rtol=0, atol=state_bound(healthy.q, 500))
    cut = simulate_batch(paper_design, faults=[[WheelFault(0, "attenuated", gamma=0.0)], None], **kw)
    stuck = simulate_batch(paper_design, faults=[[WheelFault(0, "stuck", voltage=0.0)], None], **kw)
    assert np.max(np.abs(cut.q[0] - healthy.q[0])) > 1e3 * state_bound(healthy.q, 500)
    np.testing.assert_array_equal(cut.q, stuck.q)
    np.testing.assert_array_equal(cut.q[1], healthy.q[1])
    f = WheelFault(2, "attenuated", gamma=0.4)
    assert (f.gain, f.emf, f.offset) == (0.4, 1.0, 0.0)
    assert WheelFault(2, "effectiveness", gamma=0.4).emf == 0.4
    assert f.describe() == "wheel 2 driven at 0.4 of its voltage at 0 s"
    with pytest.raises(ConfigError, match="gamma"):
        WheelFault(1, "attenuated", gamma=1.5)


def test_a_batch_gives_the_same_numbers_on_one_thread_as_on_two(paper_design):
    """Batches run their per-run loop on threads (``kernels.run_parallel``); each run draws its own noise stream, so
    the records and metrics cannot depend on how many threads took the runs, nor on which took which."""
    import numba

    from omnilpv.robot.wheel_faults import WheelFault

    kw = dict(
        duration=0.5,
        record_rate=1000.0,
        noise_std=np.full(6, 1e-3),
        seed=11,
        faults=[None, [WheelFault(1, "stuck", time=0.2, voltage=-2.0)], None, None, None],
    )
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate_batch(paper_design, None, **kw)
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = simulate_batch(paper_design, None, **kw)
    finally:
        numba.set_num_threads(before)
    for name in ("q", "qr", "u", "ur", "saturated"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert all(np.array_equal(one.metrics[k], two.metrics[k], equal_nan=True) for k in one.metrics)
    assert not np.array_equal(one.q[0], one.q[2])  # the runs differ: their noise streams are their own


def test_an_error_in_one_run_of_a_threaded_batch_reaches_the_caller():
    from omnilpv.sim.kernels import run_parallel

    class Runs:
        q0s = np.zeros((6, 6))

    done = []

    def per_run(r, ctl, runs):
        if r == 3:
            raise RuntimeError("run 3 failed")
        done.append(r)

    with pytest.raises(RuntimeError, match="run 3 failed"):
        run_parallel(per_run, None, Runs())
    assert 3 not in done


def test_every_per_run_loop_releases_the_gil_and_one_that_does_not_is_refused():
    """Threads run a batch side by side only if its per-run loop releases the GIL (else the runs take turns)."""
    import numba
    from numba import njit

    from omnilpv.fault.ftc import _run_one
    from omnilpv.sim.base_kernels import base_run
    from omnilpv.sim.kernels import batch_run, run_parallel
    from omnilpv.sim.sensing_kernels import sensing_run

    if numba.config.DISABLE_JIT:
        pytest.skip("with the JIT off the loops are plain Python functions")
    for loop in (batch_run, base_run, _run_one, sensing_run):
        assert loop.targetoptions.get("nogil") is True, loop.__name__

    @njit
    def holds_the_gil(r, ctl, runs):  # pragma: no cover - never run
        return None

    class Runs:
        q0s = np.zeros((2, 6))

    with pytest.raises(TypeError, match="holds_the_gil must be compiled with nogil=True"):
        run_parallel(holds_the_gil, None, Runs())
