"""Design speed: the paper's feasibility design with its full certificate, and a robust design with four
uncertain parameters, each against its baseline measured in the same run.

* ``design(objective="feasibility")``: end to end, and its two parts, the LMIs (one quadrant solved, against
  all four quadrants solved) and the certificate (``certify_design``: X, the 96 vertex LMIs and the 18,000
  frozen closed loops). Target 50 ms.
* ``design(uncertainty={M, J, Bv, Cv: +-10 %})``: end to end, against the same design with the reference
  paths swapped back in: every vertex LMI written (``vertex_symmetry=False``) and the sampled-data
  certificate by Van Loan's exponential of every vertex loop with SVD norms. Target 5 s. Both designs must
  pass their certificates; their attraction levels and largest gains are printed side by side.
* ``design`` of six-wheel bases (at 60 degrees and at unequal angles, both objectives) against the paper's ring
  designed in the same run. Target 2 s.
* ``design(uncertainty={M, J})`` of the three example bases against the paper's ring's with the same box
  (``--only robust-bases``; no target: the time a robust design of a base takes, as a ratio).

Times are medians of interleaved repeats (wall clock and CPU of this process). Prints Markdown; asserts
nothing. Run: ``.venv/bin/python benchmarks/design_speed.py [--repeats 3] [--only SECTION ...]``
"""

from __future__ import annotations

import argparse
import functools
import importlib
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import omnilpv
from omnilpv.control.design import box_omega, certify_design, frozen_samples, make_partition
from omnilpv.lpv import LMIRegion, synthesize
from omnilpv.lpv import sampled as sampled_module
from omnilpv.robot.errormodel import polytopic_system, theta_box

FEASIBILITY_TARGET_S = 0.050
ROBUST_TARGET_S = 5.0
ROBUST_WIDTHS = {"M": 0.1, "J": 0.1, "Bv": 0.1, "Cv": 0.1}


def timed(fn: Callable[[], object]) -> tuple[float, float, object]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, out


def interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, tuple[float, float, object]]:
    """Median wall and CPU time of each function, called in turn ``repeats`` times, and its last result."""
    runs: dict[str, list[tuple[float, float, object]]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            runs[name].append(timed(fn))
    return {
        name: (statistics.median(r[0] for r in rs), statistics.median(r[1] for r in rs), rs[-1][2])
        for name, rs in runs.items()
    }


def _uncached(fn: Callable[[], object]) -> Callable[[], object]:
    """``fn`` with the design caches emptied first (equal specifications otherwise share one design)."""
    design_module = importlib.import_module("omnilpv.control.design")

    def run() -> object:
        design_module._design_cached.cache_clear()
        design_module._ROBUST_CACHE.clear()
        return fn()

    return run


def bench_feasibility(repeats: int) -> list[str]:
    params = omnilpv.RobotParams.paper()
    co = params.coefficients()
    part = make_partition("quadrants")
    box = theta_box(co)
    system = polytopic_system(co, box, part)
    region = LMIRegion.halfplane(0.1)
    found = interleaved(
        {
            "design": _uncached(lambda: omnilpv.design(params, objective="feasibility")),
            "lmis, one quadrant solved": lambda: synthesize(system, region, objective="feasibility"),
            "lmis, all four solved": lambda: synthesize(system, region, objective="feasibility", use_symmetry=False),
        },
        repeats,
    )
    d = found["design"][2]
    found["certificate"] = interleaved(
        {"certificate": lambda: certify_design(params, 0.1, part, box, d.X, d.gains)}, repeats
    )["certificate"]
    # what bounds the certificate: LAPACK's eigenvalues of the 18,000 frozen closed loops, on one core
    samples = frozen_samples(co, box, part, omega_max=box_omega(co, box))
    gains = np.einsum("sv,svmn->smn", samples.gamma, d.gains[samples.region])
    closed = samples.A + samples.B @ gains
    found["eigenvalues of the frozen closed loops alone, one core"] = interleaved(
        {"eig": lambda: np.linalg.eigvals(closed)}, repeats
    )["eig"]
    total = found["design"][0]
    lines = [
        '## Design speed: `design(objective="feasibility")` with its full certificate',
        "",
        "| path | wall | CPU | share of the design (wall) |",
        "|---|---|---|---|",
    ]
    for name in (
        "design",
        "lmis, one quadrant solved",
        "lmis, all four solved",
        "certificate",
        "eigenvalues of the frozen closed loops alone, one core",
    ):
        wall, cpu, _ = found[name]
        lines.append(f"| {name} | {wall * 1e3:.1f} ms | {cpu * 1e3:.1f} ms | {wall / total:.2f} |")
    lines += [
        "",
        f"Design / target ({FEASIBILITY_TARGET_S * 1e3:.0f} ms): {total / FEASIBILITY_TARGET_S:.2f}; one quadrant "
        f"against four: {found['lmis, one quadrant solved'][0] / found['lmis, all four solved'][0]:.2f}. "
        f"Certificate passed: {d.certificate.passed}.",
        "",
    ]
    return lines


def _reference_zoh_closed_loops(A: np.ndarray, BK: np.ndarray, h: float) -> np.ndarray:
    """The reference path: Van Loan's exponential of ``[[A, B K], [0, 0]] h`` for every entry of the stack."""
    A, BK = np.asarray(A, dtype=float), np.asarray(BK, dtype=float)
    n = A.shape[1]
    F = np.zeros((A.shape[0], 2 * n, 2 * n))
    F[:, :n, :n], F[:, :n, n:] = A, BK
    E = sampled_module.expm_stack(F * h)
    return E[:, :n, :n] + E[:, :n, n:]


def _reference_norms(N: np.ndarray) -> np.ndarray:
    return np.linalg.norm(N, ord=2, axis=(1, 2))


def _with_reference_paths(fn: Callable[[], object]) -> Callable[[], object]:
    """``fn`` run with every vertex LMI written and the reference sampled-data path, restored afterwards."""
    robust_design = importlib.import_module("omnilpv.control.robust_design")

    def run() -> object:
        saved = (
            robust_design.synthesize_invariant_set,
            sampled_module.zoh_closed_loops,
            sampled_module._spectral_norms,
        )
        robust_design.synthesize_invariant_set = functools.partial(saved[0], vertex_symmetry=False)
        sampled_module.zoh_closed_loops = _reference_zoh_closed_loops
        sampled_module._spectral_norms = _reference_norms
        try:
            return fn()
        finally:
            (
                robust_design.synthesize_invariant_set,
                sampled_module.zoh_closed_loops,
                sampled_module._spectral_norms,
            ) = saved

    return run


def bench_robust(repeats: int) -> list[str]:
    params = omnilpv.RobotParams.paper()

    def robust() -> object:
        return omnilpv.design(params, uncertainty=ROBUST_WIDTHS)

    found = interleaved(
        {
            "orbits and distinct plants": _uncached(robust),
            "every vertex (reference)": _uncached(_with_reference_paths(robust)),
        },
        repeats,
    )
    lines = [
        "## Design speed: robust design, M, J, Bv, Cv at +-10 %",
        "",
        "| path | wall | CPU | attraction level gamma | largest gain | certificate |",
        "|---|---|---|---|---|---|",
    ]
    for name, (wall, cpu, d) in found.items():
        info = d.extra["uncertainty"]  # type: ignore[attr-defined]
        gamma = info["promise"].get("attraction_level", info["promise"].get("gamma", float("nan")))
        gain = float(np.max(np.linalg.norm(np.asarray(d.gains), ord=2, axis=(-2, -1))))  # type: ignore[attr-defined]
        lines.append(
            f"| {name} | {wall:.2f} s | {cpu:.2f} s | {gamma} | {gain:.4f} | {info['certificate']['passed']} |"
        )
    new, ref = found["orbits and distinct plants"], found["every vertex (reference)"]
    lines += [
        "",
        f"Ratio to the reference: {new[0] / ref[0]:.2f} wall, {new[1] / ref[1]:.2f} CPU; "
        f"design / target ({ROBUST_TARGET_S:g} s): {new[0] / ROBUST_TARGET_S:.2f}.",
        "",
    ]
    return lines


#: Six omni wheels: at 60 degrees (a relabelling symmetry of order 6: one sector solved) and at unequal angles
#: (no symmetry: every sector solved, and translation coupled to rotation: four box axes).
SIX_WHEELS = {
    "six at 60 deg": [0.0, 60.0, 120.0, 180.0, 240.0, 300.0],
    "six at unequal angles": [10.0, 50.0, 130.0, 170.0, 250.0, 300.0],
}
SIX_TARGET_S = 2.0


def bench_six_wheels(repeats: int) -> list[str]:
    """``design`` of six-wheel bases (the default guaranteed-cost objective and feasibility), each certified, against
    the paper's ring designed in the same run."""
    robots = {
        name: omnilpv.RobotParams.from_mapping({"structure": "rigid", "ring": {"angles_deg": a, "radius": 0.12}})
        for name, a in SIX_WHEELS.items()
    }
    fns: dict[str, Callable[[], object]] = {
        "paper's ring (baseline)": _uncached(lambda: omnilpv.design(omnilpv.RobotParams.paper(), sigma=0.3))
    }
    for name, robot in robots.items():
        for objective in ("guaranteed_cost", "feasibility"):
            fns[f"{name}, {objective}"] = _uncached(
                lambda robot=robot, objective=objective: omnilpv.design(robot, sigma=0.3, objective=objective)
            )
    found = interleaved(fns, repeats)
    base = found["paper's ring (baseline)"][0]
    lines = [
        "## Design speed: six-wheel bases, `design(robot, sigma=0.3)` with its certificate",
        "",
        "| design | sectors x box vertices | wall | CPU | against the paper's ring | against the 2 s target |",
        "|---|---|---|---|---|---|",
    ]
    for name, (wall, cpu, d) in found.items():
        shape = f"{d.gains.shape[0]} x {d.gains.shape[1]}"  # type: ignore[attr-defined]
        lines.append(
            f"| {name} | {shape} | {wall:.2f} s | {cpu:.2f} s | {wall / base:.2f} | {wall / SIX_TARGET_S:.2f} |"
        )
    lines.append("")
    return lines


#: The bases' box: their inertias (as in tests/test_base_robust.py), on the examples' circle turned by 0.5 rad.
BASE_WIDTHS = {"M": 0.1, "J": 0.15}
BASE_EXAMPLES = ("three_wheel", "mecanum", "robocup")


def bench_robust_bases(repeats: int) -> list[str]:
    """Robust designs of the three example bases, each certified, against the paper's ring's robust design with the
    same widths and circle, measured in the same run (interleaved)."""
    from omnilpv.studies.experiment import Experiment

    circle = omnilpv.Circle(radius=1.0, period=20.0, heading_offset=0.5)
    examples = Path(__file__).resolve().parents[1] / "examples"
    robots = {"paper's ring (baseline)": omnilpv.RobotParams.paper()}
    robots.update({name: Experiment.from_toml(examples / f"{name}.toml").params for name in BASE_EXAMPLES})

    def designer(params: omnilpv.RobotParams) -> Callable[[], object]:
        return _uncached(lambda: omnilpv.design(params, sigma=0.3, trajectory=circle, uncertainty=BASE_WIDTHS))

    found = interleaved({name: designer(p) for name, p in robots.items()}, repeats)
    ref = found["paper's ring (baseline)"][0]
    lines = [
        "## Design speed: robust designs of a base, `design(robot, sigma=0.3, uncertainty={M: 0.1, J: 0.15})`",
        "",
        "The examples' circle with its heading turned by 0.5 rad; each design with its certificate (2,000 sampled "
        "robots, the vertex check of 64), against the paper's ring designed with the same box in the same run "
        f"({repeats} interleaved repeats, medians).",
        "",
        "| robot | wall | CPU | ratio to the ring | `F` in x | `T` |",
        "|---|---|---|---|---|---|",
    ]
    for name, (wall, cpu, d) in found.items():
        pr = d.extra["uncertainty"]["promise"]  # type: ignore[attr-defined]
        lines.append(
            f"| {name} | {wall:.2f} s | {cpu:.2f} s | {wall / ref:.2f} | {1000 * pr['F']['x_m']:.1f} mm | "
            f"{pr['time_T_s']:.2f} s |"
        )
    return [*lines, ""]


SECTIONS = {
    "feasibility": lambda r: bench_feasibility(r * 5),
    "robust": bench_robust,
    "six-wheels": bench_six_wheels,
    "robust-bases": bench_robust_bases,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=sorted(SECTIONS), action="append", help="sections to run (default: all)")
    args = parser.parse_args()
    omnilpv.design(objective="feasibility")  # imports, first-call costs
    repeats = max(args.repeats, 1)
    print("\n".join(line for name in (args.only or SECTIONS) for line in SECTIONS[name](repeats)))


if __name__ == "__main__":
    main()
