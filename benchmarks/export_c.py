"""What the generated C controller costs: ns per ``omnilpv_step`` here, operations per step, a Cortex-M4F estimate.

Called by ``benchmarks/run.py`` (``make bench``); runnable alone: ``python benchmarks/export_c.py``.

* Time: a C harness (``-O2``, the strict flags) replays the 20,001 samples of the Section 5
  run (states recorded from ``omnilpv.simulate``) through ``omnilpv_step``; median over repeats.
  The baseline, measured in the same run, is the compiled kernel's closed-loop sample
  (numba: the same controller plus the plant's RK4).
* Operations: the generated ``omnilpv_controller.c`` compiled as C++ with ``omnilpv_real`` a
  class that counts every arithmetic operation, comparison and libm call (a dynamic count over
  the same replay, so branches are counted as taken).
* Cortex-M4F at 168 MHz: counted operations times the FPU latencies of the Cortex-M4 Technical
  Reference Manual (ARM DDI 0439, table 7-1: VADD/VSUB/VMUL/VNEG/VABS/VCMP 1 cycle, VDIV 14
  cycles), plus 2 cycles per single-precision load (VLDR) of a gain-table entry and stated
  assumptions for ``sinf``/``cosf``/``floorf`` (library code, not FPU instructions).
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import omnilpv
from omnilpv.export import export_c
from omnilpv.export.c import STRICT_CFLAGS, find_c_compiler
from omnilpv.sim.simulate import _run_compiled

#: Cortex-M4F cycle assumptions for the library calls (single-precision libm; the figure depends on
#: the library: CMSIS-DSP's table-based arm_sin_f32/arm_cos_f32 are several times faster).
M4F_SINCOS_CYCLES = 120  # each of sinf, cosf
M4F_FLOOR_CYCLES = 12
M4F_CLOCK_HZ = 168e6

_TIMING_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "omnilpv_controller.h"

int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    long n = atol(argv[2]), repeats = atol(argv[3]), k, r, i;
    double *raw = malloc(sizeof(double) * 15 * (size_t)n);
    omnilpv_real *data = malloc(sizeof(omnilpv_real) * 15 * (size_t)n), qr0[6], u[4];
    omnilpv_state s;
    double best = 1e300, sink = 0.0;
    if (f == NULL || fread(raw, sizeof(double), 15 * (size_t)n, f) != 15 * (size_t)n) return 2;
    fclose(f);
    for (i = 0; i < 15 * n; ++i) data[i] = (omnilpv_real)raw[i];
    for (i = 0; i < 6; ++i) qr0[i] = (omnilpv_real)atof(argv[4 + i]);
    for (r = 0; r < repeats; ++r) {
        struct timespec a, b;
        double ns;
        omnilpv_init(&s, qr0);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < n; ++k) {
            const omnilpv_real *row = data + 15 * k;
            if (omnilpv_step(&s, row, row + 6, row + 9, row + 12, u) != 0) return 3;
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        sink += (double)u[0];
        ns = ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)n;
        printf("%.3f\n", ns);
        if (ns < best) best = ns;
    }
    fprintf(stderr, "%g\n", sink);
    free(raw);
    free(data);
    return 0;
}
"""

_COUNTING_TYPE = r"""
#include <cmath>
#include <cstdint>
#include <cstdio>
struct OpCount { long add, mul, div, neg, cmp, abs, sin, cos, floor, finite, table; };
static OpCount ops = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
struct Counted {
    double v;
    Counted() : v(0.0) {}
    Counted(double x) : v(x) {}
    explicit operator int() const { return (int)v; }
    Counted &operator+=(Counted o) { ++ops.add; v += o.v; return *this; }
    Counted &operator-=(Counted o) { ++ops.add; v -= o.v; return *this; }
    Counted &operator*=(Counted o) { ++ops.mul; v *= o.v; return *this; }
    Counted &operator/=(Counted o) { ++ops.div; v /= o.v; return *this; }
};
inline Counted operator+(Counted a, Counted b) { ++ops.add; return Counted(a.v + b.v); }
inline Counted operator-(Counted a, Counted b) { ++ops.add; return Counted(a.v - b.v); }
inline Counted operator*(Counted a, Counted b) { ++ops.mul; return Counted(a.v * b.v); }
inline Counted operator/(Counted a, Counted b) { ++ops.div; return Counted(a.v / b.v); }
inline Counted operator-(Counted a) { ++ops.neg; return Counted(-a.v); }
inline bool operator<(Counted a, Counted b) { ++ops.cmp; return a.v < b.v; }
inline bool operator>(Counted a, Counted b) { ++ops.cmp; return a.v > b.v; }
inline bool operator<=(Counted a, Counted b) { ++ops.cmp; return a.v <= b.v; }
inline bool operator>=(Counted a, Counted b) { ++ops.cmp; return a.v >= b.v; }
inline bool operator==(Counted a, Counted b) { ++ops.cmp; return a.v == b.v; }
inline bool operator!=(Counted a, Counted b) { ++ops.cmp; return a.v != b.v; }
inline Counted fabs(Counted a) { ++ops.abs; return Counted(std::fabs(a.v)); }
inline Counted sin(Counted a) { ++ops.sin; return Counted(std::sin(a.v)); }
inline Counted cos(Counted a) { ++ops.cos; return Counted(std::cos(a.v)); }
inline Counted floor(Counted a) { ++ops.floor; return Counted(std::floor(a.v)); }
inline bool isfinite(Counted a) { ++ops.finite; return std::isfinite(a.v); }
inline Counted fabsf(Counted a) { return fabs(a); }
inline Counted sinf(Counted a) { return sin(a); }
inline Counted cosf(Counted a) { return cos(a); }
inline Counted floorf(Counted a) { return floor(a); }
"""

_COUNTING_MAIN = r"""
#include <cstdlib>
int main(int argc, char **argv)
{
    FILE *f = std::fopen(argv[1], "rb");
    long n = std::atol(argv[2]);
    double row[15];
    omnilpv_real q[6], pd[3], dpd[3], ddpd[3], qr0[6], u[4];
    omnilpv_state s;
    for (int i = 0; i < 6; ++i) qr0[i] = std::atof(argv[3 + i]);
    omnilpv_init(&s, qr0);
    ops = OpCount{0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0};
    for (long k = 0; k < n; ++k) {
        if (std::fread(row, sizeof(double), 15, f) != 15) return 2;
        for (int i = 0; i < 6; ++i) q[i] = row[i];
        for (int i = 0; i < 3; ++i) { pd[i] = row[6 + i]; dpd[i] = row[9 + i]; ddpd[i] = row[12 + i]; }
        if (omnilpv_step(&s, q, pd, dpd, ddpd, u) != 0) return 3;
    }
    std::printf("%ld %ld %ld %ld %ld %ld %ld %ld %ld %ld\n", ops.add, ops.mul, ops.div, ops.neg, ops.cmp, ops.abs,
                ops.sin, ops.cos, ops.floor, ops.finite);
    return 0;
}
"""


def _samples(design: omnilpv.Design) -> tuple[np.ndarray, np.ndarray]:
    run = omnilpv.simulate(design)
    _, dp, ddp = omnilpv.Circle().evaluate(run.t + 0.5 / run.rate)
    table = np.ascontiguousarray(np.column_stack([run.q, run.desired, dp.T, ddp.T]), dtype=np.float64)
    return table, run.qr[0]


def bench_export_c(log, repeats: int = 15) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """Append the C-controller section to the benchmark log; returns the numbers."""
    cc, cxx = find_c_compiler(), shutil.which("g++") or shutil.which("clang++")
    if cc is None:
        log("\n## Generated C controller\n\nskipped: no C compiler on PATH")
        return {}
    design = omnilpv.design()
    table, qr0 = _samples(design)
    n = table.shape[0]
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="omnilpv-bench-c-") as tmp:
        root = Path(tmp)
        data = root / "states.bin"
        table.tofile(data)
        qr_args = [repr(float(v)) for v in qr0]
        for precision in ("double", "float"):
            ex = export_c(design, root / precision, precision)
            (ex.out_dir / "bench.c").write_text(_TIMING_HARNESS)
            exe = ex.out_dir / "bench"
            subprocess.run(
                [cc, *STRICT_CFLAGS, "-o", str(exe), str(ex.out_dir / "bench.c"), str(ex.source), "-lm"],
                check=True,
                capture_output=True,
                text=True,
            )
            lines = subprocess.run(
                [str(exe), str(data), str(n), str(repeats), *qr_args], check=True, capture_output=True, text=True
            ).stdout.split()
            out[f"ns_{precision}"] = statistics.median(float(v) for v in lines)
        # baseline in the same run: the compiled kernel's closed-loop sample (controller + plant RK4)
        dt, rates = 1e-3, np.ascontiguousarray(table[:, 9:15])
        _run_compiled(design, design.params, dt, 1, rates, np.zeros(6), qr0)  # compiled / cached
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            _run_compiled(design, design.params, dt, 1, rates, np.zeros(6), qr0)
            times.append(time.perf_counter() - start)
        out["ns_kernel_sample"] = statistics.median(times) / n * 1e9
        if cxx is not None:
            ex = export_c(design, root / "count", "float")  # the build an M4F runs
            header = ex.header.read_text().replace("typedef float omnilpv_real;", "typedef Counted omnilpv_real;")
            # the header's check that its real is a float (8-byte Counted stands in for it here)
            header = header.replace("[(sizeof(omnilpv_real) == sizeof(float)) ? 1 : -1]", "[1]")
            ex.header.write_text(header)
            (ex.out_dir / "counted.hpp").write_text(_COUNTING_TYPE)
            (ex.out_dir / "count_main.cpp").write_text('#include "omnilpv_controller.c"\n' + _COUNTING_MAIN)
            exe = ex.out_dir / "count"
            subprocess.run(
                [
                    cxx,
                    "-O1",
                    "-include",
                    str(ex.out_dir / "counted.hpp"),
                    "-x",
                    "c++",
                    "-o",
                    str(exe),
                    str(ex.out_dir / "count_main.cpp"),
                ],
                check=True,
                capture_output=True,
                text=True,
            )
            counts = subprocess.run(
                [str(exe), str(data), str(n), *qr_args], check=True, capture_output=True, text=True
            ).stdout.split()
            names = ("add", "mul", "div", "neg", "cmp", "abs", "sin", "cos", "floor", "finite")
            for name, value in zip(names, counts, strict=False):
                out[f"ops_{name}"] = int(value) / n
    gains_loaded = 8 * 4 * 6  # the 8 vertex gains of the sector, every entry once per step
    log("\n## Generated C controller (`omnilpv export-c`), one `omnilpv_step` per sample\n")
    log(
        f"Replay of the Section 5 run ({n:,} samples) through `omnilpv_step`, compiled with "
        f"`{cc} {' '.join(STRICT_CFLAGS)}`; baseline: the compiled kernel's closed-loop sample measured in this run.\n"
    )
    log("| path | time per sample | ratio to the kernel's closed-loop sample |")
    log("|---|---|---|")
    log(f"| compiled kernel (numba): controller + plant RK4 | {out['ns_kernel_sample']:.0f} ns | 1 |")
    for precision in ("double", "float"):
        log(
            f"| generated C, {precision}: controller only | {out[f'ns_{precision}']:.0f} ns | "
            f"{out[f'ns_{precision}'] / out['ns_kernel_sample']:.2f} |"
        )
    if "ops_add" in out:
        arith = out["ops_add"] + out["ops_mul"] + out["ops_neg"] + out["ops_cmp"] + out["ops_abs"]
        m4f = (
            arith
            + 14 * out["ops_div"]
            + 2 * gains_loaded
            + M4F_SINCOS_CYCLES * (out["ops_sin"] + out["ops_cos"])
            + M4F_FLOOR_CYCLES * out["ops_floor"]
        )
        out["m4f_cycles"] = m4f
        log(
            "\nOperations per step of the float build (dynamic count: the controller compiled as C++ with a "
            "counting number type, averaged over the replay; the double build has 9 adds fewer, no carried sums):\n"
        )
        log("| adds/subs | multiplies | divisions | negations | comparisons | fabs | sin | cos | floor | isfinite |")
        log("|---|---|---|---|---|---|---|---|---|---|")
        log(
            "| "
            + " | ".join(
                f"{out['ops_' + k]:.1f}"
                for k in ("add", "mul", "div", "neg", "cmp", "abs", "sin", "cos", "floor", "finite")
            )
            + " |"
        )
        log(
            f"\nCortex-M4F at 168 MHz, float build (estimate, not a measurement): {arith:.0f} one-cycle FPU operations "
            f"(VADD/VSUB/VMUL/VNEG/VCMP/VABS, ARM DDI 0439 table 7-1) + {out['ops_div']:.0f} VDIV x 14 cycles + "
            f"{gains_loaded} gain-table loads x 2 cycles (VLDR) + sinf and cosf x {M4F_SINCOS_CYCLES} cycles each "
            f"(assumed; library code, CMSIS-DSP's table-based arm_sin_f32 is faster) + floorf x {M4F_FLOOR_CYCLES} "
            f"= about {m4f:.0f} cycles, "
            f"{m4f / M4F_CLOCK_HZ * 1e6:.1f} us per step: {m4f / M4F_CLOCK_HZ * 1e3 * 100:.1f} % of a 1 kHz period. "
            "Not counted: integer and address arithmetic, stores, flash wait states (the ART accelerator hides most "
            "on an STM32F4); a fused VFMA (3 cycles) would replace a VMUL + VADD pair. The double build has no FPU "
            "there (software floating point, tens of cycles per operation): use the float build on an M4F."
        )
    return out


if __name__ == "__main__":
    results = bench_export_c(lambda s: print(s, flush=True))
    sys.exit(0 if results else 1)
