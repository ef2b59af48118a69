"""The C99 export of a design for a base of its own (three omni wheels at 120 deg, the example robot): the same API
as the ring's with ``OMNILPV_N_WHEELS`` voltages, compiled warning-free in both precisions, the double build equal to
the compiled loop of any base sample by sample, the float build within its rounding bound per sample, and the
generated example's plant and loop ending where the compiled loop ends."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import omnilpv
from omnilpv.export import export_c
from omnilpv.export.c import CLANG_CFLAGS, FLOAT_SIGN_DEADBAND, STRICT_CFLAGS, find_c_compiler
from omnilpv.export.c_runner import CController
from omnilpv.studies.experiment import Experiment

pytestmark = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler on PATH")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
U_FLOAT = 2.0**-24  # unit roundoff of IEEE single precision
#: The Section 5 path from rest, as the generated example runs it.
CIRCLE = omnilpv.Circle(radius=2.0, period=20.0)


@pytest.fixture(scope="module")
def three():
    exp = Experiment.from_toml(EXAMPLES / "three_wheel.toml")
    return exp, exp.make_design()


@pytest.fixture(scope="module")
def exports(three, tmp_path_factory):
    _, d = three
    return {p: export_c(d, tmp_path_factory.mktemp(f"base-{p}"), p) for p in ("double", "float")}


@pytest.fixture(scope="module")
def compiled_run(three):
    _, d = three
    return omnilpv.simulate(d, CIRCLE, duration=3.0)


def _rates(run):
    from omnilpv.sim.runs import desired_rates

    return desired_rates(CIRCLE, run.t, float(run.t[1] - run.t[0]))


def test_the_api_takes_the_bases_wheels(exports, three):
    _, d = three
    header = exports["double"].header.read_text()
    assert "#define OMNILPV_N_WHEELS 3" in header and "omnilpv_real u[OMNILPV_N_WHEELS]);" in header
    assert "rigid structure" in header and exports["double"].n_wheels == 3
    source = exports["double"].source.read_text()
    shape = f"GAINS[{d.partition.n_regions}][N_VERTICES][N_WHEELS][6]"
    assert shape in source and f"#define N_VERTICES {d.gains.shape[1]}" in source
    assert set(re.findall(r"#include <([^>]+)>", source)) == {"math.h", "stddef.h", "stdint.h"}


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_base_controller_compiles_without_a_warning(exports, precision, tmp_path):
    cc = find_c_compiler()
    source = exports[precision].source
    proc = subprocess.run([cc, *STRICT_CFLAGS, "-Werror", "-c", str(source), "-o", str(tmp_path / "c.o")], text=True)
    assert proc.returncode == 0
    if shutil.which("clang"):
        cmd = ["clang", *CLANG_CFLAGS, "-Werror", "-c", str(source), "-o", str(tmp_path / "k.o")]
        assert subprocess.run(cmd, text=True).returncode == 0


def test_double_closed_loop_equals_the_compiled_loop_of_any_base(three, compiled_run):
    """The C's sums are the kernel's, in its order; the compilers may contract other products (numba with
    ``contract``, the C without), a few ulps a sample that the stable loop keeps far below 1e-9 of each scale."""
    _, d = three
    run = omnilpv.simulate(d, CIRCLE, duration=3.0, engine="c")
    assert run.engine == "c" and run.u.shape == compiled_run.u.shape == (3001, 3)
    for field in ("q", "qr", "u", "ur"):
        a, b = getattr(run, field), getattr(compiled_run, field)
        assert np.allclose(a, b, rtol=0.0, atol=1e-9 * np.max(np.abs(b))), field
    assert np.array_equal(run.saturated, compiled_run.saturated)


def test_float_build_per_sample_within_its_rounding_bound(exports, three, compiled_run):
    """One float step from the double loop's state, within ``4 u_f S_i`` of the double voltages, with
    ``S_i = sum_j |K_ij| (|q_r,j| + |q_j|) + |u^r_i|`` (the bound of the ring's export test: rounding ``q`` and
    ``q_r`` to float and the law's short sums). Apart, and counted: samples within float's Coulomb dead band
    (a body velocity below 2e-6, where float's sign is 0 and double's +-1) and a heading that rounds into the
    neighbouring sector."""
    _, d = three
    c = CController(exports["float"])
    run, rates = compiled_run, _rates(compiled_run)
    q = run.q
    s, co = np.sin(q[:, 4]), np.cos(q[:, 4])
    near_band = (
        (np.abs(q[:, 1] * co + q[:, 3] * s) < 2 * FLOAT_SIGN_DEADBAND)
        | (np.abs(-q[:, 1] * s + q[:, 3] * co) < 2 * FLOAT_SIGN_DEADBAND)
        | (np.abs(q[:, 5]) < 2 * FLOAT_SIGN_DEADBAND)
    )
    regions = d.partition.regions_of(q[:, 4])
    from omnilpv.robot.errormodel import lpv_coordinates, lpv_scheduling

    axes = list(lpv_coordinates(d.model))
    worst, checked = 0.0, 0
    for k in range(0, run.t.size, 5):
        c.init(run.qr[k])
        status, u = c.step(q[k], run.desired[k], rates[k, :3], rates[k, 3:])
        assert status == 0
        if c.region != regions[k]:
            assert abs(math.remainder(q[k, 4] - d.partition.offset, 2 * math.pi / d.partition.n_regions)) < 1e-6
            continue
        if near_band[k]:
            continue
        gamma = d.box.coordinates(lpv_scheduling(q[k], d.model)[axes], clip=True)
        K = np.tensordot(gamma, d.gains[regions[k]], axes=1)
        bound = 4 * U_FLOAT * (np.abs(K) @ (np.abs(run.qr[k]) + np.abs(q[k])) + np.abs(run.ur[k]))
        worst = max(worst, float(np.max(np.abs(u - run.u[k]) / bound)))
        checked += 1
    assert checked >= 0.9 * (run.t.size // 5) and worst <= 1.0, (checked, worst)


def test_the_generated_example_ends_where_the_compiled_loop_ends(exports, three, tmp_path):
    """``make run``: the example's own plant (the model of the wheels, written in C from G, k_u, k_e) under the
    double controller, 20 s from rest onto the circle of 2 m: the compiled loop's final error, to the rounding
    of two RK4 arithmetics over 20,000 samples and the ten digits the example prints (measured 4e-13 m)."""
    if shutil.which("make") is None:
        pytest.skip("no make")
    _, d = three
    folder = exports["double"].out_dir
    proc = subprocess.run(["make", "-C", str(folder), "run"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    final = float(re.search(r"final position error: (\S+) m", proc.stdout).group(1))
    reference = omnilpv.simulate(d, CIRCLE, duration=20.0).metrics["final_position_error_m"]
    assert abs(final - reference) < 1e-9
