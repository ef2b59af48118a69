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
the ``float`` libm functions, so it does no double arithmetic. The C is written as C, in the
template files of ``omnilpv/export/templates`` (package data), whose ``@NAME@`` placeholders
take the design's numbers.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from decimal import Decimal, localcontext
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .._version import __version__
from ..control.design import Design, is_paper_model
from ..errors import ConfigError
from ..estimation.observer import LPVObserver
from ..io import write_text
from ..outputs import check_folder, output_folder
from ..robot.errormodel import lpv_box_omega, lpv_coordinates
from ..robot.model import SIGN_DEADBAND, wheel_matrices
from ..robot.params import Coefficients
from ..sim.simulate import check_rate
from ..validate import number
from .c_estimator import ESTIMATOR_FILES, generate_observer_c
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

# the C spelling shared with the estimator's unit lives in (and is exported by) omnilpv.export.c_text
__all__ = [
    "export_c",
    "CExport",
    "C_FILES",
    "FLOAT_SIGN_DEADBAND",
    "HEADING_LIMIT",
    "HEADING_WRAP_TURNS",
    "STATUS",
    "STRICT_CFLAGS",
    "CLANG_CFLAGS",
    "CLANG_DISABLED_WARNINGS",
    "CROSS_TARGET",
    "CROSS_OUTPUTS",
    "cross_cflags",
    "DEFAULT_PREFIX",
    "MIN_RATE",
    "MAX_RATE",
    "generate_c",
    "check_export_dir",
    "export_folder",
    "find_c_compiler",
]

#: The files :func:`export_c` writes.
C_FILES = ("omnilpv_controller.h", "omnilpv_controller.c", "example_main.c", "Makefile", "README.md")

#: The warning flags the generated code is held to (tests compile it with them and ``-Werror``).
STRICT_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow")

#: The warnings of clang's ``-Weverything`` the generated C is not held to, each with its reason (the
#: export's README lists them from here). Every other warning clang has is an error: the tests compile
#: the controller, both precisions, with and without a prefix, with :data:`CLANG_CFLAGS` and ``-Werror``.
CLANG_DISABLED_WARNINGS: dict[str, str] = {
    "padded": (
        "reports where the compiler pads a struct for alignment, which is no defect: the float "
        "`omnilpv_state` has 4 bytes before its 64-bit sample counter. Reordering the fields or adding a "
        "padding member would change the layout the header defines and callers (and the tests' ctypes mirror) "
        "rely on"
    ),
    "unsafe-buffer-usage": (
        "(clang 16 and later) flags every subscript of a pointer, for C++'s bounds-checked containers; C99 has "
        "none. The API's arrays have fixed sizes (`q[6]`, `u[4]`, ...) and every index is a constant or a loop "
        "counter below them"
    ),
    "unknown-warning-option": (
        "lets the same flags build with clang 14 (Debian 12), which does not know -Wunsafe-buffer-usage; it "
        "silences nothing in the code"
    ),
}

#: clang with every warning but :data:`CLANG_DISABLED_WARNINGS` (add ``-Werror`` to hold the code to them).
CLANG_CFLAGS = ("-std=c99", "-O2", "-Weverything", *(f"-Wno-{name}" for name in CLANG_DISABLED_WARNINGS))

#: The microcontroller ``make cross`` builds the controller for by default (``CROSS_TARGET`` in the
#: Makefile): a Cortex-M4F, whose FPU (FPv4-SP) does single precision only.
CROSS_TARGET = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")

#: What ``make cross`` builds: the controller's object and static library for the target.
CROSS_OUTPUTS = ("omnilpv_controller_cross.o", "libomnilpv_controller_cross.a")


def _cross_extra(precision: str) -> tuple[str, ...]:
    """Flags of the cross build beside the target's: no fused multiply-adds (the host build's numbers; GCC's
    ``-std=c99`` implies it, clang's does not), and in float, unsuffixed constants as float (every literal
    of the float build has its ``f`` already: belt and braces for code a user adds)."""
    return ("-ffp-contract=off", "-fsingle-precision-constant") if precision == "float" else ("-ffp-contract=off",)


def cross_cflags(precision: str, target: Sequence[str] = CROSS_TARGET) -> tuple[str, ...]:
    """The compiler flags of ``make cross`` for an export of ``precision`` (the Makefile's default
    ``CROSS_CFLAGS``, with ``CROSS_TARGET`` = ``target``): :data:`STRICT_CFLAGS`, the target, and
    ``-ffp-contract=off`` (float: ``-fsingle-precision-constant`` too)."""
    return (*STRICT_CFLAGS, *target, *_cross_extra(_check_precision(precision)))


_TWO_PI = 2.0 * math.pi

#: The largest measured heading [rad] a step accepts, by precision: beyond it the heading's own
#: resolution (one ulp) is coarser than 2^-10 rad (about 1 mrad), so the sample is refused
#: (``OMNILPV_STATUS_HEADING_RANGE``) instead of being controlled on a heading that precise to a
#: milliradian no longer. Pass a wrapped heading, or one unwrapped in double: the controller
#: unwraps it against its own reference heading.
HEADING_LIMIT = {"float": 2.0**13, "double": 2.0**42}

#: The status codes of ``omnilpv_step`` (``OMNILPV_STATUS_<NAME>`` in the header). Every code but OK
#: writes zero voltages and leaves the controller's state as it was.
STATUS = {
    "OK": 0,
    "NONFINITE_INPUT": 1,
    "NONFINITE_REFERENCE": 2,
    "OUTSIDE_CERTIFIED_SET": 3,
    "HEADING_RANGE": 4,
}

#: The heading wrap of the reference model, after its sums: kept in (-WRAP_HALF, WRAP_HALF]. The
#: subtraction of WRAP_SPAN = 2 WRAP_HALF is exact (Sterbenz: |qr| is within a factor 2 of it); the
#: rounding of WRAP_SPAN itself goes to the carry, so ``qr[4] - carry[2]`` stays the unwrapped heading
#: minus a multiple of 2 pi.
_WRAP_HEADING = """if (qr[4] > WRAP_HALF) { /* the reference heading stays bounded, for runs of any length */
        qr[4] -= WRAP_SPAN;
        carry[2] -= WRAP_ERR;
    } else if (qr[4] <= -WRAP_HALF) {
        qr[4] += WRAP_SPAN;
        carry[2] += WRAP_ERR;
    }"""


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
    prefix : str
        Symbol prefix (``omnilpv``: ``omnilpv_step``, ``OMNILPV_RATE_HZ``).
    n_wheels : int
        Voltages per step (``OMNILPV_N_WHEELS``): 4 on the paper's ring, the base's own otherwise.
    """

    out_dir: Path
    files: tuple[Path, ...]
    precision: str
    rate_hz: float
    design_sha256: str
    prefix: str = DEFAULT_PREFIX
    n_wheels: int = 4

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


def _two_pi_parts(single: bool) -> tuple[float, float, float]:
    """``(hi, lo, err)``: 2 pi = hi + lo with hi of 13 significant bits or fewer (so n hi is exact for
    every n a heading within :data:`HEADING_LIMIT` needs), and err = TWO_PI - 2 pi, the rounding of
    2 pi to the precision; from 2 pi to 40 digits."""
    with localcontext() as ctx:
        ctx.prec = 50
        two_pi = 2 * Decimal("3.141592653589793238462643383279502884197169399375")
        hi = 6.28125 if single else 6.283203125  # 201/32 (8 bits), 6434/1024 (13 bits)
        rounded = float(np.float32(_TWO_PI)) if single else _TWO_PI
        return hi, float(two_pi - Decimal(hi)), float(Decimal(rounded) - two_pi)


class _Writer:
    """Number and function spelling of one precision."""

    def __init__(self, precision: str) -> None:
        self.precision = precision
        self.single = precision == "float"

    def real(self, x: float) -> str:
        """A literal that the compiler reads back as exactly the stored value."""
        return c_literal(x, self.single)

    def code(self, text: str) -> str:
        """Template code in double spelling turned into this precision's (literals, libm names)."""
        sums = [
            ("qr[0]", "h1 * v[0] + h2 * z[0] + h3 * z1x + h4 * z2x", 0),
            ("qr[2]", "h1 * v[1] + h2 * z[1] + h3 * z1y + h4 * z2y", 1),
            ("qr[4]", "h1 * v[2] + h2 * z[2] + h3 * z1w + h4 * z2w", 2),
        ]
        if self.single:  # compensated sums: float's x, y, theta would round the same way every sample
            positions = "\n    ".join(f"{q} = compensated_add({q}, {inc}, &carry[{k}]);" for q, inc, k in sums)
            text = text.replace("@COMPENSATED_ADD@", template_text("compensated_add.c.in"))
        else:  # exactly the kernel's sums; the carry holds the wrap's rounding alone
            positions = "\n    ".join(f"{q} += {inc};" for q, inc, _ in sums)
            text = text.replace("@COMPENSATED_ADD@", "")
        text = text.replace("@POSITIONS@", positions)
        text = text.replace("@WRAP_HEADING@", _WRAP_HEADING)
        return float_spelling(text) if self.single else text

    def array(self, values: np.ndarray, indent: str = "    ") -> str:
        """A nested C initialiser of ``values`` (any shape)."""
        return c_array(values, self.single, indent)


def generate_c(
    design: Design, *, precision: str = "double", rate: float = 1000.0, prefix: str = DEFAULT_PREFIX
) -> dict[str, str]:
    """The text of every file of the export, by file name (nothing is written)."""
    if not isinstance(design, Design):
        raise ConfigError(f"design must be an omnilpv Design, got {type(design).__name__}")
    precision = _check_precision(precision)
    prefix = check_prefix(prefix)
    rate = number("rate", rate, minimum=MIN_RATE, maximum=MAX_RATE, unit="Hz")
    check_rate(design, rate)
    w = _Writer(precision)
    sha = str(design.to_dict()["sha256"])
    files = {
        "omnilpv_controller.h": _header(design, w, rate, sha, prefix),
        "omnilpv_controller.c": _source(design, w, rate, sha),
        "example_main.c": _example(design, w, rate),
        "Makefile": _makefile(precision),
        "README.md": _readme(design, w, rate, sha, prefix),
    }
    return {name: rename_symbols(text, prefix) for name, text in files.items()}


def export_c(
    design: Design,
    out_dir: str | Path,
    precision: Literal["double", "float"] = "double",
    *,
    rate: float = 1000.0,
    prefix: str = DEFAULT_PREFIX,
    force: bool = False,
    observer: LPVObserver | None = None,
) -> CExport:
    """Write the C99 controller of ``design`` into ``out_dir``.

    Parameters
    ----------
    design
        A certified :class:`~omnilpv.Design` (a loaded design file was certified again on load).
    out_dir
        Folder to write into: new, or one an earlier export wrote (:func:`export_folder`).
    precision
        ``"double"`` (bit-for-bit the simulation's arithmetic up to the compilers' rounding)
        or ``"float"`` (for single-precision FPUs such as the Cortex-M4F).
    rate
        Controller rate [Hz]: the reference model is stepped by ``1 / rate`` per sample.
        Must meet the design's bound :attr:`Design.min_rate_hz`.
    prefix
        Symbol prefix: the export's functions, types and macros are ``<prefix>_step``,
        ``<prefix>_state``, ``<PREFIX>_RATE_HZ`` (default ``omnilpv``), so that two designs or two
        precisions link into one program; the file names stay.
    force
        Write into a folder that holds other files too (they are left as they are).
    observer
        A certified :class:`~omnilpv.estimation.LPVObserver` whose C unit (``omnilpv_estimator.h`` / ``.c``,
        :mod:`omnilpv.export.c_estimator`) is written beside the controller, in the same precision, rate and
        prefix; none by default.

    Returns
    -------
    CExport
        The paths written and the design's identity.
    """
    files = generate_c(design, precision=precision, rate=rate, prefix=prefix)
    if observer is not None:
        if observer.params.n_wheels != design.params.n_wheels:
            raise ConfigError(
                f"observer: its robot has {observer.params.n_wheels} wheels, the design's {design.params.n_wheels}"
            )
        files.update(generate_observer_c(observer, precision=precision, rate=rate, prefix=prefix))
    with export_folder(out_dir, force=force, join=True) as folder:
        written = tuple(write_text(folder.path / name, text) for name, text in files.items())
    return CExport(
        Path(out_dir), written, precision, float(rate), str(design.to_dict()["sha256"]), prefix, design.params.n_wheels
    )


def _folder_rules(force: bool) -> dict[str, Any]:
    return {
        "command": "export-c",
        "force": bool(force),
        "others": "refuse",
        "writes": (*C_FILES, *ESTIMATOR_FILES),
        "tolerated": _BUILD_OUTPUTS,
    }


def export_folder(
    out_dir: str | Path,
    *,
    force: bool = False,
    inputs: Mapping[str, Any] | None = None,
    argv: Sequence[str] | None = None,
    join: bool = False,
):
    """The output folder of an export (:func:`omnilpv.outputs.output_folder`).

    New, or written by an earlier export: its files are replaced only where their bytes hash to
    what that export's manifest recorded, so a user's own ``Makefile``, ``README.md`` or an edited
    source is never overwritten, ``force`` or not. A folder holding other files (not what the
    generated Makefile builds) is refused unless ``force``; they are then left as they are.
    ``join``: inside the export folder this process writes already (the CLI's), write into it.
    """
    return output_folder(out_dir, inputs=inputs, argv=argv, join=join, **_folder_rules(force))


def check_export_dir(out_dir: str | Path, *, force: bool = False) -> Path:
    """Check ``out_dir`` as :func:`export_folder` will, before any work; returns it as a Path."""
    check_folder(out_dir, what="out_dir", **_folder_rules(force))
    return Path(out_dir)


#: What the generated Makefile builds (an earlier build in the folder is not "other files").
_BUILD_OUTPUTS = ("example_main", "omnilpv_controller.o", "libomnilpv_controller.a", *CROSS_OUTPUTS)


def find_c_compiler() -> str | None:
    """The system's C compiler (``cc``, ``gcc`` or ``clang`` on PATH), or None."""
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


# ---------------------------------------------------------------------------------------------------------------
# the files, from the templates in omnilpv/export/templates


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


def _omega_bound(design: Design) -> float:
    """The largest |omega| [rad/s] with (th2, th3) = (cross -+ omega) in the box for every heading; for a rigid
    base (no omega in the box), the bound under saturation."""
    if not is_paper_model(design.params):
        model = design.model
        return lpv_box_omega(model, design.box) if model.structure == "paper" else float(model.omega_bar)
    co = design.coefficients
    half = abs(co.A11 - co.A22) / 2.0
    lo, hi = design.box.lower, design.box.upper
    return float(min(hi[1] - half, -lo[1] - half, hi[2] - half, -lo[2] - half))


#: What the header says of the certified set: on the paper's ring, on a base of the paper's structure (omega in
#: the box), on a rigid base (omega not in A).
_CERTIFIED_SET = {
    "ring": """The design's certificate holds while the scheduling parameters
 * (th1, th2, th3) of (13), computed from the measured heading and omega, lie in the design's box;
 * for th2, th3 = (A11 - A22) sin cos -+ omega that is |omega| <= OMNILPV_OMEGA_MAX.""",
    "paper": """The design's certificate holds while the scheduling variables of
 * the design's box, computed from the measured heading and omega, lie in it; for th2, th3 =
 * cross(theta) -+ omega that is |omega| <= OMNILPV_OMEGA_MAX.""",
    "rigid": """The design's certificate holds while the scheduling variables of
 * the design's box, computed from the measured heading, lie in it (the rigid body's A carries no omega:
 * OMNILPV_OMEGA_MAX is the bound on |omega| that saturated motors reach, not a limit of the check).""",
}


def _header(design: Design, w: _Writer, rate: float, sha: str, prefix: str) -> str:
    ring = is_paper_model(design.params)
    params = design.params
    return fill_template(
        template_text("omnilpv_controller.h.in"),
        VERSION=__version__,
        DESIGN_SHA256=sha,
        PRECISION=w.precision,
        REAL_T="float" if w.single else "double",
        RATE_HZ=w.real(rate),
        U_MAX=w.real(params.u_max),
        N_REGIONS=str(design.partition.n_regions),
        N_WHEELS=str(params.n_wheels),
        BASE="the paper's ring" if ring else f"a base of its own, {params.structure} structure",
        CERTIFIED_SET=_CERTIFIED_SET["ring" if ring else params.structure],
        HEADING_LIMIT=w.real(HEADING_LIMIT[w.precision]),
        HEADING_WRAP=w.real(HEADING_WRAP_TURNS[w.precision] * math.pi),
        OMEGA_BOUND=w.real(_omega_bound(design)),
        PREFIX=prefix,
        **{f"STATUS_{name}": str(code) for name, code in STATUS.items()},
    )


def _common(design: Design, w: _Writer, rate: float, sha: str) -> dict[str, str]:
    """The placeholders the ring's and any base's controller sources share: identity, timing, headings, sectors."""
    n_regions = design.partition.n_regions
    hi, lo, err = _two_pi_parts(w.single)
    turns = HEADING_WRAP_TURNS[w.precision]
    span = turns * (float(np.float32(_TWO_PI)) if w.single else _TWO_PI)
    return dict(
        VERSION=__version__,
        DESIGN_SHA256=sha,
        PRECISION=w.precision,
        DT=w.real(1.0 / rate),
        SIGN_DEADBAND=w.real(FLOAT_SIGN_DEADBAND if w.single else SIGN_DEADBAND),
        TWO_PI=w.real(_TWO_PI),
        TWO_PI_HI=w.real(hi),
        TWO_PI_LO=w.real(lo),
        WRAP_HALF=w.real(span / 2.0),
        WRAP_SPAN=w.real(span),
        WRAP_ERR=w.real(turns * err),
        HEADING_LIMIT=w.real(HEADING_LIMIT[w.precision]),
        N_REGIONS=str(n_regions),
        PARTITION=design.partition.name,
        OFFSET=w.real(design.partition.offset),
        SECTOR_WIDTH=w.real(_TWO_PI / n_regions),
        N_VERTICES=str(np.asarray(design.gains).shape[1]),
        GAINS=w.array(np.asarray(design.gains, dtype=float)),
    )


def _box_tolerance(design: Design, w: _Writer) -> np.ndarray:
    """16 unit roundoffs of ``|lo| + |hi|`` per box axis: how far rounding alone may put a computed parameter."""
    unit = 2.0**-24 if w.single else 2.0**-53
    return 16.0 * unit * (np.abs(design.box.lower) + np.abs(design.box.upper))


def _source(design: Design, w: _Writer, rate: float, sha: str) -> str:
    if not is_paper_model(design.params):
        return _base_source(design, w, rate, sha)
    return fill_template(
        w.code(template_text("omnilpv_controller.c.in")),
        **_common(design, w, rate, sha),
        CONSTANTS=_constants(design.coefficients, w),
        BOX_TOL=w.array(_box_tolerance(design, w)),
        BOX_LO=w.array(design.box.lower),
        BOX_HI=w.array(design.box.upper),
    )


def _base_box(design: Design, w: _Writer) -> str:
    """The box part of a base's controller: its bounds, the certified-set check and the multilinear coordinates,
    unrolled over the box's axes (none: every state is in the set, one vertex)."""
    axes = lpv_coordinates(design.model)
    if not axes:
        return (
            "static int in_certified_box(const omnilpv_real th[5])\n{\n    (void)th;\n    return 1;\n}\n\n"
            "static void box_coordinates(const omnilpv_real th[5], omnilpv_real gam[N_VERTICES])\n{\n"
            "    (void)th;\n    gam[0] = 1.0;\n}"
        )
    k = len(axes)
    checks = "\n        && ".join(
        f"th[{a}] >= BOX_LO[{i}] - BOX_TOL[{i}] && th[{a}] <= BOX_HI[{i}] + BOX_TOL[{i}]" for i, a in enumerate(axes)
    )
    steps = "\n".join(
        f"    t = unit_clip((th[{a}] - BOX_LO[{i}]) / (BOX_HI[{i}] - BOX_LO[{i}]));\n"
        f"    for (v = {2**i}u; v-- > 0u;) {{\n"
        "        const omnilpv_real g = gam[v];\n"
        "        gam[2u * v] = g * (1.0 - t);\n"
        "        gam[2u * v + 1u] = g * t;\n"
        "    }"
        for i, a in enumerate(axes)
    )
    names = ", ".join(("th1", "th2", "th3", "sin theta", "cos theta")[a] for a in axes)
    return (
        f"/* axes: {names} */\n"
        f"static const omnilpv_real BOX_LO[{k}] = {w.array(design.box.lower)};\n"
        f"static const omnilpv_real BOX_HI[{k}] = {w.array(design.box.upper)};\n"
        f"static const omnilpv_real BOX_TOL[{k}] = {w.array(_box_tolerance(design, w))};\n\n"
        "static omnilpv_real unit_clip(omnilpv_real t)\n{\n"
        "    return t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);\n}\n\n"
        "/* 1 when every scheduling variable of the box lies in it, widened by BOX_TOL: the certified set. A NaN is\n"
        " * outside. */\n"
        "static int in_certified_box(const omnilpv_real th[5])\n{\n"
        f"    return ({checks});\n}}\n\n"
        "/* The multilinear coordinates of th in the box, clipped, built axis by axis as Box.coordinates builds them\n"
        " * (the first axis the most significant bit of a vertex's index). */\n"
        "static void box_coordinates(const omnilpv_real th[5], omnilpv_real gam[N_VERTICES])\n{\n"
        "    omnilpv_real t;\n    size_t v;\n    gam[0] = 1.0;\n"
        f"{steps}\n}}"
    )


def _base_source(design: Design, w: _Writer, rate: float, sha: str) -> str:
    """The controller of a base of its own (``omnilpv_base_controller.c.in``): the sample of the compiled loop of
    any base (:mod:`omnilpv.sim.base_kernels`), the same API as the ring's with ``OMNILPV_N_WHEELS`` voltages."""
    model = design.model
    return fill_template(
        w.code(template_text("omnilpv_base_controller.c.in")),
        **_common(design, w, rate, sha),
        N_WHEELS=str(model.n_wheels),
        STRUCTURE=model.structure,
        P=w.array(model.P),
        BB=w.array(model.Bb),
        K_COULOMB=w.array(model.K),
        SPIN=w.real(1.0 if model.structure == "paper" else 0.0),
        BB_PINV=w.array(np.linalg.pinv(model.Bb)),
        BOX=w.code(_base_box(design, w)),
    )


def _example(design: Design, w: _Writer, rate: float) -> str:
    if is_paper_model(design.params):
        plant = fill_template(
            template_text("example_plant_ring.c.in"), PLANT_CONSTANTS=_constants(design.coefficients, w, plant=True)
        )
    else:
        plant = fill_template(template_text("example_plant_base.c.in"), PLANT_CONSTANTS=_base_plant(design.params))
    return fill_template(template_text("example_main.c.in"), VERSION=__version__, PLANT=plant)


def _base_plant(params: Any) -> str:
    """The example's plant constants for a base of its own, in double (the model of its wheels)."""
    wrench, drag = wheel_matrices(params)
    friction = [params.Bv, params.Bvn, params.Bw, params.Cv, params.Cvn, params.Cw]
    rows = [
        ("PLANT_WRENCH[3][OMNILPV_N_WHEELS]", c_array(wrench, False, "    "), "G diag(l Kt / (r R)) [N/V, N m/V]"),
        ("PLANT_D[3][3]", c_array(drag, False, "    "), "G diag((Kt l / r)^2 / R) G^T [N s/m]"),
        ("PLANT_FRICTION[6]", c_array(np.array(friction), False, "    "), "Bv, Bvn, Bw, Cv, Cvn, Cw"),
        ("PLANT_M", repr(float(params.M)), "mass [kg]"),
        ("PLANT_J", repr(float(params.J)), "inertia [kg m^2]"),
        ("PLANT_OMEGA_X_V", "1.0" if params.structure == "paper" else "0.0", "the paper's structure: 1"),
    ]
    return "\n".join(f"static const double {name} = {value}; /* {what} */" for name, value, what in rows)


def _makefile(precision: str) -> str:
    return fill_template(
        template_text("Makefile.in"),
        PRECISION=precision,
        CFLAGS=" ".join(STRICT_CFLAGS),
        CROSS_TARGET=" ".join(CROSS_TARGET),
        CROSS_EXTRA=" ".join(_cross_extra(precision)),
        CROSS_O=CROSS_OUTPUTS[0],
        CROSS_A=CROSS_OUTPUTS[1],
    )


def _clang_warnings() -> str:
    """The README's list of the clang warnings the code is not held to, and why."""
    return "\n".join(f"- `-Wno-{name}`: {why}." for name, why in CLANG_DISABLED_WARNINGS.items())


def _readme(design: Design, w: _Writer, rate: float, sha: str, prefix: str) -> str:
    cert = design.certificate.to_dict()
    sat = design.extra.get("saturation", {}).get("mode") if design.extra else None
    return fill_template(
        template_text("README.md.in"),
        PRECISION=w.precision,
        VERSION=__version__,
        DESIGN_SHA256=sha,
        SPEC_SHA256=design.spec_sha256,
        PARTITION=design.partition.name,
        N_REGIONS=str(design.partition.n_regions),
        OFFSET=f"{design.partition.offset:g}",
        SIGMA=f"{design.sigma:g}",
        OBJECTIVE=design.objective,
        SATURATION="" if sat is None else f"(saturation-aware, mode `{sat}`)",
        CERTIFIED=str(cert.get("passed", "n/a")),
        RATE=f"{rate:g}",
        MIN_RATE=f"{design.min_rate_hz:.4g}",
        U_MAX=f"{design.params.u_max:g}",
        DEADBAND=f"{FLOAT_SIGN_DEADBAND if w.single else SIGN_DEADBAND:g}",
        FLOAT_NOTE=template_text("float_note.md.in") if w.single else "",
        CFLAGS=" ".join(STRICT_CFLAGS),
        CLANG_CFLAGS=" ".join(CLANG_CFLAGS),
        CLANG_WARNINGS=_clang_warnings(),
        CROSS_CFLAGS=" ".join(cross_cflags(w.precision)),
        CROSS_O=CROSS_OUTPUTS[0],
        CROSS_A=CROSS_OUTPUTS[1],
        GAIN_BYTES=str(np.asarray(design.gains).size * (4 if w.single else 8)),
        GAIN_SHAPE=" x ".join(str(n) for n in np.asarray(design.gains).shape),
        REAL_BYTES="4" if w.single else "8",
    )
