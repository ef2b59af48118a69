"""Saturation-aware designs: budgets, certified sets, and simulations from the boundary of the set."""

import json

import numpy as np
import pytest

import omnilpv
from omnilpv import CertificateError, ConfigError
from omnilpv.control.saturation import no_saturation_level, saturation_design, voltage_budget


@pytest.fixture(scope="module")
def avoid(avoid_design):
    return avoid_design


@pytest.fixture(scope="module")
def allow(allow_design):
    return allow_design


def test_voltage_budget_is_what_the_feedforward_leaves(paper_params):
    """On the paper's circle the feedforward is constant, solved by hand (test_oracles); the budget is
    u_max less its worst |u^r_j| over the Coulomb signs of the robot's front and normal velocities."""
    from test_oracles import circle_feedforward_by_hand

    co = paper_params.coefficients()
    circle = omnilpv.Circle()
    worst = np.max(
        [
            np.abs(circle_feedforward_by_hand(co, 2.0, 2 * np.pi / 20.0, 0.0, (s_f, s_n, 1.0)))
            for s_f in (-1.0, 1.0)
            for s_n in (-1.0, 1.0)
        ],
        axis=0,
    )
    budget = voltage_budget(circle, paper_params, duration=20.0, heading_spread=1e-9, omega_spread=1e-9)
    np.testing.assert_allclose(budget, co.u_max - worst, rtol=0, atol=1e-7)
    wider = voltage_budget(circle, paper_params, duration=20.0, heading_spread=1.0, omega_spread=1.0)
    assert np.all(wider <= budget + 1e-9) and np.all(wider > 0)


def test_avoid_design_keeps_every_feedback_within_its_budget(avoid):
    info = avoid.extra["saturation"]
    h = np.asarray(info["headroom_V"])
    for K_region in avoid.gains:
        for K in K_region:
            for j in range(4):
                assert K[j] @ avoid.X @ K[j] < h[j] ** 2  # max of |K_j e| over E is sqrt(K_j X K_j^T)
    assert avoid.certificate.passed
    ext = np.sqrt(np.diag(avoid.X))
    assert ext[4] < info["heading_spread_rad"] and ext[5] < info["omega_spread_rad_s"]
    assert info["box_scale"] > 1.0  # E holds 1 m / 0.5 rad errors, scaled up


def _boundary_starts(design, n, rng):
    """Initial robot states whose error lies on the boundary of E (V(e) = 1)."""
    L = np.linalg.cholesky(design.X)
    z = rng.normal(size=(n, 6))
    e0 = (L @ (z / np.linalg.norm(z, axis=1, keepdims=True)).T).T
    qr0 = omnilpv.Circle().initial_reference_state()
    return qr0 - e0, e0


@pytest.mark.parametrize("which", ["avoid", "allow"])
def test_runs_from_the_boundary_of_the_certified_set_converge(which, avoid, allow, rng):
    design = avoid if which == "avoid" else allow
    starts, e0 = _boundary_starts(design, 24, rng)
    batch = omnilpv.simulate_batch(design, omnilpv.Circle(), initial_state=starts, duration=20.0, record_rate=10.0)
    assert np.all(batch.status == 0)
    X_inv = np.linalg.inv(design.X)
    e_end = batch.qr[:, -1] - batch.q[:, -1]
    V_end = np.einsum("ri,ij,rj->r", e_end, X_inv, e_end)
    # V decays at least like exp(-2 sigma t) from V(e0) = 1 (with a little room for the sampled loop)
    assert np.all(V_end <= 1.05 * np.exp(-2 * design.sigma * 20.0))
    V_path = np.einsum("rki,ij,rkj->rk", batch.qr - batch.q, X_inv, batch.qr - batch.q)
    assert np.all(V_path <= 1.0 + 1e-3)  # the error never leaves E
    if which == "avoid":
        assert np.all(batch.metrics["time_in_saturation_s"] == 0.0)


def test_paper_design_certifies_only_a_tiny_no_saturation_set(paper_design, avoid):
    h = np.asarray(avoid.extra["saturation"]["headroom_V"])
    level = no_saturation_level(paper_design.X, paper_design.gains, h)
    semi_axis_pos = np.sqrt(level * paper_design.X[0, 0])
    assert semi_axis_pos < 0.1 < np.sqrt(avoid.X[0, 0])


def test_saturation_designs_survive_a_save_and_load(allow, tmp_path):
    path = allow.save(tmp_path / "g.json")
    loaded = omnilpv.Design.load(path)
    assert loaded.objective == "saturation_allow"
    assert loaded.extra["saturation"]["certificate"]["max_eig_sector_lmi"] < 0
    doc = json.loads(path.read_text())
    doc["saturation"]["headroom_V"][0] *= 3
    path.write_text(json.dumps(doc))
    with pytest.raises(CertificateError):
        omnilpv.Design.load(path)


def test_too_fast_a_path_leaves_no_budget():
    with pytest.raises(ConfigError, match="too little for any feedback"):
        saturation_design(trajectory=omnilpv.Circle(radius=3.0, period=3.2), duration=3.2)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"mode": "sometimes"}, "mode"),
        ({"error_box": (0,) * 6}, "error_box"),
        ({"heading_spread": 0}, "heading_spread"),
    ],
)
def test_bad_saturation_options(kw, match):
    with pytest.raises(ConfigError, match=match):
        saturation_design(**kw)


def test_cli_records_the_mode_and_writes_the_certified_set(tmp_path):
    from omnilpv.cli import main

    assert main(["design", "--saturation", "avoid", "--out", str(tmp_path / "gains.json")]) == 0
    doc = json.loads((tmp_path / "gains.json").read_text())
    assert doc["objective"] == "saturation_avoid" and doc["saturation"]["mode"] == "avoid"
    certified = json.loads((tmp_path / "certified_set.json").read_text())
    assert certified["semi_axes"]["position_plane_semi_axes_m"][0] > 1.0


def test_governor_starts_the_reference_inside_the_certified_set(avoid):
    from omnilpv.control.governor import certified_set

    circle = omnilpv.Circle()
    far = np.array([-4.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    cset = certified_set(avoid, circle, duration=20.0)
    assert cset.value(circle.initial_reference_state() - far) > 1.0  # the desired start is not certified
    assert_governed_run_stays_in_its_set(avoid, circle, far)


def assert_governed_run_stays_in_its_set(design, circle, far):
    """The governed start from ``far``: the error stays in E, no wheel saturates, and the joining path is the
    desired one from the join time on."""
    from omnilpv.control.governor import govern

    g = govern(design, circle, far, duration=40.0)
    assert 0 < g.fraction < 1 and g.initial_value < 1.0
    r = omnilpv.simulate(design, g.trajectory, duration=40.0, initial_state=far)
    e = r.qr - r.q
    V = np.einsum("ki,ij,kj->k", e, np.linalg.inv(design.X), e)
    assert V.max() <= 1.0 + 1e-6 and r.metrics["time_in_saturation_s"] == 0.0
    late = r.t > g.join_time
    np.testing.assert_allclose(r.desired[late], circle.evaluate(r.t[late])[0].T, atol=1e-12)


@pytest.mark.slow  # an end-to-end run: `make test-slow`
def test_study_writes_its_tables_and_figures(tmp_path, monkeypatch, avoid_design, allow_design):
    import importlib

    study = importlib.import_module("omnilpv.studies.saturation_study")  # the module, not its function

    built = {"avoid": avoid_design, "allow": allow_design}  # the session's, instead of building them twice more
    fresh = study.saturation_design

    def reuse(*args, **kw):
        if not args and set(kw) <= {"mode", "sigma"} and kw.get("sigma", 0.1) == 0.1:
            return built[kw["mode"]]
        return fresh(*args, **kw)

    monkeypatch.setattr(study, "saturation_design", reuse)
    res = study.saturation_study(tmp_path, sigmas=(0.1,), n_boundary=12)
    for name in (
        "designs.csv",
        "designs.md",
        "tradeoff.csv",
        "tradeoff.png",
        "tradeoff.svg",
        "ellipse.png",
        "governor.csv",
        "governor.md",
    ):
        assert (tmp_path / name).is_file(), name
    assert all(b["diverged"] == 0 for b in res["boundary"].values())
    assert res["boundary"]["avoid"]["runs_with_saturation"] == 0
    assert all(b["max_V_along_runs"] <= 1.0 + 1e-3 for b in res["boundary"].values())
    paper, avoid_row = res["designs"][0], res["designs"][1]
    assert avoid_row["position_semi_axis_min_m"] > 100 * paper["position_semi_axis_min_m"]
    assert avoid_row["time_in_saturation_s"] == 0.0 < paper["time_in_saturation_s"]


def test_an_edited_headroom_with_a_recomputed_checksum_is_refused_on_load(avoid):
    """The certificate recomputes the headroom from the stored trajectory: a file whose
    headroom was raised and whose checksum was written again still fails, naming the headroom."""
    import dataclasses

    info = dict(avoid.extra["saturation"])
    info.pop("certificate")
    doc = avoid.to_dict()
    assert omnilpv.Design.from_dict(doc).extra["saturation"]["certificate"]["headroom_V"] == pytest.approx(
        info["headroom_V"], rel=1e-12
    )  # the recomputation gives back the design's own headroom
    info["headroom_V"] = [h * 1.5 for h in info["headroom_V"]]  # more budget than the circle leaves
    forged = dataclasses.replace(avoid, extra={"saturation": info}).to_dict()  # its checksum matches its numbers
    with pytest.raises(CertificateError, match="headroom"):
        omnilpv.Design.from_dict(forged)
    info["headroom_V"] = avoid.extra["saturation"]["headroom_V"]
    info["trajectory"] = {"kind": "circle", "radius": 2.0, "period": 10.0}  # a faster circle leaves less
    with pytest.raises(CertificateError, match="headroom"):
        omnilpv.Design.from_dict(dataclasses.replace(avoid, extra={"saturation": info}).to_dict())


def test_trajectory_from_dict_lives_in_the_robot_layer():
    """Moved below control (the certificate rebuilds the stored trajectory); the studies path still works."""
    from omnilpv.robot.trajectory_io import trajectory_from_dict
    from omnilpv.studies.experiment import trajectory_from_dict as from_studies

    assert from_studies is trajectory_from_dict
    circle = omnilpv.Circle(radius=1.5, period=12.0)
    rebuilt = trajectory_from_dict(circle.to_dict())
    t = np.linspace(0.0, 12.0, 7)
    np.testing.assert_array_equal(np.concatenate(rebuilt.evaluate(t)), np.concatenate(circle.evaluate(t)))


def test_the_spec_names_what_a_saturation_design_was_made_for(avoid, allow, paper_design):
    """Two saturation-aware designs for another mode, error box, spread or trajectory are different
    specifications: their ``spec_sha256`` (what callers compare before reusing a design) must differ."""
    import copy
    import dataclasses

    assert avoid.spec["saturation"]["mode"] == "avoid" and allow.spec["saturation"]["mode"] == "allow"
    assert "saturation" not in paper_design.spec
    hashes = {avoid.spec_sha256, allow.spec_sha256, paper_design.spec_sha256}
    for key, change in [
        ("error_box", lambda v: [2 * x for x in v]),
        ("heading_spread_rad", lambda v: v / 2),
        ("omega_spread_rad_s", lambda v: v / 2),
        ("duration_s", lambda v: v + 1),
        ("trajectory", lambda v: {**v, "radius": 2 * v["radius"]}),
    ]:
        extra = copy.deepcopy(avoid.extra)
        extra["saturation"][key] = change(extra["saturation"][key])
        hashes.add(dataclasses.replace(avoid, extra=extra).spec_sha256)
    assert len(hashes) == 8
