"""Bases other than the paper's ring, from design to tracking: the three example robots (three omni wheels at
120 deg, a RoboCup layout, a mecanum platform) and random layouts of 3 to 8 wheels each get their own design,
certified independently, re-checked on reload, and run on the model of their wheels
(:func:`omnilpv.robot.dynamics`) in the compiled loop of any base, which the NumPy loop checks. The run's first seconds must close the loop: the error that starts at the
circle's radius shrinks; the 20 s targets (<= 5 mm) are the slow tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import omnilpv
from omnilpv.cli import main
from omnilpv.control.design import Design
from omnilpv.errors import ConfigError
from omnilpv.robot import RobotParams
from omnilpv.robot.geometry import Wheel, WheelLayout
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BASES = ("three_wheel", "robocup", "mecanum")


#: The RoboCup layout's box has 16 vertices (its design takes 4 s): the slow tests run it.
FAST = ("three_wheel", "mecanum")


@pytest.fixture(scope="module")
def designs():
    return _designs(FAST)


def _designs(names):
    out = {}
    for name in names:
        exp = Experiment.from_toml(EXAMPLES / f"{name}.toml")
        out[name] = (exp, exp.make_design())
    return out


@pytest.mark.parametrize("name", FAST)
def test_each_example_base_gets_a_certified_design_that_reloads(designs, name):
    exp, d = designs[name]
    assert exp.params.structure == "rigid" and not exp.params.is_paper_ring
    assert d.certificate.passed and d.gains.shape[2] == exp.params.n_wheels
    again = Design.from_dict(json.loads(json.dumps(d.to_dict())))  # through JSON, re-certified
    assert np.array_equal(again.gains, d.gains) and again.certificate.passed
    edited = d.to_dict()
    edited["regions"][0]["K"][0][0][0] *= 1.5
    with pytest.raises(omnilpv.CertificateError):
        Design.from_dict(edited)


@pytest.mark.parametrize("name", FAST)
def test_each_example_base_closes_the_loop(designs, name):
    exp, d = designs[name]
    run = omnilpv.simulate(d, exp.trajectory, duration=1.2, rate=exp.rate, plant=exp.params)
    assert run.engine == "compiled" and run.u.shape == (1201, exp.params.n_wheels)
    start = float(np.hypot(run.desired[0, 0] - run.q[0, 0], run.desired[0, 1] - run.q[0, 2]))
    assert run.metrics["final_position_error_m"] < 0.05 * start  # 1 m to the circle, closed in 1.2 s
    assert np.max(np.abs(run.u)) <= exp.params.u_max


@pytest.mark.parametrize("name", FAST)
def test_the_compiled_loop_of_a_base_is_the_numpy_loop(designs, name):
    """The same law in two arithmetics (explicit sums against matrix products and a pseudo-inverse per sample):
    they may part by rounding only. A few ulps a step, carried by a stable loop over 300 samples, stays far
    below 1e-9 of each signal's scale (the issue's bound for a path that is not the same code)."""
    exp, d = designs[name]
    n_wheels = exp.params.n_wheels
    kw = dict(duration=0.3, rate=exp.rate, noise_std=np.full(6, 1e-3), delay=2, substeps=2)
    compiled = omnilpv.simulate(d, exp.trajectory, seed=7, **kw)
    numpy_loop = omnilpv.simulate(d, exp.trajectory, seed=7, engine="numpy", **kw)
    assert compiled.engine == "compiled" and numpy_loop.engine == "numpy"
    for field in ("q", "qr", "u", "ur"):
        a, b = getattr(compiled, field), getattr(numpy_loop, field)
        assert a.shape == b.shape and np.allclose(a, b, rtol=0.0, atol=1e-9 * np.max(np.abs(b))), field
    assert np.array_equal(compiled.saturated, numpy_loop.saturated)
    batch = omnilpv.simulate_batch(d, exp.trajectory, n_runs=2, seed=[7, 8], record_rate=exp.rate, **kw)
    assert batch.engine == "compiled" and batch.u.shape == (2, 301, n_wheels)
    assert np.array_equal(batch.q[0], compiled.q) and np.array_equal(batch.u[0], compiled.u)  # one per-run loop
    assert not np.array_equal(batch.q[1], compiled.q)  # seed 8: another noise stream
    peaks = [batch.metrics[f"peak_voltage_{j}_V"][0] for j in range(n_wheels)]
    assert f"peak_voltage_{n_wheels}_V" not in batch.metrics
    assert peaks == compiled.metrics["peak_voltage_V"] == list(np.max(np.abs(compiled.u), axis=0))
    assert batch.metrics["final_position_error_m"][0] == compiled.metrics["final_position_error_m"]


def test_what_a_base_of_its_own_cannot_run_is_refused_by_name(designs):
    _, d = designs["three_wheel"]
    with pytest.raises(ConfigError, match="plant has 4 wheels"):
        omnilpv.simulate(d, duration=0.1, plant=RobotParams.paper())
    from omnilpv.fault.ftc import FTC

    with pytest.raises(ConfigError, match="ftc runs in engine 'compiled' only"):
        omnilpv.simulate(d, duration=0.1, engine="numpy", ftc=FTC())
    with pytest.raises(ConfigError, match="plant has 4 wheels"):
        omnilpv.simulate_batch(d, duration=0.1, plant=[RobotParams.paper(), d.params])


def random_layout(rng: np.random.Generator) -> WheelLayout:
    """3 to 8 omni wheels at random angles on a circle of random radius, driving along random directions
    (redrawn until they span every twist)."""
    while True:
        n = int(rng.integers(3, 9))
        angles = np.sort(rng.uniform(0.0, 360.0, n))
        radius = rng.uniform(0.06, 0.2)
        wheels = []
        for a in angles:
            t = np.radians(a)
            drive = a + 90.0 + rng.uniform(-25.0, 25.0)
            wheels.append(Wheel(x=radius * np.cos(t), y=radius * np.sin(t), drive_deg=drive, free_deg=90.0))
        try:
            return WheelLayout(tuple(wheels))
        except ConfigError:
            continue


@pytest.mark.slow  # 3.4 s: a design whose poles ask for a faster loop, run at its own rate
@pytest.mark.parametrize("seed", [2])
def test_a_random_base_designs_certifies_reloads_and_tracks(seed):
    rng = np.random.default_rng(seed)
    layout = random_layout(rng)
    params = RobotParams.from_mapping(
        {
            **RobotParams.paper().to_dict(),
            "structure": "rigid",
            "wheels": [{"x": w.x, "y": w.y, "drive_deg": w.drive_deg, "free_deg": w.free_deg} for w in layout.wheels],
        }
    )
    d = omnilpv.design(params, sigma=0.3, objective="feasibility")
    assert d.certificate.passed and Design.from_dict(d.to_dict()).certificate.passed
    circle = omnilpv.Circle(radius=1.0, period=20.0)
    rate = max(1000.0, float(np.ceil(d.min_rate_hz)))  # the design's own bound on the sample rate
    start = circle.initial_reference_state()
    run = omnilpv.simulate(d, circle, duration=2.0, rate=rate, initial_state=start, plant=params)
    assert run.metrics["max_position_error_m"] < 0.01  # started on the circle: it stays on it


@pytest.mark.slow  # three 20 s runs in the NumPy loop, about 15 s each
@pytest.mark.parametrize("name", BASES)
def test_each_example_ends_within_5_mm_of_its_circle(tmp_path, name):
    out = tmp_path / name
    assert main(["run", "--config", str(EXAMPLES / f"{name}.toml"), "--out", str(out), "--no-animation"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["certificate"]["passed"] and metrics["final_position_error_m"] <= 5e-3


def test_the_logs_of_a_three_wheel_run_hold_three_voltages(designs, tmp_path):
    exp, d = designs["three_wheel"]
    run = omnilpv.simulate(d, exp.trajectory, duration=0.05, plant=exp.params)
    path = run.to_csv(tmp_path / "trajectory.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[16:] == ["u0", "u1", "u2", "ur0", "ur1", "ur2"]
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (run.t.size, 22)
    assert np.allclose(table[:, 16:19], run.u, rtol=1e-11, atol=1e-12)  # %.12g
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    from omnilpv.export.mcaplog import write_mcap

    mcap_path = write_mcap(run, tmp_path / "trajectory.mcap")
    with open(mcap_path, "rb") as f:
        voltages = [json.loads(m.data) for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/voltages"]
    assert voltages and set(voltages[0]) >= {"u0", "u1", "u2"} and "u3" not in voltages[0]


def test_a_campaign_of_a_base_runs_in_its_compiled_loop_and_reruns(designs, tmp_path):
    """A campaign of the three-wheel design (parameters off by 5 %, noise, a sample of delay): every run in the
    compiled loop of any base, one peak column per wheel, and a stored run rerun to the same final error."""
    from omnilpv.studies.campaign import CampaignSpec, load_results, rerun, run_campaign

    exp, d = designs["three_wheel"]
    design_file = d.save(tmp_path / "three_wheel.json")
    spec_dict = {
        "seed": 3,
        "runs": 8,
        "chunk_size": 4,
        "duration": 1.0,
        "success_threshold_m": 0.5,
        "design": {"design_file": str(design_file)},
        "trajectory": {"kind": "circle", "radius": 1.0, "period": 20.0},
        "uncertainty": {"levels": [0.0, 0.05], "distribution": "uniform"},
        "noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02], "levels": [0.0, 1.0]},
        "delay": {"samples": [0, 1]},
        "faults": {"probability": 0.5, "stuck_probability": 0.5, "effectiveness": [0.3, 0.8], "time": [0.2, 0.6]},
    }
    spec = CampaignSpec.from_dict(spec_dict)
    summary = run_campaign(spec, tmp_path / "campaign", in_process=True)
    assert summary["runs_done"] == 8 and summary["failed_chunks"] == []
    rows = load_results(tmp_path / "campaign").to_pylist()
    assert {"peak_voltage_0_V", "peak_voltage_2_V"} <= set(rows[0]) and "peak_voltage_3_V" not in rows[0]
    assert all(r["status"] == 0 and r["peak_voltage_2_V"] <= exp.params.u_max for r in rows)
    faulty = [r["fault_wheel"] for r in rows if r["fault_wheel"] >= 0]
    assert faulty and set(faulty) <= {0, 1, 2}  # drawn among the base's own wheels
    worst = max(rows, key=lambda r: r["final_position_error_m"])
    _, _, batch = rerun(tmp_path / "campaign", worst["run"])
    assert batch.engine == "compiled" and batch.u.shape[-1] == 3
    assert batch.metrics["final_position_error_m"][0] == pytest.approx(worst["final_position_error_m"], abs=1e-12)


def test_a_lost_wheel_of_a_base_pushes_nothing_and_a_stuck_one_its_voltage():
    """The faulty plant of any base from the physics of one wheel: a lost wheel (no torque, no back-EMF braking)
    contributes no force, so the base moves as the same base without that wheel; a stuck wheel is driven at its
    voltage whatever it is commanded. Both to the rounding of the sums."""
    from omnilpv.robot.dynamics import dynamics
    from omnilpv.robot.wheel_faults import WheelFault, faulty_robot_derivative

    params = Experiment.from_toml(EXAMPLES / "mecanum.toml").params
    rng = np.random.default_rng(4)
    q, u = rng.normal(size=6) * [1, 0.5, 1, 0.5, 3, 1], rng.uniform(-12, 12, 4)
    without = RobotParams.from_mapping(
        {
            **params.to_dict(),
            "wheels": [dict(params.to_dict()["wheels"][j]) for j in (0, 2, 3)],
        }
    )
    lost = faulty_robot_derivative(q, u, 1.0, [WheelFault(1, "lost", time=0.5)], params)
    assert np.allclose(lost, dynamics(without, q, u[[0, 2, 3]]), rtol=1e-12, atol=1e-12)
    stuck = faulty_robot_derivative(q, u, 1.0, [WheelFault(3, "stuck", voltage=-5.0, time=0.5)], params)
    assert np.allclose(stuck, dynamics(params, q, np.r_[u[:3], -5.0]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", FAST)
def test_wheel_faults_of_a_base_run_compiled_as_in_the_numpy_loop(designs, name):
    """Each kind of fault, with a ramp, in the compiled loop of any base against the NumPy loop: apart by rounding
    only (1e-9 of each signal's scale; measured 2e-14)."""
    from omnilpv.robot.wheel_faults import WheelFault

    exp, d = designs[name]
    faults = [
        WheelFault(1, "lost", time=0.1),
        WheelFault(0, "stuck", voltage=-5.0, time=0.05, ramp=0.1),
        WheelFault(2, "effectiveness", gamma=0.5, time=0.1),
    ]
    for fault in faults:
        kw = dict(duration=0.3, rate=exp.rate, faults=[fault], substeps=2)
        compiled = omnilpv.simulate(d, exp.trajectory, **kw)
        numpy_loop = omnilpv.simulate(d, exp.trajectory, engine="numpy", **kw)
        assert compiled.engine == "compiled"
        for field in ("q", "qr", "u", "ur"):
            a, b = getattr(compiled, field), getattr(numpy_loop, field)
            assert np.allclose(a, b, rtol=0.0, atol=1e-9 * np.max(np.abs(b))), (fault.kind, field)
    with pytest.raises(ConfigError, match=rf"wheel = {exp.params.n_wheels}: the robot has {exp.params.n_wheels}"):
        omnilpv.simulate(d, duration=0.1, faults=[WheelFault(exp.params.n_wheels, "lost", time=0.05)])


def test_the_bus_of_a_base_balances_the_power_its_wheels_draw():
    """The battery's bus voltage under a base's wheels, from its defining balance: ``V_oc - V = R_b I`` with the
    battery current ``I = sum_j (a_j / V) i_j`` (power in equals power out), ``a_j`` the applied voltage (the command
    clipped to the bus) and ``i_j = (a_j - kappa_j w_j) / R_j`` each wheel's armature current at its rim speed
    ``w_j`` (one wheel with a motor of its own resistance)."""
    from omnilpv.robot.wheel_faults import back_emf_constants, wheel_speeds
    from omnilpv.sim.timing import applied_voltages, bus_voltage

    base = Experiment.from_toml(EXAMPLES / "mecanum.toml").params
    wheels = base.to_dict()["wheels"]
    wheels[2] = {**wheels[2], "R": 2.5 * base.R}
    params = RobotParams.from_mapping({**base.to_dict(), "wheels": wheels})
    timing = omnilpv.Timing(battery_level=0.8, battery_resistance=0.4)
    rng = np.random.default_rng(9)
    resistance = np.array([base.R, base.R, 2.5 * base.R, base.R])
    for _ in range(50):
        q = rng.normal(size=6) * [1, 0.6, 1, 0.6, 3, 2]
        u = rng.uniform(-14, 14, 4)
        v = bus_voltage(timing, params, q, u)
        applied = np.clip(u, -v, v)
        current = (applied - back_emf_constants(params) * wheel_speeds(q, params)) / resistance
        v_oc = timing.battery_level * params.u_max
        assert v_oc - v == pytest.approx(timing.battery_resistance * float(applied @ current) / v, abs=1e-9)
        assert np.array_equal(applied_voltages(timing, params, q, u), applied)  # no PWM: the clipped commands


@pytest.mark.parametrize("name", FAST)
def test_the_timing_of_a_base_runs_compiled_as_in_the_numpy_loop(designs, name):
    """Jitter, a computation delay, PWM and a sagging battery, with a wheel fault, in the compiled loop of any base
    against the NumPy loop: apart by rounding only (1e-9 of each signal's scale; measured 2e-14)."""
    from omnilpv.robot.wheel_faults import WheelFault

    exp, d = designs[name]
    timing = omnilpv.Timing(jitter=0.2, compute_delay=0.5, pwm_bits=10, battery_level=0.7, battery_resistance=0.3)
    kw = dict(duration=0.3, rate=exp.rate, timing=timing, seed=3, substeps=2, faults=[WheelFault(1, "lost", time=0.1)])
    compiled = omnilpv.simulate(d, exp.trajectory, **kw)
    numpy_loop = omnilpv.simulate(d, exp.trajectory, engine="numpy", **kw)
    ideal = omnilpv.simulate(d, exp.trajectory, **{**kw, "timing": None})
    assert compiled.engine == "compiled" and not np.array_equal(compiled.u, ideal.u)
    for field in ("q", "qr", "u", "ur"):
        a, b = getattr(compiled, field), getattr(numpy_loop, field)
        assert np.allclose(a, b, rtol=0.0, atol=1e-9 * np.max(np.abs(b))), field
    assert np.max(np.abs(compiled.u)) <= timing.battery_level * exp.params.u_max  # the bus caps every voltage


@pytest.mark.slow
def test_a_fault_campaign_of_a_base_runs_the_fault_tolerant_loop(designs, tmp_path):
    """``[faults] ftc = true`` on three wheels: every run a second time in the fault-tolerant loop of any base, with
    the bank the wheels allow (reversed and partial actuators: a lost wheel of three cannot be hidden)."""
    from omnilpv.studies.campaign import CampaignSpec, load_results, run_campaign

    exp, d = designs["three_wheel"]
    spec = CampaignSpec.from_dict(
        {
            "seed": 5,
            "runs": 6,
            "chunk_size": 6,
            "duration": 4.0,
            "success_threshold_m": 0.05,
            "design": {"design_file": str(d.save(tmp_path / "three_wheel.json"))},
            "trajectory": {"kind": "circle", "radius": 1.0, "period": 20.0},
            "noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02], "levels": [1.0]},
            "faults": {"probability": 1.0, "ftc": True, "kinds": ["effectiveness", "reversed"], "time": [1.0, 2.0]},
        }
    )
    summary = run_campaign(spec, tmp_path / "campaign", in_process=True)
    assert summary["runs_done"] == 6 and summary["failed_chunks"] == []
    rows = load_results(tmp_path / "campaign").to_pylist()
    for r in rows:  # each fault detected after its onset (within two windows), isolated and hidden
        assert r["det_detected"] and r["det_wheel"] == r["fault_wheel"], r
        assert 0.0 < r["det_time_s"] - r["fault_time_s"] <= 0.1, r
        assert r["det_va_class"] == ("reversed" if r["fault_kind"] == "reversed" else "partial"), r
        assert r["ftc_success"] and r["ftc_final_position_error_m"] < 5e-3, r
    assert not all(r["success"] for r in rows)  # a reversed wheel loses the circle without the switch
