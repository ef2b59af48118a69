"""The controller hardware's timing (omnilpv.sim.timing): jitter, computation delay, PWM and a sagging battery.

The numbers come from the physics: a computation delay of a whole period is one sample of input delay; a PWM of b
bits puts every voltage on a grid of ``V / (2**b - 1)``; a battery of internal resistance ``R_b`` behind four
stalled motors of armature resistance ``R`` in parallel is a voltage divider; the bus voltage balances the power
the bridges draw; a uniform jitter of ``+-a`` has variance ``a**2 / 3``. The compiled kernel is held to the plain
NumPy loop within the rounding bound of ``run_tolerances``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from run_tolerances import state_bound

import omnilpv
from omnilpv import Timing
from omnilpv.errors import ConfigError
from omnilpv.robot.wheel_faults import back_emf_constant, wheel_speeds
from omnilpv.sim.kernels import TIMING_COLUMNS, hardware_voltages
from omnilpv.sim.timing import applied_voltages, bus_voltage, sample_offsets

SHORT = 0.6  # [s]: the NumPy loop is the slow one


def test_the_ideal_hardware_is_the_run_without_timing_bit_for_bit(paper_design):
    plain = omnilpv.simulate(paper_design, duration=SHORT, noise_std=np.zeros(6))
    ideal = omnilpv.simulate(paper_design, duration=SHORT, timing=Timing())
    assert np.array_equal(plain.q, ideal.q) and np.array_equal(plain.u, ideal.u)


def test_a_computation_of_one_whole_period_is_one_sample_of_input_delay(paper_design):
    delayed = omnilpv.simulate(paper_design, duration=SHORT, delay=1)
    computed = omnilpv.simulate(paper_design, duration=SHORT, timing=Timing(compute_delay=1.0))
    assert np.array_equal(delayed.q, computed.q)


@pytest.mark.parametrize(
    "timing",
    [
        Timing(jitter=0.2),
        Timing(compute_delay=0.4),
        Timing(pwm_bits=10),
        Timing(battery_level=0.8, battery_resistance=0.3),
        Timing(jitter=0.1, compute_delay=0.5, battery_level=0.9, battery_resistance=0.2),
    ],
    ids=["jitter", "compute", "pwm", "battery", "together"],
)
def test_the_compiled_kernel_equals_the_numpy_loop(paper_design, timing):
    a = omnilpv.simulate(paper_design, duration=SHORT, timing=timing, seed=7)
    b = omnilpv.simulate(paper_design, duration=SHORT, timing=timing, seed=7, engine="numpy")
    steps = a.q.shape[0]
    assert np.max(np.abs(a.q - b.q)) <= state_bound(a.q, steps)


def test_pwm_puts_every_applied_voltage_on_its_grid(paper_design, paper_params):
    bits = 8
    run = omnilpv.simulate(paper_design, duration=SHORT, timing=Timing(pwm_bits=bits, battery_level=0.9))
    step = 0.9 * paper_params.u_max / (2**bits - 1)
    counts = run.u / step
    assert np.max(np.abs(counts - np.round(counts))) < 1e-9
    assert np.max(np.abs(run.u)) <= 0.9 * paper_params.u_max * (1 + 1e-15)
    # the grid is coarse enough to be seen: some voltage moved by a visible part of a step
    plain = omnilpv.simulate(paper_design, duration=SHORT, delay=0, noise_std=np.zeros(6))
    assert np.max(np.abs(plain.u[:100] - np.clip(plain.u[:100], -0.9 * 12, 0.9 * 12))) > 0


def test_a_stalled_start_divides_the_battery_over_the_four_motors(paper_design, paper_params):
    """At t = 0 the robot stands (no back-EMF) and Section 5 saturates all four wheels: the bus is the divider
    ``V_oc (R / 4) / (R / 4 + R_b)``."""
    plain = omnilpv.simulate(paper_design, duration=0.01)
    assert np.allclose(np.abs(plain.u[0]), paper_params.u_max)  # every wheel asks for more than the bus has
    level, rb = 0.9, 0.5
    run = omnilpv.simulate(paper_design, duration=0.01, timing=Timing(battery_level=level, battery_resistance=rb))
    v_oc = level * paper_params.u_max
    divider = v_oc * (paper_params.R / 4) / (paper_params.R / 4 + rb)
    assert np.allclose(np.abs(run.u[0]), divider, rtol=1e-13)


def _random_cases(rng, params, n=300):
    for _ in range(n):
        q = np.array([0.0, rng.normal(0, 0.8), 0.0, rng.normal(0, 0.8), rng.uniform(-4, 4), rng.normal(0, 2.0)])
        u = rng.uniform(-1.3, 1.3, 4) * params.u_max
        yield q, u


def test_the_bus_voltage_balances_the_power_the_bridges_draw(paper_params, rng):
    """``V (V_oc - V) = R_b sum_j u_j (u_j - e_j) / R`` for the applied voltages, and the kernel's iteration finds
    the same bus as the NumPy search over every set of saturated wheels."""
    timing = Timing(battery_level=0.85, battery_resistance=0.4)
    row = timing.row(paper_params)
    v_oc = 0.85 * paper_params.u_max
    out = np.empty(4)
    checked = 0
    for q, u in _random_cases(rng, paper_params):
        emf = back_emf_constant(paper_params) * wheel_speeds(q, paper_params)
        v = bus_voltage(timing, paper_params, q, u)
        ua = applied_voltages(timing, paper_params, q, u)
        power = float(np.sum(ua * (ua - emf))) / paper_params.R
        assert v * (v_oc - v) == pytest.approx(timing.battery_resistance * power, rel=1e-9, abs=1e-9)
        assert np.all(np.abs(ua) <= v * (1 + 1e-15))
        v_kernel = hardware_voltages(row, q, u, out)
        assert v_kernel == pytest.approx(v, rel=1e-12)
        assert np.allclose(out, ua, rtol=1e-12, atol=1e-12)
        checked += 1
    assert checked == 300


def test_jitter_is_uniform_within_its_bound(paper_params):
    jitter, dt, n = 0.3, 1e-3, 40_000
    eps = sample_offsets(Timing(jitter=jitter), 11, n, dt)
    a = jitter * dt
    assert eps[0] == 0.0 and np.all(np.abs(eps) <= a)
    x = eps[1:]
    # mean 0 and variance a^2 / 3, each within 5 standard errors (Var X = a^2/3, Var X^2 = 4 a^4 / 45)
    assert abs(np.mean(x)) < 5 * math.sqrt(a * a / 3 / x.size)
    assert abs(np.mean(x * x) - a * a / 3) < 5 * math.sqrt(4 * a**4 / 45 / x.size)
    assert not np.array_equal(eps, sample_offsets(Timing(jitter=jitter), 12, n, dt))


def test_a_batch_run_is_the_single_run_of_its_seed_and_timing(paper_design):
    timings = [Timing(jitter=0.2), Timing(pwm_bits=6, battery_resistance=0.3)]
    batch = omnilpv.simulate_batch(paper_design, duration=SHORT, timing=timings, seed=5, record_rate=1000.0)
    for r, timing in enumerate(timings):
        one = omnilpv.simulate(paper_design, duration=SHORT, timing=timing, seed=5 + r)
        assert np.array_equal(batch.q[r], one.q)
    assert not np.array_equal(batch.q[0], batch.q[1])


def test_the_timing_row_holds_the_plant_physics(paper_params):
    row = dict(zip(TIMING_COLUMNS, Timing(pwm_bits=12, battery_level=0.5).row(paper_params), strict=True))
    assert row["pwm_levels"] == 4095 and row["battery_voltage"] == 0.5 * paper_params.u_max
    assert row["emf_constant"] == paper_params.Kt * paper_params.l / paper_params.r and row["active"] == 1.0
    assert Timing().row(paper_params)[-1] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"jitter": -0.1}, "timing jitter"),
        ({"jitter": 0.5}, "timing jitter"),
        ({"jitter": math.nan}, "timing jitter"),
        ({"compute_delay": 1.5}, "timing compute_delay"),
        ({"pwm_bits": 1}, "timing pwm_bits"),
        ({"pwm_bits": 2.5}, "timing pwm_bits"),
        ({"pwm_bits": True}, "timing pwm_bits"),
        ({"battery_level": 0.0}, "timing battery_level"),
        ({"battery_level": 1.2}, "timing battery_level"),
        ({"battery_resistance": -1.0}, "timing battery_resistance"),
        ({"battery_resistance": "0.1"}, "timing battery_resistance"),
    ],
)
def test_bad_hardware_is_refused_by_name(kwargs, named):
    with pytest.raises(ConfigError, match=named):
        Timing(**kwargs)


def test_bad_timing_arguments_are_refused(paper_design):
    with pytest.raises(ConfigError, match="unknown key 'bits'"):
        Timing.from_mapping({"bits": 8})
    with pytest.raises(ConfigError, match="timing must be an omnilpv.Timing"):
        omnilpv.simulate(paper_design, duration=0.01, timing={"jitter": 0.1})  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"timing\[2\] must be an omnilpv.Timing"):
        omnilpv.simulate_batch(paper_design, n_runs=3, duration=0.01, timing=(Timing(), Timing(), "x"))
    with pytest.raises(ConfigError, match="engine must be one of"):
        omnilpv.simulate(paper_design, duration=0.01, timing=Timing(jitter=0.1), engine="gpu")


def test_timing_with_fault_tolerance_is_refused(paper_design):
    from omnilpv import FTC

    with pytest.raises(ConfigError, match="timing runs without ftc"):
        omnilpv.simulate(paper_design, duration=0.01, timing=Timing(jitter=0.1), ftc=FTC())


# -- as campaign factors and in experiment files -------------------------------------------------------------

CAMPAIGN = {
    "seed": 3,
    "runs": 12,
    "chunk_size": 6,
    "duration": 2.0,
    "design": {"sigma": 0.1},
    "timing": {
        "jitter": [0.0, 0.2],
        "compute_delay": [0.0, 0.5],
        "pwm_bits": [0, 8],
        "battery_level": [1.0, 0.8],
        "battery_resistance": [0.0, 0.3],
    },
}


def test_timing_factors_are_drawn_stored_reproduced_and_tabled(tmp_path):
    from omnilpv.studies.campaign import CampaignSpec, load_results, rerun, run_campaign

    spec = CampaignSpec.from_dict(CAMPAIGN)
    summary = run_campaign(spec, tmp_path, in_process=True)
    assert summary["runs_done"] == 12
    rows = load_results(tmp_path).to_pylist()
    for key, column in (
        ("jitter", "jitter"),
        ("compute_delay", "compute_delay"),
        ("pwm_bits", "pwm_bits"),
        ("battery_level", "battery_level"),
        ("battery_resistance", "battery_resistance_ohm"),
    ):
        drawn = {r[column] for r in rows}
        assert drawn <= set(CAMPAIGN["timing"][key]) and len(drawn) == 2  # 12 runs draw both values
        table = summary["success_by"][column]
        assert set(table) == {str(v) for v in drawn} and all(0.0 <= v <= 1.0 for v in table.values())
    timed = next(r for r in rows if r["pwm_bits"] == 8 and r["jitter"] > 0)
    _, _, again = rerun(tmp_path, timed["run"])
    assert again.metrics["final_position_error_m"][0] == timed["final_position_error_m"]


def test_a_spec_without_timing_draws_what_it_always_drew(paper_design):
    from omnilpv.studies.campaign import CampaignSpec, draw_run

    with_timing = CampaignSpec.from_dict(CAMPAIGN)
    without = CampaignSpec.from_dict({k: v for k, v in CAMPAIGN.items() if k != "timing"})
    timing_keys = {"jitter", "compute_delay", "pwm_bits", "battery_level", "battery_resistance_ohm"}
    for run in range(5):
        a, b = draw_run(with_timing, paper_design.params, run), draw_run(without, paper_design.params, run)
        assert {k: v for k, v in a.items() if k not in timing_keys} == {
            k: v for k, v in b.items() if k not in timing_keys
        }
        assert (b["jitter"], b["pwm_bits"], b["battery_level"]) == (0.0, 0, 1.0)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"jitter": [0.6]}, "jitter"),
        ({"pwm_bits": [1]}, "pwm_bits must be 0"),
        ({"pwm_bits": [8.5]}, "pwm_bits"),
        ({"battery_level": [0.0]}, "battery_level"),
        ({"battery_resistance": [math.nan]}, "battery_resistance"),
        ({"bits": [8]}, "unknown key"),
    ],
)
def test_bad_timing_factors_name_the_field(change, match):
    from omnilpv.studies.campaign import CampaignSpec

    with pytest.raises(ConfigError, match=match):
        CampaignSpec.from_dict({**CAMPAIGN, "timing": change})


def test_an_experiment_file_takes_a_timing_table(tmp_path):
    from omnilpv.studies.experiment import Experiment

    exp = Experiment.from_dict({"simulation": {"duration": 0.5}, "timing": {"pwm_bits": 10, "jitter": 0.1}})
    assert exp.timing == Timing(pwm_bits=10, jitter=0.1)
    with pytest.raises(ConfigError, match=r"\[timing\]: timing compute_delay"):
        Experiment.from_dict({"timing": {"compute_delay": 2}})
    with pytest.raises(ConfigError, match=r"\[timing\] runs on plant = 'model'"):
        Experiment.from_dict({"simulation": {"plant": "mujoco"}, "timing": {"jitter": 0.1}})


def test_an_experiment_of_another_base_takes_timing_and_faults_of_its_wheels(tmp_path):
    from omnilpv.studies.experiment import Experiment

    robot = {"structure": "rigid", "ring": {"angles_deg": [0.0, 120.0, 240.0], "radius": 0.1}}
    assert Experiment.from_dict({"robot": robot, "timing": {"jitter": 0.1}}).timing == Timing(jitter=0.1)
    assert Experiment.from_dict({"robot": robot, "timing": {}}).timing.ideal  # the ideal hardware is no timing
    exp = Experiment.from_dict({"robot": robot, "faults": [{"wheel": 2, "kind": "lost", "time": 1.0}]})
    assert exp.faults[0].wheel == 2  # its wheel faults run (the compiled loop of any base)
    with pytest.raises(ConfigError, match=r"\[\[faults\]\]\[0\]\.wheel = 3: the robot has 3 wheels \(0\.\.2\)"):
        Experiment.from_dict({"robot": robot, "faults": [{"wheel": 3, "kind": "lost", "time": 1.0}]})
