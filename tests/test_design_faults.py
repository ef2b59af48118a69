"""`omnilpv design --faults SPEC` and the feedforward under hidden faults."""

import json

import numpy as np
import pytest
from test_cli_hardening import refused_at_once  # exit 2, exactly one line on stderr

import omnilpv
from omnilpv.cli import main
from omnilpv.robot.feasibility import check_trajectory
from omnilpv.studies.fault_feasibility import experiment_trajectories, feasibility_lines, hidden_fault_feasibility

EXAMPLES = ("examples/paper.toml", "examples/lemniscate.toml")


def test_design_writes_certified_virtual_actuators(tmp_path, capsys):
    out = tmp_path / "d.json"
    assert main(["design", "--faults", "lost@0", "--out", str(out), "--trajectories", *EXAMPLES]) == 0
    text = capsys.readouterr().out
    assert "virtual actuators (1: lost@0)" in text
    assert "paper: " in text and "lemniscate: " in text and "within under lost@0" in text
    doc = json.loads(out.read_text())
    assert [(a["wheel"], a["kind"]) for a in doc["virtual_actuators"]["actuators"]] == [(0, "lost")]
    assert doc["virtual_actuators_certificate"]["passed"] is True
    loaded = omnilpv.Design.load(out)  # certified again, from the numbers
    assert loaded.extra["virtual_actuators"]["certificate"]["max_real_part"] < -loaded.sigma


@pytest.mark.parametrize(
    "spec, needles",
    [
        ("lost@5", ("--faults", "wheel '5'", "0..3")),
        ("broken", ("--faults", "kind 'broken'", "lost, reversed, partial")),
        ("lost@0,x", ("--faults", "kind 'x'", "lost, reversed, partial")),
        ("", ("--faults", "KIND[@WHEELS]")),
    ],
)
def test_bad_fault_spec_exits_2_with_one_line(tmp_path, capsys, spec, needles):
    refused_at_once(capsys, ["design", "--faults", spec, "--out", str(tmp_path / "d.json")], *needles)
    assert not (tmp_path / "d.json").exists()


def test_trajectories_need_faults_and_existing_files(tmp_path, capsys):
    refused_at_once(
        capsys,
        ["design", "--trajectories", EXAMPLES[0], "--out", str(tmp_path / "d.json")],
        "--trajectories",
        "--faults",
    )
    refused_at_once(
        capsys,
        [
            "design",
            "--faults",
            "lost@0",
            "--trajectories",
            str(tmp_path / "none.toml"),
            "--out",
            str(tmp_path / "d.json"),
        ],
        "none.toml",
    )


@pytest.fixture(scope="module")
def rows(paper_design):
    paths = {"circle": (omnilpv.Circle(), 20.0), "fast": (omnilpv.Circle(radius=2.0, period=4.0), 4.0)}
    paths.update(experiment_trajectories(["examples/lemniscate.toml"]))
    return hidden_fault_feasibility(paper_design, paths, faults="lost@all,reversed@1,partial@3")


def _row(rows, trajectory, fault):
    return next(r for r in rows if r["trajectory"] == trajectory and r["fault"] == fault)


def test_reversed_wheel_asks_for_the_healthy_voltages(rows):
    """Reversed polarity: N = diag(1, ..., -1, ...) and no extra voltage, so |N u^r| = |u^r| wheel by wheel."""
    for name in ("circle", "fast", "lemniscate"):
        np.testing.assert_allclose(
            _row(rows, name, "reversed@1")["peak_V"], _row(rows, name, "none")["peak_V"], rtol=1e-12
        )


def test_lost_wheel_gets_no_voltage_and_healthy_peaks_are_bounded_by_the_trajectory_check(rows, paper_params):
    for wheel in range(4):
        assert _row(rows, "circle", f"lost@{wheel}")["peak_V"][wheel] < 1e-12  # the pseudo-inverse's zero row
    # check_trajectory takes the worst Coulomb signs; the path's own signs are one of them
    check = check_trajectory(omnilpv.Circle(), paper_params, duration=20.0)
    assert np.all(np.array(_row(rows, "circle", "none")["peak_V"]) <= np.array(check.peak_feedforward_V) + 1e-9)


def test_a_too_fast_circle_is_reported_beyond_the_saturation(rows, paper_params):
    # the nominal feedforward of a 4 s circle of 2 m already exceeds u_max (the trajectory check says so)
    assert not check_trajectory(omnilpv.Circle(radius=2.0, period=4.0), paper_params, duration=4.0).voltage_ok
    assert not _row(rows, "fast", "none")["feasible"] and not _row(rows, "fast", "reversed@1")["feasible"]
    for r in rows:
        assert r["feasible"] == (r["max_peak_V"] <= r["u_max_V"])
    fast = next(line for line in feasibility_lines(rows) if line.startswith("fast:"))
    assert "beyond under" in fast and "reversed@1" in fast.split("beyond under")[1]


@pytest.mark.slow
def test_design_every_fault_of_every_wheel(tmp_path, capsys):
    out = tmp_path / "d.json"
    assert main(["design", "--faults", "all", "--out", str(out)]) == 0
    assert "virtual actuators (12: lost@0,1,2,3,reversed@0,1,2,3,partial@0,1,2,3)" in capsys.readouterr().out
    loaded = omnilpv.Design.load(out)
    assert loaded.extra["virtual_actuators"]["certificate"]["n_actuators"] == 12
