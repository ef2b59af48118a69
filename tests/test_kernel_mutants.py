"""The scripted kernel mutants (tools/mutants/kernel_mutants.py) still apply to the kernels as they are.

A refactor of the kernels that changes a mutated line would silently retire its mutant;
here it fails instead, naming the mutant whose text must be updated. Running the mutants
themselves takes minutes (``make mutants``); one of them runs under ``make test-slow``.
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools" / "mutants"))

import kernel_mutants  # noqa: E402


@pytest.mark.parametrize("mutant", kernel_mutants.MUTANTS, ids=[m[0] for m in kernel_mutants.MUTANTS])
def test_each_kernel_mutant_changes_exactly_one_place(mutant):
    name, what, rel, old, new = mutant
    source = (ROOT / "src" / rel).read_text()
    assert source.count(old) == 1, f"mutant {name!r} ({what}) no longer applies: update its text"
    assert old != new


@pytest.mark.slow
def test_a_kernel_mutant_is_killed():
    assert kernel_mutants.main(["--only", "delay-ignored"]) == 0
