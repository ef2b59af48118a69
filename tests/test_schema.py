"""The config tables' declarations: every field refuses None and names itself, absent fields take the declared
default, and a quantity has one range whether it comes from a TOML file, a campaign spec or the Python API."""

import math
import re

import pytest

from omnilpv import ConfigError, RobotParams
from omnilpv.fault.campaign_faults import FAULT_OPTIONS
from omnilpv.robot.params import LUMPED, ROBOT
from omnilpv.robot.wheel_faults import FAULT_TABLE, WheelFault
from omnilpv.schema import DURATION, INITIAL_STATE, RATE, STATE_LIMITS, Field, Table, reject_unknown
from omnilpv.studies.campaign import CampaignSpec
from omnilpv.studies.campaign.spec import SECTIONS, SPEC
from omnilpv.studies.experiment import CHECKS, DESIGN, FIELDS, SIMULATION, Experiment

EXPERIMENT_TABLES = {"design": DESIGN, "simulation": SIMULATION, "checks": CHECKS}


def _cases(tables):
    return [(section, key) for section, table in tables.items() for key in table.fields]


@pytest.mark.parametrize("section,key", _cases(EXPERIMENT_TABLES))
def test_none_in_any_experiment_field_is_refused_by_name(section, key):
    with pytest.raises(ConfigError, match=rf"^exp\.toml: \[{section}\] {key} .*got None$"):
        Experiment.from_dict({section: {key: None}}, source="exp.toml")


@pytest.mark.parametrize("key", [k for k, f in FIELDS.items() if not f.nullable])
def test_none_in_the_python_constructor_is_refused_by_name(key):
    with pytest.raises(ConfigError, match=rf"^experiment: {key} .*got None$"):
        Experiment(**{key: None})


@pytest.mark.parametrize("key", [k for k, f in FIELDS.items() if f.nullable])
def test_a_nullable_field_is_optional_in_python_but_never_none_in_a_table(key):
    assert getattr(Experiment(**{key: None}), key) is None
    with pytest.raises(ConfigError, match=rf"\] {key} .*got None$"):
        Experiment.from_dict({"design": {key: None}})


def test_absent_fields_take_the_declared_defaults():
    exp = Experiment.from_dict({})
    for key, f in FIELDS.items():
        assert getattr(exp, key) == f.default, key
    spec = CampaignSpec.from_dict({})
    assert (spec.seed, spec.runs, spec.duration) == (0, SPEC.fields["runs"].default, DURATION.default)
    for table, names in SECTIONS.values():
        for key, name in names.items():
            assert getattr(spec, name) == table.fields[key].default, name


@pytest.mark.parametrize("key", sorted(ROBOT.fields))
def test_none_in_any_robot_field_is_refused_by_name(key):
    with pytest.raises(ConfigError, match=rf"^robot parameter '{key}' .*got None$"):
        Experiment.from_dict({"robot": {key: None}}, source="exp.toml")
    values = RobotParams.paper().to_dict()
    with pytest.raises(ConfigError, match=rf"'{key}' .*got None$"):
        RobotParams(**{**values, key: None})


@pytest.mark.parametrize("key", LUMPED + ("u_max", "Kt", "l", "r", "R", "d"))
def test_none_in_any_lumped_robot_field_is_refused_by_name(key):
    lumped = {n: v for n, v in zip(LUMPED, RobotParams.paper().coefficients().as_array(), strict=False)}
    with pytest.raises(ConfigError, match=rf"{key}'? .*got None$"):
        RobotParams.from_mapping({**lumped, key: None}, source="[robot]")


@pytest.mark.parametrize("key", sorted(FAULT_TABLE.fields))
def test_none_in_any_fault_field_is_refused_by_name(key):
    table = {"wheel": 0, key: None}
    with pytest.raises(ConfigError, match=rf"^exp\.toml: \[\[faults\]\] 0: fault {key}\b.*got None$"):
        Experiment.from_dict({"faults": [table]}, source="exp.toml")
    with pytest.raises(ConfigError, match=rf"^fault {key}\b.*got None$"):
        WheelFault(**table)


def test_a_fault_table_without_its_wheel_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"\[\[faults\]\] 0: wheel is required"):
        Experiment.from_dict({"faults": [{"kind": "lost"}]})


@pytest.mark.parametrize("key", sorted(SPEC.fields))
def test_none_at_the_top_of_a_campaign_spec_is_refused_by_name(key):
    with pytest.raises(ConfigError, match=rf"^spec: (\[{key}\] .*|{key} .*|.*\[\[{key}\]\] a list of tables)"):
        CampaignSpec.from_dict({key: None}, source="spec")


@pytest.mark.parametrize(
    "section,key", [(s, k) for s, (table, _) in SECTIONS.items() for k in table.fields] + _cases({"checks": CHECKS})
)
def test_none_in_any_campaign_table_field_is_refused_by_name(section, key):
    with pytest.raises(ConfigError, match=rf"^spec: \[{section}\] {key}\b.*got None$"):
        CampaignSpec.from_dict({section: {key: None}}, source="spec")


@pytest.mark.parametrize("key", sorted(DESIGN.fields))
def test_none_in_a_campaign_design_table_is_refused_when_the_spec_is_read(key):
    with pytest.raises(ConfigError, match=rf"^spec: \[design\] {key} .*got None$"):
        CampaignSpec.from_dict({"design": {key: None}}, source="spec")


def test_none_in_the_uncertainty_and_trajectory_tables_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"\[design.uncertainty\]\.M .*got None$"):
        Experiment.from_dict({"design": {"uncertainty": {"M": None}}})
    for table in ({"kind": "circle", "heading": None}, {"kind": "lemniscate", "period": None}):
        key = next(k for k, v in table.items() if v is None)
        with pytest.raises(ConfigError, match=rf"{key} .*got None$"):
            Experiment.from_dict({"trajectory": table})


def test_the_unknown_key_message_is_one_message():
    with pytest.raises(ConfigError, match=r"^here: unknown key\(s\) 'b', 'c'; allowed: a, d$"):
        reject_unknown("here", {"a": 1, "c": 2, "b": 3}, {"d", "a"})
    table = Table({"a": Field("number", minimum=0.0, unit="m")})
    with pytest.raises(ConfigError, match=r"^\[t\]: unknown key\(s\) 'x'; allowed: a$"):
        table.parse({"x": 1}, where="[t]")
    with pytest.raises(ConfigError, match=r"^\[t\] a must be a finite number >= 0 m, got -1$"):
        table.parse({"a": -1}, where="[t]")
    with pytest.raises(ConfigError, match=r"^\[t\] must be a table$"):
        table.parse([1], where="[t]")
    for where, data in (
        ("exp.toml: [design]", {"design": {"sgima": 1}}),
        ("exp.toml: [simulation]", {"simulation": {"durration": 1}}),
        ("exp.toml", {"desgin": {}}),
    ):
        with pytest.raises(ConfigError, match=rf"^{re.escape(where)}: unknown key\(s\)"):
            Experiment.from_dict(data, source="exp.toml")
    with pytest.raises(ConfigError, match=r"^spec: \[noise\]: unknown key\(s\) 'sdt'; allowed: levels, std$"):
        CampaignSpec.from_dict({"noise": {"sdt": [0.0] * 6}}, source="spec")


# -- one range per quantity: the same values refused from a file, a campaign spec and the API -------------------


def _write(tmp_path, text):
    path = tmp_path / "exp.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("value", [0.0, -1.0, math.inf, DURATION.maximum * 1.001])
def test_a_duration_is_refused_the_same_way_everywhere(tmp_path, value):
    with pytest.raises(ConfigError, match=r"\[simulation\] duration must be a finite number in \(0, 1e\+06\] s"):
        Experiment.from_toml(_write(tmp_path, f"[simulation]\nduration = {value!r}\nrate = 1.0\n"))
    with pytest.raises(ConfigError, match=r"^campaign spec: duration must be a finite number in \(0, 1e\+06\] s"):
        CampaignSpec.from_dict({"duration": value})
    with pytest.raises(ConfigError, match=r"^experiment: duration must be a finite number in \(0, 1e\+06\] s"):
        Experiment(duration=value, rate=1.0)


def test_the_longest_duration_is_accepted_everywhere(tmp_path):
    top = DURATION.maximum
    assert Experiment.from_toml(_write(tmp_path, f"[simulation]\nduration = {top!r}\nrate = 1.0\n")).duration == top
    assert CampaignSpec.from_dict({"duration": top}).duration == top
    assert Experiment(duration=top, rate=1.0).duration == top


@pytest.mark.parametrize("value", [0.0, -5.0, 1e308])
def test_a_controller_rate_is_refused_the_same_way_everywhere(tmp_path, value):
    span = r"must be a finite number in \(0, 1e\+06\] Hz"
    with pytest.raises(ConfigError, match=rf"\[simulation\] rate {span}"):
        Experiment.from_toml(_write(tmp_path, f"[simulation]\nrate = {value!r}\n"))
    with pytest.raises(ConfigError, match=rf"\[rates\] values\[1\] {span}"):
        CampaignSpec.from_dict({"rates": {"values": [1000.0, value]}})
    with pytest.raises(ConfigError, match=rf"experiment: rate {span}"):
        Experiment(rate=value)
    with pytest.raises(ConfigError, match=rf"--rate {span}"):
        RATE.parse("--rate", value)


@pytest.mark.parametrize("k", range(6))
def test_an_initial_state_beyond_its_limits_is_refused_the_same_way_everywhere(tmp_path, k):
    state = [0.0] * 6
    state[k] = 1e308
    within = r"must be within \+-\(1e\+06, 1000, 1e\+06, 1000, 1e\+06, 10000\)"
    with pytest.raises(ConfigError, match=rf"\[simulation\] initial_state {within}"):
        Experiment.from_toml(_write(tmp_path, f"[simulation]\ninitial_state = {state!r}\n"))
    with pytest.raises(ConfigError, match=rf"\[initial_state\] mean {within}"):
        CampaignSpec.from_dict({"initial_state": {"mean": state}})
    with pytest.raises(ConfigError, match=rf"experiment: initial_state {within}"):
        Experiment(initial_state=tuple(state))
    # a mean inside whose spread reaches beyond: a drawn state an experiment file would refuse
    mean, spread = [0.0] * 6, [0.0] * 6
    mean[k], spread[k] = 0.75 * STATE_LIMITS[k], 0.5 * STATE_LIMITS[k]
    with pytest.raises(ConfigError, match=r"\[initial_state\] mean \+- spread must stay within"):
        CampaignSpec.from_dict({"initial_state": {"mean": mean, "spread": spread}})
    mean[k] = 0.5 * STATE_LIMITS[k]
    assert CampaignSpec.from_dict({"initial_state": {"mean": mean, "spread": spread}}).state_mean == tuple(mean)
    assert INITIAL_STATE.parse("s", mean) == tuple(mean)


@pytest.mark.parametrize("voltages", [[500.0, 1000.0], [-13.0, 0.0]])
def test_a_stuck_voltage_beyond_the_saturation_is_refused_the_same_way_everywhere(paper_design, voltages):
    """An experiment refuses a stuck wheel beyond +-u_max; a campaign refused nothing and clamped its runs."""
    u_max = paper_design.params.u_max
    assert max(map(abs, voltages)) > u_max
    stuck = {"wheel": 0, "kind": "stuck", "voltage": voltages[0] if abs(voltages[0]) > u_max else voltages[1]}
    with pytest.raises(ConfigError, match=r"voltage = .* V is beyond the saturation \+-12 V"):
        Experiment.from_dict({"simulation": {"duration": 2.0}, "faults": [stuck]})
    spec = CampaignSpec.from_dict(
        {"duration": 2.0, "faults": {"probability": 0.5, "kinds": ["stuck"], "stuck_voltage": voltages}}
    )
    with pytest.raises(ConfigError, match=r"\[faults\] stuck_voltage = .* V is beyond the saturation \+-12 V"):
        spec.check_runs(paper_design)
    inside = CampaignSpec.from_dict(
        {"duration": 2.0, "faults": {"probability": 0.5, "kinds": ["stuck"], "stuck_voltage": [-u_max, u_max]}}
    )
    inside.check_runs(paper_design)
    # a campaign that draws no stuck wheel does not use the voltages
    CampaignSpec.from_dict({"duration": 2.0, "faults": {"kinds": ["lost"], "stuck_voltage": voltages}}).check_runs(
        paper_design
    )


@pytest.mark.parametrize("key,bad", [("time", -1.0), ("time", 2e6), ("ramp", -0.5), ("ramp", 2e6), ("voltage", 2e4)])
def test_fault_onsets_ramps_and_voltages_have_one_range(key, bad):
    f = FAULT_TABLE.fields[key]
    span = re.escape(f"must be a finite number in [{f.minimum:g}, {f.maximum:g}] {f.unit}")
    with pytest.raises(ConfigError, match=rf"\[\[faults\]\] 0: fault {key}\b.*{span}"):
        Experiment.from_dict({"faults": [{"wheel": 0, "kind": "stuck", key: bad}]})
    with pytest.raises(ConfigError, match=rf"fault {key}\b.*{span}"):
        WheelFault(0, "stuck", **{key: bad})
    campaign_key = {"voltage": "stuck_voltage"}.get(key, key)
    with pytest.raises(ConfigError, match=rf"\[faults\] {campaign_key}\[1\] {span}"):
        CampaignSpec.from_dict({"faults": {"kinds": ["stuck"], campaign_key: [0.0, bad]}})


def test_the_campaign_fault_options_are_the_experiment_fault_fields():
    assert FAULT_OPTIONS.fields["stuck_voltage"].range == FAULT_TABLE.fields["voltage"].range
    assert FAULT_OPTIONS.fields["ramp"].range == FAULT_TABLE.fields["ramp"].range
    assert SECTIONS["faults"][0].fields["time"].range == FAULT_TABLE.fields["time"].range
    assert SECTIONS["rates"][0].fields["values"].range == SIMULATION.fields["rate"].range
    assert SPEC.fields["duration"] is SIMULATION.fields["duration"]
