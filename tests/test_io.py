import json
import math

import pytest

from omnilpv.io import atomic_write, write_json, write_text


def test_failed_write_leaves_nothing_behind(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")

    def boom(path):
        path.write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(target, boom)
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_json_has_no_nan(tmp_path):
    path = write_json(tmp_path / "m.json", {"a": math.nan, "b": [math.inf, 1.0]})
    assert json.loads(path.read_text()) == {"a": None, "b": [None, 1.0]}


# -- atomic writes never replace what is not a regular file ---------------------------

import os
import signal
import stat
import subprocess
import sys
import textwrap

from omnilpv.errors import ConfigError
from omnilpv.io import (
    MAX_INPUT_BYTES,
    check_output_dir,
    check_output_file,
    read_bytes,
    read_csv,
    read_json,
    read_toml,
)
from omnilpv.outputs import LOCK_NAME, MANIFEST_NAME, output_folder


def _special(tmp_path, kind):
    if kind == "fifo":
        path = tmp_path / "pipe"
        os.mkfifo(path)
    elif kind == "dir":
        path = tmp_path / "folder"
        path.mkdir()
    elif kind == "link-to-fifo":
        os.mkfifo(tmp_path / "pipe")
        path = tmp_path / "link"
        path.symlink_to(tmp_path / "pipe")
    else:
        path = type(tmp_path)(kind)  # a real device such as /dev/full or /dev/null
    return path


@pytest.mark.parametrize("kind", ["/dev/full", "/dev/null", "fifo", "dir", "link-to-fifo"])
def test_atomic_write_refuses_to_replace_special_files(tmp_path, kind):
    path = _special(tmp_path, kind)
    before = os.stat(path)
    with pytest.raises(ConfigError, match="not a regular file"):
        write_json(path, {"a": 1})
    after = os.stat(path)
    assert (after.st_ino, after.st_mode, after.st_rdev) == (before.st_ino, before.st_mode, before.st_rdev)
    assert not [p for p in tmp_path.rglob("*") if "tmp" in p.name]


def test_atomic_write_through_a_symlink_writes_its_target(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json(link, {"a": 1})
    assert link.is_symlink() and json.loads(target.read_text()) == {"a": 1}


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_get_the_mode_the_umask_gives(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = write_json(tmp_path / "m.json", {})
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == mode  # 0o666 & ~umask, as open() gives


def test_a_replaced_file_keeps_its_mode(tmp_path):
    path = tmp_path / "m.json"
    path.write_text("{}")
    path.chmod(0o640)
    write_json(path, {"b": 2})
    assert stat.S_IMODE(path.stat().st_mode) == 0o640 and json.loads(path.read_text()) == {"b": 2}


@pytest.mark.parametrize("exc", [KeyboardInterrupt, SystemExit, OSError])
def test_temporaries_are_removed_on_any_exception(tmp_path, exc):
    def interrupted(path):
        path.write_text("half")
        raise exc()

    with pytest.raises(exc):
        atomic_write(tmp_path / "out.csv", interrupted)
    assert list(tmp_path.iterdir()) == []


# -- readers: capped, regular files or pipes, parser limits as one error ----------------


def test_dev_zero_and_other_devices_are_refused_without_reading(tmp_path):
    with pytest.raises(ConfigError, match="character device"):
        read_toml("/dev/zero", "experiment file")


def test_a_fifo_without_a_writer_does_not_hang(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    assert read_bytes(tmp_path / "pipe", "config") == b""  # opened non-blocking: end of file, at once


def test_a_pipe_is_read_like_a_file():
    # what `omnilpv run --config <(generate-config)` hands over: /dev/fd/N, a pipe
    r, w = os.pipe()
    try:
        os.write(w, b"M = 3.0\n")
        os.close(w)
        assert read_toml(f"/dev/fd/{r}", "robot file") == {"M": 3.0}
    finally:
        os.close(r)


def test_files_over_the_limit_are_refused(tmp_path):
    path = tmp_path / "big.json"
    path.write_bytes(b" " * 101)
    with pytest.raises(ConfigError, match="more than the limit of 100 bytes"):
        read_bytes(path, "design file", limit=100)
    assert MAX_INPUT_BYTES >= 2**20


@pytest.mark.parametrize(
    "reader,text,match",
    [
        (read_toml, "a = " + "[" * 5000, "nested too deeply"),
        (read_toml, "a = " + "{b = " * 5000, "nested too deeply"),
        (read_json, "[" * 100_000, "nested too deeply"),
        (read_json, '{"a": NaN}', "NaN is not JSON"),
        (read_json, '{"a": [1,', "not valid JSON"),
        (read_csv, "t,x,y\n0," + "9" * 200_000 + ",0\n", "line 2: field larger than field limit"),
    ],
)
def test_parser_limits_are_one_error_naming_the_file(tmp_path, reader, text, match):
    path = tmp_path / "f"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        reader(path, "input")
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("reader", [read_toml, read_json, read_csv])
def test_readers_name_missing_files_directories_and_bad_names(tmp_path, reader):
    for path, match in (
        (tmp_path / "none", "does not exist"),
        (tmp_path, "is a directory"),
        ("", "must be a file name"),
        (str(tmp_path / "a\x00b"), "NUL"),
        (str(tmp_path / ("n" * 300)), "cannot be read: File name too long"),
    ):
        with pytest.raises(ConfigError, match=match):
            reader(path, "input")


# -- output paths checked before long work ----------------------------------------------


@pytest.mark.parametrize(
    "make,check,match",
    [
        (lambda t: t, check_output_file, "is a directory"),
        (lambda t: "/dev/full", check_output_file, "character device"),
        (lambda t: t / "f", check_output_dir, "is a file, not a folder"),
        (lambda t: t / "f" / "x.json", check_output_file, "which is a file, not a folder"),
        (lambda t: t / "f" / "deeper" / "out", check_output_dir, "which is a file, not a folder"),
        (lambda t: "", check_output_file, "is empty"),
        (lambda t: "", check_output_dir, "is empty"),
        (lambda t: t / ("n" * 300), check_output_dir, "too long"),
        (lambda t: t / ("n" * 300) / "x.json", check_output_file, "too long"),
        (lambda t: "/proc/omnilpv-out", check_output_dir, "cannot be written"),
    ],
)
def test_bad_output_paths_are_named_with_the_reason(tmp_path, make, check, match):
    (tmp_path / "f").write_text("a file")
    with pytest.raises(ConfigError, match=match) as info:
        check(make(tmp_path), what="--out")
    assert str(info.value).startswith("--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # a check writes nothing


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    with pytest.raises(ConfigError, match="cannot be written"):
        check_output_dir(ro / "out")


def test_good_output_paths_pass(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert check_output_file(tmp_path / "a" / "gains.json") == tmp_path / "a" / "gains.json"
    assert list(tmp_path.iterdir()) == []


# -- output folders: lock, manifest, transactions ---------------------------------------


def _manifest(folder):
    return json.loads((folder / MANIFEST_NAME).read_text())


def test_manifest_written_last_lists_the_files(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("x = 1\n")
    out = tmp_path / "out"
    with output_folder(out, command="run", argv=["run", "--config", str(config)], inputs={"config": config}) as f:
        assert _manifest(out)["complete"] is False and (out / LOCK_NAME).is_file()
        write_json(out / "metrics.json", {"a": 1})
        write_json(out / "sub" / "x.json", {})
        assert f.files == ["metrics.json", "sub/x.json"]
    m = _manifest(out)
    assert m["complete"] is True and m["command"] == "run" and m["argv"] == ["run", "--config", str(config)]
    assert [x["path"] for x in m["files"]] == ["metrics.json", "sub/x.json"]
    import hashlib

    assert m["inputs"]["config"]["sha256"] == hashlib.sha256(b"x = 1\n").hexdigest()
    assert not (out / LOCK_NAME).exists()


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="reproduce"):
        with pytest.raises(ConfigError, match=rf"being written by `omnilpv reproduce` \(PID {os.getpid()}\)"):
            with output_folder(out, command="reproduce"):
                pass


def test_the_api_joins_the_folder_its_command_line_writes(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="export-c") as outer:
        with output_folder(out, command="export-c", join=True) as inner:  # one transaction, one manifest
            assert inner is outer
            write_json(out / "gains.json", {})
        with pytest.raises(ConfigError, match="being written by `omnilpv export-c`"):
            with output_folder(out, command="campaign", join=True):
                pass
    assert [f["path"] for f in _manifest(out)["files"]] == ["gains.json"]


def test_a_writer_in_another_process_is_named(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(f"""
        import sys
        from omnilpv.outputs import output_folder
        with output_folder({str(out)!r}, command="campaign"):
            print("ready", flush=True)
            sys.stdin.readline()
        """),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "ready"
        with pytest.raises(ConfigError, match=rf"`omnilpv campaign` \(PID {holder.pid}\)"):
            with output_folder(out, command="campaign", resume=True):
                pass
    finally:
        holder.communicate("\n", timeout=60)
    assert holder.returncode == 0 and not (out / LOCK_NAME).exists()


def test_the_lock_of_a_dead_process_is_taken_over(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "command": "run"}))
    with output_folder(out, command="run"):
        assert json.loads((out / LOCK_NAME).read_text())["pid"] == os.getpid()


def test_a_folder_of_another_command_is_refused(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="reproduce"):
        write_json(out / "gains.json", {})
    before = (out / "gains.json").read_bytes()
    with pytest.raises(ConfigError, match="results of `omnilpv reproduce`.*`omnilpv campaign` needs a folder"):
        with output_folder(out, command="campaign"):
            write_json(out / "gains.json", {"other": 1})
    assert (out / "gains.json").read_bytes() == before and _manifest(out)["command"] == "reproduce"


def test_a_failed_or_interrupted_run_says_so(tmp_path):
    out = tmp_path / "out"
    for exc, reason in ((RuntimeError("solver gave up"), "solver gave up"), (KeyboardInterrupt(), "interrupted")):
        with pytest.raises(type(exc)):
            with output_folder(out, command="run"):
                write_json(out / "gains.json", {})
                raise exc
        m = _manifest(out)
        assert m["complete"] is False and m["error"] == reason and [f["path"] for f in m["files"]] == ["gains.json"]
        assert not (out / LOCK_NAME).exists()


def test_an_interrupted_rerun_names_the_files_left_from_the_run_before(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
        write_json(out / "metrics.json", {})
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out, command="run"):
            write_json(out / "gains.json", {"new": 1})
            raise KeyboardInterrupt
    m = _manifest(out)
    assert [f["path"] for f in m["files"]] == ["gains.json"]
    assert [f["path"] for f in m["files_of_the_previous_run"]] == ["metrics.json"]


def test_a_folder_created_for_a_run_that_failed_early_is_removed(tmp_path):
    out = tmp_path / "new"
    with pytest.raises(ConfigError):
        with output_folder(out, command="run"):
            raise ConfigError("bad config")
    assert not out.exists()


def test_rerunning_removes_what_the_previous_run_wrote_and_this_one_did_not(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
        write_json(out / "robot.gif", {})
    (out / "notes.txt").write_text("the user's own file")
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {"new": 1})
    assert sorted(p.name for p in out.iterdir()) == ["gains.json", MANIFEST_NAME, "notes.txt"]


def test_a_resumed_folder_keeps_and_lists_earlier_files(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out, command="campaign", resume=True):
            write_json(out / "runs" / "chunk-0.json", {})
            raise KeyboardInterrupt
    with output_folder(out, command="campaign", resume=True):
        write_json(out / "runs" / "chunk-1.json", {})
    assert [f["path"] for f in _manifest(out)["files"]] == ["runs/chunk-0.json", "runs/chunk-1.json"]


def test_temporaries_of_a_killed_writer_are_removed_and_sigterm_unwinds(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    stale = out / ".gains.json.1a2b3c4d.omnilpv-tmp.json"
    stale.write_text("half")
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out, command="run"):
            assert not stale.exists()

            def killed(path):
                path.write_text("half")
                os.kill(os.getpid(), signal.SIGTERM)  # unwinds like Ctrl-C while the folder is written

            atomic_write(out / "trajectory.csv", killed)
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST_NAME]
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


# -- a folder is omnilpv's only where its files' own SHA-256 says so ----------------------------------------------


def _sha(path):
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _planted(folder, files, *, command="run", fmt="omnilpv.manifest/2"):
    folder.mkdir(exist_ok=True)
    doc = {"format": fmt, "command": command, "complete": True, "files": files}
    (folder / MANIFEST_NAME).write_text(json.dumps(doc))


def test_the_manifest_records_each_file_s_sha256_as_soon_as_it_is_written(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {"k": 1})
        # a run killed now (SIGKILL) still leaves a manifest that proves this file
        assert _manifest(out)["files"] == [
            {"path": "gains.json", "bytes": (out / "gains.json").stat().st_size, "sha256": _sha(out / "gains.json")}
        ]
    assert _manifest(out)["format"] == "omnilpv.manifest/2"


def test_a_folder_omnilpv_did_not_write_is_refused_before_any_work(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    with pytest.raises(ConfigError, match=r"holds other files, which omnilpv did not write \(thesis.tex\)"):
        with output_folder(out, command="run"):
            raise AssertionError("the body must not run")
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]


def test_an_edited_output_is_refused_before_any_work_and_kept(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {"k": 1})
    (out / "gains.json").write_text('{"k": 2, "tuned": "by hand"}')
    with pytest.raises(ConfigError, match="gains.json cannot be proven omnilpv's .*changed since"):
        with output_folder(out, command="run"):
            raise AssertionError("the body must not run")
    assert "by hand" in (out / "gains.json").read_text()


@pytest.mark.parametrize("sha", [None, "0" * 64, "not a hash"])
def test_a_planted_manifest_never_makes_omnilpv_replace_or_remove_user_files(tmp_path, sha):
    out = tmp_path / "out"
    out.mkdir()
    (out / "Makefile").write_text("all:\n\tmy build\n")
    (out / "notes.txt").write_text("mine")
    entries = [{"path": n, "bytes": 4} | ({} if sha is None else {"sha256": sha}) for n in ("Makefile", "notes.txt")]
    _planted(out, entries + [{"path": "../outside.txt"}, {"path": "/etc/passwd"}])
    (tmp_path / "outside.txt").write_text("outside")
    with pytest.raises(ConfigError, match="Makefile, notes.txt cannot be proven omnilpv's"):
        with output_folder(out, command="run"):
            pass
    # resumed (a campaign keeps what it cannot prove and moves on): still nothing of theirs is removed
    with output_folder(out, command="run", resume=True):
        write_json(out / "metrics.json", {})
        with pytest.raises(ConfigError, match="Makefile exists and omnilpv did not write it"):
            write_text(out / "Makefile", "replaced")
    assert (out / "Makefile").read_text() == "all:\n\tmy build\n" and (out / "notes.txt").read_text() == "mine"
    assert (tmp_path / "outside.txt").read_text() == "outside"
    assert [f["path"] for f in _manifest(out)["files"]] == ["metrics.json"]


def test_an_old_manifest_without_checksums_proves_nothing(tmp_path):
    out = tmp_path / "out"
    (out).mkdir()
    (out / "gains.json").write_text("{}")
    _planted(out, [{"path": "gains.json", "bytes": 2}], fmt="omnilpv.manifest/1")
    with pytest.raises(ConfigError, match="gains.json cannot be proven omnilpv's .*older omnilpv"):
        with output_folder(out, command="run"):
            pass
    assert (out / "gains.json").read_text() == "{}"


def test_a_file_put_beside_the_results_is_kept_and_never_written_over(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
    (out / "metrics.json").write_text("the user's own")
    with pytest.raises(ConfigError, match="metrics.json exists and omnilpv did not write it"):
        with output_folder(out, command="run"):
            write_json(out / "gains.json", {"new": 1})
            write_json(out / "metrics.json", {})
    assert (out / "metrics.json").read_text() == "the user's own"
    with pytest.raises(ConfigError, match="holds metrics.json, which omnilpv did not write"):
        with output_folder(out, command="run", writes=("metrics.json",)):  # known names: refused before work
            raise AssertionError("the body must not run")


def test_links_in_a_folder_are_never_written_through(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / "trajectory.csv").symlink_to(victim)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "figures").symlink_to(elsewhere, target_is_directory=True)
    with output_folder(out, command="run"):
        with pytest.raises(ConfigError, match="trajectory.csv is a symbolic link that omnilpv did not make"):
            write_text(out / "trajectory.csv", "t,x\n")
        with pytest.raises(ConfigError, match="a link inside the folder leads out of it"):
            write_text(out / "figures" / "fig.svg", "<svg/>")
        write_json(out / "gains.json", {"again": 1})
    assert victim.read_text() == "precious" and list(elsewhere.iterdir()) == []
    (out / "gains.json").unlink()
    (out / "gains.json").symlink_to(victim)  # a listed file replaced by a link: not proven any more
    with pytest.raises(ConfigError, match="gains.json cannot be proven"):
        with output_folder(out, command="run"):
            pass
    assert victim.read_text() == "precious"


def test_an_input_is_never_written_or_removed(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
    with pytest.raises(ConfigError, match="--design .*gains.json' is a file `omnilpv run` wrote into --out"):
        with output_folder(out, command="run", inputs={"design": out / "gains.json"}):
            pass
    config = out / "exp.toml"  # the user's own file inside the folder, read as an input
    config.write_text("x = 1\n")
    with output_folder(out, command="run", inputs={"config": config}):
        with pytest.raises(ConfigError, match="exp.toml is the input --config"):
            write_text(config, "overwritten")
        write_json(out / "gains.json", {"k": 1})
    assert config.read_text() == "x = 1\n"
    with pytest.raises(ConfigError, match="--out .* is the same file as --config"):
        with output_folder(config, command="run", inputs={"config": config}):
            pass


def test_a_rerun_removes_only_what_it_proves_it_wrote(tmp_path):
    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "robot.gif", {})
        write_json(out / "old.json", {})
    (out / "old.json").write_text("edited")  # listed, but no longer what omnilpv wrote
    with pytest.raises(ConfigError, match="old.json cannot be proven"):
        with output_folder(out, command="run"):
            pass
    (out / "old.json").unlink()
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
    assert sorted(p.name for p in out.iterdir()) == ["gains.json", MANIFEST_NAME]


def test_an_amended_folder_lists_the_new_file_and_a_rerun_replaces_it(tmp_path):
    from omnilpv.outputs import amend_folder

    out = tmp_path / "out"
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {})
    with amend_folder(out, command="report"):
        write_text(out / "report.html", "<html></html>")
    m = _manifest(out)
    assert [f["path"] for f in m["files"]] == ["gains.json", "report.html"] and m["command"] == "run"
    assert m["amended"][0]["command"] == "report" and m["amended"][0]["files"] == ["report.html"]
    with amend_folder(out, command="report"):
        write_text(out / "report.html", "<html>again</html>")  # its own earlier page: replaced
    with output_folder(out, command="run"):
        write_json(out / "gains.json", {"new": 1})
    assert sorted(p.name for p in out.iterdir()) == ["gains.json", MANIFEST_NAME]  # the stale page went with the run
    bare = tmp_path / "bare"
    bare.mkdir()
    with amend_folder(bare, command="report") as folder:  # a folder omnilpv did not write: nothing recorded
        assert folder is None
