"""Trajectories from their descriptions: a ``[trajectory]`` table or a stored ``Trajectory.to_dict()``.
It lives in the robot layer (not in :mod:`omnilpv.studies`, where experiment files are read)
so that the control layer can rebuild the trajectory a design file names and recompute from
it what the design was made for (the saturation design's voltage headroom), instead of
trusting a number stored beside it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..schema import reject_unknown
from .trajectory import Circle, CsvTrajectory, Lemniscate, RoundedRectangle, Trajectory, WaypointSpline, is_file_name

__all__ = ["trajectory_from_dict", "TRAJECTORY_KINDS"]

#: ``kind`` of a ``[trajectory]`` table: its class and the keys it accepts.
TRAJECTORY_KINDS: dict[str, tuple[Any, set[str]]] = {
    "circle": (Circle, {"radius", "period", "clockwise", "heading_offset", "heading"}),
    "lemniscate": (Lemniscate, {"a", "b", "period", "center", "heading"}),
    "rectangle": (RoundedRectangle, {"width", "height", "corner_radius", "speed", "center", "heading"}),
    "waypoints": (WaypointSpline, {"waypoints", "times", "speed", "closed", "boundary", "heading"}),
    "csv": (CsvTrajectory, {"path", "smoothing", "heading"}),
}


def trajectory_from_dict(data: Mapping[str, Any], *, base_dir: Path | None = None) -> Trajectory:
    """Build a trajectory from a ``[trajectory]`` table (``kind`` plus that kind's parameters).

    A stored ``CsvTrajectory.to_dict()`` names its heading ``"file"`` when the file has a
    ``theta`` column; that is the file's own heading, so it is left to the file.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"[trajectory] must be a table, got {type(data).__name__}")
    data = dict(data)
    kind = data.pop("kind", None)
    if not isinstance(kind, str) or kind not in TRAJECTORY_KINDS:
        raise ConfigError(f"[trajectory] kind must be one of {', '.join(sorted(TRAJECTORY_KINDS))}, got {kind!r}")
    cls, allowed = TRAJECTORY_KINDS[kind]
    reject_unknown(f"[trajectory] of kind {kind!r}", data, allowed)
    for key, value in data.items():  # TOML has no null; JSON and Python do: never "the default" in a table
        if value is None:
            raise ConfigError(f"[trajectory] of kind {kind!r}: {key} must be given a value, got None")
    if kind == "csv":
        if not is_file_name(data.get("path")):
            raise ConfigError(
                f"[trajectory] of kind 'csv' needs path = \"file.csv\" (a file name), got {data.get('path')!r}"
            )
        p = Path(data["path"])
        data["path"] = p if p.is_absolute() or base_dir is None else base_dir / p
        if data.get("heading") == "file":
            del data["heading"]
    try:
        return cls(**data)
    except TypeError as exc:
        raise ConfigError(f"[trajectory] of kind {kind!r}: {exc}") from None
