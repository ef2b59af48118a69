"""A design file is untrusted input: every claim in it is re-derived on load, and absurd numbers are refused.

Each test plants an edit as a user would: it edits the JSON, rebuilds the checksum the way the file
format defines it (SHA-256 of the sorted JSON of the robot, sigma, X, the theta box, the regions and the
sections without their certificates; rebuilt here, not with the package's helper), and loads. Every edit
either ends in a refusal that names the file and the section (exit 2 with one line through the CLI), or,
where the edit leaves a true design, in a loaded design whose claims are the recomputed ones. Why each
edit is false is stated from the mathematics of the design, not from the code's last output.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math

import numpy as np
import pytest

import omnilpv
from omnilpv import CertificateError, DesignFileError
from omnilpv.cli import main
from omnilpv.control.robust_design import ENTRY_FACTOR, feedforward_samples, invariant_promise, promise_statement
from omnilpv.control.virtual_actuator import add_virtual_actuators

SECTIONS = ("saturation", "uncertainty", "virtual_actuators", "lyapunov")
WIDTHS = {"M": 0.1, "Cw": 0.1}


def rebuild_checksum(doc: dict) -> dict:
    """The file format's checksum over the edited numbers (so that only the re-derivation can refuse)."""
    numbers = {k: doc[k] for k in ("params", "sigma", "X", "theta_box", "regions") if k in doc}
    for name in SECTIONS:
        if doc.get(name) is not None:
            numbers[name] = {k: v for k, v in doc[name].items() if k != "certificate"}
    doc["sha256"] = hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest()
    return doc


def plant(design, edit, tmp_path, name="planted.json"):
    doc = copy.deepcopy(design.to_dict())
    edit(doc)
    path = tmp_path / name
    path.write_text(json.dumps(rebuild_checksum(doc)))
    return path


def refused(path, error, *needles):
    """Design.load refuses ``path`` with ``error``, naming the file and every needle (the section, the field)."""
    with pytest.raises(error) as info:
        omnilpv.Design.load(path)
    message = str(info.value)
    assert message.count(repr(str(path))) == 1, message
    for needle in needles:
        assert needle in message, message
    return message


@pytest.fixture(scope="module")
def robust(paper_params):
    return omnilpv.design(paper_params, uncertainty=WIDTHS)


@pytest.fixture(scope="module")
def bank(paper_design):
    return add_virtual_actuators(paper_design, faults="lost@0")


def _regenerated(*, gamma_factor=1.0, headroom_factor=1.0):
    """A clever edit: the whole promise rewritten, self-consistent (E, F, T and the words follow), from a
    smaller attraction level or a larger headroom than the design's numbers give."""

    def edit(doc):
        info = doc["uncertainty"]
        pr = info["promise"]
        X = np.array(doc["X"])
        gains = np.array([r["K"] for r in doc["regions"]])
        promise = invariant_promise(
            X,
            gains,
            pr["alpha"],
            gamma_factor * pr["attraction_level"],
            headroom=headroom_factor * np.array(pr["headroom_V"]),
            heading_spread=info["heading_spread_rad"],
            omega_spread=info["omega_spread_rad_s"],
        )
        info["promise"] = {**promise, "statement": promise_statement(info["widths"], promise)}

    return edit


def _scale(table: dict, factor: float) -> dict:
    return {k: [factor * x for x in v] if isinstance(v, list) else factor * v for k, v in table.items()}


# -- the robust design's promise -----------------------------------------------------------------------


def test_a_file_with_the_rebuilt_checksum_loads(paper_design, tmp_path):
    """The control case: the checksum rebuilt here is the file's own, so the refusals below come from the edits
    (the robust file's control is the older-file test, which loads)."""
    loaded = omnilpv.Design.load(plant(paper_design, lambda doc: None, tmp_path))
    np.testing.assert_array_equal(loaded.gains, paper_design.gains)
    assert loaded.spec_sha256 == paper_design.spec_sha256


def _input_edit(edit):
    """An edit of an input (trajectory, widths, samples): the spec written beside it for readers repeats those
    inputs, so a user who edits them drops it too (the loaded design recomputes it)."""

    def both(doc):
        edit(doc)
        del doc["spec"], doc["spec_sha256"]

    return both


def _set_promise(key, value_of):
    def edit(doc):
        pr = doc["uncertainty"]["promise"]
        pr[key] = value_of(pr[key])

    return edit


@pytest.mark.parametrize(
    "edit,field",
    [
        # E = {e^T X^-1 e <= 1} has extents sqrt(X_ii): doubling them claims a set 4 times larger in X
        (_set_promise("E", lambda E: _scale(E, 2.0)), "uncertainty.promise.E."),
        # F = {V <= 1.25^2 gamma} follows from gamma and X: halving its extents claims a tighter bound
        (_set_promise("F", lambda F: _scale(F, 0.5)), "uncertainty.promise.F."),
        # T = ln((1 - gamma) / (level_F - gamma)) / alpha: a shorter T is a faster entry than V' proves
        (_set_promise("time_T_s", lambda T: 0.5 * T), "uncertainty.promise.time_T_s"),
        # the stored numbers disagree among themselves: F's level is 1.25^2 times the attraction level
        (_set_promise("attraction_level", lambda g: 0.9 * g), "uncertainty.promise.level_F"),
        # a whole promise from a smaller attraction level than the LMI's best nu gives (1 / (alpha nu))
        (_regenerated(gamma_factor=0.9), "uncertainty.promise.attraction_level"),
        # ... or from more headroom than the feedforward leaves on the trajectory (u_max - max |u^r_j|)
        (_regenerated(headroom_factor=1.1), "uncertainty.promise.headroom_V"),
        # the words: T written as a tenth of the proven one
        (
            _set_promise("statement", lambda s: s.replace("within T = ", "within T = 0.0")),
            "uncertainty.promise.statement",
        ),
        # the box the promise holds for: names and bounds follow from the widths
        (
            lambda doc: doc["uncertainty"]["coefficient_box"].__setitem__(
                "upper", [1.5 * v for v in doc["uncertainty"]["coefficient_box"]["upper"]]
            ),
            "uncertainty.coefficient_box.upper",
        ),
        # a faster circle (period 10 s instead of 20 s) needs more feedforward voltage: less headroom
        (_input_edit(lambda doc: doc["uncertainty"]["trajectory"].__setitem__("period", 10.0)), "uncertainty"),
        # alpha = 3 instead of 2: V' <= -alpha (V - gamma) with another gamma and T (if at all)
        (_set_promise("alpha", lambda a: 3.0), "uncertainty"),
        # three times the widths: the mismatch bound Q no longer bounds the mismatch of that box
        (_input_edit(lambda doc: doc["uncertainty"].__setitem__("widths", {"M": 0.3, "Cw": 0.3})), "uncertainty"),
        # Q four times larger still bounds the mismatch, but then gamma is larger and the stored F, T are not its
        (lambda doc: doc["uncertainty"].__setitem__("Q", (4 * np.array(doc["uncertainty"]["Q"])).tolist()), "promise"),
    ],
    ids=[
        "E",
        "F",
        "T",
        "gamma",
        "regenerated_gamma",
        "regenerated_headroom",
        "statement",
        "coefficient_box",
        "trajectory",
        "alpha",
        "widths",
        "Q",
    ],
)
def test_edited_robust_claims_are_refused_naming_file_and_section(robust, tmp_path, edit, field):
    refused(plant(robust, edit, tmp_path), CertificateError, "uncertainty section", field)


def test_an_unknown_claim_in_a_section_is_refused(robust, tmp_path):
    """A field nothing re-derives cannot be stored as a claim."""
    edit = _set_promise("statement", lambda s: s)

    def add(doc):
        edit(doc)
        doc["uncertainty"]["certified_by"] = "an independent laboratory"

    refused(plant(robust, add, tmp_path), DesignFileError, "uncertainty section", "'certified_by'")

    def add_to_promise(doc):
        doc["uncertainty"]["promise"]["guaranteed_for_years"] = 10

    refused(plant(robust, add_to_promise, tmp_path), DesignFileError, "uncertainty section", "guaranteed_for_years")


def test_stored_samples_of_another_trajectory_are_refused(robust, tmp_path):
    """An older file stored the trajectory's samples: with the trajectory edited, they are not its samples."""

    def legacy_then_edited(doc):
        info = doc["uncertainty"]
        info["feedforward_samples"] = feedforward_samples(omnilpv.Circle(), duration=info["duration_s"])
        info["trajectory"]["radius"] = 1.0  # the promise would be claimed for a circle it was not checked on

    path = plant(robust, _input_edit(legacy_then_edited), tmp_path)
    refused(path, CertificateError, "uncertainty section", "uncertainty.feedforward_samples")


@pytest.mark.slow
def test_a_longer_duration_is_rederived_not_taken(robust, tmp_path):
    """The paper's circle turns its heading with the path (heading rate 2 pi / 20 s), so in the robot's frame
    the feedforward is the same at every instant: over 40 s the promise is the one over 20 s, recomputed on
    40 s of samples, and the loaded design states 40 s."""

    path = plant(robust, _input_edit(lambda doc: doc["uncertainty"].__setitem__("duration_s", 40.0)), tmp_path)
    loaded = omnilpv.Design.load(path)
    assert loaded.extra["uncertainty"]["duration_s"] == 40.0 and loaded.spec["uncertainty"]["duration_s"] == 40.0
    fresh, stored = loaded.extra["uncertainty"]["promise"], robust.extra["uncertainty"]["promise"]
    assert fresh["time_T_s"] == pytest.approx(stored["time_T_s"], rel=1e-9)


def test_an_older_file_loads_with_its_claims_recomputed(robust, tmp_path):
    """A file written before the promise was stored as recomputed: the solver's attraction level (here 3e-8
    relative above the recomputed one, inside the tolerance of the solver's precision), the samples and the
    solver's counts. It loads; the design then states the recomputed level, and F, T from it, not the file's."""
    off = 1.0 + 3e-8

    def older(doc):
        info = doc["uncertainty"]
        info["feedforward_samples"] = feedforward_samples(omnilpv.Circle(), duration=info["duration_s"])
        info["n_vertex_lmis"], info["solve_time_s"] = 1536, 1.5
        pr = info["promise"]
        pr["attraction_level"] *= off
        pr["level_F"] *= off

    loaded = omnilpv.Design.load(plant(robust, older, tmp_path))
    info = loaded.extra["uncertainty"]
    gamma = info["certificate"]["attraction_level"]
    assert info["promise"]["attraction_level"] == gamma
    assert info["promise"]["level_F"] == pytest.approx(ENTRY_FACTOR**2 * gamma, rel=1e-15)
    alpha = info["promise"]["alpha"]
    T = math.log((1 - gamma) / (ENTRY_FACTOR**2 * gamma - gamma)) / alpha
    assert info["promise"]["time_T_s"] == pytest.approx(T, rel=1e-12)
    assert not {"feedforward_samples", "n_vertex_lmis", "solve_time_s"} & set(info)


def test_the_spec_and_rate_written_for_readers_are_checked(robust, paper_design, tmp_path):
    """What to_dict writes for readers of the JSON (spec, its hash, the minimum rate) must be the design's."""
    edits = {
        "spec": (robust, lambda doc: doc["spec"]["uncertainty"]["widths"].__setitem__("M", 0.5), CertificateError),
        "spec_sha256": (robust, lambda doc: doc.__setitem__("spec_sha256", "0" * 64), CertificateError),
        "objective": (robust, lambda doc: doc.__setitem__("objective", "guaranteed_cost"), DesignFileError),
        # the rate below which the sampled loop is not proven: half of it is a rate the design never passed
        "min_rate_hz": (
            paper_design,
            lambda doc: doc.__setitem__("min_rate_hz", 0.5 * doc["min_rate_hz"]),
            CertificateError,
        ),
        # a region's polygon follows from the partition (tangents of its sector), so it cannot be stated
        "regions[0].vertices": (
            paper_design,
            lambda doc: doc["regions"][0].__setitem__("vertices", [[0.0, 0.0]]),
            CertificateError,
        ),
    }
    for field, (design, edit, error) in edits.items():
        refused(plant(design, edit, tmp_path, f"{field}.json"), error, field)


# -- saturation-aware, virtual actuators --------------------------------------------------------------


@pytest.mark.parametrize(
    "edit,field",
    [
        # box_scale is the largest rho with rho * error_box inside E: 1.5 times more claims corners outside E
        (lambda s: s.__setitem__("box_scale", 1.5 * s["box_scale"]), "saturation.box_scale"),
        # E's extent along x is sqrt(X_11)
        (
            lambda s: s["certified_set"].__setitem__("x_m", 2.0 * s["certified_set"]["x_m"]),
            "saturation.certified_set.x_m",
        ),
    ],
    ids=["box_scale", "certified_set"],
)
def test_edited_saturation_claims_are_refused(avoid_design, tmp_path, edit, field):
    path = plant(avoid_design, lambda doc: edit(doc["saturation"]), tmp_path)
    refused(path, CertificateError, "saturation section", field)


def test_a_mode_no_design_has_is_refused(avoid_design, tmp_path):
    path = plant(avoid_design, lambda doc: doc["saturation"].__setitem__("mode", "ignore-limits"), tmp_path)
    refused(path, DesignFileError, "saturation")


def test_edited_virtual_actuator_banks_are_refused(bank, tmp_path):
    def zero_M(doc):  # M = 0: A + B_f M keeps the open loop's eigenvalue 0 of the e1' = e2 chain
        M = np.array(doc["virtual_actuators"]["actuators"][0]["M"])
        doc["virtual_actuators"]["actuators"][0]["M"] = (0 * M).tolist()

    def drop(doc):  # the faults still name wheel 0 lost, but no actuator hides it
        doc["virtual_actuators"]["actuators"] = []

    def reword(doc):  # another meaning of M (the sign that gives A - B_f M)
        doc["virtual_actuators"]["convention"] = doc["virtual_actuators"]["convention"].replace("- M", "+ M")

    def widen(doc):  # a lost wheel's actuator claimed for any effectiveness
        doc["virtual_actuators"]["actuators"][0]["gamma"] = [0.0, 1.0]

    for name, edit in {"M": zero_M, "drop": drop, "convention": reword, "gamma": widen}.items():
        refused(plant(bank, edit, tmp_path, f"{name}.json"), CertificateError, "virtual_actuators section")


# -- absurd numbers, shapes and nesting: bad input before any numerical work -------------------------------


def _gain_times(factor):
    def edit(doc):
        doc["regions"][1]["K"] = (factor * np.array(doc["regions"][1]["K"])).tolist()

    return edit


@pytest.mark.parametrize(
    "edit,needles",
    [
        (_gain_times(1e300), ("regions[1].K", "out of range", "1e+12")),
        # below the generic bound but above u_max / 1e-9: a nanometre of error would take the whole 12 V
        (_gain_times(1e9), ("regions[1].K", "1.2e+10", "u_max / 1e-09")),
        (lambda doc: doc.__setitem__("sigma", 10**400), ("sigma", "digits", "out of range")),
        (lambda doc: doc["X"][2].__setitem__(2, None), ("X must hold finite numbers",)),
        (lambda doc: doc["X"][0].__setitem__(0, "1.0"), ("X must hold finite numbers",)),
        (lambda doc: doc.__setitem__("X", (1e-14 * np.array(doc["X"])).tolist()), ("X has its smallest eigenvalue",)),
        (lambda doc: doc.__setitem__("X", np.eye(5).tolist()), ("X must have shape (6, 6)",)),
        (lambda doc: doc["regions"][0]["K"].pop(), ("regions[0].K must have shape (8, 4, 6)",)),
        (lambda doc: doc["regions"][0]["K"][0].pop(), ("regions[0].K must be a regular array",)),
        (lambda doc: doc["regions"].pop(), ("regions must be a list of 4",)),
        (lambda doc: doc["partition"].__setitem__("n_regions", 10**9), ("partition.n_regions", "[3, 360]")),
        (lambda doc: doc.__setitem__("X", [[[[[[[[[[[[[[[[[[1.0]]]]]]]]]]]]]]]]]]), ("nested deeper than 16",)),
        (lambda doc: doc.__setitem__("objective", "certified"), ("objective must be one of",)),
    ],
    ids=[
        "gain_1e300",
        "gain_above_bound",
        "huge_integer",
        "null",
        "string",
        "tiny_X",
        "X_5x5",
        "K_short",
        "K_ragged",
        "regions_missing",
        "a_billion_regions",
        "deep",
        "objective",
    ],
)
def test_absurd_numbers_and_shapes_are_bad_input_naming_the_field(paper_design, tmp_path, edit, needles):
    refused(plant(paper_design, edit, tmp_path), DesignFileError, *needles)


def test_numbers_json_cannot_hold_are_refused(paper_design, tmp_path):
    """1e400 parses as infinity; NaN and Infinity are not JSON; ten thousand brackets exceed any parser's nesting."""
    text = json.dumps(rebuild_checksum(copy.deepcopy(paper_design.to_dict())))
    marker = repr(paper_design.sigma)
    cases = {
        "inf.json": (text.replace(f'"sigma": {marker}', '"sigma": 1e400'), "out of range"),
        "nan.json": (text.replace(f'"sigma": {marker}', '"sigma": NaN'), "not valid JSON"),
        "deep.json": (text.replace(f'"sigma": {marker}', '"sigma": ' + "[" * 10000 + "]" * 10000), "nested"),
    }
    for name, (content, needle) in cases.items():
        path = tmp_path / name
        path.write_text(content)
        refused(path, DesignFileError, needle)


# -- through the CLI: exit 2, one line naming the file ---------------------------------------------------


def _cli(capsys, argv):
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err.splitlines()


def test_the_cli_refuses_planted_design_files_with_one_line(paper_design, robust, tmp_path, capsys):
    planted = {
        "huge_gains.json": plant(paper_design, _gain_times(1e300), tmp_path, "huge_gains.json"),
        "statement.json": plant(
            robust,
            _set_promise("statement", lambda s: s.replace("within T", "at once, not within T")),
            tmp_path,
            "statement.json",
        ),
        "deep.json": plant(
            paper_design, lambda doc: doc.__setitem__("X", [[[[[[[[[[[[[[[[[1.0]]]]]]]]]]]]]]]]]), tmp_path, "deep.json"
        ),
    }
    for k, (name, path) in enumerate(planted.items()):
        for argv in (
            ["simulate", "--design", path, "--out", tmp_path / f"run{k}"],
            ["export-c", "--design", path, "--out", tmp_path / f"c{k}"],
        ):
            rc, err = _cli(capsys, argv)
            errors = [line for line in err if line.startswith("omnilpv: error: ")]
            assert rc == 2 and len(errors) == 1 and err[-1] == errors[0], (name, err)
            assert errors[0].count(str(path)) == 1, err
            # before it, at most the stage log's line of the loading stage (the commands load inside it)
            assert all(line.startswith("omnilpv: loading") for line in err[:-1]), err
            assert not any("numerical failure" in line or "Traceback" in line for line in err), err
