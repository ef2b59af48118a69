"""The fault-tolerant loop on a base of its own: the base's detector isolates the wheel, the loop switches to the
certified virtual actuator of that wheel and class, and the robot keeps the path it would lose with the nominal
controller alone (docs/theory/fault-tolerance.md, "The fault-tolerant loop" and "Any base")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_fdi import NOISE

import omnilpv
from omnilpv.control.virtual_actuator import virtual_actuator_bank
from omnilpv.errors import ConfigError
from omnilpv.fault import DetectorConfig
from omnilpv.fault.ftc import FTC
from omnilpv.fault.study import fault_study
from omnilpv.robot.wheel_faults import WheelFault
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: The issue's bound for the example bases on the model: final position error within 5 mm.
FINAL_MM = 5e-3


@pytest.fixture(scope="module")
def mecanum():
    exp = Experiment.from_toml(EXAMPLES / "mecanum.toml")
    design = exp.make_design()
    return exp, design, virtual_actuator_bank(design, wheels=(0,))  # lost, reversed, partial: certified


def test_a_base_s_fault_tolerant_loop_hides_what_the_nominal_controller_cannot(mecanum):
    """Wheel 0 of the mecanum base failing at 8 s, realistic noise: detected within two windows, isolated, and
    hidden by its virtual actuator, the robot ends within 5 mm; with the nominal controller alone (the same
    detector, no switch) a reversed wheel loses the circle and a lost or stuck one leaves it centimetres off."""
    exp, design, bank = mecanum
    faults = [
        WheelFault(0, "lost", time=8.0),
        WheelFault(0, "effectiveness", gamma=0.5, time=8.0),
        WheelFault(0, "reversed", time=8.0),
        WheelFault(0, "stuck", voltage=0.0, time=8.0),
    ]
    det = DetectorConfig(noise_std=tuple(NOISE))
    kw = dict(faults=faults, duration=exp.duration, noise_std=NOISE, seed=np.arange(4))
    ftc = omnilpv.simulate_batch(design, exp.trajectory, ftc=FTC(bank, detector=det), **kw)
    nominal = omnilpv.simulate_batch(design, exp.trajectory, ftc=FTC(bank, detector=det, reconfigure=False), **kw)
    assert np.all(ftc.metrics["status"] == 0) and np.all(nominal.metrics["status"] == 0)
    assert np.all(ftc.detection["wheel"] == 0) and np.all(ftc.detection["isolated"])
    assert np.all((ftc.detection["detection_time_s"] > 8.0) & (ftc.detection["detection_time_s"] - 8.0 <= 0.1))
    assert np.all(ftc.detection["switch_time_s"] > ftc.detection["detection_time_s"])
    assert ftc.detection["va_class"][0] == "lost" and ftc.detection["va_class"][1] == "partial"
    assert np.all(ftc.metrics["final_position_error_m"] < FINAL_MM), ftc.metrics["final_position_error_m"]
    lost, _, reversed_, stuck = nominal.metrics["final_position_error_m"]
    assert reversed_ > 0.3 and lost > 0.01 and stuck > 0.01, nominal.metrics["final_position_error_m"]
    assert not np.any(nominal.detection["va_class"] != "")


def test_without_a_switch_the_base_s_fault_tolerant_loop_is_its_nominal_loop(mecanum):
    """``reconfigure=False``: the loop's controller, plant, noise stream, faults and delay are the loop of any base
    (:mod:`omnilpv.sim.base_kernels`); the records agree with ``simulate_batch`` without ``ftc`` to rounding."""
    exp, design, bank = mecanum
    kw = dict(
        faults=[WheelFault(0, "lost", time=3.0), None],
        duration=5.0,
        noise_std=NOISE,
        seed=np.array([4, 5]),
        delay=np.array([0, 2]),
        record_rate=1000.0,
    )
    plain = omnilpv.simulate_batch(design, exp.trajectory, **kw)
    ftc = omnilpv.simulate_batch(
        design, exp.trajectory, ftc=FTC(bank, detector=DetectorConfig(noise_std=tuple(NOISE)), reconfigure=False), **kw
    )
    for name in ("q", "qr", "u", "ur"):
        np.testing.assert_allclose(getattr(ftc, name), getattr(plain, name), rtol=1e-12, atol=1e-12, err_msg=name)
    assert ftc.u.shape[2] == 4


def test_no_false_alarm_in_fault_free_noisy_runs_of_a_base(mecanum):
    exp, design, bank = mecanum
    n = 12
    res = omnilpv.simulate_batch(
        design,
        exp.trajectory,
        faults=[None] * n,
        duration=exp.duration,
        noise_std=NOISE,
        seed=np.arange(n) + 50,
        ftc=FTC(bank, detector=DetectorConfig(noise_std=tuple(NOISE))),
    )
    assert not np.any(res.detection["detected"])
    assert np.all(res.metrics["final_position_error_m"] < FINAL_MM)


def test_three_wheels_hide_a_weakened_wheel_and_stop_safely_on_a_lost_one():
    """Three omni wheels: a weakened wheel still pushes, so its partial actuator hides it; a lost one cannot be
    hidden (the other two wheels do not span the twists), so the loop isolates it and keeps the nominal
    controller, with no actuator to switch to, or with ``stop=True`` commands 0 V from then on."""
    exp = Experiment.from_toml(EXAMPLES / "three_wheel.toml")
    design = exp.make_design()
    bank = virtual_actuator_bank(design, wheels=(2,), kinds=("partial",))
    faults = [WheelFault(2, "effectiveness", gamma=0.5, time=6.0), WheelFault(2, "lost", time=6.0)]
    res = omnilpv.simulate_batch(
        design,
        omnilpv.Circle(heading_offset=0.5),
        faults=faults,
        duration=12.0,
        noise_std=NOISE,
        initial_state=omnilpv.Circle(heading_offset=0.5).initial_reference_state(),
        ftc=FTC(bank, detector=DetectorConfig(noise_std=tuple(NOISE))),
    )
    assert list(res.detection["wheel"]) == [2, 2]
    assert list(res.detection["va_class"]) == ["partial", ""]
    assert res.metrics["final_position_error_m"][0] < FINAL_MM
    # with stop=True the isolated loss the bank cannot hide stops the robot: 0 V on every wheel from the switch on
    stopped = omnilpv.simulate(
        design,
        omnilpv.Circle(heading_offset=0.5),
        faults=faults[1:],
        duration=8.0,
        noise_std=NOISE,
        initial_state=omnilpv.Circle(heading_offset=0.5).initial_reference_state(),
        ftc=FTC(bank, detector=DetectorConfig(noise_std=tuple(NOISE)), stop=True),
    )
    t_stop = stopped.detection["switch_time_s"]
    assert stopped.detection["va_class"] == "stop" and 6.0 < t_stop < 6.5
    after = stopped.t >= t_stop + 1e-9
    assert np.all(stopped.u[after] == 0.0) and np.any(stopped.u[~after] != 0.0)
    # with 0 V the Coulomb friction alone decelerates the body by at least min(Cv, Cvn) / M (the shorted motors'
    # back-EMF and the viscous terms only add), so it is at rest within v0 / that; at rest the Coulomb force flips
    # within a step, which leaves at most one step of its deceleration, dt max(Cv, Cvn) / M
    p = design.params
    speed = np.hypot(stopped.q[:, 1], stopped.q[:, 3])
    k0 = int(np.searchsorted(stopped.t, t_stop))
    k_rest = k0 + int(np.ceil(speed[k0] / (min(p.Cv, p.Cvn) / p.M) * 1000.0))
    assert k_rest < stopped.t.size
    assert np.all(speed[k_rest:] <= 1e-3 * max(p.Cv, p.Cvn) / p.M)
    with pytest.raises(ConfigError, match="ftc.stop needs reconfigure=True"):
        FTC(bank, stop=True, reconfigure=False)
    with pytest.raises(ConfigError, match="wheel 0 to 2"):
        omnilpv.simulate(design, duration=0.1, ftc=FTC({(3, "partial"): bank[(2, "partial")]}))


def test_the_fault_study_of_a_base_hides_every_fault_of_its_wheel(mecanum):
    """The study's five faults of one wheel (weakened, lost, stuck at 0 V and +6 V, reversed) on the mecanum base's
    own circle, with the same bank: each is detected and isolated, and with FTC the robot ends within 5 mm."""
    exp, design, bank = mecanum
    study = fault_study(design, wheel=0, bank=bank, trajectory=exp.trajectory, duration=exp.duration, rate=exp.rate)
    ftc = [r for r in study.rows if r["controller"] == "ftc"]
    assert len(ftc) == 5 and all(r["detected"] and r["isolated_wheel"] == 0 and r["isolated"] for r in ftc), ftc
    assert all(r["final_position_error_m"] < FINAL_MM for r in ftc), [r["final_position_error_m"] for r in ftc]
    nominal = {r["fault"]: r["final_position_error_m"] for r in study.rows if r["controller"] == "nominal"}
    assert nominal["reversed"] > 0.3  # the nominal controller alone loses the circle
    assert study.ftc.u.shape[2] == 4
    for wheel in (4, 1.5, True):
        with pytest.raises(ConfigError, match=r"wheel must be a finite integer in \[0, 3\]"):
            fault_study(design, wheel=wheel, bank=bank)
