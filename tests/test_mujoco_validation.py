"""``omnilpv validate``: model and MuJoCo side by side, identification, redesign; bad input exits 2."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from omnilpv.cli import main

SHORT = """
[robot]
[robot.mechanics]
roller_count = {count}
wheel_mass = {wheel_mass}
[simulation]
duration = 2.0
rate = 1000.0
"""


@pytest.mark.slow  # an end-to-end run: `make test-slow`
def test_validate_writes_both_runs_the_identification_and_the_model_file(tmp_path):
    config = tmp_path / "short.toml"
    config.write_text(SHORT.format(count=16, wheel_mass=0.05))
    out = tmp_path / "out"
    assert (
        main(
            [
                "validate",
                "--config",
                str(config),
                "--out",
                str(out),
                "--identify-duration",
                "10",
                "--no-checks",
                "--no-animation",
                "--log-format",
                "csv,rosbag2",
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["tracking"]) == {"model", "mujoco", "mujoco_identified"}
    if importlib.util.find_spec("rosbags") is not None:  # one bag per run, read back
        from omnilpv.export.rosbag2 import read_rosbag2

        for name in metrics["tracking"]:
            bag = read_rosbag2(out / f"trajectory_{name}_bag")
            assert bag.u.shape[1] == 4 and bag.t_command.size > 100
    for run in metrics["tracking"].values():  # 2 m off the circle at t = 0, a quarter of that after 2 s
        assert run["final_position_error_m"] < 0.5
    assert metrics["identification"]["coefficients"]["b"] > 0 and metrics["identification"]["windows"] > 100
    assert "<mujoco" in (out / "robot.xml").read_text()
    for name in (
        "fig3_paths.png",
        "fig4_errors.svg",
        "fig5_inputs.png",
        "trajectory_mujoco.csv",
        "excitation_log.csv",
        "robot_identified.toml",
    ):
        assert (out / name).is_file(), name


@pytest.mark.parametrize("count, wheel_mass, field", [(12, 0.05, "roller_count"), (16, 0.7, "robot.mechanics")])
def test_mechanics_that_cannot_be_built_exit_2_naming_the_field(tmp_path, capsys, count, wheel_mass, field):
    config = tmp_path / "bad.toml"
    config.write_text(SHORT.format(count=count, wheel_mass=wheel_mass))
    assert main(["validate", "--config", str(config), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_a_rate_that_is_not_whole_mujoco_steps_exits_2(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text("[robot]\n[robot.mechanics]\ntimestep = 0.0005\n[simulation]\nrate = 300.0\n")
    assert main(["validate", "--config", str(config), "--out", str(tmp_path / "out")]) == 2
    assert "whole number of MuJoCo steps" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before the output folder was made


def test_unknown_mechanics_key_exits_2(tmp_path, capsys):
    config = tmp_path / "bad.toml"
    config.write_text("[robot]\n[robot.mechanics]\nroller_cnt = 16\n")
    assert main(["validate", "--config", str(config), "--out", str(tmp_path / "out")]) == 2
    assert "roller_cnt" in capsys.readouterr().err


@pytest.mark.slow
def test_validation_study_meets_the_issue_targets(tmp_path):
    out = tmp_path / "out"
    assert main(["validate", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert all(metrics["targets"].values()), metrics["targets"]
    physics = metrics["physics"]
    assert abs(physics["mass_kg"]["relative_difference"]) < 0.01
    assert abs(physics["vertical_inertia_kgm2"]["relative_difference"]) < 0.01
    assert physics["every_wheel_touches_at_every_step"]
    assert all(r["height_ripple_mm"] < 0.5 for r in metrics["ripple"] if r["roller_shape"] == "ellipsoid")
    assert (out / metrics["animation"]["file"]).read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_experiment_files_run_on_the_mujoco_plant(tmp_path):
    from omnilpv.studies.experiment import Experiment

    data = {
        "robot": {"mechanics": {"roller_count": 20}},
        "simulation": {"plant": "mujoco", "duration": 0.5, "rate": 500.0},
    }
    exp = Experiment.from_dict(data)
    assert exp.plant == "mujoco" and exp.mechanics == {"roller_count": 20}
    result = exp.run(exp.make_design())
    assert result.engine == "mujoco" and result.q.shape == (251, 6)
    config = tmp_path / "mj.toml"
    config.write_text(
        '[robot]\n[robot.mechanics]\nroller_count = 20\n[simulation]\nplant = "mujoco"\nduration = 0.5\nrate = 500.0\n'
    )
    assert main(["run", "--config", str(config), "--out", str(tmp_path / "out"), "--no-animation"]) == 0
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["duration_s"] == pytest.approx(0.5)


def test_an_unknown_plant_is_refused_by_name():
    from omnilpv.errors import ConfigError
    from omnilpv.studies.experiment import Experiment

    with pytest.raises(ConfigError, match="plant must be one of 'model', 'mujoco'"):
        Experiment.from_dict({"simulation": {"plant": "gazebo"}})
    with pytest.raises(ConfigError, match="roller_count"):  # checked when the experiment is read
        Experiment.from_dict({"robot": {"mechanics": {"roller_count": 10}}, "simulation": {"plant": "mujoco"}})


def test_campaign_runs_on_the_mujoco_plant(tmp_path):
    from omnilpv.errors import ConfigError
    from omnilpv.studies.campaign import CampaignSpec, load_results, run_campaign

    data = {
        "runs": 2,
        "chunk_size": 2,
        "duration": 1.0,
        "plant": "mujoco",
        "mechanics": {"roller_count": 16},
        "uncertainty": {"levels": [0.05]},
        "noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02]},
        "rates": {"values": [500.0]},
    }
    spec = CampaignSpec.from_dict(data)
    summary = run_campaign(spec, tmp_path / "camp", in_process=True)
    rows = load_results(tmp_path / "camp")
    assert len(rows) == 2 and summary is not None
    table = rows.to_pylist() if hasattr(rows, "to_pylist") else rows.to_dict("records")
    assert all(r["status"] == 0 and r["final_position_error_m"] < 2.0 for r in table)
    with pytest.raises(ConfigError, match="without \\[delay\\]"):
        CampaignSpec.from_dict({**data, "delay": {"samples": [1]}})
    with pytest.raises(ConfigError, match="without \\[delay\\] and without \\[faults\\] ftc"):
        CampaignSpec.from_dict({**data, "faults": {"probability": 1.0, "kinds": ["lost"], "ftc": True}})
    with pytest.raises(ConfigError, match="add kinds"):
        CampaignSpec.from_dict({**data, "faults": {"probability": 1.0}})
    with pytest.raises(ConfigError, match="plant must be"):
        CampaignSpec.from_dict({**data, "plant": "gazebo"})
    with pytest.raises(ConfigError, match="roller_count"):
        CampaignSpec.from_dict({**data, "mechanics": {"roller_count": 10}})


def test_a_mujoco_campaign_row_is_the_mujoco_run_with_its_drawn_fault(tmp_path):
    """A campaign on the MuJoCo robot with ``[faults] kinds`` gives each faulty run its drawn wheel fault:
    the row equals ``omnilpv.simulate`` of the same robot with that WheelFault, and differs from the run
    without it (a wheel reversed from t = 0.2 s drives against the others)."""
    from omnilpv import simulate
    from omnilpv.fault.campaign_faults import faults_of
    from omnilpv.plants import Mechanics, MujocoPlant
    from omnilpv.robot.params import RobotParams
    from omnilpv.studies.campaign import STATE_NAMES, CampaignSpec, draw_run, load_results, run_campaign

    spec = CampaignSpec.from_dict(
        {
            "runs": 1,
            "chunk_size": 1,
            "duration": 0.6,
            "plant": "mujoco",
            "mechanics": {"roller_count": 16},
            "rates": {"values": [500.0]},
            "faults": {"probability": 1.0, "kinds": ["reversed"], "time": [0.2, 0.2]},
        }
    )
    run_campaign(spec, tmp_path / "camp", in_process=True)
    row = load_results(tmp_path / "camp").to_pylist()[0]
    assert row["fault_kind"] == "reversed" and row["fault_wheel"] >= 0 and row["fault_time_s"] == 0.2
    design = spec.make_design()
    draw = draw_run(spec, design.params, 0)
    assert draw["fault_wheel"] == row["fault_wheel"]
    params = RobotParams.from_mapping(draw["params"])
    mech = Mechanics.from_mapping({"roller_count": 16})
    kw = dict(duration=0.6, rate=500.0, initial_state=np.array([draw[f"q0_{n}"] for n in STATE_NAMES]))
    d = design
    faulty = simulate(
        d,
        spec.make_trajectory(draw["trajectory"]),
        plant=MujocoPlant(params, mechanics=mech),
        faults=faults_of(draw, params.u_max, 0.6),
        **kw,
    )
    healthy = simulate(d, spec.make_trajectory(draw["trajectory"]), plant=MujocoPlant(params, mechanics=mech), **kw)
    assert row["final_position_error_m"] == pytest.approx(faulty.metrics["final_position_error_m"], rel=1e-12)
    # the reversed wheel acts: the run ends centimetres away from the healthy one (0.3 m here)
    assert abs(faulty.metrics["final_position_error_m"] - healthy.metrics["final_position_error_m"]) > 0.05


@pytest.mark.slow
def test_a_mujoco_campaign_on_dask_gives_the_in_process_rows(tmp_path):
    import math

    from omnilpv.studies.campaign import CampaignSpec, load_results, run_campaign

    spec = CampaignSpec.from_dict(
        {
            "runs": 2,
            "chunk_size": 1,
            "duration": 1.0,
            "plant": "mujoco",
            "mechanics": {"roller_count": 16},
            "uncertainty": {"levels": [0.05]},
            "noise": {"std": [0.002, 0.01, 0.002, 0.01, 0.005, 0.02]},
            "rates": {"values": [500.0]},
        }
    )
    run_campaign(spec, tmp_path / "here", in_process=True)
    run_campaign(spec, tmp_path / "dask", workers=2)
    here, dask = (load_results(tmp_path / name).to_pylist() for name in ("here", "dask"))
    assert len(here) == len(dask) == 2

    def same(a, b):
        return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))

    assert all(same(x[k], y[k]) for x, y in zip(here, dask, strict=False) for k in x)
