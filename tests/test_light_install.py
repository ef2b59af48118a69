"""The core install is light: omnilpv designs and simulates without any extra, and a feature whose extra is missing
says so in one line naming the ``pip install "omnilpv[...]"`` that brings it.

The fast tests hide the optional modules from a fresh interpreter (an import hook that refuses them, as a
core-only install would); the slow test builds a real virtual environment with the core dependencies alone.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import venv
from pathlib import Path

import pytest

from omnilpv.extras import EXTRAS

ROOT = Path(__file__).resolve().parents[1]
OPTIONAL = sorted({m for modules in EXTRAS.values() for m in modules})

#: Run first in the child: every optional module (and its submodules) fails to import, as when not installed.
HIDE = textwrap.dedent(
    f"""
    import sys
    from importlib.abc import MetaPathFinder

    HIDDEN = {OPTIONAL!r}

    class Hide(MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in HIDDEN:
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
            return None

    sys.meta_path.insert(0, Hide())
    """
)


def run_hidden(code: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run(
        [sys.executable, "-c", HIDE + textwrap.dedent(code)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_the_extras_name_what_pyproject_installs():
    import tomllib

    optional = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra, modules in EXTRAS.items():
        assert extra in optional, extra
        names = " ".join(optional[extra])
        for m in modules:
            assert m in names, (extra, m)
    assert set(EXTRAS) <= {e for spec in optional["all"] for e in spec.split("[")[1].rstrip("]").split(",")}


def test_core_alone_imports_designs_and_simulates(tmp_path):
    out = run_hidden(
        """
        import sys
        import omnilpv
        d = omnilpv.design(omnilpv.RobotParams.paper(), sigma=0.1)
        r = omnilpv.simulate(d, omnilpv.Circle(radius=2.0, period=20.0))
        loaded = [m for m in ("mujoco", "dask", "distributed", "pyarrow", "plotly", "mcap") if m in sys.modules]
        print("loaded", loaded, r.metrics["final_position_error_m"])
        """,
        tmp_path,
    )
    assert out.returncode == 0, out.stderr
    assert "loaded []" in out.stdout
    # Section 5: the paper reports millimetres at the end of the circle (1.696 mm here)
    assert float(out.stdout.split()[-1]) < 5e-3


@pytest.mark.parametrize(
    ("code", "extra"),
    [
        ("from omnilpv.plants import MujocoPlant", "mujoco"),
        ("import omnilpv; omnilpv.MujocoPlant", "mujoco"),
        ("from omnilpv.export import write_mcap", "mcap"),
    ],
)
def test_a_missing_extra_is_one_clear_error(tmp_path, code, extra):
    out = run_hidden(
        f"""
        from omnilpv.errors import MissingExtraError
        try:
            {code}
        except MissingExtraError as exc:
            print("MISSING:", exc)
        """,
        tmp_path,
    )
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    assert line.startswith("MISSING:") and f'pip install "omnilpv[{extra}]"' in line, line
    assert "\n" not in line


def test_the_cli_says_which_extra_in_one_line(tmp_path):
    out = run_hidden(
        f"""
        import sys
        from omnilpv.cli import main
        sys.exit(main(["validate", "--config", {str(ROOT / "examples" / "mujoco.toml")!r}, "--out", "v"]))
        """,
        tmp_path,
    )
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "omnilpv[mujoco]"' in lines[0], out.stderr
    assert not (tmp_path / "v").exists() or not any((tmp_path / "v").iterdir())


@pytest.mark.slow
def test_a_real_core_only_venv_designs_and_simulates(tmp_path):
    """``pip install .`` into a new environment: only the core dependencies arrive, and the core works."""
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    subprocess.run([py, "-m", "pip", "install", "--quiet", str(ROOT)], check=True, timeout=1200)
    out = subprocess.run(
        [
            py,
            "-c",
            "import importlib.util, omnilpv;"
            "d = omnilpv.design(omnilpv.RobotParams.paper(), sigma=0.1);"
            "r = omnilpv.simulate(d, omnilpv.Circle(radius=2.0, period=20.0));"
            f"print([m for m in {OPTIONAL!r} if importlib.util.find_spec(m)], r.metrics['final_position_error_m'])",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("[]"), out.stdout
    assert float(out.stdout.split()[-1]) < 5e-3
