"""Robust designs of a base of its own: the factor model of the uncertainty box, its vertices, the feedforward's
mismatch, and the promise kept by robots of the box.

The references are independent of the construction under test: each robot of the box is built from its Table 1
parameters and its own model (:func:`omnilpv.robot.model.base_model`, :func:`omnilpv.robot.dynamics`), never from
the factors the vertices and the mismatch are built from (docs/theory/wheel-layouts.md, "Robust designs of a base").
"""

from __future__ import annotations

import ast
import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from test_design_file_attacks import rebuild_checksum

import omnilpv
from omnilpv.control.design import box_spin, make_partition, scheduling_box
from omnilpv.control.robust_design import (
    STICKING,
    certify_uncertainty,
    check_vertex_cover,
    feedforward_samples,
    mismatch_use,
    robust_system,
)
from omnilpv.control.robust_saturation import promise_of
from omnilpv.control.saturation import saturation_design
from omnilpv.errors import CertificateError, ConfigError, InfeasibleDesignError
from omnilpv.robot import dynamics
from omnilpv.robot.base_uncertainty import (
    BASE_UNCERTAIN_PARAMETERS,
    base_factors,
    base_mismatch_directions,
    base_parts,
    factors_between,
    in_hull,
)
from omnilpv.robot.errormodel import (
    ParameterUncertainty,
    base_true_error_matrices,
    base_uncertain_system,
    base_vertex_weights,
    lpv_coordinates,
    lpv_input_matrix,
)
from omnilpv.robot.model import base_model, coulomb_sign
from omnilpv.studies.experiment import Experiment

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: Every parameter a base's box takes, each with its own width.
ALL_WIDTHS = {k: 0.02 + 0.01 * j for j, k in enumerate(BASE_UNCERTAIN_PARAMETERS)}
#: Inertias alone: each corner of the parameter box is a corner of the factor box (g_M = 1 / f_M, g_J = 1 / f_J).
INERTIAS = {"M": 0.1, "J": 0.15}
#: The example's circle with its heading turned by 0.5 rad (as in test_base_saturation): on the example's own heading
#: the front velocity stays at zero, where the Coulomb sign flips within a sample and the plant's friction is not the
#: one the sampled controller cancelled; the promise is the continuous-time loop's.
CIRCLE = omnilpv.Circle(radius=1.0, period=20.0, heading_offset=0.5)


@pytest.fixture(scope="module")
def examples():
    found = {name: Experiment.from_toml(EXAMPLES / f"{name}.toml") for name in ("three_wheel", "robocup", "mecanum")}
    # RoboCup turned by 20 degrees on its body: the translation damping gets an off-diagonal entry (P01), which
    # the examples' axis-aligned layouts leave at zero
    robocup = found["robocup"]
    turned = dataclasses.replace(robocup.params, layout=robocup.params.layout.rotated(20.0))
    found["robocup_turned"] = dataclasses.replace(robocup, params=turned)
    return found


def _with_own_wheel_motor(params):
    """The base with wheel 0 given a motor of its own (its ``Kt`` and ``R``), which the box must scale too."""
    wheels = list(params.layout.wheels)
    wheels[0] = dataclasses.replace(wheels[0], Kt=1.2 * params.Kt, R=0.9 * params.R)
    return dataclasses.replace(params, layout=type(params.layout)(tuple(wheels)))


@pytest.mark.parametrize("name", ["three_wheel", "robocup", "mecanum", "robocup_turned"])
def test_factor_model_is_the_model_of_each_robot_of_the_box(examples, name):
    """``dP``, the input scalings and ``dK`` from the ten factors equal the differences of the robots' own models,
    and ``Bb`` of every robot is ``diag(lambda, lambda, lambda3)`` times the nominal one (one motor factor for all
    wheels, also a wheel with a motor of its own)."""
    for params in (examples[name].params, _with_own_wheel_motor(examples[name].params)):
        box = ParameterUncertainty(params, ALL_WIDTHS)
        parts, nominal = base_parts(params), base_model(params)
        for f in box.sample_factors(40, seed=3, max_corners=16):
            true = base_model(box.robot(f))
            d = parts.deviations(box.factor_samples(f[None])[0])
            dP = true.P - nominal.P
            scale = np.max(np.abs(nominal.P))
            np.testing.assert_allclose(
                d[:8], dP[[0, 0, 1, 0, 1, 2, 2, 2], [0, 1, 1, 2, 2, 0, 1, 2]], atol=1e-12 * scale
            )
            np.testing.assert_allclose(dP[1, 0], dP[0, 1], atol=1e-12 * scale)  # the translation block stays symmetric
            S = np.diag([1.0 + d[8], 1.0 + d[8], 1.0 + d[9]])
            np.testing.assert_allclose(true.Bb, S @ nominal.Bb, atol=1e-12 * np.max(np.abs(nominal.Bb)))
            np.testing.assert_allclose(true.K - nominal.K, d[10:], atol=1e-12 * np.max(np.abs(nominal.K)))


@pytest.mark.parametrize("name", ["three_wheel", "robocup", "robocup_turned"])
@pytest.mark.parametrize("structure", ["rigid", "paper"])
def test_vertices_give_the_true_error_model_at_every_heading(examples, name, structure, rng):
    """At a robot on a corner of the box, the vertex combination that gives the nominal ``A(theta)`` gives the
    robot's own ``A`` (the mismatch turns with the heading as the box's coordinates do), and ``T_u B(theta)`` is its
    ``B``: exact, not a cover. RoboCup's unequal angles couple translation and rotation; the paper's structure has
    ``omega`` in its box."""
    params = dataclasses.replace(examples[name].params, structure=structure)
    box_u = ParameterUncertainty(params, INERTIAS)
    nominal = base_model(params)
    box = scheduling_box(params)
    part = make_partition("symmetric", params)
    system = base_uncertain_system(base_parts(params), box, part, box_u)
    axes = list(lpv_coordinates(nominal))
    corner_factors = box_u.factor_samples(box_u.sample_factors(4, seed=0))  # the 4 corners
    u_of = {}
    matrix = np.array([True] * 7 + [False] * 3)
    for u, T_u in enumerate(system.regions[0].T):
        for c, f in enumerate(corner_factors):
            if np.isclose(T_u[1, 1], f[1] * f[2]) and np.isclose(T_u[5, 5], f[1] * f[3]):
                u_of[c] = u
    assert sorted(u_of) == [0, 1, 2, 3] and matrix.sum() == 7
    for c, f in enumerate(box_u.sample_factors(4, seed=0)):
        true = base_model(box_u.robot(f))
        q = np.zeros((12, 6))
        q[:, 4] = rng.uniform(0.0, 2.0 * np.pi, 12)
        q[:, 5] = rng.uniform(-0.9, 0.9, 12) * box_spin(params, box)
        A, B, th = base_true_error_matrices(q, nominal, true)
        gamma = box.coordinates(th[:, axes])
        for k in range(len(q)):
            reg = system.regions[part.regions_of(q[k : k + 1, 4])[0]]
            u = u_of[c]
            combined = np.einsum("i,ijk->jk", gamma[k], reg.A + reg.dA[:, u])
            np.testing.assert_allclose(combined, A[k], atol=1e-12 * np.max(np.abs(reg.A)))
            B_nominal = lpv_input_matrix(np.sin(q[k, 4]), np.cos(q[k, 4]), nominal)
            np.testing.assert_allclose(reg.T[u] @ B_nominal, B[k], atol=1e-12 * np.max(np.abs(B_nominal)))


@pytest.mark.parametrize("name", ["three_wheel", "robocup", "robocup_turned"])
@pytest.mark.parametrize("structure", ["rigid", "paper"])
def test_mismatch_is_the_error_dynamics_of_a_robot_on_its_path(examples, name, structure, rng):
    """A robot of the box on the path (its state the reference's), driven by the nominal feedforward: its error
    changes at ``e_v' = ddp - a_true(q, u^r)`` (:func:`omnilpv.robot.dynamics`), which must be ``-G d``."""
    params = dataclasses.replace(examples[name].params, structure=structure)
    box_u = ParameterUncertainty(params, ALL_WIDTHS)
    parts = base_parts(params)
    circle = CIRCLE  # its heading turned by 0.5 rad: both body velocities move (on the examples' own, the front one
    # stays at zero), so every entry of dP acts
    t = rng.uniform(0.0, 20.0, 16)
    p, dp, ddp = circle.evaluate(t)
    for f in box_u.sample_factors(6, seed=7, max_corners=3):
        robot = box_u.robot(f)
        d = parts.deviations(box_u.factor_samples(f[None])[0])
        for k in range(t.size):
            theta = p[2, k]
            q = np.array([p[0, k], dp[0, k], p[1, k], dp[1, k], theta, dp[2, k]])
            ur = parts.model.feedforward(q, dp[:, k], ddp[:, k])
            acc = dynamics(robot, q, ur)[[1, 3, 5]]
            nu = np.array(
                [
                    np.cos(theta) * dp[0, k] + np.sin(theta) * dp[1, k],
                    -np.sin(theta) * dp[0, k] + np.cos(theta) * dp[1, k],
                ]
            )
            signs = coulomb_sign(np.array([nu[0], nu[1], dp[2, k]]))  # the model's signs
            G = base_mismatch_directions(
                parts.model, np.array([theta]), np.array([dp[2, k]]), signs[None], dp[:, k][None], ddp[:, k][None]
            )[0]
            np.testing.assert_allclose(-G @ d, ddp[:, k] - acc, atol=1e-10 * (1.0 + np.max(np.abs(acc))))


@pytest.fixture(scope="module")
def robust(examples):
    exp = dataclasses.replace(examples["three_wheel"], trajectory=CIRCLE)
    return exp, omnilpv.design(exp.params, sigma=exp.sigma, trajectory=CIRCLE, uncertainty=INERTIAS)


def test_robust_design_of_a_base_states_its_promise(robust):
    _, d = robust
    info = d.extra["uncertainty"]
    pr = info["promise"]
    assert d.certificate.passed and info["certificate"]["passed"] and d.objective == "robust_invariant_set"
    assert 0 < pr["attraction_level"] < pr["level_F"] < 1.0 and pr["time_T_s"] > 0
    assert len(pr["headroom_V"]) == 3 and d.gains.shape[2] == 3
    assert info["coefficient_box"]["names"][:4] == ["f_e", "f_u", "g_M", "g_J"]
    # g_M = 1 / f_M over M +-10 %: [1 / 1.1, 1 / 0.9]
    np.testing.assert_allclose(
        [info["coefficient_box"]["lower"][2], info["coefficient_box"]["upper"][2]], [1 / 1.1, 1 / 0.9]
    )
    assert (
        info["certificate"]["n_robots"] == 2000
        and info["certificate"]["sampled_attraction_level"] <= (pr["attraction_level"])
    )


def test_robust_design_of_a_base_is_rechecked_on_load(robust, tmp_path):
    _, d = robust
    loaded = omnilpv.Design.load(d.save(tmp_path / "robust.json"))
    assert loaded.extra["uncertainty"]["certificate"]["passed"]
    np.testing.assert_array_equal(loaded.gains, d.gains)


def test_a_base_file_whose_words_predate_the_caveat_loads_and_gets_them(robust):
    """A robust base design written before its promise's words said what they do not cover loads, and the words it
    gets are the full ones; other words are refused as an edit."""
    _, d = robust
    doc = d.to_dict()
    words = doc["uncertainty"]["promise"]["statement"]
    doc["uncertainty"]["promise"]["statement"] = words.removesuffix(STICKING)
    loaded = omnilpv.Design.from_dict(rebuild_checksum(doc))
    assert loaded.extra["uncertainty"]["promise"]["statement"] == words
    doc["uncertainty"]["promise"]["statement"] = words.replace("enters", "never leaves")
    with pytest.raises(CertificateError, match="statement is not the promise's numbers in words"):
        omnilpv.Design.from_dict(rebuild_checksum(doc))


@pytest.mark.parametrize("edit", ["short_T", "small_Q", "wider_box"])
def test_the_checker_refuses_a_base_promise_that_does_not_follow(robust, edit):
    _, d = robust
    info = json.loads(json.dumps(d.extra["uncertainty"]))
    if edit == "short_T":
        info["promise"]["time_T_s"] *= 0.5
    elif edit == "small_Q":
        info["Q"] = (0.5 * np.asarray(info["Q"])).tolist()
    else:
        info["widths"] = {k: 3 * v for k, v in info["widths"].items()}
    tampered = dataclasses.replace(d, extra={"uncertainty": info})
    with pytest.raises(CertificateError):
        certify_uncertainty(tampered)


def test_q_is_the_mismatch_a_heavier_robot_makes_on_the_circle(robust):
    """With ``M`` and ``J`` alone, a robot of the box follows the nominal feedforward with its own mass: its
    translational mismatch is ``-(g_M - 1) p_d''`` (every force scales with ``g_M``) and its rotational one is ``-(g_J
    - 1) omega_d'``, zero on a circle turning at a constant rate. So ``Q``'s translational entries are ``((1 / 0.9 - 1)
    R (2 pi / T)^2)^2`` and its rotational one the floor, ``(1e-4)^2``; a box half as wide uses ``((1 / 0.95 - 1) /
    (1 / 0.9 - 1))^2`` of it."""
    exp, d = robust
    info = d.extra["uncertainty"]
    Q = np.asarray(info["Q"])
    r_xy = (1 / 0.9 - 1) * 1.0 * (2 * np.pi / 20.0) ** 2
    np.testing.assert_allclose(np.diag(Q)[[1, 3, 5]], [r_xy**2, r_xy**2, 1e-8], rtol=1e-9)
    samples = feedforward_samples(exp.trajectory, duration=info["duration_s"])
    spreads = {"heading_spread": info["heading_spread_rad"], "omega_spread": info["omega_spread_rad_s"]}
    half = mismatch_use(samples, d.model, ParameterUncertainty(d.params, {"M": 0.05, "J": 0.075}), Q, **spreads)
    assert half == pytest.approx(((1 / 0.95 - 1) / (1 / 0.9 - 1)) ** 2, rel=1e-6)


def test_a_box_of_j_alone_has_the_floor_for_its_mismatch(examples):
    """``J`` alone leaves no mismatch on a circle turning at a constant rate (above): the bound is the floor, the
    LMIs stay bounded, and the promise's words say what it does not cover."""
    exp = examples["three_wheel"]
    d = omnilpv.design(exp.params, sigma=exp.sigma, trajectory=CIRCLE, uncertainty={"J": 0.15})
    info = d.extra["uncertainty"]
    np.testing.assert_allclose(np.diag(info["Q"])[[1, 3, 5]], [1e-8, 1e-8, 1e-8], rtol=1e-9)
    assert info["promise"]["statement"].endswith(STICKING) and info["promise"]["level_F"] < 1e-6


@pytest.mark.parametrize("widths", [{"Bv": 0.3, "M": 0.1}, ALL_WIDTHS])
def test_an_isotropic_base_covers_its_turning_mismatch_with_the_square(examples, widths, rng):
    """Three wheels at 120 degrees with ``Bvn = Bv`` are isotropic but for rounding (their ``th1`` axis is 1e-15 of the
    damping wide, too narrow to tell the heading by), and a box with ``Bv`` apart from ``Bvn`` is not.
    ``(cos 2 theta, sin 2 theta)`` is then covered by the square, four vertices for each corner of the factor box: at
    robots inside the box, at random headings, the vertices' weights are a convex combination that gives each robot's
    own ``A`` and ``B``."""
    params = dataclasses.replace(examples["three_wheel"].params, Bvn=examples["three_wheel"].params.Bv)
    nominal, parts = base_model(params), base_parts(params)
    P = nominal.P
    assert np.hypot(P[0, 0] - P[1, 1], P[0, 1]) <= 1e-12 * abs(P[0, 0])
    box_u = ParameterUncertainty(params, widths)
    box = scheduling_box(params)
    system = base_uncertain_system(parts, box, make_partition("symmetric", params), box_u)
    region = system.regions[0]
    corners = np.prod([2 if hi > lo else 1 for lo, hi in zip(box_u.lower[:7], box_u.upper[:7], strict=True)])
    assert region.n_uncertain == 4 * corners
    for f in box_u.sample_factors(6, seed=4, max_corners=2):
        q = np.zeros((5, 6))
        q[:, 4] = rng.uniform(0.0, 2.0 * np.pi, 5)
        A, B, th = base_true_error_matrices(q, nominal, base_model(box_u.robot(f)))
        mu = base_vertex_weights(parts, box_u, np.tile(box_u.factor_samples(f[None])[0], (5, 1)), q[:, 4])
        assert mu.shape[1] == region.n_uncertain and np.all(mu >= -1e-15)
        np.testing.assert_allclose(mu.sum(axis=1), 1.0, rtol=1e-12)
        alpha = box.coordinates(th[:, list(lpv_coordinates(nominal))])
        combined = np.einsum("pi,ijk->pjk", alpha, region.A) + np.einsum("pi,pu,iujk->pjk", alpha, mu, region.dA)
        np.testing.assert_allclose(combined, A, atol=1e-12 * np.max(np.abs(A)))
        B0 = lpv_input_matrix(np.sin(q[:, 4]), np.cos(q[:, 4]), nominal)
        np.testing.assert_allclose(np.einsum("pu,ujk,pkm->pjm", mu, region.T, B0), B, atol=1e-12 * np.max(np.abs(B)))


def test_the_certificate_refuses_vertices_that_miss_robots_of_the_box(robust):
    """The check that rebuilds robots of the box from their parameters refuses the vertices of a box half as wide."""
    _, d = robust
    box_u = ParameterUncertainty(d.params, INERTIAS)
    narrow = ParameterUncertainty(d.params, {"M": 0.05, "J": 0.075})
    assert (
        check_vertex_cover(
            d.params, box_u, robust_system(d.params, d.box, d.partition, box_u), d.box, omega_max=1.0, seed=0, where="x"
        )
        <= 1e-9
    )
    with pytest.raises(CertificateError, match="do not hold the robots of the box"):
        check_vertex_cover(
            d.params,
            box_u,
            robust_system(d.params, d.box, d.partition, narrow),
            d.box,
            omega_max=1.0,
            seed=0,
            where="x",
        )


def _keeps_promise(d, traj, plant, e0, *, duration):
    """Run ``plant`` from error ``e0`` and check the promise: ``V(t)`` under ``gamma + (V0 - gamma) e^(-alpha t)``
    (2 % for the sampled hold), inside ``F`` from ``T`` on (when it started in ``E``), and no wheel saturated (but
    where the design lets them: ``mode="allow"``)."""
    pr = promise_section(d)["promise"]
    P = np.linalg.inv(d.X)
    run = omnilpv.simulate(
        d, traj, duration=duration, rate=1000.0, plant=plant, initial_state=traj.initial_reference_state() - e0
    )
    V = np.einsum("ti,ij,tj->t", run.errors, P, run.errors)
    gamma = pr["attraction_level"]
    bound = gamma + (V[0] - gamma) * np.exp(-pr["alpha"] * run.t)
    assert np.all(V <= bound * 1.02 + 1e-6)
    assert np.all(V[run.t >= pr["time_T_s"]] <= pr["level_F"])
    assert d.objective == "robust_saturation_allow" or not np.any(run.saturated)
    return run


def promise_section(d):
    """The section that holds a robust design's promise: its own, or its saturation section's."""
    return d.extra["uncertainty"] if "uncertainty" in d.extra else d.extra["saturation"]["uncertainty"]


def _robots_of_the_box_keep_the_promise(d, rng, *, fraction, n):
    """``n`` robots of the box (corners first), each from a random error ``fraction`` of the way to the boundary of
    ``E``, each checked by :func:`_keeps_promise` for 1.5 ``T``; returns the runs."""
    pr = promise_section(d)["promise"]
    box = ParameterUncertainty(d.params, promise_section(d)["widths"])
    L = np.linalg.cholesky(d.X)
    runs = []
    for f in box.sample_factors(n, seed=11, max_corners=2):
        z = rng.normal(size=6)
        e0 = fraction * L @ (z / np.linalg.norm(z))
        runs.append(_keeps_promise(d, CIRCLE, box.robot(f), e0, duration=1.5 * pr["time_T_s"]))
    return runs


def test_robots_without_coulomb_friction_keep_the_promise_from_the_boundary_of_E(examples, rng):
    """Closed-loop runs of robots of the box (corners and inside), each built from its parameters, from errors on
    the boundary of ``E``: ``V(t)`` stays under ``gamma + (1 - gamma) e^(-alpha t)``, enters ``F`` by ``T`` and
    stays, and no wheel saturates. Without Coulomb friction the error model is exact at every state; with it, a
    velocity that reaches zero can stick there (next test)."""
    exp = examples["three_wheel"]
    params = dataclasses.replace(exp.params, Cv=0.0, Cvn=0.0, Cw=0.0)
    d = omnilpv.design(params, sigma=exp.sigma, trajectory=CIRCLE, uncertainty=INERTIAS)
    _robots_of_the_box_keep_the_promise(d, rng, fraction=0.999, n=3)


def _keep_their_signs(run):
    """Whether the robot's body velocities (front, normal, rotation) keep their signs all run long."""
    theta, vx, vy, omega = run.q[:, 4], run.q[:, 1], run.q[:, 3], run.q[:, 5]
    body = np.stack([np.cos(theta) * vx + np.sin(theta) * vy, -np.sin(theta) * vx + np.cos(theta) * vy, omega])
    return bool(np.all(np.sign(body) == np.sign(body[:, :1])))


def test_robots_with_coulomb_friction_keep_the_promise_while_their_velocities_keep_their_signs(robust, rng):
    """With Coulomb friction the error model is exact while the robot's friction is the one the reference model
    cancels. A velocity that reaches zero can stop there and stick, held by the plant's friction, which the promise
    does not cover (docs/theory/wheel-layouts.md; on the robust saturation-avoiding design, from a tenth of the way
    to the boundary of ``E``, the front velocity of a corner robot stuck for 43 ms and ``V`` then ran 28 % above its
    bound). From errors 2 % of the way, whose velocity errors stay below the path's body velocities, the signs are
    kept (checked) and the promise holds."""
    _, d = robust
    for run in _robots_of_the_box_keep_the_promise(d, rng, fraction=0.02, n=3):
        assert _keep_their_signs(run)


@pytest.mark.parametrize(
    "widths, match",
    [
        ({"d": 0.1}, r"'d' cannot be uncertain on a base of its own.*wheel list"),
        ({"A11": 0.1}, r"'A11' cannot be uncertain on a base of its own.*paper's ring"),
        ({"M": 1.5}, r"uncertainty\.M \(relative half-width\) must be in \[0, 1\)"),
    ],
)
def test_bad_uncertainty_of_a_base_names_the_field(examples, widths, match):
    with pytest.raises(ConfigError, match=match):
        omnilpv.design(examples["three_wheel"].params, uncertainty=widths)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["robocup", "mecanum"])
def test_robust_designs_of_the_other_examples_keep_their_promise(examples, name, rng, tmp_path):
    exp = dataclasses.replace(examples[name], trajectory=CIRCLE)
    d = omnilpv.design(exp.params, sigma=exp.sigma, trajectory=CIRCLE, uncertainty=INERTIAS)
    assert omnilpv.Design.load(d.save(tmp_path / "d.json")).extra["uncertainty"]["certificate"]["passed"]
    assert all(map(_keep_their_signs, _robots_of_the_box_keep_the_promise(d, rng, fraction=0.02, n=2)))


@pytest.mark.parametrize("mode", ["avoid", pytest.param("allow", marks=pytest.mark.slow)])
def test_robust_saturation_aware_designs_of_a_base_keep_their_promise(examples, mode, rng, tmp_path):
    """``saturation_design(uncertainty=...)`` on three wheels: certified on design and on load, a promise that covers
    the robots of the box (and no other), kept by robots of the box (with Coulomb friction, from a tenth of ``E``)."""
    exp = examples["three_wheel"]
    d = saturation_design(exp.params, CIRCLE, mode=mode, sigma=exp.sigma, uncertainty=INERTIAS)
    assert d.objective == f"robust_saturation_{mode}" and d.certificate.passed
    loaded = omnilpv.Design.load(d.save(tmp_path / "d.json"))
    np.testing.assert_array_equal(loaded.gains, d.gains)
    promise = promise_of(loaded)
    box = ParameterUncertainty(d.params, INERTIAS)
    assert all(promise.covers_robot(box.robot(f)) for f in box.sample_factors(6, seed=2))
    assert not promise.covers_robot(dataclasses.replace(d.params, M=1.2 * d.params.M))
    assert not promise.covers_robot(dataclasses.replace(d.params, structure="paper"))
    assert all(map(_keep_their_signs, _robots_of_the_box_keep_the_promise(d, rng, fraction=0.02, n=2)))


def test_factors_between_two_robots_are_the_box_coordinates(examples):
    """The factors that turn the nominal base into another: from the parameters (``g_M = M0 / M``, ``f_u = k_u /
    k_u0``, ...), and none where no factors do (one wheel's motor alone, another geometry, a friction from zero)."""
    params = examples["three_wheel"].params
    np.testing.assert_allclose(factors_between(params, params), np.ones(10))
    heavier = dataclasses.replace(params, M=1.1 * params.M, Kt=0.9 * params.Kt, Bw=2.0 * params.Bw)
    expected = base_factors({"M": 1.1, "Kt": 0.9, "Bw": 2.0})
    np.testing.assert_allclose(factors_between(params, heavier), expected, rtol=1e-12)
    assert expected[0] == pytest.approx(0.81) and expected[1] == pytest.approx(0.9) and expected[2] == 1 / 1.1
    assert factors_between(params, _with_own_wheel_motor(params)) is None
    assert factors_between(params, dataclasses.replace(params, layout=params.layout.rotated(10.0))) is None
    frictionless = dataclasses.replace(params, Cw=0.0)
    assert factors_between(frictionless, params) is None


def test_in_hull_is_the_convex_hull():
    square = np.array(list(itertools.product((-1.0, 1.0), repeat=2)))
    assert in_hull(square, np.array([[0.0, 0.0], [1.0, 1.0], [0.5, -0.99]]))
    assert not in_hull(square, np.array([[0.0, 0.0], [1.01, 0.0]]))
    assert not in_hull(square[:3], np.array([[0.9, 0.9]]))  # the triangle leaves the corner (1, 1) out


@pytest.mark.slow
def test_too_much_uncertainty_on_a_base_names_a_box_that_has_a_promise(examples):
    """The box the refusal names is one a design then holds a promise for (its corners lie in the hull of the shrunk
    vertices that had one)."""
    exp = examples["three_wheel"]
    with pytest.raises(InfeasibleDesignError, match="hull of the uncertainty vertices shrunk by") as info:
        omnilpv.design(exp.params, sigma=exp.sigma, trajectory=CIRCLE, uncertainty={"Kt": 0.6, "M": 0.6})
    named = ast.literal_eval(str(info.value).rsplit("scaled by ", 1)[1].split(": ", 1)[1])
    assert set(named) == {"Kt", "M"} and 0 < named["M"] < 0.6
    d = omnilpv.design(exp.params, sigma=exp.sigma, trajectory=CIRCLE, uncertainty=named)
    assert d.extra["uncertainty"]["promise"]["level_F"] < 1.0
