"""Attacks on what the commands write: every case ends in exit 2 with one line naming the option or path, or in a
correct result; none replaces a file omnilpv did not write, hangs, or prints a traceback.

The traps a careless or hostile user sets: an output folder holding the user's own ``Makefile`` or an edited
source, a planted ``manifest.json`` listing the user's files, an output path that is one of the inputs (directly,
through a symbolic link, through a hard link), links inside an output folder, and absurd sizes and magnitudes
(a log of a million columns, velocities of 1e200, a rate of 1e308).
"""

from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np
import pytest

from omnilpv.cli import main
from omnilpv.export.c import C_FILES
from omnilpv.outputs import MANIFEST_NAME
from omnilpv.robot.identification import LOG_COLUMNS


def run_cli(capsys, argv):
    """``main(argv)``: its status and the lines it wrote on stderr (stage lines left out)."""
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    text = captured.err + captured.out
    assert "Traceback" not in text and "internal error" not in text, text
    lines = [line for line in captured.err.splitlines() if line.startswith(("omnilpv: error", "omnilpv: failed"))]
    return rc, lines


def refused(capsys, argv, *needles):
    """Exit 2 and exactly one line that names every needle."""
    start = time.perf_counter()
    rc, lines = run_cli(capsys, argv)
    assert rc == 2 and len(lines) == 1, (rc, lines)
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    assert time.perf_counter() - start < 30.0
    return lines[0]


def snapshot(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def design_file(paper_design, tmp_path_factory):
    return paper_design.save(tmp_path_factory.mktemp("design") / "gains.json")


@pytest.fixture(scope="module")
def model_log_file(tmp_path_factory):
    import omnilpv
    from omnilpv.plants.excite import excite_model

    log = excite_model(omnilpv.RobotParams.paper().coefficients(), duration=12.0, rate=500.0, seed=3)
    return log.to_csv(tmp_path_factory.mktemp("log") / "log.csv")


# -- export-c never destroys what it did not write ---------------------------------------------------------------


@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("name", ["Makefile", "README.md", "omnilpv_controller.c"])
def test_export_c_never_overwrites_the_user_s_own_files(capsys, tmp_path, design_file, name, force):
    out = tmp_path / "firmware"
    out.mkdir()
    (out / name).write_text("the user's own\n")
    before = snapshot(out)
    refused(capsys, ["export-c", "--design", design_file, "--out", out] + ["--force"] * force, name, "not replaced")
    assert snapshot(out) == before


@pytest.mark.parametrize("force", [False, True])
def test_export_c_never_overwrites_an_edited_source(capsys, tmp_path, design_file, force):
    out = tmp_path / "c"
    assert run_cli(capsys, ["export-c", "--design", design_file, "--out", out])[0] == 0
    source = out / "omnilpv_controller.c"
    source.write_text(source.read_text() + "/* tuned on the robot */\n")
    before = snapshot(out)
    refused(capsys, ["export-c", "--design", design_file, "--out", out] + ["--force"] * force, "omnilpv_controller.c")
    assert snapshot(out) == before
    source.unlink()  # gone: the rest of the export is provably omnilpv's, so it is written again
    assert run_cli(capsys, ["export-c", "--design", design_file, "--out", out])[0] == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([*C_FILES, MANIFEST_NAME])


@pytest.mark.parametrize("sha", ["missing", "zeros", "of another file"])
def test_a_planted_manifest_does_not_make_force_delete_the_user_s_files(capsys, tmp_path, design_file, sha):
    out = tmp_path / "c"
    out.mkdir()
    (out / "Makefile").write_text("all:\n\tgcc my.c\n")
    (out / "notes.md").write_text("mine\n")
    value = {"missing": None, "zeros": "0" * 64, "of another file": hashlib.sha256(b"other").hexdigest()}[sha]
    files = [{"path": n, "bytes": 9} | ({"sha256": value} if value else {}) for n in ("Makefile", "notes.md")]
    (out / MANIFEST_NAME).write_text(
        json.dumps({"format": "omnilpv.manifest/2", "command": "export-c", "complete": True, "files": files})
    )
    before = snapshot(out)
    refused(capsys, ["export-c", "--design", design_file, "--out", out, "--force"], "Makefile", "cannot be proven")
    assert snapshot(out) == before


def test_force_writes_beside_other_files_and_keeps_them(capsys, tmp_path, design_file):
    out = tmp_path / "c"
    out.mkdir()
    (out / "main.c").write_text("int main(void) { return 0; }\n")
    refused(capsys, ["export-c", "--design", design_file, "--out", out], "other files", "main.c", "--force")
    assert run_cli(capsys, ["export-c", "--design", design_file, "--out", out, "--force"])[0] == 0
    assert (out / "main.c").read_text() == "int main(void) { return 0; }\n"
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    for entry in manifest["files"]:
        assert entry["sha256"] == hashlib.sha256((out / entry["path"]).read_bytes()).hexdigest()
    assert sorted(e["path"] for e in manifest["files"]) == sorted(C_FILES)


def test_export_c_never_writes_through_a_link(capsys, tmp_path, design_file):
    victim = tmp_path / "victim.h"
    victim.write_text("precious\n")
    out = tmp_path / "c"
    out.mkdir()
    (out / "omnilpv_controller.h").symlink_to(victim)
    refused(capsys, ["export-c", "--design", design_file, "--out", out, "--force"], "omnilpv_controller.h")
    assert victim.read_text() == "precious\n"


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["--rate", "1e308"], ["--rate", "[1, 1e+06]"]),
        (["--rate", "0"], ["--rate"]),
        (["--rate", "nan"], ["--rate"]),
    ],
)
def test_export_c_rates_have_one_finite_range(capsys, tmp_path, design_file, argv, needles):
    refused(capsys, ["export-c", "--design", design_file, "--out", tmp_path / "c"] + argv, *needles)
    assert not (tmp_path / "c").exists()


# -- an output path that is an input is refused before any work ------------------------------------------------


def test_identify_never_writes_over_its_log(capsys, tmp_path, model_log_file):
    log = tmp_path / "log.csv"
    log.write_bytes(model_log_file.read_bytes())
    before = log.read_bytes()
    (tmp_path / "link.csv").symlink_to(log)
    os.link(log, tmp_path / "hard.csv")
    for out in (log, tmp_path / "link.csv", tmp_path / "hard.csv", tmp_path / "." / "log.csv"):
        refused(capsys, ["identify", "--log", log, "--out", out], "--out", "is the same file as --log")
    refused(capsys, ["identify", "--log", log, "--out", tmp_path / "r.toml", "--json", log], "--json", "--log")
    refused(
        capsys,
        ["identify", "--log", log, "--out", tmp_path / "r.toml", "--json", tmp_path / "r.toml"],
        "--json",
        "is the same file as --out",
    )
    assert log.read_bytes() == before and not (tmp_path / "r.toml").exists()


def test_identify_u_max_has_one_finite_range(capsys, tmp_path, model_log_file):
    refused(
        capsys,
        ["identify", "--log", model_log_file, "--out", tmp_path / "r.toml", "--u-max", "1e308"],
        "--u-max",
        "[0.01, 10000]",
    )
    assert not (tmp_path / "r.toml").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["design", "--config", "{config}", "--out", "{config}"],
        ["excite", "--plant", "model", "--config", "{config}", "--out", "{config}"],
        ["run", "--config", "{config}", "--out", "{config}"],
        ["simulate", "--config", "{config}", "--out", "{config}"],
    ],
)
def test_no_command_writes_over_its_config(capsys, tmp_path, argv):
    config = tmp_path / "exp.toml"
    config.write_text("[simulation]\nduration = 0.2\n")
    refused(capsys, [a.replace("{config}", str(config)) for a in argv], "--out", "is the same file as --config")
    assert config.read_text() == "[simulation]\nduration = 0.2\n"


def test_report_never_writes_over_a_file_of_its_folder(capsys, tmp_path):
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "metrics.json").write_text('{"final_position_error_m": 0.001}\n')
    (folder / "notes").mkdir()
    (folder / "notes" / "a.txt").write_text("mine\n")
    os.link(folder / "metrics.json", tmp_path / "hard.html")
    before = snapshot(folder)
    for out in (folder / "metrics.json", folder / "notes" / "a.txt", tmp_path / "hard.html"):
        refused(capsys, ["report", folder, "--out", out], "--out", "which the report reads")
    refused(capsys, ["report", folder, "--out", folder], "--out")
    assert snapshot(folder) == before


# -- run folders: a run never writes over what it did not write ---------------------------------------------------


def test_a_run_folder_holding_the_user_s_files_is_refused(capsys, tmp_path, design_file):
    out = tmp_path / "results"
    out.mkdir()
    (out / "trajectory.csv").write_text("my measurements\n")
    before = snapshot(out)
    for command in (
        ["simulate", "--design", design_file, "--out", out, "--duration", "0.2"],
        ["reproduce", "--out", out, "--duration", "0.2"],
        ["fault-study", "--out", out],
        ["validate", "--out", out],
    ):
        refused(capsys, command, str(out), "not replaced")
    assert snapshot(out) == before


def test_the_report_of_a_folder_joins_its_manifest_and_replaces_only_its_own_page(capsys, tmp_path):
    from omnilpv.io import write_json
    from omnilpv.outputs import output_folder

    out = tmp_path / "results"
    with output_folder(out, command="simulate"):
        write_json(out / "metrics.json", {"final_position_error_m": 0.001})
    assert run_cli(capsys, ["report", out])[0] == 0
    manifest = json.loads((out / MANIFEST_NAME).read_text())
    assert manifest["command"] == "simulate" and {"metrics.json", "report.html"} == {
        e["path"] for e in manifest["files"]
    }
    assert run_cli(capsys, ["report", out])[0] == 0  # its own page, proven by its checksum: replaced
    (out / "report.html").write_text("<p>my edits</p>")
    refused(capsys, ["report", out], "report.html", "did not write it")
    assert (out / "report.html").read_text() == "<p>my edits</p>"


@pytest.mark.slow
def test_a_rerun_with_report_proves_its_page_and_keeps_the_user_s_notes(capsys, tmp_path, design_file):
    out = tmp_path / "results"
    argv = ["simulate", "--design", design_file, "--out", out, "--duration", "0.5", "--report"]
    assert run_cli(capsys, argv)[0] == 0
    listed = {e["path"] for e in json.loads((out / MANIFEST_NAME).read_text())["files"]}
    assert {"report.html", "trajectory.csv", "metrics.json"} <= listed
    (out / "notes.txt").write_text("looks good\n")
    assert run_cli(capsys, argv)[0] == 0  # its own files, the page included, replaced; the notes kept
    assert (out / "notes.txt").read_text() == "looks good\n"
    (out / "metrics.json").write_text("{}")  # an edited result: refused before the run, and kept
    refused(capsys, argv, "metrics.json", "cannot be proven")
    assert (out / "metrics.json").read_text() == "{}"


def test_a_link_planted_in_a_run_folder_is_never_written_through(capsys, tmp_path, design_file):
    out = tmp_path / "results"
    argv = ["simulate", "--design", design_file, "--out", out, "--duration", "0.2"]
    assert run_cli(capsys, argv)[0] == 0
    victim = tmp_path / "victim.csv"
    victim.write_text("precious\n")
    (out / "trajectory.csv").unlink()
    (out / "trajectory.csv").symlink_to(victim)
    refused(capsys, argv, "trajectory.csv")
    assert victim.read_text() == "precious\n"


# -- sizes and magnitudes never hang a command ---------------------------------------------------------------------


def test_a_log_of_a_million_columns_ends_at_once(capsys, tmp_path):
    log = tmp_path / "wide.csv"
    log.write_text(",".join(f"c{k}" for k in range(1_000_000)) + "\n")
    refused(capsys, ["identify", "--log", log, "--out", tmp_path / "r.toml"], "1000000 columns")


@pytest.mark.parametrize("value, column", [("1e200", "vx"), ("-1e12", "omega"), ("1e300", "u2")])
def test_a_log_of_absurd_magnitudes_ends_at_once_naming_column_and_row(capsys, tmp_path, model_log_file, value, column):
    data = np.loadtxt(model_log_file, delimiter=",", skiprows=1)
    data[99, LOG_COLUMNS.index(column)] = float(value)
    log = tmp_path / "log.csv"
    np.savetxt(log, data, delimiter=",", header=",".join(LOG_COLUMNS), comments="")
    refused(capsys, ["identify", "--log", log, "--out", tmp_path / "r.toml"], f"column '{column}' at row 100")
    assert not (tmp_path / "r.toml").exists()


def test_a_trajectory_csv_naming_a_column_twice_is_refused_by_name(capsys, tmp_path):
    (tmp_path / "path.csv").write_text("t,x,y,y\n" + "".join(f"{k},{k * 0.1},0,{k * 0.2}\n" for k in range(12)))
    config = tmp_path / "exp.toml"
    config.write_text('[trajectory]\nkind = "csv"\npath = "path.csv"\n[simulation]\nduration = 0.2\n')
    refused(capsys, ["run", "--config", config, "--out", tmp_path / "o"], "column 'y' is named twice")
    assert not (tmp_path / "o").exists()


# -- the same through the API -------------------------------------------------------------------------------------


def test_the_api_export_obeys_the_same_rules(paper_design, tmp_path):
    from omnilpv.errors import ConfigError
    from omnilpv.export import export_c

    out = tmp_path / "c"
    out.mkdir()
    (out / "README.md").write_text("my readme\n")
    for force in (False, True):
        with pytest.raises(ConfigError, match="README.md"):
            export_c(paper_design, out, force=force)
    assert (out / "README.md").read_text() == "my readme\n"
    with pytest.raises(ConfigError, match="rate"):
        export_c(paper_design, tmp_path / "d", rate=1e308)


def test_an_engine_the_plant_does_not_run_is_refused_as_the_api_refuses_it(capsys, tmp_path, design_file):
    """``simulate --engine c`` with ``plant = "mujoco"`` in the config: the MuJoCo loop runs the Python
    controller, so the CLI refuses, as ``simulate(plant=MujocoPlant(...), engine="c")`` does."""
    pytest.importorskip("mujoco")
    config = tmp_path / "exp.toml"
    config.write_text('[simulation]\nplant = "mujoco"\nduration = 0.2\n')
    refused(
        capsys,
        ["simulate", "--design", design_file, "--config", config, "--engine", "c", "--out", tmp_path / "o"],
        "engine",
    )
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_every_run_records_what_ran(capsys, tmp_path, design_file):
    """``metrics.json`` names the engine, the controller's implementation, the plant and the estimator."""
    config = tmp_path / "exp.toml"
    config.write_text("[simulation]\nduration = 0.3\n")
    out = tmp_path / "o"
    rc, lines = run_cli(capsys, ["simulate", "--design", design_file, "--config", config, "--out", out])
    assert rc == 0, lines
    metrics = json.loads((out / "metrics.json").read_text())
    assert (metrics["engine"], metrics["controller"]) == ("compiled", "numba kernel")
    assert metrics["plant"] == "model (paper structure)" and metrics["estimator"] == "full state"
    config.write_text("[simulation]\nduration = 0.3\n[sensors]\n")
    rc, lines = run_cli(capsys, ["simulate", "--design", design_file, "--config", config, "--out", tmp_path / "s"])
    assert rc == 0, lines
    metrics = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert (metrics["engine"], metrics["controller"]) == ("numpy", "Python Controller")
    assert metrics["estimator"] == "extended Kalman filter" and metrics["sensors"]["encoders"]["counts_per_rev"] == 2048
    assert metrics["estimate_position_rms_m"] > 0.0
