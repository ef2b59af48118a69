"""``omnilpv ros2-node``: run a saved design on a robot that speaks ROS 2 (the ``ros2`` extra)."""

from __future__ import annotations

import argparse
import sys

from ...control.design import Design
from ...errors import ConfigError
from ...extras import require
from ...studies.experiment import Experiment
from ...validate import number
from ..common import add_config

NAME = "ros2-node"
HELP = "run a design as a ROS 2 node: joint states, IMU and pose in, wheel voltages out"


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Run a saved design (its certificate is checked again) as a ROS 2 node. It subscribes /joint_states, "
        "/imu/data and a pose (/odom), estimates the state with the extended Kalman filter, and publishes the "
        "wheel voltages (std_msgs/Float64MultiArray on /wheel_voltage_controller/commands) and its estimate "
        "(nav_msgs/Odometry on /omnilpv/odom). It commands 0 V, and says why once, whenever it cannot control."
    )
    p.add_argument("--design", required=True, metavar="FILE", help="design file written by `omnilpv design`")
    add_config(
        p,
        help="experiment file: its [trajectory], [simulation] rate and initial_state, and [sensors] (the "
        "filter's sensor model; pose = false for no pose topic)",
    )
    p.add_argument("--joints", metavar="NAMES", default=None, help="the wheel joints, comma-separated, in u0..u3 order")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: never)")


def run(args: argparse.Namespace, ui) -> None:
    from ...ros2 import DEFAULT_JOINTS, NodeCore
    from ...ros2.node import Topics, run_node

    require("rclpy", extra="ros2", feature="the ROS 2 node")  # before any work: one line if it is missing
    duration = None if args.duration is None else number("--duration [s]", args.duration, minimum=0.0, maximum=1e9)
    exp = Experiment.from_toml(args.config) if args.config is not None else Experiment()
    design = Design.load(args.design)
    if exp.plant != "model":
        raise ConfigError(f"{args.config}: [simulation] plant must be 'model' on a real robot, got {exp.plant!r}")
    joints = DEFAULT_JOINTS if args.joints is None else tuple(j.strip() for j in args.joints.split(","))
    sensors = exp.sensors
    core = NodeCore(
        design,
        exp.trajectory,
        sensors=sensors,
        rate=exp.rate,
        joints=joints,
        initial_state=exp.initial_state,
    )
    topics = Topics(pose_type="none" if core.sensors.pose is None else "odometry")
    print(
        f"omnilpv: ROS 2 node at {core.rate:g} Hz, wheel joints {', '.join(core.joints)}", file=sys.stderr, flush=True
    )
    run_node(core, topics=topics, duration=duration)
