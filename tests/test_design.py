"""The paper's design: certified, saved, reloaded, and the standard LPV design refused with its reason."""

import json

import numpy as np
import pytest

import omnilpv
from omnilpv import CertificateError, ConfigError, DesignFileError, InfeasibleDesignError
from omnilpv.control.design import certify_design, make_partition
from omnilpv.robot.errormodel import error_matrices, scheduling_parameters


def test_paper_design_is_certified(paper_design):
    c = paper_design.certificate
    assert c.passed
    assert c.min_eig_X > 0
    assert c.max_eig_stability_lmi < 0 and c.max_eig_region_lmi < 0
    assert c.n_vertex_lmis == 4 * 8 * 3  # regions x A-vertices x triangle vertices
    assert c.n_samples >= 10_000
    assert c.max_sampled_real_part < -0.1 and c.max_sampled_lyapunov < 0
    assert paper_design.gains.shape == (4, 8, 4, 6)


def test_scheduled_gain_places_the_frozen_poles_everywhere(paper_design, co, rng):
    """Independent of the certificate code: random headings and angular speeds up to omega_bar."""
    schedule = paper_design.schedule
    for _ in range(300):
        q = np.array([0, 0, 0, 0, rng.uniform(-10, 10), rng.uniform(-co.omega_bar, co.omega_bar)])
        A, B = error_matrices(scheduling_parameters(q, co), co)
        eig = np.linalg.eigvals(A + B @ schedule.gain(q, co))
        assert eig.real.max() < -0.1


def test_single_polytope_is_reported_infeasible_with_the_reason(paper_params):
    with pytest.raises(InfeasibleDesignError, match="contains the origin.*loses rank"):
        omnilpv.design(paper_params, partition="single")


def test_more_sectors_are_a_parameter(paper_params):
    d = omnilpv.design(paper_params, partition=8, objective="feasibility")
    assert d.gains.shape == (8, 8, 4, 6) and d.certificate.passed


def test_save_and_load_round_trip(paper_design, tmp_path):
    path = paper_design.save(tmp_path / "gains.json")
    doc = json.loads(path.read_text())
    assert doc["format"] == "omnilpv.design/1"
    assert len(doc["regions"]) == 4 and np.array(doc["regions"][0]["K"]).shape == (8, 4, 6)
    assert np.array(doc["X"]).shape == (6, 6) and np.array(doc["theta_box"]).shape == (3, 2)
    assert doc["regions"][1]["theta_interval"] == pytest.approx([np.pi / 2, np.pi])
    # the quadrant's triangle of (sin, cos): its two axis points and its corner, which holds the arc and excludes the origin
    assert sorted(map(tuple, np.round(doc["regions"][0]["vertices"], 12))) == [(0, 1), (1, 0), (1, 1)]
    assert doc["convention"].startswith("du = K e, u = sat(u^r - du); e = q_r - q")
    loaded = omnilpv.Design.load(path)
    assert (loaded.solver, loaded.objective) == (paper_design.solver, paper_design.objective)
    assert loaded.synthesis_time_s == paper_design.synthesis_time_s
    np.testing.assert_array_equal(loaded.gains, paper_design.gains)
    np.testing.assert_array_equal(loaded.X, paper_design.X)
    assert loaded.certificate.passed


def test_edited_gains_fail_on_load(paper_design, tmp_path):
    path = paper_design.save(tmp_path / "gains.json")
    doc = json.loads(path.read_text())
    doc["regions"][0]["K"][3][1][0] += 1e-3
    path.write_text(json.dumps(doc))
    with pytest.raises(CertificateError, match="edited"):
        omnilpv.Design.load(path)


def test_certificate_rejects_a_tampered_gain(paper_design):
    gains = paper_design.gains.copy()
    gains[1, 5] = -gains[1, 5]
    with pytest.raises(CertificateError, match="refused"):
        certify_design(paper_design.params, 0.1, paper_design.partition, paper_design.box, paper_design.X, gains)


@pytest.mark.parametrize(
    "content,match",
    [
        ('{"format": "omnilpv.design/1", "params"', "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"format": "omnilpv.design/9"}', "format"),
        ('{"format": "omnilpv.design/1"}', "lacks the field"),
    ],
)
def test_bad_design_files(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(DesignFileError, match=match):
        omnilpv.Design.load(path)


def test_missing_design_file(tmp_path):
    with pytest.raises(DesignFileError, match="does not exist"):
        omnilpv.Design.load(tmp_path / "none.json")


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"sigma": -0.1}, "sigma"),
        ({"sigma": float("nan")}, "sigma"),
        ({"partition": "hexagons"}, "partition"),
        ({"partition": 2}, "sectors"),
        ({"omega_max": -1.0}, "omega_max"),
        ({"objective": "fast"}, "objective"),
    ],
)
def test_bad_design_options(kw, match):
    with pytest.raises(ConfigError, match=match):
        omnilpv.design(**kw)


def test_make_partition_names():
    assert make_partition("quadrants").n_regions == 4
    assert make_partition("sectors6").n_regions == 6
    assert make_partition("single").name == "single"


def test_sigma_beyond_a_gain_bound_names_the_nearest_feasible_sigma(paper_params):
    with pytest.raises(InfeasibleDesignError, match=r"largest sigma found within that bound is (\d\.\d+)") as exc:
        omnilpv.design(paper_params, sigma=3.0, max_gain=100.0, objective="feasibility")
    import re

    best = float(re.search(r"bound is ([0-9.e-]+)", str(exc.value)).group(1))
    d = omnilpv.design(paper_params, sigma=best * 0.99, max_gain=100.0, objective="feasibility")
    assert d.certificate.passed
    assert np.max(np.linalg.norm(d.gains, ord=2, axis=(2, 3))) <= 100.0 + 1e-6


def test_max_gain_needs_a_normalised_objective():
    with pytest.raises(ConfigError, match="max_gain needs"):
        omnilpv.design(max_gain=100.0)
    with pytest.raises(ConfigError, match="max_gain"):
        omnilpv.design(max_gain=-1.0, objective="feasibility")


def test_design_file_records_what_it_was_made_for(paper_design, tmp_path):
    doc = json.loads(paper_design.save(tmp_path / "g.json").read_text())
    assert doc["spec"]["sigma"] == 0.1 and doc["spec"]["partition"] == "quadrants"
    assert doc["spec_sha256"] == paper_design.spec_sha256
    other = omnilpv.design(omnilpv.RobotParams.from_mapping({"M": 3.0}), objective="feasibility")
    assert other.spec_sha256 != paper_design.spec_sha256
    assert doc["min_rate_hz"] == pytest.approx(paper_design.min_rate_hz)


# -- the Lyapunov condition of the design ---------------------------------------------------------


@pytest.fixture(scope="module")
def dilated_design(paper_params):
    return omnilpv.design(paper_params, lyapunov="dilated", objective="min_gain")


def test_dilated_design_is_stored_and_rechecked_on_load(dilated_design, tmp_path):
    """The dilated design's X is a common quadratic Lyapunov matrix (the projection of the extended LMI), so
    the main certificate passes; the extended LMI with its G is re-checked on load, and a G it does not hold
    for (-G: then He(G) < 0 and the block -eps He(G) cannot be negative) is refused."""
    from omnilpv.control.robust_design import certify_lyapunov

    d = dilated_design
    assert d.spec["lyapunov"] == "dilated" and d.certificate.passed
    assert d.extra["lyapunov"]["certificate"]["passed"]
    assert "lyapunov" not in omnilpv.design(d.params).spec  # the common design's spec (and hash) is unchanged
    path = d.save(tmp_path / "dilated.json")
    loaded = omnilpv.Design.load(path)
    assert loaded.spec_sha256 == d.spec_sha256 and loaded.extra["lyapunov"]["certificate"]["passed"]
    for edit in ({"G": (-np.asarray(d.extra["lyapunov"]["G"])).tolist()}, {"condition": "switched"}):
        info = {**{k: v for k, v in d.extra["lyapunov"].items() if k != "certificate"}, **edit}
        tampered = omnilpv.Design(
            d.params, d.sigma, d.partition, d.box, d.X, d.gains, d.certificate, extra={"lyapunov": info}
        )
        with pytest.raises(CertificateError):
            certify_lyapunov(tampered)
    doc = json.loads(path.read_text())
    doc["lyapunov"]["eps"] *= 2  # a stored number that the checksum covers
    (tmp_path / "edited.json").write_text(json.dumps(doc))
    with pytest.raises(CertificateError, match="checksum"):
        omnilpv.Design.load(tmp_path / "edited.json")


def test_dilated_gain_bound_reaches_at_least_the_common_sigma(paper_params):
    """Within ||K|| <= g the dilated LMIs contain the common ones (G = X, L = Gamma: G + G^T - I = 2X - I >= X
    when X >= I), so at the common condition's largest sigma the dilated design exists, within the bound."""
    from omnilpv.lpv.robust import UncertainSwitchingSystem, robust_max_sigma
    from omnilpv.robot.errormodel import polytopic_system, theta_box

    co = paper_params.coefficients()
    plant = UncertainSwitchingSystem.certain(polytopic_system(co, theta_box(co), make_partition("quadrants")))
    common, _ = robust_max_sigma(plant, upper=2.0, tol=0.005, gain_bound=150.0)
    d = omnilpv.design(paper_params, lyapunov="dilated", objective="feasibility", max_gain=150.0, sigma=common)
    assert np.max(np.linalg.norm(d.gains, ord=2, axis=(-2, -1))) <= 150.0 * (1 + 1e-6)
    assert d.certificate.max_sampled_real_part < -common


@pytest.mark.parametrize(
    "lyapunov, options, match",
    [
        ("switched", {}, "no dwell time.*lyapunov='common'"),
        ("parameter", {}, "lyapunov='dilated'"),
        ("dilated", {"uncertainty": {"M": 0.1}}, "lyapunov must be 'common' there"),
        ("dilated", {}, "objective must be 'min_gain' or 'feasibility'"),
        ("quadratic", {}, "lyapunov must be one of"),
    ],
)
def test_unsound_lyapunov_combinations_are_refused_naming_what_works(paper_params, lyapunov, options, match):
    with pytest.raises(ConfigError, match=match):
        omnilpv.design(paper_params, lyapunov=lyapunov, **options)


def test_cli_design_lyapunov_option(tmp_path, capsys, monkeypatch):
    """``omnilpv design --lyapunov dilated`` writes a file whose spec names the condition; an unsound one
    exits 2 with the reason on the last stderr line and writes nothing."""
    from omnilpv.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["design", "--lyapunov", "dilated", "--objective", "min_gain", "--out", "d.json"]) == 0
    assert json.loads((tmp_path / "d.json").read_text())["spec"]["lyapunov"] == "dilated"
    capsys.readouterr()
    assert main(["design", "--lyapunov", "switched", "--out", "s.json"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "lyapunov='switched' is not sound" in err[-1] and "Traceback" not in "".join(err)
    assert not (tmp_path / "s.json").exists()
