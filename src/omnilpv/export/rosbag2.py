"""Runs as rosbag2 bags, and bags as logs to identify from: the format a ROS 2 robot records.
:func:`write_rosbag2` writes one closed-loop run (:class:`omnilpv.Result`) as a bag folder
(``metadata.yaml`` and one MCAP storage file) of CDR-encoded ROS 2 messages: the wheel encoders
and their rates as ``sensor_msgs/msg/JointState``, the z-gyro as ``sensor_msgs/msg/Imu``, the pose
and body twist as ``nav_msgs/msg/Odometry`` and the applied voltages as
``std_msgs/msg/Float64MultiArray`` (the forward_command_controller convention), one message of
each per controller sample. :func:`read_rosbag2` reads those topics back from any bag, checking
each topic's type, and :func:`log_from_rosbag2` turns the voltages, encoders and gyro of a bag
into the :class:`~omnilpv.robot.identification.Log` that :func:`omnilpv.identify` fits: the body
velocities from the wheel rates through the rim-speed matrix, the spin from the gyro, the pose
dead-reckoned from both, so no full state is needed (the fit reads only body-frame velocities).
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..errors import ConfigError
from ..extras import require
from ..io import atomic_write, check_output_dir
from ..robot.angles import quaternion_of, yaw_of
from ..robot.geometry import WheelLayout
from ..robot.identification import Log
from ..robot.params import RobotParams
from ..sim.simulate import Result

__all__ = [
    "ROSBAG2_TOPICS",
    "COMMAND_TOPIC",
    "JOINT_STATES_TOPIC",
    "IMU_TOPIC",
    "ODOM_TOPIC",
    "WHEEL_JOINTS",
    "ODOM_FRAME",
    "BASE_FRAME",
    "Bag",
    "write_rosbag2",
    "read_rosbag2",
    "log_from_rosbag2",
    "wheel_rates",
    "body_twist_from_wheels",
]

COMMAND_TOPIC = "/wheel_voltage_controller/commands"
JOINT_STATES_TOPIC = "/joint_states"
IMU_TOPIC = "/imu/data"
ODOM_TOPIC = "/odom"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
IMU_FRAME = "imu_link"
#: Joint names of the wheels, in the order of the voltages ``u0, u1, ...``.
WHEEL_JOINTS = tuple(f"wheel_{j}_joint" for j in range(8))

#: Topic -> ROS 2 message type of every connection :func:`write_rosbag2` writes.
ROSBAG2_TOPICS: dict[str, str] = {
    COMMAND_TOPIC: "std_msgs/msg/Float64MultiArray",
    JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState",
    IMU_TOPIC: "sensor_msgs/msg/Imu",
    ODOM_TOPIC: "nav_msgs/msg/Odometry",
}
_METADATA = "metadata.yaml"
#: The ROS 2 distribution whose message definitions are written (that of ``omnilpv[ros2]``'s rclpy).
_DISTRO = "ROS2_KILTED"


def _rosbags() -> Any:
    require("rosbags", extra="rosbag2", feature="a rosbag2 log")
    import rosbags.rosbag2 as rosbag2
    from rosbags.typesys import Stores, get_typestore

    return rosbag2, get_typestore(getattr(Stores, _DISTRO))


def _layout(params: RobotParams, layout: WheelLayout | None) -> WheelLayout:
    if not isinstance(params, RobotParams):
        raise ConfigError(f"params must be an omnilpv RobotParams, got {type(params).__name__}")
    if layout is None:
        return WheelLayout.paper(params.d)
    if not isinstance(layout, WheelLayout):
        raise ConfigError(f"layout must be an omnilpv WheelLayout or None, got {type(layout).__name__}")
    return layout


def wheel_rates(q: np.ndarray, *, params: RobotParams, layout: WheelLayout | None = None) -> np.ndarray:
    """Wheel angular rates [rad/s] of states ``q (..., 6)``: the rim speeds ``G^T nu`` over each wheel's radius.

    ``nu = (v_f, v_n, omega)`` is the body twist: the inertial velocity turned by ``-theta``.
    """
    lay = _layout(params, layout)
    q = np.asarray(q, dtype=float)
    c, s = np.cos(q[..., 4]), np.sin(q[..., 4])
    nu = np.stack([c * q[..., 1] + s * q[..., 3], -s * q[..., 1] + c * q[..., 3], q[..., 5]], axis=-1)
    return (nu @ lay.G) / lay.per_wheel("r", params.r)


def body_twist_from_wheels(
    rates: np.ndarray, omega: np.ndarray | None = None, *, params: RobotParams, layout: WheelLayout | None = None
) -> np.ndarray:
    """Body twist ``(v_f, v_n, omega) (..., 3)`` from wheel rates ``(..., N)`` [rad/s]: least squares on ``G^T``.

    With ``omega`` (a gyro's rate) given, the spin is taken from it and only ``(v_f, v_n)`` are fitted.
    """
    lay = _layout(params, layout)
    rim = np.asarray(rates, dtype=float) * lay.per_wheel("r", params.r)
    Gt = lay.G.T  # (N, 3)
    if omega is None:
        return rim @ np.linalg.pinv(Gt).T
    w = np.asarray(omega, dtype=float)
    v = (rim - w[..., None] * Gt[:, 2]) @ np.linalg.pinv(Gt[:, :2]).T
    return np.concatenate([v, w[..., None]], axis=-1)


def _cumulative_trapezoid(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    steps = 0.5 * (values[1:] + values[:-1]) * np.diff(t).reshape((-1,) + (1,) * (values.ndim - 1))
    return np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(steps, axis=0)])


def _stamp(types: Mapping[str, Any], ns: int) -> Any:
    return types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(types: Mapping[str, Any], ns: int, frame: str) -> Any:
    return types["std_msgs/msg/Header"](stamp=_stamp(types, ns), frame_id=frame)


def _quaternion(types: Mapping[str, Any], theta: float) -> Any:
    x, y, z, w = quaternion_of(theta)
    return types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _check_result(result: Any) -> Result | Log:
    if not isinstance(result, (Result, Log)):
        raise ConfigError(f"result must be an omnilpv Result or identification Log, got {type(result).__name__}")
    if result.t.size == 0 or np.any(np.diff(result.t) <= 0) or result.t[0] < 0:
        raise ConfigError("result: its times must start at t >= 0 and increase (bag timestamps are unsigned)")
    if not all(np.all(np.isfinite(a)) for a in (result.q, result.u)):
        raise ConfigError("result: its states and voltages must be finite to be written as ROS 2 messages")
    return result


def _messages(result: Result | Log, rates: np.ndarray, angles: np.ndarray, types: Mapping[str, Any]) -> list[tuple]:
    """``(topic, ns, message)`` of every sample, in time order."""
    ms = types["std_msgs/msg/MultiArrayLayout"]
    dim = types["std_msgs/msg/MultiArrayDimension"]
    vec3 = types["geometry_msgs/msg/Vector3"]
    n_wheels = rates.shape[1]
    joints = list(WHEEL_JOINTS[:n_wheels])
    no_cov = np.zeros(9)
    unknown = np.concatenate([[-1.0], np.zeros(8)])  # REP 145: covariance[0] = -1, the field is not given
    times = np.round(result.t * 1e9).astype(np.int64).tolist()
    q, u = result.q, result.u
    c, s = np.cos(q[:, 4]), np.sin(q[:, 4])
    v_f, v_n = c * q[:, 1] + s * q[:, 3], -s * q[:, 1] + c * q[:, 3]
    out: list[tuple] = []
    for k, ns in enumerate(times):
        out.append(
            (
                COMMAND_TOPIC,
                ns,
                types["std_msgs/msg/Float64MultiArray"](
                    layout=ms(dim=[dim(label="wheels", size=u.shape[1], stride=u.shape[1])], data_offset=0),
                    data=np.array(u[k], dtype=np.float64),
                ),
            )
        )
        out.append(
            (
                JOINT_STATES_TOPIC,
                ns,
                types["sensor_msgs/msg/JointState"](
                    header=_header(types, ns, BASE_FRAME),
                    name=joints,
                    position=np.array(angles[k], dtype=np.float64),
                    velocity=np.array(rates[k], dtype=np.float64),
                    effort=np.zeros(0, dtype=np.float64),
                ),
            )
        )
        out.append(
            (
                IMU_TOPIC,
                ns,
                types["sensor_msgs/msg/Imu"](
                    header=_header(types, ns, IMU_FRAME),
                    orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=unknown,
                    angular_velocity=vec3(x=0.0, y=0.0, z=float(q[k, 5])),
                    angular_velocity_covariance=no_cov,
                    linear_acceleration=vec3(x=0.0, y=0.0, z=0.0),
                    linear_acceleration_covariance=unknown,
                ),
            )
        )
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=float(q[k, 0]), y=float(q[k, 2]), z=0.0),
            orientation=_quaternion(types, float(q[k, 4])),
        )
        twist = types["geometry_msgs/msg/Twist"](
            linear=vec3(x=float(v_f[k]), y=float(v_n[k]), z=0.0), angular=vec3(x=0.0, y=0.0, z=float(q[k, 5]))
        )
        out.append(
            (
                ODOM_TOPIC,
                ns,
                types["nav_msgs/msg/Odometry"](
                    header=_header(types, ns, ODOM_FRAME),
                    child_frame_id=BASE_FRAME,
                    pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                    twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
                ),
            )
        )
    return out


def _move_onto(source: Path, tmp: Path) -> None:
    os.replace(source, tmp)


def _check_bag_target(path: Path) -> None:
    """A new folder, an empty one, or a bag folder (its ``metadata.yaml`` and ``.mcap`` files only)."""
    check_output_dir(path, what="rosbag2 folder")
    if not path.exists():
        return
    names = sorted(p.name for p in path.iterdir())
    foreign = [n for n in names if n != _METADATA and not n.endswith(".mcap")]
    if names and (foreign or _METADATA not in names):
        shown = ", ".join(repr(n) for n in (foreign or names)[:3])
        raise ConfigError(
            f"rosbag2 folder {str(path)!r} exists and is not a bag (it holds {shown}); choose a new folder or remove it"
        )


def write_rosbag2(
    result: Result | Log,
    path: str | Path,
    *,
    params: RobotParams | None = None,
    layout: WheelLayout | None = None,
    metadata: Mapping[str, str] | None = None,
    wheel_angles: np.ndarray | None = None,
) -> Path:
    """Write ``result`` as a rosbag2 folder (``metadata.yaml`` + MCAP storage, CDR messages).

    Parameters
    ----------
    result
        A run from :func:`omnilpv.simulate` (any engine), or a :class:`~omnilpv.robot.identification.Log`
        (an excitation of :mod:`omnilpv.plants.excite`).
    path
        The bag folder to write: new, empty, or a bag (whose ``metadata.yaml`` and MCAP file of
        this name are replaced, each in one rename, the metadata last).
    params, layout
        The robot (the paper's by default) and its wheels (the paper's "+" at ``params.d`` by
        default): the wheels' radii and rim-speed matrix turn the state into encoder readings.
    metadata
        Extra string pairs for the bag's ``custom_data`` (design checksum, ...).
    wheel_angles
        ``(T, N)`` measured wheel angles [rad] for the joint states (e.g. the MuJoCo robot's own joints, slip
        included), in place of the rolling of the state; their rates are then their central differences.

    Notes
    -----
    Topics, one message per controller sample stamped with the simulation clock (``t = 0`` is the
    Unix epoch): :data:`COMMAND_TOPIC` (``Float64MultiArray``, applied voltages [V] held on
    ``[t_k, t_k+1)``), :data:`JOINT_STATES_TOPIC` (``JointState``: :data:`WHEEL_JOINTS`, wheel
    angles [rad] integrated from zero by the trapezoid rule and wheel rates [rad/s]),
    :data:`IMU_TOPIC` (``Imu``: the z-gyro [rad/s]; orientation and acceleration marked not given,
    covariance[0] = -1), :data:`ODOM_TOPIC` (``Odometry``: pose in ``odom``, twist in ``base_link``).
    """
    result = _check_result(result)
    params = RobotParams.paper() if params is None else params
    lay = _layout(params, layout)
    if lay.n_wheels != result.u.shape[1]:
        raise ConfigError(f"layout: {lay.n_wheels} wheels, but the run drives {result.u.shape[1]} motors")
    extra = {} if metadata is None else dict(metadata)
    for k, v in extra.items():
        if not (isinstance(k, str) and isinstance(v, str)):
            raise ConfigError(f"metadata: keys and values must be strings, got {k!r}: {v!r}")
    path = Path(path)
    _check_bag_target(path)
    rosbag2, store = _rosbags()
    if wheel_angles is None:
        rates = wheel_rates(result.q, params=params, layout=lay)
        angles = _cumulative_trapezoid(rates, result.t)
    else:
        angles = np.asarray(wheel_angles, dtype=float)
        if angles.shape != (result.t.size, lay.n_wheels) or not np.all(np.isfinite(angles)):
            raise ConfigError(
                f"wheel_angles must be {result.t.size} x {lay.n_wheels} finite angles [rad], got shape {angles.shape}"
            )
        rates = np.gradient(angles, result.t, axis=0)
    messages = _messages(result, rates, angles, store.types)
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        bag = staging / path.name  # rosbags names the storage file after the folder
        writer = rosbag2.Writer(bag, version=9, storage_plugin=rosbag2.StoragePlugin.MCAP)
        # zstd chunks inside the MCAP file (the MCAP storage plugin's own compression; readers need nothing more)
        writer.set_compression(rosbag2.CompressionMode.STORAGE, rosbag2.CompressionFormat.ZSTD)
        for key, value in {"omnilpv_version": __version__, "engine": getattr(result, "engine", "log"), **extra}.items():
            writer.set_custom_data(key, value)
        with writer:
            connections = {
                topic: writer.add_connection(topic, msgtype, typestore=store)
                for topic, msgtype in ROSBAG2_TOPICS.items()
            }
            for topic, ns, message in messages:
                writer.write(connections[topic], ns, store.serialize_cdr(message, ROSBAG2_TOPICS[topic]))
        path.mkdir(exist_ok=True)
        files = sorted(bag.iterdir(), key=lambda p: p.name == _METADATA)  # the metadata last
        for f in files:
            atomic_write(path / f.name, functools.partial(_move_onto, f))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return path


@dataclass(frozen=True, eq=False)
class Bag:
    """The topics of a bag that a robot's controller reads and writes, as arrays (times in seconds).

    Attributes
    ----------
    t_command, u : (K,), (K, N) the command topic's voltages [V]
    t_joints, positions, velocities : (J,), (J, N), (J, N) wheel angles [rad] and rates [rad/s]
        (``velocities`` empty, shape ``(J, 0)``, when the bag's joint states carry no rates)
    joints : tuple of str, the wheel joints in the order of the columns
    t_imu, gyro : (I,), (I,) the z-gyro [rad/s]
    t_odom, pose, twist : (O,), (O, 3), (O, 3) ``(x, y, theta)`` and body ``(v_f, v_n, omega)``;
        empty when the bag has no odometry topic
    """

    t_command: np.ndarray
    u: np.ndarray
    t_joints: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    joints: tuple[str, ...]
    t_imu: np.ndarray
    gyro: np.ndarray
    t_odom: np.ndarray
    pose: np.ndarray
    twist: np.ndarray


def _stamp_seconds(header: Any, ns: int) -> float:
    stamp = header.stamp
    sec, nsec = int(stamp.sec), int(stamp.nanosec)
    return (sec * 1_000_000_000 + nsec) * 1e-9 if (sec or nsec) or ns == 0 else ns * 1e-9


def read_rosbag2(
    path: str | Path,
    *,
    command_topic: str = COMMAND_TOPIC,
    joint_states_topic: str = JOINT_STATES_TOPIC,
    imu_topic: str = IMU_TOPIC,
    odom_topic: str | None = ODOM_TOPIC,
    joints: Sequence[str] | None = None,
) -> Bag:
    """Read the command, joint-state, IMU and (optional) odometry topics of a rosbag2 folder.

    Parameters
    ----------
    path
        The bag folder (``metadata.yaml`` and its storage files; MCAP or SQLite 3).
    command_topic, joint_states_topic, imu_topic, odom_topic
        Topic names; ``odom_topic`` may be absent from the bag (or ``None``), the others are required.
    joints
        The wheel joints, in the order of the voltages; by default :data:`WHEEL_JOINTS` when the joint
        states name them, else the joint states' own order.

    Raises
    ------
    ConfigError
        One line naming the bag, the topic and the type: a required topic missing, a topic holding no
        messages, a topic of the wrong message type, a joint missing, a non-finite value, or a bag that
        cannot be read.
    """
    rosbag2, store = _rosbags()
    path = Path(path)
    where = f"bag {str(path)!r}"
    if not path.is_dir() or not (path / _METADATA).is_file():
        raise ConfigError(f"{where}: not a rosbag2 folder (a folder with metadata.yaml and its storage files)")
    wanted = {command_topic: "std_msgs/msg/Float64MultiArray", joint_states_topic: "sensor_msgs/msg/JointState"}
    wanted[imu_topic] = "sensor_msgs/msg/Imu"
    if odom_topic is not None:
        wanted[odom_topic] = "nav_msgs/msg/Odometry"
    if len(wanted) != 3 + (odom_topic is not None):
        raise ConfigError(f"{where}: the command, joint-state, IMU and odometry topics must be distinct")
    rows: dict[str, list[tuple[int, Any]]] = {topic: [] for topic in wanted}
    try:
        with rosbag2.Reader(path) as reader:
            present = {c.topic: c.msgtype for c in reader.connections}
            for topic, msgtype in wanted.items():
                if topic not in present:
                    if topic == odom_topic:
                        continue
                    raise ConfigError(
                        f"{where}: no topic {topic!r} ({msgtype}); it has {', '.join(sorted(present)) or 'no topics'}"
                    )
                if present[topic] != msgtype:
                    raise ConfigError(f"{where}: topic {topic!r} holds {present[topic]}, expected {msgtype}")
            chosen = [c for c in reader.connections if c.topic in wanted]
            for connection, ns, raw in reader.messages(connections=chosen):
                rows[connection.topic].append((ns, store.deserialize_cdr(raw, connection.msgtype)))
    except ConfigError:
        raise
    except Exception as exc:  # rosbags' ReaderError, a truncated file, a damaged CDR message
        raise ConfigError(f"{where}: cannot be read ({type(exc).__name__}: {exc})") from None
    for topic, msgtype in wanted.items():
        if not rows[topic] and (topic != odom_topic or topic in present):
            raise ConfigError(f"{where}: topic {topic!r} ({msgtype}) holds no messages")

    def finite(topic: str, name: str, values: np.ndarray) -> np.ndarray:
        bad = np.argwhere(~np.isfinite(values))
        if bad.size:
            raise ConfigError(f"{where}: topic {topic!r}: field {name} is not finite in message {bad[0][0] + 1}")
        return values

    cmd = rows[command_topic]
    widths = {len(m.data) for _, m in cmd}
    if len(widths) != 1 or 0 in widths:
        raise ConfigError(
            f"{where}: topic {command_topic!r} (std_msgs/msg/Float64MultiArray): every message must hold the "
            f"same number of voltages (one per wheel), got {sorted(widths)}"
        )
    u = finite(command_topic, "data", np.array([np.asarray(m.data, dtype=float) for _, m in cmd]))
    t_command = np.array([ns for ns, _ in cmd], dtype=float) * 1e-9
    n = u.shape[1]

    js = rows[joint_states_topic]
    names0 = list(js[0][1].name)
    if joints is None:
        order = list(WHEEL_JOINTS[:n]) if set(WHEEL_JOINTS[:n]) <= set(names0) else names0
    else:
        order = [str(j) for j in joints]
    if len(order) != n:
        raise ConfigError(
            f"{where}: topic {joint_states_topic!r} (sensor_msgs/msg/JointState) names {len(order)} joints "
            f"({', '.join(order)}), but {command_topic!r} drives {n} wheels; pass joints=[...] in wheel order"
        )
    positions, velocities, t_joints = [], [], []
    for i, (ns, m) in enumerate(js):
        names = list(m.name)
        missing = [j for j in order if j not in names]
        if missing or len(m.position) != len(names):
            raise ConfigError(
                f"{where}: topic {joint_states_topic!r} (sensor_msgs/msg/JointState), message {i + 1}: "
                + (f"no joint {missing[0]!r}" if missing else "fewer positions than names")
            )
        idx = [names.index(j) for j in order]
        positions.append(np.asarray(m.position, dtype=float)[idx])
        vel = np.asarray(m.velocity, dtype=float)
        velocities.append(vel[idx] if vel.size == len(names) else None)
        t_joints.append(_stamp_seconds(m.header, ns))
    with_rates = all(v is not None for v in velocities)
    pos = finite(joint_states_topic, "position", np.array(positions))
    vel = finite(joint_states_topic, "velocity", np.array(velocities)) if with_rates else np.zeros((len(js), 0))

    imu = rows[imu_topic]
    gyro = finite(imu_topic, "angular_velocity.z", np.array([float(m.angular_velocity.z) for _, m in imu]))
    t_imu = np.array([_stamp_seconds(m.header, ns) for ns, m in imu])

    odom = rows.get(odom_topic, []) if odom_topic is not None else []
    pose = np.array(
        [
            (
                m.pose.pose.position.x,
                m.pose.pose.position.y,
                yaw_of(
                    m.pose.pose.orientation.x,
                    m.pose.pose.orientation.y,
                    m.pose.pose.orientation.z,
                    m.pose.pose.orientation.w,
                ),
            )
            for _, m in odom
        ],
        dtype=float,
    ).reshape(-1, 3)
    twist = np.array(
        [(m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.angular.z) for _, m in odom], dtype=float
    ).reshape(-1, 3)
    t_odom = np.array([_stamp_seconds(m.header, ns) for ns, m in odom], dtype=float)
    if odom_topic is not None:
        finite(odom_topic, "pose", pose)
        finite(odom_topic, "twist", twist)
    for topic, t in ((joint_states_topic, np.array(t_joints)), (imu_topic, t_imu)):
        if np.any(np.diff(t) < 0):
            raise ConfigError(f"{where}: topic {topic!r}: header stamps go back in time")
    return Bag(
        t_command,
        u,
        np.array(t_joints),
        pos,
        vel,
        tuple(order),
        t_imu,
        gyro,
        t_odom,
        pose,
        twist,
    )


def _resample(t_from: np.ndarray, values: np.ndarray, t_to: np.ndarray, what: str) -> np.ndarray:
    """``values (M, ...)`` at ``t_from``, linearly interpolated onto ``t_to`` (which must lie inside)."""
    if t_to[0] < t_from[0] - 1e-9 or t_to[-1] > t_from[-1] + 1e-9:
        raise ConfigError(
            f"{what}: its messages span {t_from[0]:g} .. {t_from[-1]:g} s, but the command topic spans "
            f"{t_to[0]:g} .. {t_to[-1]:g} s; a log needs the sensors over the whole command span"
        )
    flat = values.reshape(values.shape[0], -1)
    out = np.column_stack([np.interp(t_to, t_from, flat[:, j]) for j in range(flat.shape[1])])
    return out.reshape((t_to.size,) + values.shape[1:])


def log_from_rosbag2(
    bag: Bag | str | Path,
    *,
    params: RobotParams | None = None,
    layout: WheelLayout | None = None,
    joints: Sequence[str] | None = None,
) -> Log:
    """The log that :func:`omnilpv.identify` fits, from what a robot records: voltages, encoders, gyro.

    On the command topic's times: the wheel rates (the joint states' own, or the central differences
    of their angles when they carry none) give the body velocities ``(v_f, v_n)`` through the
    rim-speed matrix with the gyro's spin, the heading is the gyro integrated from zero and the
    position the velocities integrated (dead reckoning). The fit reads only the body-frame
    velocities and the spin, so the drift of the dead-reckoned pose does not enter it.
    """
    if not isinstance(bag, Bag):
        bag = read_rosbag2(bag, joints=joints, odom_topic=None)
    params = RobotParams.paper() if params is None else params
    lay = _layout(params, layout)
    if lay.n_wheels != bag.u.shape[1]:
        raise ConfigError(f"layout: {lay.n_wheels} wheels, but the bag's command topic drives {bag.u.shape[1]}")
    t = bag.t_command
    if bag.velocities.shape[1]:
        rates_j = bag.velocities
    else:
        if bag.t_joints.size < 3 or np.any(np.diff(bag.t_joints) <= 0):
            raise ConfigError("joint states: without rates, their angles need 3 or more messages at increasing times")
        rates_j = np.gradient(bag.positions, bag.t_joints, axis=0)
    rates = _resample(bag.t_joints, rates_j, t, "topic joint states")
    omega = _resample(bag.t_imu, bag.gyro, t, "topic imu")
    nu = body_twist_from_wheels(rates, omega, params=params, layout=lay)
    theta = _cumulative_trapezoid(omega, t)
    c, s = np.cos(theta), np.sin(theta)
    vx, vy = c * nu[:, 0] - s * nu[:, 1], s * nu[:, 0] + c * nu[:, 1]
    x, y = _cumulative_trapezoid(vx, t), _cumulative_trapezoid(vy, t)
    return Log(t, np.column_stack([x, vx, y, vy, theta, omega]), bag.u)
