"""Fuzzing the command line: ``main(argv)`` on generated argument lists and generated files.

Each example starts from a valid command (design, also with ``--faults`` and ``--uncertainty``;
reproduce, simulate, run, also with ``--log-format mcap``; campaign, export-c, report, identify,
excite, validate, fault-study) with valid files (an experiment TOML, one with ``[robot.mechanics]``, one
with ``[sensors]``,
a design JSON, a trajectory CSV, a campaign spec, a log), then
damages it a little: an option's value replaced by an absurd number, a special path
(``/dev/full``, ``/dev/zero``, a FIFO, a directory, a file where a folder is expected, an
empty or over-long name), an option dropped, added or moved, a file truncated, a field
replaced by a value of the wrong type or magnitude, nesting too deep. So most examples
are near-valid and reach deep into the commands.

The property, for every example: exit 0, 1 or 2 with the reason as one last line on
stderr, or 130 (interrupted: nothing hangs past :data:`INTERRUPT_AFTER_S`); never a traceback
or an internal error; no special file replaced, no file changed but one the command line
names as an output (``--out``, ``--json``), no temporary file or lock left behind, and a
folder whose command succeeded has a complete manifest whose checksums are its files'.

Examples: 30 under the ``ci`` profile (the default; most examples stop at the boundary, and
the runs that go through are 0.2 s long), 20 times as many with ``HYPOTHESIS_PROFILE=long``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import signal
import stat
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_profiles import examples

from omnilpv.cli import main
from omnilpv.outputs import LOCK_NAME, MANIFEST_NAME

MAX_EXAMPLES = examples(30)
#: A run that outlives this is interrupted (SIGALRM -> KeyboardInterrupt): exit 130 is one of the outcomes.
INTERRUPT_AFTER_S = 15.0

# -- valid starting points -----------------------------------------------------------

CONFIGS = {
    "circle": '[trajectory]\nkind = "circle"\nradius = 1.0\nperiod = 20.0\n[simulation]\nduration = 0.2\nrate = 500.0\n',
    "waypoints": (
        '[design]\nsigma = 0.1\n[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 0], [1, 1]]\n'
        'closed = true\nspeed = 0.2\nheading = { kind = "tangent", offset = 0.1 }\n'
        "[simulation]\nduration = 0.2\nrate = 500.0\ninitial_state = [0, 0, 0, 0, 0, 0]\n"
        "[checks]\nallow_fast_rotation = true\n"
    ),
    "csv": '[trajectory]\nkind = "csv"\npath = "path.csv"\nheading = 0.0\n[simulation]\nduration = 0.2\nrate = 500.0\n',
    "mechanics": (
        "[robot]\nu_max = 12.0\n[robot.mechanics]\nwheel_mass = 0.05\nroller_count = 16\nroller_mass = 0.002\n"
        'roller_shape = "ellipsoid"\nground_friction = 1.0\ntimestep = 0.0005\nbearing_friction = true\n'
        "[simulation]\nduration = 0.2\nrate = 500.0\n"
    ),
    # this round's table: the controller reads the filter's estimate from encoders, gyro and a delayed pose
    "sensors": (
        '[simulation]\nduration = 0.2\nrate = 500.0\n[sensors]\npreset = "realistic"\n'
        "[sensors.encoders]\ncounts_per_rev = 1024\n[sensors.gyro]\nnoise_density = 1e-4\n"
        "[sensors.pose]\nrate = 50.0\nlatency = 0.02\n"
    ),
}
SPEC = (
    'seed = 1\nruns = 4\nchunk_size = 2\nduration = 0.2\n[trajectory]\nkind = "circle"\nradius = 1.0\n'
    "period = 20.0\n[uncertainty]\nlevels = [0.0, 0.05]\n[rates]\nvalues = [500.0]\n"
)
CSV = "t,x,y\n" + "".join(f"{k * 0.5},{0.05 * k},{0.01 * k * k}\n" for k in range(12))


def _log_text() -> str:
    """A short log of model (1)-(6) under the multisine (12 s at 200 Hz): what identify reads."""
    import omnilpv
    from omnilpv.plants.excite import excite_model
    from omnilpv.robot.identification import LOG_COLUMNS

    log = excite_model(omnilpv.RobotParams.paper().coefficients(), duration=12.0, rate=200.0, seed=3)
    rows = np.column_stack([log.t, log.q, log.u])
    return ",".join(LOG_COLUMNS) + "\n" + "".join(",".join(f"{v:.17g}" for v in row) + "\n" for row in rows)


LOG = _log_text()

COMMANDS = [
    ["design", "--objective", "feasibility", "--out", "{out}.json"],
    ["design", "--config", "{config}", "--out", "{out}.json"],
    ["reproduce", "--out", "{out}", "--duration", "0.2"],
    ["simulate", "--design", "{design}", "--out", "{out}", "--duration", "0.2"],
    ["simulate", "--design", "{design}", "--config", "{config}", "--out", "{out}"],
    ["run", "--config", "{config}", "--out", "{out}", "--no-animation"],
    ["campaign", "--spec", "{spec}", "--out", "{out}", "--in-process"],
    ["campaign", "rerun", "{out}", "--run", "0"],
    ["export-c", "--design", "{design}", "--out", "{out}"],
    ["report", "{dir}"],
    ["identify", "--log", "{csv}", "--out", "{out}.toml"],
    ["excite", "--plant", "model", "--duration", "1", "--rate", "200", "--out", "{out}"],
    # the commands and options of the second round
    ["design", "--objective", "feasibility", "--faults", "lost@0", "--out", "{out}.json"],
    ["design", "--objective", "feasibility", "--uncertainty", "M=0.1", "--out", "{out}.json"],
    ["simulate", "--design", "{design}", "--out", "{out}", "--duration", "0.2", "--log-format", "mcap"],
    ["run", "--config", "{config}", "--out", "{out}", "--no-animation", "--log-format", "csv,mcap"],
    ["export-c", "--design", "{design}", "--out", "{out}", "--precision", "float", "--rate", "500", "--force"],
    ["report", "{dir}", "--out", "{out}.html"],
    ["identify", "--log", "{log}", "--out", "{out}.toml", "--json", "{out}.json", "--u-max", "12"],
    ["excite", "--plant", "mujoco", "--duration", "1", "--rate", "200", "--config", "{config}", "--out", "{out}"],
    [
        "validate",
        "--config",
        "{config}",
        "--out",
        "{out}",
        "--identify-duration",
        "10",
        "--no-checks",
        "--no-animation",
    ],
    ["fault-study", "--out", "{out}", "--wheel", "1", "--time", "8"],
]

# -- what damages them ----------------------------------------------------------------

# absurd, invalid or small valid numbers (no valid *large* ones: a legitimately huge run is not a bug)
NUMBERS = [
    "0",
    "-1",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-308",
    "5e-324",
    "2.5",
    "abc",
    "",
    " 3",
    "1_0",
    "0x10",
    "1e400",
    "0.1",
    "0.3",
    "2",
    "3",
    "1000000",
    "99999999999999999999999",
]
PATHS = [
    "{dir}",
    "{file}",
    "{fifo}",
    "{device}",
    "/dev/zero",
    "/dev/null",
    "{missing}",
    "{file}/x",
    "{file}/x/y",
    "",
    "n" * 300,
    "{dir}/" + "n" * 300,
    "a\x00b",
    "{out}",
    "{config}",
    "{design}",
    "{csv}",
    "{spec}",
    "{log}",
    "{out}/report.html",
    "{out}/manifest.json",
    "-",
    "/proc/omnilpv-out",
]
OPTIONS = [
    "--sigma",
    "--partition",
    "--objective",
    "--saturation",
    "--params",
    "--radius",
    "--period",
    "--duration",
    "--rate",
    "--engine",
    "--config",
    "--design",
    "--out",
    "--spec",
    "--workers",
    "--run",
    "--no-animation",
    "--in-process",
    "--help",
    "--boundary-runs",
    "--version",
    "--log",
    "--json",
    "--u-max",
    "--window",
    "--force",
    "--precision",
    "--log-format",
    "--faults",
    "--uncertainty",
    "--lyapunov",
    "--report",
    "--plant",
    "--seed",
    "--identify-duration",
    "--wheel",
    "--time",
    "--no-checks",
    "--title",
]
WORDS = [
    "quadrants",
    "single",
    "5",
    "sectors6",
    "min_gain",
    "guaranteed_cost",
    "avoid",
    "allow",
    "numpy",
    "rerun",
    "mcap",
    "csv,mcap",
    "csv,csv",
    "float",
    "half",
    "model",
    "mujoco",
    "M=0.1,J=0.15",
    "M=2",
    "M=0.1,M=0.2",
    "lost@all",
    "reversed@1,3",
    "partial@9",
    "dilated",
    "switched",
]
tokens = st.sampled_from(NUMBERS + PATHS + OPTIONS + WORDS)

TOML_VALUES = [
    "1e308",
    "-1",
    "0",
    "nan",
    "inf",
    '"no"',
    '"x"',
    "true",
    "[]",
    "[1, 2]",
    "[[0, 0], [1]]",
    '[[0, 0], ["a", 1]]',
    '{ kind = "tangent", offset = "x" }',
    '{ kind = "rate", rate = 1e308 }',
    "5e-324",
    "1000000",
    "[" * 2000 + "]" * 2000,
    '"\\u0000"',
    '{ kind = "spin" }',
    '"/dev/zero"',
    '"path.csv"',
    "[0, 0, 0, 0, 0, 1e308]",
    "2.5",
    '"quadrants"',
    '"single"',
]
JSON_VALUES = [None, True, -1, 0, 1e308, 2.5, "x", [], {}, [[1, 2], [3]], {"n_regions": 10**9}, [[[]]], "<huge int>"]
DESIGN_FIELDS = [
    "format",
    "params",
    "sigma",
    "X",
    "theta_box",
    "regions",
    "partition",
    "objective",
    "sha256",
    "spec_sha256",
    "min_rate_hz",
    "certificate",
    "saturation",
    "synthesis_time_s",
]
PARAM_FIELDS = ["M", "J", "u_max", "Kt", "Cv", "mass"]


@st.composite
def damaged_text(draw, text: str, values: list[str]) -> str:
    """A TOML or CSV text with a value replaced, the text cut short, bytes inserted, or left intact."""
    how = draw(st.sampled_from(["intact", "value", "value", "truncate", "insert", "deep", "huge-field"]))
    if how == "value":
        lines = text.splitlines()
        candidates = [k for k, line in enumerate(lines) if "=" in line or "," in line]
        k = draw(st.sampled_from(candidates))
        key = lines[k].split("=")[0] if "=" in lines[k] else None
        lines[k] = f"{key}= {draw(st.sampled_from(values))}" if key else draw(st.sampled_from(values + ["a,b,c"]))
        return "\n".join(lines) + "\n"
    if how == "truncate":
        return text[: draw(st.integers(0, len(text)))]
    if how == "insert":
        at = draw(st.integers(0, len(text)))
        return text[:at] + draw(st.text(max_size=8)) + text[at:]
    if how == "deep":
        return "a = " + "[" * draw(st.integers(100, 5000)) + "\n"
    if how == "huge-field":
        return text.replace(",", "," + "9" * 140_000, 1) if "," in text else text + "x = " + '"' + "y" * 10 + '"\n'
    return text


@st.composite
def design_damage(draw) -> tuple:
    """How the valid design file is damaged (kept small, so that a failing example reads well)."""
    how = draw(st.sampled_from(["intact", "field", "field", "param", "truncate", "deep"]))
    if how in ("field", "param"):
        return (
            how,
            draw(st.sampled_from(DESIGN_FIELDS if how == "field" else PARAM_FIELDS)),
            draw(st.sampled_from(JSON_VALUES)),
        )
    if how == "truncate":
        return how, draw(st.floats(0.0, 1.0))
    if how == "deep":
        return how, draw(st.integers(1000, 100_000))
    return (how,)


def damaged_design(doc: dict, damage: tuple) -> str:
    how = damage[0]
    if how in ("field", "param"):
        doc = json.loads(json.dumps(doc))
        (doc if how == "field" else doc["params"])[damage[1]] = damage[2]
    text = json.dumps(doc).replace('"<huge int>"', "1" + "0" * 5000)  # over Python's 4300-digit limit
    if how == "truncate":
        return text[: int(damage[1] * len(text))]
    if how == "deep":
        return "[" * damage[1]
    return text


@st.composite
def damaged_argv(draw) -> list[str]:
    argv = list(draw(st.sampled_from(COMMANDS)))
    for _ in range(draw(st.integers(0, 3))):
        how = draw(st.sampled_from(["replace", "replace", "drop", "insert", "insert", "swap"]))
        if how == "replace" and len(argv) > 1:
            argv[draw(st.integers(1, len(argv) - 1))] = draw(tokens)
        elif how == "drop" and len(argv) > 1:
            del argv[draw(st.integers(1, len(argv) - 1))]
        elif how == "insert":
            at = draw(st.integers(1, len(argv)))
            argv[at:at] = [draw(st.sampled_from(OPTIONS)), draw(tokens)]
        elif how == "swap" and len(argv) > 2:
            i, j = draw(st.integers(1, len(argv) - 1)), draw(st.integers(1, len(argv) - 1))
            argv[i], argv[j] = argv[j], argv[i]
    if draw(st.integers(0, 9)) == 0:  # progress bars (tqdm) written into a captured stderr
        argv.insert(0, "--progress")
    return argv


@st.composite
def cases(draw):
    return {
        "argv": draw(damaged_argv()),
        "config": draw(damaged_text(CONFIGS[draw(st.sampled_from(sorted(CONFIGS)))], TOML_VALUES)),
        "spec": draw(damaged_text(SPEC, TOML_VALUES)),
        "csv": draw(damaged_text(CSV, ["a", "nan", "1e308", "", "1,2,3,4"])),
        "design": draw(design_damage()),
        "log": draw(damaged_text(LOG, ["1e200", "-1e12", "nan", "a", "", "1,2"])),
    }


# -- the property ---------------------------------------------------------------------


def _world(root: Path, case: dict, design_doc: dict) -> dict[str, str]:
    """The files and special paths of one example; returns the placeholders' values."""
    (root / "file").write_text("a plain file\n")
    (root / "dir").mkdir()
    os.mkfifo(root / "fifo")
    if os.geteuid() == 0:  # a private copy of /dev/full: if it were replaced, only the copy would be lost
        os.mknod(root / "device", stat.S_IFCHR | 0o666, os.makedev(1, 7))
    device = root / "device" if (root / "device").exists() else Path("/dev/full")
    (root / "config.toml").write_text(case["config"])
    (root / "spec.toml").write_text(case["spec"])
    (root / "path.csv").write_text(case["csv"])
    (root / "design.json").write_text(damaged_design(design_doc, case["design"]))
    (root / "log.csv").write_text(case.get("log", LOG))
    return {
        "{out}": str(root / "out"),
        "{dir}": str(root / "dir"),
        "{file}": str(root / "file"),
        "{fifo}": str(root / "fifo"),
        "{device}": str(device),
        "{missing}": str(root / "missing" / "x"),
        "{config}": str(root / "config.toml"),
        "{design}": str(root / "design.json"),
        "{csv}": str(root / "path.csv"),
        "{spec}": str(root / "spec.toml"),
        "{log}": str(root / "log.csv"),
    }


def _fill(token: str, places: dict[str, str]) -> str:
    for key, value in places.items():
        token = token.replace(key, value)
    return token


def _interrupt(signum, frame):  # noqa: ANN001
    raise KeyboardInterrupt


def check_case(case: dict, design_doc: dict) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        places = _world(root, case, design_doc)
        argv = [_fill(t, places) for t in case["argv"]]
        special = {p: os.stat(p) for p in (places["{fifo}"], places["{device}"], places["{dir}"])}
        inputs = {p: p.read_bytes() for p in root.iterdir() if p.is_file() and not p.is_symlink()}
        err, out = io.StringIO(), io.StringIO()
        previous = signal.signal(signal.SIGALRM, _interrupt)
        signal.setitimer(signal.ITIMER_REAL, INTERRUPT_AFTER_S)
        cwd = os.getcwd()
        os.chdir(root)  # a damaged argument may name a relative output path: it lands in the example's folder
        try:
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                rc = main(argv)
        finally:
            os.chdir(cwd)
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        lines = [line for line in err.getvalue().replace("\r", "\n").splitlines() if line.strip()]
        context = f"argv={argv!r} rc={rc} stderr={lines[-6:]!r}"
        text = err.getvalue() + out.getvalue()
        assert rc in (0, 1, 2, 130), context
        assert "Traceback" not in text and "internal error" not in text, context
        status = [line for line in lines if line.startswith(("omnilpv: error:", "omnilpv: failed:"))]
        if rc == 0:
            assert not status, context
        elif rc == 130:
            assert lines[-1] == "omnilpv: interrupted", context
        else:
            assert len(status) == 1 and lines[-1] == status[0], context
            assert status[0].startswith("omnilpv: error:" if rc == 2 else "omnilpv: failed:"), context
        warned = [line for line in lines if line.startswith("omnilpv: warning:")]
        assert len(warned) == len(set(warned)), context
        # nothing replaced, nothing left behind
        for path, before in special.items():
            after = os.stat(path)
            assert (after.st_ino, after.st_mode, after.st_rdev) == (before.st_ino, before.st_mode, before.st_rdev), (
                context
            )
        assert (root / "file").read_text() == "a plain file\n", context
        # a file changed only where the command line names it as an output
        named = {os.path.realpath(b) for a, b in zip(argv, argv[1:], strict=False) if a in ("--out", "--json") and b}
        for path, before in inputs.items():
            if not path.is_file() or path.read_bytes() != before:
                assert os.path.realpath(path) in named, (context, path)
        leftovers = [p for p in root.rglob("*") if "omnilpv-tmp" in p.name or p.name == LOCK_NAME]
        assert not leftovers, (context, leftovers)
        manifest = root / "out" / MANIFEST_NAME
        if rc == 0 and manifest.is_file() and argv[:2] != ["campaign", "rerun"]:
            doc = json.loads(manifest.read_text())
            if not (isinstance(doc, dict) and str(doc.get("format", "")).startswith("omnilpv.manifest/")):
                return  # a file the command line named manifest.json (a design file, a log): not a folder's
            assert doc["complete"] is True, context
            for entry in doc["files"]:  # every file it lists is what it wrote
                digest = hashlib.sha256((root / "out" / entry["path"]).read_bytes()).hexdigest()
                assert entry["sha256"] == digest, (context, entry)


@pytest.fixture(scope="module")
def design_doc(paper_design):
    return paper_design.to_dict()


@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example],
)
@given(data=st.data())
def test_main_never_escapes_with_a_traceback(design_doc, data):
    check_case(data.draw(cases()), design_doc)


@pytest.mark.parametrize(
    "argv",
    [
        ["design", "--out", "{device}"],
        ["design", "--config", "/dev/zero", "--out", "{out}.json"],
        ["design", "--config", "{fifo}", "--out", "{out}.json"],  # a FIFO nobody writes: read as empty, no hang
        ["run", "--config", "{dir}", "--out", "{out}"],
        ["reproduce", "--out", "{file}/x", "--duration", "0.2"],
        ["simulate", "--design", "{dir}", "--out", "{out}"],
        ["campaign", "--spec", "{spec}", "--out", "{fifo}", "--in-process"],
        ["design", "--partition", "1000000", "--out", "{out}.json"],
        ["reproduce", "--out", "{out}", "--duration", "nan"],
        ["reproduce", "--out", "{out}", "--rate", "1e308"],
        # outputs that are inputs, absurd ranges, the second round's options
        ["identify", "--log", "{log}", "--out", "{log}"],
        ["identify", "--log", "{log}", "--out", "{out}.toml", "--json", "{out}.toml"],
        ["identify", "--log", "{log}", "--out", "{out}.toml", "--u-max", "1e308"],
        ["export-c", "--design", "{design}", "--out", "{out}", "--rate", "1e308"],
        ["export-c", "--design", "{design}", "--out", "{dir}/..", "--force"],
        ["design", "--config", "{config}", "--out", "{config}"],
        ["report", "{dir}", "--out", "{dir}"],
        ["run", "--config", "{config}", "--out", "{out}", "--log-format", "mcap,pdf"],
        ["design", "--uncertainty", "M=1e308", "--out", "{out}.json"],
        ["design", "--faults", "lost@7", "--out", "{out}.json"],
    ],
)
def test_pinned_examples(design_doc, argv):
    """Cases the issue names, kept whatever the generator draws."""
    check_case(
        {"argv": argv, "config": CONFIGS["circle"], "spec": SPEC, "csv": CSV, "design": ("intact",), "log": LOG},
        design_doc,
    )
