"""Mutation testing of the Python modules that carry the README's guarantees (mutmut 3).

The configuration is ``[tool.mutmut]`` in pyproject.toml (which files, which tests).
This script picks the functions that carry the guarantees, runs ``mutmut run`` on
them with two workers, and prints the score per module as a Markdown table (the one
in MUTANTS.md).

Usage: ``python tools/mutants/run_mutmut.py [--score-only] [--max-children N] [--every K] [PATTERN ...]``
(patterns are mutmut's mutant names with ``*``; the default is the selection below). ``--every K``
runs a deterministic sample, every K-th mutant of each module in name order (the mutants
must have been generated once, by a previous run or ``mutmut run`` on any pattern); the
score then counts only the mutants run.
"""

from __future__ import annotations

import argparse
import collections
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MUTMUT = [sys.executable, "-m", "mutmut"]

#: The functions behind each guarantee, as mutmut mutant-name patterns.
SELECTION = {
    "control/design.py (design files and load)": [
        "omnilpv.control.design.xǁDesignǁload__mutmut_*", "omnilpv.control.design.xǁDesignǁfrom_dict__mutmut_*",
        "omnilpv.control.design.xǁDesignǁto_dict__mutmut_*", "omnilpv.control.design.x__numbers__mutmut_*",
        "omnilpv.control.design.x__digest__mutmut_*", "omnilpv.control.design.x__saturation_numbers__mutmut_*",
        "omnilpv.control.design.x_certify_design__mutmut_*", "omnilpv.control.design.x_frozen_samples__mutmut_*",
        "omnilpv.control.design.x__box_omega__mutmut_*",
    ],
    "lpv/certificate.py": ["omnilpv.lpv.certificate.*"],
    "control/saturation.py (certify_saturation)": ["omnilpv.control.saturation.x_certify_saturation__mutmut_*"],
    "validate.py": ["omnilpv.validate.*"],
    "studies/campaign/ (resume, determinism)": [
        f"omnilpv.studies.campaign.{name}__mutmut_*" for name in (
            "draws.x_draw_run", "runner.x_run_chunk", "spec.x_chunk_runs", "store.x_done_chunks",
            "store.x_chunk_problem", "store.x_campaign_key", "store.x_checksum", "store.x_write_chunk",
            "store.x_quarantine", "runner.x__run_chunks", "store.x_read_campaign_folder")
    ],
}

def results() -> dict[str, int | None]:
    """Exit code of every mutant mutmut has recorded (None: not run yet), from its meta files."""
    out: dict[str, int | None] = {}
    for meta in (ROOT / "mutants").rglob("*.meta"):
        out.update(json.loads(meta.read_text())["exit_code_by_key"])
    return out


def score(patterns_by_module: dict[str, list[str]]) -> str:
    """Markdown table per module; score = (killed + timeout) / mutants run ("no tests" counts as survived)."""
    import fnmatch

    from mutmut.stats import status_by_exit_code

    codes = results()
    lines = ["| module | mutants | killed | survived | no tests | timeout/other | not run | score |",
             "|---|---|---|---|---|---|---|---|"]
    survivors = []
    for module, patterns in patterns_by_module.items():
        names = [n for n in codes if any(fnmatch.fnmatch(n, p) for p in patterns)]
        count = collections.Counter()
        for n in names:
            code = codes[n]
            status = "not run" if code is None else status_by_exit_code[code]
            count[status] += 1
            if status in ("survived", "no tests"):
                survivors.append(n)
        run = len(names) - count["not run"]
        other = run - count["killed"] - count["survived"] - count["no tests"]
        pct = f"{100 * (count['killed'] + count['timeout']) / run:.1f} %" if run else "-"
        lines.append(f"| {module} | {len(names)} | {count['killed']} | {count['survived']} | {count['no tests']} | "
                     f"{other} | {count['not run']} | {pct} |")
    lines += ["", "Survivors:"] + [f"- `{n}`" for n in sorted(survivors)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("patterns", nargs="*")
    parser.add_argument("--max-children", type=int, default=2)
    parser.add_argument("--score-only", action="store_true")
    parser.add_argument("--every", type=int, default=1, help="run every K-th mutant of each module (a sample)")
    args = parser.parse_args(argv)
    selection = {"selected": args.patterns} if args.patterns else SELECTION
    if not args.score_only:
        patterns = [p for group in selection.values() for p in group]
        if args.every > 1:
            import fnmatch

            names = sorted(results())
            patterns = [n for group in selection.values()
                        for n in [m for m in names if any(fnmatch.fnmatch(m, p) for p in group)][::args.every]]
        code = subprocess.run([*MUTMUT, "run", "--max-children", str(args.max_children), *patterns], cwd=ROOT).returncode
        if code not in (0, 1):
            print(f"mutmut run failed (exit {code})")
            return code
    print(score(selection))
    return 0


if __name__ == "__main__":
    sys.exit(main())
