"""Identification of the lumped coefficients: known coefficients back from our own model's logs.

The oracle is the simulated model itself: a log of model (1)-(6) with known coefficients
(the paper's, and a perturbed robot) must give them back to 1 % (noise-free) and 5 % (with the
campaign's noise). Bad logs are refused with one line naming the column.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.plants.excite import Excitation, add_noise, excite_model
from omnilpv.robot.identification import (
    COEFFICIENT_NAMES,
    LOG_COLUMNS,
    Log,
    identify,
    read_log,
)

#: The campaign's realistic noise (examples/campaign_paper.toml): x, vx, y, vy, theta, omega.
CAMPAIGN_NOISE = [0.002, 0.01, 0.002, 0.01, 0.005, 0.02]


@pytest.fixture(scope="module")
def other_robot() -> omnilpv.RobotParams:
    return dataclasses.replace(omnilpv.RobotParams.paper(), M=2.9, J=0.031, Bv=0.8, Cvn=1.5, Cw=0.25, R=3.9)


@pytest.fixture(scope="module")
def model_log(other_robot) -> Log:
    return excite_model(other_robot.coefficients(), duration=12.0, rate=500.0, seed=3)


def relative_errors(found, true) -> dict[str, float]:
    return {n: abs(getattr(found, n) / getattr(true, n) - 1.0) for n in COEFFICIENT_NAMES}


def test_noise_free_model_log_gives_the_coefficients_back(model_log, other_robot):
    result = identify(model_log)
    errors = relative_errors(result.coefficients, other_robot.coefficients())
    assert max(errors.values()) < 0.01, errors
    assert not result.poorly_excited
    assert max(result.nrmse.values()) < 0.01
    for n in COEFFICIENT_NAMES:  # tight intervals (they cover noise; the trapezoid bias is ~1e-5)
        assert result.ci95[n] < 0.01 * abs(getattr(other_robot.coefficients(), n))


@pytest.mark.slow
def test_campaign_noise_within_five_percent(paper_params):
    co = paper_params.coefficients()
    log = add_noise(excite_model(co, duration=60.0, rate=1000.0, seed=1), CAMPAIGN_NOISE, seed=2)
    result = identify(log)
    errors = relative_errors(result.coefficients, co)
    assert max(errors.values()) < 0.05, errors


def test_noise_widens_the_intervals_and_moves_estimates_little(model_log, other_robot):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 12 s of noisy log: A22 and K22 come out loose (tested below)
        noisy = identify(add_noise(model_log, CAMPAIGN_NOISE, seed=5))
    clean = identify(model_log)
    true = other_robot.coefficients()
    for n in ("A33", "b3", "K33", "b"):
        assert noisy.ci95[n] > clean.ci95[n]
        assert abs(getattr(noisy.coefficients, n) / getattr(true, n) - 1.0) < 0.1


def test_robust_loss_shrugs_off_outliers(model_log, other_robot):
    q = np.array(model_log.q)
    rng = np.random.default_rng(0)
    rows = rng.choice(q.shape[0], 40, replace=False)
    q[rows, 1] += rng.choice([-1.0, 1.0], 40) * 2.0  # 2 m/s spikes on vx
    spiked = Log(model_log.t, q, model_log.u)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robust = identify(spiked, min_speed=0.0)
        plain = identify(spiked, min_speed=0.0, robust=False)
    true = other_robot.coefficients()
    assert abs(robust.coefficients.b / true.b - 1) < 0.05
    assert abs(robust.coefficients.b / true.b - 1) < abs(plain.coefficients.b / true.b - 1)


def test_params_from_coefficients_reproduce_them(other_robot):
    co = other_robot.coefficients()
    equivalent = omnilpv.RobotParams.from_coefficients(co)
    again = equivalent.coefficients()
    for n in COEFFICIENT_NAMES:
        assert getattr(again, n) == pytest.approx(getattr(co, n), rel=1e-12)


def test_params_from_coefficients_lowers_the_motor_constant_when_damping_is_small(paper_params):
    co = dataclasses.replace(paper_params.coefficients(), A11=-1.0)  # less than the back-EMF alone
    equivalent = omnilpv.RobotParams.from_coefficients(co)
    assert equivalent.Kt < paper_params.Kt and equivalent.Bv == pytest.approx(0.0, abs=1e-12)
    assert equivalent.coefficients().A11 == pytest.approx(-1.0)
    with pytest.raises(ConfigError, match="A22"):
        omnilpv.RobotParams.from_coefficients(dataclasses.replace(co, A22=0.5))


def test_lumped_robot_file_round_trips(tmp_path, model_log):
    result = identify(model_log)
    path = result.to_toml(tmp_path / "robot.toml")
    again = omnilpv.RobotParams.from_toml(path).coefficients()
    for n in COEFFICIENT_NAMES:  # the lumped [robot] form is a robot file like any other
        assert getattr(again, n) == pytest.approx(getattr(result.coefficients, n), rel=1e-12)
    with pytest.raises(ConfigError, match="missing 'K33'"):
        omnilpv.RobotParams.from_mapping({n: -1.0 for n in COEFFICIENT_NAMES if n != "K33"} | {"b": 1, "b3": 1})


def test_excitation_stays_within_the_saturation():
    ex = Excitation(u_max=10.0, seed=4)
    sines = ex.multisines(np.linspace(0.0, 100.0, 5001))
    for row in sines[::50]:
        assert np.all(np.abs(ex.voltages(row, np.array([5.0, 0, -5.0, 0, 30.0, 0]))) <= 10.0)


def write_csv(path, header: str, rows: np.ndarray) -> None:
    np.savetxt(path, rows, delimiter=",", header=header, comments="")


def test_log_csv_round_trips(tmp_path, model_log):
    model_log.to_csv(tmp_path / "log.csv")
    again = read_log(tmp_path / "log.csv")
    assert np.array_equal(again.q, model_log.q) and np.array_equal(again.u, model_log.u)  # %.17g: exact


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda h, d: (h.replace(",u3", ""), d[:, :-1]), "missing column.*u3"),
        (lambda h, d: (h.replace("vy", "vx"), d), "duplicated column.*vx"),
        (lambda h, d: (h, np.where(np.arange(d.shape[0])[:, None] == 7, np.nan, d)), "'t' is not finite at row 8"),
        (lambda h, d: (h, d[::-1]), "'t' must increase"),
        (lambda h, d: (h, np.delete(d, 100, axis=0)), "evenly sampled"),
        (lambda h, d: (h, d[:30]), "too short"),
    ],
)
def test_bad_logs_name_the_field(tmp_path, model_log, mutate, match):
    data = np.column_stack([model_log.t, model_log.q, model_log.u])
    header, data = mutate(",".join(LOG_COLUMNS), data)
    write_csv(tmp_path / "bad.csv", header, data)
    with pytest.raises(ConfigError, match=match):
        identify(tmp_path / "bad.csv")


def test_a_log_without_rotation_is_refused(model_log):
    q = np.array(model_log.q)
    q[:, 4], q[:, 5] = 0.0, 0.0
    with pytest.raises(ConfigError, match="never excites rotation"):
        identify(Log(model_log.t, q, model_log.u))


def test_a_motion_the_log_does_not_excite_is_refused_by_name(other_robot):
    ex = Excitation(seed=2)
    ex.scale[1] = 0.0  # the normal multisine silenced: u0 = u2 apart from the pull
    log = excite_model(other_robot.coefficients(), duration=12.0, rate=500.0, excitation=ex)
    with pytest.raises(ConfigError, match="normal speed"):
        identify(log)


def test_coefficients_a_noisy_short_log_barely_excites_are_named(model_log):
    with pytest.warns(UserWarning, match="barely excites") as record:
        result = identify(add_noise(model_log, CAMPAIGN_NOISE, seed=5))
    assert result.poorly_excited and all(n in str(record[0].message) for n in result.poorly_excited)
    for n in COEFFICIENT_NAMES:
        relative = result.stderr[n] / abs(getattr(result.coefficients, n))
        assert (relative > 0.1) == (n in result.poorly_excited)


def test_identify_cli_writes_a_robot_file_design_takes(tmp_path, model_log, other_robot, capsys):
    from omnilpv.cli import main

    model_log.to_csv(tmp_path / "log.csv")
    assert (
        main(
            [
                "identify",
                "--log",
                str(tmp_path / "log.csv"),
                "--out",
                str(tmp_path / "robot.toml"),
                "--json",
                str(tmp_path / "id.json"),
            ]
        )
        == 0
    )
    found = omnilpv.RobotParams.from_toml(tmp_path / "robot.toml").coefficients()
    assert max(relative_errors(found, other_robot.coefficients()).values()) < 0.01
    assert "NRMSE" in capsys.readouterr().out


def test_identify_cli_bad_log_exits_2_with_one_line(tmp_path, capsys):
    from omnilpv.cli import main

    (tmp_path / "log.csv").write_text("t,x,vx,y,vy,theta,omega,u0,u1,u2\n0,0,0,0,0,0,0,0,0,0\n")
    assert main(["identify", "--log", str(tmp_path / "log.csv"), "--out", str(tmp_path / "robot.toml")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1 and "'u3'" in err[0]


def test_excite_cli_writes_a_log_identify_reads(tmp_path):
    from omnilpv.cli import main

    assert (
        main(["excite", "--plant", "model", "--duration", "2", "--rate", "200", "--out", str(tmp_path / "log.csv")])
        == 0
    )
    log = read_log(tmp_path / "log.csv")
    assert log.t.size == 401 and np.max(np.abs(log.u)) <= 12.0 and np.ptp(log.q[:, 5]) > 0.1
    config = tmp_path / "exp.toml"  # an experiment file's robot (24 V here) is the one driven
    config.write_text("[robot]\nu_max = 24.0\n[simulation]\nduration = 5.0\n")
    assert (
        main(
            [
                "excite",
                "--plant",
                "model",
                "--duration",
                "2",
                "--rate",
                "200",
                "--config",
                str(config),
                "--out",
                str(tmp_path / "log24.csv"),
            ]
        )
        == 0
    )
    assert np.max(np.abs(read_log(tmp_path / "log24.csv").u)) > 12.0


# -- an impossible robot is never written; outliers of any size; magnitudes --------------------------------------


@pytest.mark.parametrize("column, name", [(1, "vx"), (5, "omega")])
@pytest.mark.parametrize("size", [3.0, 100.0, 900.0])
def test_a_gross_outlier_of_any_size_moves_nothing_and_keeps_honest_intervals(
    model_log, other_robot, column, name, size
):
    clean = identify(model_log)
    q = np.array(model_log.q)
    q[2000, column] += size  # one absurd sample; 900 m/s is within the log's bound of 1000 m/s
    with pytest.warns(UserWarning, match=rf"column '{name}' \(first at row 2001"):
        spiked = identify(Log(model_log.t, q, model_log.u))
    # the same 1 % as the clean log, and intervals neither collapsed (a leverage point) nor blown up
    assert max(relative_errors(spiked.coefficients, other_robot.coefficients()).values()) < 0.01
    for n in COEFFICIENT_NAMES:
        assert 0.5 * clean.ci95[n] <= spiked.ci95[n] <= 2.0 * clean.ci95[n], n
    assert max(spiked.nrmse.values()) < 0.01 and spiked.extra["windows_with_outliers"] >= 1
    assert any("gross outliers" in w for w in spiked.warnings)


@pytest.mark.parametrize("size, name, bound", [(1e12, "vx", "1000 m/s"), (1e200, "omega", "10000 rad/s")])
def test_magnitudes_beyond_the_physical_bound_are_refused_by_column_and_row(tmp_path, model_log, size, name, bound):
    data = np.column_stack([model_log.t, model_log.q, model_log.u])
    data[41, LOG_COLUMNS.index(name)] = size
    write_csv(tmp_path / "log.csv", ",".join(LOG_COLUMNS), data)
    with pytest.raises(ConfigError, match=rf"column '{name}' at row 42 is .*beyond the physical bound of {bound}"):
        identify(tmp_path / "log.csv")


def test_a_time_reversed_log_is_refused_naming_the_damping(model_log):
    reversed_log = Log(model_log.t, np.array(model_log.q)[::-1], np.array(model_log.u)[::-1])
    with pytest.raises(ConfigError, match=r"coefficient A11 = [0-9.]+ .* must be < 0 .*time-reversed"):
        identify(reversed_log)


@pytest.mark.parametrize(
    "order, match",
    [
        ([2, 3, 0, 1], r"coefficient b = -[0-9.]+ .* must be > 0 .*voltage columns u0..u3 swapped"),
        ([0, 3, 2, 1], r"coefficient A22 = [0-9.]+ .* must be < 0 .*voltage columns swapped"),
    ],
)
def test_swapped_voltage_labels_are_refused_naming_the_coefficient(model_log, order, match):
    with pytest.raises(ConfigError, match=match):
        identify(Log(model_log.t, model_log.q, np.array(model_log.u)[:, order]))


def test_a_fit_that_explains_nothing_warns_into_both_files_and_widens_its_intervals(tmp_path, model_log):
    rng = np.random.default_rng(7)
    q = np.array(model_log.q)
    hold = int(0.8 * q.shape[0])  # the held-out tail's vx replaced by a random walk the model cannot predict
    q[hold:, 1] = 0.5 + np.cumsum(0.02 * rng.standard_normal(q.shape[0] - hold))
    clean = identify(model_log)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bad = identify(Log(model_log.t, q, model_log.u), min_speed=0.0)
    assert bad.nrmse["x"] > 1.0
    assert any("no better than the mean" in w for w in bad.warnings)
    assert bad.ci95["A11"] > 10 * clean.ci95["A11"]
    text = bad.to_toml(tmp_path / "robot.toml").read_text()
    assert "# warning: the x equation predicts the held-out log no better than the mean" in text
    assert omnilpv.RobotParams.from_toml(tmp_path / "robot.toml")  # the file itself stays a robot file
    assert bad.to_dict()["warnings"] == list(bad.warnings)


def test_a_header_of_a_million_columns_is_refused_fast(tmp_path):
    import time

    names = [f"c{k}" for k in range(1_000_000)]
    (tmp_path / "wide.csv").write_text(",".join(names) + "\n" + ",".join("0" for _ in names) + "\n")
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="1000000 columns, more than the 10000"):
        read_log(tmp_path / "wide.csv")
    assert time.perf_counter() - start < 5.0


def test_duplicate_columns_are_found_in_linear_time(tmp_path):
    import time

    names = list(LOG_COLUMNS) + [f"extra{k}" for k in range(9_000)] + ["extra17"]
    (tmp_path / "dup.csv").write_text(",".join(names) + "\n")
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="duplicated column.*'extra17'"):
        read_log(tmp_path / "dup.csv")
    assert time.perf_counter() - start < 1.0  # header.count per name took minutes at this width


def test_identify_cli_refuses_an_impossible_robot_and_writes_nothing(tmp_path, model_log, capsys):
    from omnilpv.cli import main

    Log(model_log.t, model_log.q, -np.array(model_log.u)).to_csv(tmp_path / "log.csv")
    assert main(["identify", "--log", str(tmp_path / "log.csv"), "--out", str(tmp_path / "robot.toml")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1 and "coefficient b = -" in err[0] and not (tmp_path / "robot.toml").exists()


# -- the structure, chosen by the held-out fit -------------------------------------------------------------


def rigid_log(params: omnilpv.RobotParams, *, duration: float, rate: float, seed: int) -> Log:
    """A log of the rigid body (:func:`omnilpv.robot.dynamics`, ``structure="rigid"``) under the excitation."""
    from omnilpv.control.controller import rk4_step
    from omnilpv.robot.dynamics import dynamics

    excitation = Excitation(u_max=params.u_max, seed=seed)
    n = int(round(duration * rate))
    t = np.arange(n + 1) / rate
    q, u = np.zeros((n + 1, 6)), np.zeros((n + 1, 4))
    sines = excitation.multisines(t)
    for k in range(n + 1):
        u[k] = excitation.voltages(sines[k], q[k])
        if k < n:
            q[k + 1] = rk4_step(lambda x, v=u[k]: dynamics(params, x, v, structure="rigid"), q[k], 1.0 / rate)
    return Log(t, q, u)


def test_auto_keeps_the_structure_that_made_the_log_and_reports_both(model_log, other_robot):
    paper = identify(model_log, structure="auto")
    assert paper.structure == "paper" and paper.structure_nrmse["paper"] < paper.structure_nrmse["rigid"]
    rigid_made = rigid_log(other_robot, duration=12.0, rate=500.0, seed=3)
    rigid = identify(rigid_made, structure="auto")
    assert rigid.structure == "rigid" and rigid.structure_nrmse["rigid"] < rigid.structure_nrmse["paper"]
    # fitted in the structure that made it, the rigid log gives the same coefficients back (noise-free: 1 %)
    true = other_robot.coefficients_table1()
    for n in COEFFICIENT_NAMES:
        assert getattr(rigid.coefficients, n) == pytest.approx(getattr(true, n), rel=0.01, abs=1e-9)
    assert rigid.to_dict()["structure"] == "rigid"


def test_a_rigid_fit_writes_its_structure_into_the_robot_file(tmp_path, other_robot):
    result = identify(rigid_log(other_robot, duration=12.0, rate=500.0, seed=4), structure="auto")
    path = result.to_toml(tmp_path / "robot.toml")
    robot = omnilpv.RobotParams.from_mapping(__import__("tomllib").loads(path.read_text())["robot"])
    assert robot.structure == "rigid" and "chosen by the held-out fit" in path.read_text()


def test_the_mujoco_robot_without_bearing_friction_is_a_rigid_body(paper_params):
    pytest.importorskip("mujoco")
    from omnilpv.plants.excite import excite_mujoco
    from omnilpv.plants.mjcf import Mechanics
    from omnilpv.plants.mujoco_plant import MujocoPlant

    plant = MujocoPlant(paper_params, mechanics=Mechanics(bearing_friction=False))
    log = excite_mujoco(plant, duration=12.0, rate=500.0, seed=5)
    result = identify(log, structure="auto")
    assert result.structure == "rigid", (result.structure_nrmse, result.extra)
    # the paper's equations cannot explain it: their fit is ruled out, or predicts the held-out log worse
    paper = result.structure_nrmse.get("paper")
    assert paper is None and "paper" in result.extra["structure_refused"] or paper > result.structure_nrmse["rigid"]


def test_auto_needs_a_held_out_part(model_log):
    with pytest.raises(ConfigError, match="holdout must be > 0"):
        identify(model_log, structure="auto", holdout=0.0)
    with pytest.raises(ConfigError, match="'paper', 'rigid' or 'auto'"):
        identify(model_log, structure="newton")


def test_identify_cli_reports_the_structure_it_chose(tmp_path, other_robot, capsys):
    from omnilpv.cli import main

    log = tmp_path / "log.csv"
    rigid_log(other_robot, duration=12.0, rate=500.0, seed=6).to_csv(log)
    robot = tmp_path / "robot.toml"
    assert main(["identify", "--log", str(log), "--out", str(robot), "--structure", "auto"]) == 0
    out = capsys.readouterr().out
    assert "structure: rigid (held-out NRMSE of the translation: paper" in out
    assert 'structure = "rigid"' in robot.read_text()
    assert main(["identify", "--log", str(log), "--out", str(tmp_path / "r2.toml"), "--structure", "x"]) == 2
    assert "--structure must be" in capsys.readouterr().err
