"""The command line: reproduce writes everything; bad input exits 2 with one line."""

import json
import re

import numpy as np
import pytest
from test_cli_hardening import refused_at_once  # exit 2, exactly one line on stderr

from omnilpv.cli import main


def test_reproduce_writes_every_result(tmp_path, capsys):
    out = tmp_path / "results"
    assert main(["reproduce", "--out", str(out)]) == 0
    for name in ("gains.json", "trajectory.csv", "metrics.json"):
        assert (out / name).is_file()
    for fig in ("fig2_polytopes", "fig3_paths", "fig4_errors", "fig5_inputs"):
        assert (out / f"{fig}.png").stat().st_size > 10_000
        assert (out / f"{fig}.svg").read_text().lstrip().startswith("<?xml")
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "final_position_error_m",
        "final_heading_error_rad",
        "max_reference_deviation_m",
        "rms_position_error_m",
        "last_saturation_time_s",
        "certificate",
        "synthesis_time_s",
    ):
        assert key in metrics
    assert metrics["certificate"]["passed"] is True
    assert metrics["final_position_error_m"] <= 5e-3
    gains = json.loads((out / "gains.json").read_text())
    assert gains["format"] == "omnilpv.design/1"
    assert [np.array(r["K"]).shape for r in gains["regions"]] == [(8, 4, 6)] * 4
    assert not list(out.glob(".*.tmp*"))  # atomic writes leave no temporary files
    assert "results written" in capsys.readouterr().out


def test_design_then_simulate(tmp_path):
    gains = tmp_path / "d.json"
    assert main(["design", "--objective", "feasibility", "--out", str(gains)]) == 0
    assert main(["simulate", "--design", str(gains), "--out", str(tmp_path / "sim"), "--duration", "2"]) == 0
    assert (tmp_path / "sim" / "trajectory.csv").is_file()


def refused_in_a_stage(capsys, argv, *needles):
    """Exit 2 for bad input found while a stage works: the stages' one-line log, then the one error line.

    Nothing else on stderr: no traceback, no second error line, no blank line, and every line
    before the error is a stage's name (``omnilpv: loading design``), never a message.
    """
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert rc == 2 and "Traceback" not in err and lines and all(line.strip() for line in lines), err
    *stages, last = lines
    assert last.startswith("omnilpv: error: ") and all(n in last for n in needles), err
    assert all(re.fullmatch(r"omnilpv: [a-z][a-z ,]*", line) for line in stages), err
    return last


@pytest.mark.parametrize(
    "argv,field",
    [
        (["design", "--sigma", "-1", "--out", "x.json"], "sigma"),
        (["design", "--partition", "two", "--out", "x.json"], "partition"),
        (["simulate", "--design", "missing.json", "--out", "o"], "does not exist"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, monkeypatch, argv, field):
    monkeypatch.chdir(tmp_path)
    refused_at_once(capsys, argv, field)  # stderr is that one line and nothing else (no traceback, no progress)


def test_an_infeasible_partition_exits_2_with_one_error_line_after_the_stage(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused_in_a_stage(capsys, ["design", "--partition", "single", "--out", "x.json"], "loses rank")


def test_truncated_design_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "d.json"
    bad.write_text('{"format": "omnilpv.design/1", "X": [[1,')
    refused_in_a_stage(capsys, ["simulate", "--design", bad, "--out", tmp_path / "o"], "not valid JSON")


def test_bad_robot_file_exits_2(tmp_path, capsys):
    robot = tmp_path / "robot.toml"
    robot.write_text("M = -2.0\n")
    refused_at_once(capsys, ["design", "--params", robot, "--out", tmp_path / "d.json"], "'M'")


def test_bad_simulation_option_exits_2(tmp_path, capsys, paper_design):
    path = paper_design.save(tmp_path / "d.json")
    refused_at_once(capsys, ["simulate", "--design", path, "--out", tmp_path / "o", "--rate", "-5"], "--rate")


@pytest.mark.parametrize("command", ["reproduce", "design", "simulate"])
def test_help_explains_every_option(command, capsys):
    assert main([command, "--help"]) == 0
    text = capsys.readouterr().out
    assert "--out" in text and "default" in text


def test_simulate_warns_when_the_design_is_for_another_robot(tmp_path, capsys, paper_design):
    design_file = paper_design.save(tmp_path / "d.json")
    config = tmp_path / "heavy.toml"
    config.write_text("[robot]\nM = 2.6\n[simulation]\nduration = 2.0\n")
    assert main(["simulate", "--design", str(design_file), "--config", str(config), "--out", str(tmp_path / "o")]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warned) == 1 and "another robot" in warned[0]  # once, on one line


def test_config_and_flags_do_not_mix(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text('robot = "paper"\n')
    refused_at_once(
        capsys,
        ["design", "--config", config, "--sigma", "0.3", "--out", tmp_path / "d.json"],
        "--config replaces --sigma",
    )


def test_run_refuses_a_trajectory_beyond_the_saturation(tmp_path, capsys):
    config = tmp_path / "fast.toml"
    config.write_text('[trajectory]\nkind = "circle"\nradius = 3.0\nperiod = 2.0\n[simulation]\nduration = 2.0\n')
    refused_in_a_stage(capsys, ["run", "--config", config, "--out", tmp_path / "o"], "beyond the saturation")
