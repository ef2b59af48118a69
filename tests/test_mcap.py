"""MCAP logs: read back with the mcap package's reader, every message checked against the run's CSV."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import omnilpv
from omnilpv.cli.main import main
from omnilpv.export import MCAP_TOPICS, write_mcap
from omnilpv.sim.simulate import CSV_COLUMNS

PER_SAMPLE = [t for t in MCAP_TOPICS if t != "/metrics"]
_JSON_TYPES = {
    "number": (float, int),
    "integer": (int,),
    "boolean": (bool,),
    "string": (str,),
    "array": (list,),
    "object": (dict,),
}


@pytest.fixture(scope="module")
def short_run(paper_design):
    # 1.2 s of Section 5: the start saturates and the errors are large
    return omnilpv.simulate(paper_design, duration=1.2)


@pytest.fixture(scope="module")
def log(short_run, tmp_path_factory):
    folder = tmp_path_factory.mktemp("mcap")
    short_run.to_csv(folder / "trajectory.csv")
    path = write_mcap(short_run, folder / "trajectory.mcap", u_max=12.0, metadata={"design_sha256": "abc"})
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        messages = [(channel.topic, schema, message) for schema, channel, message in reader.iter_messages()]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    table = np.loadtxt(folder / "trajectory.csv", delimiter=",", skiprows=1)
    return summary, messages, metadata, table


def _conforms(value, schema, where="") -> None:
    """The subset of JSON Schema the channels use: types, and objects with exactly the listed properties."""
    types = schema.get("type")
    if types is not None:
        allowed = tuple(t for name in ([types] if isinstance(types, str) else types) for t in _JSON_TYPES.get(name, ()))
        if "null" in ([types] if isinstance(types, str) else types) and value is None:
            return
        assert isinstance(value, allowed) and not (isinstance(value, bool) and bool not in allowed), (where, value)
    if "properties" in schema:
        assert set(value) == set(schema["properties"]), where
        for key, sub in schema["properties"].items():
            _conforms(value[key], sub, f"{where}.{key}")
    if "minimum" in schema:
        assert value >= schema["minimum"], where
    if "maximum" in schema:
        assert value <= schema["maximum"], where
    if "items" in schema:
        for i, item in enumerate(value):
            _conforms(item, schema["items"], f"{where}[{i}]")
    if "additionalProperties" in schema and isinstance(schema["additionalProperties"], dict):
        for key, item in value.items():
            _conforms(item, schema["additionalProperties"], f"{where}.{key}")


def test_channels_schemas_and_counts(log, short_run):
    summary, messages, metadata, _ = log
    n = short_run.t.size
    topics = {c.id: c.topic for c in summary.channels.values()}
    assert sorted(topics.values()) == sorted(MCAP_TOPICS)
    counts = {topics[cid]: count for cid, count in summary.statistics.channel_message_counts.items()}
    assert counts == {**{t: n for t in PER_SAMPLE}, "/metrics": 1}
    assert summary.statistics.message_count == len(messages) == len(PER_SAMPLE) * n + 1
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["title"] == schema.name == MCAP_TOPICS[channel.topic]["title"]
    names = {summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert {"foxglove.FrameTransform", "foxglove.PoseInFrame"} <= names
    assert metadata["omnilpv"]["design_sha256"] == "abc"
    assert metadata["omnilpv"]["samples"] == str(n) and metadata["omnilpv"]["engine"] == "compiled"


def test_every_message_conforms_to_its_schema_and_is_stamped_with_the_simulation_clock(log, short_run):
    _, messages, _, _ = log
    stamps = {t: [] for t in MCAP_TOPICS}
    for topic, schema, message in messages:
        body = json.loads(message.data)
        _conforms(body, json.loads(schema.data), topic)
        assert message.log_time == message.publish_time
        stamps[topic].append(message.log_time)
        if "timestamp" in body:
            assert body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nsec"] == message.log_time
    expected = [round(t * 1e9) for t in short_run.t]  # t_k = k / rate, in nanoseconds
    for topic in PER_SAMPLE:
        assert stamps[topic] == expected, topic
    assert stamps["/metrics"] == [expected[-1]]


def _column(table, name):
    return table[:, CSV_COLUMNS.index(name)]


def test_values_equal_the_csv(log, short_run):
    _, messages, _, table = log
    by_topic = {t: [] for t in MCAP_TOPICS}
    for topic, _, message in messages:
        by_topic[topic].append(json.loads(message.data))
    close = dict(rtol=1e-11, atol=1e-12)  # the CSV holds 12 significant digits
    tf = by_topic["/tf"]
    np.testing.assert_allclose([m["translation"]["x"] for m in tf], _column(table, "x"), **close)
    np.testing.assert_allclose([m["translation"]["y"] for m in tf], _column(table, "y"), **close)
    assert {(m["parent_frame_id"], m["child_frame_id"]) for m in tf} == {("world", "robot")}
    # the quaternion turns about z by the heading: 2 atan2(z, w) = theta (mod 2 pi), and has unit norm
    heading = np.array([2.0 * math.atan2(m["rotation"]["z"], m["rotation"]["w"]) for m in tf])
    np.testing.assert_allclose(np.angle(np.exp(1j * (heading - _column(table, "theta")))), 0.0, atol=1e-11)
    np.testing.assert_allclose([sum(v * v for v in m["rotation"].values()) for m in tf], 1.0, rtol=1e-15)
    for topic, prefix in (("/robot/state", ""), ("/reference/state", "r")):
        for field in ("x", "vx", "y", "vy", "theta", "omega"):
            np.testing.assert_allclose([m[field] for m in by_topic[topic]], _column(table, field + prefix), **close)
    for topic, cols in (("/reference/pose", ("xr", "yr", "thetar")), ("/desired/pose", ("xd", "yd", "thetad"))):
        poses = by_topic[topic]
        np.testing.assert_allclose([m["pose"]["position"]["x"] for m in poses], _column(table, cols[0]), **close)
        np.testing.assert_allclose([m["pose"]["position"]["y"] for m in poses], _column(table, cols[1]), **close)
        turns = [m["pose"]["orientation"] for m in poses]
        angle = np.array([2.0 * math.atan2(o["z"], o["w"]) for o in turns])
        np.testing.assert_allclose(np.angle(np.exp(1j * (angle - _column(table, cols[2])))), 0.0, atol=1e-11)
    errors = by_topic["/errors"]
    for field in ("x", "vx", "y", "vy", "theta", "omega"):
        np.testing.assert_allclose(
            [m["e_" + field] for m in errors],
            _column(table, field + "r") - _column(table, field),
            rtol=1e-9,
            atol=1e-11,
        )
    position_error = np.hypot(_column(table, "xd") - _column(table, "x"), _column(table, "yd") - _column(table, "y"))
    np.testing.assert_allclose([m["position_error"] for m in errors], position_error, rtol=1e-10, atol=1e-12)
    volts = by_topic["/voltages"]
    for j in range(4):
        np.testing.assert_allclose([m[f"u{j}"] for m in volts], _column(table, f"u{j}"), **close)
        np.testing.assert_allclose([m[f"ur{j}"] for m in volts], _column(table, f"ur{j}"), **close)
    flags = np.array([m["saturated"] for m in volts])
    np.testing.assert_array_equal(flags, short_run.saturated)
    assert flags.sum() > 10  # the start of Section 5 saturates: the flag was exercised
    wheels = np.array([m["saturated_wheels"] for m in volts])
    np.testing.assert_array_equal(wheels, np.abs(np.array([[m[f"u{j}"] for j in range(4)] for m in volts])) >= 12.0)
    np.testing.assert_array_equal(wheels.any(axis=1), flags)  # clipped wheels are what "saturated" means
    (metrics,) = by_topic["/metrics"]
    for key, value in short_run.metrics.items():
        if isinstance(value, float) and not math.isfinite(value):
            assert metrics[key] is None
        elif isinstance(value, (int, float)):
            assert metrics[key] == pytest.approx(value, rel=1e-15)


def test_bad_arguments(short_run, tmp_path):
    with pytest.raises(omnilpv.ConfigError, match="Result"):
        write_mcap({"t": [0.0]}, tmp_path / "a.mcap")
    with pytest.raises(omnilpv.ConfigError, match="u_max"):
        write_mcap(short_run, tmp_path / "a.mcap", u_max=-1.0)
    assert not (tmp_path / "a.mcap").exists()


@pytest.mark.slow  # 3 s end to end through the CLI; the writer itself is tested above
def test_cli_simulate_log_format(paper_design, tmp_path, capsys):
    design_file = tmp_path / "gains.json"
    paper_design.save(design_file)
    out = tmp_path / "out"
    assert (
        main(["simulate", "--design", str(design_file), "--out", str(out), "--duration", "0.5", "--log-format", "mcap"])
        == 0
    )
    assert (out / "trajectory.mcap").is_file() and not (out / "trajectory.csv").exists()
    with open(out / "trajectory.mcap", "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == len(PER_SAMPLE) * 501 + 1
    capsys.readouterr()
    assert (
        main(["simulate", "--design", str(design_file), "--out", str(tmp_path / "bad"), "--log-format", "parquet"]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--log-format" in err[0]
    assert not (tmp_path / "bad").exists()


def test_cli_validate_and_run_refuse_a_bad_log_format_before_any_work(tmp_path, capsys):
    config = str(Path(__file__).resolve().parents[1] / "examples" / "paper.toml")
    for command in (["validate"], ["run", "--config", config]):
        capsys.readouterr()
        assert main([*command, "--out", str(tmp_path / "out"), "--log-format", "csv,hdf5"]) == 2
        errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
        assert len(errors) == 1 and "--log-format" in errors[0]
        assert not (tmp_path / "out").exists()
