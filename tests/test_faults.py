"""Wheel faults of the plant: physics oracles, kernel against NumPy, validation."""

from __future__ import annotations

import numpy as np
import pytest

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.robot.model import input_matrix, robot_derivative
from omnilpv.robot.wheel_faults import (
    WheelFault,
    check_faults,
    effective_voltages,
    faulty_robot_derivative,
    kernel_faults,
    wheel_speeds,
)


def _back_emf_of_wheel(q, j, p):
    """Acceleration (vx', vy', omega') that wheel j's back-EMF adds to (2), (4), (6), from Table 1 symbols.

    The motor's current (u - Kt l w / r) / R gives the wheel a force l Kt / (r R) times it, so the
    back-EMF part is -(Kt l)^2 / (r^2 R) w along e_j (over M) and times d (over J), with e_j the
    wheel's drive direction: column j of the input matrix over b = l Kt / (r R M).
    """
    co = p.coefficients()
    col = input_matrix(q[4], co)[:, j]
    e = col[:2] / co.b
    w = e @ q[[1, 3]] + p.d * q[5]
    k = (p.Kt * p.l) ** 2 / (p.r**2 * p.R)
    return -k * w * np.array([e[0] / p.M, e[1] / p.M, p.d / p.J])


def _random_state(rng):
    return np.array([rng.normal(), rng.normal(), rng.normal(), rng.normal(), rng.uniform(-4, 4), rng.normal()])


def _acc(dq):
    return dq[[1, 3, 5]]


def test_back_emf_of_the_four_wheels_is_the_back_emf_of_model_1_to_6(paper_params, rng):
    """Sum over the wheels = -2 Kt^2 l^2 / (r^2 R M) v and -4 d^2 Kt^2 l^2 / (r^2 R J) omega (the back-EMF of A11, A22, A33)."""
    p = paper_params
    for _ in range(20):
        q = _random_state(rng)
        total = sum(_back_emf_of_wheel(q, j, p) for j in range(4))
        emf_t = 2 * p.Kt**2 * p.l**2 / (p.r**2 * p.R * p.M)
        emf_r = 4 * p.d**2 * p.Kt**2 * p.l**2 / (p.r**2 * p.R * p.J)
        np.testing.assert_allclose(total, [-emf_t * q[1], -emf_t * q[3], -emf_r * q[5]], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("wheel", range(4))
def test_lost_wheel_is_the_plant_without_its_column_and_its_back_emf(paper_params, rng, wheel):
    p, co = paper_params, paper_params.coefficients()
    lost = (WheelFault(wheel, "lost", time=0.0),)
    for _ in range(20):
        q, u = _random_state(rng), rng.uniform(-12, 12, 4)
        u0 = u.copy()
        u0[wheel] = 0.0  # column zeroed
        expected = _acc(robot_derivative(q, u0, co)) - _back_emf_of_wheel(q, wheel, p)  # and its back-EMF removed
        np.testing.assert_allclose(_acc(faulty_robot_derivative(q, u, 1.0, lost, p)), expected, atol=1e-12)


@pytest.mark.parametrize("gamma", [0.5, 0.2, -1.0, -0.3])
def test_effectiveness_scales_the_column_by_gamma_and_the_braking_by_abs_gamma(paper_params, rng, gamma):
    p, co = paper_params, paper_params.coefficients()
    wheel = 2
    fault = (WheelFault(wheel, "effectiveness", gamma=gamma),)
    for _ in range(10):
        q, u = _random_state(rng), rng.uniform(-12, 12, 4)
        B = input_matrix(q[4], co)
        Bf = B.copy()
        Bf[:, wheel] *= gamma
        no_input = _acc(robot_derivative(q, np.zeros(4), co))
        expected = no_input + Bf @ u - (1.0 - abs(gamma)) * _back_emf_of_wheel(q, wheel, p)
        np.testing.assert_allclose(_acc(faulty_robot_derivative(q, u, 0.0, fault, p)), expected, atol=1e-12)


def test_reversed_polarity_keeps_the_braking_and_a_stuck_wheel_applies_its_voltage(paper_params, rng):
    p, co = paper_params, paper_params.coefficients()
    q, u = _random_state(rng), rng.uniform(-12, 12, 4)
    rev = effective_voltages(q, u, 1.0, (WheelFault(1, "reversed"),), p)
    np.testing.assert_allclose(rev, u * [1, -1, 1, 1])
    stuck = faulty_robot_derivative(q, u, 1.0, (WheelFault(3, "stuck", voltage=6.0),), p)
    np.testing.assert_allclose(stuck, robot_derivative(q, [u[0], u[1], u[2], 6.0], co), atol=1e-12)


def test_lost_wheel_differs_from_zero_volts_by_its_braking(paper_params):
    p = paper_params
    q = np.array([0, 0.5, 0, 0.2, 0.3, 1.0])
    u = np.ones(4)
    lost = effective_voltages(q, u, 0.0, (WheelFault(0, "lost"),), p)
    zero_volts = effective_voltages(q, u, 0.0, (WheelFault(0, "stuck", voltage=0.0),), p)
    kappa = p.Kt * p.l / p.r
    assert zero_volts[0] == 0.0
    assert lost[0] == pytest.approx(kappa * wheel_speeds(q, p)[0])


def test_ramp_and_onset(paper_params):
    f = WheelFault(0, "effectiveness", gamma=0.2, time=2.0, ramp=4.0)
    assert f.level(1.9) == 0.0 and f.level(4.0) == pytest.approx(0.5) and f.level(7.0) == 1.0
    u = np.full(4, 10.0)
    q = np.zeros(6)
    np.testing.assert_allclose(effective_voltages(q, u, 4.0, (f,), paper_params), [6.0, 10, 10, 10])
    assert WheelFault(1, "lost", time=3.0).level(2.999) == 0.0
    assert WheelFault(1, "lost", time=3.0).level(3.0) == 1.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"wheel": 8}, "wheel"),  # 3 to 8 wheels: 0..7 (the robot's own count is check_faults')
        ({"wheel": -1}, "wheel"),
        ({"wheel": 1.5}, "wheel"),
        ({"wheel": 0, "kind": "effectiveness", "gamma": 1.5}, "gamma"),
        ({"wheel": 0, "kind": "effectiveness", "gamma": -1.01}, "gamma"),
        ({"wheel": 0, "kind": "broken"}, "kind"),
        ({"wheel": 0, "time": -1.0}, "time"),
        ({"wheel": 0, "ramp": float("nan")}, "ramp"),
    ],
)
def test_bad_fault_names_the_field(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        WheelFault(**kwargs)


def test_fault_set_checks(paper_params):
    with pytest.raises(ConfigError, match=r"faults\[0\]\.wheel = 4: the robot has 4 wheels \(0\.\.3\)"):
        check_faults([WheelFault(4)], n_wheels=paper_params.n_wheels)
    with pytest.raises(ConfigError, match="outside the run"):
        check_faults([WheelFault(0, time=25.0)], duration=20.0)
    with pytest.raises(ConfigError, match="voltage"):
        check_faults([WheelFault(0, "stuck", voltage=13.0)], u_max=12.0)
    with pytest.raises(ConfigError, match="one fault per wheel"):
        check_faults([WheelFault(0), WheelFault(0, "reversed")])
    assert kernel_faults((), paper_params)[:, 0].tolist() == [np.inf] * 4


@pytest.mark.parametrize(
    "fault",
    [
        WheelFault(0, "lost", time=0.3),
        WheelFault(3, "stuck", voltage=6.0, time=0.2),
        WheelFault(1, "effectiveness", gamma=0.5, time=0.1, ramp=0.4),
    ],
)
def test_compiled_kernel_applies_faults_like_the_numpy_path(paper_design, fault):
    # a start away from rest: no velocity crosses zero early (where two arithmetic orders may part)
    q0 = np.array([2.0, 0.05, 0.02, 0.63, 0.05, 0.3])
    kw = dict(duration=0.8, rate=1000.0, initial_state=q0, faults=[fault])
    fast = omnilpv.simulate(paper_design, **kw)
    slow = omnilpv.simulate(paper_design, engine="numpy", **kw)
    healthy = omnilpv.simulate(paper_design, duration=0.8, rate=1000.0, initial_state=q0)
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-7)
    assert np.max(np.abs(fast.q - healthy.q)) > 1e-4  # the fault did something


def test_batch_faults_match_simulate(paper_design):
    faults = [WheelFault(2, "lost", time=1.0), None, WheelFault(0, "reversed", time=0.5, ramp=0.5)]
    batch = omnilpv.simulate_batch(paper_design, n_runs=3, duration=2.0, faults=faults, record_rate=1000.0)
    for r, f in enumerate(faults):
        single = omnilpv.simulate(paper_design, duration=2.0, faults=None if f is None else [f])
        np.testing.assert_allclose(batch.q[r], single.q, atol=1e-9)
    with pytest.raises(ConfigError, match="faults\\[0\\]"):
        omnilpv.simulate_batch(paper_design, n_runs=1, duration=2.0, faults=[WheelFault(0, time=3.0)])


def test_experiment_faults_tables_reach_the_simulation(paper_design):
    from omnilpv.studies.experiment import Experiment

    exp = Experiment.from_dict(
        {
            "simulation": {"duration": 2.0},
            "faults": [
                {"wheel": 0, "kind": "lost", "time": 1.0},
                {"wheel": 2, "kind": "effectiveness", "gamma": 0.5, "time": 0.5, "ramp": 0.5},
            ],
        }
    )
    assert exp.faults == (
        WheelFault(0, "lost", time=1.0),
        WheelFault(2, "effectiveness", gamma=0.5, time=0.5, ramp=0.5),
    )
    faulty = exp.run(paper_design)
    direct = omnilpv.simulate(paper_design, duration=2.0, faults=list(exp.faults))
    np.testing.assert_array_equal(faulty.q, direct.q)


@pytest.mark.parametrize(
    "table, field",
    [
        ({"wheel": 4, "time": 1.0}, "wheel"),
        ({"wheel": 0, "kind": "effectiveness", "gamma": 1.5}, "gamma"),
        ({"wheel": 0, "time": 30.0}, "time"),
        ({"wheel": 0, "kind": "stuck", "voltage": 13.0}, "voltage"),
        ({"kind": "lost"}, "wheel"),
        ({"wheel": 0, "size": 1}, "size"),
    ],
)
def test_bad_faults_table_exits_2_with_one_line_naming_the_field(tmp_path, capsys, table, field):
    import tomllib  # noqa: F401 - the file below is TOML

    from omnilpv.cli.main import main

    lines = ["[simulation]", "duration = 20.0", "", "[[faults]]"]
    lines += [f"{k} = {v!r}".replace("'", '"') for k, v in table.items()]
    path = tmp_path / "exp.toml"
    path.write_text("\n".join(lines) + "\n")
    assert main(["run", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[[faults]]" in err[0] and field in err[0], err
