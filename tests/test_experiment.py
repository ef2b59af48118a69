"""Experiment files: parsing, refusal of unknown keys and bad values, trajectory checks."""

import math

import pytest

import omnilpv
from omnilpv import ConfigError
from omnilpv.robot.feasibility import check_trajectory
from omnilpv.robot.trajectory import Circle, Lemniscate
from omnilpv.studies.experiment import Experiment, trajectory_from_dict


def write(tmp_path, text):
    path = tmp_path / "exp.toml"
    path.write_text(text)
    return path


def test_minimal_file_is_the_papers_run(tmp_path):
    exp = Experiment.from_toml(write(tmp_path, 'robot = "paper"\n'))
    assert exp.params == omnilpv.RobotParams.paper() and exp.sigma == 0.1 and exp.rate == 1000.0
    assert isinstance(exp.trajectory, Circle) and exp.initial_state == (0.0,) * 6


def test_full_file(tmp_path):
    exp = Experiment.from_toml(
        write(
            tmp_path,
            """
[robot]
M = 3.0
u_max = 24
[design]
sigma = 0.2
partition = 8
[trajectory]
kind = "lemniscate"
a = 1.0
period = 25.0
heading = "tangent"
[simulation]
duration = 5.0
rate = 500.0
initial_state = [0.1, 0, 0, 0, 0.5, 0]
[checks]
allow_fast_rotation = true
""",
        )
    )
    assert exp.params.M == 3.0 and exp.params.u_max == 24.0 and exp.partition == 8
    assert isinstance(exp.trajectory, Lemniscate) and exp.rate == 500.0 and exp.allow_fast_rotation


@pytest.mark.parametrize(
    "text,match",
    [
        ("[desgin]\nsigma = 0.1\n", "unknown key.*'desgin'"),
        ("[design]\nsgima = 0.1\n", "unknown key.*'sgima'"),
        ("[robot]\nmass = 1\n", "unknown parameter.*'mass'"),
        ("[robot]\nM = -1\n", "'M'.*> 0"),
        ("[robot]\nCv = -0.5\n", "'Cv'.*>= 0"),
        ("[simulation]\nduration = 0\n", "duration"),
        ("[simulation]\nduration = -3\n", "duration"),
        ("[simulation]\nrate = 0\n", "rate"),
        ("[simulation]\ninitial_state = [0, 0]\n", "initial_state"),
        ('[trajectory]\nkind = "spiral"\n', "kind must be one of"),
        ('[trajectory]\nkind = "circle"\nradus = 2\n', "unknown key.*'radus'"),
        ('[trajectory]\nkind = "circle"\nradius = 0\n', "radius"),
        ('[trajectory]\nkind = "lemniscate"\ncenter = 3\n', "center must be two numbers"),
        ('[trajectory]\nkind = "rectangle"\ncenter = [1, "a"]\n', "center"),
        ('[trajectory]\nkind = "csv"\npath = 3\n', "needs path"),
        ('[checks]\nallow_fast_rotation = "yes"\n', "true or false"),
        ('robot = "mine"\n', "robot must be"),
        ("sigma = = 1", "not valid TOML"),
        ('[design]\nlyapunov = "quadratic"\n', r"\[design\] lyapunov must be one of 'common'"),
        ('[design]\nlyapunov = "dilated"\nsaturation = "avoid"\n', "lyapunov = 'dilated' does not combine"),
    ],
)
def test_bad_files_name_the_field(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        Experiment.from_toml(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        Experiment.from_toml(tmp_path / "none.toml")


def test_check_finds_a_feedforward_beyond_the_saturation():
    fast = Circle(radius=3.0, period=2.0)  # 9.4 m/s: far beyond what 12 V can hold
    check = check_trajectory(fast, omnilpv.RobotParams.paper(), duration=2.0)
    assert not check.voltage_ok and "beyond the saturation" in check.problems()[0]
    exp = Experiment(trajectory=fast, duration=2.0)
    with pytest.raises(ConfigError, match="wheel .* at t = .* V beyond the saturation"):
        exp.check()
    Experiment(trajectory=fast, duration=2.0, allow_saturating_feedforward=True).check()  # overridden


def test_check_finds_rotation_beyond_the_polytope_and_suggests_a_box():
    spinning = Circle(radius=1.0, period=40.0, heading={"kind": "rate", "rate": 3.0})
    exp = Experiment(trajectory=spinning, duration=5.0, omega_max=2.0)
    with pytest.raises(ConfigError, match="omega.* reaches 3 rad/s"):
        exp.check()
    check = check_trajectory(Circle(), omnilpv.RobotParams.paper(), duration=20.0)
    assert check.voltage_ok and check.omega_ok
    assert check.max_abs_omega == pytest.approx(2 * 3.141592653589793 / 20)
    assert check.suggested_omega_max() < 1.0  # the paper's circle needs far less than omega_bar = 29 rad/s
    assert all(h > 0 for h in check.headroom_V)


def test_design_with_the_suggested_box_is_certified_with_lower_gains(paper_design):
    check = check_trajectory(Circle(), omnilpv.RobotParams.paper(), duration=20.0)
    tight = omnilpv.design(omega_max=check.suggested_omega_max())
    assert tight.certificate.passed and tight.max_gain < paper_design.max_gain


def test_csv_paths_are_relative_to_the_config(tmp_path):
    (tmp_path / "p.csv").write_text("t,x,y\n" + "".join(f"{k},{0.1 * k},{0.0}\n" for k in range(10)))
    traj = trajectory_from_dict({"kind": "csv", "path": "p.csv"}, base_dir=tmp_path)
    assert traj.evaluate(0.0)[0].shape == (3,)


def test_design_lyapunov_key_reaches_the_design(tmp_path):
    """``[design] lyapunov = "dilated"`` makes the dilated design (slack G stored, spec names it), which the
    load re-checks; the common condition stays the default and leaves no ``lyapunov`` section."""
    exp = Experiment.from_toml(write(tmp_path, '[design]\nobjective = "min_gain"\nlyapunov = "dilated"\n'))
    d = exp.make_design()
    assert d.spec["lyapunov"] == "dilated" and d.extra["lyapunov"]["condition"] == "dilated"
    d.save(tmp_path / "d.json")
    assert omnilpv.Design.load(tmp_path / "d.json").spec == d.spec
    assert "lyapunov" not in Experiment.from_toml(write(tmp_path, 'robot = "paper"\n')).make_design().extra


@pytest.mark.parametrize(
    "kw, field",
    [({"duration": None}, "duration"), ({"rate": None}, "rate"), ({"omega_limit": math.nan}, "omega_limit")],
)
def test_check_trajectory_refuses_what_is_not_a_number_by_name(kw, field):
    """The API takes None where TOML cannot: it is refused by name before any arithmetic."""
    with pytest.raises(ConfigError, match=rf"^check_trajectory: {field} must be a finite number"):
        check_trajectory(Circle(), omnilpv.RobotParams.paper(), **{"duration": 20.0, **kw})
