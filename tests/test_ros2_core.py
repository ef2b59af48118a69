"""The ROS 2 node's logic without ROS: it closes the Section 5 loop from wheel angles, a gyro and a delayed pose;
and whatever arrives, or fails to, it never raises: it commands 0 V and says why once.

The robot here is the test's own: RK4 on :func:`omnilpv.robot.dynamics` with the wheel angles integrated from
the rim speeds, as a robot's drivers would publish them; the oracle is the full-state loop of
:func:`omnilpv.simulate` on the same design and path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import omnilpv
from omnilpv.errors import ConfigError
from omnilpv.estimation import SensorSuite
from omnilpv.robot import RobotParams
from omnilpv.robot.dynamics import dynamics
from omnilpv.ros2 import DEFAULT_JOINTS, NodeCore

PAPER = RobotParams.paper()
RATE = 1000.0
CIRCLE = omnilpv.Circle(radius=2.0, period=20.0)


def step_robot(q, phi, u, h):
    G, r = PAPER.wheels.G, PAPER.r

    def f(x):
        q = x[:6]
        c, s = math.cos(q[4]), math.sin(q[4])
        nu = np.array([c * q[1] + s * q[3], -s * q[1] + c * q[3], q[5]])
        return np.concatenate([dynamics(PAPER, q, u), nu @ G / r])

    x = np.concatenate([q, phi])
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:6], x[6:]


def drive(core, duration, *, start=(0.0,) * 6, pose_latency=0.02, seed=0, clock0=1000.0):
    """The robot under the node for ``duration`` s; the true states and the commands of every tick."""
    rng = np.random.default_rng(seed)
    q, phi = np.array(start, dtype=float), np.zeros(4)
    gyro_std = core.sensors.gyro.reading_std
    captured = []  # (arrival time, capture time, pose)
    states, commands = [], []
    for k in range(int(round(duration * RATE))):
        now = clock0 + k / RATE
        core.joint_state(now, list(DEFAULT_JOINTS), phi.tolist())
        core.imu(now, q[5] + gyro_std * rng.standard_normal())
        if k % 20 == 0:
            captured.append((now + pose_latency, now, q[[0, 2, 4]] + 1e-3 * rng.standard_normal(3)))
        while captured and captured[0][0] <= now + 1e-9:
            _, stamp, pose = captured.pop(0)
            core.pose(stamp, *pose)
        command = core.tick(now)
        states.append(q.copy())
        commands.append(command)
        q, phi = step_robot(q, phi, command.voltages, 1.0 / RATE)
    return np.array(states), commands


@pytest.fixture(scope="module")
def loop(paper_design):
    said = []
    core = NodeCore(paper_design, CIRCLE, rate=RATE, say=said.append)
    states, commands = drive(core, 2.0)
    return states, commands, said


def test_the_node_closes_the_section5_loop_from_encoders_gyro_and_pose(paper_design, loop):
    states, commands, said = loop
    # at rest at the origin, as simulate's default start: it waits for the first pose (20 ms), then controls
    waiting = [c for c in commands if c.reason is not None]
    assert {c.reason for c in waiting} == {"waiting for the first pose"} and len(waiting) == 20
    assert said == ["commanding 0 V: waiting for the first pose", "controlling again"]
    run = [(q, c) for q, c in zip(states, commands, strict=True) if c.reason is None]
    assert [c.t for _, c in run[:3]] == [0.0, 1 / RATE, 2 / RATE]
    q = np.array([q for q, _ in run])
    q_hat = np.array([c.q_hat for _, c in run])
    position = np.hypot(q_hat[:, 0] - q[:, 0], q_hat[:, 2] - q[:, 2])
    assert np.max(position[200:]) < 5e-3  # five pose-noise standard deviations
    full = omnilpv.simulate(paper_design, CIRCLE, duration=2.0, rate=RATE)
    k = len(run) - 1
    assert full.t[k] == pytest.approx(run[-1][1].t)
    gap = np.hypot(q[-1, 0] - full.q[k, 0], q[-1, 2] - full.q[k, 2])
    assert gap < 1e-2
    u = np.array([c.voltages for _, c in run])
    assert np.all(np.abs(u) <= PAPER.u_max) and np.max(np.abs(u)) == PAPER.u_max  # it saturates early, as in 5


def test_nothing_arrived_commands_zero_and_says_it_once(paper_design):
    said = []
    core = NodeCore(paper_design, CIRCLE, say=said.append)
    for k in range(5):
        c = core.tick(10.0 + k / RATE)
        assert c.reason == "waiting for /joint_states and /imu/data" and not np.any(c.voltages)
    assert said == ["commanding 0 V: waiting for /joint_states and /imu/data"]


@pytest.mark.parametrize(
    ("feed", "needle"),
    [
        (lambda core: core.joint_state(0.0, ["a", "b"], [0.0, 0.0]), "lacks the wheel joints"),
        (lambda core: core.joint_state(0.0, list(DEFAULT_JOINTS), [0.0, math.nan, 0.0, 0.0]), "non-finite"),
        (lambda core: core.joint_state(0.0, list(DEFAULT_JOINTS), [0.0]), "malformed"),
        (lambda core: core.joint_state(0.0, list(DEFAULT_JOINTS), ["x", 1, 2, 3]), "malformed"),
        (lambda core: core.imu(0.0, math.inf), "non-finite angular velocity"),
        (lambda core: core.imu(0.0, "fast"), "not a number"),
        (lambda core: core.pose(0.0, 1.0, None, 0.0), "not three numbers"),
        (lambda core: core.pose(math.nan, 1.0, 2.0, 0.0), "non-finite"),
    ],
)
def test_a_malformed_message_is_dropped_and_said_once(paper_design, feed, needle):
    said = []
    core = NodeCore(paper_design, CIRCLE, say=said.append)
    feed(core)
    feed(core)
    c = core.tick(0.0)
    assert not np.any(c.voltages) and c.reason is not None
    assert len([s for s in said if needle in s]) == 1, said


def test_data_gone_stale_stops_the_node_for_good(paper_design):
    said = []
    core = NodeCore(paper_design, CIRCLE, rate=RATE, say=said.append)
    drive(core, 0.05)
    c = core.tick(1000.0 + 0.05 + 0.2)  # 200 ms with nothing new
    assert c.reason is not None and "stale" in c.reason and not np.any(c.voltages)
    core.joint_state(1000.3, list(DEFAULT_JOINTS), [0.0] * 4)
    core.imu(1000.3, 0.0)
    assert core.tick(1000.3).reason.startswith("stopped:")
    assert len([s for s in said if "stale" in s]) == 1


def test_a_clock_or_step_that_fails_commands_zero_and_never_raises(paper_design):
    said = []
    core = NodeCore(paper_design, CIRCLE, rate=RATE, say=said.append)
    drive(core, 0.01)
    assert core.tick(math.nan).reason == "the clock gave a non-finite time"
    assert core.tick("soon").reason.startswith("stopped: the control step failed")
    assert not np.any(core.tick(1000.02).voltages)


def test_bad_node_options_are_refused_by_name(paper_design):
    for kw, match in (
        ({"rate": 10.0}, r"min_rate_hz"),
        ({"rate": math.inf}, r"rate \[Hz\]"),
        ({"joints": ("a", "a", "b", "c")}, r"joints must be 4 distinct"),
        ({"joints": ("a", "b")}, r"joints must be 4 distinct"),
        ({"timeout": 0.0}, r"timeout \[s\]"),
        ({"sensors": "mems"}, r"sensors must be"),
    ):
        with pytest.raises(ConfigError, match=match):
            NodeCore(paper_design, CIRCLE, **kw)
    with pytest.raises(ConfigError, match="design must be"):
        NodeCore("gains.json", CIRCLE)
    with pytest.raises(ConfigError, match="trajectory must be"):
        NodeCore(paper_design, "circle")


def test_without_a_pose_the_node_runs_on_odometry(paper_design):
    core = NodeCore(paper_design, CIRCLE, sensors=SensorSuite.odometry(), rate=RATE)
    states, commands = drive(core, 0.5)
    assert all(c.reason is None for c in commands)
    q_hat = np.array([c.q_hat for c in commands])
    # dead reckoning from the right start: the estimate drifts, slowly
    assert np.max(np.hypot(q_hat[:, 0] - states[:, 0], q_hat[:, 2] - states[:, 2])) < 2e-2


# -- a reference from nav_msgs/Path ------------------------------------------------------------------------


def _line(n=11, duration=5.0):
    """Poses from the origin to (1 m, 0.5 m) while turning by 0.5 rad, with a smoothstep time law (at rest
    at both ends)."""
    t = np.linspace(0.0, duration, n)
    s = 3 * (t / duration) ** 2 - 2 * (t / duration) ** 3
    return t, np.column_stack([1.0 * s, 0.5 * s, 0.5 * s])


def test_a_path_message_becomes_the_reference_and_is_tracked(paper_design):
    from omnilpv.robot.trajectory import pose_path

    times, poses = _line()
    said = []
    core = NodeCore(paper_design, CIRCLE, rate=RATE, say=said.append)
    core.path(5.0, times + 123.0, poses)  # stamps: only their differences count
    states, commands = drive(core, 1.5)
    assert core.paths == 1 and not any("ignoring" in line for line in said)
    path = pose_path(times, poses)
    # the trajectory passes through every pose at its time (an interpolating spline), heading included
    for t, pose in zip(times, poses, strict=True):
        assert np.allclose(path.state(t)[[0, 2, 4]], pose, atol=1e-12)
    run = [(q, c) for q, c in zip(states, commands, strict=True) if c.reason is None]
    q_end, c_end = run[-1]
    desired = path.state(c_end.t)
    # the robot started on the path at rest: it follows within the Section 5 accuracy (1 cm), 1.5 s in
    assert np.hypot(q_end[0] - desired[0], q_end[2] - desired[2]) < 1e-2
    assert abs(q_end[4] - desired[4]) < 1e-2


def test_an_unstamped_path_moves_at_the_nominal_speed(paper_design):
    from omnilpv.ros2.core import PATH_SPEED

    _, poses = _line()
    core = NodeCore(paper_design, CIRCLE, rate=RATE)
    core.path(0.0, None, poses)
    drive(core, 0.05)
    length = float(np.sum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)))
    assert core.trajectory.duration == pytest.approx(length / PATH_SPEED, rel=1e-12)


@pytest.mark.parametrize(
    ("times", "poses", "needle"),
    [
        ([0.0, 1.0], [[0.0, 0.0, 0.0]], "at least 2"),
        ([0.0, 1.0], [[0.0, 0.0, 0.0], [1.0, math.nan, 0.0]], "at least 2 finite poses"),
        ([0.0, 0.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "strictly increasing"),
        ([0.0], [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "one finite time per pose"),
        ([0.0, 1.0], [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], "coincide"),
        ([0.0, 1.0], "not poses", "path"),
    ],
)
def test_a_path_that_is_no_trajectory_is_dropped_and_said_once(paper_design, times, poses, needle):
    said = []
    core = NodeCore(paper_design, CIRCLE, rate=RATE, say=said.append)
    for _ in range(3):
        core.path(0.0, times, poses)
    assert core.trajectory is CIRCLE and core.paths == 0
    assert len(said) == 1 and "the path is no trajectory" in said[0] and needle in said[0], said
