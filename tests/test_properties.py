"""Property tests: random configuration data and files give a clean error or a valid result, never a traceback."""

import json
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import omnilpv
from omnilpv import CertificateError, ConfigError, DesignFileError
from omnilpv.studies.experiment import Experiment
from omnilpv.robot.trajectory import CsvTrajectory

scalars = st.one_of(st.none(), st.booleans(), st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(string.ascii_letters, max_size=6))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=7),
                                                       st.dictionaries(st.text(string.ascii_lowercase, max_size=8),
                                                                       inner, max_size=4)), max_leaves=12)
known_keys = {
    "robot": ["M", "J", "r", "Cv", "u_max", "mass"],
    "design": ["sigma", "partition", "objective", "omega_max", "sgima"],
    "trajectory": ["kind", "radius", "period", "a", "b", "waypoints", "speed", "heading", "width", "height",
                   "corner_radius", "closed", "center", "path"],
    "simulation": ["duration", "rate", "initial_state", "substeps"],
    "checks": ["allow_fast_rotation", "allow_saturating_feedforward"],
}
kinds = st.sampled_from(["circle", "lemniscate", "rectangle", "waypoints", "csv", "spiral"])


@st.composite
def configs(draw):
    doc = {}
    for section, keys in known_keys.items():
        if draw(st.booleans()):
            table = {k: draw(values) for k in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))}
            if section == "trajectory" and draw(st.booleans()):
                table["kind"] = draw(kinds)
            doc[section] = table
    if draw(st.booleans()):
        doc[draw(st.sampled_from(["robot", "extra"]))] = draw(values)
    return doc


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs())
@example({"trajectory": {"kind": "lemniscate", "center": None}})  # found by CI: tuple(None) escaped as TypeError
@example({"trajectory": {"kind": "csv", "path": None}})
@example({"trajectory": {"kind": "csv", "path": "a\x00b.csv"}})  # TOML allows "\u0000"
def test_random_configs_give_a_clean_error_or_an_experiment(doc):
    try:
        exp = Experiment.from_dict(doc)
    except ConfigError:
        return
    assert isinstance(exp, Experiment)
    try:
        check = exp.check()
    except ConfigError:
        return
    assert check.u_max > 0


@pytest.fixture(scope="module")
def design_doc(tmp_path_factory):
    d = omnilpv.design(objective="feasibility")
    return json.loads(d.save(tmp_path_factory.mktemp("d") / "g.json").read_text())


paths = st.lists(st.one_of(st.text(string.ascii_lowercase, min_size=1, max_size=9), st.integers(0, 7)),
                 min_size=1, max_size=4)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(paths, values, st.integers(0, 4000), st.booleans())
def test_damaged_design_files_are_refused_cleanly(design_doc, tmp_path_factory, path, value, cut, truncate):
    doc = json.loads(json.dumps(design_doc))
    node = doc
    for key in path[:-1]:  # walk as far as the path goes, then overwrite or drop there
        nxt = node.get(key) if isinstance(node, dict) else (node[key] if isinstance(key, int) and isinstance(node, list) and key < len(node) else None)
        if not isinstance(nxt, (dict, list)):
            break
        node = nxt
    last = path[-1]
    if isinstance(node, dict):
        node[last if isinstance(last, str) else str(last)] = value
    elif isinstance(node, list) and isinstance(last, int) and last < len(node):
        node[last] = value
    text = json.dumps(doc, allow_nan=True)
    if truncate:
        text = text[: cut % max(len(text), 1)]
    f = tmp_path_factory.mktemp("bad") / "g.json"
    f.write_text(text)
    try:
        loaded = omnilpv.Design.load(f)
    except (DesignFileError, CertificateError, ConfigError):
        return
    assert loaded.certificate.passed


cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text("0123456789.-e", max_size=5),
                  st.just(""))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(["t", "x", "y", "theta", "z"]), min_size=1, max_size=4, unique=True),
       st.lists(st.lists(cells, min_size=1, max_size=4), max_size=12))
def test_random_csv_files_give_a_clean_error_or_a_path(tmp_path_factory, header, rows):
    f = tmp_path_factory.mktemp("csv") / "p.csv"
    f.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    try:
        traj = CsvTrajectory(f)
    except ConfigError:
        return
    p, dp, ddp = traj.evaluate(np.linspace(0, 1, 5))
    assert p.shape == (3, 5)


def _campaign_specs():
    from test_campaign import SPEC

    sections = {k: sorted(v) for k, v in SPEC.items() if isinstance(v, dict)}
    sections["trajectory"] = ["kind", "radius", "period", "center"]
    sections["design"] = ["sigma", "partition", "saturation", "file", "objective"]
    tops = sorted(set(SPEC) | set(sections) | {"success_threshold_m", "trajectories"})

    @st.composite
    def specs(draw):
        doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in SPEC.items()}
        for _ in range(draw(st.integers(1, 4))):  # damage one to four places of a valid spec
            top = draw(st.sampled_from(tops))
            if top in sections and draw(st.booleans()):
                table = doc[top] if isinstance(doc.get(top), dict) else {}
                table[draw(st.sampled_from(sections[top]))] = draw(values)
                doc[top] = table
            else:
                doc[top] = draw(values)
        return doc

    return specs()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_campaign_specs())
def test_random_campaign_specs_give_a_clean_error_or_a_spec(doc):
    from omnilpv.studies.campaign import CampaignSpec

    try:
        spec = CampaignSpec.from_dict(doc)
    except ConfigError:
        return
    assert spec.runs >= 1
