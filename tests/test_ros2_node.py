"""The ROS 2 node over real rclpy topics, in one process on the loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``):
a fake robot publishes joint states and the gyro from the model and applies the commands it receives.

The robot steps the model by its own fixed period at each of its timer's ticks, and the node's staleness
limit is set far above any scheduling pause, so nothing here depends on how fast the machine is.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
rclpy = pytest.importorskip("rclpy", reason="the ROS 2 node needs the ros2 extra (rclpy)")

from test_ros2_core import step_robot  # noqa: E402

import omnilpv  # noqa: E402
from omnilpv.cli import main  # noqa: E402
from omnilpv.estimation import SensorSuite  # noqa: E402
from omnilpv.ros2 import DEFAULT_JOINTS, NodeCore  # noqa: E402
from omnilpv.ros2.node import Topics, make_node, quaternion_of, yaw_of  # noqa: E402

RATE = 250.0
CIRCLE = omnilpv.Circle(radius=2.0, period=20.0)


def test_yaw_and_quaternion_are_inverse():
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 9):
        assert yaw_of(*quaternion_of(yaw)) == pytest.approx(yaw, abs=1e-12)
    assert yaw_of(0.0, 0.0, 0.0, 1.0) == 0.0


def test_the_node_drives_a_robot_over_topics(paper_design):
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64MultiArray

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        core = NodeCore(paper_design, CIRCLE, sensors=SensorSuite.odometry(), rate=RATE, timeout=10.0)
        node = make_node(core, topics=Topics(pose_type="none"), context=context)
        said: list[str] = []
        core.say = said.append
        robot = rclpy.create_node("fake_robot", context=context)
        state = {"q": np.zeros(6), "phi": np.zeros(4), "u": np.zeros(4), "steps": 0}
        commands, odometry = [], []
        joints = robot.create_publisher(JointState, "/joint_states", 10)
        imu = robot.create_publisher(Imu, "/imu/data", 10)

        def on_command(msg):
            commands.append(list(msg.data))
            state["u"] = np.array(msg.data)

        robot.create_subscription(Float64MultiArray, "/wheel_voltage_controller/commands", on_command, 10)
        robot.create_subscription(Odometry, "/omnilpv/odom", odometry.append, 10)

        def publish():
            stamp = robot.get_clock().now().to_msg()
            js = JointState(name=list(DEFAULT_JOINTS), position=[float(p) for p in state["phi"]])
            js.header.stamp = stamp
            joints.publish(js)
            m = Imu()
            m.header.stamp = stamp
            m.angular_velocity.z = float(state["q"][5])
            imu.publish(m)
            if state["steps"] == 10:  # one malformed message: dropped, said once
                joints.publish(JointState(name=["left", "right"], position=[0.0, 0.0]))
            state["q"], state["phi"] = step_robot(state["q"], state["phi"], state["u"], 1.0 / RATE)
            state["steps"] += 1

        robot.create_timer(1.0 / RATE, publish)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(robot)
        while state["steps"] < 300:
            executor.spin_once(timeout_sec=0.05)
        node.stop()
        for _ in range(50):  # the robot's own timer may run first: spin until the stop arrives
            executor.spin_once(timeout_sec=0.05)
            if commands[-1] == [0.0] * 4:
                break
        executor.shutdown()
        node.destroy_node()
        robot.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert len(commands) > 100
    u = np.array(commands[:-1])
    assert u.shape[1] == 4 and np.all(np.isfinite(u)) and np.all(np.abs(u) <= paper_design.params.u_max)
    assert np.max(np.abs(u)) == paper_design.params.u_max  # the 2 m initial error saturates, as in Section 5
    assert commands[-1] == [0.0] * 4  # the stop
    assert odometry and odometry[-1].header.frame_id == "odom" and odometry[-1].child_frame_id == "base_link"
    # the robot left the origin toward the path, and the estimate followed it
    q = state["q"]
    assert math.hypot(q[0], q[2]) > 0.05
    last = odometry[-1].pose.pose.position
    assert math.hypot(last.x - q[0], last.y - q[2]) < 0.02
    assert len([s for s in said if "lacks the wheel joints" in s]) == 1, said


def test_the_command_refuses_bad_options_in_one_line(capsys, tmp_path, paper_design):
    design = paper_design.save(tmp_path / "gains.json")
    assert main(["ros2-node", "--design", str(design), "--duration", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--duration" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["ros2-node", "--design", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.json" in err[0]
