"""The README's Python examples are runnable: every name they import exists, and each block runs.

The README is where users start (the brief: "a small public API ... documented in the README with
runnable examples"), so a renamed function or a changed signature must fail a test, not a reader.
The fast test checks every import of every block and runs the toolbox example; the slow one runs
every block in a fresh interpreter inside a temporary folder.
"""

from __future__ import annotations

import ast
import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[tuple[int, str]]:
    """``(line, source)`` of every fenced ```` ```python ```` block of the README."""
    text = README.read_text(encoding="utf-8")
    blocks = []
    for match in re.finditer(r"^```python\n(.*?)^```", text, flags=re.S | re.M):
        blocks.append((text.count("\n", 0, match.start()) + 1, match.group(1)))
    return blocks


BLOCKS = python_blocks()


def test_the_readme_has_python_examples():
    assert len(BLOCKS) >= 5, "the README lost its runnable examples"


@pytest.mark.parametrize("line,source", BLOCKS, ids=[f"line{line}" for line, _ in BLOCKS])
def test_every_name_a_readme_example_imports_exists(line, source):
    tree = ast.parse(source, filename=f"README.md:{line}")  # also: the block is valid Python
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "omnilpv":
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), f"README.md:{line}: {node.module} has no {alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                importlib.import_module(alias.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "omnilpv":
            import omnilpv

            assert hasattr(omnilpv, node.attr), f"README.md:{line}: omnilpv has no {node.attr}"


def _run(source: str, folder: Path, timeout: float) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-c", source], cwd=folder, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_the_lpv_toolbox_example_runs_and_prints_what_it_says(tmp_path):
    line, source = next((line, s) for line, s in BLOCKS if "from omnilpv.lpv import" in s)
    done = _run(source, tmp_path, 120)
    assert done.returncode == 0, f"README.md:{line}:\n{done.stderr}"
    printed = done.stdout.splitlines()
    assert printed[0] == "True"  # the certificate, as the comment says
    poles = [complex(z) for z in printed[1].strip("[]").replace("j ", "j,").split(",")]
    # the comment's promise, from the eigenvalues: Re z < -1 and within the 45-degree sector
    assert all(z.real < -1 and abs(z.imag) <= -z.real for z in poles)


@pytest.mark.slow
@pytest.mark.parametrize("line,source", BLOCKS, ids=[f"line{line}" for line, _ in BLOCKS])
def test_every_readme_example_runs(line, source, tmp_path):
    if 'write_report("results/")' in source:  # the report example reads a results folder: make one first
        from omnilpv.cli import main

        cwd = os.getcwd()
        os.chdir(tmp_path)
        try:
            (tmp_path / "short.toml").write_text("[simulation]\nduration = 2.0\n")
            assert main(["run", "--config", "short.toml", "--no-animation", "--out", "results"]) == 0
        finally:
            os.chdir(cwd)
    done = _run(source, tmp_path, 1200)
    assert done.returncode == 0, f"README.md:{line}:\n{done.stderr[-3000:]}"
