"""What an output folder holds, told apart by content, not by the command that wrote it.

The report is generic: a folder is a set of files, and each file is read for what it
is. A JSON file in the ``omnilpv.design/1`` format is a design; one with an ellipsoid
``X`` and ``semi_axes`` a certified set; any other JSON a set of results (metrics,
summaries). A CSV with columns ``t, x, y`` is a trajectory; one whose first column is
time a time series; any other a table. PNG, SVG and GIF files are figures; ``spec.json``
beside ``runs/chunk-*.parquet`` is a robustness campaign. So the folders of commands
written later (validation, fault studies, code export) are reported without a change
here, as long as they write these kinds of file.
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = ["Entry", "FolderContents", "scan_folder", "TIME_COLUMNS"]

#: Names of a first column that make a CSV a time series.
TIME_COLUMNS = ("t", "time", "t_s", "time_s")
_TRAJECTORY_COLUMNS = {"t", "x", "y"}
_FIGURES = {".png": "png", ".svg": "svg", ".gif": "gif"}
_MAX_JSON_BYTES = 20_000_000  # results files are small; a larger JSON is listed, not parsed
_MAX_DEPTH = 4  # campaign reruns live at reruns/run-NNNNNN/: two levels; a little slack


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


def _classify_json(path: Path, size: int) -> tuple[str, Any, str]:
    if size > _MAX_JSON_BYTES:
        return "other", None, f"JSON over {_MAX_JSON_BYTES // 1_000_000} MB: not parsed"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return "other", None, f"unreadable JSON ({type(exc).__name__})"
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


def scan_folder(folder: str | Path, *, exclude: tuple[Path, ...] = ()) -> FolderContents:
    """Every regular file under ``folder`` (symbolic links and HTML reports left out), classified.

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
    try:
        for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
            depth = len(Path(dirpath).relative_to(root).parts)
            dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and depth < _MAX_DEPTH)
            for name in filenames:
                path = Path(dirpath) / name
                # temporaries of atomic writes start with a dot; a link may point anywhere: neither is reported
                if name.startswith(".") or path.is_symlink() or not path.is_file():
                    continue
                if path.suffix.lower() in (".html", ".htm") or path.resolve() in excluded:
                    continue
                found.append((path.relative_to(root).as_posix(), path, path.stat().st_size))
    except OSError as exc:
        raise ConfigError(f"report: cannot read folder {str(root)!r}: {exc.strerror or exc}") from None
    found.sort(key=lambda item: (item[0].count("/"), item[0]))
    entries = tuple(_classify(path, rel, size, campaign) for rel, path, size in found)
    return FolderContents(root, entries, campaign)
