"""A campaign folder: its checked ``spec.json``, the chunks under ``runs/`` and the quarantine of what is not one.
``spec.json`` stores the spec, the SHA-256 of every file the rows depend on and of the design, and
a checksum of itself; every chunk carries the campaign's key in its Parquet metadata, so a chunk
that is truncated, empty, unreadable, of another campaign or not a chunk at all is moved to
``quarantine/``, reported, and computed again. Chunks are written atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

from ...control.design import Design
from ...errors import ConfigError
from ...io import atomic_write, file_sha256, read_json
from .spec import CampaignSpec, chunk_runs

__all__ = [
    "CAMPAIGN_FORMAT",
    "CHUNK_NAME",
    "write_chunk",
    "chunk_problem",
    "quarantine",
    "done_chunks",
    "checksum",
    "campaign_key",
    "read_campaign_folder",
    "check_inputs",
    "current_inputs",
    "stored_design",
    "load_results",
]

#: ``format`` of the spec.json this version writes (and the only one it resumes).
#: Bumped when a chunk's columns change (3: the fault-tolerant runs' ``det_isolated``), so that a folder's chunks
#: always share one schema: an older folder is refused on resume, with what to do.
CAMPAIGN_FORMAT = "omnilpv-campaign-3"


#: Key of the campaign's identity in every chunk's Parquet metadata.
_CHUNK_KEY = b"omnilpv_campaign"


CHUNK_NAME = re.compile(r"chunk-(\d{5})\.parquet")


def write_chunk(out: Path, chunk: int, rows: list[dict[str, Any]], key: str) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows).replace_schema_metadata({_CHUNK_KEY: key.encode()})
    return atomic_write(out / "runs" / f"chunk-{chunk:05d}.parquet", lambda p: pq.write_table(table, p))


def chunk_problem(path: Path, spec: CampaignSpec, key: str) -> str | None:
    """Why ``runs/<path>`` is not a finished chunk of this campaign, or None when it is one."""
    import pyarrow.parquet as pq

    match = CHUNK_NAME.fullmatch(path.name)
    if path.is_symlink() or not path.is_file():
        return "not a regular file"
    if match is None:
        return "not a chunk of a campaign (chunks are named chunk-NNNNN.parquet)"
    chunk = int(match.group(1))
    if chunk >= spec.n_chunks:
        return f"chunk {chunk} is beyond this campaign's {spec.n_chunks} chunks"
    if path.stat().st_size == 0:
        return "empty (zero bytes)"
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow raises several types for a damaged file
        return f"unreadable ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
    if (table.schema.metadata or {}).get(_CHUNK_KEY) != key.encode():
        return "written for another spec, input file or design (its campaign key differs)"
    expected = list(chunk_runs(spec, chunk))
    if "run" not in table.column_names or table.column("run").to_pylist() != expected:
        return f"does not hold runs {expected[0]}..{expected[-1]} once each"
    return None


def quarantine(out: Path, spec: CampaignSpec, key: str) -> list[dict[str, str]]:
    """Move everything under ``runs/`` that is not a finished chunk of this campaign to ``quarantine/``."""
    moved = []
    for path in sorted((out / "runs").iterdir()):
        if path.name.startswith(".chunk-") and not path.is_symlink() and path.is_file():
            path.unlink(missing_ok=True)  # the temporary file of a chunk killed while being written
            continue
        reason = chunk_problem(path, spec, key)
        if reason is None:
            continue
        (out / "quarantine").mkdir(exist_ok=True)
        target = out / "quarantine" / path.name
        n = 0
        while target.exists() or target.is_symlink():
            n += 1
            target = out / "quarantine" / f"{path.name}.{n}"
        os.replace(path, target)
        moved.append({"file": f"runs/{path.name}", "moved_to": f"quarantine/{target.name}", "reason": reason})
    return moved


def done_chunks(out: Path) -> set[int]:
    """Chunks whose files are in ``runs/`` (checked by :func:`quarantine` first)."""
    return {int(m.group(1)) for p in (out / "runs").iterdir() if (m := CHUNK_NAME.fullmatch(p.name))}


def checksum(doc: Any) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=list).encode()).hexdigest()


def campaign_key(identity: dict[str, Any], inputs: dict[str, dict[str, str]], design_sha256: str) -> str:
    """What every row of the campaign depends on, in one hash (stored in each chunk)."""
    return checksum(
        {"identity": identity, "inputs": {k: v["sha256"] for k, v in inputs.items()}, "design_sha256": design_sha256}
    )


def read_campaign_folder(out_dir: str | Path) -> dict[str, Any]:
    """``spec.json`` of a campaign folder, checked: written by this omnilpv version and not edited since.

    Raises :class:`ConfigError` (what is wrong and what to do) for a folder that is not a
    campaign, a damaged or hand-edited ``spec.json``, or one of an older format.
    """
    out = Path(out_dir)
    path = out / "spec.json"
    if not path.exists():
        raise ConfigError(f"{str(out)!r} is not a campaign folder (no spec.json)")
    doc = read_json(path, "campaign folder's spec.json")
    where = f"{str(path)!r}"
    if not isinstance(doc, dict) or "format" not in doc:
        raise ConfigError(
            f"{where} is not the spec.json of a campaign of this omnilpv version (no format); "
            "its rows cannot be checked: start the campaign in a new --out folder"
        )
    if doc.get("format") != CAMPAIGN_FORMAT:
        raise ConfigError(
            f"{where} has format {doc.get('format')!r}, this omnilpv reads {CAMPAIGN_FORMAT!r}: "
            "start the campaign in a new --out folder"
        )
    if doc.get("checksum") != checksum({k: v for k, v in doc.items() if k != "checksum"}):
        raise ConfigError(
            f"{where} was edited or damaged (its checksum does not match its content): the rows "
            "of this folder can no longer be tied to a spec; restore it or use a new --out folder"
        )
    for name in ("spec", "identity", "inputs", "design_sha256", "key"):
        if name not in doc:
            raise ConfigError(f"{where} lacks {name!r}: start the campaign in a new --out folder")
    return doc


def check_inputs(stored: dict[str, dict[str, str]], current: dict[str, dict[str, str]], out: Path) -> None:
    """Each file the rows depend on must have the content it had when the campaign started."""
    for name in sorted(set(stored) | set(current)):
        before, now = stored.get(name), current.get(name)
        if before is None or now is None or before.get("sha256") != now["sha256"]:
            path = (now or before or {}).get("path")
            raise ConfigError(
                f"campaign in {str(out)!r}: {name} {path!r} changed since the campaign started (its SHA-256 "
                "differs): resuming would mix rows of two inputs"
                + (" (two designs)" if name == "design_file" else "")
                + "; restore the file, or start afresh in a new --out folder"
            )


def current_inputs(stored: dict[str, Any], out: Path) -> dict[str, dict[str, str]]:
    """The stored inputs' files hashed again (for a rerun: the paths spec.json stored)."""
    current = {}
    for name, entry in stored.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
            raise ConfigError(f"campaign in {str(out)!r}: spec.json has a malformed input {name!r}")
        current[name] = {"path": entry["path"], "sha256": file_sha256(entry["path"], f"campaign input {name}")}
    return current


def stored_design(out: Path, design_sha256: str) -> Design:
    """``gains.json`` of the folder (certified again on load), which must be the design the rows used."""
    design = Design.load(out / "gains.json")
    if design.to_dict()["sha256"] != design_sha256:
        raise ConfigError(
            f"{str(out / 'gains.json')!r} is not the design this campaign's rows were computed with "
            "(its digest differs from spec.json's): restore it, or start afresh in a new --out folder"
        )
    return design


def load_results(out_dir: str | Path) -> Any:
    """All finished runs as a pyarrow Table, sorted by run."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted(p for p in (Path(out_dir) / "runs").glob("chunk-*.parquet") if CHUNK_NAME.fullmatch(p.name))
    if not files:
        return pa.table({})
    table = pa.concat_tables([pq.read_table(f) for f in files])
    return table.sort_by("run")
