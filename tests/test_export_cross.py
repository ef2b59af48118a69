"""The exported controller as a microcontroller engineer builds it: for a Cortex-M4F, and under clang's every warning.

The cross build (``make cross``, :func:`omnilpv.export.c.cross_cflags`) is compiled with ``arm-none-eabi-gcc``
when it is on PATH, and its object read back with ``arm-none-eabi-objdump`` and ``-size``: the float export has
no double-precision code, fits the gain table plus a code budget, and builds without a warning. clang, when on
PATH, holds the generated C to ``-Weverything`` but the warnings :data:`CLANG_DISABLED_WARNINGS` names (the
export's README lists the same). The toolchains: Debian's ``gcc-arm-none-eabi libnewlib-arm-none-eabi clang``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from omnilpv.export import export_c
from omnilpv.export.c import (
    CLANG_CFLAGS,
    CLANG_DISABLED_WARNINGS,
    CROSS_OUTPUTS,
    CROSS_TARGET,
    DEFAULT_PREFIX,
    cross_cflags,
)

ARM_GCC = shutil.which("arm-none-eabi-gcc")
CLANG = shutil.which("clang")
MAKE = shutil.which("make")
needs_arm = pytest.mark.skipif(
    ARM_GCC is None or MAKE is None,
    reason="arm-none-eabi-gcc or make not on PATH (Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)",
)
needs_clang = pytest.mark.skipif(CLANG is None, reason="clang not on PATH (Debian: apt-get install clang)")

#: A Cortex-M7 with a double-precision FPU: the double export's own target, where doubles are instructions.
CORTEX_M7 = ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard")

#: Double-precision work in ``objdump -dr`` of an ARM object: a VFP instruction on doubles (``vmul.f64``,
#: ``vcvt.f64.f32``), a call of a software double helper (``__aeabi_dmul``, ``__aeabi_f2d``; GCC's
#: ``__adddf3``, ``__extendsfdf2``), or a call of the double libm (``sin``, not ``sinf``).
DOUBLE_CODE = re.compile(
    r"\.f64\b|\b__aeabi_(?:d\w+|\w+2d)\b|\b__\w*df\w*|\bR_ARM_\w+\s+(?:sin|cos|sincos|floor|fabs|sqrt)\b"
)

#: Code (and the few constants beside the gain table) the float controller may take on the Cortex-M4F at -O2.
#: Measured with GCC 12.2: 3412 bytes of .text and 16 of .rodata besides the table; the budget leaves half
#: again for other compiler versions. A float build that fell back to software double (the double export's
#: code on the Cortex-M4F is 7 kB) is over it, and the test checks that it is.
CODE_BUDGET = 5 * 1024


def _table_bytes(design, precision: str) -> int:
    """Bytes of the ``static const`` gain table: regions x vertices x 4 wheels x 6 errors reals."""
    return int(design.gains.size) * (4 if precision == "float" else 8)


def _run(cmd, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, check=False)


@pytest.fixture(scope="module")
def exports(paper_design, tmp_path_factory):
    """Both precisions, with the default prefix and with another one."""
    root = tmp_path_factory.mktemp("export-cross")
    return {
        (p, prefix): export_c(paper_design, root / f"{p}-{prefix}", p, prefix=prefix)
        for p in ("double", "float")
        for prefix in (DEFAULT_PREFIX, "robot2")
    }


# -- the README and the Makefile say what the tests hold the code to -------------------------------------------


def test_the_readme_names_each_disabled_clang_warning_and_the_cross_recipe(exports):
    assert [f for f in CLANG_CFLAGS if f.startswith("-Wno-")] == [f"-Wno-{n}" for n in CLANG_DISABLED_WARNINGS]
    assert "-Weverything" in CLANG_CFLAGS and "-std=c99" in CLANG_CFLAGS
    for (precision, prefix), ex in exports.items():
        readme = (ex.out_dir / "README.md").read_text()
        assert " ".join(CLANG_CFLAGS) in readme
        for name, why in CLANG_DISABLED_WARNINGS.items():  # the README names the export's own symbols
            assert f"- `-Wno-{name}`: {why.replace('omnilpv_', prefix + '_')}." in readme
        assert "make cross CROSS=arm-none-eabi-" in readme
        assert " ".join(cross_cflags(precision)) in readme
        makefile = (ex.out_dir / "Makefile").read_text()
        assert re.search(r"^cross: ", makefile, re.M)
        default = re.search(r"^CROSS_CFLAGS \?= (.*)$", makefile, re.M)
        assert default and ("-fsingle-precision-constant" in default.group(1).split()) is (precision == "float")


def test_the_cross_flags_are_the_cortex_m4f_and_the_warnings_asked_for():
    for precision in ("double", "float"):
        flags = cross_cflags(precision)
        assert set(CROSS_TARGET) <= set(flags)
        assert {"-Wall", "-Wextra", "-Wdouble-promotion", "-std=c99", "-O2", "-ffp-contract=off"} <= set(flags)
        assert ("-fsingle-precision-constant" in flags) is (precision == "float")
    assert CROSS_TARGET == ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")


@pytest.mark.parametrize("prefix", [DEFAULT_PREFIX, "robot2"])
def test_a_cross_build_in_the_folder_does_not_block_a_new_export(paper_design, tmp_path, prefix):
    """What `make cross` leaves is a build output, like `make`'s: exporting again needs no --force. The
    file names are the same whatever the symbol prefix."""
    export_c(paper_design, tmp_path, "float", prefix=prefix)
    for name in CROSS_OUTPUTS:
        (tmp_path / name).write_bytes(b"\0")
    export_c(paper_design, tmp_path, "float", prefix=prefix)
    assert all((tmp_path / name).is_file() for name in CROSS_OUTPUTS)
    makefile = (tmp_path / "Makefile").read_text()
    clean = re.search(r"^clean:\n\trm -f (.*)$", makefile, re.M)
    assert clean and set(CROSS_OUTPUTS) <= set(clean.group(1).split())
    assert re.search(rf"^{re.escape(CROSS_OUTPUTS[0])}: omnilpv_controller.c", makefile, re.M)
    assert re.search(rf"^{re.escape(CROSS_OUTPUTS[1])}: {re.escape(CROSS_OUTPUTS[0])}$", makefile, re.M)


# -- clang -Weverything ----------------------------------------------------------------------------------------


@needs_clang
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("prefix", [DEFAULT_PREFIX, "robot2"])
def test_clang_weverything_finds_nothing_but_the_named_warnings(exports, precision, prefix, tmp_path):
    ex = exports[(precision, prefix)]
    proc = _run([CLANG, *CLANG_CFLAGS, "-Werror", "-c", "-o", tmp_path / "c.o", ex.source])
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    example = _run([CLANG, *CLANG_CFLAGS, "-Werror", "-I", ex.out_dir, "-fsyntax-only", ex.out_dir / "example_main.c"])
    assert example.returncode == 0 and example.stderr == "", example.stderr


@needs_clang
def test_clang_weverything_is_on_the_padding_warning_fires_without_its_flag(exports, tmp_path):
    """The float state is padded before its 64-bit counter: without -Wno-padded the strict build fails on it."""
    flags = [f for f in CLANG_CFLAGS if f != "-Wno-padded"]
    proc = _run([CLANG, *flags, "-Werror", "-c", "-o", tmp_path / "c.o", exports[("float", DEFAULT_PREFIX)].source])
    assert proc.returncode != 0 and "-Wpadded" in proc.stderr, proc.stderr


# -- arm-none-eabi-gcc for the Cortex-M4F ------------------------------------------------------------------------


def _cross(folder: Path, precision: str, target: tuple[str, ...] = CROSS_TARGET) -> Path:
    """`make cross` in ``folder`` with the toolchain found, -Werror added; returns the object. Checks first
    that the Makefile's default command is :func:`cross_cflags` (for ``target`` given as CROSS_TARGET)."""
    prefix = str(ARM_GCC)[: -len("gcc")]
    assign = [f"CROSS={prefix}"] + ([] if target == CROSS_TARGET else ["CROSS_TARGET=" + " ".join(target)])
    dry = _run([MAKE, "-n", "-C", folder, *assign, "cross"])
    assert dry.returncode == 0, dry.stderr
    flags = " ".join(cross_cflags(precision, target))
    assert f"{prefix}gcc {flags} -c -o {CROSS_OUTPUTS[0]} omnilpv_controller.c" in dry.stdout, dry.stdout
    build = _run([MAKE, "-s", "-C", folder, *assign, f"CROSS_CFLAGS={flags} -Werror", "cross"])
    assert build.returncode == 0 and build.stderr == "", build.stderr  # (c): not a warning, with -Werror
    assert (folder / CROSS_OUTPUTS[1]).is_file()
    return folder / CROSS_OUTPUTS[0]


def _tool(name: str) -> str:
    return str(ARM_GCC)[: -len("gcc")] + name


def _double_code(obj: Path) -> list[str]:
    dump = _run([_tool("objdump"), "-dr", obj.name], cwd=obj.parent)  # relative name: no path in the text
    assert dump.returncode == 0, dump.stderr
    return DOUBLE_CODE.findall(dump.stdout)


def _size(obj: Path) -> tuple[int, int, int]:
    """(text, data, bss) of ``obj`` by ``size`` (Berkeley format: text counts .rodata, the gain table)."""
    out = _run([_tool("size"), obj.name], cwd=obj.parent)
    assert out.returncode == 0, out.stderr
    text, data, bss = (int(v) for v in out.stdout.splitlines()[1].split()[:3])
    return text, data, bss


@pytest.fixture(scope="module")
def cross_objects(exports, paper_design, tmp_path_factory):
    """The cross objects: float and double for the Cortex-M4F, double for a Cortex-M7 (a copy of the export)."""
    objects = {
        "float-m4f": _cross(exports[("float", DEFAULT_PREFIX)].out_dir, "float"),
        "double-m4f": _cross(exports[("double", DEFAULT_PREFIX)].out_dir, "double"),
    }
    m7 = export_c(paper_design, tmp_path_factory.mktemp("export-m7") / "double", "double")
    objects["double-m7"] = _cross(m7.out_dir, "double", CORTEX_M7)
    return objects


@needs_arm
def test_the_float_build_for_the_cortex_m4f_has_no_double_code(cross_objects):
    assert _double_code(cross_objects["float-m4f"]) == []
    # the pattern sees double code: software helpers and the double libm on the M4F, instructions on the M7
    soft = _double_code(cross_objects["double-m4f"])
    assert any(m.startswith("__aeabi_d") for m in soft) and any(m.startswith("R_ARM") for m in soft), soft
    assert ".f64" in _double_code(cross_objects["double-m7"])
    nm = _run([_tool("nm"), cross_objects["float-m4f"]])
    undefined = {line.split()[-1] for line in nm.stdout.splitlines() if line.split()[-2:-1] == ["U"]}
    assert undefined <= {"sinf", "cosf", "sincosf", "floorf", "fabsf", "memset", "memcpy"}, undefined
    defined = {line.split()[-1] for line in nm.stdout.splitlines() if line.split()[-2:-1] == ["T"]}
    assert defined == {"omnilpv_init", "omnilpv_step"}


@needs_arm
def test_the_cortex_m4f_build_is_the_gain_table_plus_a_code_budget(cross_objects, paper_design):
    text, data, bss = _size(cross_objects["float-m4f"])
    table = _table_bytes(paper_design, "float")
    assert data == 0 and bss == 0  # no mutable global state: the caller's omnilpv_state is the RAM
    assert table <= text + data <= table + CODE_BUDGET, (text, data, table)
    d_text, d_data, d_bss = _size(cross_objects["double-m4f"])
    d_table = _table_bytes(paper_design, "double")
    assert d_data == 0 and d_bss == 0
    assert d_text + d_data > text + data and d_text + d_data >= d_table
    # the budget tells software double apart: the double export's code on the M4F is over it
    assert d_text + d_data - d_table > CODE_BUDGET
    m7_text, _, _ = _size(cross_objects["double-m7"])
    assert d_table <= m7_text <= d_table + CODE_BUDGET  # with a double FPU, double costs the table alone
