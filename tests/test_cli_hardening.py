"""The command line under bad input, bad paths, concurrent writers and signals.

Every case ends with an exit status and one line on stderr naming the field or the path;
output paths and magnitudes are refused before any long work (no stage line precedes
the error); an interrupted command leaves no partial file under a final name.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from omnilpv.cli import main
from omnilpv.io import interrupts_not_lost, sigterm_unwinds
from omnilpv.outputs import LOCK_NAME, MANIFEST_NAME, output_folder

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def cli(capsys, argv):
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.err.splitlines(), captured.out


def refused_at_once(capsys, argv, *needles):
    """Exit 2 with exactly one line on stderr (so no stage began) that names every needle."""
    rc, err, _ = cli(capsys, argv)
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("omnilpv: error: "), err
    for needle in needles:
        assert needle in err[0], err[0]
    return err[0]


# -- output paths: checked before the design --------------------------------------------


@pytest.fixture
def places(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    (tmp_path / "dir").mkdir()
    os.mkfifo(tmp_path / "fifo")
    return tmp_path


@pytest.mark.parametrize(
    "out,reason",
    [
        ("dir", "is a directory"),
        ("/dev/full", "character device"),
        ("fifo", "is a FIFO"),
        ("file/gains.json", "which is a file, not a folder"),
        ("", "is empty"),
        ("n" * 300 + ".json", "too long"),
        ("/proc/gains.json", "cannot be written"),
    ],
)
def test_design_out_is_checked_before_designing(places, capsys, monkeypatch, out, reason):
    monkeypatch.chdir(places)
    refused_at_once(capsys, ["design", "--out", out], "--out", reason)
    assert Path("/dev/full").is_char_device()


@pytest.mark.parametrize(
    "command",
    [
        ["reproduce"],
        ["run", "--config", EXAMPLES / "paper.toml"],
        ["saturation-study"],
        ["campaign", "--spec", EXAMPLES / "campaign_paper.toml", "--in-process"],
    ],
)
@pytest.mark.parametrize(
    "out,reason",
    [
        ("file", "is a file, not a folder"),
        ("fifo", "not a folder"),
        ("file/sub", "which is a file"),
        ("", "is empty"),
        ("n" * 300, "too long"),
    ],
)
def test_folder_outputs_are_checked_before_any_work(places, capsys, monkeypatch, command, out, reason):
    monkeypatch.chdir(places)
    refused_at_once(capsys, [*command, "--out", out], reason)
    assert sorted(p.name for p in places.iterdir()) == ["dir", "fifo", "file"]


def test_an_os_error_is_one_line_naming_the_path(tmp_path, capsys, monkeypatch):
    # an OSError that no check foresaw (here: the folder vanishes into a file under the command)
    import omnilpv.cli.commands.design as design_command

    def disappearing(d, path):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(design_command, "save_design", disappearing)
    rc, err, _ = cli(capsys, ["design", "--objective", "feasibility", "--out", tmp_path / "g.json"])
    assert rc == 2 and err[-1] == f"omnilpv: error: cannot use '{tmp_path / 'g.json'}': Permission denied"


# -- magnitudes and counts: refused at the boundary, by name ----------------------------


@pytest.mark.parametrize(
    "argv,needles",
    [
        (["reproduce", "--duration", "nan"], ["--duration", "nan"]),
        (["reproduce", "--rate", "1e308"], ["--rate", "1e+06"]),
        (["reproduce", "--duration", "1e5", "--rate", "1e6"], ["--duration * --rate", "50000000"]),
        (["reproduce", "--duration", "1e-9"], ["--duration * --rate", "between 1 and"]),
        (["reproduce", "--radius", "1e308"], ["--radius"]),
        (["reproduce", "--period", "5e-324"], ["--period", "0.001"]),
        (["design", "--sigma", "1e308"], ["--sigma", "1000"]),
        (["design", "--sigma", "inf"], ["--sigma"]),
        (["design", "--partition", "1000000"], ["--partition", "[3, 64]"]),
        (["design", "--partition", "2"], ["--partition"]),
        (["design", "--partition", "99999999999999999999999"], ["--partition"]),
        (["saturation-study", "--boundary-runs", "100000000"], ["--boundary-runs", "10000"]),
        (["saturation-study", "--boundary-runs", "0"], ["--boundary-runs"]),
        (["campaign", "--spec", EXAMPLES / "campaign_paper.toml", "--workers", "100000"], ["--workers", "256"]),
        (["campaign", "--spec", EXAMPLES / "campaign_paper.toml", "--workers", "0"], ["--workers"]),
        (["campaign", "rerun", ".", "--run", "-1"], ["spec.json"]),
        (["design", "--sigma", "abc"], ["--sigma", "invalid float value"]),
        (["no-such-command"], ["invalid choice"]),
    ],
)
def test_absurd_magnitudes_and_counts_name_the_option(tmp_path, capsys, monkeypatch, argv, needles):
    monkeypatch.chdir(tmp_path)
    out = [] if argv[0] in ("no-such-command",) or "rerun" in argv else ["--out", tmp_path / "o"]
    if argv[0] == "design":
        out = ["--out", tmp_path / "g.json"]
    refused_at_once(capsys, [*argv, *out], *needles)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "robot,field",
    [
        ("M = 1e-308", "'M'"),
        ("u_max = 1e308", "'u_max'"),
        ("J = 0.0", "'J'"),
        ("Kt = nan", "'Kt'"),
        ("r = 1e3", "'r'"),
        ("Bv = -1", "'Bv'"),
    ],
)
def test_robot_magnitudes_are_refused_by_name(tmp_path, capsys, robot, field):
    params = tmp_path / "robot.toml"
    params.write_text(robot + "\n")
    refused_at_once(capsys, ["design", "--params", params, "--out", tmp_path / "g.json"], field)


@pytest.mark.parametrize(
    "table,needles",
    [
        ("[design]\nomega_max = 1e308\n", ["[design] omega_max", "1000"]),
        ("[design]\nsigma = 1e308\n", ["[design] sigma"]),
        ("[design]\npartition = 1000000\n", ["[design] partition", "64"]),
        ("[design]\nheading_spread = 10.0\n", ["[design] heading_spread"]),
        ("[simulation]\nrate = 1e308\n", ["[simulation] rate"]),
        ("[simulation]\nduration = 1e5\nrate = 1e6\n", ["[simulation] duration * ", "[simulation] rate"]),
        (
            '[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 0], [1, 1]]\nclosed = "no"\n',
            ["trajectory 'waypoints': closed must be true or false", "'no'"],
        ),
        ('[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 0, 3], [1, 1]]\n', ["waypoints[1]"]),
        ('[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], ["a", 0]]\n', ["waypoints[1]"]),
        ('[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 1e308]]\n', ["waypoints[1]", "1e+06"]),
        ('[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 1]]\ntimes = [0, "x"]\n', ["times"]),
        ('[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 1]]\ntimes = [0, 1, 2]\n', ["times must be 2"]),
        ('[trajectory]\nkind = "waypoints"\nwaypoints = [[0, 0], [1, 1]]\nboundary = 3\n', ["boundary"]),
        (
            '[trajectory]\nkind = "circle"\nheading = { kind = "tangent", offset = "x" }\n',
            ["heading 'tangent': offset"],
        ),
        ('[trajectory]\nkind = "circle"\nheading = { kind = "tangent", min_speed = -1 }\n', ["min_speed"]),
        ('[trajectory]\nkind = "circle"\nheading = { kind = "rate", rate = 1e308 }\n', ["heading 'rate': rate"]),
        ('[trajectory]\nkind = "circle"\nperiod = 5e-324\n', ["trajectory 'circle': period"]),
        ('[trajectory]\nkind = "circle"\nclockwise = "no"\n', ["clockwise must be true or false"]),
        ('[trajectory]\nkind = "lemniscate"\na = 1e308\n', ["trajectory 'lemniscate': a"]),
        ("a = " + "[" * 3000 + "\n", ["nested too deeply"]),
        ("[simulation]\ninitial_state = [1e308, 0, 0, 0, 0, 0]\n", ["[simulation] initial_state", "1e+06"]),
        ('[design]\nsaturation = "avoid"\nerror_box = [1e308, 0, 1, 0, 0.5, 0]\n', ["[design] error_box"]),
    ],
)
def test_config_fields_are_refused_by_their_names(tmp_path, capsys, table, needles):
    config = tmp_path / "c.toml"
    config.write_text(table)
    line = refused_at_once(capsys, ["run", "--config", config, "--out", tmp_path / "o"], *needles)
    for internal in ("Box:", "RateHeading", "WaypointSpline", "Circle:", "TangentHeading", "Traceback"):
        assert internal not in line
    assert not (tmp_path / "o").exists()


def test_inputs_that_are_devices_or_huge_are_refused(tmp_path, capsys):
    refused_at_once(capsys, ["run", "--config", "/dev/zero", "--out", tmp_path / "o"], "/dev/zero", "character device")
    refused_at_once(capsys, ["design", "--params", tmp_path, "--out", tmp_path / "g.json"], "is a directory")
    csv = tmp_path / "path.csv"
    csv.write_text("t,x,y\n0," + "1" * 200_000 + ",0\n")
    config = tmp_path / "c.toml"
    config.write_text(f'[trajectory]\nkind = "csv"\npath = "{csv}"\n')
    refused_at_once(capsys, ["run", "--config", config, "--out", tmp_path / "o"], "field larger than field limit")


def test_a_design_file_error_names_the_file_once(tmp_path, capsys, paper_design):
    doc = paper_design.to_dict()
    doc["params"]["M"] = 1e-308
    bad = tmp_path / "d.json"
    bad.write_text(json.dumps(doc))
    rc, err, _ = cli(capsys, ["simulate", "--design", bad, "--out", tmp_path / "o"])
    assert rc == 2 and err[-1].count(str(bad)) == 1 and "'M'" in err[-1]


# -- output folders: locks and manifests through the commands ---------------------------


def test_a_second_writer_gets_exit_2_naming_the_holder(tmp_path, capsys):
    out = tmp_path / "o"
    with output_folder(out, command="reproduce"):
        line = refused_at_once(capsys, ["reproduce", "--out", out], "being written by", f"PID {os.getpid()}")
    assert "reproduce" in line


def test_campaign_and_other_commands_do_not_share_folders(tmp_path, capsys):
    run_folder, campaign_folder = tmp_path / "run", tmp_path / "campaign"
    with output_folder(run_folder, command="reproduce"):
        (run_folder / "gains.json").write_text("{}")
    with output_folder(campaign_folder, command="campaign", resume=True):
        pass
    refused_at_once(
        capsys,
        ["campaign", "--spec", EXAMPLES / "campaign_paper.toml", "--in-process", "--out", run_folder],
        "results of `omnilpv reproduce`",
    )
    assert (run_folder / "gains.json").read_text() == "{}"
    refused_at_once(capsys, ["reproduce", "--out", campaign_folder], "results of `omnilpv campaign`")
    (run_folder / "spec.json").write_text("{}")
    refused_at_once(capsys, ["campaign", "rerun", run_folder, "--run", "0"], "not of a campaign")


def test_simulate_writes_a_complete_manifest(tmp_path, capsys, paper_design):
    design_file = paper_design.save(tmp_path / "d.json")
    out = tmp_path / "sim"
    rc, err, _ = cli(capsys, ["simulate", "--design", design_file, "--out", out, "--duration", "0.5"])
    assert rc == 0, err
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["complete"] is True and manifest["command"] == "simulate"
    assert manifest["inputs"]["design"]["path"] == str(design_file)
    listed = {f["path"] for f in manifest["files"]}
    assert {"trajectory.csv", "metrics.json", "fig3_paths.png", "fig5_inputs.svg"} <= listed
    assert listed == {p.name for p in out.iterdir()} - {MANIFEST_NAME}
    assert not (out / LOCK_NAME).exists()
    # stage lines in a log: one per stage, no carriage returns of a progress bar
    assert all(line.startswith("omnilpv: ") or line.startswith("final position") for line in err)
    assert not any("\r" in line for line in err)


def test_stage_log_counts_runs_in_tenths(capsys):
    from omnilpv.cli.main import UI

    with UI(bars=False).progress(200, "running the campaign", unit="runs") as progress:
        for done in range(0, 201, 20):
            progress.n = done
            progress.refresh()
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "omnilpv: running the campaign"
    assert err[1] == "omnilpv: 20 of 200 runs (10%)" and err[-2] == "omnilpv: 180 of 200 runs (90%)"
    assert err[-1] == "omnilpv: 200 of 200 runs done" and len(err) == 11


def test_progress_bars_name_what_they_count():
    import io

    from omnilpv.cli.main import UI

    bar = UI(bars=True).progress(100, "running the campaign", unit="runs")
    bar.fp = io.StringIO()
    bar.n = 40
    text = str(bar)
    bar.close()
    assert "40/100 runs" in text and "runs/s" in text and "it/s" not in text
    stages = UI(bars=True).progress(5, "designing")
    stages.n = 2
    text = str(stages)
    stages.close()
    assert "2/5 stages" in text and "/s" not in text


def test_version(capsys):
    from omnilpv import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"omnilpv {__version__}"


# -- Ctrl-C and SIGTERM: one line, exit 130, nothing half-written ------------------------


def _complete_file(path: Path) -> bool:
    data = path.read_bytes()
    if path.suffix == ".json":
        json.loads(data)
        return True
    if path.suffix == ".png":
        return data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82")
    if path.suffix == ".svg":
        return data.rstrip().endswith(b"</svg>")
    return data.endswith(b"\n")  # CSV: whole lines


@pytest.mark.parametrize(
    "signum,after",
    [
        (signal.SIGINT, "gains.json"),
        pytest.param(
            signal.SIGTERM,
            "gains.json",
            marks=[
                pytest.mark.slow,
                pytest.mark.known_flake(
                    "2026-12-25, once in 13 suite runs, with mypy and mkdocs beside the two workers: the process "
                    "printed 'omnilpv: interrupted' and then ended by SIGINT (returncode -2), not 130; not reproduced "
                    "in 8 runs of this test under three CPU-bound jobs; in make test-slow until understood"
                ),
            ],
        ),
        pytest.param(signal.SIGTERM, MANIFEST_NAME, marks=pytest.mark.slow),
    ],
)
def test_a_signal_mid_run_leaves_no_partial_file(tmp_path, signum, after):
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    # long enough to be caught mid-way: 150,000 samples to simulate, write (a 50 MB CSV) and draw
    proc = subprocess.Popen(
        [sys.executable, "-m", "omnilpv", "reproduce", "--out", str(out), "--duration", "150"],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / after).exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        # at once: what is left after the design (simulating, writing 50 MB, drawing) took 0.3 s or less on a
        # warm cache (measured: a run that had finished when the signal came, exit 0)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.splitlines()[-1] == "omnilpv: interrupted" and "Traceback" not in err
    left = sorted(p for p in out.rglob("*")) if out.exists() else []
    assert not [p for p in left if "tmp" in p.name or p.name == LOCK_NAME]
    manifest = json.loads((out / MANIFEST_NAME).read_text()) if out.exists() else {"complete": False, "files": []}
    assert manifest["complete"] is False
    for path in left:
        if path.name != MANIFEST_NAME:
            assert _complete_file(path), path
    assert {p.name for p in left} - {MANIFEST_NAME} == {f["path"] for f in manifest["files"]}
    if after == "gains.json":  # caught after the design file was written: it is kept, complete, and listed
        assert "gains.json" in {f["path"] for f in manifest["files"]}


def _c_callback_that_interrupts():
    """A function called from C (through ctypes) that raises KeyboardInterrupt: Python can only report it, as it does
    for numba's object-cache callback when Ctrl-C lands there."""
    import ctypes

    def boom():
        raise KeyboardInterrupt

    return ctypes.CFUNCTYPE(None)(boom)


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_an_interrupt_a_c_callback_swallows_takes_effect_at_the_next_stage(capsys):
    """Ctrl-C that lands in a callback from C (numba's object cache, loading a kernel) is only reported there, and the
    run would go on to the end. Under the CLI's signal context it is kept instead, without the "Exception ignored"
    report, and the next stage raises it, so the command ends as interrupted; the hook is put back after."""
    from omnilpv.cli.main import UI

    callback = _c_callback_that_interrupts()
    hook = sys.unraisablehook
    with sigterm_unwinds(force=True):  # what main() runs every command in
        bar = UI(bars=False).progress(3, "simulating")
        callback()
        with pytest.raises(KeyboardInterrupt):
            bar.set_description("writing results")
        bar.set_description("drawing figures")  # raised once
    assert sys.unraisablehook is hook
    assert "Traceback" not in capsys.readouterr().err


def test_an_interrupt_kept_after_the_last_stage_is_raised_on_leaving():
    """A kept interrupt that no later stage raised is raised when the command's signal context ends, not lost; a
    nested context (a library output folder inside a command) shares the outer one's."""
    callback = _c_callback_that_interrupts()
    with pytest.raises(KeyboardInterrupt):
        with sigterm_unwinds(force=True):
            with interrupts_not_lost():
                callback()
            # the nested context left without raising: the outer one holds it
    from omnilpv.cli.main import UI

    UI(bars=False).progress(1, "a later command")  # nothing stale is left to raise


# -- numerical failures of NumPy, SciPy and matplotlib: one clear error --------------------


def test_a_spline_that_cannot_be_fitted_is_a_config_error(tmp_path, capsys):
    from omnilpv import ConfigError
    from omnilpv.robot.trajectory import CsvTrajectory, WaypointSpline

    samples = tmp_path / "tiny.csv"  # strictly increasing, but 1e-300 s apart: the fit divides by zero
    samples.write_text("t,x,y\n" + "".join(f"{k * 1e-300},{k},{k * k}\n" for k in range(8)))
    with pytest.raises(ConfigError, match="trajectory 'csv': the smoothing spline of column 'x' failed"):
        CsvTrajectory(samples)
    with pytest.raises(ConfigError, match="trajectory 'waypoints': the spline through the waypoints failed"):
        WaypointSpline([[0, 0], [1e-7, 0], [1, 1]], times=[0, 1e-300, 1])
    config = tmp_path / "c.toml"
    config.write_text(f'[trajectory]\nkind = "csv"\npath = "{samples}"\n')
    refused_at_once(capsys, ["run", "--config", config, "--out", tmp_path / "o"], "smoothing spline")


def test_a_figure_that_cannot_be_drawn_is_one_error_and_writes_nothing(tmp_path):
    import matplotlib.pyplot as plt

    from omnilpv.errors import FigureError
    from omnilpv.sim.figures import save_figure

    fig = plt.figure(figsize=(1e5, 1e5))  # 1.5e7 pixels a side at 150 dpi: beyond what Agg renders
    with pytest.raises(FigureError, match="figure 'big' could not be drawn.*too large"):
        save_figure(fig, tmp_path / "big")
    assert list(tmp_path.iterdir()) == [] and not plt.fignum_exists(fig.number)


def test_a_figure_of_overflowing_data_is_a_figure_error(paper_run):
    import dataclasses

    import matplotlib.pyplot as plt
    import numpy as np

    from omnilpv.errors import FigureError
    from omnilpv.sim.figures import figure_errors

    q = paper_run.q.copy()
    q[:, 0] = np.linspace(0.0, 1.7e308, len(q))  # finite, but the tick spacing of its error overflows
    open_before = set(plt.get_fignums())
    with pytest.raises(FigureError, match=r"Fig. 4 \(errors\) could not be drawn"):
        figure_errors(dataclasses.replace(paper_run, q=q))
    assert set(plt.get_fignums()) == open_before


def test_an_interrupted_figure_is_closed(paper_run, monkeypatch):
    import matplotlib.figure
    import matplotlib.pyplot as plt

    from omnilpv.sim.figures import figure_errors

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(matplotlib.figure.Figure, "tight_layout", interrupted)
    open_before = set(plt.get_fignums())
    with pytest.raises(KeyboardInterrupt):
        figure_errors(paper_run)
    assert set(plt.get_fignums()) == open_before  # a leak here once gave "More than 20 figures" warnings


def test_a_warning_raised_from_several_places_is_printed_once(tmp_path, capsys, monkeypatch):
    import warnings

    import omnilpv.cli.commands.design as design_command

    def warns(args, ui):
        warnings.warn("More than 20 figures have been opened.", RuntimeWarning, stacklevel=1)
        warnings.warn("More than 20 figures have been opened.", RuntimeWarning, stacklevel=1)  # another line, same text
        warnings.warn("a second, different\nwarning", UserWarning, stacklevel=1)

    monkeypatch.setattr(design_command, "run", warns)
    rc, err, _ = cli(capsys, ["design", "--out", tmp_path / "g.json"])
    assert rc == 0 and err == [
        "omnilpv: warning: More than 20 figures have been opened.",
        "omnilpv: warning: a second, different warning",
    ]


@pytest.mark.parametrize(
    "log,reason",
    [("/dev/zero", "character device"), ("huge-header", "field larger than"), ("dir", "not a rosbag2 folder")],
)
def test_identify_reads_its_log_within_the_limits(tmp_path, capsys, log, reason):
    # `identify --log /dev/zero` read a header line forever
    if log == "huge-header":
        log = tmp_path / "log.csv"
        log.write_text("t," + "x" * 200_000 + "\n1,2\n")
    elif log == "dir":
        log = tmp_path
    rc, err, _ = cli(capsys, ["identify", "--log", log, "--out", tmp_path / "robot.toml"])
    assert rc == 2 and err[-1].startswith("omnilpv: error: log ") and reason in err[-1], err
