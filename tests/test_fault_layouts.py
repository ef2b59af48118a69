"""Fault tolerance where the wheels allow it: a lost wheel can be hidden only when the other wheels still span
every body twist (the rim matrix without its column keeps rank 3). That holds for four or more omni wheels and
for four mecanum wheels; on three omni wheels it fails, and ``design --faults`` and ``fault-study`` say so, with
what can still be done, before any work. ``fault-study --config`` runs an experiment file's robot and path."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_base_model import BASES, BODY

import omnilpv
from omnilpv.cli import main
from omnilpv.control.virtual_actuator import check_redundancy
from omnilpv.errors import ConfigError
from omnilpv.robot import RobotParams


def base(name: str) -> RobotParams:
    return RobotParams.from_mapping({**BODY, **BASES[name], "structure": "rigid"})


@pytest.mark.parametrize("name", ["robocup", "mecanum"])
def test_four_wheels_keep_every_twist_after_any_loss(name):
    layout = base(name).wheels
    for j in range(layout.n_wheels):
        assert layout.twist_lost_without(j) is None
        assert np.linalg.matrix_rank(np.delete(layout.G, j, axis=1)) == 3
    paper = RobotParams.paper().wheels
    assert all(paper.twist_lost_without(j) is None for j in range(4))


def test_three_omni_wheels_lose_a_twist_with_any_wheel():
    layout = base("three").wheels
    for j in range(3):
        missing = layout.twist_lost_without(j)
        assert missing is not None and np.max(np.abs(missing)) == 1.0
        # the missing twist is the one the two remaining wheels cannot feel: their rim speeds are zero there
        assert np.allclose(np.delete(layout.G, j, axis=1).T @ missing, 0.0, atol=1e-12)
        with pytest.raises(
            ConfigError, match=rf"wheel {j}: once it is lost.*weakened or reversed wheel.*stop the robot"
        ):
            check_redundancy(base("three"), j)


def _three_wheel_config(tmp_path):
    path = tmp_path / "three.toml"
    path.write_text('[robot]\nstructure = "rigid"\n[robot.ring]\nangles_deg = [90.0, 210.0, 330.0]\nradius = 0.1\n')
    return path


@pytest.mark.parametrize(
    "argv",
    [
        ["design", "--faults", "lost@0", "--out", "{out}/gains.json"],
        ["fault-study", "--wheel", "1", "--out", "{out}/faults"],
    ],
    ids=["design", "fault-study"],
)
def test_a_base_that_cannot_hide_a_loss_says_so_in_one_line(tmp_path, capsys, argv):
    config = _three_wheel_config(tmp_path)
    args = [a.replace("{out}", str(tmp_path)) for a in argv] + ["--config", str(config)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no virtual actuator can hide the loss" in err[0] and "Traceback" not in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["three.toml"]  # nothing written


def test_a_base_that_cannot_hide_a_loss_still_hides_a_weakened_wheel(tmp_path, capsys):
    """A weakened wheel still pushes: three wheels keep rank 3 under it, so ``design --faults partial@0`` builds
    and certifies that actuator where ``lost@0`` is refused; the file reloads with it."""
    out = tmp_path / "gains.json"
    config = _three_wheel_config(tmp_path)
    assert main(["design", "--config", str(config), "--faults", "partial@0", "--out", str(out)]) == 0
    assert "virtual actuators (1: partial@0)" in capsys.readouterr().out
    loaded = omnilpv.Design.load(out)
    assert loaded.extra["virtual_actuators"]["certificate"]["n_actuators"] == 1 and loaded.params.n_wheels == 3
    assert main(["design", "--config", str(config), "--faults", "lost@3", "--out", str(out)]) == 2
    assert "wheel '3' of 'lost' must be 'all' or an index 0..2" in capsys.readouterr().err


@pytest.mark.slow  # 14 s: the study designs three virtual actuators and runs ten fault-tolerant loops
def test_fault_study_takes_an_experiment_file(tmp_path, capsys):
    config = tmp_path / "short.toml"
    config.write_text(
        '[trajectory]\nkind = "circle"\nradius = 1.0\nperiod = 10.0\n[simulation]\nduration = 3.0\nrate = 500.0\n'
    )
    out = tmp_path / "faults"
    assert main(["fault-study", "--config", str(config), "--wheel", "2", "--time", "1.5", "--out", str(out)]) == 0
    study = json.loads((out / "fault_study.json").read_text())
    rows = study["rows"] if isinstance(study, dict) and "rows" in study else study
    assert rows and all(r["wheel"] == 2 and r["onset_s"] == 1.5 for r in rows)
    manifest = json.loads((out / "manifest.json").read_text())
    assert "config" in json.dumps(manifest["inputs"])  # the file the results depend on, hashed
    assert main(["fault-study", "--config", str(config), "--time", "3.0", "--out", str(tmp_path / "x")]) == 2
    assert "--time" in capsys.readouterr().err
