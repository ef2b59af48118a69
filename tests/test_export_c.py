"""The generated C controller: strict C99, no globals, and the same numbers as the simulated loop.

The oracle is the compiled simulation (``omnilpv.simulate``), itself tested against the
plain NumPy loop and against the paper's Section 5 targets. The C code is compiled once
per precision (module fixtures) with the system's C compiler and loaded with ctypes.
"""

from __future__ import annotations

import json
import math
import platform
import re
import shutil
import subprocess

import numpy as np
import pytest

import omnilpv
from omnilpv.cli.main import main
from omnilpv.export import C_FILES, export_c
from omnilpv.export.c import FLOAT_SIGN_DEADBAND, STRICT_CFLAGS, find_c_compiler
from omnilpv.export.c_runner import CController
from omnilpv.lpv.regions import CirclePartition

CC = find_c_compiler()
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")

U_FLOAT = 2.0**-24  # unit roundoff of IEEE single precision


@pytest.fixture(scope="module")
def exports(paper_design, tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    return {p: export_c(paper_design, root / p, p) for p in ("double", "float")}


@pytest.fixture(scope="module")
def c_double(exports):
    return CController(exports["double"])


@pytest.fixture(scope="module")
def c_float(exports):
    return CController(exports["float"])


@pytest.fixture(scope="module")
def run_c(paper_design):
    return omnilpv.simulate(paper_design, engine="c")


@pytest.fixture(scope="module")
def run_c_float(paper_design):
    return omnilpv.simulate(paper_design, engine="c-float")


def _rates(run):
    dt = 1.0 / run.rate
    _, dp, ddp = omnilpv.Circle().evaluate(run.t + 0.5 * dt)
    return np.vstack([dp, ddp]).T


# -- the code itself -------------------------------------------------------------------------------------------


def test_writes_the_documented_files_with_the_api(exports, paper_design):
    for precision, ex in exports.items():
        assert sorted(p.name for p in ex.files) == sorted(C_FILES)
        header = ex.header.read_text()
        for needle in (
            "void omnilpv_init(omnilpv_state *s, const omnilpv_real qr0[6]);",
            "int omnilpv_step(omnilpv_state *s, const omnilpv_real q[6],",
            "#define OMNILPV_RATE_HZ",
            "#define OMNILPV_U_MAX",
            f'#define OMNILPV_DESIGN_SHA256 "{paper_design.to_dict()["sha256"]}"',
            f"typedef {precision} omnilpv_real;",
        ):
            assert needle in header
        readme = (ex.out_dir / "README.md").read_text()
        assert "t_k + dt/2" in readme and paper_design.to_dict()["sha256"] in readme


def test_only_the_three_allowed_headers(exports):
    for ex in exports.values():
        for path in (ex.header, ex.source):
            included = set(re.findall(r'#include\s+[<"]([^>"]+)[>"]', path.read_text()))
            assert included <= {"math.h", "stdint.h", "stddef.h", "omnilpv_controller.h"}, path


def test_the_gain_tables_are_the_designs(exports, paper_design):
    """The static const table, parsed back, is the design's gains (to the last bit in double)."""
    for precision, ex in exports.items():
        text = ex.source.read_text()
        table = text[text.index("GAINS[") :].split("=", 1)[1].split(";", 1)[0]
        assert "static const omnilpv_real GAINS[" in text
        numbers = np.array([float(v.rstrip("f")) for v in re.findall(r"-?\d+\.\d*(?:e[+-]?\d+)?f?", table)])
        expected = paper_design.gains.ravel()
        if precision == "float":  # the compiler reads each literal as the nearest float
            numbers, expected = numbers.astype(np.float32), expected.astype(np.float32)
        np.testing.assert_array_equal(numbers, expected)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_compiles_without_a_warning_and_holds_no_mutable_globals(exports, precision, tmp_path):
    ex = exports[precision]
    obj = tmp_path / "c.o"
    proc = subprocess.run(
        [CC, *STRICT_CFLAGS, "-Werror", "-c", "-o", str(obj), str(ex.source)], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not on PATH")
    symbols = [
        line.split()
        for line in subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout.splitlines()
    ]
    kinds = {s[-2]: s[-1] for s in symbols}
    # no writable data (D/d: .data, B/b: .bss, C: common): every table is read-only
    assert not [s for s in symbols if s[-2] in "DdBbCGgSs"], symbols
    exported = sorted(name for name, kind in ((s[-1], s[-2]) for s in symbols) if kind == "T")
    assert exported == ["omnilpv_init", "omnilpv_step"]
    undefined = {s[-1].split("@")[0] for s in symbols if s[-2] == "U"}
    assert undefined <= {"sin", "cos", "sincos", "floor", "sinf", "cosf", "sincosf", "floorf", "fabs", "fabsf"}, kinds


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="reads x86-64 assembly")
def test_the_float_build_does_no_double_arithmetic(exports):
    asm = subprocess.run(
        [CC, *STRICT_CFLAGS, "-Werror", "-S", "-o", "-", str(exports["float"].source)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    double_ops = re.findall(
        r"\b(?:v?(?:add|sub|mul|div|sqrt|min|max|comi|ucomi|fmadd\w*)sd|cvtss2sd|cvtsd2ss"
        r"|cvtsi2sd\w*|cvttsd2si\w*)\b",
        asm,
    )
    assert double_ops == []
    calls = set(re.findall(r"call\s+(\w+)", asm))
    assert not calls & {"sin", "cos", "sincos", "floor", "fabs"}, calls
    double_asm = subprocess.run(
        [CC, *STRICT_CFLAGS, "-S", "-o", "-", str(exports["double"].source)], capture_output=True, text=True, check=True
    ).stdout
    assert re.search(r"\bmulsd\b", double_asm)  # the pattern does see double arithmetic


# -- equal to the simulated loop -------------------------------------------------------------------------------


def test_double_closed_loop_equals_the_compiled_kernel_sample_by_sample(run_c, paper_run, paper_design):
    """Section 5 with the C controller and our plant: every voltage and reference state to 1e-12 (relative)."""
    assert run_c.q.shape == paper_run.q.shape == (20001, 6)
    u_scale = np.max(np.abs(paper_run.u), axis=1)
    qr_scale = np.max(np.abs(paper_run.qr), axis=1)
    assert np.all(u_scale > 0.01)
    u_rel = np.max(np.abs(run_c.u - paper_run.u), axis=1) / u_scale
    qr_rel = np.max(np.abs(run_c.qr - paper_run.qr), axis=1) / qr_scale
    assert u_rel.max() <= 1e-12, (u_rel.max(), int(u_rel.argmax()))
    assert qr_rel.max() <= 1e-12, (qr_rel.max(), int(qr_rel.argmax()))
    assert np.max(np.abs(run_c.ur - paper_run.ur)) <= 1e-12 * np.max(np.abs(paper_run.ur))
    # the run switches through every sector and saturates: both parts of the law were exercised
    regions = paper_design.partition.regions_of(paper_run.q[:, 4])
    assert set(regions.tolist()) == {0, 1, 2, 3}
    assert paper_run.saturated.sum() > 100
    np.testing.assert_array_equal(run_c.saturated, paper_run.saturated)
    assert np.all(np.abs(run_c.u) <= paper_design.params.u_max)
    assert run_c.metrics["final_position_error_m"] == pytest.approx(
        paper_run.metrics["final_position_error_m"], rel=1e-9
    )


def test_the_three_engines_agree_where_no_coulomb_sign_flips(paper_design):
    """engine="c" against the plain NumPy loop too (the compiled kernel is above), on test_simulate's run."""
    traj = omnilpv.Circle(radius=2.0, period=20.0, heading_offset=0.6)
    start = traj.initial_reference_state() + np.array([0.01, 0.0, -0.01, 0.02, 0.005, 0.0])
    runs = {
        e: omnilpv.simulate(paper_design, traj, duration=1.0, initial_state=start, engine=e)
        for e in ("c", "numpy", "compiled")
    }
    assert runs["c"].engine == "c"
    for other in ("numpy", "compiled"):
        np.testing.assert_allclose(runs["c"].q, runs[other].q, atol=1e-9, rtol=0)
        np.testing.assert_allclose(runs["c"].qr, runs[other].qr, atol=1e-9, rtol=0)
        np.testing.assert_allclose(runs["c"].u, runs[other].u, atol=1e-9, rtol=0)
    with pytest.raises(omnilpv.ConfigError, match="engine"):
        omnilpv.simulate(paper_design, duration=0.1, engine="fortran")


def test_replaying_the_recorded_states_gives_the_same_sectors_and_voltages(c_double, paper_run, paper_design):
    """Fed the kernel's states (no plant), the C step picks the kernel's sector and voltages at every sample."""
    rates = _rates(paper_run)
    c_double.init(paper_run.qr[0])
    regions = paper_design.partition.regions_of(paper_run.q[:, 4])
    for k in range(0, paper_run.t.size, 7):
        c_double.init(paper_run.qr[k])
        status, u = c_double.step(paper_run.q[k], paper_run.desired[k], rates[k, :3], rates[k, 3:])
        assert status == 0
        assert c_double.region == regions[k]
        np.testing.assert_allclose(u, paper_run.u[k], rtol=0, atol=1e-12 * np.abs(paper_run.u[k]).max())
        assert c_double.samples == 1
        if k + 1 < paper_run.t.size:
            np.testing.assert_allclose(c_double.qr, paper_run.qr[k + 1], rtol=1e-13, atol=1e-15)


def test_float_build_per_sample_within_its_rounding_bound(c_float, paper_run, paper_design):
    """One float step from the double loop's state: the voltages within 4 u_f S of the double ones.

    Rounding ``q`` and ``q_r`` to float (``u_f = 2^-24`` each) and subtracting them puts an error of at
    most ``u_f (|q_r,j| + |q_j|)`` (plus ``u_f |e_j|``) into each error ``e_j``; the gain's own rounding and
    its 8-term interpolation add ``O(10 u_f) |K_ij e_j|``, and the feedforward ``O(10 u_f) |u^r_i|``. To first
    order ``|du_i| <= 4 u_f S_i`` with ``S_i = sum_j |K_ij| (|q_r,j| + |q_j|) + |u^r_i|`` (the error terms
    are far below the state terms). Two kinds of sample are apart, and counted: within the float dead band
    of a Coulomb sign (a velocity below 2e-6, where float's sign is 0 and double's is +-1: the Coulomb
    term then differs by up to |K11|/b = 2 V) and where the float heading lands in the other sector (either
    neighbour's gains are certified there).
    """
    q, rates = paper_run.q, _rates(paper_run)
    co, schedule = paper_design.coefficients, paper_design.schedule
    s, c = np.sin(q[:, 4]), np.cos(q[:, 4])
    near_band = (
        (np.abs(q[:, 1] * c + q[:, 3] * s) < 2 * FLOAT_SIGN_DEADBAND)
        | (np.abs(-q[:, 1] * s + q[:, 3] * c) < 2 * FLOAT_SIGN_DEADBAND)
        | (np.abs(q[:, 5]) < 2 * FLOAT_SIGN_DEADBAND)
    )
    regions = paper_design.partition.regions_of(q[:, 4])
    worst, other_sector, du_max = 0.0, 0, 0.0
    for k in range(0, paper_run.t.size, 3):
        c_float.init(paper_run.qr[k])
        status, u = c_float.step(q[k], paper_run.desired[k], rates[k, :3], rates[k, 3:])
        assert status == 0
        if c_float.region != regions[k]:
            other_sector += 1
            assert abs(math.remainder(q[k, 4], math.pi / 2)) < 1e-6  # only at a sector boundary
            continue
        if near_band[k]:
            continue
        K = schedule.gain(q[k], co)
        bound = 4 * U_FLOAT * (np.abs(K) @ (np.abs(paper_run.qr[k]) + np.abs(q[k])) + np.abs(paper_run.ur[k]))
        worst = max(worst, float(np.max(np.abs(u - paper_run.u[k]) / bound)))
        du_max = max(du_max, float(np.max(np.abs(u - paper_run.u[k]))))
    assert worst <= 1.0, worst
    assert du_max < 1e-3  # volts: a thousandth of a volt is far below any motor driver's resolution
    assert other_sector <= 0.01 * paper_run.t.size
    assert near_band.sum() <= 0.02 * paper_run.t.size  # the exception stays an exception


def test_float_closed_loop_meets_the_section_5_targets(run_c_float, paper_run):
    """Section 5 with the float controller: the targets, and a reference that does not drift.

    Each sample adds about 3e-4 rad to a reference heading of up to 2 pi, whose float ulp is 4.8e-7: a
    plain sum rounds the same way every sample and drifts by up to 20,000 x 2.4e-7 = 4.8 mrad (measured
    0.9 mrad without the compensated sums). With them the error stays a few ulps: below 1e-5 rad and 2e-5 m.
    """
    m = run_c_float.metrics
    assert m["final_position_error_m"] <= 5e-3
    assert m["final_heading_error_rad"] <= 1e-5
    assert m["max_reference_deviation_m"] <= 2e-5
    qr, ref = run_c_float.qr, paper_run.qr
    assert np.max(np.hypot(qr[:, 0] - ref[:, 0], qr[:, 2] - ref[:, 2])) < 2e-5
    assert np.max(np.abs(qr[:, 4] - ref[:, 4])) < 1e-5


def test_partition_with_an_offset_exports_the_same_way(tmp_path):
    d = omnilpv.design(partition=CirclePartition.sectors_of(4, offset=math.pi / 4))
    reference = omnilpv.simulate(d, duration=5.0)
    run = omnilpv.simulate(d, duration=5.0, engine="c")
    assert set(d.partition.regions_of(reference.q[:, 4]).tolist()) >= {0, 3}  # crosses the boundary at pi/4
    scale = np.max(np.abs(reference.u), axis=1)
    assert np.max(np.max(np.abs(run.u - reference.u), axis=1) / scale) <= 1e-12
    assert np.max(np.abs(run.qr - reference.qr)) <= 1e-12 * np.max(np.abs(reference.qr))


def test_saturation_aware_design_exports_the_same_way(avoid_design):
    d = avoid_design  # the session's saturation-aware design (conftest)
    assert "saturation" in d.extra
    start = np.array([0.3, 0.0, -0.2, 0.0, 0.2, 0.0])  # inside the certified set's box scale
    reference = omnilpv.simulate(d, duration=3.0, initial_state=start)
    run = omnilpv.simulate(d, duration=3.0, initial_state=start, engine="c")
    scale = np.max(np.abs(reference.u), axis=1)
    assert np.max(np.max(np.abs(run.u - reference.u), axis=1) / scale) <= 1e-12


# -- status codes ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["q", "pd", "dpd", "ddpd"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_zero_voltages_and_leaves_the_state(c_double, paper_run, which, bad):
    qr0 = paper_run.qr[0]
    args = {
        "q": np.zeros(6),
        "pd": np.array([2.0, 0.0, 0.0]),
        "dpd": np.array([0.0, 0.6, 0.3]),
        "ddpd": np.array([-0.2, 0.0, 0.0]),
    }
    c_double.init(qr0)
    status, u = c_double.step(**args)
    assert status == 0 and np.any(u != 0.0)
    before, samples = c_double.qr, c_double.samples
    args[which] = args[which].copy()
    args[which][1] = bad
    status, u = c_double.step(**args)
    assert status == 1
    np.testing.assert_array_equal(u, 0.0)
    np.testing.assert_array_equal(c_double.qr, before)
    assert c_double.samples == samples


def test_a_reference_that_would_overflow_is_refused(c_double):
    c_double.init(np.array([0.0, 1e308, 0.0, 1e308, 0.0, 1e308]))
    status, u = c_double.step(np.zeros(6), np.zeros(3), np.zeros(3), np.zeros(3))
    assert status == 2
    np.testing.assert_array_equal(u, 0.0)
    assert c_double.qr[1] == 1e308 and c_double.samples == 0


# -- example_main and the Makefile -------------------------------------------------------------------------------


@pytest.mark.skipif(shutil.which("make") is None, reason="make not on PATH")
@pytest.mark.parametrize("precision", ["double", "float"])
def test_example_main_runs_section_5_with_the_generated_makefile(exports, paper_run, precision):
    folder = exports[precision].out_dir
    build = subprocess.run(
        ["make", "-s", "-C", str(folder), f"CC={CC}", "CFLAGS=" + " ".join(STRICT_CFLAGS) + " -Werror", "all"],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0 and "warning" not in build.stderr, build.stderr
    assert (folder / "libomnilpv_controller.a").is_file()
    out = subprocess.run([str(folder / "example_main")], capture_output=True, text=True, timeout=60, check=True).stdout
    error = float(re.search(r"final position error: (\S+) m", out).group(1))
    expected = paper_run.metrics["final_position_error_m"]  # 1.70 mm, the Python run
    if precision == "double":  # our C plant against the kernel's: the same RK4, other rounding
        assert error == pytest.approx(expected, rel=1e-6)
    else:
        assert error <= 5e-3
    assert int(re.search(r"saturated samples: (\d+)", out).group(1)) > 100


# -- bad input -------------------------------------------------------------------------------------------------


def test_bad_precision_and_rate_are_refused(paper_design, tmp_path):
    with pytest.raises(omnilpv.ConfigError, match="precision"):
        export_c(paper_design, tmp_path / "a", "half")
    with pytest.raises(omnilpv.ConfigError, match="rate"):
        export_c(paper_design, tmp_path / "b", rate=10.0)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_folder_with_other_files_needs_force(paper_design, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(omnilpv.ConfigError, match="other files"):
        export_c(paper_design, tmp_path)
    export_c(paper_design, tmp_path, force=True)
    assert (tmp_path / "notes.txt").read_text() == "mine"
    export_c(paper_design, tmp_path / "again")
    export_c(paper_design, tmp_path / "again")  # an earlier export is replaced without --force


def test_cli_export_c(paper_design, tmp_path, capsys):
    design_file = tmp_path / "gains.json"
    paper_design.save(design_file)
    assert main(["export-c", "--design", str(design_file), "--out", str(tmp_path / "c"), "--precision", "float"]) == 0
    assert "typedef float omnilpv_real;" in (tmp_path / "c" / "omnilpv_controller.h").read_text()
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert manifest["command"] == "export-c" and manifest["complete"] is True
    assert main(["export-c", "--design", str(design_file), "--out", str(tmp_path / "c")]) == 0  # again: replaced
    assert "typedef double omnilpv_real;" in (tmp_path / "c" / "omnilpv_controller.h").read_text()
    capsys.readouterr()
    assert main(["export-c", "--design", str(design_file), "--out", str(tmp_path / "d"), "--precision", "half"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "precision" in err[0]
    assert main(["export-c", "--design", str(design_file), "--out", str(tmp_path)]) == 2  # holds gains.json
    assert "other files" in capsys.readouterr().err
    doc = design_file.read_text()
    tampered = tmp_path / "tampered.json"
    tampered.write_text(doc.replace('"sigma": 0.1', '"sigma": 0.2', 1))
    assert main(["export-c", "--design", str(tampered), "--out", str(tmp_path / "e")]) == 2
    assert "checksum" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_cli_refuses_a_design_that_fails_its_certificate(paper_design, tmp_path, capsys):
    """Zero gains with a checksum that matches them: the open loop is not in Re z < -0.1, so load refuses."""
    from omnilpv.control.design import _digest, _numbers

    d = paper_design
    doc = d.to_dict()
    zero = np.zeros_like(d.gains)
    doc["regions"] = _numbers(d.params, d.sigma, d.box, d.partition, d.X, zero)["regions"]
    doc["sha256"] = _digest(_numbers(d.params, d.sigma, d.box, d.partition, d.X, zero))
    path = tmp_path / "uncertified.json"
    path.write_text(json.dumps(doc))
    assert main(["export-c", "--design", str(path), "--out", str(tmp_path / "c")]) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1 and "certificate" in errors[0]
    assert not (tmp_path / "c").exists()


def test_a_target_that_is_not_a_regular_file_is_never_replaced(paper_design, tmp_path):
    (tmp_path / "omnilpv_controller.h").mkdir()
    with pytest.raises(omnilpv.ConfigError, match="not a regular file"):
        export_c(paper_design, tmp_path, force=True)
    assert (tmp_path / "omnilpv_controller.h").is_dir()
