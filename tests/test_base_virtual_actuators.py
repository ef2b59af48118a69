"""Virtual actuators on a base of its own: built where the other wheels still span the body twists, certified,
stored and re-checked on load, and what they do for a robot that lost a wheel.

The loop of the last test is written here from the equations of docs/theory/fault-tolerance.md alone (the plant
:func:`omnilpv.robot.wheel_faults.faulty_robot_derivative`, the Python :class:`~omnilpv.control.Controller`),
not from the fault-tolerant kernel (tests/test_base_ftc.py runs that one).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from test_design_file_attacks import rebuild_checksum

import omnilpv
from omnilpv.control.controller import Controller, rk4_step
from omnilpv.control.virtual_actuator import (
    add_virtual_actuators,
    design_body_matrix,
    hiding_matrix,
    parse_fault_spec,
    virtual_actuator_bank,
)
from omnilpv.errors import CertificateError, ConfigError
from omnilpv.fault.study import fault_feasibility, fault_study
from omnilpv.robot.errormodel import lpv_coordinates, lpv_matrices, lpv_scheduling
from omnilpv.robot.model import base_model
from omnilpv.robot.wheel_faults import WheelFault, back_emf_constants, faulty_robot_derivative, wheel_speeds
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def mecanum():
    exp = Experiment.from_toml(EXAMPLES / "mecanum.toml")
    return exp, exp.make_design()


@pytest.fixture(scope="module")
def three_wheel():
    exp = Experiment.from_toml(EXAMPLES / "three_wheel.toml")
    return exp, exp.make_design()


@pytest.fixture(scope="module")
def lost_bank(mecanum):
    return add_virtual_actuators(mecanum[1], faults="lost@0,1")  # two of the four: each costs seconds


@pytest.mark.parametrize("name", ["mecanum", "robocup"])
def test_a_lost_wheel_of_four_is_hidden_exactly_at_every_heading(name, rng):
    """``B_f(theta) N = B(theta)`` at every heading once any one wheel of four is lost: the other three span the
    body twists, so ``N = (B0 diag(gamma))^+ B0`` is exact (the rows of ``B`` are ``B0``'s, rotated)."""
    params = Experiment.from_toml(EXAMPLES / f"{name}.toml").params
    B0 = design_body_matrix(params)
    model = base_model(params)
    for wheel in range(4):
        g = np.ones(4)
        g[wheel] = 0.0
        N, residual = hiding_matrix(g, B0)
        assert residual < 1e-12 and np.max(np.abs(N[wheel])) < 1e-12  # the lost wheel gets no command
        for theta in rng.uniform(-np.pi, np.pi, 10):
            th = lpv_scheduling(np.array([0.0, 0.0, 0.0, 0.0, theta, 0.3]), model)
            _, B = lpv_matrices(th, model)
            np.testing.assert_allclose((B * g) @ N, B, atol=1e-12)


def test_three_wheels_hide_a_weakened_or_reversed_wheel_but_not_a_lost_one(three_wheel):
    _, d = three_wheel
    B0 = design_body_matrix(d.params)
    for gamma, hidden in ((0.0, False), (0.5, True), (-1.0, True)):
        _, residual = hiding_matrix(np.array([gamma, 1.0, 1.0]), B0)
        assert (residual < 1e-12) == hidden
    with pytest.raises(ConfigError, match="wheel 0: once it is lost, the other 2 wheels cannot drive"):
        add_virtual_actuators(d, faults="lost@0")
    # the weakened wheel's actuator is built and certified from the command line (tests/test_fault_layouts.py)
    with pytest.raises(ConfigError, match=r"wheel '3' of 'lost' must be 'all' or an index 0\.\.2"):
        parse_fault_spec("lost@3", n_wheels=3)
    with pytest.raises(ConfigError, match=r"n_wheels must be the robot's number of wheels, an integer in 3\.\.8"):
        parse_fault_spec("lost@0", n_wheels=0)
    with pytest.raises(ConfigError, match="B0 must be the robot-frame input matrix"):
        hiding_matrix(np.ones(3), d.params.coefficients_table1())  # the coefficients where B0 belongs
    # a fault the other wheels cannot hide is never feasible, whatever voltages its N would ask for
    circle = omnilpv.Circle(radius=1.0, period=20.0)
    feasible = {
        kind: fault_feasibility(circle, d, WheelFault(0, kind, **kw), duration=2.0)["feasible"]
        for kind, kw in (("lost", {}), ("effectiveness", {"gamma": 0.5}))
    }
    assert feasible == {"lost": False, "effectiveness": True}
    with pytest.raises(ConfigError, match="wheel 0: once it is lost, the other 2 wheels cannot drive"):
        fault_study(d)  # its study loses the wheel too: refused before any work, with what can still be done
    assert parse_fault_spec("lost@all", n_wheels=5) == tuple((j, "lost") for j in range(5))


def test_a_bank_of_a_base_is_certified_stored_and_checked_again_on_load(lost_bank):
    section = lost_bank.extra["virtual_actuators"]
    cert = section["certificate"]
    assert cert["n_actuators"] == 2 and cert["max_hiding_residual"] < 1e-12
    assert cert["max_real_part"] < -lost_bank.sigma and all(a["vertices"]["passed"] for a in cert["actuators"])
    doc = lost_bank.to_dict()
    again = omnilpv.Design.from_dict(copy.deepcopy(doc))  # certified again from the numbers
    assert set(virtual_actuator_bank(again, wheels=(0, 1), kinds=("lost",))) == {(0, "lost"), (1, "lost")}
    flipped = copy.deepcopy(doc)
    M = np.asarray(flipped["virtual_actuators"]["actuators"][1]["M"])
    flipped["virtual_actuators"]["actuators"][1]["M"] = (-2.0 * M).tolist()  # A + B_f M pushed out of Re z < -sigma
    with pytest.raises(CertificateError, match="virtual actuator for wheel 1"):
        omnilpv.Design.from_dict(rebuild_checksum(flipped))
    commanded = copy.deepcopy(doc)
    commanded["virtual_actuators"]["actuators"][1]["M"][0][0][1][0] = 1.0  # the lost wheel 1 given a command
    with pytest.raises(CertificateError, match="the lost wheel 1 has a nonzero row of M"):
        omnilpv.Design.from_dict(rebuild_checksum(commanded))
    bad = copy.deepcopy(doc)
    bad["virtual_actuators"]["actuators"][0]["wheel"] = 4
    with pytest.raises(omnilpv.DesignFileError, match=r"wheel must be 0\.\.3"):
        omnilpv.Design.from_dict(rebuild_checksum(bad))


def _run(design, trajectory, *, duration, rate, fault=None, va=None):
    """The loop of docs/theory/fault-tolerance.md: the nominal controller sees ``q + x_D``; the plant gets
    ``u = sat(N (u_c - c) - M x_D)``, ``c`` the voltage the lost wheel's missing back-EMF stands for; ``x_D`` follows
    ``A x_D + B u_c - (B_f u + B c)`` on the held schedule. Without ``va``: the nominal controller alone."""
    params, model = design.params, design.model
    axes, dt, n = list(lpv_coordinates(model)), 1.0 / rate, params.n_wheels
    g = np.ones(n)
    if fault is not None:
        g[fault.wheel] = 0.0
    N = hiding_matrix(g, design_body_matrix(params))[0] if va is not None else np.eye(n)
    kappa = back_emf_constants(params)
    ctrl = Controller(design, rate)
    q = trajectory.initial_reference_state()
    ctrl.init(q)
    x_d = np.zeros(6)
    faults = [] if fault is None else [fault]
    steps = int(round(duration * rate))
    for k in range(steps):
        t = k * dt
        p, dp, ddp = (a[:, 0] for a in trajectory.evaluate(np.array([t])))
        _, dpm, ddpm = (a[:, 0] for a in trajectory.evaluate(np.array([t + 0.5 * dt])))
        u_c = ctrl.step(q + x_d, p, dpm, ddpm)
        th = lpv_scheduling(q, model)
        A, B = lpv_matrices(th, model)
        c = np.zeros(n)
        if va is not None:
            c[fault.wheel] = kappa[fault.wheel] * wheel_speeds(q, params)[fault.wheel]
            M = np.tensordot(design.box.coordinates(th[axes], clip=True), va.gains[design.schedule.region_of(q)], 1)
            u = np.clip(N @ (u_c - c) - M @ x_d, -params.u_max, params.u_max)
            drive = B @ u_c - (B * g) @ u - B @ c
            x_d = rk4_step(lambda x, A=A, drive=drive: A @ x + drive, x_d, dt)
        else:
            u = u_c
        q = rk4_step(lambda x, u=u, t=t: faulty_robot_derivative(x, u, t, faults, params), q, dt)
    p_end = trajectory.evaluate(np.array([steps * dt]))[0][:, 0]
    return float(np.hypot(q[0] - p_end[0], q[2] - p_end[1]))


def test_a_mecanum_robot_that_lost_a_wheel_tracks_as_the_healthy_one_behind_its_virtual_actuator(mecanum, lost_bank):
    """Exact hiding leaves ``x_D`` undriven (``B - B_f N = 0``): behind its virtual actuator the robot that lost
    wheel 1 at the start sees the nominal loop, and ends where the healthy robot ends, to rounding; the nominal
    controller alone ends centimetres off."""
    exp, _ = mecanum
    circle = omnilpv.Circle(radius=1.0, period=20.0, heading_offset=0.5)
    lost = WheelFault(1, "lost", time=0.0)
    va = virtual_actuator_bank(lost_bank, wheels=(1,), kinds=("lost",))[(1, "lost")]
    kw = dict(duration=4.0, rate=250.0)
    healthy = _run(lost_bank, circle, **kw)
    hidden = _run(lost_bank, circle, fault=lost, va=va, **kw)
    alone = _run(lost_bank, circle, fault=lost, **kw)
    # x_D = 0 stays 0, and the plant then gets B_f u + B c = B u_c, but for c held over a sample while the lost
    # wheel's back-EMF it stands for moves within it: measured 1.7e-9 m apart at 250 Hz (1.6e-11 m at 500 Hz)
    assert healthy < 1e-3 and abs(hidden - healthy) < 1e-3 * healthy, (healthy, hidden)
    assert alone > 0.01, alone  # the other three wheels alone, with the nominal gains: centimetres off
