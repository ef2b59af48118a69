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
:func:`check_output_dir` check an output path before long work starts; the folders a
command owns (lock, manifest, checksums) are :mod:`omnilpv.outputs`.
"""

from __future__ import annotations

import csv
import hashlib
import io as _io
import json
import os
import secrets
import signal
import stat
import sys
import threading
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = [
    "MAX_INPUT_BYTES",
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
    "add_write_guard",
    "kind_of",
    "remove_write_guard",
    "sigterm_unwinds",
    "interrupts_not_lost",
    "raise_if_interrupted",
]

#: Largest input file read [bytes]: far above any experiment, spec, design file or trajectory CSV.
MAX_INPUT_BYTES = 64 * 2**20
_TMP_MARK = ".omnilpv-tmp"


# -- reading -------------------------------------------------------------------------


def kind_of(mode: int) -> str:
    """What a file of mode ``mode`` is, in words: ``a file``, ``a directory``, ``a FIFO``, ..."""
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
            raise error(f"{what} {shown} is {kind_of(st.st_mode)}, not a file")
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
            f"{what} {str(p)!r} is inside {str(ancestor)!r}, which is {kind_of(st.st_mode)}, not a folder"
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
        raise ConfigError(f"{what} {str(p)!r} is {kind_of(st.st_mode)}{hint}")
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
        raise ConfigError(f"{what} {str(p)!r} is {kind_of(st.st_mode)}, not a folder")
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
            f"{str(path)!r} is {kind_of(st.st_mode)}, not a regular file: omnilpv replaces only "
            "regular files; choose another output path"
        )
    return target, stat.S_IMODE(st.st_mode)


def atomic_write(path: str | Path, writer: Callable[[Path], object], *, guard: bool = True) -> Path:
    """Call ``writer(tmp_path)`` and move the result onto ``path`` in one rename.

    The temporary file lies beside the target and keeps its suffix (writers that pick a
    format by extension still work); it is removed on any exception, Ctrl-C included. A
    new file gets the mode the umask gives (like ``open``); a replaced file keeps its mode.
    Inside an output folder being written (:func:`omnilpv.outputs.output_folder`) the folder
    may refuse the write first, and records the file's SHA-256 after it (``guard=False``: the
    folder's own manifest).
    """
    path = Path(path)
    with _GUARDS_LOCK:
        guards = list(_GUARDS) if guard else []
    for g in guards:
        g.check(path)
    target, mode = _replaceable(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}{_TMP_MARK}{target.suffix}")
    try:
        # 0o666 and the umask, as open() would; mkstemp's 0600 made every result private
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666))
        writer(tmp)
        if mode is not None:
            os.chmod(tmp, mode)
        watching = [g for g in guards if g.wants_digest(path)]
        digest = _sha256_of_file(tmp) if watching else ""
        os.replace(tmp, target)
    except BaseException:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise
    for g in watching:
        g.written(path, digest)
    return path


def _sha256_of_file(path: Path) -> str:
    with open(path, "rb") as stream:
        return hashlib.file_digest(stream, "sha256").hexdigest()


def write_text(path: str | Path, text: str, *, guard: bool = True) -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"), guard=guard)


def write_json(path: str | Path, data: Any, *, guard: bool = True) -> Path:
    """JSON with NaN and infinities written as ``null`` so that every JSON reader opens it."""
    return write_text(path, json.dumps(_finite(data), indent=2) + "\n", guard=guard)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


# -- the guard of output folders ---------------------------------------------------------

_GUARDS: list[Any] = []
_GUARDS_LOCK = threading.Lock()


def add_write_guard(guard: Any) -> None:
    """Have :func:`atomic_write` consult ``guard`` (:mod:`omnilpv.outputs` registers the folders it writes).

    ``guard.check(path)`` runs before a write and may refuse it by raising; ``guard.wants_digest(path)``
    says whether ``guard.written(path, sha256)`` wants the SHA-256 of the bytes written, after the rename.
    """
    with _GUARDS_LOCK:
        _GUARDS.append(guard)


def remove_write_guard(guard: Any) -> None:
    with _GUARDS_LOCK:
        if guard in _GUARDS:
            _GUARDS.remove(guard)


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
        with interrupts_not_lost():
            yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


#: Set when a KeyboardInterrupt was raised where Python could only report it and go on (a callback from C, such
#: as numba's object cache): :func:`raise_if_interrupted` raises it again at the next checkpoint.
_LOST_INTERRUPT = threading.Event()
#: How many :func:`interrupts_not_lost` contexts are open (the outermost one holds the hook).
_KEEPERS = [0]


@contextmanager
def interrupts_not_lost() -> Iterator[None]:
    """Meanwhile an interrupt that lands in a callback from C, where Python prints "Exception ignored" with its
    traceback and carries on, is kept silently instead: :func:`raise_if_interrupted` raises it at the next
    checkpoint, and the outermost context on leaving, if none did. Nested contexts share the outermost's."""
    if _KEEPERS[0]:
        _KEEPERS[0] += 1
        try:
            yield
        finally:
            _KEEPERS[0] -= 1
        return
    _LOST_INTERRUPT.clear()
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _LOST_INTERRUPT.set()
            return
        previous(unraisable)

    sys.unraisablehook = hook
    _KEEPERS[0] = 1
    try:
        yield
    finally:
        _KEEPERS[0] = 0
        sys.unraisablehook = previous
        kept = _LOST_INTERRUPT.is_set()
        _LOST_INTERRUPT.clear()
    if kept:  # after the last checkpoint: not lost, but raised here (the work it interrupted is done)
        raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise the :class:`KeyboardInterrupt` that a callback from C swallowed (:func:`interrupts_not_lost`), once."""
    if _LOST_INTERRUPT.is_set():
        _LOST_INTERRUPT.clear()
        raise KeyboardInterrupt
