"""Files in and out, so that bad paths give one clear error and nothing is lost.

Reading: :func:`read_bytes` (and the TOML, JSON, CSV and text readers on top of it) reads
only regular files (or pipes) of at most :data:`MAX_INPUT_BYTES`, so ``/dev/zero`` or a
stray multi-gigabyte file gives an error instead of a hang, and turns every parser limit
(deep nesting, a CSV field over the csv module's limit) into a one-line error naming the
file.

Writing: :func:`atomic_write` writes a temporary file beside the target and renames it
over the target, so a crash, Ctrl-C or a full disk never leaves a half-written result
under the final name; it replaces only regular files (never ``/dev/full``, a FIFO, a
directory), and new files get the mode the umask gives. :func:`check_output_file` and
:func:`check_output_dir` check an output path before long work starts;
:func:`output_folder` makes a folder of results transactional: a lock file with the PID
while it is written, and a ``manifest.json`` written last.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import hashlib
import io as _io
import json
import os
import secrets
import signal
import socket
import stat
import sys
import threading
import time
import tomllib
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ._version import __version__
from .errors import ConfigError

__all__ = [
    "MAX_INPUT_BYTES",
    "LOCK_NAME",
    "MANIFEST_NAME",
    "MANIFEST_FORMAT",
    "atomic_write",
    "write_json",
    "write_text",
    "read_bytes",
    "read_text",
    "read_toml",
    "read_json",
    "read_csv",
    "file_sha256",
    "check_output_file",
    "check_output_dir",
    "output_folder",
    "OutputFolder",
    "sigterm_unwinds",
]

#: Largest input file read [bytes]: far above any experiment, spec, design file or trajectory CSV.
MAX_INPUT_BYTES = 64 * 2**20
#: Lock file held (``flock``) while a command writes a folder; it holds the writer's PID.
LOCK_NAME = ".omnilpv.lock"
#: Written when a command starts writing a folder (``complete: false``) and again last.
MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "omnilpv.manifest/1"
_TMP_MARK = ".omnilpv-tmp"


# -- reading -------------------------------------------------------------------------


def _kind_of(mode: int) -> str:
    for test, name in (
        (stat.S_ISREG, "a file"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def _shown(path: Any) -> str:
    return repr(os.fsdecode(path)) if isinstance(path, (str, bytes, os.PathLike)) else repr(path)


def read_bytes(
    path: str | Path, what: str, *, limit: int = MAX_INPUT_BYTES, error: type[Exception] = ConfigError
) -> bytes:
    """The bytes of a regular file (or a pipe) of at most ``limit`` bytes.

    Every failure is one ``error(message)`` naming ``what`` and the path: missing, a
    directory or a device, unreadable, larger than ``limit``.
    """
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise error(f"{what} must be a file name, got {path!r}")
    shown = _shown(path)
    try:
        # O_NONBLOCK: opening a FIFO nobody writes must not hang; cleared before reading
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise error(f"{what} {shown} does not exist") from None
    except ValueError:  # an embedded NUL
        raise error(f"{what} {shown} is not a valid file name (it contains a NUL character)") from None
    except OSError as exc:
        raise error(f"{what} {shown} cannot be read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISFIFO(st.st_mode)):
            raise error(f"{what} {shown} is {_kind_of(st.st_mode)}, not a file")
        if stat.S_ISREG(st.st_mode) and st.st_size > limit:
            raise error(f"{what} {shown} is {st.st_size} bytes, more than the limit of {limit} bytes")
        os.set_blocking(fd, True)
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise error(f"{what} {shown} is more than the limit of {limit} bytes")
        return b"".join(chunks)
    except OSError as exc:
        raise error(f"{what} {shown} cannot be read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def read_text(
    path: str | Path, what: str, *, limit: int = MAX_INPUT_BYTES, error: type[Exception] = ConfigError
) -> str:
    """:func:`read_bytes` decoded as UTF-8 (with universal newlines, like ``open``)."""
    data = read_bytes(path, what, limit=limit, error=error)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} {_shown(path)} is not UTF-8 text: {exc}") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def read_toml(path: str | Path, what: str, *, error: type[Exception] = ConfigError) -> dict[str, Any]:
    """Parse a TOML file; every failure becomes a one-line ``error`` naming ``what`` and the file."""
    text = read_text(path, what, error=error)
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:  # ValueError: an integer of over 4300 digits
        raise error(f"{what} {_shown(path)} is not valid TOML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise error(f"{what} {_shown(path)} is nested too deeply to be a TOML file omnilpv reads") from None


def read_json(path: str | Path, what: str, *, error: type[Exception] = ConfigError) -> Any:
    """Parse a JSON file (strict: no NaN or Infinity); failures as for :func:`read_toml`."""
    text = read_text(path, what, error=error)

    def constant(name: str) -> Any:
        raise ValueError(f"{name} is not JSON")

    try:
        return json.loads(text, parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise error(f"{what} {_shown(path)} is not valid JSON (truncated?): {exc}") from None
    except ValueError as exc:
        raise error(f"{what} {_shown(path)} is not valid JSON: {exc}") from None
    except RecursionError:
        raise error(f"{what} {_shown(path)} is nested too deeply to be a JSON file omnilpv reads") from None


def read_csv(path: str | Path, what: str, *, error: type[Exception] = ConfigError) -> list[list[str]]:
    """The rows of a CSV file; a field over the csv module's limit, or a NUL, is one ``error``."""
    text = read_text(path, what, error=error)
    reader = csv.reader(_io.StringIO(text, newline=""))
    try:
        return list(reader)
    except csv.Error as exc:
        raise error(f"{what} {_shown(path)}, line {reader.line_num}: {exc}") from None


def file_sha256(path: str | Path, what: str = "input file") -> str:
    """SHA-256 of a file's bytes (read through :func:`read_bytes`, so with its limits)."""
    return hashlib.sha256(read_bytes(path, what)).hexdigest()


# -- checking output paths before long work ------------------------------------------


def _name_max(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _check_name(path: Any, what: str) -> Path:
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise ConfigError(f"{what} is empty: give a path")
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\x00" in text:
        raise ConfigError(f"{what} {text!r} is not a valid path (it contains a NUL character)")
    p = Path(text)
    if len(os.fsencode(str(p.absolute()))) >= 4096:
        raise ConfigError(f"{what} {text[:40]!r}... is too long ({len(os.fsencode(text))} bytes; the limit is 4095)")
    return p


def _existing_ancestor(p: Path, what: str) -> Path:
    """The nearest ancestor of ``p`` (not ``p`` itself) that exists; it must be a writable folder."""
    ancestor = p.absolute().parent
    while True:
        try:
            st = os.stat(ancestor)
            break
        except FileNotFoundError:
            ancestor = ancestor.parent
        except NotADirectoryError:
            ancestor = ancestor.parent
        except OSError as exc:
            raise ConfigError(f"{what} {str(p)!r}: cannot use {str(ancestor)!r}: {exc.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(
            f"{what} {str(p)!r} is inside {str(ancestor)!r}, which is {_kind_of(st.st_mode)}, not a folder"
        )
    return ancestor


def _check_writable_dir(directory: Path, p: Path, what: str) -> None:
    """Create and remove a probe file in ``directory``: the one test that sees permissions, ACLs,
    read-only mounts and pseudo file systems (``/proc``) alike, for root as for anyone."""
    where = "" if directory == p.absolute() else f": its folder {str(directory)!r}"
    probe = directory / f".probe-{secrets.token_hex(4)}{_TMP_MARK}"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600))
    except OSError as exc:
        raise ConfigError(f"{what} {str(p)!r} cannot be written{where}: {exc.strerror}") from None
    try:
        os.unlink(probe)
    except OSError:
        pass


def _check_components(p: Path, base: Path, what: str) -> None:
    limit = _name_max(base)
    for part in p.parts:
        if len(os.fsencode(part)) > limit:
            raise ConfigError(
                f"{what} {str(p)[:60]!r}: the name {part[:20]!r}... is too long "
                f"({len(os.fsencode(part))} bytes; the limit is {limit})"
            )


def _inspect(path: Any, what: str) -> tuple[Path, Path, os.stat_result | None]:
    """The path, its nearest existing ancestor (a folder) and its own status (``None``: absent)."""
    p = _check_name(path, what)
    ancestor = _existing_ancestor(p, what)
    _check_components(p, ancestor, what)
    try:
        return p, ancestor, os.stat(p)
    except FileNotFoundError:
        return p, ancestor, None
    except OSError as exc:
        raise ConfigError(f"{what} {str(p)!r} cannot be used: {exc.strerror}") from None


def check_output_file(path: str | Path, *, what: str = "--out") -> Path:
    """Check that ``path`` can receive a file, before any long work; returns it as a Path.

    Refused, with :class:`ConfigError` naming ``what``, the path and the reason: an empty
    or over-long name, an existing directory or special file (FIFO, device) at ``path``,
    a parent that is a file, a folder that cannot be written.
    """
    p, ancestor, st = _inspect(path, what)
    if st is not None and not stat.S_ISREG(st.st_mode):
        hint = ": give a file name inside it" if stat.S_ISDIR(st.st_mode) else ": omnilpv replaces only regular files"
        raise ConfigError(f"{what} {str(p)!r} is {_kind_of(st.st_mode)}{hint}")
    _check_writable_dir(ancestor, p, what)
    return p


def check_output_dir(path: str | Path, *, what: str = "--out") -> Path:
    """Check that ``path`` is (or can be created as) a writable folder; returns it as a Path.

    Refused like :func:`check_output_file`: an empty or over-long name, an existing file
    or special file at ``path``, a parent that is a file, a folder that cannot be written.
    """
    p, ancestor, st = _inspect(path, what)
    if st is None:
        _check_writable_dir(ancestor, p, what)
        return p
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{what} {str(p)!r} is {_kind_of(st.st_mode)}, not a folder")
    _check_writable_dir(p.absolute(), p, what)
    return p


# -- atomic writes -------------------------------------------------------------------


def _replaceable(path: Path) -> tuple[Path, int | None]:
    """The file a write to ``path`` lands on (a symlink's target), and its mode if it exists.

    Anything but a regular file or nothing is refused: renaming over ``/dev/full`` as root
    would replace the device, over a FIFO the pipe another program reads.
    """
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return target, None
    except NotADirectoryError:
        raise ConfigError(f"cannot write {str(path)!r}: a folder on its path is a file") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(
            f"{str(path)!r} is {_kind_of(st.st_mode)}, not a regular file: omnilpv replaces only "
            "regular files; choose another output path"
        )
    return target, stat.S_IMODE(st.st_mode)


def atomic_write(path: str | Path, writer: Callable[[Path], None]) -> Path:
    """Call ``writer(tmp_path)`` and move the result onto ``path`` in one rename.

    The temporary file lies beside the target and keeps its suffix (writers that pick a
    format by extension still work); it is removed on any exception, Ctrl-C included. A
    new file gets the mode the umask gives (like ``open``); a replaced file keeps its mode.
    """
    path = Path(path)
    target, mode = _replaceable(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}{_TMP_MARK}{target.suffix}")
    try:
        # 0o666 and the umask, as open() would; mkstemp's 0600 made every result private
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666))
        writer(tmp)
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise
    _note_written(target)
    return path


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_json(path: str | Path, data: Any) -> Path:
    """JSON with NaN and infinities written as ``null`` so that every JSON reader opens it."""
    return write_text(path, json.dumps(_finite(data), indent=2) + "\n")


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


# -- transactional output folders ----------------------------------------------------

_ACTIVE: list[OutputFolder] = []
_ACTIVE_LOCK = threading.Lock()


def _note_written(target: Path) -> None:
    with _ACTIVE_LOCK:
        folders = list(_ACTIVE)
    if not folders:
        return
    absolute = Path(os.path.abspath(target))
    for folder in folders:
        folder._record(absolute)


def _pid_alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputFolder:
    """A folder being written by one command; see :func:`output_folder`."""

    def __init__(self, path: Path, command: str) -> None:
        self.path = path
        self.command = command
        self._root = Path(os.path.abspath(path))
        self._written: dict[str, None] = {}
        self._lock = threading.Lock()

    def _record(self, absolute: Path) -> None:
        try:
            rel = absolute.relative_to(self._root)
        except ValueError:
            return
        if rel.parts and rel.parts[0] not in (LOCK_NAME, MANIFEST_NAME):
            with self._lock:
                self._written[rel.as_posix()] = None

    @property
    def files(self) -> list[str]:
        """Files written so far through :func:`atomic_write`, relative to the folder."""
        with self._lock:
            return list(self._written)


@contextmanager
def _lock_folder(folder: Path, command: str, what: str) -> Iterator[None]:
    lock_path = folder / LOCK_NAME
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = json.loads(os.read(fd, 4096) or b"{}")
            except ValueError:
                holder = {}
            os.close(fd)
            pid = holder.get("pid") if isinstance(holder, dict) else None
            who = f"`omnilpv {holder.get('command')}` (PID {pid})" if pid else "another omnilpv process"
            raise ConfigError(
                f"{what} {str(folder)!r} is being written by {who}; wait until it ends or choose another folder"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        # a writer that finished between our open and our flock unlinked that lock file: retry on the new one
        try:
            same = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        # the previous PID (if any) was a process that died holding the folder: its lock is taken over
        os.ftruncate(fd, 0)
        os.write(
            fd,
            json.dumps(
                {"pid": os.getpid(), "host": socket.gethostname(), "command": command, "started_utc": _utc_now()}
            ).encode(),
        )
        yield
    finally:
        try:
            lock_path.unlink(missing_ok=True)
        finally:
            os.close(fd)


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


@contextmanager
def sigterm_unwinds(*, force: bool = False) -> Iterator[None]:
    """SIGTERM raises :class:`KeyboardInterrupt` meanwhile, so that it unwinds like Ctrl-C and
    the same ``finally`` blocks remove temporaries and locks.

    Only in the main thread; without ``force`` only where SIGTERM still has its default action
    (a program that handles SIGTERM itself keeps its handler).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    if not force and previous not in (signal.SIG_DFL, None):
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def _remove_stale_temporaries(folder: Path) -> None:
    for tmp in folder.rglob(f".*{_TMP_MARK}*"):
        try:
            if tmp.is_file() and not tmp.is_symlink():
                tmp.unlink()
        except OSError:
            pass


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


@contextmanager
def output_folder(
    path: str | Path,
    *,
    command: str,
    argv: Sequence[str] | None = None,
    inputs: Mapping[str, str | Path] | None = None,
    compatible: Collection[str] = (),
    resume: bool = False,
    what: str = "--out",
) -> Iterator[OutputFolder]:
    """Write a folder of results as one transaction.

    Before the body runs (so before any long work): the path is checked
    (:func:`check_output_dir`), the folder created, locked (``.omnilpv.lock`` holds the PID;
    a second writer gets a :class:`ConfigError` naming the holder; the lock of a process that
    died is taken over), refused if its ``manifest.json`` says another command wrote it
    (``compatible`` lists commands whose folders this one may write into), cleared of
    temporaries left by a killed writer, and given a manifest with ``complete: false``.
    Files written with :func:`atomic_write` under the folder are recorded. On success,
    files the folder's previous run of the same command wrote and this one did not are
    removed (unless ``resume``: a resumed campaign keeps and lists what its earlier runs
    wrote), and ``manifest.json`` is written last with ``complete: true``; on an error or
    an interruption it says ``complete: false`` and why, and a folder created here and left
    empty is removed again. SIGTERM unwinds like Ctrl-C meanwhile.

    ``inputs`` names the files the results depend on (a config, a spec, a design file):
    the manifest stores their paths and SHA-256.
    """
    folder = check_output_dir(path, what=what)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        with _lock_folder(folder, command, what):
            manifest_path = folder / MANIFEST_NAME
            previous: dict[str, Any] | None = None
            if manifest_path.exists():
                old = read_json(manifest_path, f"{what} {str(folder)!r}: its manifest")
                if not isinstance(old, dict) or old.get("format") != MANIFEST_FORMAT:
                    raise ConfigError(
                        f"{what} {str(folder)!r} holds a {MANIFEST_NAME} that omnilpv did not write; "
                        "choose another folder"
                    )
                if old.get("command") != command and old.get("command") not in compatible:
                    raise ConfigError(
                        f"{what} {str(folder)!r} holds the results of `omnilpv {old.get('command')}`; "
                        f"`omnilpv {command}` needs a folder of its own: choose another {what}"
                    )
                previous = old
            doc: dict[str, Any] = {
                "format": MANIFEST_FORMAT,
                "command": command,
                "argv": list(sys.argv[1:] if argv is None else argv),
                "inputs": {
                    name: {"path": os.path.abspath(p), "sha256": file_sha256(p, f"--{name}")}
                    for name, p in (inputs or {}).items()
                    if p is not None
                },
                "omnilpv_version": __version__,
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "started_utc": _utc_now(),
                "complete": False,
                "files": [],
            }
            _remove_stale_temporaries(folder)
            write_json(manifest_path, doc)
            out = OutputFolder(folder, command)
            if resume:
                for rel in _listed(previous):
                    if (folder / rel).is_file():
                        out._record(Path(os.path.abspath(folder / rel)))
            with _ACTIVE_LOCK:
                _ACTIVE.append(out)
            try:
                with sigterm_unwinds():
                    yield out
            except BaseException as exc:
                doc.update(
                    complete=False,
                    finished_utc=_utc_now(),
                    files=_describe(folder, out.files),
                    error="interrupted" if isinstance(exc, KeyboardInterrupt) else _one_line(exc),
                )
                # what the previous run wrote and this one did not replace yet: the folder mixes the two
                older = [rel for rel in _listed(previous) if rel not in set(out.files)]
                if older:
                    doc["files_of_the_previous_run"] = _describe(folder, older)
                if created and not out.files:
                    manifest_path.unlink(missing_ok=True)
                else:
                    _write_manifest_quietly(manifest_path, doc)
                raise
            finally:
                with _ACTIVE_LOCK:
                    _ACTIVE.remove(out)
            written = set(out.files)
            for rel in _listed(previous):
                if rel not in written:
                    _remove_inside(folder, rel)
            doc.update(complete=True, finished_utc=_utc_now(), files=_describe(folder, out.files))
            write_json(manifest_path, doc)
    except BaseException:
        if created:
            try:
                folder.rmdir()  # only when empty: nothing was written
            except OSError:
                pass
        raise


def _listed(manifest: dict[str, Any] | None) -> list[str]:
    """The relative paths a manifest lists (nothing for none, or for entries that are not paths)."""
    files = (manifest or {}).get("files", [])
    return (
        [f["path"] for f in files if isinstance(f, dict) and isinstance(f.get("path"), str)]
        if isinstance(files, list)
        else []
    )


def _write_manifest_quietly(manifest_path: Path, doc: dict[str, Any]) -> None:
    """The failure that is being reported matters more than a manifest that cannot be written."""
    try:
        write_json(manifest_path, doc)
    except (OSError, ConfigError):
        pass


def _describe(folder: Path, files: list[str]) -> list[dict[str, Any]]:
    described = []
    for rel in sorted(files):
        try:
            size = (folder / rel).stat().st_size
        except OSError:
            continue
        described.append({"path": rel, "bytes": size})
    return described


def _remove_inside(folder: Path, rel: str) -> None:
    """Remove a file an earlier run listed, only if it is a regular file inside ``folder``."""
    candidate = folder / rel
    try:
        if (
            Path(os.path.realpath(candidate)).is_relative_to(os.path.realpath(folder))
            and candidate.is_file()
            and not candidate.is_symlink()
        ):
            candidate.unlink()
    except OSError as exc:
        if exc.errno not in (errno.ENOENT,):
            raise
