"""The generated C controller compiled with the system's compiler and run from Python (ctypes).
:class:`CController` loads ``omnilpv_controller.c`` as a shared library; the engine closes
the loop with it around omnilpv's own plant (the compiled kernel's RK4), sample for sample like
the other engines. Importing this module registers it as ``simulate(..., engine="c")`` (double)
and ``engine="c-float"``, so the C code and the simulation can be compared number by number.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from ..control.design import Design, is_paper_model
from ..errors import ConfigError, SimulationError
from ..robot.params import RobotParams
from ..sim.base_kernels import base_hold
from ..sim.kernels import robot_rk4
from ..sim.runs import base_plant_rows
from ..sim.simulate import register_engine
from .c import STATUS, STRICT_CFLAGS, CExport, export_c, find_c_compiler
from .c_estimator import ESTIMATOR_STATUS, EstimatorExport

__all__ = ["CController", "CEstimator", "estimator_state_type", "compile_shared", "run_c", "CompilerNotFound"]

_STATUS_NAMES = {code: name.lower().replace("_", " ") for name, code in STATUS.items()}


class CompilerNotFound(ConfigError):
    """No C compiler (cc, gcc, clang) on PATH."""


def _compiler(compiler: str | None) -> str:
    found = compiler or find_c_compiler()
    if found is None or shutil.which(found) is None:
        raise CompilerNotFound(
            f"no C compiler found (looked for {compiler or 'cc, gcc, clang'} on PATH); "
            "install gcc or clang, or pass compiler="
        )
    return found


def compile_shared(
    export: CExport | EstimatorExport,
    library: str | Path,
    *,
    compiler: str | None = None,
    extra_flags: tuple[str, ...] = (),
) -> Path:
    """Compile the exported controller (or estimator) into the shared library ``library`` with the strict flags and -Werror.

    Raises :class:`ConfigError` with the compiler's first lines when it fails (a warning fails too).
    """
    cc = _compiler(compiler)
    library = Path(library)
    cmd = [
        cc,
        *STRICT_CFLAGS,
        "-Werror",
        "-fPIC",
        "-shared",
        *extra_flags,
        "-o",
        str(library),
        str(export.source),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise ConfigError(
            f"compiling {export.source} failed ({' '.join(cmd)}): " + " | ".join(proc.stderr.strip().splitlines()[:5])
        )
    return library


def _state_type(real: Any, n_wheels: int = 4) -> type:
    """Mirror of ``omnilpv_state`` (the layout of omnilpv_controller.h) for one precision and number of wheels."""
    return type(
        f"omnilpv_state_{real.__name__}_{n_wheels}",
        (ctypes.Structure,),
        {
            "_fields_": [
                ("qr", real * 6),
                ("ur", real * n_wheels),
                ("qr_carry", real * 3),
                ("region", ctypes.c_int32),
                ("saturated", ctypes.c_uint32),
                ("samples", ctypes.c_uint64),
            ]
        },
    )


def estimator_state_type(real: Any) -> type:
    """Mirror of ``omnilpv_estimator_state`` (the layout of omnilpv_estimator.h) for one precision."""
    return type(
        f"omnilpv_estimator_state_{real.__name__}",
        (ctypes.Structure,),
        {
            "_fields_": [
                ("q", real * 6),
                ("y", real * 4),
                ("started", ctypes.c_int32),
                ("samples", ctypes.c_uint64),
                ("outside", ctypes.c_uint64),
            ]
        },
    )


#: Loaded libraries by (source checksum, compiler): a library cannot be unloaded safely, so the same
#: code (one design, precision and rate: a campaign's thousand runs) is compiled and mapped once.
_LIBRARIES: dict[tuple[str, str], ctypes.CDLL] = {}


def _load(export: CExport | EstimatorExport, compiler: str | None) -> ctypes.CDLL:
    cc = _compiler(compiler)
    key = (hashlib.sha256(export.source.read_bytes()).hexdigest(), cc)
    if key not in _LIBRARIES:
        build = Path(tempfile.mkdtemp(prefix="omnilpv-c-"))
        try:
            library = compile_shared(export, build / f"lib{export.source.stem}.so", compiler=cc)
            _LIBRARIES[key] = ctypes.CDLL(str(library))  # stays mapped after the file is removed
        finally:
            shutil.rmtree(build, ignore_errors=True)
    return _LIBRARIES[key]


class CController:
    """The exported controller, compiled and loaded: ``init(qr0)``, then ``step(q, pd, dpd, ddpd)``.

    Parameters
    ----------
    export
        What :func:`export_c` wrote.
    compiler
        C compiler to use; ``cc``, ``gcc`` or ``clang`` from PATH by default.
    """

    def __init__(self, export: CExport, *, compiler: str | None = None) -> None:
        self.export = export
        self.precision = export.precision
        self.dtype = np.float32 if export.precision == "float" else np.float64
        real = ctypes.c_float if export.precision == "float" else ctypes.c_double
        self._lib = _load(export, compiler)
        pointer = self._pointer = ctypes.POINTER(real)
        self._state = _state_type(real, export.n_wheels)()
        self._init = getattr(self._lib, f"{export.prefix}_init")
        self._init.argtypes = [ctypes.c_void_p, pointer]
        self._init.restype = None
        self._step = getattr(self._lib, f"{export.prefix}_step")
        self._step.argtypes = [ctypes.c_void_p, pointer, pointer, pointer, pointer, pointer]
        self._step.restype = ctypes.c_int
        self._buffers = [np.zeros(n, dtype=self.dtype) for n in (6, 3, 3, 3, export.n_wheels)]
        self._pointers = [b.ctypes.data_as(pointer) for b in self._buffers]
        self._state_ref = ctypes.byref(self._state)

    def init(self, qr0: np.ndarray) -> None:
        """``omnilpv_init``: the reference model starts at ``qr0``."""
        start = np.ascontiguousarray(qr0, dtype=self.dtype)
        if start.shape != (6,):
            raise ConfigError(f"qr0 must have 6 entries, got shape {start.shape}")
        self._init(self._state_ref, start.ctypes.data_as(self._pointer))

    def step(self, q: np.ndarray, pd: np.ndarray, dpd: np.ndarray, ddpd: np.ndarray) -> tuple[int, np.ndarray]:
        """``omnilpv_step``: the status and the ``n_wheels`` voltages (a copy)."""
        bq, bp, bdp, bddp, bu = self._buffers
        bq[:], bp[:], bdp[:], bddp[:] = q, pd, dpd, ddpd
        status = self._step(self._state_ref, *self._pointers)
        return int(status), bu.astype(float)

    def step_into(self, q: np.ndarray, dpd_ddpd: np.ndarray, pd: np.ndarray, u: np.ndarray) -> int:
        """:meth:`step` without allocation: ``dpd_ddpd`` = (dpd, ddpd), voltages written into ``u``."""
        bq, bp, bdp, bddp, bu = self._buffers
        bq[:] = q
        bp[:] = pd
        bdp[:] = dpd_ddpd[:3]
        bddp[:] = dpd_ddpd[3:]
        status = self._step(self._state_ref, *self._pointers)
        u[:] = bu
        return int(status)

    @property
    def qr(self) -> np.ndarray:
        """The reference-model state (at the next sample), as the C holds it: heading in (-pi, pi]."""
        return np.array(self._state.qr[:], dtype=float)

    @property
    def qr_carry(self) -> np.ndarray:
        """The rounding the C carries for the reference's x, y and heading (``qr - carry`` is the sum)."""
        return np.array(self._state.qr_carry[:], dtype=float)

    @property
    def ur(self) -> np.ndarray:
        return np.array(self._state.ur[:], dtype=float)

    @property
    def region(self) -> int:
        return int(self._state.region)

    @property
    def saturated(self) -> int:
        """Bit mask of the wheels clipped at the last sample."""
        return int(self._state.saturated)

    @property
    def samples(self) -> int:
        return int(self._state.samples)


class CEstimator:
    """The exported LPV observer (:func:`omnilpv.export.export_observer_c`), compiled and loaded, as an
    estimator of :func:`omnilpv.simulate` (``reset(q0, rate=...)``, ``update(t, u_applied, measurement)``).

    It reads the measurement's ``"pose"``, ``"pose_valid"`` and ``"gyro"`` (:class:`~omnilpv.estimation.SensorSuite`
    with a pose at the control rate), and steps the C's fixed hold ``1 / rate_hz``; ``outside`` counts the
    samples whose spin left the certified ``omega_max``. A non-finite input or estimate, which the C refuses,
    raises :class:`~omnilpv.errors.SimulationError`.

    Parameters
    ----------
    export
        What :func:`~omnilpv.export.export_observer_c` (or ``export_c(observer=...)``) wrote.
    compiler
        C compiler to use; ``cc``, ``gcc`` or ``clang`` from PATH by default.
    """

    def __init__(self, export: EstimatorExport, *, compiler: str | None = None) -> None:
        if not isinstance(export, EstimatorExport):
            raise ConfigError(f"export must be an EstimatorExport (export_observer_c), got {type(export).__name__}")
        self.export = export
        real = ctypes.c_float if export.precision == "float" else ctypes.c_double
        self._real = real
        self._lib = _load(export, compiler)
        self._state = estimator_state_type(real)()
        vec = ctypes.POINTER(real)
        self._init = getattr(self._lib, f"{export.prefix}_estimator_init")
        self._init.argtypes = [ctypes.c_void_p, vec]
        self._init.restype = None
        self._update = getattr(self._lib, f"{export.prefix}_estimator_update")
        self._update.argtypes = [ctypes.c_void_p, vec, vec, ctypes.c_int, real, vec]
        self._update.restype = ctypes.c_int
        self._u, self._pose, self._out = (real * export.n_wheels)(), (real * 3)(), (real * 6)()
        self.outside = 0

    def reset(self, q0: np.ndarray, *, rate: float) -> None:
        if not abs(float(rate) - self.export.rate_hz) <= 1e-12 * self.export.rate_hz:
            raise ConfigError(
                f"the C estimator was exported for {self.export.rate_hz:g} Hz and steps 1 / that; the loop runs at "
                f"{float(rate):g} Hz: export it at the loop's rate"
            )
        start = (self._real * 6)(*(float(v) for v in np.asarray(q0, dtype=float).reshape(6)))
        self._init(ctypes.byref(self._state), start)
        self.outside = 0

    def update(self, t: float, u_applied: np.ndarray, measurement: Any) -> np.ndarray:
        u = np.asarray(u_applied, dtype=float).reshape(-1)
        if u.shape != (self.export.n_wheels,):
            raise ConfigError(f"u_applied must be {self.export.n_wheels} voltages, got shape {u.shape}")
        pose = np.asarray(measurement["pose"], dtype=float).reshape(3)
        valid = bool(np.asarray(measurement.get("pose_valid", [True])).reshape(-1)[0])
        gyro = float(np.asarray(measurement["gyro"], dtype=float).reshape(-1)[0])
        self._u[:] = [float(v) for v in u]
        self._pose[:] = [float(v) if np.isfinite(v) else 0.0 for v in pose]
        status = self._update(ctypes.byref(self._state), self._u, self._pose, int(valid), gyro, self._out)
        if status in (ESTIMATOR_STATUS["NONFINITE_INPUT"], ESTIMATOR_STATUS["NONFINITE_ESTIMATE"]):
            raise SimulationError(f"the C estimator refused the sample at t = {t:g} s (status {status})")
        if status == ESTIMATOR_STATUS["OUTSIDE_CERTIFIED_SET"]:
            self.outside += 1
        return np.array(self._out[:], dtype=float)


class _LoopController:
    """The C controller behind the Python :class:`~omnilpv.control.Controller`'s loop interface (``init``,
    ``step -> u``, ``status``, ``qr``, ``ur``, ``saturated``), for the loop with sensors and an estimator. Its
    ``qr`` heading is unwrapped as the other engines hold it (the C keeps it in (-pi, pi])."""

    def __init__(self, design: Design, rate: float, precision: str) -> None:
        with tempfile.TemporaryDirectory(prefix="omnilpv-export-") as folder:
            self._c = CController(export_c(design, folder, precision, rate=rate))  # type: ignore[arg-type]
        self.status = 0
        self._heading = 0.0

    def init(self, qr0: np.ndarray) -> None:
        self._c.init(qr0)
        self._heading = float(qr0[4])

    def step(self, q: np.ndarray, pd: np.ndarray, dpd: np.ndarray, ddpd: np.ndarray) -> np.ndarray:
        self.status, u = self._c.step(q, pd, dpd, ddpd)
        return u

    @property
    def qr(self) -> np.ndarray:
        qr = self._c.qr
        wrapped = qr[4] - self._c.qr_carry[2]
        self._heading += float(np.remainder(wrapped - self._heading + np.pi, 2 * np.pi) - np.pi)
        qr[4] = self._heading
        return qr

    @property
    def ur(self) -> np.ndarray:
        return self._c.ur

    @property
    def saturated(self) -> int:
        return self._c.saturated


@njit(cache=True, error_model="numpy", fastmath={"contract", "arcp", "nsz"})
def _plant_hold(plant_coef, q, u, h, substeps):
    """The compiled kernel's robot RK4 over one hold interval (``substeps`` steps of ``h``)."""
    for _ in range(substeps):
        robot_rk4(plant_coef, q, u, h, 0.0, 0.0, False)


def _run_c(
    design: Design,
    plant: RobotParams,
    dt: float,
    substeps: int,
    desired_rates: np.ndarray,
    q0: np.ndarray,
    qr0: np.ndarray,
    *,
    desired: np.ndarray | None = None,
    precision: str = "double",
    rate: float | None = None,
    compiler: str | None = None,
) -> tuple[np.ndarray, ...]:
    """The C-controller loop on validated arrays: ``(q, qr, u, ur, saturated)``, row ``k`` at ``t_k``.

    The arguments are those of the simulation's engines (``desired_rates[k] = (dp, ddp)`` at
    ``t_k + dt/2``); ``desired[k]`` is the desired pose at ``t_k`` (zeros when not given: the
    law does not use it). ``rate`` is the controller rate ``1 / dt`` as the caller wrote it
    (so that the C code's sample period is the caller's ``dt`` to the last bit).
    """
    n = desired_rates.shape[0]
    poses = np.zeros((n, 3)) if desired is None else desired
    with tempfile.TemporaryDirectory(prefix="omnilpv-export-") as folder:
        exported = export_c(design, folder, precision, rate=1.0 / dt if rate is None else rate)  # type: ignore[arg-type]
        controller = CController(exported, compiler=compiler)
    controller.init(qr0)
    ring = is_paper_model(design.params)
    n_wheels = design.params.n_wheels
    # the plant: the ring's kernel RK4, or the compiled loop's of any base on the model of its wheels
    coef = np.array(plant.coefficients().as_array(), dtype=np.float64) if ring else base_plant_rows([plant])[0]
    out_q, out_qr = np.empty((n, 6)), np.empty((n, 6))
    out_u, out_ur = np.empty((n, n_wheels)), np.empty((n, n_wheels))
    out_sat = np.empty(n, dtype=bool)
    q = np.array(q0, dtype=np.float64)
    u = np.empty(n_wheels)
    h = dt / substeps
    healthy, levels = np.zeros((n_wheels, 7)), np.zeros(n_wheels)
    carry = np.empty(n)
    for k in range(n):
        out_q[k] = q
        out_qr[k] = controller.qr
        carry[k] = controller.qr_carry[2]
        status = controller.step_into(q, desired_rates[k], poses[k], u)
        if status != 0:
            raise SimulationError(
                f"the C controller refused the sample at t = {k * dt:g} s (status {status}: "
                f"{_STATUS_NAMES.get(status, 'unknown')}); the loop left what the controller accepts"
            )
        out_u[k] = u
        out_ur[k] = controller.ur
        out_sat[k] = controller.saturated != 0
        if k < n - 1:
            if ring:
                _plant_hold(coef, q, u, h, substeps)
            else:  # the healthy plant of the compiled loop of any base (its fault rows unread)
                base_hold(coef, n_wheels, q, u, dt, substeps, 0.0, 0.0, False, healthy, levels, False)
            if not np.all(np.isfinite(q)):
                raise SimulationError(f"the closed loop diverged at t = {(k + 1) * dt:g} s (non-finite robot state)")
    # the C keeps its reference heading in (-pi, pi]; the result holds it unwrapped, as the other engines
    # do: the carried rounding put back (float's compensated sum), then the 2 pi jumps of the wraps removed
    heading = out_qr[:, 4] - carry
    out_qr[:, 4] = np.unwrap(heading) + (float(qr0[4]) - heading[0] if n else 0.0)
    return out_q, out_qr, out_u, out_ur, out_sat


def run_c(*args: Any, **kwargs: Any) -> tuple[np.ndarray, ...]:
    """Deprecated: run the C controller with ``omnilpv.simulate(design, engine="c")`` (or ``"c-float"``)."""
    warnings.warn(
        'run_c is deprecated; use omnilpv.simulate(design, engine="c") or engine="c-float"',
        DeprecationWarning,
        stacklevel=2,
    )
    return _run_c(*args, **kwargs)


register_engine(
    "c",
    functools.partial(_run_c, precision="double"),
    controller=functools.partial(_LoopController, precision="double"),
)
register_engine(
    "c-float",
    functools.partial(_run_c, precision="float"),
    controller=functools.partial(_LoopController, precision="float"),
)
