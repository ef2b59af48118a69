"""The benchmark scripts call the public front doors with keywords those still take.

``make bench`` is not part of the suite (it takes minutes and asserts nothing), so a keyword renamed or
retired in :func:`omnilpv.simulate` or :func:`omnilpv.simulate_batch` would break it unseen. Here every
direct call of either in the Python source of ``benchmarks/`` (``omnilpv.simulate(...)`` or a bare
``simulate(...)``) is read (not run) and its named keywords checked against the signature. Not read: scripts held
as strings for a subprocess, aliases of the module, ``**kwargs``.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

import omnilpv

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
FRONT_DOORS = {"simulate": omnilpv.simulate, "simulate_batch": omnilpv.simulate_batch}


def _calls(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
            direct = isinstance(f, ast.Name) or (
                isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "omnilpv"
            )
            if name in FRONT_DOORS and direct:
                yield name, node


@pytest.mark.parametrize("path", sorted(BENCHMARKS.glob("*.py")), ids=lambda p: p.name)
def test_every_front_door_call_of_a_benchmark_uses_keywords_it_takes(path):
    for name, call in _calls(path):
        allowed = set(inspect.signature(FRONT_DOORS[name]).parameters)
        for kw in call.keywords:
            if kw.arg is not None:  # **kwargs: not checked here
                assert kw.arg in allowed, f"{path.name}:{call.lineno}: {name}() takes no keyword {kw.arg!r}"


def test_the_check_sees_the_calls_and_catches_a_retired_keyword(tmp_path):
    script = tmp_path / "old.py"
    script.write_text(
        "import omnilpv\nomnilpv.simulate_batch(d, None, fault_wheel=[0], duration=1.0)\n"
        "plant.simulate(x=1)\nomnilpv.sim.simulate(y=2)\n"  # not the front doors: not read
    )
    found = list(_calls(script))
    assert [n for n, _ in found] == ["simulate_batch"]
    with pytest.raises(AssertionError, match="takes no keyword 'fault_wheel'"):
        test_every_front_door_call_of_a_benchmark_uses_keywords_it_takes(script)
    assert sum(1 for p in BENCHMARKS.glob("*.py") for _ in _calls(p)) >= 5  # the benchmarks do call them
