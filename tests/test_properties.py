"""Property tests: inputs built valid and then damaged field by field give a clean error or a valid result.

Most examples are near-valid, so the properties reach what they are about: a valid
configuration of every trajectory kind is accepted, a valid CSV path interpolates its
samples, a design file whose numbers were changed (checksum rebuilt or not) is refused
or, if accepted, really is certified. ``hypothesis.event`` records what each example
reached (``pytest --hypothesis-show-statistics``); ``HYPOTHESIS_PROFILE=long`` runs 20
times as many examples (see ``hypothesis_profiles.py``).
"""

import copy
import json
import math
import string

import numpy as np
import pytest
from hypothesis import assume, event, example, given, settings, target
from hypothesis import strategies as st
from hypothesis_profiles import examples
from test_design_file_attacks import rebuild_checksum

import omnilpv
from omnilpv import CertificateError, ConfigError, DesignFileError
from omnilpv.robot.errormodel import error_matrices, scheduling_parameters
from omnilpv.robot.trajectory import CsvTrajectory
from omnilpv.schema import STATE_LIMITS
from omnilpv.studies.experiment import FIELDS, Experiment

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(string.ascii_letters, max_size=6),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=7), st.dictionaries(st.text(string.ascii_lowercase, max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)
#: Numbers that break a field that was a valid number: signs, zero, non-finite, huge, tiny.
bad_numbers = st.sampled_from([0.0, -1.0, -1e-9, float("nan"), float("inf"), -float("inf"), 1e300, 1e-300])


# --- experiment configurations: every trajectory kind, valid, then damaged --------------------------------


def _headings():
    return st.one_of(
        st.just("tangent"),
        st.floats(-3.0, 3.0),
        st.builds(
            lambda a, p: {"kind": "sine", "amplitude": a, "period": p}, st.floats(0.0, 0.5), st.floats(8.0, 30.0)
        ),
    )


@st.composite
def trajectory_tables(draw, csv_file):
    kind = draw(st.sampled_from(["circle", "lemniscate", "rectangle", "waypoints", "csv"]))
    if kind == "circle":
        table = {
            "radius": draw(st.floats(0.5, 3.0)),
            "period": draw(st.floats(15.0, 60.0)),
            "clockwise": draw(st.booleans()),
        }
        if draw(st.booleans()):
            table["heading"] = draw(_headings())
    elif kind == "lemniscate":
        table = {
            "a": draw(st.floats(0.5, 2.5)),
            "b": draw(st.floats(0.5, 2.5)),
            "period": draw(st.floats(30.0, 80.0)),
            "center": [draw(st.floats(-2, 2)), draw(st.floats(-2, 2))],
            "heading": draw(_headings()),
        }
    elif kind == "rectangle":
        width, height = draw(st.floats(2.0, 4.0)), draw(st.floats(1.5, 3.0))
        table = {
            "width": width,
            "height": height,
            "corner_radius": draw(st.floats(0.3, 0.7)),
            "speed": draw(st.floats(0.1, 0.4)),
            "heading": draw(st.one_of(st.floats(-3.0, 3.0), st.just(0.0))),
        }
    elif kind == "waypoints":
        n = draw(st.integers(3, 6))
        angles = np.sort(draw(st.lists(st.floats(0.0, 2 * math.pi), min_size=n, max_size=n, unique=True)))
        assume(np.min(np.diff(angles)) > 0.3)
        table = {
            "waypoints": [[1.5 * math.cos(a), 1.5 * math.sin(a)] for a in angles],
            "speed": draw(st.floats(0.2, 0.4)),
            "closed": draw(st.booleans()),
            "boundary": draw(st.sampled_from(["clamped", "natural"])),
            "heading": draw(st.floats(-1.0, 1.0)),
        }
    else:
        table = {"path": str(csv_file), "smoothing": draw(st.sampled_from([0.0, 1e-3, 1.0]))}
    return {"kind": kind, **table}


@st.composite
def damaged_configs(draw, csv_file):
    traj = draw(trajectory_tables(csv_file))
    doc = {
        "robot": "paper",
        "design": {"sigma": 0.1, "partition": "quadrants"},
        "trajectory": traj,
        "simulation": {"duration": 20.0, "rate": 1000.0, "initial_state": [0.0] * 6},
        "checks": {"allow_saturating_feedforward": False, "allow_fast_rotation": False},
    }
    damage = draw(st.integers(0, 2))
    for _ in range(damage):
        section = draw(st.sampled_from(["design", "trajectory", "simulation", "checks"]))
        key = draw(st.sampled_from(sorted(doc[section]) + ["unknown_key"]))
        if key == "kind":
            continue
        doc[section][key] = draw(st.one_of(bad_numbers, values))
    return doc, traj["kind"], damage


@pytest.fixture(scope="module")
def valid_csv(tmp_path_factory):
    t = np.linspace(0.0, 30.0, 61)
    path = tmp_path_factory.mktemp("csv") / "path.csv"
    path.write_text("t,x,y\n" + "\n".join(f"{a},{1.5 * math.cos(a / 5)},{math.sin(a / 5)}" for a in t) + "\n")
    return path


@settings(max_examples=examples(120))
@given(data=st.data())
def test_valid_configs_of_every_kind_are_accepted_and_damaged_ones_give_a_clean_error(valid_csv, data):
    doc, kind, damage = data.draw(damaged_configs(valid_csv))
    snapshot = copy.deepcopy(doc)
    try:
        exp = Experiment.from_dict(doc)
    except ConfigError as exc:
        assert damage > 0, f"a valid {kind} configuration was refused: {exc}"
        assert "\n" not in str(exc)
        event(f"{kind}: refused")
        return
    assert doc == snapshot  # the document was not changed in place
    try:
        exp.check()
    except ConfigError as exc:
        assert "trajectory refused" in str(exc) and "\n" not in str(exc)
        event(f"{kind}: accepted, trajectory refused by its checks")
        return
    event(f"{kind}: accepted{' (after damage)' if damage else ''}")


scalars_keys = {
    "robot": ["M", "J", "r", "Cv", "u_max", "mass"],
    "design": ["sigma", "partition", "objective", "omega_max", "sgima"],
    "trajectory": [
        "kind",
        "radius",
        "period",
        "a",
        "b",
        "waypoints",
        "speed",
        "heading",
        "width",
        "height",
        "corner_radius",
        "closed",
        "center",
        "path",
    ],
    "simulation": ["duration", "rate", "initial_state", "substeps"],
    "checks": ["allow_fast_rotation", "allow_saturating_feedforward"],
}


@st.composite
def random_configs(draw):
    doc = {}
    for section, keys in scalars_keys.items():
        if draw(st.booleans()):
            table = {k: draw(values) for k in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))}
            if section == "trajectory" and draw(st.booleans()):
                table["kind"] = draw(
                    st.sampled_from(["circle", "lemniscate", "rectangle", "waypoints", "csv", "spiral"])
                )
            doc[section] = table
    if draw(st.booleans()):
        doc[draw(st.sampled_from(["robot", "extra"]))] = draw(values)
    return doc


@settings(max_examples=examples(60))
@given(random_configs())
@example({"trajectory": {"kind": "lemniscate", "center": None}})  # found by CI: tuple(None) escaped as TypeError
@example({"trajectory": {"kind": "csv", "path": None}})
@example({"trajectory": {"kind": "csv", "path": "a\x00b.csv"}})  # TOML allows "\u0000"
@example({"simulation": {"duration": None}})  # found by CI (seeds 0, 56): None reached check_trajectory's arithmetic
def test_random_configs_give_a_clean_error_or_an_experiment(doc):
    try:
        exp = Experiment.from_dict(doc)
    except ConfigError:
        return
    # what a table accepted is a value of its declaration: nothing absent or None reaches the arithmetic
    assert all(getattr(exp, key) is not None for key, f in FIELDS.items() if not f.nullable)
    try:
        check = exp.check()
    except ConfigError:
        return
    assert check.u_max > 0


# --- design files: valid, then numbers changed field by field ---------------------------------------------


@st.composite
def damaged_design_docs(draw, valid):
    """A valid design document with one to three numbers changed and, usually, the checksum rebuilt."""
    doc = copy.deepcopy(valid)
    changed = []
    for _ in range(draw(st.integers(1, 3))):
        field = draw(st.sampled_from(["X", "theta_box", "K", "sigma", "params"]))
        if field == "X":
            i, j = draw(st.integers(0, 5)), draw(st.integers(0, 5))
            holder, key = doc["X"][i], j
        elif field == "theta_box":
            holder, key = doc["theta_box"][draw(st.integers(0, 2))], draw(st.integers(0, 1))
        elif field == "K":
            region = doc["regions"][draw(st.integers(0, len(doc["regions"]) - 1))]["K"]
            holder, key = region[draw(st.integers(0, 7))][draw(st.integers(0, 3))], draw(st.integers(0, 5))
        elif field == "sigma":
            holder, key = doc, "sigma"
        else:
            holder, key = doc["params"], draw(st.sampled_from(sorted(doc["params"])))
        old = holder[key]
        how = draw(st.sampled_from(["scale", "shift", "bad"]))
        if how == "scale":
            new = old * draw(st.sampled_from([-1.0, 0.0, 0.5, 0.999, 1.001, 2.0, 10.0]))
        elif how == "shift":
            new = old + draw(st.sampled_from([-1.0, -1e-3, 1e-6, 1e-3, 1.0, 100.0]))
        else:
            new = draw(bad_numbers)
        assume(not (new == old))  # a real change: an intact file is tested elsewhere, and costs a certificate
        holder[key] = new
        changed.append(f"{field} {how}")
    assume(json.dumps(doc, allow_nan=True) != json.dumps(valid))  # two changes that undid each other
    rebuilt = draw(st.booleans()) or draw(st.booleans())  # three times in four
    if rebuilt:
        rebuild_checksum(doc)
    return doc, changed, rebuilt


def independently_certified(design, rng):
    """Frozen closed loops of the true error model at random headings and speeds: poles left of -sigma."""
    co = design.coefficients
    w = design.box.upper[1] - abs(co.A11 - co.A22) / 2
    for _ in range(60):
        q = np.array([0, 0, 0, 0, rng.uniform(-10, 10), rng.uniform(-w, w)])
        A, B = error_matrices(scheduling_parameters(q, co), co)
        if np.max(np.linalg.eigvals(A + B @ design.schedule.gain(q, co)).real) >= -design.sigma:
            return False
    return True


@pytest.fixture(scope="module")
def design_doc(paper_design):
    return json.loads(json.dumps(paper_design.to_dict()))


@settings(max_examples=examples(25))
@given(data=st.data())
def test_design_files_with_changed_numbers_are_refused_or_truly_certified(design_doc, tmp_path_factory, data):
    doc, changed, rebuilt = data.draw(damaged_design_docs(design_doc))
    path = tmp_path_factory.mktemp("edited") / "g.json"
    path.write_text(json.dumps(doc, allow_nan=True))
    try:
        loaded = omnilpv.Design.load(path)
    except (DesignFileError, CertificateError, ConfigError) as exc:
        assert "\n" not in str(exc)
        if not rebuilt:
            assert "checksum" in str(exc) or isinstance(exc, (DesignFileError, ConfigError))
        event("refused: " + ("checksum" if "checksum" in str(exc) else type(exc).__name__))
        target(float(rebuilt), label="checksum rebuilt")
        return
    assert rebuilt, "a file whose numbers changed loaded with its old checksum"
    assert loaded.certificate.passed
    assert independently_certified(loaded, np.random.default_rng(len(changed)))
    event("accepted: " + ", ".join(sorted(set(changed))))


def test_truncated_or_retyped_design_files_are_refused_cleanly(design_doc, tmp_path):
    text = json.dumps(design_doc)
    for cut in (0, 1, len(text) // 3, len(text) - 1):
        (tmp_path / "g.json").write_text(text[:cut])
        with pytest.raises(DesignFileError):
            omnilpv.Design.load(tmp_path / "g.json")
    for key, value in (("X", "eye"), ("regions", {}), ("theta_box", [[0, 1]]), ("params", []), ("sigma", None)):
        doc = copy.deepcopy(design_doc)
        doc[key] = value
        rebuild_checksum(doc)
        (tmp_path / "g.json").write_text(json.dumps(doc))
        with pytest.raises((DesignFileError, CertificateError, ConfigError)):
            omnilpv.Design.load(tmp_path / "g.json")


# --- CSV paths: valid files, then damaged ---------------------------------------------------------------


@st.composite
def csv_files(draw):
    n = draw(st.integers(5, 25))
    t = np.cumsum(draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n)))
    columns = {
        "t": t,
        "x": np.array(draw(st.lists(st.floats(-5, 5), min_size=n, max_size=n))),
        "y": np.array(draw(st.lists(st.floats(-5, 5), min_size=n, max_size=n))),
    }
    if draw(st.booleans()):
        columns["theta"] = np.array(draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n)))
    header = draw(st.permutations(list(columns)))
    rows = [[repr(float(columns[h][i])) for h in header] for i in range(n)]
    damage = draw(st.sampled_from(["none", "none", "cell", "order", "header", "short"]))
    if damage == "cell":
        rows[draw(st.integers(0, n - 1))][draw(st.integers(0, len(header) - 1))] = draw(
            st.sampled_from(["", "nan", "inf", "abc", "1e999", "--1"])
        )
    elif damage == "order":
        i = draw(st.integers(1, n - 1))
        rows[i][header.index("t")] = rows[i - 1][header.index("t")]  # time no longer strictly increasing
    elif damage == "header":
        header = [h if h != "x" else "X" for h in header]
    elif damage == "short":
        rows = rows[: draw(st.integers(0, 4))]
    text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    return text, columns, damage


@settings(max_examples=examples(80))
@given(csv_files())
def test_valid_csv_files_interpolate_their_samples_and_damaged_ones_give_a_clean_error(tmp_path_factory, drawn):
    text, columns, damage = drawn
    f = tmp_path_factory.mktemp("csv") / "p.csv"
    f.write_text(text)
    try:
        traj = CsvTrajectory(f, smoothing=0.0)
    except ConfigError as exc:
        assert damage != "none", f"a valid CSV file was refused: {exc}"
        assert "\n" not in str(exc)
        event(f"refused ({damage})")
        return
    assert damage == "none", f"a damaged CSV file ({damage}) was accepted"
    event(f"accepted ({damage})")
    t = columns["t"]
    p, dp, ddp = traj.evaluate(t)
    assert p.shape == (3, t.size) and np.all(np.isfinite(dp)) and np.all(np.isfinite(ddp))
    if damage == "none":  # lam = 0: the interpolating cubic spline goes through every sample
        scale = 1 + np.max(np.abs(np.vstack([columns["x"], columns["y"]])))
        np.testing.assert_allclose(p[0], columns["x"], atol=1e-8 * scale)
        np.testing.assert_allclose(p[1], columns["y"], atol=1e-8 * scale)
        if "theta" in columns:
            np.testing.assert_allclose(p[2], np.unwrap(columns["theta"]), atol=1e-8 * scale)
        before, _, _ = traj.evaluate(np.array([t[0] - 1.0]))
        np.testing.assert_allclose(before[:2, 0], [columns["x"][0], columns["y"][0]], atol=1e-8 * scale)


# --- campaign specs ------------------------------------------------------------------------------------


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


@settings(max_examples=examples(120))
@given(_campaign_specs())
@example({"initial_state": {"mean": [1e308, 0.0, 0.0, 0.0, 0.0, 0.0]}})  # accepted, and every run "done"
@example({"duration": None})
def test_random_campaign_specs_give_a_clean_error_or_a_spec(doc):
    from omnilpv.studies.campaign import CampaignSpec

    try:
        spec = CampaignSpec.from_dict(doc)
    except ConfigError as exc:
        assert "\n" not in str(exc)
        event("refused")
        return
    event("accepted")
    assert spec.runs >= 1 and spec.duration > 0 and all(r > 0 for r in spec.rates)
    # every state a run can draw is one an experiment file takes
    assert all(abs(m) + s <= hi for m, s, hi in zip(spec.state_mean, spec.state_spread, STATE_LIMITS, strict=True))
