"""The rclpy adapter around :class:`~omnilpv.ros2.core.NodeCore` (the ``ros2`` extra): subscriptions, a timer at
the control rate, and the two publishers.

It subscribes ``/joint_states`` (``sensor_msgs/JointState``), ``/imu/data`` (``sensor_msgs/Imu``) and,
with a pose sensor, a pose (``nav_msgs/Odometry`` by default, or ``geometry_msgs/PoseStamped``), and a new
reference as ``nav_msgs/Path`` on ``/omnilpv/path`` (its poses' stamps the times; unstamped, a nominal speed). It
publishes the wheel voltages as ``std_msgs/Float64MultiArray`` (the ``forward_command_controller``
convention: ``/<controller>/commands``) and its estimate as ``nav_msgs/Odometry`` on ``/omnilpv/odom``.
Stamps are the messages' own (the receive time where a driver leaves them zero). A callback never raises:
the core decides, and the logger says why once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError
from ..extras import require
from ..robot.angles import quaternion_of, yaw_of
from .core import NodeCore

__all__ = ["Topics", "make_node", "run_node"]


@dataclass(frozen=True)
class Topics:
    """The node's topic names and the pose's message type (``"odometry"``, ``"pose"`` or ``"none"``)."""

    joint_states: str = "/joint_states"
    imu: str = "/imu/data"
    pose: str = "/odom"
    pose_type: str = "odometry"
    commands: str = "/wheel_voltage_controller/commands"
    odometry: str = "/omnilpv/odom"
    path: str = "/omnilpv/path"
    odom_frame: str = "odom"
    base_frame: str = "base_link"

    def __post_init__(self) -> None:
        for name in ("joint_states", "imu", "pose", "commands", "odometry", "path"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.startswith("/") or any(c.isspace() for c in value):
                raise ConfigError(f"topics.{name} must be an absolute topic name such as '/imu/data', got {value!r}")
        if self.pose_type not in ("odometry", "pose", "none"):
            raise ConfigError(f"topics.pose_type must be 'odometry', 'pose' or 'none', got {self.pose_type!r}")


def _seconds(stamp: Any, fallback: float) -> float:
    value = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return value if value > 0.0 else fallback


def make_node(core: NodeCore, *, topics: Topics | None = None, name: str = "omnilpv", context: Any = None) -> Any:
    """An ``rclpy.node.Node`` running ``core`` (rclpy initialised by the caller, in ``context`` or the default)."""
    rclpy_node = require("rclpy.node", extra="ros2", feature="the ROS 2 node")
    from nav_msgs.msg import Odometry, Path
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64MultiArray

    names: Topics = Topics() if topics is None else topics
    if not isinstance(names, Topics):
        raise ConfigError(f"topics must be an omnilpv.ros2.node.Topics, got {type(names).__name__}")

    class OmnilpvNode(rclpy_node.Node):  # type: ignore[name-defined]
        def __init__(self) -> None:
            super().__init__(name, context=context)
            self.core = core
            log = self.get_logger()
            core.say = lambda line: log.warning(line)  # the core's reasons, once each, on the node's logger
            self.commands = self.create_publisher(Float64MultiArray, names.commands, 10)
            self.odometry = self.create_publisher(Odometry, names.odometry, 10)
            self.create_subscription(JointState, names.joint_states, self._joint_state, 50)
            self.create_subscription(Imu, names.imu, self._imu, 50)
            if names.pose_type == "odometry":
                self.create_subscription(Odometry, names.pose, self._odometry, 10)
            elif names.pose_type == "pose":
                from geometry_msgs.msg import PoseStamped

                self.create_subscription(PoseStamped, names.pose, self._pose_stamped, 10)
            self.create_subscription(Path, names.path, self._path, 10)
            self.ticks = 0
            self.timer = self.create_timer(1.0 / core.rate, self.tick)

        def _now(self) -> float:
            return self.get_clock().now().nanoseconds * 1e-9

        def _joint_state(self, msg: Any) -> None:
            try:
                core.joint_state(_seconds(msg.header.stamp, self._now()), list(msg.name), list(msg.position))
            except Exception as exc:  # a message the core cannot even read
                core.reject(f"/joint_states: {type(exc).__name__}")

        def _imu(self, msg: Any) -> None:
            try:
                core.imu(_seconds(msg.header.stamp, self._now()), msg.angular_velocity.z)
            except Exception as exc:
                core.reject(f"/imu/data: {type(exc).__name__}")

        def _pose(self, stamp: Any, pose: Any) -> None:
            try:
                o = pose.orientation
                core.pose(_seconds(stamp, self._now()), pose.position.x, pose.position.y, yaw_of(o.x, o.y, o.z, o.w))
            except Exception as exc:
                core.reject(f"{names.pose}: {type(exc).__name__}")

        def _odometry(self, msg: Any) -> None:
            self._pose(msg.header.stamp, msg.pose.pose)

        def _pose_stamped(self, msg: Any) -> None:
            self._pose(msg.header.stamp, msg.pose)

        def _path(self, msg: Any) -> None:
            """A ``nav_msgs/Path``: its poses' stamps after the header's are the times; all equal (a planner's
            path), the core's nominal speed sets them."""
            try:
                poses = [
                    (p.pose.position.x, p.pose.position.y, yaw_of(*(getattr(p.pose.orientation, c) for c in "xyzw")))
                    for p in msg.poses
                ]
                stamps = [float(p.header.stamp.sec) + 1e-9 * float(p.header.stamp.nanosec) for p in msg.poses]
                timed = len(set(stamps)) == len(stamps)
                core.path(self._now(), stamps if timed else None, poses)
            except Exception as exc:
                core.reject(f"{names.path}: {type(exc).__name__}")

        def tick(self) -> None:
            """One control step: the timer's callback (a test may call it in lock-step with a simulated robot)."""
            command = core.tick(self._now())
            self.ticks += 1
            self.commands.publish(Float64MultiArray(data=[float(v) for v in command.voltages]))
            if command.q_hat is not None:
                self.odometry.publish(self._odometry_message(command.q_hat))

        def _odometry_message(self, q: Any) -> Any:
            msg = Odometry()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = names.odom_frame
            msg.child_frame_id = names.base_frame
            x, vx, y, vy, theta, omega = (float(v) for v in q)
            msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
            o = msg.pose.pose.orientation
            o.x, o.y, o.z, o.w = quaternion_of(theta)
            c, s = math.cos(theta), math.sin(theta)
            msg.twist.twist.linear.x = c * vx + s * vy  # the twist in the child (body) frame, as REP 105 has it
            msg.twist.twist.linear.y = -s * vx + c * vy
            msg.twist.twist.angular.z = omega
            return msg

        def stop(self) -> None:
            """Stop ticking and command 0 V (on shutdown)."""
            self.timer.cancel()
            self.commands.publish(Float64MultiArray(data=[0.0] * len(core.joints)))

    return OmnilpvNode()


def run_node(core: NodeCore, *, topics: Topics | None = None, duration: float | None = None) -> int:
    """Initialise rclpy, spin the node (``duration`` seconds, or until interrupted), command 0 V and shut down."""
    rclpy = require("rclpy", extra="ros2", feature="the ROS 2 node")
    rclpy.init()
    node = make_node(core, topics=topics)
    try:
        end = None if duration is None else node._now() + duration
        while rclpy.ok() and (end is None or node._now() < end):
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.stop()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
