import json
import math

import pytest

from omnilpv.io import atomic_write, write_json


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
    LOCK_NAME,
    MANIFEST_NAME,
    MAX_INPUT_BYTES,
    check_output_dir,
    check_output_file,
    output_folder,
    read_bytes,
    read_csv,
    read_json,
    read_toml,
)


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


def test_a_writer_in_another_process_is_named(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(f"""
        import sys
        from omnilpv.io import output_folder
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
