"""The ROS 2 node over real rclpy topics, in one process on the loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``):
a simulated robot publishes joint states and the gyro from the model and applies the commands it receives.

Robot and node run in lock-step (readings out, the node's tick, the command back, one step of the model),
and the node's staleness limit is far above any scheduling pause, so nothing here depends on how fast
the machine is; the timer itself is exercised by the command's own run.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
rclpy = pytest.importorskip("rclpy", reason="the ROS 2 node needs the ros2 extra (rclpy)")

from test_ros2_core import step_robot  # noqa: E402

import omnilpv  # noqa: E402
from omnilpv.cli import main  # noqa: E402
from omnilpv.estimation import SensorSuite  # noqa: E402
from omnilpv.robot.angles import quaternion_of, yaw_of  # noqa: E402
from omnilpv.ros2 import DEFAULT_JOINTS, NodeCore  # noqa: E402
from omnilpv.ros2.node import Topics, make_node  # noqa: E402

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
        start = CIRCLE.initial_reference_state()  # on the circle: what is left is tracking
        core = NodeCore(
            paper_design, CIRCLE, sensors=SensorSuite.odometry(), rate=RATE, timeout=10.0, initial_state=start
        )
        node = make_node(core, topics=Topics(pose_type="none"), context=context)
        said: list[str] = []
        core.say = said.append
        robot = rclpy.create_node("fake_robot", context=context)
        state = {"q": start.copy(), "phi": np.zeros(4), "steps": 0, "live": True}
        track = []  # (k, true position) of every robot step
        commands, odometry = [], []
        joints = robot.create_publisher(JointState, "/joint_states", 10)
        imu = robot.create_publisher(Imu, "/imu/data", 10)

        def on_command(msg):  # one command, one step of the robot
            commands.append(list(msg.data))
            if state["live"]:
                state["q"], state["phi"] = step_robot(state["q"], state["phi"], np.array(msg.data), 1.0 / RATE)
                state["steps"] += 1
                track.append(state["q"][[0, 2]].copy())

        robot.create_subscription(Float64MultiArray, "/wheel_voltage_controller/commands", on_command, 10)
        robot.create_subscription(Odometry, "/omnilpv/odom", odometry.append, 10)

        def publish():
            stamp = robot.get_clock().now().to_msg()  # staleness is judged on the wall clock; the run is not
            js = JointState(name=list(DEFAULT_JOINTS), position=[float(p) for p in state["phi"]])
            js.header.stamp = stamp
            joints.publish(js)
            m = Imu()
            m.header.stamp = stamp
            m.angular_velocity.z = float(state["q"][5])
            imu.publish(m)
            if state["steps"] == 10:  # one malformed message: dropped, said once
                joints.publish(JointState(name=["left", "right"], position=[0.0, 0.0]))
            return stamp.sec + 1e-9 * stamp.nanosec

        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(robot)

        def spin_until(done):
            for _ in range(1000):
                if done():
                    return
                executor.spin_once(timeout_sec=0.01)
            raise AssertionError("a message did not arrive")

        # lock-step over real topics: readings out, the node's tick (its timer's callback), the command back
        node.timer.cancel()
        while state["steps"] < 500:
            sent, before = publish(), len(commands)
            spin_until(lambda sent=sent: core.stamps == (sent, sent))
            node.tick()
            spin_until(lambda before=before: len(commands) > before)
        # the robot falls silent: once its data are older than the node's limit, 0 V and one line
        state["live"] = False
        core.timeout = 0.05
        time.sleep(0.2)
        for _ in range(5):
            before = len(commands)
            node.tick()
            spin_until(lambda before=before: len(commands) > before)
        silent = list(commands[-5:])
        node.stop()
        for _ in range(50):  # spin until the stop arrives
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
    assert commands[-1] == [0.0] * 4  # the stop
    assert silent == [[0.0] * 4] * 5
    assert len([s for s in said if "stale" in s]) == 1, said
    # it tracks the Section 5 circle: the true robot within 1 cm of the desired path, at every step
    t = np.arange(1, len(track) + 1) / RATE
    desired = np.asarray(CIRCLE.evaluate(t)[0])[:2].T
    error = np.hypot(*(np.array(track) - desired).T)
    assert np.max(error) < 1e-2, np.max(error)
    assert odometry and odometry[-1].header.frame_id == "odom" and odometry[-1].child_frame_id == "base_link"
    q = state["q"]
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


def test_the_command_runs_the_node_on_its_timer_and_stops_at_zero(capsys, tmp_path, paper_design):
    """``omnilpv ros2-node --duration``: with no robot on the bus the node ticks on its timer, commands 0 V
    (it has nothing to estimate from), and exits 0 when the time is up."""
    design = paper_design.save(tmp_path / "gains.json")
    config = tmp_path / "robot.toml"
    config.write_text("[simulation]\nrate = 200.0\n[sensors]\npose = false\n")
    seen: list[list[float]] = []
    from std_msgs.msg import Float64MultiArray

    context = rclpy.Context()
    rclpy.init(context=context)
    listener = rclpy.create_node("listener", context=context)
    listener.create_subscription(
        Float64MultiArray, "/wheel_voltage_controller/commands", lambda m: seen.append(list(m.data)), 10
    )
    import threading

    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    stop = threading.Event()
    thread = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.02) for _ in iter(stop.is_set, True)])
    thread.start()
    try:
        assert main(["ros2-node", "--design", str(design), "--config", str(config), "--duration", "0.5"]) == 0
        time.sleep(0.2)
    finally:
        stop.set()
        thread.join()
        executor.shutdown()
        listener.destroy_node()
        rclpy.shutdown(context=context)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert seen and all(c == [0.0] * 4 for c in seen)


def test_a_path_over_topics_reaches_the_core_with_its_times_and_headings(paper_design):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        core = NodeCore(paper_design, CIRCLE, sensors=SensorSuite.odometry(), rate=RATE)
        node = make_node(core, topics=Topics(pose_type="none"), context=context)
        node.timer.cancel()
        said: list[str] = []
        core.say = said.append
        received = []
        real = core.path
        core.path = lambda stamp, times, poses: (received.append((times, poses)), real(stamp, times, poses))
        planner = rclpy.create_node("planner", context=context)
        publisher = planner.create_publisher(Path, "/omnilpv/path", 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(planner)
        poses = [(0.0, 0.0, 0.0), (0.5, 0.2, 3.0), (1.0, 0.4, -3.0)]  # the heading crosses +-pi
        for stamped in (True, False):
            msg = Path()
            for i, (x, y, yaw) in enumerate(poses):
                p = PoseStamped()
                p.header.stamp.sec = 100 + 2 * i if stamped else 0
                p.pose.position.x, p.pose.position.y = x, y
                qx, qy, qz, qw = quaternion_of(yaw)
                p.pose.orientation.x, p.pose.orientation.y = qx, qy
                p.pose.orientation.z, p.pose.orientation.w = qz, qw
                msg.poses.append(p)
            before = len(received)
            for _ in range(200):
                if len(received) > before:
                    break
                publisher.publish(msg)
                executor.spin_once(timeout_sec=0.02)
        executor.shutdown()
        node.destroy_node()
        planner.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert len(received) >= 2
    stamped_times, stamped_poses = received[0]
    assert stamped_times == [100.0, 102.0, 104.0]
    assert np.allclose(stamped_poses, poses, atol=1e-12)
    assert received[-1][0] is None  # unstamped poses: the core's nominal speed sets the times
    assert not [line for line in said if "ignoring" in line], said  # both became trajectories
