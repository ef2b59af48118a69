"""ROS 2: the node's logic without ROS (:class:`NodeCore`), and the rclpy adapter (:mod:`omnilpv.ros2.node`,
needing the ``ros2`` extra) that the command ``omnilpv ros2-node`` runs."""

from .core import DEFAULT_JOINTS, Command, NodeCore

__all__ = ["NodeCore", "Command", "DEFAULT_JOINTS"]
