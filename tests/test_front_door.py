"""The two front doors, ``simulate`` and ``simulate_batch``: one name per concept, one result family, every
combination of plant, engine and option either runs or is refused naming the field; the controller step is
the same in Python, numba and C; one seed gives one noise stream in every plant."""

from __future__ import annotations

import dataclasses
import inspect
import warnings

import numpy as np
import pytest

import omnilpv
from omnilpv import ConfigError, WheelFault, simulate, simulate_batch
from omnilpv.control.controller import Controller
from omnilpv.fault.ftc import FTC
from omnilpv.sim.kernels import NoiseStream, add_noise, splitmix64
from omnilpv.sim.runs import BatchResult, Result

EPS = np.finfo(float).eps

#: What only the batch has: the number of runs and the decimation of what it records.
BATCH_ONLY = {"n_runs", "record_rate"}


def test_the_two_front_doors_share_every_keyword():
    single = inspect.signature(simulate).parameters
    batch = inspect.signature(simulate_batch).parameters
    assert set(batch) - set(single) == BATCH_ONLY, set(batch) ^ set(single)
    assert set(single) - set(batch) == set(), set(single) - set(batch)
    for name, p in single.items():
        q = batch[name]
        assert p.kind == q.kind, name
        assert p.default is q.default or p.default == q.default, (name, p.default, q.default)
    for name in ("noise_std", "seed", "delay", "faults", "ftc", "plant", "engine", "initial_state"):
        assert name in single, name
    for old in ("initial_states", "params", "seeds", "delay_samples", "delays", "fault_wheel", "fault_time"):
        assert old not in batch and old not in single, old


def test_a_batch_result_has_the_fields_of_a_single_result():
    assert [f.name for f in dataclasses.fields(Result)] == [f.name for f in dataclasses.fields(BatchResult)]
    assert dataclasses.is_dataclass(Result) and Result.__dataclass_params__.frozen
    assert BatchResult.__dataclass_params__.frozen


def test_ftc_results_are_batch_results_with_qr_and_status(paper_design):
    res = simulate_batch(
        paper_design, faults=[None, [WheelFault(0, "lost", time=0.05)]], duration=0.1, record_rate=1000.0, ftc=FTC()
    )
    assert isinstance(res, BatchResult)
    assert res.q.shape == res.qr.shape == (2, 101, 6) and res.ur.shape == (2, 101, 4)
    assert res.saturated.shape == (2, 101) and list(res.status) == [0, 0]
    np.testing.assert_array_equal(res.qr[:, 0], np.tile(omnilpv.Circle().initial_reference_state(), (2, 1)))
    assert set(res.detection) >= {"detected", "wheel", "kind", "va_class"}


def test_deprecated_names_warn_and_forward(paper_design):
    with pytest.warns(DeprecationWarning) as record:
        old = simulate_batch(paper_design, initial_states=np.zeros((2, 6)), seeds=[3, 4], duration=0.1)
    assert {str(w.message).split("(")[1].split("=")[0] for w in record} == {"initial_states", "seeds"}
    new = simulate_batch(paper_design, initial_state=np.zeros((2, 6)), seed=[3, 4], duration=0.1)
    for name in new.metrics:
        np.testing.assert_array_equal(old.metrics[name], new.metrics[name])
    with pytest.raises(ConfigError, match="not both"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        simulate_batch(paper_design, initial_states=np.zeros((2, 6)), initial_state=np.zeros((2, 6)), duration=0.1)
    from omnilpv.fault.ftc import simulate_ftc_batch

    with pytest.warns(DeprecationWarning, match="ftc=omnilpv.fault.ftc.FTC"):
        alias = simulate_ftc_batch(paper_design, None, faults=[None], duration=0.1, seeds=[5])
    direct = simulate_batch(paper_design, faults=[None], duration=0.1, seed=[5], ftc=FTC())
    for name in direct.metrics:
        np.testing.assert_array_equal(alias.metrics[name], direct.metrics[name])


def test_one_run_equals_run_0_of_the_batch_with_the_same_options(paper_design):
    """noise, seed, delay and a fault: ``simulate`` and ``simulate_batch`` run the same kernel, bit for bit."""
    kw = dict(duration=0.4, noise_std=np.full(6, 1e-3), delay=2, initial_state=np.array([0.1, 0, -0.1, 0, 0.05, 0]))
    fault = WheelFault(1, "effectiveness", gamma=0.5, time=0.2)
    one = simulate(paper_design, seed=11, faults=[fault], **kw)
    many = simulate_batch(paper_design, seed=[11, 12], faults=[[fault], None], record_rate=1000.0, **kw)
    np.testing.assert_array_equal(one.q, many.q[0])
    np.testing.assert_array_equal(one.u, many.u[0])
    np.testing.assert_array_equal(one.qr, many.qr[0])
    # the single run's metrics come from its trajectories, the batch's from the kernel's running sums
    assert one.metrics["final_position_error_m"] == pytest.approx(
        many.metrics["final_position_error_m"][0], rel=4 * EPS
    )
    # an integer seed s gives run r the stream s + r
    shifted = simulate_batch(paper_design, seed=11, n_runs=2, record_rate=1000.0, **kw)
    np.testing.assert_array_equal(shifted.q[0], simulate(paper_design, seed=11, **kw).q)
    np.testing.assert_array_equal(shifted.q[1], simulate(paper_design, seed=12, **kw).q)


OPTIONS = {
    "noise": dict(noise_std=np.full(6, 1e-4), seed=3),
    "delay": dict(delay=1),
    "faults": dict(faults=[WheelFault(0, "lost", time=0.02)]),
    "ftc": dict(ftc=FTC()),
}

#: (engine, option) -> the field a refusal must name; absent: the combination runs.
REFUSED = {
    ("numpy", "ftc"): "ftc",
    ("c", "ftc"): "ftc",
    ("mujoco", "ftc"): "ftc",
}


def _combination(paper_design, engine, option, batch):
    kw = dict(OPTIONS[option], duration=0.05)
    if engine == "mujoco":
        pytest.importorskip("mujoco")
        from omnilpv.plants import MujocoPlant

        kw["plant"] = MujocoPlant(paper_design.params)
    else:
        kw["engine"] = engine
    if batch:
        if "faults" in kw:
            kw["faults"] = [kw["faults"]]
        else:
            kw["n_runs"] = 1
        kw["record_rate"] = 1000.0
    return simulate_batch(paper_design, **kw) if batch else simulate(paper_design, **kw)


@pytest.mark.parametrize("batch", [False, True], ids=["simulate", "simulate_batch"])
@pytest.mark.parametrize("option", list(OPTIONS))
@pytest.mark.parametrize("engine", ["compiled", "numpy", "c", "mujoco"])
def test_every_combination_runs_or_is_refused_naming_the_field(paper_design, engine, option, batch):
    field = REFUSED.get((engine, option))
    if engine == "c":
        from omnilpv.export.c import find_c_compiler

        if field is None and find_c_compiler() is None:
            pytest.skip("no C compiler on PATH (cc, gcc, clang): the C engine cannot run")
    if field is not None:
        with pytest.raises(ConfigError, match=field):
            _combination(paper_design, engine, option, batch)
        return
    res = _combination(paper_design, engine, option, batch)
    q = res.q if not batch else res.q[0]
    assert q.shape == (51, 6) and np.all(np.isfinite(q)) and int(np.max(res.status)) == 0
    if option == "delay":
        u = res.u if not batch else res.u[0]
        np.testing.assert_array_equal(u[0], 0.0)  # nothing arrived yet
    if option == "ftc":
        assert "detected" in res.detection


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(plant="mujoco"), "plant"),
        (dict(ftc=True), "ftc"),
        (dict(engine="fortran"), "engine"),
        (dict(seed=-1), "seed"),
        (dict(seed=1.5), "seed"),
        (dict(delay=-1), "delay"),
        (dict(noise_std=[1.0] * 5), "noise_std"),
        (dict(faults=[WheelFault(0, "lost", time=9.0)]), r"faults\[0\].time"),
        (dict(ftc=FTC(), substeps=2), "substeps"),
    ],
)
def test_bad_options_of_one_run_name_the_field(paper_design, kw, field):
    with pytest.raises(ConfigError, match=field):
        simulate(paper_design, duration=0.05, **kw)


def test_a_plant_object_is_recognised_by_its_protocol(paper_design):
    """Any object with the :class:`omnilpv.Plant` method runs; what it receives is checked first."""
    seen = {}

    class Recorder:
        def closed_loop(self, design, trajectory, **options):
            seen.update(options)
            return simulate(design, trajectory, duration=options["duration"], rate=options["rate"])

    assert isinstance(Recorder(), omnilpv.Plant)
    simulate(paper_design, plant=Recorder(), duration=0.05, noise_std=np.full(6, 1e-3), seed=7, delay=2)
    assert seen["seed"] == 7 and seen["delay"] == 2 and seen["faults"] == ()
    np.testing.assert_array_equal(seen["noise_std"], np.full(6, 1e-3))
    with pytest.raises(ConfigError, match="substeps"):
        simulate(paper_design, plant=Recorder(), duration=0.05, substeps=2)


# -- the controller step, three times ---------------------------------------------------------------------------


#: Four windows of the Section 5 run, one per quarter of the circle (every sector, the saturated start): each
#: controller starts from the kernel's reference state at the window's first sample.
WINDOWS = tuple(range(0, 20_000, 5_000))
WINDOW = 1_000


def _replay(step, init, run, k0):
    """Voltages of a controller stepped along the robot states of ``run`` (the kernel's own inputs) over the
    window at ``k0``, started from the kernel's reference state there."""
    init(run.qr[k0])
    dt = 1.0 / run.rate
    ks = range(k0, min(k0 + WINDOW, run.t.size))
    _, dp, ddp = omnilpv.Circle().evaluate(run.t[list(ks)] + 0.5 * dt)
    return np.array([step(run.q[k], run.desired[k], dp[:, i], ddp[:, i]) for i, k in enumerate(ks)])


def _voltage_tolerance(design, run, k0):
    """Two roundings of the reference model drift apart by ``N eps max|q_r|`` (tests/run_tolerances.py); the
    feedback turns that into ``2 |K|_inf`` times as much; the feedforward, a Gram inverse of 3x3 over entries
    of size ``b``, rounds to ``cond(G) eps |u^r|`` with ``cond(G) <= 4`` for the robot's orthogonal rows."""
    from run_tolerances import state_bound, voltage_bound

    window = slice(k0, k0 + WINDOW)
    dq = state_bound(run.qr[window], WINDOW)
    return voltage_bound(design, dq) + 8.0 * EPS * float(np.max(np.abs(run.ur[window])))


def test_python_controller_step_equals_the_kernel_on_the_section_5_run(paper_design, paper_run):
    ctl = Controller(paper_design, paper_run.rate)
    for k0 in WINDOWS:
        u = _replay(ctl.step, ctl.init, paper_run, k0)
        tol = _voltage_tolerance(paper_design, paper_run, k0)
        expected = paper_run.u[k0 : k0 + WINDOW]
        assert np.max(np.abs(u - expected)) <= tol, (k0, np.max(np.abs(u - expected)), tol)
        assert ctl.samples == WINDOW and ctl.status == 0


def test_c_controller_step_equals_the_python_step_on_the_section_5_run(paper_design, paper_run, tmp_path):
    from omnilpv.export.c_runner import CController, CompilerNotFound

    exported = omnilpv.export_c(paper_design, tmp_path, "double", rate=paper_run.rate)
    try:
        c = CController(exported)
    except CompilerNotFound as exc:
        pytest.skip(f"no C compiler: {exc}")
    py = Controller(paper_design, paper_run.rate)
    for k0 in WINDOWS:
        u_c = _replay(lambda *a: c.step(*a)[1], c.init, paper_run, k0)
        u_py = _replay(py.step, py.init, paper_run, k0)
        tol = _voltage_tolerance(paper_design, paper_run, k0)
        assert np.max(np.abs(u_c - u_py)) <= tol
        assert np.max(np.abs(u_c - paper_run.u[k0 : k0 + WINDOW])) <= tol


# -- one noise stream ----------------------------------------------------------------------------------------


def test_the_noise_stream_is_splitmix64_with_box_muller():
    """The published splitmix64 (Vigna): from state 0 the first output is 0xe220a8397b1dcdaf."""
    state, u = splitmix64(np.uint64(0))
    assert state == 0x9E3779B97F4A7C15
    assert u == (0xE220A8397B1DCDAF >> 11) / 2.0**53
    std = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    qm = np.zeros(6)
    add_noise(np.uint64(9), std, qm)
    np.testing.assert_array_equal(NoiseStream(9, std).measure(np.zeros(6)), qm)
    assert NoiseStream(9, np.zeros(6)).measure(qm) is qm  # no noise: no draw


def test_one_seed_gives_one_noise_stream_in_the_kernels_and_the_numpy_loop(paper_design):
    kw = dict(duration=0.3, noise_std=np.full(6, 2e-3), seed=2**64 - 5)
    compiled, plain = simulate(paper_design, **kw), simulate(paper_design, engine="numpy", **kw)
    from run_tolerances import state_bound, voltage_bound

    dq = state_bound(compiled.q, compiled.t.size)
    np.testing.assert_allclose(plain.q, compiled.q, rtol=0, atol=dq)
    other = simulate(paper_design, **{**kw, "seed": 1})
    assert np.max(np.abs(other.u - compiled.u)) > 100 * voltage_bound(paper_design, dq)


def test_one_seed_gives_one_noise_stream_in_mujoco(paper_design):
    pytest.importorskip("mujoco")
    from omnilpv.plants import MujocoPlant

    std, seed = np.full(6, 2e-3), 123
    run = simulate(paper_design, plant=MujocoPlant(paper_design.params), duration=0.05, noise_std=std, seed=seed)
    stream = NoiseStream(seed, std)
    ctl = Controller(paper_design, run.rate)
    u = _replay(lambda q, *a: ctl.step(stream.measure(q), *a), ctl.init, run, 0)  # the whole 0.05 s run
    np.testing.assert_array_equal(u, run.u)  # the same controller on the same measurements, bit for bit
