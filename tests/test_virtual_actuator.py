"""Virtual actuators: exact hiding where the rank allows, certified M(vartheta), refused when tampered."""

from __future__ import annotations

import numpy as np
import pytest

from omnilpv.control.virtual_actuator import (
    VirtualActuator,
    body_input_matrix,
    certify_virtual_actuator,
    design_virtual_actuator,
    hiding_matrix,
)
from omnilpv.errors import CertificateError, ConfigError
from omnilpv.robot.errormodel import error_matrices, scheduling_parameters


def _gamma(wheel, value):
    g = np.ones(4)
    g[wheel] = value
    return g


@pytest.mark.parametrize("wheel", range(4))
@pytest.mark.parametrize("value", [0.0, -1.0, 0.5])
def test_one_faulty_wheel_is_hidden_exactly_at_every_heading(co, rng, wheel, value):
    g = _gamma(wheel, value)
    N, residual = hiding_matrix(g, body_input_matrix(co))
    assert residual < 1e-12
    for theta in rng.uniform(-np.pi, np.pi, 20):
        q = np.array([0, 0, 0, 0, theta, rng.normal()])
        _, B = error_matrices(scheduling_parameters(q, co), co)  # B(theta) of (13), 6 x 4
        np.testing.assert_allclose((B * g) @ N, B, atol=1e-12)


def test_a_lost_wheel_is_replaced_by_the_other_three(co):
    """Opposite wheels push in opposite directions with the same torque: B_0 = B_1 - B_2 + B_3."""
    N, _ = hiding_matrix(_gamma(0, 0.0), body_input_matrix(co))
    np.testing.assert_allclose(N[:, 0], [0.0, 1.0, -1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(N[:, 1:], np.eye(4)[:, 1:], atol=1e-12)


@pytest.mark.parametrize("lost", [(0, 2), (1, 3), (0, 1)])
def test_two_lost_wheels_cannot_be_hidden(co, lost):
    g = np.ones(4)
    g[list(lost)] = 0.0
    _, residual = hiding_matrix(g, body_input_matrix(co))
    assert residual > 0.1  # rank 2: some acceleration direction is out of reach


@pytest.fixture(scope="module")
def lost_wheel_va(paper_design):
    return design_virtual_actuator(paper_design, 0, 0.0)


def test_lost_wheel_virtual_actuator_is_certified(paper_design, lost_wheel_va, rng):
    va = lost_wheel_va
    assert va.certificate.passed and va.loop["passed"]
    assert np.all(va.gains[:, :, 0, :] == 0.0)  # the lost wheel gets no command
    # independent check: frozen A + B_f M at random points of the true parameter set
    co, design = paper_design.coefficients, paper_design
    g = _gamma(0, 0.0)
    for _ in range(300):
        q = np.array([0, 0, 0, 0, rng.uniform(0, 2 * np.pi), rng.uniform(-co.omega_bar, co.omega_bar)])
        th = scheduling_parameters(q, co)
        A, B = error_matrices(th, co)
        region = design.partition.region_of(q[4])
        coords = design.box.coordinates(th[:3])
        M = np.einsum("i,imn->mn", coords, va.gains[region])
        assert np.max(np.linalg.eigvals(A + (B * g) @ M).real) < -design.sigma


def test_tampered_virtual_actuator_is_refused(paper_design, lost_wheel_va):
    va = lost_wheel_va
    weak = VirtualActuator(va.wheel, va.gamma, va.X, 0.01 * va.gains, va.certificate)
    with pytest.raises(CertificateError, match="refused"):
        certify_virtual_actuator(paper_design, weak)


def test_bad_virtual_actuator_arguments(paper_design, co):
    with pytest.raises(ConfigError, match="wheel"):
        design_virtual_actuator(paper_design, 4)
    with pytest.raises(ConfigError, match="both signs"):
        design_virtual_actuator(paper_design, 0, (-0.5, 0.5))
    with pytest.raises(ConfigError, match="gamma"):
        hiding_matrix(np.array([1.0, 1.0, 2.0, 1.0]), body_input_matrix(co))


@pytest.mark.slow
def test_partial_and_reversed_virtual_actuators_are_certified(paper_design):
    for wheel, gamma in ((1, -1.0), (2, (0.2, 1.0))):
        va = design_virtual_actuator(paper_design, wheel, gamma)
        assert va.certificate.passed and va.loop["passed"] and va.loop["max_hiding_residual"] < 1e-12


# --- the design file's virtual_actuators section -----------------------------------------------

import copy  # noqa: E402
import json  # noqa: E402

from test_design_file_attacks import rebuild_checksum  # noqa: E402

import omnilpv  # noqa: E402
from omnilpv.control import virtual_actuator as va_module  # noqa: E402
from omnilpv.control.virtual_actuator import (  # noqa: E402
    add_virtual_actuators,
    parse_fault_spec,
    random_point_check,
    stored_virtual_actuators,
    virtual_actuator_bank,
)
from omnilpv.errors import DesignFileError  # noqa: E402


@pytest.mark.parametrize(
    "spec, pairs",
    [
        ("lost@0", [(0, "lost")]),
        ("reversed@1,3", [(1, "reversed"), (3, "reversed")]),
        (
            "lost@all,reversed@1,3",
            [(0, "lost"), (1, "lost"), (1, "reversed"), (2, "lost"), (3, "lost"), (3, "reversed")],
        ),
        ("partial", [(w, "partial") for w in range(4)]),
        ("all@2", [(2, "lost"), (2, "reversed"), (2, "partial")]),
        (" partial@2 , lost@0 ", [(0, "lost"), (2, "partial")]),
    ],
)
def test_fault_spec_names_wheels_and_classes(spec, pairs):
    assert list(parse_fault_spec(spec)) == pairs
    assert list(parse_fault_spec(va_module.format_fault_spec(pairs))) == pairs  # the canonical text reads back


@pytest.mark.parametrize(
    "spec, field",
    [
        ("", "faults"),
        ("stuck@0", "kind 'stuck'"),
        ("lost@4", "wheel '4'"),
        ("lost@", "wheel ''"),
        ("lost,", "kind ''"),
        ("lost@all,1", "kind '1'"),
        ("lost@-1", "wheel '-1'"),
        ("lost@\u00b2", "wheel"),
    ],
)
def test_bad_fault_spec_names_the_field_and_the_allowed_values(spec, field):
    with pytest.raises(ConfigError, match="lost, reversed, partial|'all' or an index 0..3") as err:
        parse_fault_spec(spec, what="--faults")
    assert field in str(err.value) and "--faults" in str(err.value) and "\n" not in str(err.value)


@pytest.fixture(scope="module")
def va_design(paper_design, lost_wheel_va):
    return add_virtual_actuators(paper_design, faults="lost@0")


def _load_edited(design, edit, tmp_path):
    doc = copy.deepcopy(design.to_dict())
    edit(doc["virtual_actuators"])
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(rebuild_checksum(doc)))
    return omnilpv.Design.load(path)


def test_design_file_keeps_the_certified_actuators(va_design, lost_wheel_va, tmp_path):
    path = va_design.save(tmp_path / "d.json")
    loaded = omnilpv.Design.load(path)
    cert = loaded.extra["virtual_actuators"]["certificate"]  # recomputed on load
    assert cert["passed"] and cert["faults"] == "lost@0" and cert["n_actuators"] == 1
    assert cert["max_real_part"] < -loaded.sigma and cert["max_hiding_residual"] < 1e-12
    assert cert["actuators"][0]["random_points"]["n_points"] >= 1000
    # the same numbers as designing them (JSON keeps every bit of a float)
    stored = stored_virtual_actuators(loaded)[(0, "lost")]
    np.testing.assert_array_equal(stored.gains, lost_wheel_va.gains)
    np.testing.assert_array_equal(stored.X, lost_wheel_va.X)
    assert stored.gamma == lost_wheel_va.gamma and stored.loop["passed"] and stored.certificate.passed


def test_bank_takes_the_stored_actuators_without_a_solver(va_design, lost_wheel_va, tmp_path, monkeypatch):
    from omnilpv.fault.ftc import _bank_arrays

    loaded = omnilpv.Design.load(va_design.save(tmp_path / "d.json"))

    def no_solver(*args, **kwargs):
        raise AssertionError("designed instead of read from the file")

    monkeypatch.setattr(va_module, "design_virtual_actuator", no_solver)
    monkeypatch.setattr(va_module, "synthesize", no_solver)
    bank = virtual_actuator_bank(loaded, wheels=(0,), kinds=("lost",))
    # what the FTC loop's kernel receives is the same as with the actuator designed on demand
    for got, want in zip(
        _bank_arrays(loaded, bank), _bank_arrays(va_design, {(0, "lost"): lost_wheel_va}), strict=False
    ):
        np.testing.assert_array_equal(got, want)
    # the actuators the design already holds are kept, not solved again
    again = add_virtual_actuators(loaded, faults=[(0, "lost")])
    assert again.extra["virtual_actuators"]["faults"] == "lost@0"


def _scale_M(section, factor):
    section["actuators"][0]["M"] = (factor * np.array(section["actuators"][0]["M"])).tolist()


def _lost_row(section):
    M = np.array(section["actuators"][0]["M"])
    M[:, :, 0, 0] = 1.0
    section["actuators"][0]["M"] = M.tolist()


def _negate_X(section):
    section["actuators"][0]["X"] = (-np.array(section["actuators"][0]["X"])).tolist()


@pytest.mark.parametrize(
    "edit, reason",
    [
        # M ten times weaker: the combined loop leaves Re z < -sigma (the LMIs and the poles see it)
        (lambda s: _scale_M(s, 0.01), "refused"),
        # X no longer positive definite: no Lyapunov function
        (_negate_X, "refused"),
        # the wheel's entry removed while the section still lists it
        (lambda s: s.update(actuators=[]), "no actuator for lost@0"),
        # a fault listed with no actuator
        (lambda s: s.update(faults="lost@0,1"), "no actuator for lost@1"),
        # an actuator no fault lists
        (lambda s: s.update(faults="reversed@0"), "not listed: lost@0"),
        # the gamma range widened: M was certified for gamma = 0 only, the class is [0, 0]
        (lambda s: s["actuators"][0].update(gamma=[0.0, 0.5]), "gamma"),
        # the lost wheel given a command (the LMIs cannot see that row, the wheel must get none)
        (_lost_row, "nonzero row"),
        # the same wheel and class twice
        (lambda s: s["actuators"].append(copy.deepcopy(s["actuators"][0])), "second actuator"),
    ],
)
def test_edited_section_with_a_recomputed_checksum_is_refused(va_design, tmp_path, edit, reason):
    with pytest.raises(CertificateError, match=reason):
        _load_edited(va_design, edit, tmp_path)


@pytest.mark.parametrize(
    "edit",
    [
        lambda s: s["actuators"][0].update(wheel=7),
        lambda s: s["actuators"][0].update(kind="stuck"),
        lambda s: s["actuators"][0].update(M=[[0.0]]),
        lambda s: s.pop("actuators"),
        lambda s: s.update(faults="lost@9"),
    ],
)
def test_malformed_section_is_a_design_file_error(va_design, tmp_path, edit):
    with pytest.raises(DesignFileError, match="virtual_actuators"):
        _load_edited(va_design, edit, tmp_path)


def test_edited_checksum_alone_is_refused(va_design, tmp_path):
    doc = copy.deepcopy(va_design.to_dict())
    _scale_M(doc["virtual_actuators"], 2.0)  # the checksum written with the numbers no longer matches
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(CertificateError, match="checksum"):
        omnilpv.Design.load(path)


def test_numbers_changed_in_memory_are_certified_again(va_design):
    edited = copy.deepcopy(va_design.extra["virtual_actuators"])
    _scale_M(edited, 0.01)
    tampered = omnilpv.Design(
        va_design.params,
        va_design.sigma,
        va_design.partition,
        va_design.box,
        va_design.X,
        va_design.gains,
        va_design.certificate,
        extra={"virtual_actuators": edited},
    )
    with pytest.raises(CertificateError, match="refused"):
        stored_virtual_actuators(tampered)  # the stored certificate was for other numbers


def test_random_points_refuse_a_weakened_actuator(paper_design, lost_wheel_va):
    assert random_point_check(paper_design, lost_wheel_va, n=500)["passed"]
    weak = VirtualActuator(0, (0.0, 0.0), lost_wheel_va.X, 0.01 * lost_wheel_va.gains, lost_wheel_va.certificate)
    with pytest.raises(CertificateError, match="random points"):
        random_point_check(paper_design, weak, n=500)


def test_add_virtual_actuators_bad_arguments(paper_design):
    with pytest.raises(ConfigError, match="kind 'broken'"):
        add_virtual_actuators(paper_design, faults="broken@0")
    with pytest.raises(ConfigError, match="wheel '4'"):
        add_virtual_actuators(paper_design, faults=[(4, "lost")])
    with pytest.raises(ConfigError, match="at least one"):
        add_virtual_actuators(paper_design, faults=[])
    with pytest.raises(ConfigError, match="pairs"):
        add_virtual_actuators(paper_design, faults=3)
    with pytest.raises(TypeError):
        add_virtual_actuators(paper_design, "lost@0")  # type: ignore[misc]  # keyword-only


@pytest.mark.slow
def test_every_wheel_and_class_round_trips(paper_design, tmp_path):
    d = add_virtual_actuators(paper_design, faults="lost@all,reversed@1,3,partial@2")
    section = d.extra["virtual_actuators"]
    assert section["faults"] == "lost@0,1,2,3,reversed@1,3,partial@2"
    loaded = omnilpv.Design.load(d.save(tmp_path / "d.json"))
    bank = virtual_actuator_bank(loaded, wheels=(0, 1, 2, 3), kinds=("lost",))
    assert set(bank) == {(w, "lost") for w in range(4)}
    for (_w, k), va in stored_virtual_actuators(loaded).items():
        assert va.loop["passed"] and va.loop["max_hiding_residual"] < 1e-12 and va.gamma == va_module.VA_KINDS[k]


@pytest.mark.slow  # the parallel FTC kernel compiles for ~110 s on a cold numba cache
def test_fault_tolerant_loop_runs_on_the_design_files_bank(va_design, lost_wheel_va, tmp_path, monkeypatch):
    """Wheel 0 lost at 8 s on the Section 5 circle: the loop with the bank read from the file (no solver
    available) is the loop with the actuator designed on demand, to the last bit, and tracks within 1 cm."""
    from omnilpv.fault.ftc import FTC
    from omnilpv.robot.wheel_faults import WheelFault

    loaded = omnilpv.Design.load(va_design.save(tmp_path / "d.json"))
    monkeypatch.setattr(va_module, "synthesize", lambda *a, **k: pytest.fail("the bank was designed, not read"))
    stored = virtual_actuator_bank(loaded, wheels=(0,), kinds=("lost",))
    kw = dict(faults=[WheelFault(0, "lost", time=8.0)], noise_std=np.array([0.002, 0.01, 0.002, 0.01, 0.005, 0.02]))
    from_file = omnilpv.simulate_batch(loaded, ftc=FTC(stored), **kw)
    on_demand = omnilpv.simulate_batch(va_design, ftc=FTC({(0, "lost"): lost_wheel_va}), **kw)
    assert from_file.detection["va_class"][0] == "lost"
    for name, values in from_file.metrics.items():
        np.testing.assert_array_equal(values, on_demand.metrics[name])
    assert from_file.metrics["final_position_error_m"][0] < 0.01


def test_vertex_loops_refuse_a_weakened_actuator(paper_design, lost_wheel_va, va_design):
    from omnilpv.control.virtual_actuator import vertex_loop_check

    good = vertex_loop_check(paper_design, lost_wheel_va)
    # every (A_i, B_w) pair of every region, one gamma: the pairs whose LMIs the certificate checked
    assert good["passed"] and good["n_vertex_pairs"] == lost_wheel_va.certificate.n_vertex_lmis
    assert good["max_real_part"] < -paper_design.sigma
    assert va_design.extra["virtual_actuators"]["certificate"]["vertex_max_real_part"] == good["max_real_part"]
    weak = VirtualActuator(0, (0.0, 0.0), lost_wheel_va.X, 0.01 * lost_wheel_va.gains, lost_wheel_va.certificate)
    with pytest.raises(CertificateError, match="vertices"):
        vertex_loop_check(paper_design, weak)
