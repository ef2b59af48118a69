"""C99 code generation: the certified LPV observer as ``omnilpv_estimator.h`` / ``.c``, its own unit beside
the controller's (:mod:`omnilpv.export.c`).

The generated ``omnilpv_estimator_update`` is :meth:`omnilpv.estimation.LPVObserver.update`, operation for
operation: the measurement ``y = (x, y, theta, omega)`` (the heading unwrapped next to the last one, a sample
without a valid pose keeps the last pose), then one RK4 step over the hold of ``q' = A q + B u + c(q) +
L (y - C q)`` with ``A, B`` of :func:`omnilpv.robot.errormodel.lpv_matrices` and the vertex gains interpolated
multilinearly, both scheduled on the measured heading and spin, the measurement interpolated linearly over
the hold and the voltages held. The hold is fixed, ``1 / rate``.

The gains written are those of a certificate checked again on export: :meth:`LPVObserver.from_dict` of the
observer's own :meth:`~LPVObserver.to_dict` rebuilds the vertex systems from the robot and re-checks the LMIs
(a tampered or stale observer raises :class:`~omnilpv.errors.CertificateError` and nothing is written).

The discipline is the controller's: the state in a struct the caller owns, ``static const`` tables
printed with round-trip precision, no heap, only ``<math.h>``, ``<stdint.h>``, ``<stddef.h>``; the float
build spells every literal with ``f`` and calls the ``float`` libm functions, so it does no double
arithmetic; ``-ffast-math`` is refused with ``#error``; every symbol carries the prefix.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .._version import __version__
from ..errors import ConfigError
from ..estimation.observer import LPVObserver
from ..io import write_text
from ..outputs import output_folder
from ..robot.errormodel import lpv_coordinates, lpv_full, lpv_state_matrix
from ..robot.model import SIGN_DEADBAND
from ..validate import number
from .c_text import (
    DEFAULT_PREFIX,
    FLOAT_SIGN_DEADBAND,
    HEADING_WRAP_TURNS,
    MAX_RATE,
    MIN_RATE,
    c_array,
    c_literal,
    check_prefix,
    fill_template,
    float_spelling,
    rename_symbols,
    template_text,
)

__all__ = [
    "export_observer_c",
    "generate_observer_c",
    "EstimatorExport",
    "ESTIMATOR_FILES",
    "ESTIMATOR_STATUS",
    "rk4_vertex_radius",
]

#: The files :func:`export_observer_c` writes.
ESTIMATOR_FILES = ("omnilpv_estimator.h", "omnilpv_estimator.c")

#: The status codes of ``omnilpv_estimator_update`` (``OMNILPV_ESTIMATOR_STATUS_<NAME>`` in the header), the
#: controller's numbers where the meaning is the same. NONFINITE_INPUT and NONFINITE_ESTIMATE leave the state
#: as it was; OUTSIDE_CERTIFIED_SET (``|gyro| > omega_max``) still produces the estimate and advances.
ESTIMATOR_STATUS = {"OK": 0, "NONFINITE_INPUT": 1, "NONFINITE_ESTIMATE": 2, "OUTSIDE_CERTIFIED_SET": 3}

#: The states the measurement ``y`` reads (x, y, theta, omega), as :data:`omnilpv.estimation.observer.MEASURED`.
_MEASURED = (0, 2, 4, 5)


@dataclass(frozen=True)
class EstimatorExport:
    """What :func:`export_observer_c` wrote.

    Attributes
    ----------
    out_dir : Path
        The folder.
    files : tuple of Path
        ``omnilpv_estimator.h``, ``omnilpv_estimator.c``.
    precision : str
        ``"double"`` or ``"float"``.
    rate_hz : float
        The sample rate: each update integrates over ``1 / rate_hz``.
    observer_sha256 : str
        SHA-256 of the re-checked observer's :meth:`~LPVObserver.to_dict` (canonical JSON), also
        ``OMNILPV_ESTIMATOR_SHA256``.
    prefix : str
        Symbol prefix (``omnilpv``: ``omnilpv_estimator_update``, ``OMNILPV_ESTIMATOR_RATE_HZ``).
    n_wheels : int
        Length of the voltage vector ``u`` of an update.
    """

    out_dir: Path
    files: tuple[Path, ...]
    precision: str
    rate_hz: float
    observer_sha256: str
    prefix: str = DEFAULT_PREFIX
    n_wheels: int = 4

    @property
    def header(self) -> Path:
        return self.out_dir / "omnilpv_estimator.h"

    @property
    def source(self) -> Path:
        return self.out_dir / "omnilpv_estimator.c"


def observer_sha256(observer: LPVObserver) -> str:
    """SHA-256 of the observer's :meth:`~LPVObserver.to_dict`, as canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(observer.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def rk4_vertex_radius(observer: LPVObserver, rate: float) -> float:
    """The largest spectral radius, over the vertices of the box, of one RK4 step of length ``1 / rate`` of the
    frozen error dynamics ``e' = (A_i - L_i C) e``: below one is necessary for the integrated observer to keep
    the certified decay (not sufficient: the schedule varies, and the RK4 map is not the flow)."""
    h = 1.0 / float(rate)
    A = lpv_state_matrix(lpv_full(observer.box.vertices(), observer.model), observer.model)
    F = A.copy()
    F[:, :, list(_MEASURED)] -= observer.L
    eye = np.eye(6)
    worst = 0.0
    for Fi in F:
        Z = h * Fi
        R = eye + Z @ (eye + Z @ (eye / 2 + Z @ (eye / 6 + Z / 24)))
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(R)))))
    return worst


# ---------------------------------------------------------------------------------------------------------------
# spelling the numbers and the code of one precision


def _coordinates(n_axes: int, axes: tuple[int, ...]) -> str:
    """``Box.coordinates(th[axes], clip=True)`` unrolled: ``t_k`` per axis, ``g[v]`` their products in the
    same order (first axis most significant, the product taken from the first axis on)."""
    if n_axes == 0:
        return "    g[0] = 1.0;"
    lines = ["    {", f"        omnilpv_real t[{n_axes}];"]
    for k, axis in enumerate(axes):
        lines.append(f"        t[{k}] = unit_clip((th[{axis}] - BOX_LO[{k}]) / (BOX_HI[{k}] - BOX_LO[{k}]));")
    for v in range(2**n_axes):
        factors = [f"t[{k}]" if (v >> (n_axes - 1 - k)) & 1 else f"(1.0 - t[{k}])" for k in range(n_axes)]
        lines.append(f"        g[{v}] = {' * '.join(factors)};")
    lines.append("    }")
    return "\n".join(lines)


def _certified(obs: LPVObserver, rate: float, radius: float) -> str:
    spin = (
        f"|omega| <= omega_max = {obs.omega_max:g} rad/s (the box spans the scheduling variables of every heading "
        "and of those spins)"
        if obs.model.structure == "paper"
        else "every spin (the rigid structure has no omega in A)"
    )
    lines = [
        "Certificate. The vertex gains L_i come from the LMIs of the observer (the dual of the controller's,",
        "one common Lyapunov matrix P = X^-1, region Re z < -sigma), and were checked again, independently,",
        "on export: LPVObserver.from_dict(observer.to_dict()) rebuilt the vertex systems from the robot and",
        "re-checked the LMIs; the tables below are the gains of that re-checked certificate.",
        f"It covers the observer's error dynamics e' = (A(theta) - L(theta) C) e for {spin}.",
        "Frozen-pole claim: at every such (theta, omega), frozen, every eigenvalue of A(theta) - L(theta) C",
        f"has real part < -sigma = -{obs.sigma:g} 1/s.",
        "Lyapunov claim: V = e^T P e decreases at 2 sigma along those dynamics however theta varies in the box,",
        f"so ||e(t)|| <= sqrt(cond P) exp(-sigma t) ||e(0)||, sqrt(cond P) = {obs.overshoot:.6g}.",
        "Not certified: the Coulomb mismatch c(q) - c(q_hat) (zero for a robot without Coulomb friction),",
        "measurement noise, latency and dropouts (the last pose held), a model mismatch, samples with",
        "|gyro| > omega_max (flagged OMNILPV_ESTIMATOR_STATUS_OUTSIDE_CERTIFIED_SET), and the sampled-data",
        f"discretisation: RK4 with h = 1 / {rate:g} s; at this h one RK4 step of each vertex system",
        f"A_i - L_i C has spectral radius <= {radius:.6g} (below 1 is necessary, not sufficient), and",
        f"rounding (exp(-sigma h) = {math.exp(-obs.sigma / rate):.9g} per step contracts it).",
    ]
    return "\n".join(" * " + line for line in lines)


def generate_observer_c(
    observer: LPVObserver,
    *,
    precision: str = "double",
    rate: float = 1000.0,
    prefix: str = DEFAULT_PREFIX,
) -> dict[str, str]:
    """The text of both files, by file name (nothing is written). Raises :class:`ConfigError` for a bad
    option or a rate too low for the RK4 step, :class:`~omnilpv.errors.CertificateError` when the observer's
    certificate fails its re-check."""
    if not isinstance(observer, LPVObserver):
        raise ConfigError(f"observer must be an omnilpv LPVObserver, got {type(observer).__name__}")
    if precision not in ("double", "float"):
        raise ConfigError(f"precision must be 'double' or 'float', got {precision!r}")
    prefix = check_prefix(prefix)
    rate = number("rate", rate, minimum=MIN_RATE, maximum=MAX_RATE, unit="Hz")
    obs = LPVObserver.from_dict(observer.to_dict(), source="observer")  # the certificate, checked again
    radius = rk4_vertex_radius(obs, rate)
    if not radius < 1.0:
        raise ConfigError(
            f"rate {rate:g} Hz is too low for the observer's gains: one RK4 step of a vertex error system has "
            f"spectral radius {radius:.4g} >= 1 (the integrated estimate would diverge); raise the rate"
        )
    single = precision == "float"
    model, box = obs.model, obs.box
    axes = lpv_coordinates(model)
    n_axes = len(axes)
    L = np.asarray(obs.L, dtype=float)
    if L.shape != (2**n_axes, 6, len(_MEASURED)):
        raise RuntimeError(f"unexpected vertex gains of shape {L.shape} for a box of {n_axes} axes")
    sha = observer_sha256(observer)
    two_pi = float(np.float32(2.0 * math.pi)) if single else 2.0 * math.pi
    turns = HEADING_WRAP_TURNS[precision]
    n = model.n_wheels
    lit = lambda x: c_literal(x, single)  # noqa: E731
    bounds = (box.lower, box.upper) if n_axes else (np.zeros(1), np.ones(1))
    status = {f"STATUS_{k}": str(v) for k, v in ESTIMATOR_STATUS.items()}
    header = fill_template(
        template_text("omnilpv_estimator.h.in"),
        VERSION=__version__,
        SIGMA=f"{obs.sigma:g}",
        OMEGA_MAX_TEXT=f"{obs.omega_max:g}",
        N_WHEELS=str(n),
        N_WHEELS_MINUS_1=str(n - 1),
        STRUCTURE=model.structure,
        OBSERVER_SHA256=sha,
        PRECISION=precision,
        REAL_T="float" if single else "double",
        RATE_HZ=lit(rate),
        SIGMA_LIT=lit(obs.sigma),
        OMEGA_MAX=lit(obs.omega_max),
        SPIN_LIMITED="1" if model.structure == "paper" else "0",
        HEADING_WRAP=lit(turns * math.pi),
        PREFIX=prefix,
        **status,
    )
    P, Bb, K = model.P, model.Bb, model.K
    source = fill_template(
        template_text("omnilpv_estimator.c.in"),
        VERSION=__version__,
        OBSERVER_SHA256=sha,
        PRECISION=precision,
        CERTIFIED=_certified(obs, rate, radius),
        N_WHEELS=str(n),
        N_VERTICES=str(2**n_axes),
        P00=lit(P[0, 0]),
        P01=lit(P[0, 1]),
        P11=lit(P[1, 1]),
        P02=lit(P[0, 2]),
        P12=lit(P[1, 2]),
        P20=lit(P[2, 0]),
        P21=lit(P[2, 1]),
        P22=lit(P[2, 2]),
        BX=c_array(Bb[0], single),
        BY=c_array(Bb[1], single),
        BW=c_array(Bb[2], single),
        KX=lit(K[0]),
        KY=lit(K[1]),
        KW=lit(K[2]),
        SPIN_IN_A="1" if model.structure == "paper" else "0",
        SKEWED="1" if P[0, 1] != 0.0 else "0",
        COUPLED="1" if model.coupled else "0",
        DT=lit(1.0 / rate),
        SIGN_DEADBAND=lit(FLOAT_SIGN_DEADBAND if single else SIGN_DEADBAND),
        OMEGA_MAX=lit(obs.omega_max),
        PI=lit(math.pi),
        TWO_PI=lit(two_pi),
        WRAP_HALF=lit(turns * two_pi / 2.0),
        WRAP_SPAN=lit(turns * two_pi),
        AXES=", ".join(f"th{k + 1}" for k in axes) or "none",
        N_AXES_DIM=str(max(n_axes, 1)),
        BOX_LO=c_array(bounds[0], single),
        BOX_HI=c_array(bounds[1], single),
        GAINS=c_array(L, single),
        COORDINATES=_coordinates(n_axes, axes),
    )
    files = {"omnilpv_estimator.h": header, "omnilpv_estimator.c": float_spelling(source) if single else source}
    return {name: rename_symbols(text, prefix, keep=r"estimator\.[ch]\b") for name, text in files.items()}


def export_observer_c(
    observer: LPVObserver,
    out_dir: str | Path,
    precision: Literal["double", "float"] = "double",
    *,
    prefix: str = DEFAULT_PREFIX,
    rate: float = 1000.0,
    force: bool = False,
) -> EstimatorExport:
    """Write the C99 estimator of ``observer`` into ``out_dir`` (``omnilpv_estimator.h`` and ``.c``).

    Parameters
    ----------
    observer
        A certified :class:`~omnilpv.estimation.LPVObserver`; its certificate is checked again here, and
        the gains of the re-checked one are written.
    out_dir
        Folder to write into: new, or one an earlier estimator export wrote (its files are replaced only where
        their bytes are what that export recorded, :func:`omnilpv.outputs.output_folder`). For the estimator
        beside a controller, give the observer to :func:`omnilpv.export.export_c` instead: one folder, one
        manifest.
    precision
        ``"double"`` (LPVObserver.update to rounding) or ``"float"`` (single-precision FPUs).
    prefix
        Symbol prefix of the functions, types and macros (``<prefix>_estimator_update``,
        ``<PREFIX>_ESTIMATOR_RATE_HZ``), as the controller's ``--prefix``; the file names stay.
    rate
        Sample rate [Hz]: every update integrates over ``1 / rate``.
    force
        Write into a folder that holds other files too (they are left as they are).

    Returns
    -------
    EstimatorExport
        The paths written and the observer's identity.
    """
    files = generate_observer_c(observer, precision=precision, rate=rate, prefix=prefix)
    with output_folder(
        out_dir, command="export-estimator", force=force, others="refuse", writes=ESTIMATOR_FILES, join=True
    ) as out:
        written = tuple(write_text(out.path / name, text) for name, text in files.items())
    folder = Path(out_dir)
    return EstimatorExport(
        folder,
        written,
        precision,
        float(rate),
        observer_sha256(observer),
        prefix,
        observer.model.n_wheels,
    )
