"""C99 code generation: the certified controller as ``omnilpv_controller.h`` / ``.c``.

The generated step is the sample of the compiled simulation loop
(:mod:`omnilpv.sim.kernels`), operation for operation and in the same order:

1. the schedule ``sin, cos`` of the measured heading and the Coulomb signs of the
   measured velocities (dead band :data:`omnilpv.robot.model.SIGN_DEADBAND`);
2. the feedforward ``u^r = A_ref^T (A_ref A_ref^T)^-1 beta`` of (23)-(26) from the
   desired rates at the mid-point ``t_k + dt/2`` of the hold interval;
3. the sector of the heading (the switching), the multilinear coordinates (43) of
   ``(th1, th2, th3)`` clipped to the box, ``u = sat(u^r - K e)`` with ``e = q_r - q``;
4. one RK4 step of the reference model (7)-(12) on the held sample, in the closed form
   of the affine held model (``v' = M v + f``).

Everything the step needs lives in a struct the caller owns; the gain tables are
``static const``; no dynamic memory and no headers beyond ``<math.h>``, ``<stdint.h>``
and ``<stddef.h>``. The float build writes every literal with an ``f`` suffix and calls
the ``float`` libm functions, so it does no double arithmetic.
"""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .._version import __version__
from ..control.design import Design
from ..errors import ConfigError
from ..io import LOCK_NAME, MANIFEST_NAME, write_text
from ..robot.model import SIGN_DEADBAND
from ..robot.params import Coefficients
from ..sim.simulate import check_rate
from ..validate import number

__all__ = [
    "export_c",
    "CExport",
    "C_FILES",
    "FLOAT_SIGN_DEADBAND",
    "STRICT_CFLAGS",
    "generate_c",
    "check_export_dir",
    "find_c_compiler",
]

#: The files :func:`export_c` writes.
C_FILES = ("omnilpv_controller.h", "omnilpv_controller.c", "example_main.c", "Makefile", "README.md")

#: The warning flags the generated code is held to (tests compile it with them and ``-Werror``).
STRICT_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow")

#: Dead band of the Coulomb sign in the float build. The double build uses the simulation's
#: 1e-12; a float velocity computed from terms of order one carries rounding of about
#: ``FLT_EPSILON`` = 1.2e-7, so the band is a few ulps of that: 1e-6 m/s (rad/s), still far
#: below any velocity a wheel encoder resolves.
FLOAT_SIGN_DEADBAND = 1e-6

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class CExport:
    """What :func:`export_c` wrote.

    Attributes
    ----------
    out_dir : Path
        The folder.
    files : tuple of Path
        ``omnilpv_controller.h``, ``omnilpv_controller.c``, ``example_main.c``, ``Makefile``, ``README.md``.
    precision : str
        ``"double"`` or ``"float"``.
    rate_hz : float
        Controller rate the reference model is stepped at.
    design_sha256 : str
        Checksum of the design's numbers (the design file's ``sha256``), also ``OMNILPV_DESIGN_SHA256``.
    """

    out_dir: Path
    files: tuple[Path, ...]
    precision: str
    rate_hz: float
    design_sha256: str

    @property
    def header(self) -> Path:
        return self.out_dir / "omnilpv_controller.h"

    @property
    def source(self) -> Path:
        return self.out_dir / "omnilpv_controller.c"


def _check_precision(precision: str) -> str:
    if precision not in ("double", "float"):
        raise ConfigError(f"precision must be 'double' or 'float', got {precision!r}")
    return precision


class _Writer:
    """Number and function spelling of one precision."""

    def __init__(self, precision: str) -> None:
        self.precision = precision
        self.single = precision == "float"

    def real(self, x: float) -> str:
        """A literal that the compiler reads back as exactly the stored value."""
        x = float(x)
        if not math.isfinite(x):
            raise ConfigError(f"cannot export a non-finite number ({x!r}) into C")
        # the shortest decimal that reads back as the same float32 / float64, always with a point
        text = str(np.float32(x)) if self.single else repr(x)
        mantissa, e, exponent = text.partition("e")
        if "." not in mantissa:
            mantissa += ".0"
        return mantissa + e + exponent + ("f" if self.single else "")

    def code(self, text: str) -> str:
        """Template code in double spelling turned into this precision's (literals, libm names)."""
        sums = [
            ("qr[0]", "h1 * v[0] + h2 * z[0] + h3 * z1x + h4 * z2x", 0),
            ("qr[2]", "h1 * v[1] + h2 * z[1] + h3 * z1y + h4 * z2y", 1),
            ("qr[4]", "h1 * v[2] + h2 * z[2] + h3 * z1w + h4 * z2w", 2),
        ]
        if self.single:  # compensated sums: float's x, y, theta would round the same way every sample
            positions = "\n    ".join(f"{q} = compensated_add({q}, {inc}, &carry[{k}]);" for q, inc, k in sums)
            text = text.replace("/*@COMPENSATED_ADD@*/", _COMPENSATED_ADD)
        else:  # exactly the kernel's sums; the carry stays zero
            positions = "(void)carry;\n    " + "\n    ".join(f"{q} += {inc};" for q, inc, _ in sums)
            text = text.replace("/*@COMPENSATED_ADD@*/", "")
        text = text.replace("/*@POSITIONS@*/", positions)
        if not self.single:
            return text
        text = re.sub(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?)(?![\w.])", r"\1f", text)
        return re.sub(r"\b(sin|cos|floor|fabs)\(", r"\1f(", text)

    def array(self, values: np.ndarray, indent: str = "    ") -> str:
        """A nested C initialiser of ``values`` (any shape)."""
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            return "{" + ", ".join(self.real(v) for v in values) + "}"
        inner = (",\n" + indent + " ").join(self.array(v, indent + " ") for v in values)
        return "{" + inner + "}"


def generate_c(design: Design, *, precision: str = "double", rate: float = 1000.0) -> dict[str, str]:
    """The text of every file of the export, by file name (nothing is written)."""
    if not isinstance(design, Design):
        raise ConfigError(f"design must be an omnilpv Design, got {type(design).__name__}")
    precision = _check_precision(precision)
    rate = number("rate", rate, minimum=0.0, exclusive=True, unit="Hz")
    check_rate(design, rate)
    w = _Writer(precision)
    sha = str(design.to_dict()["sha256"])
    return {
        "omnilpv_controller.h": _header(design, w, rate, sha),
        "omnilpv_controller.c": _source(design, w, rate, sha),
        "example_main.c": _example(design, w, rate),
        "Makefile": _makefile(precision),
        "README.md": _readme(design, w, rate, sha),
    }


def export_c(
    design: Design,
    out_dir: str | Path,
    precision: Literal["double", "float"] = "double",
    *,
    rate: float = 1000.0,
    force: bool = False,
) -> CExport:
    """Write the C99 controller of ``design`` into ``out_dir``.

    Parameters
    ----------
    design
        A certified :class:`~omnilpv.Design` (a loaded design file was certified again on load).
    out_dir
        Folder to write into; created if missing. A folder holding other files is refused
        unless ``force`` (files of an earlier export are replaced either way).
    precision
        ``"double"`` (bit-for-bit the simulation's arithmetic up to the compilers' rounding)
        or ``"float"`` (for single-precision FPUs such as the Cortex-M4F).
    rate
        Controller rate [Hz]: the reference model is stepped by ``1 / rate`` per sample.
        Must meet the design's bound :attr:`Design.min_rate_hz`.
    force
        Write into a folder that holds other files too.

    Returns
    -------
    CExport
        The paths written and the design's identity.
    """
    files = generate_c(design, precision=precision, rate=rate)
    out = check_export_dir(out_dir, force=force)
    out.mkdir(parents=True, exist_ok=True)
    written = tuple(write_text(out / name, text) for name, text in files.items())
    return CExport(out, written, precision, float(rate), str(design.to_dict()["sha256"]))


def check_export_dir(out_dir: str | Path, *, force: bool = False) -> Path:
    """Refuse an output folder that is a file, holds other files (unless ``force``) or non-regular targets."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out_dir {str(out)!r} exists and is not a folder")
    if out.is_dir():
        others = sorted(
            p.name
            for p in out.iterdir()
            if p.name not in C_FILES and p.name not in _BUILD_OUTPUTS and p.name not in _FOLDER_FILES
        )
        if others and not force:
            shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
            raise ConfigError(
                f"out_dir {str(out)!r} holds other files ({shown}); choose an empty folder or pass "
                "force=True (--force) to write beside them"
            )
        for name in C_FILES:
            target = out / name
            if target.is_symlink() or (target.exists() and not target.is_file()):
                raise ConfigError(f"{str(target)!r} exists and is not a regular file; it is not replaced")
    return out


#: What the generated Makefile builds (an earlier build in the folder is not "other files").
_BUILD_OUTPUTS = ("example_main", "omnilpv_controller.o", "libomnilpv_controller.a")
#: What the CLI's transactional output folder keeps beside the code (its lock and manifest).
_FOLDER_FILES = (LOCK_NAME, MANIFEST_NAME)


def find_c_compiler() -> str | None:
    """The system's C compiler (``cc``, ``gcc`` or ``clang`` on PATH), or None."""
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


# ---------------------------------------------------------------------------------------------------------------
# omnilpv_controller.h


def _header(design: Design, w: _Writer, rate: float, sha: str) -> str:
    co = design.coefficients
    real_t = "float" if w.single else "double"
    return f"""\
/* omnilpv_controller.h: switching quasi-LPV model-reference tracking controller (C99).
 *
 * Generated by omnilpv {__version__} from the design with sha256
 * {sha}.
 * Do not edit: regenerate with `omnilpv export-c`. Precision: {w.precision}.
 *
 * Units: SI. State q = (x [m], vx [m/s], y [m], vy [m/s], theta [rad], omega [rad/s]) in the
 * inertial frame; voltages u [V] of the motors 0..3.
 *
 * Sample-timing convention (the simulation's, omnilpv.simulate): at the sample instant
 * t_k = k / OMNILPV_RATE_HZ call omnilpv_step with the measured state q(t_k), the desired
 * pose pd at t_k, and its first and second time derivatives dpd, ddpd at the MID-POINT
 * t_k + 0.5 / OMNILPV_RATE_HZ of the hold interval; apply u on [t_k, t_k+1). The step
 * advances the reference model to t_k+1.
 */
#ifndef OMNILPV_CONTROLLER_H
#define OMNILPV_CONTROLLER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {{
#endif

typedef {real_t} omnilpv_real;

#define OMNILPV_PRECISION "{w.precision}"
#define OMNILPV_RATE_HZ {w.real(rate)}
#define OMNILPV_U_MAX {w.real(co.u_max)}
#define OMNILPV_N_REGIONS {design.partition.n_regions}
#define OMNILPV_DESIGN_SHA256 "{sha}"

#define OMNILPV_STATUS_OK 0
/* a non-finite number in q, pd, dpd, ddpd or in the reference state: zero voltages, state unchanged */
#define OMNILPV_STATUS_NONFINITE_INPUT 1
/* the reference model would leave the finite numbers: zero voltages, state unchanged */
#define OMNILPV_STATUS_NONFINITE_REFERENCE 2

/* Everything the controller remembers between samples; the caller owns it (no globals). */
typedef struct {{
    omnilpv_real qr[6];  /* reference-model state (7)-(12) at the next sample, same layout as q */
    omnilpv_real ur[4];  /* feedforward (23)-(26) of the last sample [V] */
    omnilpv_real qr_carry[3]; /* float build: rounding carried by the compensated sums of x, y, theta (else 0) */
    int32_t region;      /* heading sector whose gains the last sample used */
    uint32_t saturated;  /* bit j set: wheel j was clipped at +-OMNILPV_U_MAX in the last sample */
    uint64_t samples;    /* samples taken since omnilpv_init */
}} omnilpv_state;

/* Start the reference model at qr0 (the desired state at t_0 in the paper's run). */
void omnilpv_init(omnilpv_state *s, const omnilpv_real qr0[6]);

/* One controller sample; see the timing convention above. Writes the four voltages u,
 * saturated at +-OMNILPV_U_MAX, and advances s by one sample. Returns OMNILPV_STATUS_OK, or a
 * nonzero status when an input (or the reference state) is not finite: then u is zero and s
 * is left unchanged. pd does not enter the law (the reference model carries the desired pose
 * from qr0); it is checked like the other inputs. */
int omnilpv_step(omnilpv_state *s, const omnilpv_real q[6],
                 const omnilpv_real pd[3], const omnilpv_real dpd[3], const omnilpv_real ddpd[3],
                 omnilpv_real u[4]);

#ifdef __cplusplus
}}
#endif

#endif /* OMNILPV_CONTROLLER_H */
"""


# ---------------------------------------------------------------------------------------------------------------
# omnilpv_controller.c

# Written in double spelling; _Writer.code turns literals and libm names to float for the float build.
# Each function mirrors the numba function of the same name in omnilpv/sim/kernels.py, term for term.
_SOURCE_BODY = r"""
typedef struct {
    omnilpv_real s, c, omega;      /* sin, cos of the measured heading; its angular speed */
    omnilpv_real front, normal, w; /* Coulomb signs of the front, normal and angular velocities */
} schedule_t;

/* sign() with a dead band: values within SIGN_DEADBAND of zero count as zero (PAPER-NOTES 8) */
static omnilpv_real sgn(omnilpv_real v)
{
    if (fabs(v) <= SIGN_DEADBAND) {
        return 0.0;
    }
    return v > 0.0 ? 1.0 : -1.0;
}

/* [[m00, m01], [m10, m11]]: how (vx, vy) drive their own accelerations in (2), (4), (8), (10);
 * m00, m01, m10 are the scheduling parameters th1, th2, th3 of (13) */
static void velocity_matrix(const schedule_t *h, omnilpv_real m[4])
{
    const omnilpv_real cross = (A11 - A22) * h->s * h->c;
    m[0] = A11 * h->c * h->c + A22 * h->s * h->s;
    m[1] = cross - h->omega;
    m[2] = cross + h->omega;
    m[3] = A11 * h->s * h->s + A22 * h->c * h->c;
}

/* (8), (10), (12) on the held schedule: accelerations of the velocities v = (vx, vy, w) under u */
static void accelerations(const schedule_t *h, const omnilpv_real v[3], const omnilpv_real u[4],
                          omnilpv_real a[3])
{
    omnilpv_real m[4];
    velocity_matrix(h, m);
    /* B21 = B14 = b, B12 = B23 = -b */
    a[0] = (m[0] * v[0] + m[1] * v[1]
            + K11 * h->c * h->front - K22 * h->s * h->normal
            - B * h->s * u[0] - B * h->c * u[1] + B * h->s * u[2] + B * h->c * u[3]);
    a[1] = (m[2] * v[0] + m[3] * v[1]
            + K11 * h->s * h->front + K22 * h->c * h->normal
            + B * h->c * u[0] - B * h->s * u[1] - B * h->c * u[2] + B * h->s * u[3]);
    a[2] = A33 * v[2] + B3 * u[0] + B3 * u[1] + B3 * u[2] + B3 * u[3] + K33 * h->w;
}

/* (23)-(26): u^r = A_ref^T (A_ref A_ref^T)^-1 beta, beta = ddp - accelerations(dp, u = 0);
 * the 3x3 Gram matrix inverted by cofactors */
static void feedforward(const schedule_t *h, const omnilpv_real dp[3], const omnilpv_real ddp[3],
                        omnilpv_real ur[4])
{
    static const omnilpv_real no_input[4] = {0.0, 0.0, 0.0, 0.0};
    omnilpv_real f[3];
    omnilpv_real r0, r1, r2;
    omnilpv_real a00, a01, a02, a03, a10, a11, a12, a13, a20, a21, a22, a23;
    omnilpv_real g00, g01, g02, g11, g12, g22, c00, c01, c02, c11, c12, c22, det, y0, y1, y2;
    accelerations(h, dp, no_input, f);
    r0 = ddp[0] - f[0];
    r1 = ddp[1] - f[1];
    r2 = ddp[2] - f[2];
    /* rows of A_ref (24) */
    a00 = -B * h->s; a01 = -B * h->c; a02 = B * h->s; a03 = B * h->c;
    a10 = B * h->c; a11 = -B * h->s; a12 = -B * h->c; a13 = B * h->s;
    a20 = B3; a21 = B3; a22 = B3; a23 = B3;
    g00 = a00 * a00 + a01 * a01 + a02 * a02 + a03 * a03;
    g01 = a00 * a10 + a01 * a11 + a02 * a12 + a03 * a13;
    g02 = a00 * a20 + a01 * a21 + a02 * a22 + a03 * a23;
    g11 = a10 * a10 + a11 * a11 + a12 * a12 + a13 * a13;
    g12 = a10 * a20 + a11 * a21 + a12 * a22 + a13 * a23;
    g22 = a20 * a20 + a21 * a21 + a22 * a22 + a23 * a23;
    c00 = g11 * g22 - g12 * g12;
    c01 = g02 * g12 - g01 * g22;
    c02 = g01 * g12 - g02 * g11;
    c11 = g00 * g22 - g02 * g02;
    c12 = g01 * g02 - g00 * g12;
    c22 = g00 * g11 - g01 * g01;
    det = g00 * c00 + g01 * c01 + g02 * c02;
    y0 = (c00 * r0 + c01 * r1 + c02 * r2) / det;
    y1 = (c01 * r0 + c11 * r1 + c12 * r2) / det;
    y2 = (c02 * r0 + c12 * r1 + c22 * r2) / det;
    ur[0] = a00 * y0 + a10 * y1 + a20 * y2;
    ur[1] = a01 * y0 + a11 * y1 + a21 * y2;
    ur[2] = a02 * y0 + a12 * y1 + a22 * y2;
    ur[3] = a03 * y0 + a13 * y1 + a23 * y2;
}

static omnilpv_real unit_clip(omnilpv_real t)
{
    return t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
}

/* The heading's sector (the switching): CirclePartition.region_of with floor; an angle a hair
 * below 0 or at 2 pi after rounding is the last sector, as there */
static int32_t sector_of(omnilpv_real theta)
{
    omnilpv_real a = theta - OFFSET;
    int32_t region;
    a = a - TWO_PI * floor(a / TWO_PI);
    region = (int32_t)floor(a / SECTOR_WIDTH);
    if (region < 0 || region >= OMNILPV_N_REGIONS) {
        region = OMNILPV_N_REGIONS - 1;
    }
    return region;
}

/* (28), (43): u = sat(u^r - K(gamma) e), e = q_r - q, the gain multilinear in (th1, th2, th3)
 * over the box, of the heading's sector; returns the bit mask of the clipped wheels */
static uint32_t control(const schedule_t *h, const omnilpv_real q[6], const omnilpv_real qr[6],
                        const omnilpv_real ur[4], int32_t *region_out, omnilpv_real u[4])
{
    omnilpv_real m[4];
    omnilpv_real t0, t1, t2, s0, s1, s2, g[8];
    const omnilpv_real (*G)[4][6];
    int32_t region;
    size_t i, j;
    uint32_t saturated = 0u;
    velocity_matrix(h, m);
    t0 = unit_clip((m[0] - BOX_LO[0]) / (BOX_HI[0] - BOX_LO[0]));
    t1 = unit_clip((m[1] - BOX_LO[1]) / (BOX_HI[1] - BOX_LO[1]));
    t2 = unit_clip((m[2] - BOX_LO[2]) / (BOX_HI[2] - BOX_LO[2]));
    region = sector_of(q[4]);
    /* vertex v = (bit 2: th1, bit 1: th2, bit 0: th3), the itertools.product order of the design */
    s0 = 1.0 - t0; s1 = 1.0 - t1; s2 = 1.0 - t2;
    g[0] = s0 * s1 * s2; g[1] = s0 * s1 * t2; g[2] = s0 * t1 * s2; g[3] = s0 * t1 * t2;
    g[4] = t0 * s1 * s2; g[5] = t0 * s1 * t2; g[6] = t0 * t1 * s2; g[7] = t0 * t1 * t2;
    G = GAINS[region];
    for (i = 0; i < 4; ++i) {
        omnilpv_real k_e = 0.0;
        for (j = 0; j < 6; ++j) {
            const omnilpv_real k_ij = (g[0] * G[0][i][j] + g[1] * G[1][i][j] + g[2] * G[2][i][j]
                                       + g[3] * G[3][i][j] + g[4] * G[4][i][j] + g[5] * G[5][i][j]
                                       + g[6] * G[6][i][j] + g[7] * G[7][i][j]);
            k_e += k_ij * (qr[j] - q[j]);
        }
        u[i] = ur[i] - k_e;
    }
    for (j = 0; j < 4; ++j) {
        if (u[j] > OMNILPV_U_MAX) {
            u[j] = OMNILPV_U_MAX;
            saturated |= (uint32_t)1u << j;
        } else if (u[j] < -OMNILPV_U_MAX) {
            u[j] = -OMNILPV_U_MAX;
            saturated |= (uint32_t)1u << j;
        }
    }
    *region_out = region;
    return saturated;
}

/*@COMPENSATED_ADD@*//* One RK4 step of length DT of the reference model (7)-(12) on the held schedule, in closed form:
 * with the schedule held the accelerations are affine, v' = M v + f, and the four stages give
 * v+ = v + h z + h^2/2 M z + h^3/6 M^2 z + h^4/24 M^3 z, p+ = p + h v + h^2/2 z + h^3/6 M z
 * + h^4/24 M^2 z, z = M v + f */
static void reference_step(const schedule_t *h, omnilpv_real qr[6], omnilpv_real carry[3], const omnilpv_real ur[4])
{
    omnilpv_real m[4], v[3], z[3];
    omnilpv_real z1x, z1y, z1w, z2x, z2y, z2w, z3x, z3y, z3w;
    const omnilpv_real h1 = DT;
    const omnilpv_real h2 = DT * DT / 2.0;
    const omnilpv_real h3 = DT * DT * DT / 6.0;
    const omnilpv_real h4 = DT * DT * DT * DT / 24.0;
    velocity_matrix(h, m);
    v[0] = qr[1]; v[1] = qr[3]; v[2] = qr[5];
    accelerations(h, v, ur, z);
    z1x = m[0] * z[0] + m[1] * z[1]; z1y = m[2] * z[0] + m[3] * z[1]; z1w = A33 * z[2];  /* M z */
    z2x = m[0] * z1x + m[1] * z1y; z2y = m[2] * z1x + m[3] * z1y; z2w = A33 * z1w;      /* M^2 z */
    z3x = m[0] * z2x + m[1] * z2y; z3y = m[2] * z2x + m[3] * z2y; z3w = A33 * z2w;      /* M^3 z */
    /*@POSITIONS@*/
    qr[1] = v[0] + h1 * z[0] + h2 * z1x + h3 * z2x + h4 * z3x;
    qr[3] = v[1] + h1 * z[1] + h2 * z1y + h3 * z2y + h4 * z3y;
    qr[5] = v[2] + h1 * z[2] + h2 * z1w + h3 * z2w + h4 * z3w;
}

static int all_finite(const omnilpv_real *x, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

static void zero_voltages(omnilpv_real u[4])
{
    size_t j;
    for (j = 0; j < 4; ++j) {
        u[j] = 0.0;
    }
}

void omnilpv_init(omnilpv_state *s, const omnilpv_real qr0[6])
{
    size_t i;
    for (i = 0; i < 6; ++i) {
        s->qr[i] = qr0[i];
    }
    for (i = 0; i < 4; ++i) {
        s->ur[i] = 0.0;
    }
    for (i = 0; i < 3; ++i) {
        s->qr_carry[i] = 0.0;
    }
    s->region = 0;
    s->saturated = 0u;
    s->samples = 0u;
}

int omnilpv_step(omnilpv_state *s, const omnilpv_real q[6],
                 const omnilpv_real pd[3], const omnilpv_real dpd[3], const omnilpv_real ddpd[3],
                 omnilpv_real u[4])
{
    schedule_t h;
    omnilpv_real ur[4], v[4], qr[6], carry[3];
    int32_t region;
    uint32_t saturated;
    size_t i;
    if (!(all_finite(q, 6) && all_finite(pd, 3) && all_finite(dpd, 3) && all_finite(ddpd, 3)
          && all_finite(s->qr, 6))) {
        zero_voltages(u);
        return OMNILPV_STATUS_NONFINITE_INPUT;
    }
    /* the schedule: the measured sample, held over the interval (PAPER-NOTES 7) */
    h.s = sin(q[4]);
    h.c = cos(q[4]);
    h.omega = q[5];
    h.front = sgn(q[1] * h.c + q[3] * h.s);
    h.normal = sgn(-q[1] * h.s + q[3] * h.c);
    h.w = sgn(h.omega);
    feedforward(&h, dpd, ddpd, ur);
    saturated = control(&h, q, s->qr, ur, &region, v);
    for (i = 0; i < 6; ++i) {
        qr[i] = s->qr[i];
    }
    for (i = 0; i < 3; ++i) {
        carry[i] = s->qr_carry[i];
    }
    reference_step(&h, qr, carry, ur);
    if (!all_finite(qr, 6) || !all_finite(v, 4)) {
        zero_voltages(u);
        return OMNILPV_STATUS_NONFINITE_REFERENCE;
    }
    for (i = 0; i < 6; ++i) {
        s->qr[i] = qr[i];
    }
    for (i = 0; i < 3; ++i) {
        s->qr_carry[i] = carry[i];
    }
    for (i = 0; i < 4; ++i) {
        s->ur[i] = ur[i];
        u[i] = v[i];
    }
    s->region = region;
    s->saturated = saturated;
    s->samples += 1u;
    return OMNILPV_STATUS_OK;
}
"""


_COMPENSATED_ADD = """/* sum + inc, the rounding of the earlier sums carried in *carry (Kahan). In float the
 * reference positions grow to metres and radians while each sample adds about 1e-4: without
 * the carry every addition rounds the same way and the heading drifts by about 1 mrad per
 * 20 s. Keep value-changing optimisations (-ffast-math) off, or they delete the carry. */
static omnilpv_real compensated_add(omnilpv_real sum, omnilpv_real inc, omnilpv_real *carry)
{
    const omnilpv_real y = inc - *carry;
    const omnilpv_real t = sum + y;
    *carry = (t - sum) - y;
    return t;
}

"""


def _constants(co: Coefficients, w: _Writer, *, plant: bool = False) -> str:
    names = [
        ("A11", co.A11, "viscous + back-EMF, front [1/s]"),
        ("A22", co.A22, "viscous + back-EMF, normal [1/s]"),
        ("A33", co.A33, "viscous + back-EMF, rotation [1/s]"),
        ("B", co.b, "l Kt / (r R M) [m/(s^2 V)]"),
        ("B3", co.b3, "l Kt d / (r R J) [rad/(s^2 V)]"),
        ("K11", co.K11, "Coulomb, front [m/s^2]"),
        ("K22", co.K22, "Coulomb, normal [m/s^2]"),
        ("K33", co.K33, "Coulomb, rotation [rad/s^2]"),
    ]
    real_t = "double" if plant else "omnilpv_real"
    prefix = "PLANT_" if plant else ""
    lit = (lambda x: repr(float(x))) if plant else w.real
    return "\n".join(f"static const {real_t} {prefix}{n} = {lit(v)}; /* {d} */" for n, v, d in names)


def _source(design: Design, w: _Writer, rate: float, sha: str) -> str:
    co = design.coefficients
    n_regions = design.partition.n_regions
    gains = np.asarray(design.gains, dtype=float)
    deadband = FLOAT_SIGN_DEADBAND if w.single else SIGN_DEADBAND
    head = f"""\
/* omnilpv_controller.c: generated by omnilpv {__version__}; design sha256 {sha}.
 * Do not edit: regenerate with `omnilpv export-c`. Precision: {w.precision}.
 * C99, no dynamic memory, no mutable global state; equations numbered as in Rotondo, Nejjari, Puig. */
#include "omnilpv_controller.h"

#include <math.h>
#include <stddef.h>
#include <stdint.h>

/* Design model (1)-(6) of the robot the design was made for (Table 1 names, physical signs). */
{_constants(co, w)}

/* Sample period [s] (OMNILPV_RATE_HZ) and the Coulomb sign's dead band [m/s, rad/s]. */
static const omnilpv_real DT = {w.real(1.0 / rate)};
static const omnilpv_real SIGN_DEADBAND = {w.real(deadband)};
static const omnilpv_real TWO_PI = {w.real(_TWO_PI)};

/* Switching: {n_regions} equal heading sector(s) of partition '{design.partition.name}',
 * the first from OFFSET [rad]. */
static const omnilpv_real OFFSET = {w.real(design.partition.offset)};
static const omnilpv_real SECTOR_WIDTH = {w.real(_TWO_PI / n_regions)};

/* Box of the scheduling parameters (th1, th2, th3) of (43), lower and upper bounds. */
static const omnilpv_real BOX_LO[3] = {w.array(design.box.lower)};
static const omnilpv_real BOX_HI[3] = {w.array(design.box.upper)};

/* Vertex gains K_i^(r) [region][vertex][wheel][error], du = K e, u = sat(u^r - du). */
static const omnilpv_real GAINS[{n_regions}][{gains.shape[1]}][4][6] = {w.array(gains)};
"""
    return head + w.code(_SOURCE_BODY)


# ---------------------------------------------------------------------------------------------------------------
# example_main.c


_EXAMPLE_BODY = r"""
/* The plant: RK4 of the robot model (1)-(6) in double, every stage scheduled on its own state. */
static double plant_sign(double v)
{
    if (fabs(v) <= 1e-12) {
        return 0.0;
    }
    return v > 0.0 ? 1.0 : -1.0;
}

static void plant_derivative(const double q[6], const double u[4], double dq[6])
{
    const double s = sin(q[4]), c = cos(q[4]);
    const double vx = q[1], vy = q[3], w = q[5];
    const double cross = (PLANT_A11 - PLANT_A22) * s * c;
    const double front = plant_sign(vx * c + vy * s), normal = plant_sign(-vx * s + vy * c);
    dq[0] = vx;
    dq[1] = ((PLANT_A11 * c * c + PLANT_A22 * s * s) * vx + (cross - w) * vy
             + PLANT_K11 * c * front - PLANT_K22 * s * normal
             - PLANT_B * s * u[0] - PLANT_B * c * u[1] + PLANT_B * s * u[2] + PLANT_B * c * u[3]);
    dq[2] = vy;
    dq[3] = ((cross + w) * vx + (PLANT_A11 * s * s + PLANT_A22 * c * c) * vy
             + PLANT_K11 * s * front + PLANT_K22 * c * normal
             + PLANT_B * c * u[0] - PLANT_B * s * u[1] - PLANT_B * c * u[2] + PLANT_B * s * u[3]);
    dq[4] = w;
    dq[5] = (PLANT_A33 * w + PLANT_B3 * u[0] + PLANT_B3 * u[1] + PLANT_B3 * u[2] + PLANT_B3 * u[3]
             + PLANT_K33 * plant_sign(w));
}

static void plant_rk4(double q[6], const double u[4], double h)
{
    double k1[6], k2[6], k3[6], k4[6], x[6];
    size_t i;
    plant_derivative(q, u, k1);
    for (i = 0; i < 6; ++i) x[i] = q[i] + 0.5 * h * k1[i];
    plant_derivative(x, u, k2);
    for (i = 0; i < 6; ++i) x[i] = q[i] + 0.5 * h * k2[i];
    plant_derivative(x, u, k3);
    for (i = 0; i < 6; ++i) x[i] = q[i] + h * k3[i];
    plant_derivative(x, u, k4);
    for (i = 0; i < 6; ++i) q[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* The circle (14)-(21): x = rho cos(w t), y = rho sin(w t), theta = w t, w = 2 pi / T. */
static void circle(double t, double p[3], double dp[3], double ddp[3])
{
    const double w = 2.0 * 3.141592653589793 / PERIOD;
    const double s = sin(w * t), c = cos(w * t);
    p[0] = RADIUS * c; p[1] = RADIUS * s; p[2] = w * t;
    dp[0] = -RADIUS * w * s; dp[1] = RADIUS * w * c; dp[2] = w;
    ddp[0] = -RADIUS * w * w * c; ddp[1] = -RADIUS * w * w * s; ddp[2] = 0.0;
}

int main(void)
{
    const double dt = 1.0 / (double)OMNILPV_RATE_HZ;
    const long n = (long)(DURATION * (double)OMNILPV_RATE_HZ + 0.5);
    double q[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};  /* the robot starts at rest at the origin */
    double p[3], dp[3], ddp[3], u[4];
    omnilpv_real qc[6], pc[3], dpc[3], ddpc[3], uc[4], qr0[6];
    omnilpv_state ctl;
    long k, saturated_samples = 0;
    size_t i;
    double e;
    circle(0.0, p, dp, ddp);  /* the reference starts on the path: the desired state at t = 0 */
    qr0[0] = (omnilpv_real)p[0]; qr0[1] = (omnilpv_real)dp[0]; qr0[2] = (omnilpv_real)p[1];
    qr0[3] = (omnilpv_real)dp[1]; qr0[4] = (omnilpv_real)p[2]; qr0[5] = (omnilpv_real)dp[2];
    omnilpv_init(&ctl, qr0);
    for (k = 0; k < n; ++k) {
        const double t = (double)k * dt;
        double pm[3];
        circle(t, p, dp, ddp);
        for (i = 0; i < 3; ++i) pm[i] = p[i];
        circle(t + 0.5 * dt, p, dp, ddp);  /* rates at the mid-point of the hold interval */
        for (i = 0; i < 6; ++i) qc[i] = (omnilpv_real)q[i];
        for (i = 0; i < 3; ++i) {
            pc[i] = (omnilpv_real)pm[i];
            dpc[i] = (omnilpv_real)dp[i];
            ddpc[i] = (omnilpv_real)ddp[i];
        }
        if (omnilpv_step(&ctl, qc, pc, dpc, ddpc, uc) != OMNILPV_STATUS_OK) {
            printf("controller refused the sample at t = %.6f s\n", t);
            return 1;
        }
        if (ctl.saturated != 0u) ++saturated_samples;
        for (i = 0; i < 4; ++i) u[i] = (double)uc[i];
        plant_rk4(q, u, dt);
    }
    circle((double)n * dt, p, dp, ddp);
    e = sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[2]) * (p[1] - q[2]));
    printf("design %s, %s precision, %.0f Hz, %ld samples\n", OMNILPV_DESIGN_SHA256, OMNILPV_PRECISION,
           (double)OMNILPV_RATE_HZ, n);
    printf("saturated samples: %ld\n", saturated_samples);
    printf("final position error: %.9e m\n", e);
    printf("final heading error: %.9e rad\n", fabs(p[2] - q[4]));
    return 0;
}
"""


def _example(design: Design, w: _Writer, rate: float) -> str:
    co = design.coefficients
    return (
        f"""\
/* example_main.c: the Section 5 run (circle of radius 2 m, period 20 s, 20 s, robot from rest at
 * the origin) with the generated controller against a plant written from the model (1)-(6).
 * Build and run: make && ./example_main. Generated by omnilpv {__version__}. */
#include <math.h>
#include <stdio.h>
#include <stddef.h>

#include "omnilpv_controller.h"

#define RADIUS 2.0
#define PERIOD 20.0
#define DURATION 20.0

/* The plant's coefficients: the design's robot. */
{_constants(co, w, plant=True)}
"""
        + _EXAMPLE_BODY
    )


def _makefile(precision: str) -> str:
    flags = " ".join(STRICT_CFLAGS)
    return f"""\
# Builds the {precision}-precision controller and the Section 5 example. `make run` runs it.
CC ?= cc
CFLAGS ?= {flags}
LDLIBS = -lm

.PHONY: all run clean

all: example_main libomnilpv_controller.a

omnilpv_controller.o: omnilpv_controller.c omnilpv_controller.h
\t$(CC) $(CFLAGS) -c -o $@ omnilpv_controller.c

libomnilpv_controller.a: omnilpv_controller.o
\t$(AR) rcs $@ omnilpv_controller.o

example_main: example_main.c omnilpv_controller.o omnilpv_controller.h
\t$(CC) $(CFLAGS) -o $@ example_main.c omnilpv_controller.o $(LDLIBS)

run: example_main
\t./example_main

clean:
\trm -f example_main omnilpv_controller.o libomnilpv_controller.a
"""


def _readme(design: Design, w: _Writer, rate: float, sha: str) -> str:
    co = design.coefficients
    cert = design.certificate.to_dict()
    deadband = FLOAT_SIGN_DEADBAND if w.single else SIGN_DEADBAND
    sat = design.extra.get("saturation", {}).get("mode") if design.extra else None
    kahan = (
        "The float build sums the reference's x, y and theta with a carry (Kahan summation, `ctl.qr_carry`), "
        "so that the small increments of each sample do not round the same way every time: do not compile it "
        "with `-ffast-math` or `-fassociative-math`, which delete the carry.\n"
        if w.single
        else ""
    )
    return f"""\
# omnilpv controller ({w.precision} precision)

Generated by omnilpv {__version__} (`omnilpv export-c`). Do not edit the C files; regenerate them.

## Design identity

- design sha256 (`OMNILPV_DESIGN_SHA256`): `{sha}`
- robot and specification sha256: `{design.spec_sha256}`
- partition: `{design.partition.name}` ({design.partition.n_regions} heading sector(s) from
  {design.partition.offset:g} rad), LMI region Re z < -{design.sigma:g}, objective `{design.objective}`
  {"" if sat is None else f"(saturation-aware, mode `{sat}`)"}
- certificate re-checked on export: passed = {cert.get("passed", "n/a")}
- rate `OMNILPV_RATE_HZ` = {rate:g} Hz (the design accepts >= {design.min_rate_hz:.4g} Hz),
  saturation `OMNILPV_U_MAX` = {co.u_max:g} V

## API

```c
#include "omnilpv_controller.h"

omnilpv_state ctl;                 /* the caller owns all state: one per robot */
omnilpv_init(&ctl, qr0);           /* qr0: the reference model's initial state */
/* every sample t_k = k / OMNILPV_RATE_HZ: */
int status = omnilpv_step(&ctl, q, pd, dpd, ddpd, u);
```

- `q[6] = (x, vx, y, vy, theta, omega)`: the measured state at `t_k`, inertial frame.
- `pd[3] = (x_d, y_d, theta_d)`: the desired pose at `t_k`; checked for finiteness, not used by the law
  (the reference model carries the desired pose from `qr0`).
- `dpd[3]`, `ddpd[3]`: its first and second time derivatives at **the mid-point `t_k + dt/2`** of the hold
  interval, `dt = 1 / OMNILPV_RATE_HZ` (what the simulation uses: the held feedforward is then
  second-order accurate).
- `u[4]`: the motor voltages to hold on `[t_k, t_k+1)`, saturated at `+-OMNILPV_U_MAX`.
- Returns `OMNILPV_STATUS_OK` (0). A non-finite number in any input or in the reference state gives
  `OMNILPV_STATUS_NONFINITE_INPUT` (1); a reference model that would overflow gives
  `OMNILPV_STATUS_NONFINITE_REFERENCE` (2). In both cases `u` is zero and the state is left unchanged.
- `ctl.qr`: the reference state at the next sample; `ctl.ur`: the last feedforward; `ctl.region`: the heading
  sector used; `ctl.saturated`: bit `j` set when wheel `j` was clipped.

One step: the schedule (sin, cos of the heading; Coulomb signs with a dead band of {deadband:g}), the
feedforward (23)-(26), the sector switching and the multilinear gain (43), `u = sat(u^r - K (q_r - q))`,
then one RK4 step of the reference model (7)-(12) on the held sample (closed form of the affine held model).
{kahan}
## Units

SI throughout: m, m/s, rad, rad/s, V, s.

## Build

`make` builds `libomnilpv_controller.a` and `example_main` with `{" ".join(STRICT_CFLAGS)}`; `make run` runs
the Section 5 circle (radius 2 m, period 20 s, 20 s from rest at the origin) against a plant written from the
model (1)-(6) and prints the final position error. C99; no dynamic memory; no mutable global state; only
`<math.h>`, `<stdint.h>` and `<stddef.h>`. The float build uses `float` literals and the `float` libm functions
(sinf, cosf, floorf, fabsf) only: no double arithmetic.
"""
