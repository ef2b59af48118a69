"""The residual detector on a base of its own: three omni wheels at 120 degrees, four mecanum wheels and a RoboCup
layout, each predicted with its own rigid model (docs/theory/fault-tolerance.md, "Any base").

The numbers come from the statistics of the test (chi-square windows, their false-alarm rate and power) and from the
physics of the model (the paper's omega x v term a rigid body does not have), never from the detector's last output.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom, chi2, ncx2
from test_fdi import NOISE, _noisy

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.fault import DetectorConfig, detect
from omnilpv.fault import detection as fdi
from omnilpv.robot.model import base_model
from omnilpv.robot.wheel_faults import WheelFault, back_emf_constants, wheel_speeds
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: The examples' circle with its heading turned by 0.5 rad: no body velocity crosses zero, so no Coulomb sign is
#: unknown and no bound of the detector is active (docs/theory/wheel-layouts.md).
PATH = omnilpv.Circle(heading_offset=0.5)
WINDOW_S = DetectorConfig().window / 1000.0


@pytest.fixture(scope="module")
def designs():
    """The example bases and their own designs; the RoboCup layout's is a feasibility design (the detector checks the
    robot's model, whatever the gains; that layout's default guaranteed-cost design takes 20 times as long)."""
    out = {name: Experiment.from_toml(EXAMPLES / f"{name}.toml").make_design() for name in ("three_wheel", "mecanum")}
    robocup = Experiment.from_toml(EXAMPLES / "robocup.toml").params
    return {**out, "robocup": omnilpv.design(robocup, sigma=0.3, objective="feasibility")}


def _run(design, **kw):
    return omnilpv.simulate(design, PATH, initial_state=PATH.initial_reference_state(), **kw)


@pytest.mark.parametrize("name", ["three_wheel", "mecanum"])
def test_false_alarm_rate_of_a_base_is_the_stated_one(designs, name):
    """No bound is active and the parameters are exact: each window's statistic is chi-square(3), so the alarms
    of unlatched windows are Binomial(decisions, alpha); 99.9 % two-sided band."""
    alpha = 0.02
    cfg = DetectorConfig(noise_std=tuple(NOISE), false_alarm_rate=alpha)
    run = _run(designs[name], duration=20.0)
    rng = np.random.default_rng(21)
    alarms = decisions = 0
    for _ in range(4):
        det = detect(run.t, _noisy(run.q, rng), run.u, designs[name].params, config=cfg, latch=False)
        alarms += det.alarms
        decisions += det.decisions
    assert decisions == 4 * 400
    assert binom.ppf(0.0005, decisions, alpha) <= alarms <= binom.ppf(0.9995, decisions, alpha), alarms


def test_the_detector_predicts_the_rigid_body_and_would_see_the_paper_s_coupling(designs):
    """On a noise-free log (sigma = the 1e-4 floor) the rigid model's prediction leaves a statistic far below
    chi-square(3)'s mean of 3. Predicting the same log with the paper's structure adds ``omega x v`` to the
    accelerations: over a window of T = 50 ms the translational residual sums gain ``T |omega| |v|`` against
    sqrt(2) floor, so the statistic reaches ``(T omega v)^2 / (2 floor^2)`` (about 10^3 here) at least in part."""
    design = designs["three_wheel"]
    run = _run(design, duration=10.0)
    cfg = DetectorConfig(noise_std=(0.0,) * 6, floor=1e-4)
    rigid = detect(run.t, run.q, run.u, design.params, config=cfg, latch=False)
    assert rigid.alarms == 0 and rigid.statistics.max() < 0.3
    paper = detect(run.t, run.q, run.u, dataclasses.replace(design.params, structure="paper"), config=cfg, latch=False)
    speed = float(np.median(np.hypot(run.q[:, 1], run.q[:, 3]) * np.abs(run.q[:, 5])))
    expected = (WINDOW_S * speed) ** 2 / (2.0 * cfg.floor**2)
    assert expected > 100.0 * chi2.isf(cfg.false_alarm_rate, 3)
    assert np.median(paper.statistics) == pytest.approx(expected, rel=0.05)


def test_the_general_detector_on_the_paper_s_ring_decides_as_the_ring_s(paper_design):
    """The ring's base model is its coefficients under (6) exactly; the general kernel predicts with the same held
    model in the same closed-form RK4 step, and differs from the ring's only in its prediction-noise bound, which is
    about window dt^2 A11^2 / 2 ~ 1e-4 of the end samples' variance: the same alarms, time, wheel and estimate."""
    params = paper_design.params
    path = omnilpv.Circle(heading_offset=math.pi / 4)
    run = omnilpv.simulate(
        paper_design,
        path,
        duration=9.0,
        initial_state=path.initial_reference_state(),
        faults=[WheelFault(1, "lost", time=6.0)],
    )
    qm = _noisy(run.q, np.random.default_rng(5))
    for latch in (False, True):
        cfg = fdi.detector_config_array(DetectorConfig(noise_std=tuple(NOISE)), params, 1000.0, latch=latch)
        ring_stats, general_stats = np.zeros(200), np.zeros(200)
        coef, model = np.array(params.coefficients().as_array()), fdi.detector_model(params)
        ring, n_ring = fdi._detect_run(cfg, coef, *model, True, run.t, qm, run.u, ring_stats)
        general, n_general = fdi._detect_run(cfg, coef, *model, False, run.t, qm, run.u, general_stats)
        assert n_ring == n_general > 100
        np.testing.assert_allclose(general_stats[:n_general], ring_stats[:n_ring], rtol=1e-3)
        for slot in (fdi.S_DETECTED, fdi.S_TDET, fdi.S_ALARMS, fdi.S_WHEEL, fdi.S_KIND):
            assert general[slot] == ring[slot]
        assert general[fdi.S_GAMMA] == pytest.approx(ring[fdi.S_GAMMA], abs=1e-3)
    assert ring[fdi.S_DETECTED] == 1.0 and ring[fdi.S_WHEEL] == 1.0


def _armature(run, params, wheel, k0, n):
    """Mean armature voltage ``u_j - kappa_j w_j`` of ``wheel`` over samples ``k0 .. k0 + n``: what a loss takes."""
    kappa = back_emf_constants(params)[wheel]
    return float(np.mean([run.u[k, wheel] - kappa * wheel_speeds(run.q[k], params)[wheel] for k in range(k0, k0 + n)]))


@pytest.mark.parametrize("name", ["three_wheel", "mecanum", "robocup"])
def test_every_lost_wheel_carrying_the_detectable_load_is_detected_and_isolated(designs, name):
    """The stated delay, conditional on the load, on each base: a lost wheel whose armature voltage over the first
    whole window after the onset reaches :func:`detectable_load` raises the alarm when that window closes (at most
    two windows), with probability >= 0.999 per run, and the estimate names that wheel as lost (gamma ~ 0).

    The heading turns with the circle, so the body sees one velocity and each wheel one load all the way round;
    each wheel is lost on the circle whose heading offset (one of eight) loads it most, and every wheel of every
    base carries the load on one of them."""
    design = designs[name]
    params = design.params
    cfg = DetectorConfig(noise_std=tuple(NOISE))
    need = fdi.detectable_load(cfg, params)
    onset, k0 = 6.0, 6000
    paths = [omnilpv.Circle(heading_offset=a) for a in np.arange(8) * math.pi / 4]
    loads = []
    for path in paths:
        run = omnilpv.simulate(design, path, duration=onset + WINDOW_S, initial_state=path.initial_reference_state())
        loads.append([abs(_armature(run, params, j, k0, cfg.window)) for j in range(params.n_wheels)])
    for wheel in range(params.n_wheels):
        path = paths[int(np.argmax(np.array(loads)[:, wheel]))]
        run = omnilpv.simulate(
            design,
            path,
            duration=onset + 0.5,
            initial_state=path.initial_reference_state(),
            faults=[WheelFault(wheel, "lost", time=onset)],
        )
        assert abs(_armature(run, params, wheel, k0, cfg.window)) >= need, (wheel, path)
        for seed in range(3):
            det = detect(run.t, _noisy(run.q, np.random.default_rng(10 * wheel + seed)), run.u, params, config=cfg)
            assert det.detected and 0.0 < det.delay_s(onset) <= 2 * WINDOW_S, (wheel, seed)
            assert det.wheel == wheel and det.kind == "effectiveness" and abs(det.gamma) < 0.15, (wheel, seed, det)
            assert det.candidates == (wheel,)


def test_detectable_load_of_a_base_is_the_power_of_its_rotation_channel(designs):
    """Oracle: the three-wheel base is decoupled (P[2, :2] = 0); a lost wheel's armature voltage a drives the
    rotation by Bb[2, j] a, so over a window the rotation residual gains Bb[2, j] a T against sqrt(2) sigma_omega
    (plus the prediction noise of P22); lambda = (Bb[2, j] a T / sigma)^2 is crossed with probability 0.999."""
    params = designs["three_wheel"].params
    model = base_model(params)
    assert np.all(model.P[2, :2] == 0.0)
    cfg = DetectorConfig(noise_std=tuple(NOISE))
    a = fdi.detectable_load(cfg, params)
    sigma = math.sqrt(2.0 * NOISE[5] ** 2 + 50 * (1e-3 * model.P[2, 2] * NOISE[5]) ** 2)
    lam = (np.min(np.abs(model.Bb[2])) * 0.05 * a / sigma) ** 2
    assert ncx2.sf(chi2.isf(1e-6, 3), 3, lam) == pytest.approx(0.999, abs=1e-3)


@pytest.mark.parametrize(
    "name, fault, kind, value",
    [
        ("three_wheel", WheelFault(1, "stuck", voltage=4.0, time=6.0), "stuck", 4.0),
        ("three_wheel", WheelFault(2, "effectiveness", gamma=0.5, time=6.0), "effectiveness", 0.5),
        ("three_wheel", WheelFault(1, "reversed", time=6.0), "reversed", -1.0),
        ("robocup", WheelFault(1, "reversed", time=6.0), "reversed", -1.0),
    ],
)
def test_fault_kind_and_size_are_estimated_on_a_base(designs, name, fault, kind, value):
    design = designs[name]
    run = _run(design, duration=8.0, faults=[fault])
    measured = _noisy(run.q, np.random.default_rng(3))
    det = detect(run.t, measured, run.u, design.params, config=DetectorConfig(noise_std=tuple(NOISE)))
    assert det.detected and det.wheel == fault.wheel and det.kind == kind, det
    estimate = det.voltage if kind == "stuck" else det.gamma
    assert estimate == pytest.approx(value, abs=0.5 if kind == "stuck" else 0.1)


def test_a_mecanum_wheel_is_told_from_its_neighbour(designs):
    """Wheels 0 and 1 of the mecanum base differ in one small translational entry of their columns (the rotation
    lever dominates both); on the Section 5 circle a lost wheel 0 is still isolated, alone. Where column fits come
    within the margin, the deficits' fits of a kind decide: a lost wheel's deficit is its own armature voltage."""
    design = designs["mecanum"]
    model = base_model(design.params)
    c0, c1 = model.Bb[:, 0], model.Bb[:, 1]
    assert abs(c0[2]) > 10 * abs(c0[0]) and np.allclose(np.abs(c0), np.abs(c1))
    run = omnilpv.simulate(design, duration=10.0, faults=[WheelFault(0, "lost", time=8.0)])
    cfg = DetectorConfig(noise_std=tuple(NOISE))
    for seed in range(3):
        det = detect(run.t, _noisy(run.q, np.random.default_rng(seed + 1)), run.u, design.params, config=cfg)
        assert (det.wheel, det.kind, det.candidates) == (0, "effectiveness", (0,)), (seed, det)


def test_a_base_s_log_is_checked_at_the_boundary(designs):
    params = designs["three_wheel"].params
    t = np.arange(60) * 1e-3
    with pytest.raises(ConfigError, match=r"u \(N, 3: one voltage per wheel"):
        detect(t, np.zeros((60, 6)), np.zeros((60, 4)), params)
    q = np.zeros((60, 6))
    q[17, 3] = np.nan
    with pytest.raises(ConfigError, match="q_measured must be finite; row 17"):
        detect(t, q, np.zeros((60, 3)), params)
    with pytest.raises(ConfigError, match="config must be a DetectorConfig"):
        detect(t, np.zeros((60, 6)), np.zeros((60, 3)), params, config={"window": 10})


def test_where_the_windows_cannot_tell_wheels_apart_the_estimate_says_so():
    """On the mecanum example's own circle the robot's front velocity stays at zero, so the front channel's
    Coulomb term has an unknown sign and is bounded, not predicted: the channel that tells wheels 0 and 1 (and 2
    and 3) apart carries little weight. The estimate then lists every wheel whose hypothesis fits as well, and the
    failing wheel is always among them; the fault-tolerant loop switches only once one wheel is isolated."""
    exp = Experiment.from_toml(EXAMPLES / "mecanum.toml")
    design = exp.make_design()
    cfg = DetectorConfig(noise_std=tuple(NOISE))
    seen = []
    for wheel in (1, 2):
        run = omnilpv.simulate(design, exp.trajectory, duration=10.0, faults=[WheelFault(wheel, "lost", time=8.0)])
        assert np.max(np.abs(run.q[7000:, 1] * np.cos(run.q[7000:, 4]) + run.q[7000:, 3] * np.sin(run.q[7000:, 4]))) < (
            cfg.coulomb_sigmas * NOISE[1]
        )
        for seed in range(2):
            det = detect(run.t, _noisy(run.q, np.random.default_rng(seed)), run.u, design.params, config=cfg)
            assert det.detected and wheel in det.candidates and det.wheel in det.candidates, (wheel, seed, det)
            seen.append(len(det.candidates))
    assert max(seen) > 1  # and it does happen here
