"""Robust saturation-aware designs: the certified set for every robot of a box, and the
campaign's rows checked against the promise.

The default tests share one design on a small box (M and Cw +-10 %, about 10 s to design and
certify); the robot-size boxes and the ``allow`` mode on the robot are ``slow``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

import omnilpv
from omnilpv import CertificateError, ConfigError
from omnilpv.control.robust_saturation import CertifiedPromise, promise_of, promise_violations
from omnilpv.control.saturation import certify_saturation, saturation_design
from omnilpv.lpv.robust import UncertainRegion, UncertainSwitchingSystem
from omnilpv.lpv.robust_saturated import sector_attraction_level, sector_blocks, synthesize_robust_saturated
from omnilpv.robot.errormodel import ParameterUncertainty
from omnilpv.studies.campaign import CampaignSpec, run_chunk, summarize_certificate
from omnilpv.studies.experiment import Experiment

SMALL_BOX = {"M": 0.1, "Cw": 0.1}


#: The modules whose code makes the design: a change to any of them makes the cached file stale.
_DESIGN_SOURCES = (
    "control/saturation.py",
    "control/robust_saturation.py",
    "control/robust_design.py",
    "control/design.py",
    "lpv/certificate.py",
    "lpv/robust.py",
    "lpv/robust",  # the module above, once split into a package
    "lpv/robust_saturated.py",
    "lpv/synthesis.py",
    "lpv/lmi.py",
    "robot/errormodel.py",
)


@pytest.fixture(scope="module")
def robust_avoid(request) -> omnilpv.Design:
    """Through an experiment file's tables: ``saturation = "avoid"`` with ``[design.uncertainty]``.

    Cached under pytest's cache folder, keyed by the spec and the code that designs it; a cached
    file is loaded through ``Design.load``, which certifies it again from its numbers."""
    tables = {"design": {"saturation": "avoid", "uncertainty": SMALL_BOX}}
    root = Path(omnilpv.__file__).parent
    key = hashlib.sha256(
        json.dumps(tables, sort_keys=True).encode() + b"".join(_source_bytes(root / name) for name in _DESIGN_SOURCES)
    ).hexdigest()[:16]
    path = Path(request.config.cache.mkdir("robust_saturation")) / f"avoid-{key}.json"
    if path.is_file():
        try:
            return omnilpv.Design.load(path)
        except omnilpv.OmnilpvError:
            path.unlink()
    made = Experiment.from_dict(tables).make_design()
    made.save(path)
    return made


def _source_bytes(path: Path) -> bytes:
    """A module's bytes, a package's (every ``.py`` under it), or nothing for a name that is not there."""
    if path.is_dir():
        return b"".join(p.read_bytes() for p in sorted(path.rglob("*.py")))
    return path.read_bytes() if path.is_file() else b""


def _boundary_errors(X: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Errors with ``e^T X^-1 e = 1`` (on the boundary of E), directions uniform on the sphere."""
    z = rng.normal(size=(n, X.shape[0]))
    return (np.linalg.cholesky(X) @ (z / np.linalg.norm(z, axis=1, keepdims=True)).T).T


def test_experiment_file_makes_a_robust_avoid_design_with_a_promise(robust_avoid):
    info = robust_avoid.extra["saturation"]
    robust = info["uncertainty"]
    assert robust_avoid.objective == "robust_saturation_avoid" and robust["widths"] == SMALL_BOX
    pr = robust["promise"]
    cert = info["certificate"]
    # F lies strictly inside E, and T follows from the recomputed attraction level: V' <= -alpha (V - gamma)
    gamma = cert["attraction_level"]
    assert gamma < pr["level_F"] < 1.0 and pr["level_F"] == pytest.approx(1.25**2 * gamma, rel=1e-9)
    assert pr["time_T_s"] == pytest.approx(math.log((1 - gamma) / (pr["level_F"] - gamma)) / robust["alpha"])
    assert cert["input_use"] < 1.0 and cert["spread_use"] < 1.0 and cert["mismatch_use"] <= 1.0 + 1e-9
    assert cert["n_robots"] == 2000 and cert["sampled_attraction_level"] <= gamma
    assert "no wheel saturates inside E" in pr["statement"] and "M +-10 %" in pr["statement"]
    # the campaign's rate check uses the proven sampled-data rate of this section
    assert robust_avoid.min_rate_hz >= cert["sampled_data"]["proven_min_rate_hz"] > 0


def test_corner_robots_from_the_boundary_of_E_keep_the_promise(robust_avoid, rng):
    """The robots at the corners of the box (and two inside), each from points on the boundary of E at
    1 kHz: V stays under gamma + (1 - gamma) e^(-alpha t), is inside F from T on, and no wheel saturates."""
    robust = robust_avoid.extra["saturation"]["uncertainty"]
    box = ParameterUncertainty(robust_avoid.params, robust["widths"])
    factors = np.vstack([box._corner_factors(), [[1.05, 0.93], [0.96, 1.08]]])
    robots = [box.robot(f) for f in factors for _ in range(2)]
    e0 = _boundary_errors(robust_avoid.X, len(robots), rng)
    qr0 = omnilpv.Circle().initial_reference_state()
    batch = omnilpv.simulate_batch(
        robust_avoid,
        omnilpv.Circle(),
        initial_states=qr0 - e0,
        params=robots,
        duration=4.0,
        rate=1000.0,
        record_rate=100.0,
    )
    assert np.all(batch.status == 0)
    e = batch.qr - batch.q
    V = np.einsum("rki,ij,rkj->rk", e, np.linalg.inv(robust_avoid.X), e)
    gamma, alpha = robust_avoid.extra["saturation"]["certificate"]["attraction_level"], robust["alpha"]
    envelope = gamma + (1.0 - gamma) * np.exp(-alpha * batch.t_recorded)
    assert np.all(V <= envelope + 1e-3)  # a little room for the sampled loop (1 ms holds)
    late = batch.t_recorded >= robust["promise"]["time_T_s"]
    assert np.all(V[:, late] <= robust["promise"]["level_F"])
    assert np.all(batch.metrics["time_in_saturation_s"] == 0.0)


def _with(design: omnilpv.Design, **robust_changes) -> omnilpv.Design:
    """The design with its robust section's claims changed (the checksum would follow them)."""
    info = {k: v for k, v in design.extra["saturation"].items() if k != "certificate"}
    robust = {**info["uncertainty"], **robust_changes}
    return dataclasses.replace(design, extra={"saturation": {**info, "uncertainty": robust}})


@pytest.mark.parametrize(
    "change,match",
    [
        (lambda r: {"Q": (0.5 * np.asarray(r["Q"])).tolist()}, "mismatch"),
        # T and F follow from the attraction level (V' <= -alpha (V - gamma)): each claim is refused by name
        (lambda r: {"promise": {**r["promise"], "time_T_s": 0.5 * r["promise"]["time_T_s"]}}, "promise.time_T_s"),
        (lambda r: {"promise": {**r["promise"], "level_F": 0.9 * r["promise"]["attraction_level"]}}, "promise.level_F"),
        # a wider box: its coefficient box and mismatch are not those the file states
        (lambda r: {"widths": {"M": 0.1, "Cw": 0.1, "J": 0.3}}, "coefficient_box|mismatch|no robust promise"),
        (lambda r: {"alpha": 3.0}, "refused|no robust promise"),
    ],
)
def test_edited_robust_claims_are_refused(robust_avoid, change, match):
    edited = _with(robust_avoid, **change(robust_avoid.extra["saturation"]["uncertainty"]))
    with pytest.raises(CertificateError, match=match):
        certify_saturation(edited)


@pytest.mark.parametrize(
    "widths,match", [({"mass": 0.1}, "unknown parameter"), ({"M": 0.0}, "no width"), ({"M": 1.2}, r"\[0, 1\)")]
)
def test_bad_uncertainty_is_refused_by_name(widths, match):
    with pytest.raises(ConfigError, match=match):
        saturation_design(uncertainty=widths)


# -- the generic LMIs on a toy plant ------------------------------------------------------------------------


def _toy_system() -> UncertainSwitchingSystem:
    """A damped double integrator with one input, its damping and input gain unknown (+-20 %)."""
    A = np.array([[[0.0, 1.0], [0.0, -0.5]]])
    B = np.array([[[0.0], [1.0]]])
    dA = np.array([[[0.0, 0.0], [0.0, d]] for d in (-0.1, 0.1) for _ in (0, 1)])
    T = np.array([np.diag([1.0, g]) for _ in (0, 1) for g in (0.8, 1.2)])
    return UncertainSwitchingSystem((UncertainRegion(A, B, dA, T),))


def test_saturation_allowing_lmis_on_a_toy_plant_hold_in_simulation():
    """The solver's gamma is recomputed from the numbers; a saturated plant of the box with a constant
    disturbance inside the bound, from the boundary of E, stays under the promised envelope."""
    system = _toy_system()
    Q = np.diag([0.0, 0.05**2])
    alpha, h = 1.0, np.array([1.0])
    sol = synthesize_robust_saturated(system, alpha=alpha, headroom=h, disturbance_bound=Q)
    K, G, S, X = sol.gains[0][0], sol.aux_gains[0][0], sol.S[0], sol.X
    reg = system.regions[0]
    closed = np.array([reg.A[0] + dA + T @ reg.B[0] @ K for dA, T in zip(reg.dA, reg.T, strict=False)])
    inputs = np.array([T @ reg.B[0] for T in reg.T])
    blocks = sector_blocks(closed, inputs, X, np.repeat((G @ X)[None], 4, axis=0), np.repeat(S[None], 4, axis=0), alpha)
    assert sector_attraction_level(blocks, Q, alpha) == pytest.approx(sol.gamma, rel=1e-4)
    assert sol.gamma < 1.0 and np.all(S > 0)
    limited = K - G  # the sector's region holds on E
    assert (limited @ X @ limited.T).item() <= h[0] ** 2 * (1 + 1e-7)
    # the worst corner (least damping, least input gain), pushed by the largest constant disturbance
    A_true, b_true, w = reg.A[0] + reg.dA[1], reg.T[0] @ reg.B[0], np.array([0.0, 0.05])
    X_inv = np.linalg.inv(X)
    saturated = False
    for x0 in _boundary_errors(X, 4, np.random.default_rng(3)):
        x, dt = x0.copy(), 1e-3
        for k in range(int(6.0 / dt)):
            v = K @ x
            saturated |= bool(abs(v[0]) > h[0])
            x = x + dt * (A_true @ x + b_true @ np.clip(v, -h, h) + w)  # explicit Euler, 1 ms
            bound = sol.gamma + (1.0 - sol.gamma) * math.exp(-alpha * (k + 1) * dt)
            assert x @ X_inv @ x <= bound + 1e-3
    assert saturated  # the test exercises the dead-zone, not only the linear loop


# -- the campaign's rows against the promise ----------------------------------------------------------------


def test_campaign_rows_say_which_runs_the_certificate_covers(robust_avoid):
    """Eight runs: robots of M, Cw at +-10 % (in the box) or +-30 % (a planted breach of the box: a run
    there is not covered), started near the path, 200 Hz and 1 kHz, no noise. Every covered run keeps
    the promise; coverage follows the box exactly."""
    qr0 = omnilpv.Circle().initial_reference_state()
    spec = CampaignSpec.from_dict(
        {
            "seed": 5,
            "runs": 8,
            "chunk_size": 8,
            "duration": 4.0,
            "uncertainty": {"levels": [0.1, 0.3], "parameters": ["M", "Cw"]},
            "initial_state": {"mean": qr0.tolist(), "spread": [0.03, 0.0, 0.03, 0.0, 0.03, 0.0]},
            "rates": {"values": [200.0, 1000.0]},
        }
    )
    rows = run_chunk(spec, robust_avoid, 0)
    box = robust_avoid.extra["saturation"]["uncertainty"]["widths"]
    for r in rows:
        inside = all(abs(r[f"factor_{k}"] - 1.0) <= w for k, w in box.items())
        assert r["cert_in_box"] == inside
        assert r["cert_covered"] == (inside and r["cert_in_E"] and r["cert_rate_ok"] and r["cert_on_path"])
        if r["cert_covered"]:
            assert not r["cert_left"] and r["cert_max_V"] <= 1.0
    assert any(r["cert_covered"] for r in rows) and any(not r["cert_in_box"] for r in rows)
    cols = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    summary = summarize_certificate(cols)
    assert summary["runs_covered"] == sum(r["cert_covered"] for r in rows) and summary["covered_broken"] == 0
    assert summary["uncovered"]["outside_box"] == sum(not r["cert_in_box"] for r in rows)


def test_summary_counts_and_lists_covered_runs_that_broke_the_promise():
    """Planted rows: a covered run that left F (counted, listed with its seed), an uncovered one that
    left (not counted as a breach), and covered ones that kept it."""
    cols = {
        "run": np.arange(4),
        "seed": np.full(4, 11),
        "noise_seed": np.arange(4) + 100,
        "noise_level": np.array([0.0, 1.0, 0.0, 0.0]),
        "cert_on_path": np.ones(4, bool),
        "cert_covered": np.array([True, True, False, True]),
        "cert_left": np.array([False, True, True, False]),
        "cert_in_box": np.array([True, True, False, True]),
        "cert_in_E": np.ones(4, bool),
        "cert_rate_ok": np.ones(4, bool),
        "cert_max_V": np.array([0.5, 0.9, 3.0, 0.4]),
        "cert_max_V_after_T": np.array([0.2, 0.6, 2.0, 0.1]),
        "fault_wheel": np.full(4, -1),
        "delay_samples": np.zeros(4, int),
    }
    s = summarize_certificate(cols)
    assert s["runs_covered"] == 3 and s["covered_broken"] == 1 and s["covered_noise_free_broken"] == 0
    assert s["broken_runs"] == [
        {"run": 1, "seed": 11, "noise_seed": 101, "noise_level": 1.0, "max_V": 0.9, "max_V_after_T": 0.6}
    ]
    assert s["left_uncovered"] == 1 and s["uncovered"]["outside_box"] == 1


def test_promise_violations_catch_a_late_exit_and_a_diverged_run(paper_design):
    """With X = I, V = |e|^2: a run inside F after T keeps the promise; one that leaves F after T, one
    that leaves E before T, and one that turns NaN break it."""
    promise = CertifiedPromise(
        X=np.eye(2),
        lower=np.zeros(8),
        upper=np.ones(8),
        u_max=12.0,
        level_E=1.0,
        level_F=0.25,
        time_T_s=1.0,
        min_rate_hz=10.0,
        source="test",
        trajectory={"kind": "circle"},
        duration_s=5.0,
    )
    t = np.array([0.0, 0.5, 1.0, 1.5])
    radius = np.array(
        [
            [0.9, 0.6, 0.4, 0.3],  # kept: |e|^2 = 0.16, 0.09 from T on
            [0.9, 0.6, 0.4, 0.6],  # back out of F after T
            [0.9, 1.1, 0.4, 0.3],  # out of E before T
            [0.9, 0.6, np.nan, 0.3],
        ]
    )  # diverged
    errors = np.stack([radius, np.zeros_like(radius)], axis=-1)
    found = promise_violations(promise, t, errors)
    assert found["left"].tolist() == [False, True, True, True]
    np.testing.assert_allclose(found["V0"], 0.81)
    assert promise_of(paper_design) is None  # the nominal design promises nothing for other robots


# -- robot-size boxes and the allow mode on the robot (slow) -------------------------------------------------


@pytest.mark.slow
def test_robust_allow_design_on_the_robot_keeps_its_promise_from_E(rng):
    """``allow`` on M, Cw +-10 %: the sector condition at every vertex; corner robots from the boundary of
    E stay under the envelope, and the design survives a save and load."""
    d = saturation_design(mode="allow", uncertainty=SMALL_BOX)
    robust = d.extra["saturation"]["uncertainty"]
    assert "may saturate" in robust["promise"]["statement"]
    box = ParameterUncertainty(d.params, robust["widths"])
    robots = [box.robot(f) for f in box._corner_factors() for _ in range(3)]
    qr0 = omnilpv.Circle().initial_reference_state()
    batch = omnilpv.simulate_batch(
        d,
        omnilpv.Circle(),
        initial_states=qr0 - _boundary_errors(d.X, len(robots), rng),
        params=robots,
        duration=4.0,
        rate=1000.0,
        record_rate=100.0,
    )
    e = batch.qr - batch.q
    V = np.einsum("rki,ij,rkj->rk", e, np.linalg.inv(d.X), e)
    gamma = d.extra["saturation"]["certificate"]["attraction_level"]
    assert np.all(V <= gamma + (1 - gamma) * np.exp(-robust["alpha"] * batch.t_recorded) + 1e-3)
    loaded = omnilpv.Design.from_dict(d.to_dict())
    assert loaded.extra["saturation"]["certificate"]["attraction_level"] == pytest.approx(gamma, rel=1e-12)


@pytest.mark.slow
def test_robot_size_box_has_a_promise():
    """The eight poorly known parameters (M, J and the frictions) at +-10 %: a promise with F inside E."""
    widths = {k: 0.1 for k in ("M", "J", "Bv", "Bvn", "Bw", "Cv", "Cvn", "Cw")}
    d = saturation_design(mode="avoid", uncertainty=widths)
    pr = d.extra["saturation"]["uncertainty"]["promise"]
    assert pr["level_F"] < 1.0 and pr["E"]["x_m"] > pr["F"]["x_m"]
    assert promise_of(d).covers_robot(ParameterUncertainty(d.params, widths).robot(np.full(8, 1.1)))
