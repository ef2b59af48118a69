"""The ROS 2 node's latency per sample: what it adds between a robot's readings and its command.

Two measurements, each against a baseline taken in the same run:

- the node's logic (:class:`omnilpv.ros2.NodeCore.tick`: the measurement, the EKF, the controller) against
  the controller's step alone (:class:`omnilpv.control.Controller`), on the Section 5 loop at 1 kHz;
- the round trip over DDS in one process (a simulated robot publishes ``JointState`` and ``Imu``, the node
  ticks, the robot receives the ``Float64MultiArray``) against an echo node that answers the same readings
  with zeros. The difference is what the node adds; the round trip itself is the middleware's.

``python benchmarks/ros2_node.py`` measures and writes ``benchmarks/long/ros2_node.md``, which
``benchmarks/run.py`` carries into BENCHMARKS.md (it needs the ``ros2`` extra, and a quiet machine).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import omnilpv  # noqa: E402
from omnilpv.control.controller import Controller  # noqa: E402
from omnilpv.estimation import SensorSuite  # noqa: E402
from omnilpv.ros2 import DEFAULT_JOINTS, NodeCore  # noqa: E402

RATE = 1000.0
STEPS = 2000
CIRCLE = omnilpv.Circle(radius=2.0, period=20.0)


def core_latency(design) -> tuple[float, float]:
    """Median seconds of ``NodeCore.tick`` and of ``Controller.step`` on the same 2 s of the Section 5 loop."""
    from test_ros2_core import step_robot

    start = CIRCLE.initial_reference_state()
    core = NodeCore(design, CIRCLE, sensors=SensorSuite.odometry(), rate=RATE, initial_state=start)
    controller = Controller(design, RATE)
    controller.init(start)
    q, phi = start.copy(), np.zeros(4)
    tick, step = [], []
    for k in range(STEPS):
        now = 100.0 + k / RATE
        core.joint_state(now, list(DEFAULT_JOINTS), phi.tolist())
        core.imu(now, float(q[5]))
        t0 = time.perf_counter()
        command = core.tick(now)
        t1 = time.perf_counter()
        p, dp, ddp = (np.asarray(a)[:, 0] for a in CIRCLE.evaluate(np.array([command.t])))
        t2 = time.perf_counter()
        controller.step(q, p, dp, ddp)
        t3 = time.perf_counter()
        tick.append(t1 - t0)
        step.append(t3 - t2)
        q, phi = step_robot(q, phi, command.voltages, 1.0 / RATE)
    return statistics.median(tick), statistics.median(step)


def round_trip(design, *, echo: bool) -> float:
    """Median seconds from the robot's readings to the command it receives, over DDS in one process."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64MultiArray

    from omnilpv.ros2.node import Topics, make_node

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        start = CIRCLE.initial_reference_state()
        core = NodeCore(design, CIRCLE, sensors=SensorSuite.odometry(), rate=RATE, initial_state=start, timeout=10.0)
        if echo:  # the baseline: the same subscriptions, a zero command published from the IMU callback
            node = rclpy.create_node("echo", context=context)
            out = node.create_publisher(Float64MultiArray, "/wheel_voltage_controller/commands", 10)
            node.create_subscription(JointState, "/joint_states", lambda m: None, 50)
            node.create_subscription(Imu, "/imu/data", lambda m: out.publish(Float64MultiArray(data=[0.0] * 4)), 50)
        else:
            node = make_node(core, topics=Topics(pose_type="none"), context=context)
            node.timer.cancel()
        robot = rclpy.create_node("robot", context=context)
        joints = robot.create_publisher(JointState, "/joint_states", 10)
        imu = robot.create_publisher(Imu, "/imu/data", 10)
        got = []
        robot.create_subscription(Float64MultiArray, "/wheel_voltage_controller/commands", got.append, 10)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(robot)
        times = []
        for _ in range(STEPS // 4):
            n = len(got)
            t0 = time.perf_counter()
            stamp = robot.get_clock().now().to_msg()
            js = JointState(name=list(DEFAULT_JOINTS), position=[0.0] * 4)
            js.header.stamp = stamp
            m = Imu()
            m.header.stamp = stamp
            joints.publish(js)
            imu.publish(m)
            if echo:
                while len(got) == n:
                    executor.spin_once(timeout_sec=0.01)
            else:
                sent = stamp.sec + 1e-9 * stamp.nanosec
                while core.stamps != (sent, sent):
                    executor.spin_once(timeout_sec=0.01)
                node.tick()
                while len(got) == n:
                    executor.spin_once(timeout_sec=0.01)
            times.append(time.perf_counter() - t0)
        executor.shutdown()
        node.destroy_node()
        robot.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return statistics.median(times)


def section(design) -> list[str]:
    tick, step = core_latency(design)
    lines = [
        f"## The ROS 2 node: latency per sample at {RATE:g} Hz (one core)\n",
        "| part | median per sample | ratio to the controller's step |",
        "|---|---|---|",
        f"| `Controller.step` alone (the baseline) | {step * 1e6:.0f} us | 1 |",
        f"| `NodeCore.tick`: measurement, EKF, controller | {tick * 1e6:.0f} us | {tick / step:.2f} |",
    ]
    try:
        echo, node = round_trip(design, echo=True), round_trip(design, echo=False)
    except ImportError:
        lines.append('\n(rclpy not installed: the DDS round trip was not measured; `pip install "omnilpv[ros2]"`)')
        return lines
    lines += [
        "",
        "| over DDS, one process (readings out, command back) | median round trip | ratio to the echo node |",
        "|---|---|---|",
        f"| an echo node answering with zeros (the baseline) | {echo * 1e6:.0f} us | 1 |",
        f"| the omnilpv node | {node * 1e6:.0f} us | {node / echo:.2f} |",
        "",
        f"The node adds {(node - echo) * 1e3:.2f} ms per sample over the middleware's own round trip "
        f"(target: at most 1 ms at 1 kHz).",
    ]
    return lines


if __name__ == "__main__":
    import platform

    d = omnilpv.design(omnilpv.RobotParams.paper())
    load = os.getloadavg()[0]
    lines = section(d)
    lines.append(
        f"\nMeasured by `python benchmarks/ros2_node.py` on {time.strftime('%Y-%m-%d')}: {platform.platform()}, "
        f"{os.cpu_count()} cores, load average {load:.1f} at the start and {os.getloadavg()[0]:.1f} at the end."
    )
    text = "\n".join(lines)
    (ROOT / "benchmarks" / "long" / "ros2_node.md").write_text(text + "\n", encoding="utf-8")
    print(text)
