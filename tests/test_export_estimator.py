"""The generated C estimator: strict C99, prefixed symbols, and LPVObserver.update's numbers.

The oracle is :class:`omnilpv.estimation.LPVObserver` itself, run in a closed loop (the Section 5 design
on the circle, sensors with noise and dropouts): its inputs (the voltages of each hold, the pose, its
validity, the gyro) are recorded and replayed into the C build, compiled with the host compiler and
loaded with ctypes (one build per precision, module fixtures).

How far the C may be from Python (both bounds from the same derivation). Let ``d_k`` be the difference of
the two estimates after sample ``k``. Both compute the same map ``q_k = Phi_k(q_{k-1})``, affine in the
estimate but for the Coulomb term (the schedule reads the measurement only), so to first order
``d_k = M_k d_{k-1} + delta_k``: ``M_k`` is the RK4 step of the linearised error dynamics
``A(theta) - L(theta) C + dc/dq`` on the sample's three schedules, ``delta_k`` the rounding of one step.
Unrolled, ``||d_k|| <= sum_j ||Phi(k, j)|| ||delta_j||`` with ``Phi(k, j) = M_k ... M_{j+1}`` (Frobenius
norms, computed along the Python run): the error dynamics contract it, at ``exp(-sigma h)`` per step or
faster in the certificate's norm, so the sum stays bounded where a plain count of steps would grow. One step rounds the new state
once (``u |q_k|``) and every derivative a few dozen times, each relative to its terms
(``gamma u h S_k``, ``S_k = ||A|| |q| + ||B|| |u| + ||L|| (|y| + |q|) + |K|``, ``gamma = 32`` roundings:
6 + N + 4 products and sums per row, the 8-vertex interpolation of L, sin and cos, the four stages, and
the float build's rounding of its inputs; the heading's reduction onto the circle lies within them).
So ``||delta_k|| <= u (|q_k| + gamma h S_k)``: the estimate ``u |q| (1 + ||L|| h) / (1 - rho)`` of a
contracting recursion, computed instead of estimated. ``u`` is the unit roundoff, 2^-53 (double: the two differ only in the
order of the sums, BLAS's against C's, and in libm's last bit) or 2^-24 (float).
"""

from __future__ import annotations

import ctypes
import math
import platform
import re
import shutil
import subprocess

import numpy as np
import pytest

import omnilpv
from omnilpv.estimation import Gyro, LPVObserver, PoseSensor, SensorSuite
from omnilpv.export.c import STRICT_CFLAGS, find_c_compiler
from omnilpv.export.c_estimator import ESTIMATOR_FILES, ESTIMATOR_STATUS, export_observer_c
from omnilpv.export.c_runner import estimator_state_type
from omnilpv.robot import RobotParams
from omnilpv.robot.errormodel import lpv_matrices, lpv_scheduling

CC = find_c_compiler()
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")

#: 1024 Hz: the hold 2^-10 s is exact, so Python's ``t_k - t_{k-1}`` is the C's fixed ``1 / rate`` to the bit.
RATE = 1024.0
H = 1.0 / RATE
UNIT = {"double": 2.0**-53, "float": 2.0**-24}
GAMMA = 32.0
STATUS = ESTIMATOR_STATUS


class Recording(LPVObserver):
    """The LPV observer, remembering every update's inputs and output (for the C to replay)."""

    def reset(self, q0, *, rate):
        super().reset(q0, rate=rate)
        self.q0 = np.array(q0, dtype=float)
        self.log: list[tuple[float, np.ndarray, np.ndarray, bool, float, np.ndarray]] = []

    def update(self, t, u_applied, measurement):
        q = super().update(t, u_applied, measurement)
        pose = np.array(measurement["pose"], dtype=float).reshape(3)
        valid = bool(np.asarray(measurement["pose_valid"]).reshape(-1)[0])
        gyro = float(np.asarray(measurement["gyro"]).reshape(-1)[0])
        self.log.append((float(t), np.array(u_applied, dtype=float), pose, valid, gyro, q.copy()))
        return q


class CEstimator:
    """One C build, compiled to a shared library and loaded."""

    def __init__(self, export, build_dir):
        real = ctypes.c_float if export.precision == "float" else ctypes.c_double
        lib = build_dir / f"libest_{export.precision}_{export.prefix}.so"
        subprocess.run(
            [CC, *STRICT_CFLAGS, "-Werror", "-fPIC", "-shared", "-o", str(lib), str(export.source), "-lm"],
            check=True,
            capture_output=True,
        )
        self.lib = ctypes.CDLL(str(lib))
        self.real, self.n = real, export.n_wheels
        self.State = estimator_state_type(real)
        self.s = self.State()
        p = export.prefix
        self._init = getattr(self.lib, f"{p}_estimator_init")
        self._update = getattr(self.lib, f"{p}_estimator_update")
        vec = ctypes.POINTER(real)
        self._init.argtypes = [ctypes.POINTER(self.State), vec]
        self._init.restype = None
        self._update.argtypes = [ctypes.POINTER(self.State), vec, vec, ctypes.c_int, real, vec]
        self._update.restype = ctypes.c_int

    def init(self, q0):
        self._init(ctypes.byref(self.s), (self.real * 6)(*map(float, q0)))

    def update(self, u, pose, valid, gyro):
        out = (self.real * 6)()
        status = self._update(
            ctypes.byref(self.s),
            (self.real * self.n)(*map(float, u)),
            (self.real * 3)(*map(float, pose)),
            int(valid),
            float(gyro),
            out,
        )
        return status, np.array(out[:], dtype=float)

    def snapshot(self):
        return bytes(self.s)

    def replay(self, q0, log):
        self.init(q0)
        out, statuses = [], []
        for _, u, pose, valid, gyro, _ in log:
            status, q = self.update(u, pose, valid, gyro)
            out.append(q)
            statuses.append(status)
        return np.array(out), np.array(statuses)


# -- fixtures ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def observer():
    return LPVObserver(RobotParams.paper(), sigma=2.0)


@pytest.fixture(scope="module")
def run(paper_design):
    """The Section 5 circle with the observer in the loop, 1.25 s at 1024 Hz (1281 samples). The heading is
    offset by pi - 0.2 so that it crosses pi within the run (the wrapped pose jumps from pi to -pi there;
    the paper's own heading reaches 0.8 rad in 2.5 s). The pose arrives every sample but for 30 %
    dropouts, with noise, the gyro with its noise and bias."""
    obs = Recording(RobotParams.paper(), sigma=2.0)
    sensors = SensorSuite(
        gyro=Gyro(rate=RATE),
        pose=PoseSensor(rate=RATE, latency=0.0, dropout_probability=0.3),
    )
    traj = omnilpv.Circle(heading_offset=math.pi - 0.2)
    result = omnilpv.simulate(paper_design, traj, duration=1.25, rate=RATE, sensors=sensors, estimator=obs)
    return obs, result


@pytest.fixture(scope="module")
def exports(observer, tmp_path_factory):
    root = tmp_path_factory.mktemp("estimator")
    out = {p: export_observer_c(observer, root / p, p, rate=RATE) for p in ("double", "float")}
    out["a"] = export_observer_c(observer, root / "a", "double", rate=RATE, prefix="est_a")
    out["b"] = export_observer_c(observer, root / "b", "float", rate=RATE, prefix="est_b")
    return out


@pytest.fixture(scope="module")
def builds(exports, tmp_path_factory):
    root = tmp_path_factory.mktemp("estimator-build")
    return {p: CEstimator(exports[p], root) for p in ("double", "float")}


def _bound(obs, q0, log, unit):
    """The bound of the module's docstring along the Python run, per sample: ``sum_j ||Phi(k, j)|| ||delta_j||``
    with ``Phi(k, j) = M_k ... M_{j+1}`` (Frobenius norms, which bound the spectral ones)."""
    K = obs.model.K
    eye = np.eye(6)

    def frozen(y, q):
        z = q.copy()
        z[4], z[5] = y[2], y[3]
        F = obs.error_matrix(z)
        s, c = math.sin(q[4]), math.cos(q[4])  # the smooth part of dc/dq: the heading's, at the same signs
        front = np.sign(q[1] * c + q[3] * s)
        normal = np.sign(-q[1] * s + q[3] * c)
        F[1, 4] += -K[0] * s * front - K[1] * c * normal
        F[3, 4] += K[0] * c * front - K[1] * s * normal
        return F

    phis = np.zeros((0, 6, 6))  # Phi(k, j) for every earlier j
    deltas: list[float] = []
    bounds = []
    q_prev, y_prev = q0, None
    for _, u, pose, valid, gyro, q in log:
        y = obs_measured(pose, valid, gyro, y_prev, q_prev)
        delta = unit * np.linalg.norm(q)
        if y_prev is None:
            delta += unit * np.linalg.norm(q0)
        else:
            ym = 0.5 * (y_prev + y)
            F0, Fm, F1 = frozen(y_prev, q_prev), frozen(ym, q_prev), frozen(y, q_prev)
            K1 = F0
            K2 = Fm @ (eye + 0.5 * H * K1)
            K3 = Fm @ (eye + 0.5 * H * K2)
            K4 = F1 @ (eye + H * K3)
            M = eye + H / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
            phis = np.einsum("ij,kjl->kil", M, phis)
            z = q_prev.copy()
            z[4], z[5] = y[2], y[3]
            A, B = lpv_matrices(lpv_scheduling(z, obs.model), obs.model)
            S = (
                np.linalg.norm(A) * np.linalg.norm(q_prev)
                + np.linalg.norm(B) * np.linalg.norm(u)
                + np.linalg.norm(obs.gain(z)) * (np.linalg.norm(y) + np.linalg.norm(q_prev))
                + np.linalg.norm(K)
            )
            delta += GAMMA * unit * H * S
        phis = np.concatenate([phis, eye[None]])
        deltas.append(delta)
        bounds.append(float(np.sqrt(np.einsum("kij,kij->k", phis, phis)) @ np.array(deltas)))
        q_prev, y_prev = q, y
    return np.array(bounds)


def obs_measured(pose, valid, gyro, last, q):
    ref = q[4] if last is None else last[2]
    if valid and np.all(np.isfinite(pose)):
        return np.array([pose[0], pose[1], ref + np.remainder(pose[2] - ref + np.pi, 2 * np.pi) - np.pi, gyro])
    if last is not None:
        return np.array([last[0], last[1], last[2], gyro])
    return np.array([q[0], q[2], q[4], gyro])


@pytest.fixture(scope="module")
def replays(run, builds):
    obs, _ = run
    python = np.array([entry[-1] for entry in obs.log])
    out = {}
    for precision, build in builds.items():
        c, statuses = build.replay(obs.q0, obs.log)
        d = c - python
        d[:, 4] = np.remainder(d[:, 4] + np.pi, 2 * np.pi) - np.pi  # the float build keeps its heading in (-pi, pi]
        out[precision] = (np.linalg.norm(d, axis=1), statuses, _bound(obs, obs.q0, obs.log, UNIT[precision]))
    return out


# -- the code itself -------------------------------------------------------------------------------------------


def test_writes_the_two_files_with_the_api_and_the_certificate(exports, observer):
    for precision in ("double", "float"):
        ex = exports[precision]
        assert sorted(p.name for p in ex.files) == sorted(ESTIMATOR_FILES)
        header, source = ex.header.read_text(), ex.source.read_text()
        for needle in (
            "void omnilpv_estimator_init(omnilpv_estimator_state *s, const omnilpv_real q0[6]);",
            f"int omnilpv_estimator_update(omnilpv_estimator_state *s, const omnilpv_real u[{observer.model.n_wheels}],",
            f"typedef {precision} omnilpv_real;",
            "#define OMNILPV_ESTIMATOR_RATE_HZ",
            f'#define OMNILPV_ESTIMATOR_SHA256 "{ex.observer_sha256}"',
        ):
            assert needle in header, needle
        for name, code in STATUS.items():
            assert f"#define OMNILPV_ESTIMATOR_STATUS_{name} {code}" in header
        assert "re-checked the LMIs" in source and "Frozen-pole claim" in source and "#error" in source
        assert f"real part < -sigma = -{observer.sigma:g}" in source
        included = set(re.findall(r'#include\s+[<"]([^>"]+)[>"]', header + source))
        assert included <= {"math.h", "stdint.h", "stddef.h", "omnilpv_estimator.h"}
        table = source[source.index("GAINS[") :].split("=", 1)[1].split(";", 1)[0]
        numbers = np.array([float(v.rstrip("f")) for v in re.findall(r"-?\d+\.\d*(?:e[+-]?\d+)?f?", table)])
        expected = observer.L.ravel()
        if precision == "float":
            numbers, expected = numbers.astype(np.float32), expected.astype(np.float32)
        np.testing.assert_array_equal(numbers, expected)


def test_the_wheel_count_comes_from_the_model(tmp_path):
    """A three-wheel base: ``u[3]``, and 3-entry input tables (no 4 hard-coded)."""
    three = RobotParams.from_mapping({"ring": {"angles_deg": [0, 120, 240], "radius": 0.1}})
    obs = LPVObserver(three, sigma=1.0)
    assert obs.model.n_wheels == 3
    ex = export_observer_c(obs, tmp_path / "three")
    assert ex.n_wheels == 3 and "const omnilpv_real u[3]," in ex.header.read_text()
    assert "#define N_WHEELS 3" in ex.source.read_text()
    proc = subprocess.run(
        [CC, *STRICT_CFLAGS, "-Werror", "-c", "-o", str(tmp_path / "e.o"), str(ex.source)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


@pytest.mark.parametrize("precision", ["double", "float"])
def test_compiles_strictly_without_a_warning_and_holds_no_mutable_globals(exports, precision, tmp_path):
    obj = tmp_path / "e.o"
    proc = subprocess.run(
        [CC, *STRICT_CFLAGS, "-Werror", "-c", "-o", str(obj), str(exports[precision].source)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert {"-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion"} <= set(STRICT_CFLAGS)
    symbols = _symbols(obj)
    assert not [s for s in symbols if s[-2] in "DdBbCGgSs"], symbols
    assert sorted(s[-1] for s in symbols if s[-2] == "T") == ["omnilpv_estimator_init", "omnilpv_estimator_update"]
    undefined = {s[-1].split("@")[0] for s in symbols if s[-2] == "U"}
    libm = {"sin", "cos", "sincos", "floor", "fabs", "fmod"}
    assert undefined <= libm | {f + "f" for f in libm}, undefined


def test_fast_math_is_refused(exports, tmp_path):
    proc = subprocess.run(
        [CC, *STRICT_CFLAGS, "-ffast-math", "-c", "-o", str(tmp_path / "e.o"), str(exports["double"].source)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode != 0 and "fast-math" in proc.stderr


def _symbols(obj):
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm not on PATH")
    out = subprocess.run([nm, str(obj)], capture_output=True, text=True, check=True).stdout
    return [line.split() for line in out.splitlines() if line.strip()]


def test_the_prefix_renames_every_symbol_and_two_builds_link_into_one_program(exports, tmp_path):
    objects = []
    for key, prefix in (("a", "est_a"), ("b", "est_b")):
        ex = exports[key]
        text = ex.header.read_text() + ex.source.read_text()
        assert not re.search(r"\bomnilpv_(?!estimator\.[ch]\b)|\bOMNILPV_", text)
        obj = tmp_path / f"{key}.o"
        subprocess.run([CC, *STRICT_CFLAGS, "-Werror", "-c", "-o", str(obj), str(ex.source)], check=True)
        external = [s[-1] for s in _symbols(obj) if s[-2].isupper() and s[-2] != "U"]
        assert external and all(name.startswith(prefix + "_") for name in external), external
        objects.append(obj)
    main = tmp_path / "main.c"
    main.write_text(
        '#include <stdio.h>\n#include "a/omnilpv_estimator.h"\n#include "b/omnilpv_estimator.h"\n'
        "int main(void) {\n"
        "    est_a_estimator_state sa; est_b_estimator_state sb;\n"
        "    const est_a_real qa[6] = {1.0, 0.0, 0.0, 0.0, 0.0, 0.0}, ua[4] = {1.0, 1.0, 1.0, 1.0}, pa[3] = {1.0, 0.0, 0.0};\n"
        "    const est_b_real qb[6] = {1.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f}, ub[4] = {1.0f, 1.0f, 1.0f, 1.0f};\n"
        "    const est_b_real pb[3] = {1.0f, 0.0f, 0.0f};\n"
        "    est_a_real oa[6]; est_b_real ob[6]; int k, status = 0;\n"
        "    est_a_estimator_init(&sa, qa); est_b_estimator_init(&sb, qb);\n"
        "    for (k = 0; k < 100; ++k) {\n"
        "        status |= est_a_estimator_update(&sa, ua, pa, 1, 0.1, oa);\n"
        "        status |= est_b_estimator_update(&sb, ub, pb, 1, 0.1f, ob);\n"
        "    }\n"
        '    printf("%d %.6f %.6f\\n", status, oa[5], (double)ob[5]);\n'
        "    return status;\n}\n"
    )
    shutil.copytree(exports["a"].out_dir, tmp_path / "a")
    shutil.copytree(exports["b"].out_dir, tmp_path / "b")
    exe = tmp_path / "both"
    proc = subprocess.run(
        [CC, *STRICT_CFLAGS, "-Werror", "-I", str(tmp_path), "-o", str(exe), str(main), *map(str, objects), "-lm"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30, check=True).stdout.split()
    assert out[0] == "0"
    assert float(out[1]) == pytest.approx(float(out[2]), abs=1e-4)  # the double and the float build agree


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="reads x86-64 assembly")
def test_the_float_build_does_no_double_arithmetic(exports):
    def asm(precision):
        return subprocess.run(
            [CC, *STRICT_CFLAGS, "-Werror", "-S", "-o", "-", str(exports[precision].source)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout

    pattern = (
        r"\b(?:v?(?:add|sub|mul|div|sqrt|min|max|comi|ucomi|fmadd\w*)sd|cvtss2sd|cvtsd2ss"
        r"|cvtsi2sd\w*|cvttsd2si\w*)\b"
    )
    single = asm("float")
    assert re.findall(pattern, single) == []
    assert not set(re.findall(r"call\s+(\w+)", single)) & {"sin", "cos", "sincos", "floor", "fabs", "fmod"}
    assert re.search(r"\bmulsd\b", asm("double"))  # the pattern does see double arithmetic


# -- the same numbers as LPVObserver.update -----------------------------------------------------------------------


def test_the_run_exercises_dropouts_wrapped_headings_and_the_spin_limit(run):
    obs, result = run
    valid = np.array([entry[3] for entry in obs.log])
    pose = np.array([entry[2] for entry in obs.log])
    assert len(obs.log) >= 1250
    assert 0.2 < 1 - valid.mean() < 0.4 and np.all(np.isnan(pose[~valid]))  # dropouts: NaN poses
    heading = pose[valid, 2]
    assert np.all((heading > -np.pi) & (heading <= np.pi))
    assert np.max(np.abs(np.diff(heading))) > 6.0  # the wrapped heading jumps from pi to -pi
    assert np.ptp(result.q_hat[:, 4]) > 3.0 and result.q_hat[:, 4].max() > np.pi  # the estimate's does not
    assert obs.outside > 0  # the start's turn spins beyond omega_max = 5 rad/s


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_c_estimate_is_lpvobserver_update_within_the_rounding_bound(replays, run, precision):
    """Every sample: ``||q_C - q_Python|| <= sum_j ||Phi(k, j)|| ||delta_j||`` (module docstring), and the
    flagged samples are exactly those whose |gyro| exceeds omega_max, as Python's ``outside`` counts them.
    Measured (gcc 12, x86-64): double 1.0e-15 against a bound of 2.3e-12; float 2.9e-6 against 1.2e-3."""
    obs, _ = run
    error, statuses, bound = replays[precision]
    assert np.all(error <= bound), float(np.max(error / np.maximum(bound, 1e-300)))
    gyro = np.array([entry[4] for entry in obs.log])
    flagged = np.abs(gyro) > obs.omega_max  # omega_max = 5 is a float32 too: the same test in both
    np.testing.assert_array_equal(statuses, np.where(flagged, STATUS["OUTSIDE_CERTIFIED_SET"], STATUS["OK"]))
    assert int(np.sum(flagged)) == obs.outside
    if precision == "double":
        assert error.max() <= 1e-12 * np.max(np.abs(run[1].q_hat))  # the bound, stated: rounding, not a slip


# -- status codes -----------------------------------------------------------------------------------------------


def _started(build, run, k=1000):
    """The build replayed to sample ``k`` of the run: a state in the middle of a run."""
    obs, _ = run
    build.replay(obs.q0, obs.log[:k])
    return obs.log[k]


@pytest.mark.parametrize("which", ["u", "gyro"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_and_leaves_the_state(builds, run, which, bad):
    build = builds["double"]
    _, u, pose, valid, gyro, _ = _started(build, run)
    before = build.snapshot()
    last = np.array(build.s.q[:])
    if which == "u":
        u = u.copy()
        u[2] = bad
    else:
        gyro = bad
    status, q_hat = build.update(u, pose, valid, gyro)
    assert status == STATUS["NONFINITE_INPUT"]
    assert build.snapshot() == before
    np.testing.assert_array_equal(q_hat, last)


def test_a_non_finite_pose_counts_as_no_pose_as_in_python(builds, run):
    build = builds["double"]
    _, u, _, _, gyro, _ = _started(build, run)
    before = build.snapshot()
    status, without = build.update(u, [1.0, 2.0, 3.0], 0, gyro)
    assert status == STATUS["OK"]
    ctypes.memmove(ctypes.byref(build.s), before, len(before))
    status, nan_pose = build.update(u, [1.0, math.nan, 3.0], 1, gyro)
    assert status == STATUS["OK"]
    np.testing.assert_array_equal(nan_pose, without)


def test_an_update_that_would_overflow_is_refused(builds):
    build = builds["double"]
    build.init(np.zeros(6))
    build.update(np.zeros(4), [0.0, 0.0, 0.0], 1, 0.0)
    before = build.snapshot()
    status, q_hat = build.update(np.full(4, 1e308), [1e308, -1e308, 0.0], 1, 0.0)
    assert status == STATUS["NONFINITE_ESTIMATE"]
    assert build.snapshot() == before and np.all(q_hat == 0.0)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_a_spin_beyond_omega_max_is_estimated_but_flagged(builds, run, observer, precision):
    """|gyro| > omega_max: status OUTSIDE_CERTIFIED_SET, the state advances and the counter counts it
    (that these estimates are Python's: the run's 300 flagged samples above); |gyro| = omega_max is inside."""
    build = builds[precision]
    _, u, pose, valid, _, _ = _started(build, run)
    samples, outside = build.s.samples, build.s.outside
    status, q_hat = build.update(u, pose, valid, observer.omega_max)
    assert status == STATUS["OK"]
    status, q_hat = build.update(u, pose, valid, -1.01 * observer.omega_max)
    assert status == STATUS["OUTSIDE_CERTIFIED_SET"]
    assert build.s.samples == samples + 2 and build.s.outside == outside + 1
    assert np.all(np.isfinite(q_hat))
    np.testing.assert_array_equal(q_hat, np.array(build.s.q[:]))


# -- bad input --------------------------------------------------------------------------------------------------


def test_bad_options_and_a_tampered_observer_are_refused(observer, tmp_path):
    with pytest.raises(omnilpv.ConfigError, match="precision"):
        export_observer_c(observer, tmp_path / "a", "half")
    with pytest.raises(omnilpv.ConfigError, match="prefix"):
        export_observer_c(observer, tmp_path / "b", prefix="Bad-Prefix")
    with pytest.raises(omnilpv.ConfigError, match="too low"):  # gains of 34: RK4 at 1 Hz diverges
        export_observer_c(observer, tmp_path / "c", rate=1.0)
    tampered = LPVObserver.from_dict(observer.to_dict())
    tampered.dual_gains = -tampered.dual_gains  # what to_dict writes: the sign flipped, unstable
    with pytest.raises(omnilpv.CertificateError):
        export_observer_c(tampered, tmp_path / "d")
    assert not any((tmp_path / x).exists() for x in "abcd")


# -- beside the controller: one folder, one manifest, one program -------------------------------------------


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_estimator_beside_the_controller_compiles_in_one_program_in_either_order(
    paper_design, observer, precision, tmp_path
):
    from omnilpv.export import C_FILES, export_c

    out = export_c(paper_design, tmp_path / "c", precision, observer=observer)
    names = sorted(p.name for p in out.files)
    assert names == sorted((*C_FILES, *ESTIMATOR_FILES))
    import json

    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert set(ESTIMATOR_FILES) <= {f["path"] for f in manifest["files"]}  # owned, like the controller's files
    for first, second in (("controller", "estimator"), ("estimator", "controller")):
        main = tmp_path / "c" / f"both_{first}.c"
        main.write_text(
            f'#include "omnilpv_{first}.h"\n#include "omnilpv_{second}.h"\n'
            "int main(void) { omnilpv_real x = (omnilpv_real)1; return (int)(x - (omnilpv_real)1); }\n"
        )
        proc = subprocess.run(
            [CC, *STRICT_CFLAGS, "-Werror", "-c", "-o", str(tmp_path / "both.o"), str(main)],
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_a_controller_and_an_estimator_of_two_precisions_under_one_prefix_do_not_compile(
    paper_design, observer, tmp_path
):
    from omnilpv.export import export_c

    export_c(paper_design, tmp_path / "d", "double")
    export_observer_c(observer, tmp_path / "f", "float")
    main = tmp_path / "mixed.c"
    main.write_text('#include "omnilpv_controller.h"\n#include "omnilpv_estimator.h"\nint main(void) { return 0; }\n')
    proc = subprocess.run(
        [
            CC,
            *STRICT_CFLAGS,
            f"-I{tmp_path / 'd'}",
            f"-I{tmp_path / 'f'}",
            "-c",
            "-o",
            str(tmp_path / "m.o"),
            str(main),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode != 0 and "omnilpv_estimator_real_is_float" in proc.stderr


def test_an_estimator_export_never_writes_into_a_controller_folder(paper_design, observer, tmp_path):
    from omnilpv.errors import ConfigError
    from omnilpv.export import export_c

    export_c(paper_design, tmp_path / "c", "double")
    before = {p.name: p.read_bytes() for p in (tmp_path / "c").iterdir()}
    with pytest.raises(ConfigError):
        export_observer_c(observer, tmp_path / "c", "double")
    assert {p.name: p.read_bytes() for p in (tmp_path / "c").iterdir()} == before
    three = LPVObserver(RobotParams.from_mapping({"ring": {"angles_deg": [90.0, 210.0, 330.0], "radius": 0.15}}))
    with pytest.raises(ConfigError, match="3 wheels, the design's 4"):
        export_c(paper_design, tmp_path / "e", "double", observer=three)


def test_the_command_writes_the_observer_beside_the_controller_and_refuses_bad_options(paper_design, tmp_path, capsys):
    from omnilpv.cli import main

    design = paper_design.save(tmp_path / "gains.json")
    assert main(["export-c", "--design", str(design), "--out", str(tmp_path / "c"), "--observer-sigma", "2"]) == 0
    assert all((tmp_path / "c" / name).is_file() for name in ESTIMATOR_FILES)
    header = (tmp_path / "c" / "omnilpv_estimator.h").read_text()
    assert "OMNILPV_ESTIMATOR_RATE_HZ 1000" in header
    capsys.readouterr()
    for bad in (["--observer-sigma", "0"], ["--observer-sigma", "nan"], ["--observer-omega-max", "-1"]):
        assert main(["export-c", "--design", str(design), "--out", str(tmp_path / "x"), *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and bad[0] in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "x").exists()
