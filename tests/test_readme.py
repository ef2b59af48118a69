"""The README and the docs hold what they promise: runnable examples, working links, a generated CLI reference.

The README is where users start and ``docs/`` is where they go next, so a renamed function, a changed
signature, a moved page or a new command-line option must fail a test, not a reader. The fast tests check
every import of every Python block (README and docs), the README's shape and links, the CLI reference
against the parser, and that the code cites only what the repository holds; the slow ones run every block
in a fresh interpreter inside a temporary folder and build the site with ``mkdocs build --strict``.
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

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"


def python_blocks(path: Path) -> list[tuple[str, str]]:
    """``(where, source)`` of every fenced ```` ```python ```` block of a Markdown file."""
    text = path.read_text(encoding="utf-8")
    name = path.relative_to(ROOT).as_posix()
    blocks = []
    for match in re.finditer(r"^```python\n(.*?)^```", text, flags=re.S | re.M):
        blocks.append((f"{name}:{text.count(chr(10), 0, match.start()) + 1}", match.group(1)))
    return blocks


BLOCKS = python_blocks(README) + [b for page in sorted(DOCS.rglob("*.md")) for b in python_blocks(page)]
IDS = [where for where, _ in BLOCKS]


def test_the_readme_and_the_docs_have_python_examples():
    assert len(python_blocks(README)) >= 3, "the README lost its runnable examples"
    assert len(BLOCKS) >= 12, "the docs lost their runnable examples"


def test_the_readme_is_short_and_its_quick_start_is_the_two_make_commands():
    text = README.read_text(encoding="utf-8")
    assert text.count("\n") <= 250, "the README is the front door: at most 250 lines, the rest goes to docs/"
    quick = re.search(r"^## Quick start\n(.*?)^## ", text, flags=re.S | re.M)
    assert quick, "the README has no Quick start section"
    block = re.search(r"```sh\n(.*?)```", quick.group(1), flags=re.S)
    assert block, "the Quick start has no shell block"
    commands = [line.split("#")[0].strip() for line in block.group(1).splitlines() if line.split("#")[0].strip()]
    assert commands == ["make run", "make test"]


def _relative_links(path: Path) -> list[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(encoding="utf-8"), flags=re.S | re.M)
    return [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


def test_every_relative_link_of_the_readme_leads_to_a_file():
    links = _relative_links(README)
    assert any(link.startswith("docs/") for link in links), "the README does not link into docs/"
    for link in links:
        assert (ROOT / link.split("#")[0]).is_file(), f"README.md links to {link}, which does not exist"


@pytest.mark.parametrize("where,source", BLOCKS, ids=IDS)
def test_every_name_an_example_imports_exists(where, source):
    tree = ast.parse(source, filename=where)  # also: the block is valid Python
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "omnilpv":
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), f"{where}: {node.module} has no {alias.name}"
        elif isinstance(node, ast.Import):
            for alias in node.names:
                importlib.import_module(alias.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "omnilpv":
            import omnilpv

            assert hasattr(omnilpv, node.attr), f"{where}: omnilpv has no {node.attr}"


def _run(source: str, folder: Path, timeout: float) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-c", source], cwd=folder, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_the_lpv_toolbox_example_runs_and_prints_what_it_says(tmp_path):
    where, source = next((w, s) for w, s in BLOCKS if "from omnilpv.lpv import" in s)
    done = _run(source, tmp_path, 120)
    assert done.returncode == 0, f"{where}:\n{done.stderr}"
    printed = done.stdout.splitlines()
    assert printed[0] == "True"  # the certificate, as the comment says
    poles = [complex(z) for z in printed[1].strip("[]").replace("j ", "j,").split(",")]
    # the comment's promise, from the eigenvalues: Re z < -1 and within the 45-degree sector
    assert all(z.real < -1 and abs(z.imag) <= -z.real for z in poles)


def _load_gen_cli():
    import importlib.util

    spec = importlib.util.spec_from_file_location("gen_cli", DOCS / "gen_cli.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_cli_reference_lists_every_command_and_option_of_the_parser():
    import argparse

    from omnilpv.cli import build_parser

    page = (DOCS / "cli.md").read_text(encoding="utf-8")
    assert _load_gen_cli().MARKER in page, "docs/cli.md lost the marker where the generated reference goes"
    reference = _load_gen_cli().cli_reference()

    def walk(parser: argparse.ArgumentParser, name: str) -> None:
        assert f"`{name}`" in reference, f"the CLI reference has no section for {name}"
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    walk(sub, f"{name} {sub_name}")
            elif action.help != argparse.SUPPRESS and not isinstance(action, argparse._HelpAction):
                for flag in action.option_strings or [action.metavar or action.dest]:
                    assert f"`{flag}" in reference, f"the CLI reference of {name} lacks {flag}"

    walk(build_parser(), "omnilpv")


#: Dotted names in the docs that are not Python: the JSON schemas of the MCAP channels.
_MCAP_SCHEMAS = {"omnilpv.State", "omnilpv.TrackingErrors", "omnilpv.Voltages"}


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attribute in parts[i:]:
            if not hasattr(obj, attribute):
                return False
            obj = getattr(obj, attribute)
        return True
    return False


def test_every_dotted_name_the_docs_mention_exists():
    """A module, class or function named in the prose (`omnilpv.x.y`) that was renamed or removed fails here."""
    missing = []
    for page in [README, *sorted(DOCS.rglob("*.md"))]:
        for name in sorted(set(re.findall(r"`(omnilpv(?:\.[A-Za-z_]\w*)+)", page.read_text(encoding="utf-8")))):
            if name not in _MCAP_SCHEMAS and not _resolves(name):
                missing.append(f"{page.relative_to(ROOT)}: {name}")
    assert not missing, "the docs name what the package does not have:\n" + "\n".join(missing)


# What the repository does not hold must not be cited: the project's private notes by section, or tracker issues.
_NOT_HELD = re.compile(r"PAPER-NOTES|[Ii]ssues? \d+|(?<![&\w])#\d{1,2}\b")


def test_the_code_and_docs_cite_only_what_the_repository_holds():
    files = [README, ROOT / "BENCHMARKS.md", *DOCS.rglob("*.md")]
    files += [
        p for folder in ("src", "tests", "examples", "benchmarks", "tools") for p in (ROOT / folder).rglob("*.py")
    ]
    files += [*(ROOT / "benchmarks").rglob("*.md"), *(ROOT / "examples").rglob("*.toml"), *(ROOT / "src").rglob("*.in")]
    found = []
    for path in files:
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if _NOT_HELD.search(line) and path != Path(__file__).resolve():
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:100]}")
    assert not found, "cites what the repository does not hold:\n" + "\n".join(found)


@pytest.mark.slow
@pytest.mark.parametrize("where,source", BLOCKS, ids=IDS)
def test_every_example_runs(where, source, tmp_path):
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
    assert done.returncode == 0, f"{where}:\n{done.stderr[-3000:]}"


@pytest.mark.slow
def test_the_docs_build_in_strict_mode(tmp_path):
    """``mkdocs build --strict``: a broken link, a missing page or a docstring mkdocstrings cannot read fails."""
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install -e '.[docs]')")
    pytest.importorskip("mkdocstrings", reason="the docs extra is not installed (pip install -e '.[docs]')")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    assert (tmp_path / "site" / "cli" / "index.html").is_file()
