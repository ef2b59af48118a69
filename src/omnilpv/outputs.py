"""Output folders that a command owns: it writes only into a folder that is new or that it wrote before.

:func:`output_folder` makes a folder of results one transaction: a lock file with the PID while
it is written, and a ``manifest.json`` listing every file written with its SHA-256. A file counts
as omnilpv's only while its bytes hash to what the manifest recorded (a manifest's claims about
files whose content differs are ignored), and only such files are ever replaced or removed;
anything else in the folder, links included, is left as it is, and a write onto it is refused.
:func:`amend_folder` adds files to a folder another command wrote (``report.html``), and
:func:`check_distinct` refuses an output path that is one of the inputs.
"""

from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import re
import socket
import stat
import sys
import threading
import time
from collections.abc import Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ._version import __version__
from .errors import ConfigError
from .io import (
    add_write_guard,
    check_output_dir,
    file_sha256,
    kind_of,
    read_json,
    remove_write_guard,
    sigterm_unwinds,
    write_json,
)

__all__ = [
    "LOCK_NAME",
    "MANIFEST_NAME",
    "MANIFEST_FORMAT",
    "MAX_FOLDER_ENTRIES",
    "OutputFolder",
    "output_folder",
    "amend_folder",
    "check_folder",
    "check_distinct",
    "content_sha256",
    "same_file",
]

#: Lock file held (``flock``) while a command writes a folder; it holds the writer's PID.
LOCK_NAME = ".omnilpv.lock"
#: Written when a command starts writing a folder (``complete: false``), after every file, and last.
MANIFEST_NAME = "manifest.json"
#: Format of the manifest; ``/1`` manifests (no checksums) prove no file.
MANIFEST_FORMAT = "omnilpv.manifest/2"
_FORMATS = (MANIFEST_FORMAT, "omnilpv.manifest/1")
#: Most entries of an existing output folder looked through (a folder of more is refused).
MAX_FOLDER_ENTRIES = 200_000
# temporaries of omnilpv.io.atomic_write and the probe of check_output_dir: .NAME.8HEX.omnilpv-tmp[SUFFIX]
_TEMPORARY = re.compile(r"^\..*\.[0-9a-f]{8}\.omnilpv-tmp(\.[^/]*)?$|^\.probe-[0-9a-f]{8}\.omnilpv-tmp$")


# -- files and their content -----------------------------------------------------------------


def content_sha256(path: str | Path) -> str | None:
    """SHA-256 of the bytes of the regular file at ``path`` (a link is not followed), or None."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        digest = hashlib.sha256()
        while chunk := os.read(fd, 1 << 20):
            digest.update(chunk)
        return digest.hexdigest()
    except OSError:
        return None
    finally:
        os.close(fd)


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name the same file: the same real path (links resolved), or one file twice (a hard link)."""
    if not a or not b:
        return False
    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        sa, sb = os.stat(a), os.stat(b)
    except (OSError, ValueError):
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def check_distinct(outputs: Mapping[str, Any], inputs: Mapping[str, Any]) -> None:
    """Refuse an output path that is one of the inputs, or another output: ``{"--out": path}``, ``{"--log": path}``.

    Paths are compared after resolving links (and hard links by their inode); ``None`` is skipped.
    The error names both options.
    """
    named = [(k, v) for k, v in outputs.items() if v is not None]
    sources = [(k, v) for k, v in inputs.items() if v is not None]
    for i, (out_name, out) in enumerate(named):
        for in_name, path in sources + named[:i]:
            paths = path if isinstance(path, (list, tuple)) else [path]
            for p in paths:
                if same_file(out, p):
                    raise ConfigError(
                        f"{out_name} {str(out)!r} is the same file as {in_name} {str(p)!r}: "
                        f"omnilpv never writes over its input; choose another {out_name}"
                    )


# -- what an existing folder holds -------------------------------------------------------------


def _listed(manifest: Mapping[str, Any] | None) -> dict[str, str | None]:
    """The relative paths a manifest lists, with the SHA-256 it records for each (None: none recorded)."""
    out: dict[str, str | None] = {}
    for key in ("files", "files_of_the_previous_run"):
        files = (manifest or {}).get(key, [])
        if not isinstance(files, list):
            continue
        for f in files:
            if isinstance(f, dict) and isinstance(f.get("path"), str) and _relative(f["path"]) is not None:
                sha = f.get("sha256")
                out.setdefault(f["path"], sha if isinstance(sha, str) else None)
    return out


def _relative(rel: str) -> str | None:
    """``rel`` if it is a plain relative path inside the folder (no ``..``, not absolute), else None."""
    parts = rel.split("/")
    if not rel or rel.startswith("/") or any(p in ("", ".", "..") for p in parts) or "\x00" in rel:
        return None
    return rel


def _is_ours_manifest(data: Any) -> bool:
    return isinstance(data, dict) and data.get("format") in _FORMATS


def _walk(folder: Path, what: str) -> Iterator[tuple[str, bool]]:
    """``(relative path, is a nested omnilpv folder)`` of every entry below ``folder`` (links not followed)."""
    count = 0
    stack = [(folder, "")]
    while stack:
        here, prefix = stack.pop()
        try:
            entries = list(os.scandir(here))
        except OSError:
            continue
        for entry in entries:
            count += 1
            if count > MAX_FOLDER_ENTRIES:
                raise ConfigError(
                    f"{what} {str(folder)!r} holds more than {MAX_FOLDER_ENTRIES} entries; choose a new folder"
                )
            rel = prefix + entry.name
            if entry.is_dir(follow_symlinks=False):
                nested = Path(entry.path) / MANIFEST_NAME
                if nested.is_file() and not nested.is_symlink():
                    yield rel, True  # another command's folder (a campaign's reruns): its own manifest speaks for it
                else:
                    stack.append((Path(entry.path), rel + "/"))
            else:
                yield rel, False


class _Survey:
    """An existing folder against its manifest: files proven omnilpv's, listed files that changed, the rest."""

    def __init__(self, folder: Path, what: str, manifest: dict[str, Any] | None) -> None:
        self.manifest = manifest
        self.proven: dict[str, str] = {}  # rel -> sha256, recomputed from the file on disk
        self.changed: list[str] = []  # listed, present, and not what the manifest recorded
        self.foreign: list[str] = []  # present, not listed (user files, links, anything else)
        listed = _listed(manifest)
        for rel, nested in _walk(folder, what):
            if nested or (("/" not in rel) and rel in (LOCK_NAME, MANIFEST_NAME)):
                continue
            if _TEMPORARY.match(rel.rpartition("/")[2]):
                continue
            if rel not in listed:
                self.foreign.append(rel)
                continue
            recorded = listed[rel]
            actual = content_sha256(folder / rel)
            if recorded is not None and actual == recorded:
                self.proven[rel] = actual
            else:
                self.changed.append(rel)
        self.foreign.sort()
        self.changed.sort()


def _kinds(folder: Path, names: Sequence[str], most: int = 3) -> str:
    """``Makefile, src (a directory, not a regular file)``: the names, and what each is when not a file."""
    shown = []
    for name in names[:most]:
        try:
            mode = os.lstat(folder / name).st_mode
        except OSError:
            mode = stat.S_IFREG
        shown.append(name if stat.S_ISREG(mode) else f"{name} ({kind_of(mode)}, not a regular file)")
    return ", ".join(shown) + (f" and {len(names) - most} more" if len(names) > most else "")


def _shown(names: Sequence[str], most: int = 3) -> str:
    return ", ".join(names[:most]) + (f" and {len(names) - most} more" if len(names) > most else "")


def _read_manifest(folder: Path, what: str) -> dict[str, Any] | None:
    path = folder / MANIFEST_NAME
    if not path.exists() and not path.is_symlink():
        return None
    if path.is_symlink() or not path.is_file():
        raise ConfigError(
            f"{what} {str(folder)!r} holds a {MANIFEST_NAME} that is not a regular file; choose another folder"
        )
    data = read_json(path, f"{what} {str(folder)!r}: its manifest")
    if not _is_ours_manifest(data):
        raise ConfigError(
            f"{what} {str(folder)!r} holds a {MANIFEST_NAME} that omnilpv did not write; choose another folder"
        )
    return data


def check_folder(
    path: str | Path,
    *,
    command: str,
    compatible: Collection[str] = (),
    resume: bool = False,
    force: bool = False,
    others: str = "keep",
    writes: Collection[str] = (),
    tolerated: Collection[str] = (),
    inputs: Mapping[str, Any] | None = None,
    what: str = "--out",
) -> _Survey | None:
    """Check, before any work, that ``command`` may write into ``path``; :func:`output_folder` checks again under its lock.

    A folder that does not exist, or holds nothing but omnilpv's lock and temporaries, is new. Any
    other folder must hold a manifest omnilpv wrote for ``command`` (or one of ``compatible``); then
    files it lists whose bytes no longer hash to the recorded SHA-256 are refused (they were edited:
    a rerun would replace them), unless ``resume``. Files it does not list are left alone; they are
    refused when ``others="refuse"`` and not ``force``, and always when they bear one of the names
    ``writes`` (the files the command is about to write). ``tolerated`` names files that may lie in
    the folder without counting as other files (what a generated Makefile builds). Returns the survey
    (None for a new folder).
    """
    if inputs:
        check_distinct({what: path}, inputs)
    folder = check_output_dir(path, what=what)
    if not folder.exists():
        return None
    manifest = _read_manifest(folder, what)
    if manifest is None:
        present = []
        with os.scandir(folder) as entries:
            for entry in entries:
                if entry.name != LOCK_NAME and not _TEMPORARY.match(entry.name) and entry.name not in tolerated:
                    present.append(entry.name)
                    if len(present) > 3:
                        break
        if not present:
            return None
        mine = sorted(name for name in writes if os.path.lexists(folder / name))
        if mine:
            raise ConfigError(
                f"{what} {str(folder)!r} holds {_kinds(folder, mine)}, which omnilpv did not write (there is no "
                f"{MANIFEST_NAME}); it is not replaced: move it away or choose another folder"
            )
        if not force:
            hint = ", or pass --force to write beside them" if others == "refuse" else ""
            raise ConfigError(
                f"{what} {str(folder)!r} holds other files, which omnilpv did not write "
                f"({_shown(sorted(present))}); choose a new or empty folder{hint}"
            )
        return _Survey(folder, what, None)
    if manifest.get("command") != command and manifest.get("command") not in compatible:
        raise ConfigError(
            f"{what} {str(folder)!r} holds the results of `omnilpv {manifest.get('command')}`; "
            f"`omnilpv {command}` needs a folder of its own: choose another {what}"
        )
    survey = _Survey(folder, what, manifest)
    if survey.changed and not resume:
        old = manifest.get("format") != MANIFEST_FORMAT
        why = (
            "its manifest, from an older omnilpv, records no checksums"
            if old
            else f"they changed since `omnilpv {manifest.get('command')}` wrote them"
        )
        raise ConfigError(
            f"{what} {str(folder)!r}: {_shown(survey.changed)} cannot be proven omnilpv's ({why}); "
            "they are not replaced: move them away or choose another folder"
        )
    others_present = [rel for rel in survey.foreign if rel not in tolerated]
    clash = sorted(n for n in writes if os.path.lexists(folder / n) and n not in survey.proven)
    if clash:
        raise ConfigError(
            f"{what} {str(folder)!r} holds {_kinds(folder, clash)}, which omnilpv did not write (or which changed "
            "since); "
            "it is not replaced: move it away or choose another folder"
        )
    if others == "refuse" and others_present and not force:
        raise ConfigError(
            f"{what} {str(folder)!r} holds other files ({_shown(others_present)}); choose an empty folder or "
            "pass --force to write beside them"
        )
    if inputs:
        for name, p in inputs.items():
            for q in p if isinstance(p, (list, tuple)) else [p]:
                if q is None:
                    continue
                for rel in survey.proven:
                    if same_file(folder / rel, q):
                        raise ConfigError(
                            f"{name} {str(q)!r} is a file `omnilpv {manifest.get('command')}` wrote into {what} "
                            f"{str(folder)!r}, which this run replaces or removes: copy it out of the folder, "
                            f"or choose another {what}"
                        )
    return survey


# -- the folder being written ------------------------------------------------------------------

_ACTIVE: list[OutputFolder] = []
_ACTIVE_LOCK = threading.Lock()


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class OutputFolder:
    """A folder being written by one command; see :func:`output_folder`."""

    def __init__(self, path: Path, command: str, doc: dict[str, Any], proven: Mapping[str, str], inputs: list) -> None:
        self.path = path
        self.command = command
        self._root = Path(os.path.abspath(path))
        self._real = Path(os.path.realpath(path))
        self._doc = doc
        self._proven = dict(proven)  # files of the earlier run, with the SHA-256 their bytes had on opening
        self._inputs = inputs  # (option, path) pairs that are never written
        self._written: dict[str, str] = {}
        self._lock = threading.RLock()
        self.kept_entries: list[dict[str, Any]] = []  # manifest entries carried over unchanged (amend_folder)

    def _rel(self, target: Path) -> str | None:
        absolute = Path(os.path.abspath(target))
        try:
            rel = absolute.relative_to(self._root)
        except ValueError:
            return None
        return rel.as_posix() if rel.parts else None

    def check(self, target: Path) -> None:
        """Refuse a write onto anything in the folder but a file omnilpv wrote (hash proven) or nothing."""
        rel = self._rel(target)
        if rel is None:
            return
        shown = f"{str(self.path)!r}: {rel}"
        if rel in (LOCK_NAME, MANIFEST_NAME):
            raise ConfigError(f"{shown} is the folder's own {rel}; choose another file name")
        parent = os.path.realpath(Path(self._root, rel).parent)
        if not Path(parent).is_relative_to(self._real):
            raise ConfigError(f"{shown}: a link inside the folder leads out of it; nothing is written through it")
        for name, p in self._inputs:
            if same_file(target, p):
                raise ConfigError(f"{shown} is the input {name} {str(p)!r}; omnilpv never writes over its input")
        try:
            st = os.lstat(target)
        except FileNotFoundError:
            return
        if stat.S_ISLNK(st.st_mode):
            raise ConfigError(f"{shown} is a symbolic link that omnilpv did not make; it is not replaced")
        with self._lock:
            expected = self._written.get(rel) or self._proven.get(rel)
        if expected is None or content_sha256(target) != expected:
            raise ConfigError(
                f"{shown} exists and omnilpv did not write it (or it changed since); it is not replaced: "
                "move it away or choose another folder"
            )

    def record(self, target: Path, sha256: str) -> None:
        rel = self._rel(target)
        if rel is None or rel in (LOCK_NAME, MANIFEST_NAME):
            return
        with self._lock:
            self._written[rel] = sha256
            # listed at once: a run killed now leaves a manifest that still proves every file it wrote
            self._doc["files"] = _describe(self.path, {**self._proven, **self._written}) + self.kept_entries
            _write_manifest_quietly(self.path / MANIFEST_NAME, self._doc)

    def covers(self, target: Path) -> bool:
        return self._rel(target) is not None

    @property
    def files(self) -> list[str]:
        """Files written so far through :func:`omnilpv.io.atomic_write`, relative to the folder."""
        with self._lock:
            return list(self._written)

    def keep(self, rel: str) -> None:
        """Count a proven file of the earlier run as written by this one (a resumed campaign's chunks)."""
        with self._lock:
            if rel in self._proven:
                self._written[rel] = self._proven[rel]


class _Guard:
    """The write guard of :mod:`omnilpv.io`: every atomic write consults the folders being written."""

    @staticmethod
    def folders(target: Path) -> list[OutputFolder]:
        with _ACTIVE_LOCK:
            return [f for f in _ACTIVE if f.covers(target)]

    def check(self, target: Path) -> None:
        for folder in self.folders(target):
            folder.check(target)

    def written(self, target: Path, sha256: str) -> None:
        for folder in self.folders(target):
            folder.record(target, sha256)

    def wants_digest(self, target: Path) -> bool:
        return bool(self.folders(target))


_GUARD = _Guard()


@contextmanager
def _activate(out: OutputFolder) -> Iterator[None]:
    with _ACTIVE_LOCK:
        first = not _ACTIVE
        _ACTIVE.append(out)
    if first:
        add_write_guard(_GUARD)
    try:
        yield
    finally:
        with _ACTIVE_LOCK:
            _ACTIVE.remove(out)
            last = not _ACTIVE
        if last:
            remove_write_guard(_GUARD)


def _joined(folder: Path, command: str, compatible: Collection[str], what: str) -> OutputFolder | None:
    """The folder this process is writing already at ``folder`` (the CLI's, when the API writes into it)."""
    real = Path(os.path.realpath(folder))
    with _ACTIVE_LOCK:
        for f in _ACTIVE:
            if f._real == real:
                if f.command != command and f.command not in compatible:
                    raise ConfigError(f"{what} {str(folder)!r} is being written by `omnilpv {f.command}`")
                return f
    return None


@contextmanager
def _lock_folder(folder: Path, command: str, what: str) -> Iterator[None]:
    lock_path = folder / LOCK_NAME
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o666)
        except OSError as exc:
            raise ConfigError(
                f"{what} {str(folder)!r}: its lock {LOCK_NAME} cannot be opened: {exc.strerror}"
            ) from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise ConfigError(
                    f"{what} {str(folder)!r}: its {LOCK_NAME} is not a regular file; choose another folder"
                )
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


def _remove_stale_temporaries(folder: Path) -> None:
    for rel, nested in _walk(folder, "folder"):
        name = rel.rpartition("/")[2]
        if nested or not _TEMPORARY.match(name):
            continue
        tmp = folder / rel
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
    inputs: Mapping[str, str | Path | None] | None = None,
    compatible: Collection[str] = (),
    resume: bool = False,
    force: bool = False,
    others: str = "keep",
    writes: Collection[str] = (),
    tolerated: Collection[str] = (),
    what: str = "--out",
    join: bool = False,
) -> Iterator[OutputFolder]:
    """Write a folder of results as one transaction, into a folder that is new or that ``command`` wrote.

    Before the body runs (so before any long work): the path and folder are checked
    (:func:`check_folder`, whose options these are), the folder created, locked (``.omnilpv.lock``
    holds the PID; a second writer gets a :class:`ConfigError` naming the holder; the lock of a
    process that died is taken over), cleared of temporaries left by a killed writer, checked again
    under the lock, and given a manifest with ``complete: false``. Every file written with
    :func:`omnilpv.io.atomic_write` under the folder is first checked (only a file this command
    proved its own, or nothing, is replaced; never a link, never an input) and then listed in the
    manifest with its SHA-256. On success, files of the earlier run that this one did not write are
    removed if their bytes still hash to what was recorded (unless ``resume``: a resumed campaign
    keeps and lists them), and ``manifest.json`` is written last with ``complete: true``; on an
    error or an interruption it says ``complete: false`` and why, and a folder created here and
    left empty is removed again. SIGTERM unwinds like Ctrl-C meanwhile. With ``join``, a folder this
    process writes already for the same command is joined (the API writing into the CLI's folder);
    without, it is refused like any other writer's.

    ``inputs`` names the files the results depend on (a config, a spec, a design file): the
    manifest stores their paths and SHA-256, and none of them is ever written.
    """
    given = {name: p for name, p in (inputs or {}).items() if p is not None}
    joined = _joined(Path(path), command, compatible, what) if join and os.path.isdir(path) else None
    if joined is not None:
        yield joined
        return
    options = dict(
        command=command,
        compatible=compatible,
        resume=resume,
        force=force,
        others=others,
        writes=writes,
        tolerated=tolerated,
        inputs={f"--{name}" if not name.startswith("-") else name: p for name, p in given.items()},
        what=what,
    )
    check_folder(path, **options)  # type: ignore[arg-type]
    folder = Path(path)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    try:
        with _lock_folder(folder, command, what):
            _remove_stale_temporaries(folder)
            survey = check_folder(folder, **options)  # type: ignore[arg-type]  # again, now that no one else writes
            proven = survey.proven if survey is not None else {}
            doc: dict[str, Any] = {
                "format": MANIFEST_FORMAT,
                "command": command,
                "argv": list(sys.argv[1:] if argv is None else argv),
                "inputs": {
                    name.lstrip("-"): {"path": os.path.abspath(p), "sha256": file_sha256(p, f"--{name.lstrip('-')}")}
                    for name, p in given.items()
                },
                "omnilpv_version": __version__,
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "started_utc": _utc_now(),
                "complete": False,
                "files": _describe(folder, proven),
            }
            write_json(folder / MANIFEST_NAME, doc, guard=False)
            pairs = [(f"--{n.lstrip('-')}", p) for n, p in given.items()]
            out = OutputFolder(folder, command, doc, proven, pairs)
            if resume:
                for rel in proven:
                    out.keep(rel)
            try:
                with _activate(out), sigterm_unwinds():
                    yield out
            except BaseException as exc:
                written = {rel: out._written[rel] for rel in out.files}
                doc.update(
                    complete=False,
                    finished_utc=_utc_now(),
                    files=_describe(folder, written),
                    error="interrupted" if isinstance(exc, KeyboardInterrupt) else _one_line(exc),
                )
                # what the earlier run wrote and this one did not replace yet: the folder mixes the two
                older = {rel: sha for rel, sha in proven.items() if rel not in written}
                if older:
                    doc["files_of_the_previous_run"] = _describe(folder, older)
                if created and not written:
                    (folder / MANIFEST_NAME).unlink(missing_ok=True)
                else:
                    _write_manifest_quietly(folder / MANIFEST_NAME, doc)
                raise
            written = {rel: out._written[rel] for rel in out.files}
            for rel, sha in proven.items():
                if rel not in written:
                    _remove_proven(folder, rel, sha)
            doc.update(complete=True, finished_utc=_utc_now(), files=_describe(folder, written))
            doc.pop("files_of_the_previous_run", None)
            write_json(folder / MANIFEST_NAME, doc, guard=False)
    except BaseException:
        if created:
            try:
                folder.rmdir()  # only when empty: nothing was written
            except OSError:
                pass
        raise


@contextmanager
def amend_folder(path: str | Path, *, command: str, what: str = "--out") -> Iterator[OutputFolder | None]:
    """Add files to a folder omnilpv wrote (``report.html`` beside a run's results): they join its manifest.

    A folder without a current manifest is not amended (the body runs, nothing is recorded: the
    caller checks its own target). Otherwise the folder is locked and its files proven as for
    :func:`output_folder`; files written meanwhile are checked the same way, and on success the
    manifest lists them beside the earlier files, with an ``amended`` entry naming ``command``.
    """
    folder = Path(path)
    try:
        manifest = _read_manifest(folder, what) if folder.is_dir() else None
    except ConfigError:
        manifest = None
    if manifest is None or manifest.get("format") != MANIFEST_FORMAT:
        yield None
        return
    with _lock_folder(folder, command, what):
        manifest = _read_manifest(folder, what) or {}
        survey = _Survey(folder, what, manifest)
        doc = dict(manifest)
        out = OutputFolder(folder, command, doc, survey.proven, [])
        for rel in survey.proven:
            out.keep(rel)
        # a file edited since it was written stays listed as it was: a later run still names it
        changed = set(survey.changed)
        out.kept_entries = [f for f in manifest.get("files", []) if isinstance(f, dict) and f.get("path") in changed]
        with _activate(out):
            yield out
        doc["files"] = _describe(folder, {rel: out._written[rel] for rel in out.files}) + out.kept_entries
        doc.setdefault("amended", [])
        if isinstance(doc["amended"], list):
            new = sorted(set(out.files) - set(survey.proven))
            doc["amended"].append({"command": command, "utc": _utc_now(), "files": new})
        write_json(folder / MANIFEST_NAME, doc, guard=False)


def _write_manifest_quietly(manifest_path: Path, doc: dict[str, Any]) -> None:
    """The failure that is being reported matters more than a manifest that cannot be written."""
    try:
        write_json(manifest_path, doc, guard=False)
    except (OSError, ConfigError):
        pass


def _describe(folder: Path, files: Mapping[str, str]) -> list[dict[str, Any]]:
    described = []
    for rel in sorted(files):
        try:
            size = os.lstat(folder / rel).st_size
        except OSError:
            continue
        described.append({"path": rel, "bytes": size, "sha256": files[rel]})
    return described


def _remove_proven(folder: Path, rel: str, sha256: str) -> None:
    """Remove a file of the earlier run: only a regular file inside ``folder`` whose bytes still hash to ``sha256``."""
    candidate = folder / rel
    try:
        if (
            Path(os.path.realpath(candidate.parent)).is_relative_to(os.path.realpath(folder))
            and not candidate.is_symlink()
            and content_sha256(candidate) == sha256
        ):
            candidate.unlink()
    except OSError as exc:
        if exc.errno not in (errno.ENOENT,):
            raise
