"""rosbag2 logs: written with ``rosbags``, read back with the other library (``mcap`` + ``mcap-ros2-support``).

The oracles are the run's own state through the robot's kinematics, by a second formula (the wheel
speeds ``e_j . v + d omega`` of :func:`omnilpv.robot.wheel_faults.wheel_speeds`, over the wheel radius),
and identification: a noise-free log of the model with known coefficients, recorded as a robot would
(voltages, encoders, gyro), must give the coefficients back as the full state does (to 1 %).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.plants.excite import excite_model
from omnilpv.robot.identification import COEFFICIENT_NAMES, identify
from omnilpv.robot.wheel_faults import wheel_speeds

pytest.importorskip("rosbags", reason="rosbag2 logs need the rosbag2 extra (rosbags)")

from omnilpv.export import rosbag2 as rb  # noqa: E402


@pytest.fixture(scope="module")
def run(paper_design) -> omnilpv.Result:
    return omnilpv.simulate(paper_design, omnilpv.Circle(radius=2.0, period=20.0), duration=1.0, rate=1000.0)


@pytest.fixture(scope="module")
def bag(run, tmp_path_factory):
    return rb.write_rosbag2(run, tmp_path_factory.mktemp("bags") / "run", metadata={"design_sha256": "ab" * 32})


def test_the_other_library_reads_every_message_as_written(run, bag):
    mcap_ros2 = pytest.importorskip("mcap_ros2.reader", reason="the cross-check reads with mcap-ros2-support")
    params = omnilpv.RobotParams.paper()
    files = sorted(bag.glob("*.mcap"))
    assert [f.name for f in files] == ["run.mcap"]
    by_topic: dict[str, list] = {t: [] for t in rb.ROSBAG2_TOPICS}
    for m in mcap_ros2.read_ros2_messages(files[0]):
        assert m.channel.message_encoding == "cdr"
        assert m.schema.name == rb.ROSBAG2_TOPICS[m.channel.topic]
        by_topic[m.channel.topic].append(m)
    n = run.t.size
    assert {t: len(v) for t, v in by_topic.items()} == dict.fromkeys(rb.ROSBAG2_TOPICS, n)
    ns = np.round(run.t * 1e9).astype(np.int64)
    # the wheels' rolling speeds by the fault model's own formula, over the wheel radius [rad/s]
    rates = np.array([wheel_speeds(q, params) for q in run.q]) / params.r
    angles = np.concatenate([[np.zeros(4)], np.cumsum(0.5 * (rates[1:] + rates[:-1]) * np.diff(run.t)[:, None], 0)])
    c, s = np.cos(run.q[:, 4]), np.sin(run.q[:, 4])
    v_f, v_n = c * run.q[:, 1] + s * run.q[:, 3], -s * run.q[:, 1] + c * run.q[:, 3]
    for k in range(n):
        cmd, js, imu, od = (by_topic[t][k].ros_msg for t in rb.ROSBAG2_TOPICS)
        for topic in rb.ROSBAG2_TOPICS:
            assert by_topic[topic][k].log_time_ns == ns[k]
        assert list(cmd.data) == run.u[k].tolist()  # float64 on the wire: bit for bit
        assert cmd.layout.dim[0].size == 4
        assert js.header.stamp.sec * 10**9 + js.header.stamp.nanosec == ns[k]
        assert list(js.name) == ["wheel_0_joint", "wheel_1_joint", "wheel_2_joint", "wheel_3_joint"]
        np.testing.assert_allclose(js.velocity, rates[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(js.position, angles[k], rtol=1e-12, atol=1e-12)
        assert imu.angular_velocity.z == run.q[k, 5]
        assert imu.orientation_covariance[0] == -1.0 and imu.linear_acceleration_covariance[0] == -1.0
        assert (od.header.frame_id, od.child_frame_id) == ("odom", "base_link")
        p, o = od.pose.pose.position, od.pose.pose.orientation
        assert (p.x, p.y) == (run.q[k, 0], run.q[k, 2])
        assert math.isclose(o.z**2 + o.w**2, 1.0, rel_tol=1e-15)
        assert abs(math.remainder(2.0 * math.atan2(o.z, o.w) - run.q[k, 4], 2 * math.pi)) < 1e-12
        tw = od.twist.twist
        assert math.isclose(tw.linear.x, v_f[k], abs_tol=1e-15) and math.isclose(tw.linear.y, v_n[k], abs_tol=1e-15)
        assert tw.angular.z == run.q[k, 5]


def test_the_metadata_is_a_rosbag2_bag_that_rosbags_opens(run, bag):
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        assert reader.message_count == 4 * run.t.size
        assert {c.topic: c.msgtype for c in reader.connections} == rb.ROSBAG2_TOPICS
        assert reader.duration == round(run.t[-1] * 1e9) + 1  # rosbags counts the last nanosecond
    text = (bag / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in text and "design_sha256" in text and "version: 9" in text


def test_read_back_gives_the_arrays_written(run, bag):
    b = rb.read_rosbag2(bag)
    np.testing.assert_array_equal(b.u, run.u)
    np.testing.assert_array_equal(b.t_command, np.round(run.t * 1e9) * 1e-9)
    np.testing.assert_array_equal(b.gyro, run.q[:, 5])
    np.testing.assert_array_equal(b.pose[:, :2], run.q[:, [0, 2]])
    assert b.joints == rb.WHEEL_JOINTS[:4]
    params = omnilpv.RobotParams.paper()
    nu = rb.body_twist_from_wheels(b.velocities, params=params)
    np.testing.assert_allclose(nu, b.twist, atol=1e-12)


@pytest.fixture(scope="module")
def other_robot() -> omnilpv.RobotParams:
    return dataclasses.replace(omnilpv.RobotParams.paper(), M=2.9, J=0.031, Bv=0.8, Cvn=1.5, Cw=0.25, R=3.9)


@pytest.fixture(scope="module")
def excitation(other_robot, tmp_path_factory):
    log = excite_model(other_robot.coefficients(), duration=12.0, rate=500.0, seed=3)
    return log, rb.write_rosbag2(log, tmp_path_factory.mktemp("bags") / "excite", params=other_robot)


def test_identification_from_encoders_and_gyro_matches_the_full_state(other_robot, excitation):
    true = other_robot.coefficients()
    log, path = excitation
    from_bag = rb.log_from_rosbag2(path, params=other_robot)
    np.testing.assert_array_equal(from_bag.u, log.u)
    # no full state in: the heading is the gyro integrated from zero, the position dead-reckoned
    np.testing.assert_allclose(from_bag.q[:, 5], log.q[:, 5], rtol=0, atol=0)
    assert from_bag.q[0, 4] == 0.0
    found, full = identify(from_bag).coefficients, identify(log).coefficients
    for n in COEFFICIENT_NAMES:
        assert abs(getattr(found, n) / getattr(true, n) - 1.0) < 0.01, n
        assert abs(getattr(found, n) / getattr(full, n) - 1.0) < 1e-6, n


def test_joint_states_without_rates_are_differentiated(other_robot, excitation):
    """A driver that publishes angles only: central differences of the trapezoid-integrated angles."""
    true = other_robot.coefficients()
    b = rb.read_rosbag2(excitation[1])
    angles_only = dataclasses.replace(b, velocities=np.zeros((b.t_joints.size, 0)))
    found = identify(rb.log_from_rosbag2(angles_only, params=other_robot)).coefficients
    for n in COEFFICIENT_NAMES:  # differences of a trapezoid sum: O(dt^2) in the rates
        assert abs(getattr(found, n) / getattr(true, n) - 1.0) < 0.02, n


# -- bad input ----------------------------------------------------------------------------------


def _bag(tmp_path, topics: dict[str, str], messages: dict[str, int]):
    """A hand-made bag: ``topics`` (name -> type), ``messages[name]`` default messages on each."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    path = tmp_path / "hand"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for topic, msgtype in topics.items():
            c = w.add_connection(topic, msgtype, typestore=store)
            cls = store.types[msgtype]
            for k in range(messages.get(topic, 0)):
                w.write(c, k * 1000, store.serialize_cdr(_default(store, cls), msgtype))
    return path


def _default(store, cls):
    """A message of ``cls`` (those these tests write) with every field zero or empty."""
    T = store.types
    v3 = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    return {
        "std_msgs/msg/Float64MultiArray": lambda: cls(
            layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0), data=np.zeros(4)
        ),
        "sensor_msgs/msg/JointState": lambda: cls(
            header=header,
            name=list(rb.WHEEL_JOINTS[:4]),
            position=np.zeros(4),
            velocity=np.zeros(4),
            effort=np.zeros(0),
        ),
        "sensor_msgs/msg/Imu": lambda: cls(
            header=header,
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.zeros(9),
            angular_velocity=v3,
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=v3,
            linear_acceleration_covariance=np.zeros(9),
        ),
        "geometry_msgs/msg/Twist": lambda: cls(linear=v3, angular=v3),
    }[cls.__msgtype__]()


FULL = {rb.COMMAND_TOPIC: "std_msgs/msg/Float64MultiArray", rb.JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState"}
FULL[rb.IMU_TOPIC] = "sensor_msgs/msg/Imu"


def test_a_bag_without_the_command_topic_is_refused_naming_it(tmp_path):
    topics = {k: v for k, v in FULL.items() if k != rb.COMMAND_TOPIC}
    path = _bag(tmp_path, topics, dict.fromkeys(topics, 3))
    with pytest.raises(ConfigError, match=r"no topic '/wheel_voltage_controller/commands' \(std_msgs/msg/Float64"):
        rb.read_rosbag2(path)


def test_a_topic_with_no_messages_is_refused_naming_it(tmp_path):
    path = _bag(tmp_path, FULL, {rb.COMMAND_TOPIC: 3, rb.JOINT_STATES_TOPIC: 3})
    with pytest.raises(ConfigError, match=r"topic '/imu/data' \(sensor_msgs/msg/Imu\) holds no messages") as err:
        rb.read_rosbag2(path)
    assert "\n" not in str(err.value)


def test_a_message_of_the_wrong_type_is_refused_naming_topic_and_types(tmp_path):
    topics = {**FULL, rb.IMU_TOPIC: "geometry_msgs/msg/Twist"}
    path = _bag(tmp_path, topics, dict.fromkeys(topics, 3))
    with pytest.raises(
        ConfigError, match=r"topic '/imu/data' holds geometry_msgs/msg/Twist, expected sensor_msgs/msg/Imu"
    ):
        rb.read_rosbag2(path)


def test_an_odometry_topic_of_the_wrong_type_is_refused_too(tmp_path):
    topics = {**FULL, rb.ODOM_TOPIC: "sensor_msgs/msg/Imu"}
    path = _bag(tmp_path, topics, dict.fromkeys(topics, 3))
    with pytest.raises(ConfigError, match=r"topic '/odom' holds sensor_msgs/msg/Imu, expected nav_msgs/msg/Odom"):
        rb.read_rosbag2(path)


def test_not_a_bag_and_a_damaged_bag_are_one_line_errors(tmp_path, bag):
    with pytest.raises(ConfigError, match="not a rosbag2 folder"):
        rb.read_rosbag2(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text((bag / "metadata.yaml").read_text())
    (broken / "run.mcap").write_bytes((bag / "run.mcap").read_bytes()[:5000])
    with pytest.raises(ConfigError, match="cannot be read") as err:
        rb.read_rosbag2(broken)
    assert "\n" not in str(err.value)


def test_the_bag_folder_is_written_only_where_a_bag_may_be(run, tmp_path):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="exists and is not a bag"):
        rb.write_rosbag2(run, other)
    assert (other / "notes.txt").read_text() == "mine"
    first = rb.write_rosbag2(run, tmp_path / "again")
    rb.write_rosbag2(run, first)  # a bag is replaced file by file
    assert sorted(p.name for p in first.iterdir()) == ["again.mcap", "metadata.yaml"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left behind
    with pytest.raises(ConfigError, match="result must be"):
        rb.write_rosbag2("run.csv", tmp_path / "x")


def test_a_missing_extra_names_the_pip_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rosbags", None)  # import rosbags now raises ImportError
    with pytest.raises(ConfigError, match=r'a rosbag2 log needs .*pip install "omnilpv\[rosbag2\]"'):
        rb.read_rosbag2(".")


# -- the command line ---------------------------------------------------------------------------


@pytest.mark.slow  # 3 s end to end through the CLI; the bag writer is tested above
def test_simulate_writes_a_bag_beside_the_csv_with_the_same_voltages(paper_design, tmp_path):
    from omnilpv.cli import main

    design = paper_design.save(tmp_path / "gains.json")
    out = tmp_path / "run"
    argv = ["simulate", "--design", str(design), "--duration", "0.2", "--log-format", "csv,rosbag2", "--out", str(out)]
    assert main(argv) == 0
    assert sorted(p.name for p in (out / "trajectory_bag").iterdir()) == ["metadata.yaml", "trajectory_bag.mcap"]
    bag = rb.read_rosbag2(out / "trajectory_bag")
    table = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(bag.u, table[:, 16:20], rtol=1e-11, atol=1e-12)  # the CSV's %.12g against float64
    from omnilpv.outputs import MANIFEST_NAME

    manifest = (out / MANIFEST_NAME).read_text()
    assert "trajectory_bag/metadata.yaml" in manifest and "trajectory_bag/trajectory_bag.mcap" in manifest
    assert main(argv) == 0  # a rerun replaces its own bag


def test_identify_reads_a_bag_of_encoders_and_gyro(tmp_path, capsys):
    """``identify --log BAG``: a bag of the paper robot's excitation gives the coefficients within 1 %."""
    from omnilpv.cli import main

    params = omnilpv.RobotParams.paper()
    log = excite_model(params.coefficients(), duration=20.0, rate=200.0, seed=5)
    bag = rb.write_rosbag2(log, tmp_path / "robot_bag")
    assert main(["identify", "--log", str(bag), "--out", str(tmp_path / "robot.toml")]) == 0
    found = omnilpv.RobotParams.from_toml(tmp_path / "robot.toml").coefficients()
    true = params.coefficients()
    for n in COEFFICIENT_NAMES:
        assert abs(getattr(found, n) / getattr(true, n) - 1.0) < 0.01, n
    capsys.readouterr()
    assert main(["identify", "--log", str(tmp_path), "--out", str(tmp_path / "r2.toml")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("omnilpv: error")]
    assert len(err) == 1 and "not a rosbag2 folder" in err[0] and err[0].startswith("omnilpv: error: log ")


def test_a_bad_log_format_is_refused_before_any_work(capsys, tmp_path):
    from omnilpv.cli import main

    argv = ["simulate", "--config", str(tmp_path / "x.toml"), "--log-format", "csv,bag", "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--log-format must be csv, mcap or rosbag2" in err and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_identification_from_a_bag_of_mujoco_s_own_sensors_lands_near_the_full_state(tmp_path):
    """MuJoCo excited for 30 s; the bag carries its wheel joints' angles (slip included) and its chassis rate,
    no pose: the coefficients identified from it land within 10 % of those from MuJoCo's full state."""
    pytest.importorskip("mujoco")
    import warnings

    from omnilpv.plants import MujocoPlant
    from omnilpv.plants.excite import excite_mujoco

    angles: list[np.ndarray] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the excitation's own warnings about weakly excited coefficients
        log = excite_mujoco(MujocoPlant(), duration=30.0, rate=200.0, seed=2, wheel_angles=angles)
        bag = rb.write_rosbag2(log, tmp_path / "mujoco_bag", wheel_angles=np.array(angles))
        full = identify(log).coefficients
        found = identify(rb.log_from_rosbag2(bag)).coefficients
    assert len(angles) == log.t.size
    for n in COEFFICIENT_NAMES:
        assert abs(getattr(found, n) / getattr(full, n) - 1.0) < 0.10, (n, getattr(found, n), getattr(full, n))
