"""Fault detection, isolation and estimation; the fault-tolerant loop against the nominal one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom

import omnilpv
from omnilpv import simulate_batch
from omnilpv.control.virtual_actuator import virtual_actuator_bank
from omnilpv.errors import ConfigError
from omnilpv.fault import DetectorConfig, detect
from omnilpv.fault.ftc import FTC
from omnilpv.robot.wheel_faults import WheelFault

#: The realistic sensor noise of the campaign examples (m, m/s, m, m/s, rad, rad/s).
NOISE = np.array([0.002, 0.01, 0.002, 0.01, 0.005, 0.02])
#: A circle driven at 45 degrees to the wheels: every wheel carries load, no velocity component near zero.
DIAGONAL = omnilpv.Circle(heading_offset=math.pi / 4)


def _noisy(q, rng):
    return q + rng.normal(size=q.shape) * NOISE


@pytest.fixture(scope="module")
def diagonal_run(paper_design):
    return omnilpv.simulate(paper_design, DIAGONAL, initial_state=DIAGONAL.initial_reference_state())


def test_false_alarm_rate_is_the_stated_one(paper_design, diagonal_run):
    """No bound is active on this run (every velocity far from zero, exact parameters): the window
    statistic is chi-square(3), so alarms ~ Binomial(decisions, alpha); 99.9 % two-sided band."""
    alpha = 0.02
    cfg = DetectorConfig(noise_std=tuple(NOISE), false_alarm_rate=alpha)
    rng = np.random.default_rng(11)
    alarms = decisions = 0
    for _ in range(6):
        det = detect(
            diagonal_run.t, _noisy(diagonal_run.q, rng), diagonal_run.u, paper_design.params, config=cfg, latch=False
        )
        alarms += det.alarms
        decisions += det.decisions
    lo, hi = binom.ppf(0.0005, decisions, alpha), binom.ppf(0.9995, decisions, alpha)
    assert decisions == 6 * 400
    assert lo <= alarms <= hi, (alarms, lo, hi)


def test_false_alarm_rate_is_a_bound_where_coulomb_signs_are_unknown(paper_design, paper_run):
    """On the Section 5 circle the front velocity stays near zero: its Coulomb term is bounded, not
    predicted, and the rate can only fall below alpha."""
    alpha = 0.02
    cfg = DetectorConfig(noise_std=tuple(NOISE), false_alarm_rate=alpha)
    rng = np.random.default_rng(12)
    alarms = decisions = 0
    for _ in range(4):
        det = detect(paper_run.t, _noisy(paper_run.q, rng), paper_run.u, paper_design.params, config=cfg, latch=False)
        alarms += det.alarms
        decisions += det.decisions
    assert alarms <= binom.ppf(0.9995, decisions, alpha)


@pytest.mark.parametrize("wheel", range(4))
def test_every_lost_wheel_is_detected_and_isolated(paper_design, wheel):
    onset = 6.0
    run = omnilpv.simulate(
        paper_design,
        DIAGONAL,
        duration=9.0,
        initial_state=DIAGONAL.initial_reference_state(),
        faults=[WheelFault(wheel, "lost", time=onset)],
    )
    cfg = DetectorConfig(noise_std=tuple(NOISE))  # alpha = 1e-6 per 50-sample window
    det = detect(run.t, _noisy(run.q, np.random.default_rng(wheel)), run.u, paper_design.params, config=cfg)
    assert det.detected and det.wheel == wheel
    assert 0.0 < det.delay_s(onset) <= 2 * cfg.window / 1000.0  # within two windows (0.1 s)
    assert det.kind == "effectiveness" and abs(det.gamma) < 0.15


def test_detectable_load_is_the_noncentral_chi_square_power_of_the_rotation_channel(paper_params):
    """Oracle: a lost wheel's armature voltage a drives the rotation by b3 a; over a 50 ms window the
    rotation residual gains b3 a T against end-sample noise sqrt(2) sigma_omega, so the statistic is
    non-central chi-square(3) with lambda = (b3 a T / (sqrt(2) sigma_omega))^2 (prediction noise ~1e-3 of it)."""
    from scipy.stats import chi2, ncx2

    from omnilpv.fault.detection import detectable_load

    cfg = DetectorConfig(noise_std=tuple(NOISE))
    a = detectable_load(cfg, paper_params)
    lam = (paper_params.coefficients().b3 * 0.05 * a / (math.sqrt(2.0) * NOISE[5])) ** 2
    assert ncx2.sf(chi2.isf(1e-6, 3), 3, lam) == pytest.approx(0.999, abs=1e-3)
    assert detectable_load(cfg, paper_params, power=0.5) < a  # a lower power asks for less load


def test_every_lost_wheel_carrying_the_detectable_load_is_detected_within_two_windows(paper_design, paper_params):
    """The stated delay, conditional on the load: on the Section 5 circle a lost wheel whose armature
    voltage over the first whole window after the onset reaches detectable_load (1.33 V here) raises
    the alarm when that window closes (delay <= 0.1 s), with probability >= 0.999 per run. Wheels 1 and 3
    carry ~0.3 and ~0.8 V there (the robot moves along its normal): no delay is stated for them."""
    from omnilpv.fault.detection import detectable_load
    from omnilpv.robot.wheel_faults import back_emf_constant, wheel_speeds

    cfg = DetectorConfig(noise_std=tuple(NOISE))  # alpha = 1e-6 per window
    need = detectable_load(cfg, paper_params)
    kappa, onset, k0 = back_emf_constant(paper_params), 8.0, 8000
    promised = []
    for wheel in range(4):
        run = omnilpv.simulate(paper_design, duration=8.5, faults=[WheelFault(wheel, "lost", time=onset)])
        load = np.mean(
            [run.u[k, wheel] - kappa * wheel_speeds(run.q[k], paper_params)[wheel] for k in range(k0, k0 + cfg.window)]
        )
        if abs(load) < need:
            continue
        promised.append(wheel)
        for seed in range(5):
            det = detect(run.t, _noisy(run.q, np.random.default_rng(100 + seed)), run.u, paper_params, config=cfg)
            assert det.detected and 0.0 < det.delay_s(onset) <= 2 * cfg.window / 1000.0, (wheel, seed)
            assert det.wheel == wheel
    assert promised == [0, 2]  # the loaded wheels on this circle (|a| ~ 4.0 and 2.1 V)


@pytest.mark.parametrize(
    "fault, kind, value",
    [
        (WheelFault(0, "effectiveness", gamma=0.5, time=8.0), "effectiveness", 0.5),
        (WheelFault(2, "stuck", voltage=6.0, time=8.0), "stuck", 6.0),
        (WheelFault(0, "stuck", voltage=0.0, time=8.0), "stuck", 0.0),
        (WheelFault(2, "reversed", time=8.0), "reversed", -1.0),
    ],
)
def test_fault_kind_and_size_are_estimated(paper_design, fault, kind, value):
    run = omnilpv.simulate(paper_design, duration=10.0, faults=[fault])
    det = detect(
        run.t,
        _noisy(run.q, np.random.default_rng(3)),
        run.u,
        paper_design.params,
        config=DetectorConfig(noise_std=tuple(NOISE)),
    )
    assert det.detected and det.wheel == fault.wheel and det.kind == kind
    estimate = det.voltage if kind == "stuck" else det.gamma
    assert estimate == pytest.approx(value, abs=0.5 if kind == "stuck" else 0.1)


def test_detector_input_checks(paper_design, paper_run):
    with pytest.raises(ConfigError, match="false_alarm_rate"):
        DetectorConfig(false_alarm_rate=0.0)
    with pytest.raises(ConfigError, match="noise_std"):
        DetectorConfig(noise_std=(1.0, 2.0))
    with pytest.raises(ConfigError, match="agree"):
        detect(paper_run.t, paper_run.q[:-1], paper_run.u, paper_design.params)


@pytest.fixture(scope="module")
def wheel0_bank(paper_design):
    return virtual_actuator_bank(paper_design, wheels=(0,), kinds=("lost", "reversed"))


def test_reconfigured_loop_tracks_where_the_nominal_one_degrades(paper_design, wheel0_bank):
    """Section 5 circle, wheel 0 failing at 8 s, realistic noise. The lost wheel: with the nominal
    controller alone the robot settles off the path (about 1.7 cm); with FTC within 1 cm. Reversed
    polarity: the nominal loop loses the circle (error of the order of the radius); with FTC within 1 cm."""
    faults = [WheelFault(0, "lost", time=8.0), WheelFault(0, "reversed", time=8.0)]
    det = DetectorConfig(noise_std=tuple(NOISE))
    kw = dict(faults=faults, noise_std=NOISE)
    nominal = simulate_batch(paper_design, ftc=FTC(wheel0_bank, detector=det, reconfigure=False), **kw)
    ftc = simulate_batch(paper_design, ftc=FTC(wheel0_bank, detector=det), **kw)
    assert np.all(nominal.metrics["status"] == 0) and np.all(ftc.metrics["status"] == 0)
    assert nominal.metrics["final_position_error_m"][0] > 0.01
    assert nominal.metrics["final_position_error_m"][1] > 0.3
    assert np.all(ftc.metrics["final_position_error_m"] < 0.01)
    assert list(ftc.detection["va_class"]) == ["lost", "reversed"]
    assert np.all(ftc.detection["wheel"] == 0)
    assert np.all(ftc.detection["detection_time_s"] - 8.0 <= 0.1)
    assert np.all(ftc.detection["switch_time_s"] > ftc.detection["detection_time_s"])


@pytest.mark.parametrize("ramp", [0.0, 0.3])
def test_a_stuck_wheel_is_told_from_a_weak_one_by_the_refit_across_the_switch(paper_design, wheel0_bank, ramp):
    """Wheel 0 stuck at -2 V on the circle, parameter bounds of 10 %: before the switch the command
    barely moves and "stuck at -2 V" and "weakened" explain the windows alike; the virtual actuator
    then changes the wheel's command, which a stuck wheel ignores. The refit across the switch names
    it stuck at its true voltage, and the hidden fault leaves the robot within the lost wheel's 1 cm."""
    cfg = DetectorConfig(noise_std=tuple(NOISE), model_uncertainty=0.1)
    res = simulate_batch(
        paper_design,
        faults=[[WheelFault(0, "stuck", voltage=-2.0, time=8.0, ramp=ramp)]],
        duration=14.0,
        noise_std=NOISE,
        ftc=FTC(wheel0_bank, detector=cfg),
    )
    assert res.detection["wheel"][0] == 0 and res.detection["kind"][0] == "stuck"
    assert res.detection["voltage_V"][0] == pytest.approx(-2.0, abs=0.2)
    assert res.detection["va_class"][0] == "lost" and res.detection["switches"][0] >= 1
    assert res.metrics["final_position_error_m"][0] < 0.01


def test_detector_refits_option_is_checked():
    with pytest.raises(ConfigError, match="refits"):
        DetectorConfig(refits=-1)


def test_fault_tolerant_loop_with_an_input_delay(paper_design, wheel0_bank):
    """Two samples of input delay (as simulate_batch's): the plant gets the voltages of 2 ms ago and
    the detector is given those. Zero delay is the loop without one, number for number; with the delay
    the lost wheel is still detected, isolated and hidden within the issue's 1 cm."""
    faults = [[WheelFault(0, "lost", time=8.0)]] * 2
    det = DetectorConfig(noise_std=tuple(NOISE))
    kw = dict(faults=faults, duration=12.0, noise_std=NOISE)
    plain = simulate_batch(paper_design, ftc=FTC(wheel0_bank, detector=det), **kw)
    zero = simulate_batch(paper_design, ftc=FTC(wheel0_bank, detector=det), delay=np.zeros(2, dtype=int), **kw)
    for name in plain.metrics:
        np.testing.assert_array_equal(plain.metrics[name], zero.metrics[name])
    delayed = simulate_batch(paper_design, ftc=FTC(wheel0_bank, detector=det), delay=np.array([2, 2]), **kw)
    nominal = simulate_batch(
        paper_design, ftc=FTC(wheel0_bank, detector=det, reconfigure=False), delay=np.array([2, 2]), **kw
    )
    assert np.all(delayed.detection["wheel"] == 0) and list(delayed.detection["va_class"]) == ["lost", "lost"]
    assert np.all(delayed.detection["detection_time_s"] - 8.0 <= 0.1)
    assert np.all(delayed.metrics["final_position_error_m"] < 0.01)
    assert np.all(nominal.metrics["final_position_error_m"] > delayed.metrics["final_position_error_m"])
    with pytest.raises(ConfigError, match="delay"):
        simulate_batch(paper_design, ftc=FTC(wheel0_bank, detector=det), delay=np.array([-1, 0]), **kw)


def test_no_false_alarm_in_fault_free_noisy_runs(paper_design, wheel0_bank):
    n = 40
    res = simulate_batch(
        paper_design,
        faults=[None] * n,
        noise_std=NOISE,
        seed=np.arange(n) + 100,
        ftc=FTC(wheel0_bank, detector=DetectorConfig(noise_std=tuple(NOISE))),
    )
    assert not np.any(res.detection["detected"])
    assert np.all(res.detection["decisions"] == 400)
    assert np.all(res.metrics["final_position_error_m"] < 0.01)


@pytest.mark.slow
def test_no_false_alarm_in_200_fault_free_runs_with_doubled_noise(paper_design, wheel0_bank):
    n = 200
    res = simulate_batch(
        paper_design,
        faults=[None] * n,
        noise_std=2 * NOISE,
        seed=np.arange(n),
        ftc=FTC(wheel0_bank, detector=DetectorConfig(noise_std=tuple(2 * NOISE))),
    )
    assert not np.any(res.detection["detected"])


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--wheel", "4"], "--wheel"),
        (["--time", "25"], "--time"),
        (["--time", "-1"], "--time"),
        (["--seed", "99999999999999999999999"], "--seed"),
    ],
)
def test_fault_study_bad_input_exits_2_naming_the_field(tmp_path, capsys, argv, field):
    from omnilpv.cli.main import main

    assert main(["fault-study", "--out", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


@pytest.mark.slow
def test_fault_study_meets_the_targets(tmp_path, paper_design):
    """Issue targets: lost wheel <= 1 cm with FTC; reversed polarity without divergence with FTC."""
    from omnilpv.fault.study import fault_study, write_fault_study

    study = fault_study(paper_design)
    rows = {(r["fault"], r["controller"]): r for r in study.rows}
    assert rows["lost", "ftc"]["final_position_error_m"] <= 0.01
    assert rows["lost", "nominal"]["final_position_error_m"] > rows["lost", "ftc"]["final_position_error_m"]
    assert rows["reversed", "ftc"]["final_position_error_m"] <= 0.01
    assert rows["reversed", "nominal"]["final_position_error_m"] > 0.3
    assert all(r["detected"] and r["isolated_wheel"] == 0 for r in study.rows)
    assert all(f["feasible"] for f in study.feasibility)
    names = {p.name for p in write_fault_study(study, tmp_path)}
    assert {"fault_study.csv", "fault_study.md", "fault_errors.png", "fault_voltages.svg"} <= names


@pytest.mark.slow  # designs the 12 virtual actuators of the bank (about a minute)
def test_campaign_with_ftc_reports_success_with_and_without_it(tmp_path):
    from omnilpv.studies.campaign import CampaignSpec, load_results, run_campaign

    spec = CampaignSpec.from_dict(
        {
            "seed": 3,
            "runs": 6,
            "chunk_size": 6,
            "duration": 12.0,
            "design": {"sigma": 0.1},
            "uncertainty": {"levels": [0.0]},
            "noise": {"std": list(NOISE), "levels": [1.0]},
            "faults": {"probability": 0.67, "kinds": ["lost", "reversed"], "time": [6.0, 6.0], "ftc": True},
        }
    )
    summary = run_campaign(spec, tmp_path, in_process=True)
    rows = load_results(tmp_path).to_pylist()
    ftc = summary["ftc"]
    assert ftc["faulty_runs"] + ftc["fault_free_runs"] == 6 and ftc["false_alarms"] == 0
    for r in rows:
        if r["fault_wheel"] >= 0 and r["fault_wheel"] in (0, 2):  # the loaded wheels on this circle
            assert r["det_detected"] and r["det_wheel"] == r["fault_wheel"] and r["ftc_success"]
    assert ftc["success_rate_ftc"] >= ftc["success_rate_nominal"]
    assert all(r["ftc_feasible"] == (r["ftc_voltage_needed_V"] <= 12.0) for r in rows)
    assert ftc["failing_ftc_runs_infeasible"] <= ftc["failing_ftc_runs"]


def test_campaign_fault_options_are_checked():
    from omnilpv.studies.campaign import CampaignSpec

    with pytest.raises(ConfigError, match="kinds"):
        CampaignSpec.from_dict({"faults": {"kinds": ["broken"]}})
    spec = CampaignSpec.from_dict({"faults": {"kinds": ["lost"], "ftc": True}, "delay": {"samples": [0, 1]}})
    assert spec.ftc and spec.delays == (0, 1)  # the fault-tolerant loop takes input delays
    with pytest.raises(ConfigError, match="needs kinds"):
        CampaignSpec.from_dict({"faults": {"ftc": True}})


def test_stale_numba_cache_of_a_kernel_is_dropped_when_a_dependency_is_newer(tmp_path):
    import os

    from omnilpv.fault._cache import drop_stale

    module, dep = tmp_path / "ftc.py", tmp_path / "dep.py"
    (tmp_path / "__pycache__").mkdir()
    cached = [tmp_path / "__pycache__" / n for n in ("ftc.kernel-10.py311.nbi", "ftc.kernel-10.py311.1.nbc")]
    other = tmp_path / "__pycache__" / "other.kernel-3.py311.nbi"
    for p in (module, dep, *cached, other):
        p.write_text("x")
    for p in (module, *cached, other):
        os.utime(p, (1000.0, 1000.0))
    drop_stale(str(module), [str(dep)])  # dep is newer: the cached kernels of ftc.py go, others stay
    assert not any(p.exists() for p in cached) and other.exists()
    for p in cached:
        p.write_text("x")
    drop_stale(str(module), [])  # nothing newer than the cache: kept
    assert all(p.exists() for p in cached)
