"""What an output folder holds, told apart by content, not by the command that wrote it.
The report is generic: a folder is a set of files, and each file is read for what it
is. A JSON file in the ``omnilpv.design/1`` format is a design; one with an ellipsoid
``X`` and ``semi_axes`` a certified set; any other JSON a set of results (metrics,
summaries). A CSV with columns ``t, x, y`` is a trajectory; one whose first column is
time a time series; any other a table. PNG, SVG and GIF files are figures; ``spec.json``
beside ``runs/chunk-*.parquet`` is a robustness campaign. So the folders of commands
written later (validation, fault studies, code export) are reported without a change
here, as long as they write these kinds of file. A folder is untrusted: a symbolic link
is listed, never followed; a JSON file nested too deeply or holding a number beyond a
double's range is listed with one line saying so, never parsed into the page.
"""

from __future__ import annotations

import csv
import json
import math
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = ["Entry", "FolderContents", "scan_folder", "parse_json", "TIME_COLUMNS", "MAX_JSON_DEPTH"]

#: Names of a first column that make a CSV a time series.
TIME_COLUMNS = ("t", "time", "t_s", "time_s")
_TRAJECTORY_COLUMNS = {"t", "x", "y"}
_FIGURES = {".png": "png", ".svg": "svg", ".gif": "gif"}
_MAX_JSON_BYTES = 20_000_000  # results files are small; a larger JSON is listed, not parsed
_MAX_DEPTH = 4  # campaign reruns live at reruns/run-NNNNNN/: two levels; a little slack
#: Nesting of a JSON file the report shows (omnilpv's own files nest at most 6 levels).
MAX_JSON_DEPTH = 64
_DOUBLE_MAX = 1.7976931348623157e308


@dataclass(frozen=True)
class Entry:
    """One file of the folder: its path, its path relative to the folder, what it is, and its size."""

    path: Path
    rel: str
    kind: str
    size: int
    data: Any = field(default=None, compare=False, repr=False)
    """Parsed JSON for JSON kinds; the CSV header for CSV kinds."""
    note: str = ""


@dataclass(frozen=True)
class FolderContents:
    """The files of an output folder grouped by kind (each list sorted by relative path)."""

    root: Path
    entries: tuple[Entry, ...]
    campaign: bool

    def of(self, *kinds: str) -> list[Entry]:
        return [e for e in self.entries if e.kind in kinds]


def _read_header(path: Path) -> list[str] | None:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            return next(csv.reader(fh), None)
    except (OSError, UnicodeDecodeError, csv.Error):
        return None


class _Refused(ValueError):
    """A JSON text the report does not show (its message is the file's one line in the report)."""


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Refused(f"a number beyond the range of a double ({text[:24]})")
    return value


def _int(text: str) -> int | float:
    value = int(text)  # Python refuses integers of more than 4300 digits (ValueError)
    if abs(value) > _DOUBLE_MAX:
        raise _Refused(f"an integer beyond the range of a double ({len(text)} digits)")
    return value


def _constant(name: str) -> float:
    raise _Refused(f"{name}, which is not JSON")


def _too_deep(data: Any, limit: int) -> bool:
    """Whether ``data`` nests more than ``limit`` levels (iteratively: no recursion on a hostile file)."""
    todo = [(data, 1)]
    while todo:
        value, depth = todo.pop()
        if isinstance(value, (dict, list)):
            if depth > limit:
                return True
            todo.extend((v, depth + 1) for v in (value.values() if isinstance(value, dict) else value))
    return False


def parse_json(text: str) -> tuple[Any, str]:
    """A JSON text as data, or ``(None, why not)``: deeper than :data:`MAX_JSON_DEPTH`, a number beyond a double's
    range, NaN or Infinity, or not JSON. Every number in the data is a finite double (or an integer within range)."""
    try:
        data = json.loads(text, parse_float=_float, parse_int=_int, parse_constant=_constant)
    except _Refused as exc:
        return None, f"not shown: it holds {exc}"
    except RecursionError:
        return None, f"not shown: nested deeper than {MAX_JSON_DEPTH} levels"
    except ValueError as exc:
        return None, f"unreadable JSON ({type(exc).__name__}: {str(exc)[:120]})"
    if _too_deep(data, MAX_JSON_DEPTH):
        return None, f"not shown: nested deeper than {MAX_JSON_DEPTH} levels"
    return data, ""


def _classify_json(path: Path, size: int) -> tuple[str, Any, str]:
    if size > _MAX_JSON_BYTES:
        return "other", None, f"JSON over {_MAX_JSON_BYTES // 1_000_000} MB: not parsed"
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return "other", None, f"unreadable JSON ({type(exc).__name__})"
    data, note = parse_json(text)
    if note:
        return "other", None, note
    if isinstance(data, dict) and str(data.get("format", "")).startswith("omnilpv.design/"):
        return "design", data, ""
    if isinstance(data, dict) and {"X", "semi_axes"} <= set(data):
        return "certified_set", data, ""
    return "json", data, ""


def _classify(path: Path, rel: str, size: int, campaign: bool) -> Entry:
    suffix = path.suffix.lower()
    if suffix in _FIGURES:
        return Entry(path, rel, _FIGURES[suffix], size)
    if suffix == ".json":
        if campaign and rel == "spec.json":
            kind, data, note = _classify_json(path, size)
            return Entry(path, rel, "campaign_spec" if kind == "json" else kind, size, data, note)
        kind, data, note = _classify_json(path, size)
        return Entry(path, rel, kind, size, data, note)
    if suffix == ".csv":
        header = _read_header(path)
        if header is None:
            return Entry(path, rel, "other", size, note="unreadable CSV")
        if _TRAJECTORY_COLUMNS <= set(header):
            return Entry(path, rel, "trajectory", size, header)
        if header and header[0].strip().lower() in TIME_COLUMNS:
            return Entry(path, rel, "timeseries", size, header)
        return Entry(path, rel, "table", size, header)
    if suffix in (".md", ".txt", ".toml"):
        return Entry(path, rel, "markdown" if suffix == ".md" else "text", size)
    if suffix == ".parquet" and campaign and rel.startswith("runs/"):
        return Entry(path, rel, "campaign_runs", size)
    return Entry(path, rel, "other", size)


def _link_note(path: Path, root: Path) -> str:
    try:
        target = os.readlink(path)
        inside = path.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a loop of links
        return "symbolic link that cannot be resolved: not followed"
    where = "inside the folder" if inside else "outside the folder"
    return f"symbolic link to {target!r} ({where}): not followed"


def _kind_note(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a named pipe, not a file: not read"
    if stat.S_ISSOCK(mode):
        return "a socket, not a file: not read"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device, not a file: not read"
    return "not a regular file: not read"


def scan_folder(folder: str | Path, *, exclude: tuple[Path, ...] = ()) -> FolderContents:
    """Every regular file under ``folder`` (HTML reports left out), classified; links and special files listed.

    A symbolic link (to a file or a folder, inside or outside ``folder``) is listed with
    where it points and never followed; a named pipe, a socket or a device is listed and
    never opened.

    Raises
    ------
    ConfigError
        When ``folder`` is not a readable directory.
    """
    root = Path(folder)
    if not root.is_dir():
        raise ConfigError(f"report: {str(root)!r} is not a folder (give an output folder written by omnilpv)")
    excluded = {p.resolve() for p in exclude}
    campaign = (root / "spec.json").is_file() and (root / "runs").is_dir()
    found: list[tuple[str, Path, int]] = []
    listed: list[Entry] = []
    try:
        for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
            depth = len(Path(dirpath).relative_to(root).parts)
            for d in dirnames:
                path = Path(dirpath) / d
                if path.is_symlink() and not d.startswith("."):
                    rel = path.relative_to(root).as_posix()
                    listed.append(Entry(path, rel, "link", 0, note=_link_note(path, root)))
            dirnames[:] = sorted(
                d
                for d in dirnames
                if not d.startswith(".") and depth < _MAX_DEPTH and not (Path(dirpath) / d).is_symlink()
            )
            for name in filenames:
                path = Path(dirpath) / name
                # temporaries of atomic writes start with a dot: not reported
                if name.startswith("."):
                    continue
                rel = path.relative_to(root).as_posix()
                st = path.lstat()
                if stat.S_ISLNK(st.st_mode):
                    listed.append(Entry(path, rel, "link", 0, note=_link_note(path, root)))
                    continue
                if not stat.S_ISREG(st.st_mode):
                    listed.append(Entry(path, rel, "special", 0, note=_kind_note(st.st_mode)))
                    continue
                if path.suffix.lower() in (".html", ".htm") or path.resolve() in excluded:
                    continue
                found.append((rel, path, st.st_size))
    except OSError as exc:
        raise ConfigError(f"report: cannot read folder {str(root)!r}: {exc.strerror or exc}") from None
    found.sort(key=lambda item: (item[0].count("/"), item[0]))
    entries = [_classify(path, rel, size, campaign) for rel, path, size in found]
    entries += sorted(listed, key=lambda e: (e.rel.count("/"), e.rel))
    return FolderContents(root, tuple(entries), campaign)
