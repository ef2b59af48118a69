"""Runs as MCAP: the log format that Foxglove, Lichtblick and Rerun open.
:func:`write_mcap` writes one closed-loop run (:class:`omnilpv.Result`) with JSON messages
whose channels carry a JSON schema, one message per controller sample, stamped with the
simulation clock (``t = 0`` is the Unix epoch). The robot's pose is a
``foxglove.FrameTransform`` (``world -> robot``) and the reference and desired poses
``foxglove.PoseInFrame``, so the 3D panel draws all three; the states, errors, voltages
and saturation flags are ``omnilpv.*`` objects that the plot panel reads field by field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import ConfigError
from ..extras import require
from ..io import atomic_write
from ..sim.metrics import wrap_angle
from ..sim.simulate import Result

__all__ = ["write_mcap", "MCAP_TOPICS", "WORLD_FRAME", "ROBOT_FRAME"]

WORLD_FRAME = "world"
ROBOT_FRAME = "robot"

_STATE_FIELDS = ("x", "vx", "y", "vy", "theta", "omega")
_STATE_UNITS = ("m", "m/s", "m", "m/s", "rad", "rad/s")


def _number(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _time_schema(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
        },
    }


def _xyz(title: str, description: str, names: str = "xyz") -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {k: _number(f"{k} component") for k in names},
    }


def _vectors(description: str, names: tuple[str, ...], units: tuple[str, ...]) -> dict[str, Any]:
    return {
        "type": "object",
        "description": description,
        "properties": {n: _number(f"{n} [{u}]") for n, u in zip(names, units, strict=False)},
    }


# The Foxglove message schemas (https://docs.foxglove.dev/docs/visualization/message-schemas), JSON flavour.
_FRAME_TRANSFORM = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Timestamp of transform"),
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _xyz("foxglove.Vector3", "Translation component of the transform"),
        "rotation": _xyz("foxglove.Quaternion", "Rotation component of the transform", "xyzw"),
    },
}
_POSE_IN_FRAME = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _time_schema("Timestamp of pose"),
        "frame_id": {"type": "string", "description": "Frame of reference for pose position and orientation"},
        "pose": {
            "title": "foxglove.Pose",
            "description": "Pose in 3D space",
            "type": "object",
            "properties": {
                "position": _xyz("foxglove.Vector3", "Point denoting position in 3D space"),
                "orientation": _xyz("foxglove.Quaternion", "Quaternion denoting orientation", "xyzw"),
            },
        },
    },
}
_STATE = {
    "title": "omnilpv.State",
    **_vectors("State q = (x, vx, y, vy, theta, omega), inertial frame", _STATE_FIELDS, _STATE_UNITS),
}
_ERRORS = {
    "title": "omnilpv.TrackingErrors",
    "type": "object",
    "description": "Errors e = q_r - q of the error model (13), and the robot against the desired path",
    "properties": {
        **{f"e_{n}": _number(f"q_r - q, {n} [{u}]") for n, u in zip(_STATE_FIELDS, _STATE_UNITS, strict=False)},
        "position_error": _number("distance of the robot from the desired position [m]"),
        "heading_error": _number("|theta_d - theta| wrapped to [0, pi] [rad]"),
    },
}


def _voltages_schema(n: int) -> dict[str, Any]:
    """The ``/voltages`` schema of a base of ``n`` wheels (``u0 ... u{n-1}``, ``ur0 ...``)."""
    return {
        "title": "omnilpv.Voltages",
        "type": "object",
        "description": "Motor voltages held on [t_k, t_k+1): applied u = sat(u^r - K e) and feedforward u^r",
        "properties": {
            **{f"u{j}": _number(f"applied voltage of motor {j} [V]") for j in range(n)},
            **{f"ur{j}": _number(f"feedforward (23)-(26) of motor {j} [V]") for j in range(n)},
            "saturated": {"type": "boolean", "description": "a wheel was clipped at +-u_max"},
            "saturated_wheels": {
                "type": "array",
                "items": {"type": "boolean"},
                "description": "per motor: clipped at +-u_max",
            },
        },
    }


_VOLTAGES = _voltages_schema(4)
_METRICS = {
    "title": "omnilpv.Metrics",
    "type": "object",
    "description": "Metrics of the whole run",
    "additionalProperties": {"type": ["number", "string", "boolean", "array", "object", "null"]},
}

#: Topic -> schema of every channel, in the order they are registered.
MCAP_TOPICS: dict[str, dict[str, Any]] = {
    "/tf": _FRAME_TRANSFORM,
    "/robot/state": _STATE,
    "/reference/pose": _POSE_IN_FRAME,
    "/reference/state": _STATE,
    "/desired/pose": _POSE_IN_FRAME,
    "/errors": _ERRORS,
    "/voltages": _VOLTAGES,
    "/metrics": _METRICS,
}


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quaternion(theta: float) -> dict[str, float]:
    """Rotation by ``theta`` about the vertical axis."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * theta), "w": math.cos(0.5 * theta)}


def _pose(stamp: dict[str, int], x: float, y: float, theta: float) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "frame_id": WORLD_FRAME,
        "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _quaternion(theta)},
    }


def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: they become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value


def _messages(result: Result, u_max: float, times_ns: np.ndarray) -> Iterator[tuple[str, int, dict[str, Any]]]:
    q, qr, d = result.q.tolist(), result.qr.tolist(), result.desired.tolist()
    u, ur = result.u.tolist(), result.ur.tolist()
    e = (result.qr - result.q).tolist()
    pos_err = np.hypot(result.desired[:, 0] - result.q[:, 0], result.desired[:, 1] - result.q[:, 2]).tolist()
    head_err = np.abs(wrap_angle(result.desired[:, 2] - result.q[:, 4])).tolist()
    clipped = (np.abs(result.u) >= u_max).tolist()
    saturated = result.saturated.tolist()
    for k, ns in enumerate(times_ns.tolist()):
        stamp = _stamp(ns)
        qk, qrk = q[k], qr[k]
        yield (
            "/tf",
            ns,
            {
                "timestamp": stamp,
                "parent_frame_id": WORLD_FRAME,
                "child_frame_id": ROBOT_FRAME,
                "translation": {"x": qk[0], "y": qk[2], "z": 0.0},
                "rotation": _quaternion(qk[4]),
            },
        )
        yield "/robot/state", ns, dict(zip(_STATE_FIELDS, qk, strict=False))
        yield "/reference/pose", ns, _pose(stamp, qrk[0], qrk[2], qrk[4])
        yield "/reference/state", ns, dict(zip(_STATE_FIELDS, qrk, strict=False))
        yield "/desired/pose", ns, _pose(stamp, d[k][0], d[k][1], d[k][2])
        yield (
            "/errors",
            ns,
            {
                **{f"e_{n}": v for n, v in zip(_STATE_FIELDS, e[k], strict=False)},
                "position_error": pos_err[k],
                "heading_error": head_err[k],
            },
        )
        yield (
            "/voltages",
            ns,
            {
                **{f"u{j}": u[k][j] for j in range(len(u[k]))},
                **{f"ur{j}": ur[k][j] for j in range(len(ur[k]))},
                "saturated": bool(saturated[k]),
                "saturated_wheels": clipped[k],
            },
        )


def write_mcap(
    result: Result, path: str | Path, *, u_max: float = 12.0, metadata: dict[str, str] | None = None
) -> Path:
    """Write ``result`` as an MCAP file (JSON messages with JSON-schema channels), atomically.

    Parameters
    ----------
    result
        A run from :func:`omnilpv.simulate` (any engine).
    path
        The ``.mcap`` file to write.
    u_max
        Saturation of the motors [V], for the per-wheel flags (``|u_j| >= u_max``).
    metadata
        Extra string pairs for the file's ``omnilpv`` metadata record (design checksum, ...).

    Notes
    -----
    Channels: ``/tf`` (``foxglove.FrameTransform``, world -> robot), ``/robot/state`` and
    ``/reference/state`` (``omnilpv.State``), ``/reference/pose`` and ``/desired/pose``
    (``foxglove.PoseInFrame``), ``/errors``, ``/voltages``: one message per sample at the
    sample's simulation time; ``/metrics``: one message at the end of the run.
    """
    if not isinstance(result, Result):
        raise ConfigError(f"result must be an omnilpv Result, got {type(result).__name__}")
    if not (isinstance(u_max, (int, float)) and math.isfinite(u_max) and u_max > 0):
        raise ConfigError(f"u_max must be a number > 0 [V], got {u_max!r}")
    if np.any(np.diff(result.t) <= 0) or result.t[0] < 0:
        raise ConfigError("result: its times must start at t >= 0 and increase (MCAP log times are unsigned)")
    require("mcap", extra="mcap", feature="MCAP logs")
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer

    times_ns = np.round(result.t * 1e9).astype(np.int64)
    info = {
        "omnilpv_version": __version__,
        "engine": result.engine,
        "rate_hz": repr(float(result.rate)),
        "samples": str(result.t.size),
        "u_max_V": repr(float(u_max)),
        **(metadata or {}),
    }

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD)
            writer.start(profile="", library=f"omnilpv {__version__}")
            channels = {}
            schema_ids: dict[str, int] = {}
            for topic, schema in {**MCAP_TOPICS, "/voltages": _voltages_schema(int(result.u.shape[1]))}.items():
                name = schema["title"]
                if name not in schema_ids:
                    schema_ids[name] = writer.register_schema(
                        name=name, encoding=SchemaEncoding.JSONSchema, data=json.dumps(schema).encode()
                    )
                channels[topic] = writer.register_channel(
                    topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_ids[name]
                )
            sequence = 0
            for topic, ns, message in _messages(result, float(u_max), times_ns):
                writer.add_message(
                    channels[topic],
                    log_time=ns,
                    publish_time=ns,
                    sequence=sequence,
                    data=json.dumps(message, allow_nan=False).encode(),
                )
                sequence += 1
            end = int(times_ns[-1])
            writer.add_message(
                channels["/metrics"],
                log_time=end,
                publish_time=end,
                sequence=sequence,
                data=json.dumps(_finite(dict(result.metrics)), allow_nan=False).encode(),
            )
            writer.add_metadata("omnilpv", {k: str(v) for k, v in info.items()})
            writer.finish()

    return atomic_write(path, write)
