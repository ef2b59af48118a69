"""The ROS 2 node without ROS: what arrives on its topics in, the wheel voltages and the estimate out.

:class:`NodeCore` keeps the newest wheel angles, gyro rate and pose it was given. At each tick of the
control rate it turns them into one measurement of :class:`~omnilpv.estimation.SensorSuite`'s form, lets
the :class:`~omnilpv.estimation.ExtendedKalmanFilter` estimate the state, and steps the
:class:`~omnilpv.control.Controller` on the estimate along the trajectory. It never raises on what
arrives or on the time. Missing data, a malformed message or a failing step all command 0 V, and the
reason is said once through ``say`` when it first appears (and "controlling again" when it goes). Once
the node has started to control, data gone stale or a non-finite step stop it for good: the filter
cannot follow a robot it stopped hearing. :mod:`omnilpv.ros2.node` is the thin rclpy
adapter around it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..control.controller import STATUS_OK, Controller
from ..control.design import Design
from ..errors import ConfigError
from ..estimation import ExtendedKalmanFilter, SensorSuite
from ..robot.trajectory import Trajectory, pose_path
from ..validate import number

__all__ = ["NodeCore", "Command", "DEFAULT_JOINTS", "PATH_SPEED"]

#: Speed [m/s] along a path that carries no times (a planner's ``nav_msgs/Path`` with its poses unstamped).
PATH_SPEED = 0.3

#: Wheel joint names the node expects in ``/joint_states``, in the order of the voltages u0..u3.
DEFAULT_JOINTS = ("wheel_0_joint", "wheel_1_joint", "wheel_2_joint", "wheel_3_joint")


@dataclass(frozen=True)
class Command:
    """What one tick decides.

    Attributes
    ----------
    t : float
        Time since the first tick [s] (the trajectory's time).
    voltages : ndarray (N,)
        The wheel voltages to apply [V]: 0 whenever ``reason`` is set.
    q_hat : ndarray (6,) or None
        The state estimate ``(x, vx, y, vy, theta, omega)``; None before the filter has started.
    reason : str or None
        Why the node commands 0 V, or None when it controls.
    """

    t: float
    voltages: np.ndarray
    q_hat: np.ndarray | None
    reason: str | None


class NodeCore:
    """The node's logic, tested without ROS.

    Parameters
    ----------
    design : Design
        A certified design (loaded with :meth:`Design.load`: re-checked).
    trajectory : Trajectory
        The path to follow; its time starts at the first tick.
    sensors : SensorSuite, optional
        The sensors the filter assumes: the encoders' resolution, the gyro's noise and the pose's latency
        and noise (default :meth:`SensorSuite.realistic`; ``pose=None`` when no pose topic is used).
    rate : float, optional
        Control rate [Hz] (default 1000); at least the design's :attr:`~Design.min_rate_hz`.
    joints : sequence of str
        The wheel joints in ``/joint_states``, in the order of the voltages.
    timeout : float
        Wheel angles or a gyro rate older than this [s] are stale: the node commands 0 V.
    initial_state : 6 floats, optional
        Where the filter starts without a pose sensor (default: at rest at the origin, as an experiment's
        ``[simulation] initial_state``). With one, the node waits for the first pose and starts there, at rest.
    say : callable, optional
        Where a reason goes, once (the adapter's logger; default: nowhere).
    """

    def __init__(
        self,
        design: Design,
        trajectory: Trajectory,
        *,
        sensors: SensorSuite | None = None,
        rate: float = 1000.0,
        joints: Sequence[str] = DEFAULT_JOINTS,
        timeout: float = 0.05,
        initial_state: Sequence[float] | None = None,
        say: Callable[[str], None] | None = None,
    ) -> None:
        if not isinstance(design, Design):
            raise ConfigError(f"design must be an omnilpv Design (Design.load), got {type(design).__name__}")
        if not isinstance(trajectory, Trajectory):
            raise ConfigError(f"trajectory must be an omnilpv Trajectory, got {type(trajectory).__name__}")
        self.sensors = SensorSuite.realistic() if sensors is None else sensors
        if not isinstance(self.sensors, SensorSuite):
            raise ConfigError(f"sensors must be an omnilpv.estimation.SensorSuite, got {type(self.sensors).__name__}")
        self.rate = number("rate [Hz]", rate, minimum=1.0, maximum=1e5)
        if self.rate < design.min_rate_hz:
            raise ConfigError(
                f"rate [Hz] must be at least the design's min_rate_hz = {design.min_rate_hz:.4g}, got {self.rate:g}"
            )
        names = tuple(joints)
        n = design.params.n_wheels
        if len(names) != n or len(set(names)) != n or not all(isinstance(j, str) and j for j in names):
            raise ConfigError(f"joints must be {n} distinct joint names, in the order of the voltages, got {joints!r}")
        self.joints = names
        self.timeout = number("timeout [s]", timeout, minimum=0.0, exclusive=True, maximum=10.0)
        start = np.zeros(6) if initial_state is None else np.asarray(initial_state, dtype=float)
        if start.shape != (6,) or not np.all(np.isfinite(start)):
            raise ConfigError(
                f"initial_state must be 6 finite numbers (x, vx, y, vy, theta, omega), got {initial_state!r}"
            )
        self.initial_state = start
        self.design = design
        self.trajectory = trajectory
        self.u_max = design.params.u_max
        self.say = say or (lambda line: None)
        self._controller = Controller(design, self.rate)
        self._filter = ExtendedKalmanFilter(design.params, self.sensors)
        self._resolution = self.sensors.encoders.resolution
        self._angles: tuple[float, np.ndarray] | None = None
        self._gyro: tuple[float, float] | None = None
        self._pose: tuple[float, np.ndarray] | None = None
        self._pose_new = False
        self._pending: Trajectory | None = None
        self._t0: float | None = None
        self._k = 0
        self._u = np.zeros(n)
        self._path_start = 0.0  # the node time [s] at which the trajectory's time 0 is
        self.paths = 0  # reference paths taken
        self._stopped: str | None = None
        self._said: str | None = None
        self.q_hat: np.ndarray | None = None

    @property
    def stamps(self) -> tuple[float | None, float | None]:
        """The stamps [s] of the newest wheel angles and gyro rate taken (None before the first)."""
        return (
            None if self._angles is None else self._angles[0],
            None if self._gyro is None else self._gyro[0],
        )

    # -- what arrives --------------------------------------------------------------------------------------
    def joint_state(self, stamp: float, names: Sequence[str], positions: Sequence[float]) -> None:
        """A ``sensor_msgs/JointState``: the wheel angles [rad] by joint name (other joints are ignored)."""
        try:
            index = {name: i for i, name in enumerate(names)}
            missing = [j for j in self.joints if j not in index]
            if missing:
                self.reject(f"/joint_states lacks the wheel joints {', '.join(missing)} (configured: {self.joints})")
                return
            angles = np.array([float(positions[index[j]]) for j in self.joints])
            if not (np.all(np.isfinite(angles)) and math.isfinite(float(stamp))):
                self.reject("/joint_states carries a non-finite wheel position or stamp")
                return
        except (TypeError, ValueError, IndexError, OverflowError):
            self.reject("/joint_states: names and positions do not match (a malformed message)")
            return
        self._angles = (float(stamp), angles)

    def imu(self, stamp: float, angular_velocity_z: float) -> None:
        """A ``sensor_msgs/Imu``: its z rate [rad/s]."""
        try:
            rate, stamp = float(angular_velocity_z), float(stamp)
        except (TypeError, ValueError, OverflowError):
            self.reject("/imu/data: the angular velocity is not a number")
            return
        if not (math.isfinite(rate) and math.isfinite(stamp)):
            self.reject("/imu/data carries a non-finite angular velocity or stamp")
            return
        self._gyro = (stamp, rate)

    def pose(self, stamp: float, x: float, y: float, theta: float) -> None:
        """An external pose (``nav_msgs/Odometry`` or ``PoseStamped``), stamped when it was captured."""
        if self.sensors.pose is None:
            return
        try:
            value = np.array([float(x), float(y), float(theta)])
            stamp = float(stamp)
        except (TypeError, ValueError, OverflowError):
            self.reject("the pose is not three numbers")
            return
        if not (np.all(np.isfinite(value)) and math.isfinite(stamp)):
            self.reject("the pose carries a non-finite value or stamp")
            return
        self._pose, self._pose_new = (stamp, value), True

    def path(self, stamp: float, times: Sequence[float] | None, poses: Sequence[Sequence[float]]) -> None:
        """A new reference (``nav_msgs/Path``): the poses ``(x, y, theta)`` at ``times`` [s] after the path's
        stamp, or, with ``times`` None (a planner's path carries no time law), at the design's nominal
        speed :data:`PATH_SPEED` along the chords. It starts at the next tick: the reference restarts on its
        first pose (send a path that starts where the robot is). A path that is no trajectory is dropped and
        said once; the one being followed stays."""
        try:
            arr = np.asarray(poses, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2 or not np.all(np.isfinite(arr)):
                raise ConfigError(f"a path needs at least 2 finite poses (x, y, theta), got shape {arr.shape}")
            if times is None:
                chords = np.linalg.norm(np.diff(arr[:, :2], axis=0), axis=1)
                t = np.concatenate([[0.0], np.cumsum(chords) / PATH_SPEED])
            else:
                t = np.asarray(times, dtype=float)
                if t.shape != (arr.shape[0],) or not np.all(np.isfinite(t)):
                    raise ConfigError(f"a path needs one finite time per pose, got {t.shape[0]} for {arr.shape[0]}")
                t = t - t[0]
            trajectory = pose_path(t, arr)
        except (ConfigError, ValueError, TypeError) as exc:
            self.reject(f"the path is no trajectory ({exc})")
            return
        self._pending = trajectory

    # -- the tick ------------------------------------------------------------------------------------------
    def tick(self, now: float) -> Command:
        """Decide the voltages at time ``now`` [s, the clock the stamps use]; never raises."""
        try:
            return self._tick(float(now))
        except Exception as exc:  # the node never crashes: 0 V, and the reason once
            self._stopped = f"stopped: the control step failed ({type(exc).__name__}: {exc})"
            return self._zero(self._elapsed(now), self._stopped)

    def _elapsed(self, now: Any) -> float:
        try:
            return 0.0 if self._t0 is None else float(now) - self._t0
        except (TypeError, ValueError):
            return 0.0

    def _tick(self, now: float) -> Command:
        if self._stopped is not None:
            return self._zero(self._elapsed(now), self._stopped)
        if not math.isfinite(now):
            return self._zero(0.0, "the clock gave a non-finite time")
        if self._angles is None or self._gyro is None:
            return self._zero(0.0, "waiting for /joint_states and /imu/data")
        age = now - min(self._angles[0], self._gyro[0])
        if age > self.timeout:
            reason = f"wheel angles or gyro rate stale ({age * 1e3:.0f} ms old)"
            if self._t0 is not None:  # the filter cannot follow a robot it stopped hearing: stop for good
                self._stopped = f"stopped: {reason}; restart the node"
                return self._zero(self._elapsed(now), self._stopped)
            return self._zero(0.0, reason)
        if self._t0 is None:  # the first tick: the reference starts on the path, the filter where the robot is
            q0 = self.initial_state.copy()
            if self.sensors.pose is not None:
                if self._pose is None:
                    return self._zero(0.0, "waiting for the first pose")
                q0[[0, 2, 4]] = self._pose[1]
                q0[[1, 3, 5]] = 0.0
                self._pose_new = False  # it is the start, not a measurement
            self._t0 = now
            self._controller.init(self.trajectory.initial_reference_state())
            self._filter.reset(q0, rate=self.rate)
        t = self._k / self.rate  # the control rate's grid: the filter and the reference step by 1 / rate
        self.q_hat = self._filter.update(t, self._u.copy(), self._measurement(now))
        if self._pending is not None:  # a new path: its time 0 is now, and the reference restarts on it
            self.trajectory, self._pending, self._path_start = self._pending, None, t
            self._controller.init(self.trajectory.initial_reference_state())
            self.paths += 1
        # the pose at the sample, its rates at the hold's mid-point (as every loop samples the path), in one call
        tau = t - self._path_start
        p, dp, ddp = (
            np.asarray(a, dtype=float) for a in self.trajectory.evaluate(np.array([tau, tau + 0.5 / self.rate]))
        )
        u = self._controller.step(self.q_hat, p[:, 0], dp[:, 1], ddp[:, 1])
        if self._controller.status != STATUS_OK:
            self._stopped = (
                f"stopped: the controller's status is {self._controller.status} (a non-finite estimate or "
                "reference); restart the node"
            )
            return self._zero(t, self._stopped)
        self._k += 1
        self._u = np.clip(np.asarray(u, dtype=float), -self.u_max, self.u_max)
        if self._said is not None:
            self.say("controlling again")
            self._said = None
        return Command(t, self._u.copy(), self.q_hat.copy(), None)

    def _measurement(self, now: float) -> dict[str, np.ndarray]:
        assert self._angles is not None and self._gyro is not None
        counts = np.floor(self._angles[1] / self._resolution).astype(np.int64)
        meas: dict[str, np.ndarray] = {"encoder_counts": counts, "gyro": np.array([self._gyro[1]])}
        if self.sensors.pose is not None:
            valid = self._pose is not None and self._pose_new
            if valid:
                assert self._pose is not None
                stamp = self._k / self.rate - (now - self._pose[0])  # the capture time on the filter's grid
                meas.update(pose=self._pose[1].copy(), pose_stamp=np.array([stamp]), pose_valid=np.array([True]))
            else:
                meas.update(pose=np.full(3, np.nan), pose_stamp=np.array([np.nan]), pose_valid=np.array([False]))
            self._pose_new = False
        return meas

    def _zero(self, t: float, reason: str) -> Command:
        if reason != self._said:
            self.say(f"commanding 0 V: {reason}")
            self._said = reason
        self._u = np.zeros_like(self._u)
        return Command(t, self._u.copy(), None if self.q_hat is None else self.q_hat.copy(), reason)

    def reject(self, reason: str) -> None:
        """A malformed message: dropped; said once (the tick then finds the data missing or stale)."""
        if reason != self._said:
            self.say(f"ignoring a message: {reason}")
            self._said = reason
