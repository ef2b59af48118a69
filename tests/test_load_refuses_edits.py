"""Loading a design never trusts what the file says about itself.

Each test edits a saved design file the way a user (or a bug) might, then writes a
*correct* checksum over the edited numbers, so that the checksum no longer protects
the file: only the certificate recomputed on load can refuse it. The checksum is
rebuilt here from the file format (SHA-256 of the sorted JSON of the fields that
define the design's behaviour), without the package's own helper. Every edit below
is wrong for a reason stated from the mathematics, not from the code's last output.
"""

import copy
import json
import math

import numpy as np
import pytest
from test_design_file_attacks import rebuild_checksum

import omnilpv
from omnilpv import CertificateError, DesignFileError
from omnilpv.control.design import certify_design
from omnilpv.control.saturation import certify_saturation


def load_edited(design, edit, tmp_path):
    doc = copy.deepcopy(design.to_dict())
    edit(doc)
    # the spec written for readers repeats the inputs (sigma, box, spreads...): dropped, as a user editing
    # them would, so that the certificates are what refuses (a stale spec is refused on its own)
    doc.pop("spec", None)
    doc.pop("spec_sha256", None)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(rebuild_checksum(doc)))
    return omnilpv.Design.load(path)


def _set(doc, key, value):
    doc[key] = value


def _scale_region(doc, region, factor):
    doc["regions"][region]["K"] = (factor * np.array(doc["regions"][region]["K"])).tolist()


def _flip_vertex(doc, region, vertex):
    doc["regions"][region]["K"][vertex] = (-np.array(doc["regions"][region]["K"][vertex])).tolist()


def _swap_regions(doc):
    doc["regions"][0]["K"], doc["regions"][1]["K"] = doc["regions"][1]["K"], doc["regions"][0]["K"]


def _permute_X(doc):
    p = [2, 1, 0, 3, 4, 5]  # x and y errors exchanged: the Lyapunov matrix of another loop
    doc["X"] = np.array(doc["X"])[np.ix_(p, p)].tolist()


def _box_side(doc, row, col, value):
    doc["theta_box"][row][col] = value


def test_an_intact_file_with_the_rebuilt_checksum_loads(paper_design, tmp_path):
    """The control case: the checksum rebuilt here is the file's own, so refusals below come from the edits."""
    loaded = load_edited(paper_design, lambda doc: None, tmp_path)
    assert loaded.certificate.passed
    np.testing.assert_array_equal(loaded.gains, paper_design.gains)


@pytest.mark.parametrize(
    "edit,why",
    [
        # zero gains: the error model's e1' = e2 chain keeps its eigenvalue 0, not left of -sigma
        (lambda doc: _scale_region(doc, 1, 0.0), "open loop in region 1"),
        # a vertex gain of the wrong sign: positive feedback at that vertex (K e pushes the error up)
        (lambda doc: _flip_vertex(doc, 2, 5), "positive feedback at a vertex"),
        # another quadrant's gains: B(theta) of a quadrant is another's with the wheels relabelled
        (_swap_regions, "gains of the wrong quadrant"),
        # X must be positive definite for V(e) = e^T X^-1 e to be a Lyapunov function
        (lambda doc: _set(doc, "X", (-np.array(doc["X"])).tolist()), "X negative definite"),
        (_permute_X, "X of the x and y errors exchanged"),
        # a box ten times larger holds vertex systems (omega = 290 rad/s) these gains never saw
        (lambda doc: _set(doc, "theta_box", (np.array(doc["theta_box"]) * [[1], [10], [10]]).tolist()), "box enlarged"),
        # th1 = A11 cos^2 + A22 sin^2 covers [A22, A11] at every heading: a box without it is not a cover
        (
            lambda doc: _box_side(doc, 0, 1, 0.5 * (doc["theta_box"][0][0] + doc["theta_box"][0][1])),
            "th1 box half the physical range",
        ),
        # th2 = (A11 - A22) s c - omega reaches -(half + omega_bar) for the omega bound of the box's upper side
        (lambda doc: _box_side(doc, 1, 0, -1.0), "th2 box one-sided"),
    ],
    ids=lambda v: v.replace(" ", "_").replace("'", "") if isinstance(v, str) else "",
)
def test_edited_numbers_with_a_valid_checksum_are_refused(paper_design, tmp_path, edit, why):
    with pytest.raises(CertificateError, match="design refused"):
        load_edited(paper_design, edit, tmp_path)


def test_the_stored_certificate_is_never_read_back(paper_design, tmp_path):
    """A file that claims other margins loads with the margins recomputed from its numbers."""

    def fake(doc):
        doc["certificate"] = {k: (-1e9 if isinstance(v, float) else v) for k, v in doc["certificate"].items()}

    loaded = load_edited(paper_design, fake, tmp_path)
    fresh = certify_design(
        paper_design.params,
        paper_design.sigma,
        paper_design.partition,
        paper_design.box,
        paper_design.X,
        paper_design.gains,
    )
    assert loaded.certificate == fresh
    assert loaded.certificate.max_eig_region_lmi > -1.0  # not the -1e9 written in the file


@pytest.mark.parametrize(
    "edit,why",
    [
        # a 10 % smaller budget: the feedback's worst voltage on E, sqrt(K X K^T), exceeds it
        (
            lambda doc: doc["saturation"].__setitem__(
                "headroom_V", (0.9 * np.array(doc["saturation"]["headroom_V"])).tolist()
            ),
            "budget cut",
        ),
        # E's heading extent sqrt(X_55) was built just under 1 rad: it exceeds a 0.5 rad spread
        (lambda doc: doc["saturation"].__setitem__("heading_spread_rad", 0.5), "heading spread halved"),
        # likewise the angular-speed extent sqrt(X_66), built just under its 1 rad/s spread
        (
            lambda doc: doc["saturation"].__setitem__(
                "omega_spread_rad_s", 0.5 * doc["saturation"]["omega_spread_rad_s"]
            ),
            "omega spread halved",
        ),
        # E exactly as wide as the heading spread: the check is strict, as the LMIs were (0.1 % kept back)
        (
            lambda doc: doc["saturation"].__setitem__("heading_spread_rad", float(np.sqrt(doc["X"][4][4]))),
            "heading spread equal to E's extent",
        ),
        # X scaled up: the LMIs (44)-(45) are homogeneous in X (still certified), E is not (it grows by sqrt(1.05))
        (lambda doc: _set(doc, "X", (1.05 * np.array(doc["X"])).tolist()), "E enlarged"),
    ],
    ids=lambda v: v.replace(" ", "_").replace("'", "") if isinstance(v, str) else "",
)
def test_edited_saturation_sections_are_refused_by_their_own_certificate(avoid_design, tmp_path, edit, why):
    with pytest.raises(CertificateError, match="saturation-aware design refused"):
        load_edited(avoid_design, edit, tmp_path)


def test_the_saturation_check_refuses_what_the_main_certificate_accepts(avoid_design, tmp_path):
    """X scaled: the main certificate holds (homogeneity), so only the saturation section's check can refuse."""
    scaled = 1.05 * avoid_design.X
    assert certify_design(
        avoid_design.params, avoid_design.sigma, avoid_design.partition, avoid_design.box, scaled, avoid_design.gains
    ).passed
    with pytest.raises(CertificateError, match="voltage budget"):
        load_edited(avoid_design, lambda doc: _set(doc, "X", scaled.tolist()), tmp_path)


@pytest.mark.parametrize(
    "edit,why",
    [
        # the sector condition needs a positive definite multiplier S
        (lambda doc: doc["saturation"].__setitem__("S", (-np.array(doc["saturation"]["S"])).tolist()), "S negative"),
        # G = K: the dead-zone bound then says nothing, and the sector LMI cannot hold
        (lambda doc: doc["saturation"].__setitem__("G", [r["K"] for r in doc["regions"]]), "G equal to K"),
    ],
    ids=lambda v: v.replace(" ", "_").replace("'", "") if isinstance(v, str) else "",
)
def test_edited_allow_sections_are_refused(allow_design, tmp_path, edit, why):
    with pytest.raises(CertificateError, match="design refused"):
        load_edited(allow_design, edit, tmp_path)


def test_an_allow_section_relabelled_avoid_is_refused(allow_design, tmp_path):
    """Mode 'avoid' with the allow design's G and S, and the objective of 'allow': a file no design makes
    (without G the allow design's gains would be held to the avoid budget, which they exceed)."""
    with pytest.raises(DesignFileError, match="saturation section.*mode 'avoid'"):
        load_edited(allow_design, lambda doc: doc["saturation"].__setitem__("mode", "avoid"), tmp_path)

    def relabel(doc):
        doc["saturation"]["mode"] = "avoid"
        doc["objective"] = "saturation_avoid"

    with pytest.raises(DesignFileError, match="mode 'avoid' has no G or S"):
        load_edited(allow_design, relabel, tmp_path)

    def strip(doc):
        relabel(doc)
        del doc["saturation"]["G"], doc["saturation"]["S"]

    with pytest.raises(CertificateError, match="voltage budget"):
        load_edited(allow_design, strip, tmp_path)


def test_the_stored_saturation_certificate_is_recomputed(allow_design, tmp_path):
    def fake(doc):
        claimed = {"max_input_use": 0.0, "max_extent_ratio": 0.0, "max_eig_sector_lmi": -1e9}
        doc["saturation_certificate"] = claimed  # where the file keeps it
        doc["saturation"]["certificate"] = claimed  # and inside the section, which load must not read either

    loaded = load_edited(allow_design, fake, tmp_path)
    margins = loaded.extra["saturation"]["certificate"]
    assert margins == certify_saturation(allow_design)
    assert 0.5 < margins["max_input_use"] < 1.0 and margins["max_eig_sector_lmi"] > -1.0


def test_a_shrunken_allow_set_is_still_certified(allow_design, tmp_path):
    """X and S scaled by c < 1 together: every LMI is homogeneous in (X, S, W = G X), and E shrinks
    inside its budget and spreads, so load must accept it (no check may refuse a valid design) once the
    claims about E follow: each extent of E = {e^T X^-1 e <= 1} and the box scale shrink by sqrt(c)."""
    c = 0.2  # takes the multipliers S (about 4.1 here) below 1

    def shrink(doc):
        doc["X"] = (c * np.array(doc["X"])).tolist()
        doc["saturation"]["S"] = (c * np.array(doc["saturation"]["S"])).tolist()
        doc["saturation"]["box_scale"] *= math.sqrt(c)
        semi = doc["saturation"]["certified_set"]
        doc["saturation"]["certified_set"] = {
            k: (np.sqrt(c) * np.array(v)).tolist() if isinstance(v, list) else math.sqrt(c) * v for k, v in semi.items()
        }

    loaded = load_edited(allow_design, shrink, tmp_path)
    assert np.min(loaded.extra["saturation"]["S"]) < 1.0
    margins = loaded.extra["saturation"]["certificate"]
    original = allow_design.extra["saturation"]["certificate"]
    assert margins["max_input_use"] == pytest.approx(c * original["max_input_use"], rel=1e-9)  # K X K^T scales by c
    assert margins["max_eig_sector_lmi"] == pytest.approx(c * original["max_eig_sector_lmi"], rel=1e-6)
    # the set's claims unscaled are refused: E is sqrt(c) times smaller than they say
    with pytest.raises(CertificateError, match=r"saturation section: saturation\.box_scale"):

        def stale(doc):
            doc["X"] = (c * np.array(doc["X"])).tolist()
            doc["saturation"]["S"] = (c * np.array(doc["saturation"]["S"])).tolist()

        load_edited(allow_design, stale, tmp_path)


def test_optional_fields_may_be_missing_and_a_refusal_names_the_file(paper_design, tmp_path):
    import re

    doc = copy.deepcopy(paper_design.to_dict())
    # not part of the checksum; the spec (which names the objective) is what the loaded design recomputes
    for key in ("solver", "synthesis_time_s", "objective", "spec", "spec_sha256"):
        del doc[key]
    path = tmp_path / "minimal.json"
    path.write_text(json.dumps(doc))
    loaded = omnilpv.Design.load(path)
    assert (loaded.solver, loaded.objective) == ("unknown", "unknown") and math.isnan(loaded.synthesis_time_s)
    doc["regions"][0]["K"][0][0][0] += 1.0  # checksum left as it was
    path.write_text(json.dumps(doc))
    with pytest.raises(CertificateError, match=re.escape(repr(str(path))) + ".*redesign with `omnilpv design`"):
        omnilpv.Design.load(path)
